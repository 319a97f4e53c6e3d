"""The command line: grade a folder (tables, JSON, CSV, progress), assign, list."""
from __future__ import annotations

import csv
import io
import json

import pytest
import os
import subprocess
import sys

from irl_lab.grading import checks as C
from irl_lab.grading import runner
from irl_lab.grading.__main__ import main

from ._support import EXERCISE, LIMITS, SOLUTION, STUDENT, SUBMISSIONS, comparable, grade, notebook_from

CLI = [sys.executable, "-m", "irl_lab.grading"]


@pytest.fixture(autouse=True)
def _secret(monkeypatch):
    monkeypatch.setenv("IRL_LAB_GRADING_SECRET", "cli-tests-secret")



def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_") and k != "CI"}
    env.update(extra)
    return env


def test_grade_a_folder_writes_tables_json_and_csv_and_matches_in_process_grading(tmp_path):
    folder = tmp_path / "submissions"
    folder.mkdir()
    notebook_from(SOLUTION, folder / "alice.ipynb")
    notebook_from(SUBMISSIONS / "wrong" / "occ_transposed.py", folder / "bob.ipynb")
    (folder / "carol.ipynb").write_bytes(STUDENT.read_bytes())
    out, gb = tmp_path / "results.json", tmp_path / "gradebook.csv"
    secret = "cli-secret"
    proc = subprocess.run(CLI + ["grade", str(folder), "--exercise", EXERCISE, "--out", str(out), "--csv", str(gb),
                                 "--jobs", "2", "--timeout", str(LIMITS.call_timeout)],
                          env=_env(IRL_LAB_GRADING_SECRET=secret), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr, "no rewritten progress line when stderr is not a terminal"
    progress = [ln for ln in proc.stderr.splitlines() if ln.startswith("[")]
    assert len(progress) == 3 and progress[-1].startswith("[3/3] "), proc.stderr
    for name in ("alice.ipynb", "bob.ipynb", "carol.ipynb"):
        assert f"== {name} [{EXERCISE}]" in proc.stdout
    ex = C.exercise(EXERCISE)
    full, occ = ex.points, ex.function("occupancy_measure").points  # bob's occupancy measure is transposed
    obj = json.loads(out.read_text())
    assert {k: v["score"] for k, v in obj["submissions"].items()} == {
        "alice.ipynb": full, "bob.ipynb": full - occ, "carol.ipynb": 0}
    rows = list(csv.DictReader(gb.open(encoding="utf-8-sig")))
    assert [r["student"] for r in rows] == ["alice", "bob", "carol"]
    assert [r[EXERCISE] for r in rows] == [f"{full:g}", f"{full - occ:g}", "0"]
    assert [r["total"] for r in rows] == [r[EXERCISE] for r in rows]
    # The same secret in another process gives the same results (timings aside).
    again = grade(sorted(folder.iterdir()), secret=secret.encode(), names=["alice.ipynb", "bob.ipynb", "carol.ipynb"])
    mine = {"submissions": {r.submission: runner.results_json(r) for r in again}}
    assert comparable(mine) == comparable(obj)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_grade_shows_progress_on_a_terminal_and_writes_gradescope_json_for_one_notebook(tmp_path, monkeypatch, capsys):
    nb = notebook_from(SUBMISSIONS / "wrong" / "value_wrong_sign.py", tmp_path / "dave.ipynb")
    out = tmp_path / "one.json"
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    monkeypatch.delenv("CI", raising=False)
    code = main(["grade", str(nb), "--exercise", EXERCISE, "--out", str(out), "--timeout", "5"])
    assert code == 0
    assert "[1/1] graded, 1 below full marks, 0 with crashes/timeouts/errors" in term.getvalue()
    assert "policy_value: random MDPs and rewards" in capsys.readouterr().out
    obj = json.loads(out.read_text())
    ex = C.exercise(EXERCISE)
    assert obj["score"] == ex.points - ex.function("policy_value").points and "tests" in obj
    monkeypatch.setenv("CI", "true")
    term.seek(0)
    term.truncate()
    assert main(["grade", str(nb), "--exercise", EXERCISE]) == 0
    log = term.getvalue()
    assert "\r" not in log and log.startswith("[1/1] ") and "dave.ipynb [02_policy_value]: " in log, "a plain line per submission in CI logs"
    term.seek(0)
    term.truncate()
    assert main(["grade", str(nb), "--exercise", EXERCISE, "--quiet"]) == 0
    assert term.getvalue() == ""


def test_assign_check_list_and_usage_errors(tmp_path, capsys):
    assert main(["assign", "--check"]) == 0
    assert main(["list"]) == 0
    listing = capsys.readouterr().out
    assert "occupancy_measure" in listing and "its irl_lab holds: MDP" in listing
    occ = next(ln for ln in listing.splitlines() if ln.strip().startswith("occupancy_measure "))
    assert "state_values" not in occ and "PolicyEvaluator" not in occ
    assert main(["grade", str(tmp_path / "nope.ipynb")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["gradescope", "99_nothing", "-o", str(tmp_path / "x.zip")]) == 2
    assert "unknown exercise" in capsys.readouterr().err
    garbage = tmp_path / "g.ipynb"
    garbage.write_text("[]")
    assert main(["grade", str(garbage), "--exercise", EXERCISE]) == 0
    assert "could not read" in capsys.readouterr().out
