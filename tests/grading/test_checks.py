"""The checks: the reference passes its own judges, mistakes get the intended diagnosis,
hidden cases depend on the secret, and check() works in a notebook."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import irl_lab
from irl_lab.grading import checks as C
from irl_lab.grading.sandbox import SANDBOX_ENV_FLAG

from tests.strategies import mdp_cases, random_stochastic_policy

from ._support import EXERCISE, SECRET

EX = C.exercise(EXERCISE)


def _all_cases(secret=SECRET):
    for f in EX.functions:
        for chk in f.checks:
            for case in C.hidden_cases(EX.name, f.name, chk.title, secret):
                yield f, chk, case


@pytest.mark.parametrize("name", sorted(C.exercises()))
def test_reference_passes_every_hidden_and_visible_case(name):
    ex = C.exercise(name)
    n = 0
    for f in ex.functions:
        for chk in f.checks:
            cases = C.hidden_cases(ex.name, f.name, chk.title, SECRET)
            assert len(cases) >= 3, f"{f.name}: {chk.title} needs a few cases"
            for case in cases:
                args, kwargs = case.materialised()
                assert f.judge(case, f.to_data(f.reference(*args, **kwargs))) is None, (f.name, case.label)
                n += 1
        for case in f.visible():
            args, kwargs = case.materialised()
            assert f.judge(case, f.to_data(f.reference(*args, **kwargs))) is None


def test_hidden_cases_come_from_the_secret_and_differ_from_the_visible_ones():
    def key(case):
        m = case.args[0]
        return m.P.toarray().tobytes() + m.features.tobytes() + m.initial.tobytes()

    def fingerprint(secret):
        return [key(case) for _, _, case in _all_cases(secret)]

    a, b, c = fingerprint(SECRET), fingerprint(SECRET), fingerprint(b"another secret")
    assert a == b
    assert not set(a) & set(c)
    visible = {key(case) for f in EX.functions for case in f.visible()}
    assert not set(a) & visible


def test_resolve_secret_precedence(tmp_path, monkeypatch):
    monkeypatch.delenv("IRL_LAB_GRADING_SECRET", raising=False)
    monkeypatch.delenv("IRL_LAB_GRADING_SECRET_FILE", raising=False)
    with pytest.raises(C.NoSecretError, match="practice"):
        C.resolve_secret()
    assert C.resolve_secret(practice=True) == C.DEFAULT_SECRET.encode()
    f = tmp_path / "secret"
    f.write_text("from-file\n")
    monkeypatch.setenv("IRL_LAB_GRADING_SECRET_FILE", str(f))
    assert C.resolve_secret() == b"from-file"
    monkeypatch.setenv("IRL_LAB_GRADING_SECRET", "from-env")
    assert C.resolve_secret() == b"from-env"
    assert C.resolve_secret("explicit") == b"explicit"
    f.write_text("")
    monkeypatch.delenv("IRL_LAB_GRADING_SECRET")
    with pytest.raises(ValueError, match="empty"):
        C.resolve_secret()


# -- mistakes, computed here independently with dense numpy -----------------------------
def _dense(mdp, policy, p0=None, transpose=True):
    T = mdp.dense_transitions()
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P_pi = np.einsum("sa,sat->st", pi, T)
    M = np.eye(mdp.n_states) - mdp.gamma * (P_pi.T if transpose else P_pi)
    d = np.linalg.solve(M, mdp.initial if p0 is None else p0)
    return d, pi


def _case(draw_case, seed, stochastic):
    mdp = draw_case.mdp
    rng = np.random.default_rng(seed)
    if stochastic:
        pol = random_stochastic_policy(rng, mdp.n_states, mdp.n_actions, zero_fraction=0.0)
    else:
        pol = rng.integers(0, mdp.n_actions, size=mdp.n_states)
    return mdp, pol


FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MDPS = mdp_cases(min_states=2, max_states=6, min_actions=2, max_actions=3, min_gamma=0.3, max_gamma=0.95)


@FAST
@given(MDPS, st.integers(0, 2**31), st.booleans())
def test_occupancy_mistakes_are_diagnosed(mcase, seed, stochastic):
    mdp, pol = _case(mcase, seed, stochastic)
    judge = EX.function("occupancy_measure").judge
    case = C.Case((mdp, pol), label="t")
    d, pi = _dense(mdp, pol)
    eta = d[:, None] * pi
    assert judge(case, eta) is None
    assert "(1−γ)" in judge(case, (1 - mdp.gamma) * eta)
    e0 = np.eye(mdp.n_states)[0]
    d0, _ = _dense(mdp, pol, p0=e0)
    if not np.allclose(d0, d, atol=1e-3):
        assert "state 0" in judge(case, d0[:, None] * pi)
    dT, _ = _dense(mdp, pol, transpose=False)
    if not np.allclose(dT, d, atol=1e-3):
        assert "transposed P" in judge(case, dT[:, None] * pi)
    assert "shape" in judge(case, d)
    bad = eta.copy()
    bad[-1, -1] += 1.0
    msg = judge(case, bad)
    # Feedback may quote the student's own numbers and the mass 1/(1-γ), never an entry of η.
    public = [1 / (1 - mdp.gamma), bad.sum()]
    secret = [f"{v:.4g}" for v in eta.ravel() if not np.isclose(public, v, atol=1e-3).any()]
    secret = [t for t in secret if len(t.strip("-0.").replace(".", "")) >= 4]  # round numbers prove nothing
    assert msg and not any(t in msg for t in secret), msg


@FAST
@given(mdp_cases(min_states=2, max_states=6, min_actions=2, max_actions=3, min_features=2, min_gamma=0.3,
                 max_gamma=0.95), st.integers(0, 2**31))
def test_feature_expectation_mistakes_are_diagnosed(mcase, seed):
    # k >= 2: with one feature mu is a scalar, and unrelated mistakes can coincide.
    mdp, pol = _case(mcase, seed, True)
    judge = EX.function("feature_expectations").judge
    case = C.Case((mdp, pol), label="t")
    d, pi = _dense(mdp, pol)
    mu = mdp.features.T @ d
    assert judge(case, mu) is None
    wrong_F = np.tile(mdp.features.T, mdp.n_actions) @ (d[:, None] * pi).ravel()
    assume(not np.allclose(wrong_F, mu, atol=1e-3))
    assert "np.tile" in judge(case, wrong_F)


@FAST
@given(MDPS, st.integers(0, 2**31), st.integers(2, 6), st.integers(2, 12))
def test_empirical_mistakes_are_diagnosed(mcase, seed, n, H):
    mdp = mcase.mdp
    rng = np.random.default_rng(seed)
    pol = random_stochastic_policy(rng, mdp.n_states, mdp.n_actions, zero_fraction=0.0)
    tr = irl_lab.sample_trajectories(mdp, pol, n, H, rng)
    judge = EX.function("empirical_feature_expectations").judge
    case = C.Case((mdp, tr), label="t")
    phi, g = mdp.features, mdp.gamma
    per_demo = np.array([(g ** np.arange(H)) @ phi[s] for s in tr.states])
    mu = per_demo.mean(axis=0)
    assume(np.abs(mu).max() > 1e-3)
    assert judge(case, mu) is None
    undisc = np.array([phi[s].sum(axis=0) for s in tr.states]).mean(axis=0)
    if not np.allclose(undisc, mu, atol=1e-3):
        assert "not discounted" in judge(case, undisc)
    assert "factor m" in judge(case, per_demo.sum(axis=0))


@FAST
@given(MDPS, st.integers(0, 2**31))
def test_policy_value_mistakes_are_diagnosed(mcase, seed):
    mdp, pol = _case(mcase, seed, True)
    theta = np.random.default_rng(seed).normal(size=mdp.n_features)
    judge = EX.function("policy_value").judge
    case = C.Case((mdp, pol), {"theta": theta}, label="t")
    V = mdp.initial @ np.linalg.solve(
        np.eye(mdp.n_states) - mdp.gamma * np.einsum("sa,sat->st", irl_lab.as_stochastic_policy(mdp, pol),
                                                     mdp.dense_transitions()),
        mdp.features @ theta)
    assume(abs(V) > 1e-3)
    assert judge(case, np.asarray(V)) is None
    assert "wrong sign" in judge(case, np.asarray(-V))
    assert "single number" in judge(case, np.asarray([V]))


@pytest.mark.parametrize("out, phrase", [
    (np.array([[np.nan, 1.0], [0.0, 1.0]]), "NaN"),
    (np.array([["a", "b"], ["c", "d"]]), "real numbers"),
    (np.zeros((2, 2, 1)), "shape (2, 2)"),
    ("not an array", "numeric array"),
])
def test_numeric_explains_bad_outputs(out, phrase):
    arr, msg = C.numeric(out, (2, 2), "η")
    assert arr is None and phrase in msg


# -- the judge skeleton ------------------------------------------------------------------------
def _judge(out, **kw):
    """judge_numeric on a (3,) output whose right answer is [1, 2, 3], each step logging its call."""
    calls = []

    def step(name, msg=None):
        def check(arr):
            calls.append(name)
            return msg
        return check

    def mutants():
        calls.append("mutants")
        return [("doubled", np.array([2.0, 4.0, 6.0])), ("negated", -np.array([1.0, 2.0, 3.0]))]

    kw.setdefault("require", (step("require"),))
    kw.setdefault("before", (step("before"),))
    kw.setdefault("after", (step("after"),))
    msg = C.judge_numeric(out, np.array([1.0, 2.0, 3.0]), shape=(3,), what="x", mutants=mutants,
                          labels=lambda idx: f"entry {idx[0]}", **kw)
    return msg, calls


def test_judge_numeric_runs_its_steps_in_order_and_stops_at_the_first_word():
    assert _judge(np.zeros(2)) == ("x should have shape (3,), got shape (2,)", [])
    assert _judge(np.array([1.0, 2.0, 3.0])) == (None, ["require"])  # right: no mutant is ever computed
    assert _judge(np.array([2.0, 4.0, 6.0])) == ("doubled", ["require", "before", "mutants"])
    msg, calls = _judge(np.array([1.0, 2.0, 3.5]))
    assert msg.startswith("wrong value at entry 2") and calls == ["require", "before", "mutants", "after"]
    # A requirement's complaint stands even for an answer within tolerance.
    assert _judge(np.array([1.0, 2.0, 3.0]), require=(lambda a: "not a distribution",))[0] == "not a distribution"
    assert _judge(np.array([2.0, 4.0, 6.0]), before=(lambda a: "first",))[0] == "first"
    assert _judge(np.array([1.0, 2.0, 3.5]), after=(lambda a: "last",))[0] == "last"
    # Another matcher and another acceptance.
    assert _judge(np.array([-1.0, -2.0, -3.0]), match=C.near(1e-9))[0] == "negated"
    assert _judge(np.array([5.0, 5.0, 5.0]), accept=lambda a: True)[0] is None
    with pytest.raises(TypeError, match="labels= or locate="):
        C.judge_numeric(np.zeros(1), np.ones(1))
    with pytest.raises(TypeError, match="expected= or accept="):
        C.judge_numeric(np.zeros(1), locate=str)


def test_near_never_names_a_mistake_that_is_right_on_the_case():
    right = np.array([0.5, 0.5])
    assert C.near(1e-6)(right, right)
    assert not C.near(1e-6, unless=right)(right, right.copy())
    assert C.near(1e-6, unless=right)(np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    assert not C.near(1e-6, unless=right)(np.array([1.0, 0.0]), np.array([0.9, 0.1]))


def test_numeric_parts_checks_parts_in_order_with_numeric_or_a_parser():
    out = {"a": np.zeros(2), "b": np.array([np.nan]), "c": "text"}
    assert C.numeric_parts(out, ("a", (2,), "a"), ("b", (1,), "b"), ("c", (), "c")) == (
        None, "b contains nan at index (0,) (NaN or inf): check for 0/0, or a diverging sum")
    parts, msg = C.numeric_parts((np.ones(2), np.asarray(3.0)), (0, (2,), "item 0"),
                                 (1, lambda v: (np.asarray(v) + 1, None)))
    assert msg is None and parts[0].tolist() == [1.0, 1.0] and float(parts[1]) == 4.0
    assert C.numeric_parts((np.ones(2),), (0, lambda v: (None, "no good")))[1] == "no good"


# -- check() in the notebook -----------------------------------------------------------------
def _my_occupancy(mdp, policy):
    d, pi = _dense(mdp, policy)
    return d[:, None] * pi


def test_check_passes_a_correct_function_and_explains_a_wrong_one(capsys):
    rep = C.check("occupancy_measure", _my_occupancy)
    assert rep and rep.passed == rep.total >= 2
    assert "visible cases passed" in capsys.readouterr().out

    def transposed(mdp, policy):
        d, pi = _dense(mdp, policy, transpose=False)
        return d[:, None] * pi

    rep = C.check("occupancy_measure", transposed, quiet=True)
    assert not rep and "transposed P" in str(rep)

    def todo(mdp, policy):
        raise NotImplementedError

    assert "not implemented" in str(C.check("occupancy_measure", todo, quiet=True))


def test_check_traps_the_reference_and_restores_it():
    code = irl_lab.occupancy_measure.__code__
    saved = irl_lab.occupancy_measure

    def cheat(mdp, policy):
        try:
            return saved(mdp, policy)
        except Exception:
            return _my_occupancy(mdp, policy)

    rep = C.check("occupancy_measure", cheat, quiet=True)
    assert not rep and "scores 0" in str(rep)
    assert irl_lab.occupancy_measure.__code__ is code
    mdp = EX.function("occupancy_measure").visible()[0].args[0]
    assert np.isclose(irl_lab.occupancy_measure(mdp, np.zeros(3, int)).sum(), 1 / (1 - mdp.gamma))


def test_check_is_skipped_inside_the_grading_sandbox(monkeypatch):
    monkeypatch.setenv(SANDBOX_ENV_FLAG, "1")
    rep = C.check("occupancy_measure", _my_occupancy, quiet=True)
    assert rep.skipped and not rep
