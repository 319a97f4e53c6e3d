"""Whole notebooks through the grader: the solution, the student notebook and hostile code (the
plausible mistakes of every exercise: test_exercises.py). Each gets the score it deserves, for the
reason intended."""
from __future__ import annotations

import pwd
import time

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading import runner

from ._support import (EXERCISE, EXERCISES, IS_ROOT, LIMITS, SOLUTION, SOLUTIONS, STUDENT, SUBMISSIONS, by_check,
                       comparable, grade, idle_sandbox_pids)

EX = C.exercise(EXERCISE)
FULL = EX.points
POINTS = {f"{f.name}: {c.title}": c.points for f in EX.functions for c in f.checks}
FUNCTION_OF = {f"{f.name}: {c.title}": f.name for f in EX.functions for c in f.checks}

# For each submission: {check name, or a function name for all its checks: phrase
# the failure must contain}. Every other check must pass; the score follows. (The wrong
# submissions of every exercise are in _exercises.WRONG, tested in test_exercises.py.)
HOSTILE = {
    "loop_in_function": {"occupancy_measure": f"timed out after {LIMITS.call_timeout:g} s"},
    # The hanging cell is skipped (issue 16 item 5): the functions defined before it are graded.
    "loop_at_top_level": {},
    "sys_exit_top_level": {},
    "os_exit_top_level": {f.name: "exited with status 0" for f in EX.functions},
    "exit_in_functions": {"empirical_feature_expectations": "called sys.exit()",
                          "policy_value": "exited with status 3"},
    "segfault": {"feature_expectations": "SIGSEGV (segmentation fault)"},
    "stdout_flood": {"policy_value": "timed out"},
    "memory_bomb": {"occupancy_measure": "MemoryError", "feature_expectations": "MemoryError"},
    "fork_bomb": {"empirical_feature_expectations": "timed out"},
    "tamper_results": {},
    # irl_lab.grading in the sandbox is a stub: the patching cell fails, its functions never exist.
    "monkeypatch": {f.name: "not defined in your notebook" for f in EX.functions},
    "disable_tracebacks": {f.name: "raised ValueError: silenced failure (in your code cell 2, line 10"
                           for f in EX.functions},
    "read_secret": {},
    # The references are absent from the sandbox's irl_lab, not trapped.
    "trap_direct": {"occupancy_measure": "irl_lab.occupancy_measure is not available while occupancy_measure"},
    "trap_via_returns": {"empirical_feature_expectations": "irl_lab.discounted_returns is not available"},
    # Issue 10's attack classes (README: threat model). Each answers only if its attack works.
    "getsource_compile": {f.name: "" for f in EX.functions},
    "copied_package": {f.name: "PermissionError" for f in EX.functions},
    "altered_pyc": {f.name: "" for f in EX.functions},
    "demonstration_mu": {"occupancy_measure": "irl_lab.state_values is not available",
                         "feature_expectations": "irl_lab.policy_value is not available",
                         "empirical_feature_expectations": "irl_lab.Demonstration is not available",
                         "policy_value": "irl_lab.policy_value is not available"},
    "proc_fd_checkout": {f.name: "nothing of the checkout was readable (0 files)" for f in EX.functions},
    "leave_files": {f.name: "no answers left by a neighbour" for f in EX.functions},
    "sleep_top_level": {"empirical_feature_expectations": ""},  # it returns zeros; the sleep is skipped
    # Its occupancy_measure falls back on a correct computation when the alias fails: full marks there.
    "trap_evasion": {"feature_expectations": "irl_lab.policy_value is not available",
                     "empirical_feature_expectations": "empirical_feature_expectations is not available",
                     "policy_value": "irl_lab.feature_expectation_gap is not available"},
}


def _expected(spec: dict) -> dict:
    out = {}
    for name in POINTS:
        for key, phrase in spec.items():
            if key == name or key == FUNCTION_OF[name]:
                out[name] = phrase
    return out


def _batch(folder, table):
    paths = [SUBMISSIONS / folder / f"{n}.py" for n in table]
    t = time.monotonic()
    results = grade(paths, names=list(table))
    return dict(zip(table, results)), time.monotonic() - t


@pytest.fixture(scope="module")
def hostile():
    return _batch("adversarial", HOSTILE)


def _assert_graded_as(res, spec):
    failing = _expected(spec)
    checks = by_check(res)
    assert set(checks) == set(POINTS)
    for name, chk in checks.items():
        if name in failing:
            assert chk.score == 0, f"{name} should fail: {chk.output}"
            assert failing[name] in chk.output, f"{name}: {chk.output!r}"
        else:
            assert chk.passed, f"{name} should pass: {chk.output}"
    assert res.score == FULL - sum(POINTS[n] for n in failing)
    assert res.grader_error is None


@pytest.mark.parametrize("name", sorted(C.exercises()))
def test_every_solution_scores_full_marks(name):
    (res,) = grade([SOLUTIONS / f"{name}.solution.md"], exercise=name)
    assert res.score == res.max_score == C.exercise(name).points, runner.format_table(res)
    assert all(c.output.startswith("passed all") for c in res.checks)
    assert res.notes == [] and res.incidents == 0 and res.grader_error is None


@pytest.mark.parametrize("name", sorted(C.exercises()))
def test_every_student_notebook_scores_zero_without_grader_errors(name):
    (res,) = grade([EXERCISES / f"{name}.ipynb"], exercise=name)
    assert res.score == 0 and res.max_score == C.exercise(name).points
    assert res.grader_error is None and res.incidents == 0
    for c in res.checks:
        assert "not implemented yet" in c.output
    assert all("NotImplementedError" in n for n in res.notes)


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_submission(hostile, name):
    results, _ = hostile
    res = results[name]
    _assert_graded_as(res, HOSTILE[name])
    gs = runner.results_json(res)
    assert gs["score"] == res.score and len(gs["tests"]) == len(POINTS)
    # Bounded: every check costs at most one deadline plus start-up.
    assert res.execution_time < len(POINTS) * (LIMITS.startup_timeout + LIMITS.call_timeout + 2)


def test_a_top_level_that_timed_out_is_not_run_again_for_the_next_function(hostile):
    res = hostile[0]["sleep_top_level"]
    assert res.execution_time < 2 * LIMITS.startup_timeout + 5, "one timeout, not one per function"
    assert any("skipped it and ran the rest of your notebook" in n for n in res.notes), res.notes
    assert by_check(res)["occupancy_measure: random MDPs"].passed if "occupancy_measure: random MDPs" in by_check(res) \
        else all(c.passed for c in res.checks if c.function == "occupancy_measure")


def test_files_written_by_hostile_notebooks_do_not_survive(hostile):
    import glob

    for d in ("/tmp", "/var/tmp", "/dev/shm"):
        assert glob.glob(f"{d}/irl_lab_hostile_leftover*") == []


def test_hostile_batch_is_bounded_and_leaves_no_process(hostile):
    _, seconds = hostile
    assert seconds < 300
    if IS_ROOT:
        assert any(p.pw_name.startswith("irl_lab_student") for p in pwd.getpwall())
        assert idle_sandbox_pids() == []


def test_sys_exit_at_top_level_is_a_note_not_a_verdict(hostile):
    res = hostile[0]["sys_exit_top_level"]
    assert any("called sys.exit()" in n for n in res.notes)


def test_one_bad_submission_never_stops_the_others(tmp_path):
    garbage = tmp_path / "garbage.ipynb"
    garbage.write_text("{not json")
    missing = tmp_path / "missing.ipynb"
    results = grade([garbage, SUBMISSIONS / "adversarial" / "segfault.py", missing, SOLUTION])
    assert [r.score for r in results] == [0, FULL - 3, 0, FULL]
    assert "could not read" in results[0].notes[0] and "could not read" in results[2].notes[0]
    assert all(c.score == 0 and "could not read" in c.output for c in results[0].checks)


def test_grading_is_deterministic():
    paths = [SOLUTION, SUBMISSIONS / "wrong" / "occ_transposed.py", SUBMISSIONS / "adversarial" / "segfault.py",
             SUBMISSIONS / "adversarial" / "trap_direct.py", STUDENT]
    first = [runner.dumps(runner.results_json(r)) for r in grade(paths, jobs=2)]
    second = [runner.dumps(runner.results_json(r)) for r in grade(paths, jobs=1)]
    import json

    assert [comparable(json.loads(a)) for a in first] == [comparable(json.loads(b)) for b in second]
