"""A class folder (one folder per student) grades into one CSV row and one feedback page per
student; totals come from the registry; a notebook of another exercise is told so."""
from __future__ import annotations

import csv
import os
import subprocess
import sys

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading import gradebook, intake

from ._support import EXERCISES, LIMITS, SOLUTIONS, SECRET, SUBMISSIONS, WorldReadableDir, grade, notebook_from

def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_") and k != "CI"}
    env.update(extra)
    return env


E2, E5 = C.exercise("02_policy_value"), C.exercise("05_max_margin_irl")


@pytest.fixture(scope="module")
def klass():
    """alice: both solutions; bob: a wrong 02 only; zoë: the empty 02 student notebook and a
    top-level error whose message is HTML; carol.ipynb: directly in the class folder."""
    with WorldReadableDir() as root:
        d = root / "class"
        for who in ("alice", "bob", "zoë"):
            (d / who).mkdir(parents=True)
        notebook_from(SOLUTIONS / "02_policy_value.solution.md", d / "alice" / "02_policy_value.ipynb")
        notebook_from(SOLUTIONS / "05_max_margin_irl.solution.md", d / "alice" / "05_max_margin_irl.ipynb")
        notebook_from(SUBMISSIONS / "wrong" / "occ_transposed.py", d / "bob" / "02_policy_value.ipynb")
        nb = (EXERCISES / "02_policy_value.ipynb").read_text()
        nb = nb.replace('"import numpy as np\\n",', '"import numpy as np\\n",\n    "raise ValueError(\\"<script>alert(1)</script>\\")\\n",', 1)
        assert "<script>" in nb
        (d / "zoë" / "02_policy_value.ipynb").write_text(nb)
        notebook_from(SOLUTIONS / "02_policy_value.solution.md", d / "carol.ipynb")
        yield d


def test_class_folder_grades_into_one_row_and_one_feedback_page_per_student(klass, tmp_path):
    gb_csv, fb = tmp_path / "gradebook.csv", tmp_path / "feedback"
    proc = subprocess.run([sys.executable, "-m", "irl_lab.grading", "grade", str(klass), "--jobs", "2",
                           "--csv", str(gb_csv), "--per-function", "--feedback", str(fb),
                           "--timeout", str(LIMITS.call_timeout)],
                          capture_output=True, text=True, timeout=600, env=_env(IRL_LAB_GRADING_SECRET=SECRET.decode()))
    assert proc.returncode == 0, proc.stderr
    # Progress when piped: one line per finished submission.
    assert sum(ln.startswith("[") for ln in proc.stderr.splitlines()) == 5, proc.stderr
    raw = gb_csv.read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf"), "UTF-8 with a byte-order mark, for Excel"
    header = raw[3:].split(b"\r\n", 1)[0].decode("ascii")  # ASCII headers
    fn_cols = [f"{e.name}.{f.name}" for e in (E2, E5) for f in e.functions]
    assert header.split(",") == ["student", E2.name, *fn_cols[:len(E2.functions)], E5.name,
                                 *fn_cols[len(E2.functions):], "total", "copied_code", "similar_to", "warnings"]
    rows = {r["student"]: r for r in csv.DictReader(raw.decode("utf-8-sig").splitlines())}
    assert sorted(rows) == ["alice", "bob", "carol", "zoë"]
    occ = E2.function("occupancy_measure").points
    assert rows["alice"][E2.name] == f"{E2.points:g}" and rows["alice"][E5.name] == f"{E5.points:g}"
    assert rows["alice"]["total"] == f"{E2.points + E5.points:g}"
    assert rows["bob"][E2.name] == f"{E2.points - occ:g}" and rows["bob"][E5.name] == "", "not submitted"
    assert rows["bob"][f"{E2.name}.occupancy_measure"] == "0"
    assert rows["bob"][f"{E2.name}.policy_value"] == f"{E2.function('policy_value').points:g}"
    assert rows["bob"]["total"] == f"{E2.points - occ:g}" and rows["zoë"]["total"] == "0"
    assert rows["carol"][E2.name] == f"{E2.points:g}"
    for r in rows.values():  # the per-function columns add up to the exercise's
        for e in (E2, E5):
            if r[e.name]:
                assert sum(float(r[f"{e.name}.{f.name}"]) for f in e.functions) == float(r[e.name])
    pages = sorted(p.name for p in fb.iterdir())
    assert pages == ["alice.html", "bob.html", "carol.html", "zoë.html"]
    bob = (fb / "bob.html").read_text()
    for f in E2.functions:
        for c in f.checks:
            assert c.title in bob
    assert "Not submitted" in bob and f"{E2.points - occ:g} / {E2.points:g} points" in bob
    zoe = (fb / "zoë.html").read_text()
    assert "not implemented yet" in zoe and "&lt;script&gt;" in zoe and "<script>" not in zoe


def test_a_notebook_of_another_exercise_is_told_so(tmp_path):
    nb = tmp_path / "my_upload.ipynb"
    nb.write_bytes((EXERCISES / "05_max_margin_irl.ipynb").read_bytes())
    res = grade([nb], exercise=E2.name)[0]
    assert res.score == 0 and len(res.checks) == sum(len(f.checks) for f in E2.functions)
    msg = res.checks[0].output
    assert "this notebook is exercise 05_max_margin_irl" in msg and "Did you upload the wrong notebook?" in msg
    assert "not defined" not in msg


def test_code_copied_into_another_exercises_notebook_is_still_graded():
    sources = ["def occupancy_measure(mdp, policy):\n    pass\n"]
    assert intake.wrong_exercise_message(sources, "05_max_margin_irl", E2) is None
    assert intake.wrong_exercise_message(["x = 1"], E2.name, E2) is None
    assert intake.wrong_exercise_message(["x = 1"], None, E2) is None
    assert "exercise 05_max_margin_irl" in intake.wrong_exercise_message(["x = 1"], "05_max_margin_irl", E2)


def test_students_and_best_of_several_notebooks():
    assert intake.student_of("alice/02_policy_value.ipynb") == "alice"
    assert intake.student_of("alice/week2/try.ipynb") == "alice"
    assert intake.student_of("bob.ipynb") == "bob"
    from pathlib import Path

    names = [E2.name, E5.name]
    assert intake.student_for(Path("/c/alice/x/02.ipynb"), [Path("/")], names) == "c"
    assert intake.student_for(Path("/c/alice/02_policy_value.ipynb"), [], names) == "alice"
    assert intake.student_for(Path("/c/alice/my_work.ipynb"), [], names) == "my_work"
    from irl_lab.grading.runner import CheckResult, SubmissionResult

    def res(name, score):
        r = SubmissionResult(name, E2.name)
        r.checks = [CheckResult(f.name, c.title, c.points, c.points if score else 0.0, "") for f in E2.functions
                    for c in f.checks]
        return r

    book = gradebook.Gradebook([res("alice/a.ipynb", 0), res("alice/b.ipynb", 1)])
    assert book.total("alice") == E2.points and book.best("alice", E2.name).submission == "alice/b.ipynb"
    assert "this one counts" in gradebook.feedback_html(book, "alice")
