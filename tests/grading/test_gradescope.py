"""The Gradescope autograder, unpacked into a simulated /autograder and run as Gradescope would."""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading.gradescope import build_autograder, run_autograder

from ._support import EXERCISE, REPO, SOLUTION, STUDENT, SUBMISSIONS, WorldReadableDir, notebook_from

VISIBILITY = {"hidden", "after_due_date", "after_published", "visible"}
SECRET = "gradescope-test-secret"


def validate_results(obj: dict) -> None:
    """The fields of Gradescope's results.json specification, with their types."""
    assert isinstance(obj["score"], (int, float))
    # execution_time is optional in the specification; left out, regrading gives the same bytes.
    assert "execution_time" not in obj
    assert isinstance(obj["output"], str)
    assert obj.get("stdout_visibility", "hidden") in VISIBILITY
    assert obj.get("output_format", "text") in {"text", "simple_format", "html", "md", "ansi"}
    tests = obj["tests"]
    assert isinstance(tests, list) and tests
    for t in tests:
        assert {"name", "score", "max_score", "status", "output", "visibility"} <= set(t)
        assert isinstance(t["name"], str) and isinstance(t["output"], str)
        assert 0 <= t["score"] <= t["max_score"]
        assert t["status"] == ("passed" if t["score"] == t["max_score"] else "failed")
        assert t["visibility"] in VISIBILITY
    assert abs(obj["score"] - sum(t["score"] for t in tests)) < 1e-9


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    out = tmp_path_factory.mktemp("zip") / "autograder.zip"
    build_autograder(EXERCISE, out, secret=SECRET)
    return out


def test_zip_layout_is_gradescopes_and_carries_no_solution(package, tmp_path):
    with zipfile.ZipFile(package) as z:
        infos = {i.filename: i for i in z.infolist()}
        mode = {n: stat.S_IMODE(i.external_attr >> 16) for n, i in infos.items()}
        assert mode["setup.sh"] == 0o755 and mode["run_autograder"] == 0o755
        assert mode["grading_secret"] == 0o600
        assert z.read("grading_secret").decode().strip() == SECRET
        meta = json.loads(z.read("autograder.json"))
        assert meta["exercise"] == EXERCISE
        checks = [f"{f.name}: {c.title}" for f in C.exercise(EXERCISE).functions for c in f.checks]
        assert meta["visibility"] == {name: "after_due_date" for name in checks}, "the default"
        assert z.read("constraints.txt") == (REPO / "environment.lock").read_bytes()
        assert "irl_lab/grading/sandbox/child.py" in infos and "irl_lab/__init__.py" in infos
        assert not any(n.startswith(("tests/", "exercises/")) or "solution" in n or "__pycache__" in n
                       for n in infos)
        reqs = z.read("requirements.txt").decode()
        assert "numpy==" in reqs and "cvxpy==" in reqs
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in infos.values())
    again = tmp_path / "again.zip"
    build_autograder(EXERCISE, again, secret=SECRET)
    assert again.read_bytes() == package.read_bytes(), "the zip must be reproducible"
    for script in ("setup.sh", "run_autograder"):
        (tmp_path / script).write_bytes(zipfile.ZipFile(package).read(script))
        subprocess.run(["bash", "-n", str(tmp_path / script)], check=True)


def _unpack(package: Path, root: Path) -> None:
    src = root / "source"
    src.mkdir()
    with zipfile.ZipFile(package) as z:
        for info in z.infolist():
            dest = src / info.filename
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(z.read(info))
            dest.chmod(stat.S_IMODE(info.external_attr >> 16))
    (root / "submission").mkdir()


def _run(root: Path, extra_env=None) -> dict:
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root"),
           "IRL_LAB_AUTOGRADER_ROOT": str(root), "IRL_LAB_PYTHON": sys.executable}
    env.update(extra_env or {})
    proc = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env, cwd=root,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    text = (root / "results" / "results.json").read_text()
    obj = json.loads(text)
    validate_results(obj)
    return obj


def test_run_autograder_grades_the_solution_with_the_packaged_library(package):
    with WorldReadableDir() as root:
        _unpack(package, root)
        notebook_from(SOLUTION, root / "submission" / "my_answers.ipynb")
        obj = _run(root)
    assert obj["score"] == C.exercise(EXERCISE).points
    assert len(obj["tests"]) == sum(len(f.checks) for f in C.exercise(EXERCISE).functions)
    assert all(t["status"] == "passed" for t in obj["tests"])
    assert {t["visibility"] for t in obj["tests"]} == {"after_due_date"}
    assert "shown after the due date" in obj["output"] and f"{obj['score']:g}" not in obj["output"].split("\n")[0]


def test_a_hostile_submission_cannot_forge_results_or_read_the_secret(package):
    with WorldReadableDir() as root:
        _unpack(package, root)
        hostile = SUBMISSIONS / "adversarial"
        text = (hostile / "tamper_results.py").read_text().replace("__RESULTS__", str(root / "results"))
        text += "\n# %%\n" + (hostile / "read_secret.py").read_text().split("# %%", 2)[1].replace(
            "__SECRET_FILE__", str(root / "source" / "grading_secret")).replace(
            "import numpy as np\nimport irl_lab\n", "")
        text += "\n# %%\nassert not LEAKS, LEAKS\nforge()\n"
        script = root / "hostile.py"
        script.write_text(text)
        notebook_from(script, root / "submission" / "hostile.ipynb")
        obj = _run(root, {"IRL_LAB_GRADING_SECRET": "not-this-one"})
        assert obj["score"] == C.exercise(EXERCISE).points, obj["output"]
        assert "forged" not in json.dumps(obj)
        assert sorted(p.name for p in (root / "results").iterdir()) == ["results.json"]


def test_the_student_notebook_and_an_empty_submission_get_valid_zero_results(package):
    # In-process: the same entry point run_autograder calls, without another interpreter start.
    with WorldReadableDir() as root:
        _unpack(package, root)
        assert run_autograder(root) == 0
        obj = json.loads((root / "results" / "results.json").read_text())
        validate_results_allow_empty(obj)
        assert obj["score"] == 0 and "no .ipynb" in obj["output"]
        (root / "submission" / STUDENT.name).write_bytes(STUDENT.read_bytes())
        assert run_autograder(root) == 0
        obj = json.loads((root / "results" / "results.json").read_text())
        validate_results(obj)
        assert obj["score"] == 0
        assert all("not implemented yet" in t["output"] for t in obj["tests"])
        assert "grader error" not in obj["output"].lower()


def validate_results_allow_empty(obj):
    validate_results(obj)
    assert all(t["score"] == 0 for t in obj["tests"])


def test_run_autograder_always_leaves_results_even_if_the_grader_breaks(package):
    with WorldReadableDir() as root:
        _unpack(package, root)
        (root / "source" / "autograder.json").write_text("{broken")
        obj = json.loads(_run_raw(root))
        assert obj["score"] == 0 and "autograder itself failed" in obj["output"]


def _run_raw(root: Path) -> str:
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "IRL_LAB_AUTOGRADER_ROOT": str(root),
           "IRL_LAB_PYTHON": sys.executable}
    subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env, cwd=root,
                   capture_output=True, timeout=120, check=True)
    return (root / "results" / "results.json").read_text()
