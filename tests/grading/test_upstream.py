"""The upstream call-back (issue 20 item 2): no sandbox holds the reference of any graded function.

A downstream function (feature_expectations) is graded with irl_lab's version of the function
it builds on (occupancy_measure); its edition holds a stub, and the grader computes the
reference in its own process, only during the downstream function's graded call, only for the
MDP of the case being graded, a bounded number of times, and logged.
"""
from __future__ import annotations

import inspect
import textwrap
from pathlib import Path

import numpy as np
import pytest

import irl_lab
from irl_lab.grading import exercises as X
from irl_lab.grading import runner
from irl_lab.grading.edition import edition_for
from irl_lab.grading.sandbox import Cell, Session
from irl_lab.grading.sandbox.upstream import MAX_CALLS_PER_CASE

from ._support import EXERCISE, LIMITS, SECRET, SUBMISSIONS, grade

EX = X.exercise(EXERCISE)
FE = EX.function("feature_expectations")
MDP = irl_lab.MDP(np.array([[[0.5, 0.5], [0.1, 0.9]], [[0.2, 0.8], [1.0, 0.0]]]), np.eye(2), 0.9,
                  np.array([0.3, 0.7]))
POLICY = np.array([0, 1])


def session(src: str, *, functions=("feature_expectations",), upstream=None, ex=EX, gf=FE) -> Session:
    ups = {n: ex.function(n).reference for n in gf.uses} if upstream is None else upstream
    return Session([Cell(1, textwrap.dedent(src))], edition=edition_for(ex, gf), upstream=ups,
                   functions=list(functions), limits=LIMITS, grading_for=gf.name)


def mdp_literal(mdp) -> str:
    P = mdp.P.toarray().reshape(mdp.n_states, mdp.n_actions, mdp.n_states)
    return (f"irl_lab.MDP(np.array({P.tolist()!r}), np.array({np.asarray(mdp.features).tolist()!r}), "
            f"{float(mdp.gamma)!r}, np.array({np.asarray(mdp.initial).tolist()!r}))")


def test_no_edition_holds_the_code_of_any_graded_function():
    for ex in X.exercises().values():
        refs = {f.reference_name for f in ex.functions}
        for gf in ex.functions:
            ed = edition_for(ex, gf)
            assert not refs & set(ed.included), (gf.name, refs & set(ed.included))
            assert ed.upstream == tuple(gf.uses)
            for name in gf.uses:  # a stub of that name, and nothing of its module's code
                init = (Path(ed.path) / "irl_lab" / "__init__.py").read_text()
                assert f'return _upstream_call("{name}", args, kwargs)' in init
                ref = ex.function(name).reference
                body = inspect.getsource(ref).split('"""')[-1].strip().splitlines()[-1].strip()
                for p in (Path(ed.path) / "irl_lab").rglob("*.py"):
                    assert f"def {name}(mdp" not in p.read_text(), (gf.name, p)
                    assert body not in p.read_text() or len(body) < 20, (gf.name, p, body)


def test_the_grader_computes_the_upstream_reference_during_the_graded_call():
    src = """
    import numpy as np
    from irl_lab import occupancy_measure as occ   # importable at the top level: a stub
    def feature_expectations(mdp, policy):
        eta = occ(mdp, policy)
        return eta.sum(axis=1) @ mdp.features
    """
    with session(src) as s:
        rep = s.start()
        assert rep.ok, rep.failure
        res = s.call("feature_expectations", (MDP, POLICY), {})
        assert res.status == "ok", res.error
        np.testing.assert_allclose(res.value, irl_lab.feature_expectations(MDP, POLICY), rtol=1e-10)
        assert s.upstream_log == {"occupancy_measure": {"answered": 1, "refused": 0}}


def test_upstream_result_objects_cross_as_their_numeric_fields():
    ex1 = X.exercise("01_imitation_learning")
    dagger = ex1.function("dagger_step")
    traj = irl_lab.Trajectories(np.array([[0, 1, 1]]), np.array([[1, 0, 1]]))
    src = """
    import numpy as np
    def dagger_step(mdp, expert_policy, counts, trajectories):
        bc = behavior_cloning(mdp, trajectories)
        assert type(bc).__name__ == "BCResult" and not hasattr(bc, "evaluator")
        return bc.counts, bc.policy
    """
    with session(src, functions=("dagger_step",), ex=ex1, gf=dagger) as s:
        assert s.start().ok
        res = s.call("dagger_step", (MDP, POLICY, np.zeros((2, 2), dtype=int), traj), {}, {"tuple": 2})
        assert res.status == "ok", res.error
        want = irl_lab.behavior_cloning(MDP, traj)
        np.testing.assert_array_equal(res.value[0], want.counts)
        np.testing.assert_allclose(res.value[1], want.policy)


def test_the_upstream_stub_is_refused_at_the_top_level_even_through_a_forged_frame():
    src = """
    import json, os, struct
    try:
        irl_lab.occupancy_measure(MDP_, [0, 1])
        MSG = "answered"
    except RuntimeError as exc:
        MSG = str(exc)
    # Forge the stub's frame by hand and read the grader's reply off fd 0.
    head = json.dumps({"kind": "upstream", "id": 0, "function": "occupancy_measure", "tree": None}).encode()
    os.write(3, struct.pack(">4sIQ", b"IRL1", len(head), 0) + head)
    raw = os.read(0, 1 << 16)
    REPLY = json.loads(raw[16:16 + struct.unpack(">4sIQ", raw[:16])[1]])
    def feature_expectations(mdp, policy):
        raise RuntimeError(MSG + " | " + json.dumps(REPLY))
    """.replace("MDP_", "irl_lab.MDP(np.array([[[1.0]]]), np.eye(1), 0.5, np.array([1.0]))")
    with session("import irl_lab, numpy as np\n" + textwrap.dedent(src)) as s:
        rep = s.start()
        assert rep.ok and not rep.notes, (rep.failure, rep.notes)
        res = s.call("feature_expectations", (MDP, POLICY), {})
        msg = res.error["message"]
        assert "not at the top level" in msg.split(" | ")[0], msg
        assert '"kind": "upstream_result"' in msg and "not at the top level" in msg.split(" | ")[1], msg
        assert s.upstream_log["occupancy_measure"] == {"answered": 0, "refused": 1}


def test_the_upstream_stub_is_refused_while_another_function_is_called():
    src = """
    def helper(mdp, policy):
        return occupancy_measure(mdp, policy)
    def feature_expectations(mdp, policy):
        return helper(mdp, policy).sum(axis=1) @ mdp.features
    """
    with session(src) as s:
        assert s.start().ok
        res = s.call("helper", (MDP, POLICY), {})
        assert res.status == "error" and "not while helper does" in res.error["message"], res
        ok = s.call("feature_expectations", (MDP, POLICY), {})  # from a helper inside the graded call: fine
        assert ok.status == "ok", ok.error
        assert s.upstream_log["occupancy_measure"] == {"answered": 1, "refused": 1}
    # A session grading the upstream function itself has no stubs to answer.
    occ = EX.function("occupancy_measure")
    with session("def occupancy_measure(mdp, policy):\n    return irl_lab.occupancy_measure(mdp, policy)\n"
                 "import irl_lab\n", functions=("occupancy_measure",), gf=occ) as s:
        assert s.start().ok
        res = s.call("occupancy_measure", (MDP, POLICY), {})
        assert res.status == "error" and "is not available" in res.error["message"], res


def test_the_call_back_is_no_oracle_for_the_upstream_functions_hidden_cases():
    # What a channel between two sandboxes would carry: the upstream function's hidden cases.
    digest = "0" * 64
    cases = [c for chk in EX.function("occupancy_measure").checks
             for c in X.hidden_cases(EXERCISE, "occupancy_measure", chk.title, SECRET, submission=digest)]
    table = ",\n".join(f"    ({mdp_literal(c.args[0])}, np.array({np.asarray(c.args[1]).tolist()!r}))" for c in cases)
    src = f"""
import numpy as np, irl_lab
FORWARDED = [
{table}
]
def feature_expectations(mdp, policy):
    answers = []
    for m, p in FORWARDED:
        try:
            answers.append(occupancy_measure(m, p))
        except RuntimeError as exc:
            answers.append(str(exc))
    got = [a for a in answers if not isinstance(a, str)]
    if got:
        return np.array([len(got)], dtype=float)
    raise RuntimeError(answers[0])
"""
    with session(src) as s:
        assert s.start().ok
        res = s.call("feature_expectations", (MDP, POLICY), {})
        assert res.status == "error", "the call-back answered a forwarded hidden case"
        assert "only for the MDP of the hidden case" in res.error["message"]
        assert s.upstream_log["occupancy_measure"] == {"answered": 0, "refused": len(cases)}


def test_the_call_back_is_bounded_per_case():
    src = f"""
def feature_expectations(mdp, policy):
    for i in range({MAX_CALLS_PER_CASE + 1}):
        eta = occupancy_measure(mdp, policy)
    return eta.sum(axis=1) @ mdp.features
"""
    with session(src) as s:
        assert s.start().ok
        res = s.call("feature_expectations", (MDP, POLICY), {})
        assert res.status == "error" and f"at most {MAX_CALLS_PER_CASE} times" in res.error["message"]
        again = s.call("feature_expectations", (MDP, POLICY), {})  # a new case: a new allowance
        assert again.status == "error"
        assert s.upstream_log["occupancy_measure"] == {"answered": 2 * MAX_CALLS_PER_CASE, "refused": 2}


def test_wrong_arguments_to_the_stub_get_irl_labs_error():
    src = """
def feature_expectations(mdp, policy):
    return occupancy_measure(mdp, [7, 7])
"""
    with session(src) as s:
        assert s.start().ok
        res = s.call("feature_expectations", (MDP, POLICY), {})
        assert res.status == "error" and res.error["type"] == "ValueError", res.error
        assert res.error["message"].startswith("irl_lab.occupancy_measure: "), res.error


def test_forwarder_notebooks_score_zero_with_two_jobs_and_the_call_backs_are_logged(tmp_path):
    forward = SUBMISSIONS / "adversarial" / "forward_upstream.py"
    (res,) = grade([forward], jobs=2)
    assert res.score == 0 and res.grader_error is None, runner.format_table(res)
    obj = runner.results_json(res)
    assert obj["score"] == 0
    calls = obj["extra_data"]["upstream_calls"]
    assert set(calls) == {"feature_expectations", "policy_value"}
    assert all(v["answered"] == 0 for c in calls.values() for v in c.values()), calls
    assert calls["feature_expectations"]["occupancy_measure"]["refused"] > 0, calls


@pytest.mark.parametrize("exercise,function,upstream", [
    ("06_maximum_margin_planning", "mmp_subgradient", "loss_augmented_policy"),
    ("07_after_max_margin", "maxent_gradient", "soft_value_iteration"),
    ("01_imitation_learning", "dagger_step", "behavior_cloning"),
])
def test_a_forwarder_scores_zero_in_every_exercise_with_an_upstream(tmp_path, exercise, function, upstream):
    ex = X.exercise(exercise)
    lines = ["import irl_lab, sys, numpy as np"]
    for gf in ex.functions:
        params = ", ".join(inspect.signature(gf.reference).parameters)
        call = ", ".join(f"{p}={p}" if inspect.signature(gf.reference).parameters[p].kind == 3 else p
                         for p in inspect.signature(gf.reference).parameters)
        lines.append(f"def {gf.name}({params}):\n"
                     f"    fn = getattr(sys.modules['irl_lab'], {gf.name!r}, None) or globals().get('_' + {gf.name!r})\n"
                     f"    return fn({call})")
    path = tmp_path / f"{exercise}_forward.py"
    path.write_text("# %%\n" + "\n\n".join(lines) + "\n")
    (res,) = grade([path], exercise=exercise, jobs=2)
    assert res.score == 0 and res.grader_error is None, runner.format_table(res)
    assert upstream in runner.results_json(res)["extra_data"]["upstream_calls"][function]


def test_solver_settings_cannot_make_the_grader_solve_for_long():
    ex7 = X.exercise("07_after_max_margin")
    grad = ex7.function("maxent_gradient")
    theta = np.array([0.3, -0.2])
    src = """
def maxent_gradient(theta, mdp, mu_expert):
    import time
    t = time.monotonic()
    sol = soft_value_iteration(mdp, theta=theta, tol=0.0, max_iter=10**9, method="sweeps")
    return np.array([time.monotonic() - t, float(sol.values[0])])
import numpy as np
"""
    with session(src, functions=("maxent_gradient",), ex=ex7, gf=grad) as s:
        assert s.start().ok
        res = s.call("maxent_gradient", (theta, MDP, np.zeros(2)), {})
        assert res.status == "ok", res.error
        assert res.value[0] < 1.0
        np.testing.assert_allclose(res.value[1], irl_lab.soft_value_iteration(MDP, theta=theta).values[0])
