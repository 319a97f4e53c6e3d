"""Shared constants and helpers of the grading tests."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from irl_lab.grading import runner
from irl_lab.grading.sandbox import Limits, SlotPool

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
SUBMISSIONS = HERE / "submissions"
EXERCISES = REPO / "exercises"
# The solution sources (irl_lab.grading.assign.SOLUTIONS_DIR): outside the folder `make lab` serves.
SOLUTIONS = REPO / "solutions"
EXERCISE = "02_policy_value"
SOLUTION = SOLUTIONS / f"{EXERCISE}.solution.md"
STUDENT = EXERCISES / f"{EXERCISE}.ipynb"
SECRET = b"grading-tests-secret"

# Short deadlines keep hostile submissions cheap. Correct code needs a few
# milliseconds per call and well under a second of top-level code, so these
# leave a wide margin even on a loaded 2-core machine.
LIMITS = Limits(call_timeout=2.0, startup_timeout=10.0, cpu_seconds=30)

IS_ROOT = os.geteuid() == 0


def grade(paths, **kwargs) -> list:
    kwargs.setdefault("exercise", EXERCISE)
    kwargs.setdefault("secret", SECRET)
    kwargs.setdefault("limits", LIMITS)
    kwargs.setdefault("jobs", 2)
    return runner.grade_paths(list(paths), **kwargs)


def by_check(res) -> dict:
    return {c.name: c for c in res.checks}


def comparable(results: dict) -> str:
    """results.json text without the one field allowed to differ between runs."""
    def strip(d):
        d = dict(d)
        d.pop("execution_time", None)
        return d

    if "submissions" in results:
        results = {"submissions": {k: strip(v) for k, v in results["submissions"].items()}}
    else:
        results = strip(results)
    return json.dumps(results, sort_keys=True)


def notebook_from(source: Path, dest: Path) -> Path:
    """Write ``source`` (MyST or percent script) as an .ipynb at ``dest``."""
    import jupytext

    jupytext.write(jupytext.read(source), dest, fmt="ipynb")
    return dest


class WorldReadableDir:
    """A temporary directory the sandbox users can traverse (pytest's tmp_path is 0700)."""

    def __enter__(self) -> Path:
        self.path = Path(tempfile.mkdtemp(prefix="irl_lab_test_"))
        self.path.chmod(0o755)
        return self.path

    def __exit__(self, *exc) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def idle_sandbox_pids() -> list:
    """Live processes of sandbox users whose slot nobody holds (safe under pytest-xdist:
    a slot in use by another worker is skipped, not blamed)."""
    return SlotPool().idle_pids()
