"""Exercise 6 (maximum margin planning): the judges accept answers computed here independently (dense
value iteration, a dense occupancy solve) and diagnose mistakes, and demonstrations cross the sandbox
boundary intact (wrong submissions and hidden cases: test_exercises.py, over the registry)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import irl_lab
from irl_lab.grading import checks as C
from irl_lab.grading import sandbox as sb

EX = C.exercise("06_maximum_margin_planning")


def test_demonstrations_cross_the_sandbox_boundary_as_data():
    case = C.hidden_cases(EX.name, "mmp_subgradient", "several weighted demonstrations", b"x")[0]
    tree, arrays = sb.encode_value(case.args)
    theta, demos = sb.decode_value(tree, sb.unpack_arrays(sb.pack_arrays(arrays)))
    lam = case.kwargs["lam"]
    for a, b in zip(demos, case.args[1]):
        assert isinstance(a, irl_lab.Demonstration) and a is not b
        np.testing.assert_array_equal(a.eta, b.eta)
        np.testing.assert_array_equal(a.loss, b.loss)
        assert a.weight == b.weight
        np.testing.assert_array_equal(a.mdp.P.toarray(), b.mdp.P.toarray())
    np.testing.assert_allclose(irl_lab.mmp_subgradient(theta, demos, lam=lam),
                               irl_lab.mmp_subgradient(*case.args, **case.kwargs), rtol=0, atol=1e-12)


# -- judges against answers and mistakes computed here independently -------------------------
FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def dense_plan(mdp, R, iters=3000):
    """Greedy policy of dense value iteration on R (S, A), and its Q-values."""
    T = mdp.dense_transitions()
    V = np.zeros(mdp.n_states)
    for _ in range(iters):
        V = (R + mdp.gamma * T @ V).max(axis=1)
    Q = R + mdp.gamma * T @ V
    return Q.argmax(axis=1), Q


def dense_eta(mdp, pol):
    pi = np.eye(mdp.n_actions)[pol]
    P = np.einsum("sa,sat->st", pi, mdp.dense_transitions())
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)
    return d[:, None] * pi


@FAST
@given(seed=st.integers(0, 2**31), stochastic=st.booleans())
def test_hamming_judge(seed, stochastic):
    rng = np.random.default_rng(seed)
    mdp = C.random_mdp(rng)
    pol = C.random_policy(rng, mdp, stochastic)
    case = C.Case((mdp, pol), label="t")
    judge = EX.function("hamming_loss").judge
    S, A = mdp.n_states, mdp.n_actions
    if stochastic:
        loss = 1 - pol
    else:
        loss = np.array([[float(a != pol[s]) for a in range(A)] for s in range(S)])
    assert judge(case, loss) is None
    assert "inverted" in judge(case, 1 - loss)
    if S != A:
        assert "shape (S, A)" in judge(case, loss.T)


@FAST
@given(seed=st.integers(0, 2**31))
@example(seed=27367)  # plain planning ties exactly there (once a flaky failure)
def test_loss_augmented_judge(seed):
    rng = np.random.default_rng(seed)
    mdp = C.random_mdp(rng, gamma=0.8)
    theta = rng.normal(size=mdp.n_features)
    loss = rng.uniform(0, 2, size=(mdp.n_states, mdp.n_actions))
    case = C.Case((mdp, loss), {"theta": theta}, label="t")
    judge = EX.function("loss_augmented_policy").judge
    R = (mdp.features @ theta)[:, None] + loss
    pol, Q = dense_plan(mdp, R)
    top2 = np.sort(Q, axis=1)[:, -2:]
    if np.min(top2[:, 1] - top2[:, 0]) < 1e-6:
        return  # a near-tie: either action may be right
    assert judge(case, pol) is None
    plain, Qp = dense_plan(mdp, R - loss)
    top2p = np.sort(Qp, axis=1)[:, -2:]
    # The plain-planning mistake is named only when plain planning has one answer: with a
    # near-tie there, the judge's mutant and this test's argmax may pick different actions.
    clear_plain = np.min(top2p[:, 1] - top2p[:, 0]) >= 1e-6
    if clear_plain and (Q[np.arange(len(plain)), plain] < Q.max(axis=1) - 1e-6).any():
        assert "plain planning" in judge(case, plain)
    if mdp.n_states != mdp.n_actions:
        assert "one action per state" in judge(case, np.eye(mdp.n_actions)[pol])
    assert "whole numbers" in judge(case, pol + 0.5)


@FAST
@given(seed=st.integers(0, 2**31), n=st.integers(1, 3))
def test_subgradient_judge(seed, n):
    rng = np.random.default_rng(seed)
    k = 3
    demos = []
    for _ in range(n):
        mdp = C.random_mdp(rng, k=k, gamma=0.8)
        expert = rng.integers(0, mdp.n_actions, size=mdp.n_states)
        loss = np.ones((mdp.n_states, mdp.n_actions))
        loss[np.arange(mdp.n_states), expert] = 0
        demos.append(irl_lab.Demonstration(mdp, dense_eta(mdp, expert), loss, weight=float(rng.uniform(0.5, 2))))
    theta, lam = rng.normal(size=k), 0.3
    data, plain_data = np.zeros(k), np.zeros(k)
    for d in demos:
        R = (d.mdp.features @ theta)[:, None] + d.loss
        pol, Q = dense_plan(d.mdp, R)
        top2 = np.sort(Q, axis=1)[:, -2:]
        if np.min(top2[:, 1] - top2[:, 0]) < 1e-6:
            return
        data += d.weight * d.mdp.features.T @ (dense_eta(d.mdp, pol) - d.eta).sum(axis=1)
    case = C.Case((theta, demos), {"lam": lam}, label="t")
    judge = EX.function("mmp_subgradient").judge
    g = lam * theta + data / n
    assert judge(case, g) is None
    if np.abs(data).max() > 1e-3:
        assert "wrong sign of the data term" in judge(case, lam * theta - data / n)
        assert "regulariser is missing" in judge(case, data / n)
        msg = judge(case, g + 1.0)
        assert msg and not any(f"{v:.3f}" in msg for v in g), "feedback must not reveal g"


def _lap_subtracted(mdp, loss, *, theta):
    return irl_lab.optimal_policy(mdp, reward=(mdp.features @ theta)[:, None] - np.asarray(loss, float))


def _lap_plain(mdp, loss, *, theta):
    return irl_lab.optimal_policy(mdp, theta=theta)


def test_visible_feedback_tells_a_subtracted_loss_from_plain_planning():
    """On the example grid the two mistakes give the same policy (the expert is already optimal for θ),
    so that case names both; a visible random case tells them apart, and each gets its own diagnosis."""
    sub = C.check("loss_augmented_policy", _lap_subtracted, quiet=True)
    plain = C.check("loss_augmented_policy", _lap_plain, quiet=True)
    sub_text, plain_text = "\n".join(sub.lines), "\n".join(plain.lines)
    assert "you subtracted the loss: " in sub_text and "you subtracted the loss: " not in plain_text
    assert "that is plain planning for θ·φ(s): " in plain_text and "that is plain planning for θ·φ(s): " not in sub_text
    assert sub_text.count("on this case both give this policy") == plain_text.count("on this case both give this policy") == 1
