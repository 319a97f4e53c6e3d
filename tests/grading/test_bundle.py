"""The course zip for students outside the repository (make dist): what is in it, and that
its wheel's irl_lab runs a student notebook's check() with no repository around."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading.bundle import STUDENT_PACKAGES, build_bundle

from ._support import REPO


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    leftovers = [p for p in (REPO / "build", REPO / "irl_lab.egg-info") if not p.exists()]
    try:
        subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "--disable-pip-version-check", "-w", str(out), str(REPO)], check=True, cwd=out,
                       capture_output=True, timeout=300)
    finally:  # setuptools builds in the source tree: leave it as it was
        for p in leftovers:
            shutil.rmtree(p, ignore_errors=True)
    (w,) = out.glob("irl_lab-*.whl")
    return w


def test_the_bundle_holds_the_notebooks_the_wheel_the_pins_and_the_installer(wheel, tmp_path):
    out = tmp_path / "course.zip"
    names = build_bundle(out, wheel)
    again = tmp_path / "again.zip"
    build_bundle(again, wheel)
    assert again.read_bytes() == out.read_bytes(), "reproducible"
    with zipfile.ZipFile(out) as z:
        assert sorted(z.namelist()) == sorted(names)
        nbs = sorted(n for n in names if n.endswith(".ipynb"))
        assert [Path(n).stem for n in nbs] == sorted(C.exercises())
        for n in nbs:
            assert z.read(n) == (REPO / "exercises" / Path(n).name).read_bytes()
        reqs = z.read("irl-lab-course/requirements.txt").decode().split()
        assert [r.split("==")[0] for r in reqs] == list(STUDENT_PACKAGES) and all("==" in r for r in reqs)
        assert z.read("irl-lab-course/constraints.txt") == (REPO / "environment.lock").read_bytes()
        assert f"irl-lab-course/{wheel.name}" in names
        compile(z.read("irl-lab-course/install.py"), "install.py", "exec")
        assert "python3.11 irl-lab-course/install.py" in z.read("irl-lab-course/README.md").decode()
    with pytest.raises(ValueError, match="not an irl_lab wheel"):
        build_bundle(out, tmp_path / "other.zip")


def test_the_wheel_alone_runs_check_outside_the_repository(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--disable-pip-version-check",
                    "--target", str(site), str(wheel)], check=True, capture_output=True, timeout=300)
    nb = json.loads((REPO / "exercises" / "04_svm_analogy.ipynb").read_text())
    code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    script = tmp_path / "run.py"
    script.write_text(code.replace("plt.show()", "pass") + "\nimport irl_lab\nprint('FROM', irl_lab.__file__)\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_")}
    env.update(PYTHONPATH=str(site), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"FROM {site}" in proc.stdout, "the wheel's irl_lab, not the repository's"
    assert "soft_svm: 0/" in proc.stdout and "not implemented yet" in proc.stdout
