"""Issue 16 items 1-8 and its "To build" parts, on a class folder built at test time from the solution
sources and mutants: identity, the exercises set, write-first printing, several notebooks, a hanging
example call, empty files, a mistyped secret file, spreadsheet injection, collusion and Canvas."""
from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading import gradebook, gradescope, intake, similarity
from irl_lab.grading.__main__ import main
from irl_lab.grading.reports import CheckResult, SubmissionResult

from ._support import EXERCISES, LIMITS, SECRET, SOLUTIONS, SUBMISSIONS, WorldReadableDir, notebook_from

E2, E4 = C.exercise("02_policy_value"), C.exercise("04_svm_analogy")
OCC = E2.function("occupancy_measure").points
CLI = [sys.executable, "-m", "irl_lab.grading"]
SOLUTION_MD = (SOLUTIONS / "02_policy_value.solution.md").read_text()
_OCC_BODY = re.compile(r"def occupancy_measure\(mdp, policy\):\n.*?### END SOLUTION\n", re.S)

# The student: one infinite loop in occupancy_measure, called by a top-level example cell.
HANGING_OCC = '''def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    d = mdp.initial.copy()
    while True:  # forgot the stopping rule
        d = mdp.initial + mdp.gamma * (mdp.policy_transitions(pi).T @ d)
    return d[:, None] * pi
'''
# A bespoke occupancy measure (not the reference's nor the solution's way) that dan writes and eve
# copies, renaming every name, the function's own included.
DAN_OCC = '''def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    d = np.zeros(mdp.n_states)
    step = mdp.initial.copy()
    for t in range(20000):
        d = d + step
        step = mdp.gamma * (P.T @ step)
        if np.abs(step).sum() < 1e-13:
            break
    return d[:, None] * pi
'''
EVE_OCC = '''def visits(m, pol):
    p = irl_lab.as_stochastic_policy(m, pol)
    T = m.policy_transitions(p).toarray()
    acc = np.zeros(m.n_states)
    cur = m.initial.copy()
    for k in range(20000):
        acc = acc + cur
        cur = m.gamma * (T.T @ cur)
        if np.abs(cur).sum() < 1e-13:
            break
    return acc[:, None] * p


def occupancy_measure(mdp, policy):
    return visits(mdp, policy)
'''


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_") and k != "CI"}
    env.update(extra)
    return env


_EMP_BODY = re.compile(r"def empirical_feature_expectations\(mdp, trajectories\):\n.*?### END SOLUTION\n", re.S)
# eve wrote this one herself: only the occupancy measure is shared with dan.
EVE_EMP = '''def empirical_feature_expectations(mdp, trajectories):
    seqs = trajectories.states if isinstance(trajectories, irl_lab.Trajectories) else [s for s, _ in trajectories]
    rows = [np.einsum("t,tk->k", mdp.gamma ** np.arange(len(s)), mdp.features[np.asarray(s)]) for s in seqs]
    return np.mean(rows, axis=0)
'''


def _solution_with_occ(code: str, dest: Path, emp: str = "") -> Path:
    md = _OCC_BODY.sub(lambda m: code, SOLUTION_MD, count=1)
    assert md != SOLUTION_MD
    if emp:
        md, n = _EMP_BODY.subn(lambda m: emp, md, count=1)
        assert n == 1
    src = dest.with_suffix(".md")
    src.write_text(md)
    notebook_from(src, dest)
    src.unlink()
    return dest


def build_class(d: Path) -> Path:
    """alice: both exercises set, plus an untouched copy of 02; bob: a wrong 02 (occupancy measure
    transposed); carol.ipynb: the 02 solution loose in the class folder; grace: exercise 1's notebook
    uploaded as 02_policy_value.ipynb; hank: one hanging example call; ivy: a 0-byte 02; dan and eve
    share one renamed function; =1+2 and @SUM(1+1): names a spreadsheet would evaluate; "o'brien, pat":
    the untouched notebook; zoë: a syntax error in the policy value's cell."""
    for who in ("alice", "bob", "grace", "hank", "ivy", "dan", "eve", "=1+2", "@SUM(1+1)", "o'brien, pat", "zoë"):
        (d / who).mkdir(parents=True)
    notebook_from(SOLUTIONS / "02_policy_value.solution.md", d / "alice" / "02_policy_value.ipynb")
    notebook_from(SOLUTIONS / "04_svm_analogy.solution.md", d / "alice" / "04_svm_analogy.ipynb")
    (d / "alice" / "02_policy_value-Copy1.ipynb").write_bytes((EXERCISES / "02_policy_value.ipynb").read_bytes())
    notebook_from(SUBMISSIONS / "wrong" / "occ_transposed.py", d / "bob" / "02_policy_value.ipynb")
    notebook_from(SOLUTIONS / "02_policy_value.solution.md", d / "carol.ipynb")
    (d / "grace" / "02_policy_value.ipynb").write_bytes((EXERCISES / "01_imitation_learning.ipynb").read_bytes())
    _solution_with_occ(HANGING_OCC, d / "hank" / "02_policy_value.ipynb")
    (d / "ivy" / "02_policy_value.ipynb").write_bytes(b"")
    _solution_with_occ(DAN_OCC, d / "dan" / "02_policy_value.ipynb")
    _solution_with_occ(EVE_OCC, d / "eve" / "02_policy_value.ipynb", emp=EVE_EMP)
    notebook_from(SUBMISSIONS / "wrong" / "value_wrong_sign.py", d / "=1+2" / "02_policy_value.ipynb")
    notebook_from(SUBMISSIONS / "wrong" / "occ_normalised.py", d / "@SUM(1+1)" / "02_policy_value.ipynb")
    (d / "o'brien, pat" / "02_policy_value.ipynb").write_bytes((EXERCISES / "02_policy_value.ipynb").read_bytes())
    md = SOLUTION_MD.replace("def policy_value(mdp, policy, *, theta):", "def policy_value(mdp, policy, *, theta)", 1)
    assert md != SOLUTION_MD
    (d / "zoë" / "src.md").write_text(md)
    notebook_from(d / "zoë" / "src.md", d / "zoë" / "02_policy_value.ipynb")
    (d / "zoë" / "src.md").unlink()
    return d


# Seconds per top-level cell and per graded call in these runs: generous, so that a correct
# notebook never loses a point to a loaded CI machine (two test workers on two cores); the
# hanging student still costs one STARTUP and then a CALL per later hanging cell and check.
STARTUP = 20.0
CALL = 8.0


@pytest.fixture(scope="module")
def graded():
    """The class graded once by the command line: (class folder, out dir, process)."""
    with WorldReadableDir() as root:
        klass = build_class(root / "class")
        out = root / "out"
        out.mkdir()
        proc = subprocess.run(CLI + ["grade", str(klass), "--jobs", "2", "--csv", str(out / "gb.csv"),
                                     "--feedback", str(out / "fb"), "--out", str(out / "r.json"),
                                     "--timeout", str(CALL), "--startup-timeout", str(STARTUP)],
                              capture_output=True, text=True, timeout=900,
                              env=_env(IRL_LAB_GRADING_SECRET=SECRET.decode()))
        assert proc.returncode == 0, proc.stderr
        yield klass, out, proc


def _rows(out: Path) -> dict:
    return {r["student"]: r for r in csv.DictReader((out / "gb.csv").read_text(encoding="utf-8-sig").splitlines())}


# -- 1. identity ------------------------------------------------------------------------------------
def test_1_each_student_is_the_folder_holding_the_submission_whatever_path_names_it(graded, tmp_path):
    klass, out, _ = graded
    keys = set(json.loads((out / "r.json").read_text())["submissions"])
    assert {"bob/02_policy_value.ipynb", "carol.ipynb", "alice/02_policy_value.ipynb",
            "alice/02_policy_value-Copy1.ipynb", "alice/04_svm_analogy.ipynb", "o'brien, pat/02_policy_value.ipynb",
            "zoë/02_policy_value.ipynb"} <= keys and len(keys) == 14
    rows = _rows(out)
    assert rows["o'brien, pat"][E2.name] == "0" and rows["zoë"][E2.name] == f"{E2.points - E2.function('policy_value').points:g}"
    assert (out / "fb" / "zoë.html").exists() and (out / "fb" / "o_brien_pat.html").exists()
    names = [e for e in C.exercises()]
    bob, carol = klass / "bob" / "02_policy_value.ipynb", klass / "carol.ipynb"
    for given in ([klass], [klass / "bob", klass / "carol.ipynb"], [klass / "bob", carol], [bob, carol]):
        nbs = intake.find_submissions(given)
        got = dict(zip(map(str, nbs), intake.identify(given, nbs, names)))
        assert got[str(bob)] == ("bob", "bob/02_policy_value.ipynb"), given
        assert got[str(carol)] == ("carol", "carol.ipynb"), given
    assert intake.identify([klass / "bob"], [bob], names) == [("bob", "bob/02_policy_value.ipynb")]
    # Two different notebooks that would land on one key are an error naming both, before any grading.
    other = tmp_path / "other"
    (other / "bob").mkdir(parents=True)
    (other / "bob" / "02_policy_value.ipynb").write_bytes(bob.read_bytes())
    with pytest.raises(intake.IdentityError, match="bob/02_policy_value.ipynb"):
        intake.identify([klass, other], intake.find_submissions([klass, other]), names)
    proc = subprocess.run(CLI + ["grade", str(klass / "bob"), str(other / "bob")], capture_output=True, text=True,
                          timeout=120, env=_env(IRL_LAB_GRADING_SECRET="x"))
    assert proc.returncode == 2 and str(bob) in proc.stderr and str(other / "bob") in proc.stderr
    assert "==" not in proc.stdout, "nothing graded"


# -- 2. the exercises set ------------------------------------------------------------------------------
def test_2_a_notebook_of_another_exercise_warns_and_changes_no_one_elses_columns(graded):
    klass, out, proc = graded
    header = (out / "gb.csv").read_text(encoding="utf-8-sig").splitlines()[0].split(",")
    assert header == ["student", E2.name, E4.name, "total", "copied_code", "similar_to", "warnings"]
    rows = _rows(out)
    subs = json.loads((out / "r.json").read_text())["submissions"]
    lost = [(k, t["name"], t.get("output", "")[:300]) for k, v in subs.items() if k.startswith("alice/")
            and "Copy1" not in k for t in v["tests"] if t.get("score") != t.get("max_score")]
    assert rows["alice"]["total"] == f"{E2.points + E4.points:g}", lost
    alice = (out / "fb" / "alice.html").read_text()
    assert f"Total: {E2.points + E4.points:g} / {E2.points + E4.points:g} points" in alice
    assert "01_imitation_learning" not in alice
    assert rows["grace"][E2.name] == "0" and "01_imitation_learning" in rows["grace"]["warnings"]
    assert "Did you upload the wrong notebook?" in (out / "fb" / "grace.html").read_text()
    assert "<h2>Warnings</h2>" in (out / "fb" / "grace.html").read_text()
    assert "WARNING: grace/02_policy_value.ipynb: this notebook is exercise 01_imitation_learning" in proc.stdout
    assert all(r["warnings"] == "" for s, r in rows.items() if s != "grace")


def test_2_an_exercise_outside_the_set_is_not_graded_and_the_set_can_be_given(tmp_path):
    nb = tmp_path / "x" / "05_max_margin_irl.ipynb"
    nb.parent.mkdir()
    nb.write_bytes((EXERCISES / "05_max_margin_irl.ipynb").read_bytes())
    from irl_lab.grading.runner import grade_paths

    (res,) = grade_paths([nb], secret=SECRET, assigned=[E2.name], limits=LIMITS)
    assert res.checks == [] and "not among the exercises set (02_policy_value)" in res.warnings[0]
    book = gradebook.Gradebook([res], ["x"], exercises=[E2.name])
    assert book.header() == ["student", E2.name, "total", "copied_code", "similar_to", "warnings"]
    assert book.rows()[0][1:3] == ["", "0"]
    with pytest.raises(ValueError, match="99_nothing"):
        grade_paths([nb], secret=SECRET, assigned=["99_nothing"])
    cfg = tmp_path / "course.toml"
    cfg.write_text('[assignment]\nexercises = ["02_policy_value", "99_nothing"]\n')
    assert main(["grade", str(nb), "--config", str(cfg), "--practice"]) == 2


# -- 3. write first, print after ---------------------------------------------------------------------
def test_3_a_closed_pipe_ends_printing_quietly_with_every_file_in_place(graded, tmp_path):
    klass, _, _ = graded
    out = tmp_path
    p = subprocess.Popen(CLI + ["grade", str(klass / "alice"), str(klass / "bob"), "--csv", str(out / "gb.csv"),
                                "--feedback", str(out / "fb"), "--out", str(out / "r.json"), "--quiet",
                                "--jobs", "2", "--timeout", str(LIMITS.call_timeout)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(IRL_LAB_GRADING_SECRET=SECRET.decode()))
    first = p.stdout.readline()  # `| head -1`
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=600) == 0, err
    assert first.startswith(b"== ") and "Traceback" not in err and "BrokenPipe" not in err
    assert sorted(json.loads((out / "r.json").read_text())["submissions"]) == [
        "alice/02_policy_value-Copy1.ipynb", "alice/02_policy_value.ipynb", "alice/04_svm_analogy.ipynb",
        "bob/02_policy_value.ipynb"]
    assert sorted(x.name for x in (out / "fb").iterdir()) == ["alice.html", "bob.html"]
    assert [r["student"] for r in csv.DictReader((out / "gb.csv").read_text(encoding="utf-8-sig").splitlines())] == [
        "alice", "bob"]


# -- 4. one rule for several notebooks ---------------------------------------------------------------------
def test_4_the_best_notebook_counts_locally_and_on_gradescope_and_the_others_are_named(graded, tmp_path):
    klass, out, _ = graded
    assert _rows(out)["alice"][E2.name] == f"{E2.points:g}"
    page = (out / "fb" / "alice.html").read_text()
    assert "<code>alice/02_policy_value.ipynb</code> counts" in page and "02_policy_value-Copy1.ipynb" in page
    with WorldReadableDir() as root:
        sub = root / "submission"
        sub.mkdir()
        for f in ("02_policy_value.ipynb", "02_policy_value-Copy1.ipynb"):
            (sub / f).write_bytes((klass / "alice" / f).read_bytes())
        res = gradescope.grade_submission(sub, E2.name, SECRET, limits=LIMITS)
    assert res.score == E2.points and res.submission == "02_policy_value.ipynb"
    assert "02_policy_value.ipynb (14 / 14); not counted: 02_policy_value-Copy1.ipynb (0 / 14)" in res.notes[0]
    # Ties go to the notebook named after the exercise, then by name: the same in both places.
    a, b = SubmissionResult("x/02_policy_value-Copy1.ipynb", E2.name), SubmissionResult("x/02_policy_value.ipynb", E2.name)
    assert gradebook.best_of([a, b]) is b and gradebook.best_of([b, a]) is b


def test_4_several_notebooks_of_one_student_are_tries_at_the_same_hidden_cases(tmp_path, monkeypatch):
    """Hostile: five whitespace variants of one notebook must not be five draws of hidden cases
    (best-of would reward a function that is right only by luck)."""
    from irl_lab.grading import runner

    a, b = tmp_path / "02_policy_value.ipynb", tmp_path / "02_policy_value-2.ipynb"
    notebook_from(SOLUTIONS / "02_policy_value.solution.md", a)
    b.write_text(a.read_text().replace("import numpy as np", "import numpy as np  # try 2", 1))
    assert runner.submission_digest(runner.load_cells(a)[0]) != runner.submission_digest(runner.load_cells(b)[0])
    seen: dict = {}
    real = runner.X.hidden_cases

    def spy(ex, fn, title, secret, *, submission=""):
        seen.setdefault(submission, set()).add(fn)
        return real(ex, fn, title, secret, submission=submission)

    monkeypatch.setattr(runner.X, "hidden_cases", spy)
    one = runner.grade_paths([a, b], secret=SECRET, limits=LIMITS, jobs=2, students=["s", "s"])
    assert len(seen) == 1 and [r.score for r in one] == [E2.points, E2.points]
    seen.clear()
    runner.grade_paths([a, b], secret=SECRET, limits=LIMITS, jobs=2, students=["s", "t"])
    assert len(seen) == 2, "two students' notebooks keep their own cases"
    assert runner.group_digest(["b", "a"]) == runner.group_digest(["a", "b"]) != runner.group_digest(["a"]) == "a"


# -- 5. a hanging example call costs only its function ----------------------------------------------------
def test_5_a_hanging_top_level_cell_is_skipped_and_the_other_functions_are_graded(graded):
    klass, out, _ = graded
    assert _rows(out)["hank"][E2.name] == f"{E2.points - OCC:g}"
    res = json.loads((out / "r.json").read_text())["submissions"]["hank/02_policy_value.ipynb"]
    for t in res["tests"]:
        assert (t["score"] == t["max_score"]) == (not t["name"].startswith("occupancy_measure")), t
    assert re.search(rf"code cell \d+ \(which begins `with keep_going\(\):`\) did not finish within {STARTUP:g} s",
                     res["output"]), res["output"]
    assert "skipped it and ran the rest of your notebook" in res["output"]
    # The later example cells call the same function: each costs a graded call's time, not the full limit.
    assert f"did not finish within {CALL:g} s" in res["output"], res["output"]
    assert res["output"].count(f"did not finish within {STARTUP:g} s") == 1, res["output"]
    assert "skipped it" in (out / "fb" / "hank.html").read_text()


def test_5_each_top_level_cell_has_its_own_time_limit_within_the_submission_budget():
    from irl_lab.grading.sandbox import Cell, Limits, Session

    slow = [Cell(1, "import time\ndef f():\n    return 1\n")] + [Cell(i, "time.sleep(0.8)\n") for i in (2, 3, 4)]
    with Session(slow, functions=["f"], limits=Limits(call_timeout=1, startup_timeout=1.6)) as s:
        rep = s.start()
    assert rep.ok, rep.failure  # 2.4 s of top level, no cell over 1.6 s
    with Session(slow, functions=["f"], limits=Limits(call_timeout=1, startup_timeout=1.6,
                                                      submission_seconds=1.5)) as s:
        rep = s.start()
    assert not rep.ok and rep.timed_out, "the submission's budget still bounds the whole top level"
    assert "used up the time left of this submission's budget (1.5 s)" in rep.failure


# -- 6. empty, unreadable, mistyped ---------------------------------------------------------------------------
def test_6_an_empty_file_gets_one_line_and_the_same_score_locally_and_on_gradescope(graded, tmp_path):
    klass, out, _ = graded
    assert _rows(out)["ivy"][E2.name] == "0"
    local = json.loads((out / "r.json").read_text())["submissions"]["ivy/02_policy_value.ipynb"]
    assert local["extra_data"]["max_score"] == E2.points
    msg = local["tests"][0]["output"]
    assert "the file is empty" in msg and "\n" not in msg and "JSONDecodeError" not in msg
    sub = tmp_path / "submission"
    sub.mkdir()
    (sub / "02_policy_value.ipynb").write_bytes(b"")
    gs = gradescope.grade_submission(sub, E2.name, SECRET, limits=LIMITS)
    assert (gs.score, gs.max_score) == (local["score"], local["extra_data"]["max_score"]) == (0, E2.points)
    assert gs.checks[0].output == msg
    for content, says in ((b"%PDF-1.4 ...", "it looks like a PDF"), (b"{\"cells\": [", "not valid JSON"),
                          (b"\xff\xfe\x00", "not UTF-8")):
        (sub / "02_policy_value.ipynb").write_bytes(content)
        with pytest.raises(intake.NotebookError, match=says) as e:
            intake.load_cells(sub / "02_policy_value.ipynb")
        assert "\n" not in str(e.value)


# -- 7. a mistyped secret-file path ----------------------------------------------------------------------------
def test_7_a_missing_secret_file_is_exit_2_with_its_path(tmp_path, monkeypatch, capsys):
    nb = tmp_path / "02_policy_value.ipynb"
    nb.write_bytes((EXERCISES / "02_policy_value.ipynb").read_bytes())
    monkeypatch.delenv("IRL_LAB_GRADING_SECRET", raising=False)
    monkeypatch.setenv("IRL_LAB_GRADING_SECRET_FILE", str(tmp_path / "nonexistent"))
    assert main(["grade", str(nb)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "nonexistent") in err and "No such file" in err and "Traceback" not in err


# -- 8. spreadsheet injection ---------------------------------------------------------------------------------
def test_8_csv_cells_that_start_a_formula_are_escaped(graded):
    _, out, _ = graded
    rows = _rows(out)
    assert "'=1+2" in rows and "'@SUM(1+1)" in rows and "=1+2" not in rows
    for c in ("=x", "+x", "-x", "@x", "\tx", "\rx"):
        assert gradebook.csv_cell(c) == "'" + c
    assert gradebook.csv_cell("alice") == "alice" and gradebook.csv_cell("1.5") == "1.5"


# -- collusion ---------------------------------------------------------------------------------------------
def test_collusion_names_the_pair_sharing_one_renamed_function_never_in_scores_or_student_views(graded):
    klass, out, proc = graded
    rows = _rows(out)
    assert "eve (02_policy_value: occupancy_measure ~ visits" in rows["dan"]["similar_to"]
    assert "dan (02_policy_value: visits ~ occupancy_measure" in rows["eve"]["similar_to"]
    assert rows["dan"][E2.name] == rows["eve"][E2.name] == f"{E2.points:g}", "never in the score"
    pairs = list(csv.DictReader((out / "collusion.csv").read_text(encoding="utf-8-sig").splitlines()))
    de = [p for p in pairs if {p["student_a"], p["student_b"]} == {"dan", "eve"}]
    assert [(p["function_a"], p["function_b"]) for p in de] == [("occupancy_measure", "visits")]
    assert "SIMILAR (for the instructor): dan's occupancy_measure" in proc.stdout
    for who in ("dan", "eve"):
        assert "visits ~" not in (out / "fb" / f"{who}.html").read_text()
        assert "similar" not in (out / "fb" / f"{who}.html").read_text().lower()
    r = json.loads((out / "r.json").read_text())["submissions"]["dan/02_policy_value.ipynb"]
    assert "eve" not in json.dumps(r)


def test_collusion_reports_exactly_the_shared_function(tmp_path):
    subs = []
    for who, code in (("dan", DAN_OCC), ("eve", EVE_OCC), ("frank", None)):
        nb = tmp_path / f"{who}.ipynb"
        if code is None:
            notebook_from(SOLUTIONS / "02_policy_value.solution.md", nb)
        else:
            _solution_with_occ(code, nb, emp=EVE_EMP if who == "eve" else "")
        cells, _ = intake.load_cells(nb)
        subs.append((who, nb.name, E2.name, cells))
    pairs = similarity.collusion(subs, {E2.name: similarity.common_streams(E2)})
    assert [(p.student_a, p.function_a, p.student_b, p.function_b) for p in pairs if "frank" not in
            (p.student_a, p.student_b)] == [("dan", "occupancy_measure", "eve", "visits")]
    assert all(p.function_a != "occupancy_measure" or p.student_b != "frank" for p in pairs)
    assert similarity.collusion(subs[:1]) == []


# -- Canvas ------------------------------------------------------------------------------------------------
def test_canvas_layout_takes_ids_from_the_roster(tmp_path, graded):
    def res(name, ex, score):
        r = SubmissionResult(name, ex.name)
        r.checks = [CheckResult(f.name, c.title, c.points, c.points * score, "") for f in ex.functions
                    for c in f.checks]
        return r

    results = [res("alice/02_policy_value.ipynb", E2, 1), res("alice/04_svm_analogy.ipynb", E4, 0),
               res("=bob/02_policy_value.ipynb", E2, 1)]
    book = gradebook.Gradebook(results, ["alice", "alice", "=bob"], exercises=[E2.name, E4.name])
    roster = tmp_path / "roster.csv"
    roster.write_text("Student,ID,SIS User ID,SIS Login ID,Section\n    Points Possible,,,,\n"
                      "\"Liddell, Alice\",101,S-1,alice,Sec A\n\"=HYPERLINK(1)\",102,S-2,=bob,Sec B\n"
                      "Nobody,103,S-3,nobody,Sec A\n", encoding="utf-8")
    out = tmp_path / "canvas.csv"
    gradebook.write_canvas_csv(book, out, gradebook.read_roster(roster))
    rows = list(csv.reader(out.read_text().splitlines()))
    assert rows[0] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", E2.name, E4.name]
    assert rows[1] == ["Points Possible", "", "", "", "", f"{E2.points:g}", f"{E4.points:g}"]
    assert rows[2:] == [["'=HYPERLINK(1)", "102", "S-2", "'=bob", "Sec B", f"{E2.points:g}", ""],
                        ["Liddell, Alice", "101", "S-1", "alice", "Sec A", f"{E2.points:g}", "0"]]
    with pytest.raises(ValueError, match="not on the roster: =bob"):
        gradebook.write_canvas_csv(book, out, {"alice": {}})
    bad = tmp_path / "bad.csv"
    bad.write_text("Name,ID\nx,1\n")
    with pytest.raises(ValueError, match="lacks the column"):
        gradebook.read_roster(bad)
    # The command line checks the roster before grading anything.
    klass, _, _ = graded
    proc = subprocess.run(CLI + ["grade", str(klass / "bob"), "--csv", str(tmp_path / "c.csv"), "--csv-format",
                                 "canvas", "--roster", str(roster)], capture_output=True, text=True, timeout=120,
                          env=_env(IRL_LAB_GRADING_SECRET="x"))
    assert proc.returncode == 2 and "not on the roster" in proc.stderr and "bob" in proc.stderr


# -- issue 18 item 3: runner.py split; the CLI imports the I/O module, never the reverse ----------------------
def _imports(module: str) -> set:
    """Modules of irl_lab.grading a module imports, counting imports inside functions."""
    import ast

    import irl_lab.grading as G

    path = Path(G.__file__).parent / f"{module}.py"
    out = set()
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.ImportFrom) and n.level == 1:
            out |= {n.module} if n.module else {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom) and (n.module or "").startswith("irl_lab.grading."):
            out.add(n.module.split(".")[2])
    return {m.split(".")[0] for m in out}


def test_runner_is_split_and_the_layers_point_down():
    from irl_lab.grading import host, intake, reports, runner

    low = {"host": set(), "reports": set(), "intake": {"sandbox", "exercises"}}
    for mod, allowed in low.items():
        assert _imports(mod) <= allowed, (mod, _imports(mod))
    for mod in ("gradebook", "gradescope", "runner", "similarity", "host", "reports", "intake"):
        assert "__main__" not in _imports(mod), mod
    assert not ({"runner", "gradebook", "gradescope"} & (_imports("host") | _imports("reports")))
    assert runner.write_atomic is host.write_atomic and runner.load_cells is intake.load_cells
    assert runner.results_json is reports.results_json and runner.format_table is reports.format_table
    for name in ("grade_paths", "grade_notebook", "results_json", "format_table", "dumps", "CheckResult",
                 "SubmissionResult", "find_submissions", "load_cells", "submission_digest", "NotebookError"):
        assert hasattr(runner, name), name
    assert not hasattr(runner, "gradebook_csv")
    with pytest.raises(ValueError, match="limit"):
        host.bound_memory(0)
