"""Exercise 7 (after max-margin): the judges accept answers computed here independently (a dense soft
value iteration, a finite-difference gradient of the dual, the multiplicative update written out)
and reject the classic mistakes (wrong submissions and hidden cases: test_exercises.py, over the
registry)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

import irl_lab
from irl_lab.grading import checks as C

EX = C.exercise("07_after_max_margin")


# -- judges against answers and mistakes computed here independently -------------------------
FAST = settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def dense_soft(mdp, R, tau, *, hard=False, gamma=None):
    T = mdp.dense_transitions()
    g = mdp.gamma if gamma is None else gamma
    V = np.zeros(mdp.n_states)
    for _ in range(1500):  # gamma <= 0.95: 0.95^1500 is far below round-off
        Q = R + g * T @ V
        V = Q.max(axis=1) if hard else tau * logsumexp(Q / tau, axis=1)
    Q = R + g * T @ V
    pi = np.exp((Q - V[:, None]) / tau)
    return irl_lab.SoftPlanningResult(values=V, q_values=Q, policy=pi / pi.sum(axis=1, keepdims=True))


def _case(name, title, seed):
    return C.hidden_cases(EX.name, name, title, seed.to_bytes(8, "little"))[0]


@FAST
@given(seed=st.integers(0, 2**31), title=st.sampled_from(["temperature 1", "other temperatures", "edge cases"]))
def test_soft_value_iteration_judge(seed, title):
    f = EX.function("soft_value_iteration")
    case = _case(f.name, title, seed)
    (mdp,), R, tau = case.args, case.kwargs["reward"], case.kwargs["temperature"]
    assert f.judge(case, f.to_data(dense_soft(mdp, R, tau))) is None
    hard = f.judge(case, f.to_data(dense_soft(mdp, R, tau, hard=True)))
    assert hard is not None and "hard max" in hard
    if mdp.gamma > 0:
        myopic = f.judge(case, f.to_data(dense_soft(mdp, R, tau, gamma=0.0)))
        assert myopic is not None


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), title=st.sampled_from(["temperature 1", "other temperatures"]))
def test_maxent_gradient_judge_accepts_finite_differences_of_the_dual(seed, title):
    f = EX.function("maxent_gradient")
    case = _case(f.name, title, seed)
    theta, mdp, mu_E = case.args
    tau = case.kwargs["temperature"]

    def dual(th):  # (theta . mu_E - p0 . V_theta) / tau, with V from the dense soft recursion
        R = np.repeat((mdp.features @ th)[:, None], mdp.n_actions, axis=1)
        return (th @ mu_E - mdp.initial @ dense_soft(mdp, R, tau).values) / tau

    h = 1e-6
    fd = np.array([(dual(theta + h * e) - dual(theta - h * e)) / (2 * h) for e in np.eye(len(theta))])
    # Finite differences are good to ~1e-7 here; the judge's tolerance is 1e-6 of the scale.
    ref = f.expected(case)
    assert np.allclose(fd, ref, atol=1e-6 * max(1.0, np.abs(ref).max()))
    assert f.judge(case, ref.copy()) is None
    assert "wrong sign" in f.judge(case, -ref)


def test_mwal_round_judge_ignores_the_additive_constant_and_names_the_direction():
    f = EX.function("mwal_round")
    for case in f.visible():
        lw, mu, mu_E = case.args
        beta = case.kwargs["beta"]
        s = np.asarray(case.kwargs.get("signs", np.ones_like(mu)))
        G = (s * (mu - mu_E) + 2) / 4
        W = np.exp(lw) * beta ** G
        assert f.judge(case, np.log(W) + 123.0) is None
        assert "wrong direction" in f.judge(case, np.log(np.exp(lw) * beta ** (-G)))
        assert "logarithm" in f.judge(case, W / W.sum())
