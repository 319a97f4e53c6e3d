"""The course for students who work outside the repository: ``make dist``.

``python -m irl_lab.grading bundle -o dist/irl-lab-course.zip --wheel dist/irl_lab-*.whl``
writes one zip a student downloads and unpacks::

    irl-lab-course/
      README.md          what to do (the text of STUDENT_README below)
      install.py         the one command: python3.11 irl-lab-course/install.py
      requirements.txt   the student runtime (the irl_lab wheel, JupyterLab, ...), pinned
      constraints.txt    environment.lock: every transitive pin
      irl_lab-*.whl      the reference library and check()
      notebooks/         the six student notebooks

``install.py`` (standard library only) makes ``irl-lab-course/.venv``, installs
the pinned runtime into it, registers the venv's Python as the notebooks'
kernel, and with ``--lab`` starts JupyterLab on ``notebooks/``.
"""
from __future__ import annotations

import io
import stat
import zipfile
from pathlib import Path

from .assign import EXERCISES_DIR, solution_names, student_path

__all__ = ["build_bundle", "STUDENT_PACKAGES"]

_REPO = Path(__file__).resolve().parents[2]
TOP = "irl-lab-course"
#: What a student's venv needs besides the irl_lab wheel (its dependencies come with it).
STUDENT_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "osqp", "highspy", "matplotlib",
                    "psutil", "jupyterlab", "ipykernel")

INSTALL_PY = '''#!/usr/bin/env python3
"""Install the irl-lab course here: python3.11 install.py [--lab]

Makes .venv beside this file, installs the pinned runtime (irl_lab, JupyterLab,
numpy, scipy, cvxpy, ...) into it, and registers its Python as the notebooks'
kernel. With --lab, then starts JupyterLab on notebooks/. Needs Python 3.11 and
access to PyPI; run it again at any time (it only installs what is missing).
"""
import os
import subprocess
import sys
import venv
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENV = HERE / ".venv"


def main():
    if sys.version_info[:2] != (3, 11):
        sys.exit(f"irl-lab needs Python 3.11 (this is {sys.version.split()[0]}): run python3.11 install.py")
    bindir = VENV / ("Scripts" if os.name == "nt" else "bin")
    py = bindir / ("python.exe" if os.name == "nt" else "python")
    if not py.exists():
        print(f"creating {VENV}")
        venv.create(VENV, with_pip=True)
    wheel = sorted(HERE.glob("irl_lab-*.whl"))[-1]
    subprocess.run([str(py), "-m", "pip", "install", "--disable-pip-version-check", "-q",
                    "-r", str(HERE / "requirements.txt"), "-c", str(HERE / "constraints.txt"), str(wheel)],
                   check=True, cwd=HERE)
    subprocess.run([str(py), "-m", "ipykernel", "install", "--sys-prefix", "--name", "python3",
                    "--display-name", "Python 3 (irl-lab)"], check=True, stdout=subprocess.DEVNULL)
    subprocess.run([str(py), "-c", "import irl_lab.grading"], check=True)
    lab = [str(bindir / "jupyter"), "lab", f"--notebook-dir={HERE / 'notebooks'}"]
    print("irl-lab is installed. Start JupyterLab on the notebooks with:\\n  " + " ".join(lab))
    if "--lab" in sys.argv[1:]:
        os.environ["JUPYTER_PREFER_ENV_PATH"] = "1"
        os.execv(lab[0], lab)


if __name__ == "__main__":
    main()
'''

STUDENT_README = """# irl-lab: the exercises

Six notebooks, one per chapter of the irl-lab book. To install everything (Python 3.11 and
access to PyPI needed) and start JupyterLab, run this one command where you unpacked the zip:

    python3.11 irl-lab-course/install.py --lab

(Without `--lab` it only installs, and prints the command that starts JupyterLab.) It makes
`irl-lab-course/.venv` with the pinned `irl_lab`, JupyterLab and solvers, and registers that
Python as the notebooks' kernel "Python 3 (irl-lab)".

In each notebook: read the linked chapter, replace each `raise NotImplementedError` with your
code, and run `check(your_function)` for instant feedback on the visible examples. Before you
submit, *Restart the kernel and run all cells*, then upload the `.ipynb` as your instructor says.

The sandboxed grader (and `check()`) need Linux or macOS; on Windows, use WSL.
"""


def _entry(name: str, mode: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(f"{TOP}/{name}", date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = (stat.S_IFREG | mode) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def _requirements() -> str:
    pins = {}
    for line in (_REPO / "environment.txt").read_text().splitlines():
        line = line.strip()
        if "==" in line and not line.startswith("#"):
            pins[line.split("==")[0].strip().lower()] = line
    missing = [p for p in STUDENT_PACKAGES if p not in pins]
    if missing:
        raise ValueError(f"environment.txt does not pin {', '.join(missing)}")
    return "".join(pins[p] + "\n" for p in STUDENT_PACKAGES)


def build_bundle(out: Path, wheel: Path, root: Path = EXERCISES_DIR) -> list:
    """Write the course zip to ``out``; returns the names inside. Reproducible: same inputs, same bytes."""
    wheel = Path(wheel)
    if not wheel.name.startswith("irl_lab-") or wheel.suffix != ".whl":
        raise ValueError(f"--wheel {wheel}: not an irl_lab wheel (build it with `make dist`)")
    files = [("README.md", STUDENT_README.encode(), 0o644),
             ("install.py", INSTALL_PY.encode(), 0o755),
             ("requirements.txt", _requirements().encode(), 0o644),
             ("constraints.txt", (_REPO / "environment.lock").read_bytes(), 0o644),
             (wheel.name, wheel.read_bytes(), 0o644)]
    for name in solution_names(root):
        nb = student_path(name, root)
        if not nb.exists():
            raise ValueError(f"{nb} is missing: run python -m irl_lab.grading assign")
        files.append((f"notebooks/{nb.name}", nb.read_bytes(), 0o644))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data, mode in sorted(files):
            z.writestr(_entry(name, mode), data)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_bytes(buf.getvalue())
    return [f"{TOP}/{n}" for n, _, _ in sorted(files)]
