"""The course for students who work outside the repository: ``make dist``.

``python -m irl_lab.grading bundle -o dist/irl-lab-course.zip --wheel dist/irl_lab-*.whl``
writes one zip a student downloads and unpacks::

    irl-lab-course/
      README.md          what to do (the text of STUDENT_README below)
      install.py         the one command: python3.11 irl-lab-course/install.py
      requirements.txt   the student runtime (the irl_lab wheel, JupyterLab, ...), pinned
      constraints.txt    environment.lock: every transitive pin
      irl_lab-*.whl      the reference library and check()
      notebooks/         the student notebooks, one per exercise (every exercises/*.ipynb)
      book/              the built book (book/_build/html), which the notebooks' chapter links open

``install.py`` (standard library only) makes ``irl-lab-course/.venv``, installs
the pinned runtime into it, registers the venv's Python as the notebooks'
kernel, and with ``--lab`` starts JupyterLab on ``notebooks/`` with the course's
server extension (:mod:`irl_lab.grading.lab`), which serves ``book/``. A notebook
that is out of date with its solution source is refused: run ``assign`` first.
"""
from __future__ import annotations

import io
import stat
import zipfile
from pathlib import Path

from .assign import BOOK_DIR, EXERCISES_DIR, SOLUTIONS_DIR, solution_names, stale_notebooks, student_path

__all__ = ["build_bundle", "STUDENT_PACKAGES", "BOOK_HTML", "student_readme"]

#: The built book that goes into the zip.
BOOK_HTML = BOOK_DIR / "_build" / "html"

_REPO = Path(__file__).resolve().parents[2]
TOP = "irl-lab-course"
#: What a student's venv needs besides the irl_lab wheel (its dependencies come with it).
STUDENT_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "osqp", "highspy", "matplotlib",
                    "psutil", "jupyterlab", "ipykernel")

INSTALL_PY = '''#!/usr/bin/env python3
"""Install the irl-lab course here: python3.11 install.py [--lab]

Makes .venv beside this file, installs the pinned runtime (irl_lab, JupyterLab,
numpy, scipy, cvxpy, ...) into it, and registers its Python as the notebooks'
kernel. With --lab, then starts JupyterLab on notebooks/, serving the book in
book/ for the notebooks' chapter links. Needs Python 3.11 and access to PyPI;
run it again at any time (it only installs what is missing).
"""
import os
import subprocess
import sys
import venv
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENV = HERE / ".venv"


def lab_command(bindir, here=HERE):
    """The command that starts the course's JupyterLab (as root, with --allow-root)."""
    cmd = [str(Path(bindir) / "jupyter"), "lab", f"--notebook-dir={Path(here) / 'notebooks'}",
           "--ServerApp.jpserver_extensions=irl_lab.grading.lab=True",
           "--ContentsManager.pre_save_hook=irl_lab.grading.lab.clean_notebook_metadata",
           f"--IrlLab.book_dir={Path(here) / 'book'}"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")  # JupyterLab refuses to start as root without it
    return cmd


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
    lab = lab_command(bindir)
    print("irl-lab is installed. Start JupyterLab on the notebooks with:\\n  " + " ".join(lab))
    if "--lab" in sys.argv[1:]:
        os.environ["JUPYTER_PREFER_ENV_PATH"] = "1"
        os.execv(lab[0], lab)


if __name__ == "__main__":
    main()
'''

STUDENT_README = """# irl-lab: the exercises

{count} notebooks, one per exercise of the irl-lab book, in `notebooks/`. To install everything
(Python 3.11 and access to PyPI needed) and start JupyterLab, run this one command where you
unpacked the zip:

    python3.11 irl-lab-course/install.py --lab

(Without `--lab` it only installs, and prints the command that starts JupyterLab.) It makes
`irl-lab-course/.venv` with the pinned `irl_lab`, JupyterLab and solvers, and registers that
Python as the notebooks' kernel "Python 3 (irl-lab)". The book is in `book/` (open
`book/index.html`); in that JupyterLab, each notebook's chapter links open it.

In each notebook: read the linked chapter, replace each `raise NotImplementedError` with your
code, and run `check(your_function)` for instant feedback on the visible examples. Before you
submit, *Restart the kernel and run all cells*, then upload the `.ipynb` as your instructor says.

The sandboxed grader (and `check()`) need Linux or macOS; on Windows, use WSL.
"""

_NUMBERS = ("no", "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine", "Ten",
            "Eleven", "Twelve")


def student_readme(count: int) -> str:
    """The zip's README.md, for ``count`` notebooks."""
    return STUDENT_README.format(count=_NUMBERS[count] if 0 < count < len(_NUMBERS) else str(count))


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


def _book_files(book_html: Path) -> list:
    book_html = Path(book_html)
    if not (book_html / "index.html").is_file():
        raise ValueError(f"{book_html} holds no built book: run `make book` (the notebooks' chapter links open it)")
    return [(f"book/{p.relative_to(book_html).as_posix()}", p.read_bytes(), 0o644)
            for p in sorted(book_html.rglob("*")) if p.is_file()]


def build_bundle(out: Path, wheel: Path, root: Path = EXERCISES_DIR, *, solutions: Path = SOLUTIONS_DIR,
                 book_html: Path = BOOK_HTML) -> list:
    """Write the course zip to ``out``; returns the names inside. Reproducible: same inputs, same bytes.

    Refuses (``ValueError``) a notebook of ``root`` that is missing or out of date with its source in
    ``solutions``, and a ``book_html`` without a built book.
    """
    wheel = Path(wheel)
    if not wheel.name.startswith("irl_lab-") or wheel.suffix != ".whl":
        raise ValueError(f"--wheel {wheel}: not an irl_lab wheel (build it with `make dist`)")
    names = solution_names(solutions)
    if not names:
        raise ValueError(f"no solution sources (*.solution.md) in {solutions}")
    stale = stale_notebooks(root, solutions)
    if stale:
        raise ValueError("out of date with the solution source (or missing): "
                         + ", ".join(str(student_path(n, root)) for n in stale)
                         + ": run python -m irl_lab.grading assign")
    files = [("README.md", student_readme(len(names)).encode(), 0o644),
             ("install.py", INSTALL_PY.encode(), 0o755),
             ("requirements.txt", _requirements().encode(), 0o644),
             ("constraints.txt", (_REPO / "environment.lock").read_bytes(), 0o644),
             (wheel.name, wheel.read_bytes(), 0o644)]
    for name in names:
        nb = student_path(name, root)
        files.append((f"notebooks/{nb.name}", nb.read_bytes(), 0o644))
    files += _book_files(book_html)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data, mode in sorted(files):
            z.writestr(_entry(name, mode), data)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_bytes(buf.getvalue())
    return [f"{TOP}/{n}" for n, _, _ in sorted(files)]
