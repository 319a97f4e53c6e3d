"""Tests of irl_lab.planning: policy evaluation, value iteration, policy iteration.

Each result is checked against an independent route: a dense Bellman solve
built by plain loops (:mod:`tests.reference`), brute-force enumeration of
every deterministic policy, and an MDP solved by hand.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import (
    MDP,
    ConvergenceError,
    PolicyEvaluator,
    feature_expectations,
    greedy_policy,
    occupancy_measure,
    optimal_policy,
    policy_iteration,
    policy_value,
    q_values,
    state_action_reward,
    state_values,
    value_iteration,
)
from tests.reference import (
    all_deterministic_policies,
    brute_force_values,
    dense_policy_values,
    dense_value_iteration,
)
from tests.strategies import (
    mdp_cases,
    policies,
    random_mdp_case,
    random_stochastic_policy,
    rewards,
    stochastic_policies,
    thetas,
)

FAST = settings(max_examples=40, deadline=None)


def _roundoff(R, gamma) -> float:
    """Round-off tolerance for values computed by two exact solves.

    Every policy's values are bounded by ``max|R| / (1 - gamma)`` and
    ``cond_inf(I - gamma P_pi) <= (1 + gamma) / (1 - gamma) <= 39`` for
    ``gamma <= 0.95``, so the errors are ~1e-14 of that scale; 1e-11 leaves
    room. Relative to the reward scale on purpose: an absolute floor would hide
    errors when rewards are tiny (theta = 1e-9 phi must be solved as well).
    """
    return 1e-11 * float(np.max(np.abs(R))) / (1.0 - gamma)


def _tie(Q) -> float:
    """The planners' documented tie resolution, ``1e-9 max|Q|``: actions whose
    Q-values differ by less are ties, so policy iteration is optimal up to it,
    ``V* - V^pi <= tie / (1 - gamma)``."""
    return 1e-9 * float(np.max(np.abs(Q)))


def _vi_tol(R) -> float:
    """A VI tolerance relative to the reward scale (VI's own tol is absolute)."""
    return max(1e-11 * float(np.abs(R).max()), 1e-300)


def _reward(data, case):
    """Draw a reward as theta, as an explicit (S,) or an explicit (S, A) array.

    Returns the keyword arguments to pass, the reward array, and the round-off
    tolerance for values under it.
    """
    if data.draw(st.booleans(), label="use theta"):
        theta = data.draw(thetas(case.n_features), label="theta")
        R = case.features @ theta
        return {"theta": theta}, R, _roundoff(R, case.gamma)
    R = data.draw(rewards(case.n_states, case.n_actions), label="reward")
    return {"reward": R}, R, _roundoff(R, case.gamma)


# ------------------------------------------------------------ policy evaluation
@FAST
@given(data=st.data(), case=mdp_cases())
def test_state_values_solve_the_bellman_equation(data, case):
    """V^pi equals (I - gamma P_pi)^{-1} r_pi solved densely from loop-built P_pi."""
    kwargs, R, eps = _reward(data, case)
    pi = data.draw(policies(case.n_states, case.n_actions), label="policy")
    V = state_values(case.mdp, pi, **kwargs)
    V_ref = dense_policy_values(case.transitions, R, pi, case.gamma)
    assert V.shape == (case.n_states,)
    np.testing.assert_allclose(V, V_ref, rtol=0, atol=eps)
    # And the fixed-point equation itself, from the dense arrays.
    R_sa = np.broadcast_to(R[:, None], (case.n_states, case.n_actions)) if R.ndim == 1 else R
    pi_sa = np.eye(case.n_actions)[pi] if pi.ndim == 1 else pi
    rhs = np.einsum("sa,sa->s", pi_sa, R_sa + case.gamma * np.einsum("sat,t->sa", case.transitions, V))
    np.testing.assert_allclose(V, rhs, rtol=0, atol=eps)


@FAST
@given(data=st.data(), case=mdp_cases())
def test_q_values_are_one_bellman_backup(data, case):
    kwargs, R, eps = _reward(data, case)
    V = np.random.default_rng(data.draw(st.integers(0, 10**6))).normal(size=case.n_states)
    Q = q_values(case.mdp, V, **kwargs)
    S, A = case.n_states, case.n_actions
    for s in range(S):
        for a in range(A):
            r = R[s] if R.ndim == 1 else R[s, a]
            expected = r + case.gamma * sum(case.transitions[s, a, t] * V[t] for t in range(S))
            assert Q[s, a] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    with pytest.raises(ValueError, match=r"values must have shape"):
        q_values(case.mdp, np.zeros(S + 1), **kwargs)
    with pytest.raises(ValueError, match=r"values has a non-finite entry nan at index \(0,\)"):
        q_values(case.mdp, np.r_[np.nan, np.zeros(S - 1)], **kwargs)


# -------------------------------------------------------- optimal control: VI/PI
@FAST
@given(data=st.data(), case=mdp_cases())
def test_value_and_policy_iteration_agree(data, case):
    """VI is within its tol of V*, PI returns the exact values of its policy,
    which is optimal up to the tie resolution, and both pick the same actions.
    V* and Q* come from a plain dense value iteration run to round-off."""
    kwargs, R, eps = _reward(data, case)
    S, A, g = case.n_states, case.n_actions, case.gamma
    V_ref, Q_ref = dense_value_iteration(case.transitions, R, g)
    # VI's accuracy relative to the reward scale: since max|R| <= (1 + gamma) max|Q*|,
    # VI's Q error gamma tol stays far below the tie tolerance 1e-9 max|Q*|, so exact
    # ties cannot be split differently by VI's error.
    tol = _vi_tol(R)
    vi = value_iteration(case.mdp, **kwargs, tol=tol)
    pi = policy_iteration(case.mdp, **kwargs)
    for res in (vi, pi):
        assert res.values.shape == (S,) and res.q_values.shape == (S, A) and res.policy.shape == (S,)
        assert res.policy.dtype.kind == "i"
    np.testing.assert_allclose(vi.values, V_ref, rtol=0, atol=tol + eps)
    np.testing.assert_allclose(vi.q_values, Q_ref, rtol=0, atol=g * tol + eps)
    # PI: values and Q are exactly those of the returned policy (dense evaluation)...
    V_pol = dense_policy_values(case.transitions, R, pi.policy, g)
    np.testing.assert_allclose(pi.values, V_pol, rtol=0, atol=eps)
    R_sa = np.broadcast_to(R[:, None], (S, A)) if R.ndim == 1 else R
    np.testing.assert_allclose(pi.q_values, R_sa + g * np.einsum("sat,t->sa", case.transitions, V_pol), rtol=0, atol=eps)
    # ...and that policy is optimal up to the tie resolution.
    tie = _tie(Q_ref)
    assert np.all(pi.values <= V_ref + eps)
    assert np.all(pi.values >= V_ref - tie / (1 - g) - eps)
    np.testing.assert_array_equal(vi.policy, pi.policy)
    # Greedy with ties to the lowest index: the chosen action is within the tie
    # tolerance of the best, and every lower action is not.
    for res in (vi, pi):
        q = res.q_values
        t = _tie(q)
        for s_ in range(S):
            a = res.policy[s_]
            assert q[s_, a] >= q[s_].max() - t
            assert np.all(q[s_, :a] < q[s_].max() - t)
    assert pi.history.n_changed[-1] == 0
    # optimal_policy is the convenience form of both.
    np.testing.assert_array_equal(optimal_policy(case.mdp, **kwargs), pi.policy)
    if np.abs(R).max() >= 1e-2:  # VI's default tol 1e-10 is absolute
        np.testing.assert_array_equal(optimal_policy(case.mdp, **kwargs, method="value_iteration"), pi.policy)


@st.composite
def _enumerable_cases(draw, limit=5000):
    """MDP cases with A^S <= limit, so that every deterministic policy can be listed."""
    A = draw(st.integers(1, 4))
    max_s = 12 if A == 1 else min(12, int(np.floor(np.log(limit) / np.log(A) + 1e-9)))
    return draw(mdp_cases(min_actions=A, max_actions=A, max_states=max_s))


@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=_enumerable_cases())
def test_no_policy_beats_the_optimal_one(data, case):
    """Brute force: V* >= V^pi in every state, for all A^S deterministic policies
    and for random stochastic ones, and the best deterministic policy attains V*
    in all states at once (so V* is the max over policies, not just an upper bound)."""
    S, A = case.n_states, case.n_actions
    assert A**S <= 5000
    kwargs, R, eps = _reward(data, case)
    res = policy_iteration(case.mdp, **kwargs)
    V_star, Q_star = dense_value_iteration(case.transitions, R, case.gamma)
    pols = all_deterministic_policies(S, A)
    assert pols.shape == (A**S, S)
    V_all = brute_force_values(case.transitions, R, case.gamma, pols)
    assert np.all(V_all <= V_star[None, :] + eps)
    np.testing.assert_allclose(V_all.max(axis=0), V_star, rtol=0, atol=eps)
    # The maximum is attained simultaneously in all states by one policy...
    attains = np.all(V_all >= V_star[None, :] - eps, axis=1)
    assert attains.any()
    # ...and PI's policy is one, up to the tie resolution: nothing beats it by more.
    idx = int(np.ravel_multi_index(tuple(res.policy), (A,) * S))
    np.testing.assert_allclose(V_all[idx], res.values, rtol=0, atol=eps)
    assert np.all(V_all <= res.values[None, :] + _tie(Q_star) / (1 - case.gamma) + eps)
    rng = np.random.default_rng(data.draw(st.integers(0, 10**6), label="seed"))
    for _ in range(20):
        pi = random_stochastic_policy(rng, S, A, zero_fraction=0.3)
        V_pi = dense_policy_values(case.transitions, R, pi, case.gamma)
        assert np.all(V_pi <= V_star + eps)
        assert np.all(V_pi <= res.values + _tie(Q_star) / (1 - case.gamma) + eps)
    # Value iteration's greedy policy attains V* too.
    vi = value_iteration(case.mdp, **kwargs, tol=_vi_tol(R))
    np.testing.assert_array_equal(vi.policy, res.policy)


# --------------------------------------------------------------- solved by hand
def hand_mdp(p0=(0.75, 0.25)):
    """Two states, two actions, gamma = 1/2.

    * state 0 has reward 0, state 1 reward 1: phi(0) = (1, 0, 1),
      phi(1) = (0, 1, 1), theta = (0, 1, 0) (the third feature is constant);
    * action 0 "stay": P(0|0, stay) = 1, P(1|1, stay) = 1;
    * action 1 "go": P(1|0, go) = 3/4, P(0|0, go) = 1/4; P(0|1, go) = 1.
    """
    T = np.zeros((2, 2, 2))
    T[0, 0] = [1.0, 0.0]
    T[0, 1] = [0.25, 0.75]
    T[1, 0] = [0.0, 1.0]
    T[1, 1] = [1.0, 0.0]
    phi = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    return MDP(T, phi, 0.5, np.array(p0)), np.array([0.0, 1.0, 0.0])


def test_two_state_mdp_solved_by_hand():
    r"""Worked on paper, with gamma = 1/2 and r = (0, 1).

    Optimal values. In state 1 staying collects 1 forever:
    V*(1) = 1 / (1 - gamma) = 2. In state 0 "go" is best:
    V*(0) = 0 + gamma (1/4 V*(0) + 3/4 V*(1)) gives V*(0) (1 - 1/8) = 3/4,
    so V*(0) = 6/7. Check that neither alternative is better:
    Q*(0, stay) = 0 + gamma V*(0) = 3/7 < Q*(0, go) = 6/7, and
    Q*(1, go) = 1 + gamma V*(0) = 10/7 < Q*(1, stay) = 1 + gamma 2 = 2.
    So pi* = (go, stay) = (1, 0).

    Occupancy of pi* from p0 = (3/4, 1/4). P_pi = [[1/4, 3/4], [0, 1]], and
    d = p0 + gamma P_pi^T d gives d(0) = 3/4 + 1/8 d(0), so d(0) = 6/7, and
    d(1) = 1/4 + 1/2 (3/4 d(0) + d(1)), so d(1) = 1/2 + 9/14 = 8/7.
    Mass 6/7 + 8/7 = 2 = 1/(1 - gamma). eta = [[0, 6/7], [8/7, 0]].
    mu = Phi^T d = (6/7, 8/7, 2); normalised (times 1/2): (3/7, 4/7, 1).
    theta . mu = 8/7 = p0 . V* = 3/4 * 6/7 + 1/4 * 2 = 18/28 + 14/28.

    The uniform policy. P_u = [[5/8, 3/8], [1/2, 1/2]];
    V(0) = 1/2 (5/8 V(0) + 3/8 V(1)) gives V(0) = 3/11 V(1), and
    V(1) = 1 + 1/2 (1/2 V(0) + 1/2 V(1)) gives V(1) (3/4 - 3/44) = 1, so
    V(1) = 22/15, V(0) = 2/5; both below V*.
    """
    mdp, theta = hand_mdp()
    V_star = np.array([6 / 7, 2.0])
    Q_star = np.array([[3 / 7, 6 / 7], [2.0, 10 / 7]])
    pi_star = np.array([1, 0])
    eta = np.array([[0.0, 6 / 7], [8 / 7, 0.0]])
    mu = np.array([6 / 7, 8 / 7, 2.0])

    for res in (policy_iteration(mdp, theta=theta), value_iteration(mdp, theta=theta, tol=1e-12)):
        np.testing.assert_allclose(res.values, V_star, rtol=0, atol=1e-11)
        np.testing.assert_allclose(res.q_values, Q_star, rtol=0, atol=1e-11)
        np.testing.assert_array_equal(res.policy, pi_star)
    np.testing.assert_allclose(state_values(mdp, pi_star, theta=theta), V_star, rtol=0, atol=1e-14)
    np.testing.assert_allclose(state_values(mdp, pi_star, reward=np.array([0.0, 1.0])), V_star, rtol=0, atol=1e-14)
    np.testing.assert_allclose(occupancy_measure(mdp, pi_star), eta, rtol=0, atol=1e-14)
    np.testing.assert_allclose(occupancy_measure(mdp, pi_star, normalize=True), eta / 2, rtol=0, atol=1e-14)
    np.testing.assert_allclose(feature_expectations(mdp, pi_star), mu, rtol=0, atol=1e-14)
    np.testing.assert_allclose(feature_expectations(mdp, pi_star, normalize=True), [3 / 7, 4 / 7, 1.0], rtol=0, atol=1e-14)
    assert policy_value(mdp, pi_star, theta=theta) == pytest.approx(8 / 7, abs=1e-14)
    uniform = np.full((2, 2), 0.5)
    np.testing.assert_allclose(state_values(mdp, uniform, theta=theta), [2 / 5, 22 / 15], rtol=0, atol=1e-14)
    # The same policy written stochastically gives the same occupancy.
    np.testing.assert_allclose(occupancy_measure(mdp, np.eye(2)[pi_star]), eta, rtol=0, atol=1e-14)


def test_hand_mdp_gamma_zero():
    """gamma = 0: only the first reward counts, so V* = max_a r = r, every action ties,
    the policy is all zeros (lowest index), and eta = p0 pi (no future)."""
    T = np.array([[[1.0, 0.0], [0.25, 0.75]], [[0.0, 1.0], [1.0, 0.0]]])
    mdp = MDP(T, np.array([[1.0, 0.0], [0.0, 1.0]]), 0.0, np.array([0.75, 0.25]))
    R = np.array([[0.0, 2.0], [1.0, -1.0]])  # explicit state-action reward
    for res in (policy_iteration(mdp, reward=R), value_iteration(mdp, reward=R)):
        np.testing.assert_allclose(res.values, [2.0, 1.0], rtol=0, atol=1e-15)
        np.testing.assert_allclose(res.q_values, R, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(res.policy, [1, 0])
    theta = np.array([3.0, 5.0])
    for res in (policy_iteration(mdp, theta=theta), value_iteration(mdp, theta=theta)):
        np.testing.assert_array_equal(res.policy, [0, 0])
        np.testing.assert_allclose(res.values, [3.0, 5.0], rtol=0, atol=1e-15)
    pi = np.array([[0.2, 0.8], [1.0, 0.0]])
    np.testing.assert_allclose(occupancy_measure(mdp, pi), [[0.15, 0.6], [0.25, 0.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(state_values(mdp, pi, reward=R), [1.6, 1.0], rtol=0, atol=1e-15)


# ----------------------------------------------------------------- tie breaking
def test_greedy_policy_breaks_ties_to_lowest_index():
    q = np.array([
        [1.0, 1.0, 0.0],           # exact tie -> 0
        [0.0, 2.0, 2.0],           # exact tie -> 1
        [0.0, 1.0 - 1e-13, 1.0],   # round-off tie -> 1
        [3.0, 2.0, 1.0],
        [0.0, 0.0, 1.0],
        [5.0, 5.0, 5.0],
    ])
    np.testing.assert_array_equal(greedy_policy(q), [0, 1, 1, 0, 2, 0])
    np.testing.assert_array_equal(greedy_policy(q, tol=0.0), [0, 1, 2, 0, 2, 0])
    np.testing.assert_array_equal(greedy_policy(q, tol=1.5), [0, 1, 0, 0, 0, 0])


@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(max_actions=2))
def test_duplicated_actions_are_never_chosen(data, case):
    """Appending copies of every action creates exact ties; VI and PI must keep
    the original (lower) index and the same policy and values as without copies."""
    kwargs, R, eps = _reward(data, case)
    T2 = np.concatenate([case.transitions, case.transitions], axis=1)
    kw2 = dict(kwargs)
    if "reward" in kw2 and R.ndim == 2:
        kw2["reward"] = np.concatenate([R, R], axis=1)
    mdp2 = MDP(T2, case.features, case.gamma, case.initial)
    tol = _vi_tol(R)
    for base, res in (
        (policy_iteration(case.mdp, **kwargs), policy_iteration(mdp2, **kw2)),
        (value_iteration(case.mdp, **kwargs, tol=tol), value_iteration(mdp2, **kw2, tol=tol)),
    ):
        assert np.all(res.policy < case.n_actions)
        np.testing.assert_array_equal(res.policy, base.policy)
        np.testing.assert_allclose(res.values, base.values, rtol=0, atol=2 * tol + eps)


@FAST
@given(data=st.data(), case=mdp_cases(), log2c=st.sampled_from([-60, -30, -1, 1, 30, 60]))
def test_policy_iteration_is_invariant_to_reward_scale(data, case, log2c):
    """argmax is invariant under r -> c r for c > 0, so the planner must be too.

    With c a power of two every floating-point operation scales exactly
    (no rounding changes), so the policy must be identical and the values
    exactly c times as large: no absolute tolerance may leak into the planner.
    """
    rng = np.random.default_rng(data.draw(st.integers(0, 10**6), label="seed"))
    c = 2.0**log2c
    if data.draw(st.booleans(), label="use theta"):
        theta = rng.normal(size=case.n_features)
        base, scaled = policy_iteration(case.mdp, theta=theta), policy_iteration(case.mdp, theta=c * theta)
    else:
        R = rng.normal(size=(case.n_states, case.n_actions))
        base, scaled = policy_iteration(case.mdp, reward=R), policy_iteration(case.mdp, reward=c * R)
    np.testing.assert_array_equal(scaled.policy, base.policy)
    np.testing.assert_array_equal(scaled.values, c * base.values)
    np.testing.assert_array_equal(scaled.q_values, c * base.q_values)


def test_policy_iteration_finds_the_optimum_for_tiny_rewards():
    """Regression: with an absolute tie tolerance (1e-9 (1 + max|Q|)) PI never
    left its greedy-in-r start here and returned V = -2.06e-8 instead of -4.38e-9."""
    T = np.array([[[0.0, 1.0], [1.0, 0.0]], [[0.211445378, 0.788554622], [5.67195344e-4, 1 - 5.67195344e-4]]])
    mdp = MDP(T, np.array([[-0.21879166], [-1.24591095]]), 0.95, np.array([0.5, 0.5]))
    theta = np.array([1e-9])
    R = mdp.features @ theta
    res = policy_iteration(mdp, theta=theta)
    # Staying in state 0 forever (action 1) is optimal there: V*(0) = r(0) / (1 - gamma).
    assert res.policy[0] == 1
    assert res.values[0] == pytest.approx(R[0] / 0.05, rel=1e-12)
    pols = all_deterministic_policies(2, 2)
    V_all = brute_force_values(T, R, 0.95, pols)
    np.testing.assert_allclose(res.values, V_all.max(axis=0), rtol=1e-12, atol=0)


# ----------------------------------------------------- value iteration contract
@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(), tol=st.sampled_from([1e-12, 1e-6, 1e-2, 1.0, 1e3, 1e8]))
def test_value_iteration_meets_its_tolerance(data, case, tol):
    """||V_vi - V*||_inf <= tol for any positive tol, however loose."""
    kwargs, R, eps = _reward(data, case)
    V_star, _ = dense_value_iteration(case.transitions, R, case.gamma)
    vi = value_iteration(case.mdp, **kwargs, tol=tol)
    assert np.max(np.abs(vi.values - V_star)) <= tol + eps
    assert vi.n_iter >= 1 and len(vi.history) == vi.n_iter


@FAST
@given(data=st.data(), case=mdp_cases(min_gamma=0.3))
def test_value_iteration_contracts(data, case):
    """Successive VI residuals shrink at least by gamma (Bellman operator is a gamma-contraction)."""
    kwargs, R, eps = _reward(data, case)
    vi = value_iteration(case.mdp, **kwargs, tol=1e-8)
    h = vi.history.residual
    slack = 1e-12 * (1 + np.abs(R).max() / (1 - case.gamma))
    assert np.all(h[1:] <= case.gamma * h[:-1] + slack)


def test_value_iteration_warm_start_and_errors():
    case = random_mdp_case(np.random.default_rng(5), 6, 3, 2, 0.9, density=0.5)
    theta = np.array([1.0, -0.5])
    exact = policy_iteration(case.mdp, theta=theta)
    warm = value_iteration(case.mdp, theta=theta, initial_values=exact.values)
    assert warm.n_iter == 1
    np.testing.assert_allclose(warm.values, exact.values, rtol=0, atol=1e-10)
    for bad in (0.0, -1e-3, np.nan):
        with pytest.raises(ValueError, match=r"tol must be positive"):
            value_iteration(case.mdp, theta=theta, tol=bad)
    with pytest.raises(ValueError, match=r"initial_values must have shape \(6,\)"):
        value_iteration(case.mdp, theta=theta, initial_values=np.zeros(5))
    with pytest.raises(ValueError, match=r"initial_values has a non-finite entry inf at index \(2,\)"):
        value_iteration(case.mdp, theta=theta, initial_values=np.r_[0.0, 0.0, np.inf, 0.0, 0.0, 0.0])
    with pytest.raises(ConvergenceError, match=r"max_iter=3"):
        value_iteration(case.mdp, theta=theta, max_iter=3)
    with pytest.raises(ValueError, match=r"max_iter must be >= 1"):
        value_iteration(case.mdp, theta=theta, max_iter=0)
    with pytest.raises(ValueError, match=r"method must be .*'bogus'"):
        optimal_policy(case.mdp, theta=theta, method="bogus")


# ---------------------------------------------------- policy iteration contract
@FAST
@given(data=st.data(), case=mdp_cases())
def test_policy_iteration_warm_start_reaches_the_same_optimum(data, case):
    kwargs, R, eps = _reward(data, case)
    cold = policy_iteration(case.mdp, **kwargs)
    init = data.draw(policies(case.n_states, case.n_actions), label="init")
    warm = policy_iteration(case.mdp, **kwargs, initial_policy=init)
    np.testing.assert_array_equal(warm.policy, cold.policy)
    np.testing.assert_allclose(warm.values, cold.values, rtol=0, atol=eps)
    # Starting at the optimum takes one evaluation.
    assert policy_iteration(case.mdp, **kwargs, initial_policy=cold.policy).n_iter == 1
    # The evaluator held by the result is that of the returned policy.
    ev = warm.evaluator
    assert isinstance(ev, PolicyEvaluator)
    R_sa = state_action_reward(case.mdp, **kwargs)
    np.testing.assert_allclose(ev.values(R_sa), dense_policy_values(case.transitions, R, warm.policy, case.gamma),
                               rtol=0, atol=eps)
    np.testing.assert_array_equal(ev.stochastic_policy(), np.eye(case.n_actions)[warm.policy])


def _check_warm_against_textbook(mdp, transitions, R, gamma, eps, warm, exact):
    """The documented contract of the warm-up: with it, a state switches only for a gain above
    1e-8 max|Q| (textbook Howard PI: 1e-9), so the answer is textbook PI's wherever no near-tie
    comes within that threshold's reach, and its values are within threshold / (1 - gamma)."""
    thr = 1e-8 * float(np.abs(exact.q_values).max())
    np.testing.assert_allclose(warm.values, exact.values, rtol=0, atol=eps + thr / (1 - gamma))
    Q = np.sort(exact.q_values, axis=1)
    clear = Q[:, -1] - Q[:, -2] > 3 * thr / (1 - gamma) + 2 * eps if Q.shape[1] > 1 else np.ones(Q.shape[0], bool)
    np.testing.assert_array_equal(warm.policy[clear], exact.policy[clear])
    if thr <= eps:  # no room between the two thresholds: the very same answer
        np.testing.assert_array_equal(warm.policy, exact.policy)
    V_pol = dense_policy_values(transitions, R, warm.policy, gamma)
    np.testing.assert_allclose(warm.values, V_pol, rtol=0, atol=eps)


@FAST
@given(data=st.data(), case=mdp_cases(), rounds=st.sampled_from([1, 3, 200]))
def test_modified_policy_iteration_warm_up_never_changes_the_answer(data, case, rounds):
    """warm_start=k runs k rounds of modified PI before the exact steps; the
    result must be the one textbook Howard PI (warm_start=None) returns, up to the
    near-ties its documented threshold allows (``_check_warm_against_textbook``)."""
    kwargs, R, eps = _reward(data, case)
    exact = policy_iteration(case.mdp, **kwargs, warm_start=None)
    V0 = None
    if data.draw(st.booleans(), label="initial_values"):
        V0 = np.random.default_rng(data.draw(st.integers(0, 10**6))).normal(size=case.n_states) * 10
    warm = policy_iteration(case.mdp, **kwargs, warm_start=rounds, initial_values=V0)
    _check_warm_against_textbook(case.mdp, case.transitions, R, case.gamma, eps, warm, exact)


def test_the_warm_up_may_stop_short_of_a_near_tie_within_its_threshold():
    # Found by CI's hypothesis draw: theta = (0, -1, 1.19e-7) leaves states 2 and 9 a cycle worth
    # 3.9e-7 in value (gains of 2e-8 to 2e-7 per step, max|Q| = 20): between the textbook
    # threshold (2e-8) and the warm-up's (2e-7). Textbook PI takes it; warm-started PI stops
    # before it, inside its certificate, as documented.
    nxt = [[8, 5, 0], [6, 9, 9], [2, 7, 8], [1, 9, 5], [6, 8, 2], [9, 6, 6], [9, 8, 4], [3, 2, 5],
           [9, 1, 1], [0, 8, 7], [4, 3, 11], [11, 11, 11]]
    F = np.array([[0, 0, 0], [1, 1, 0], [0, 0, 0], [0, 0, 1], [0, 1, 0], [1, 0, 0], [1, 1, 1], [1, 0, 1],
                  [0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 1, 0]], dtype=float)
    S, A = 12, 3
    T = np.zeros((S, A, S))
    T[np.arange(S)[:, None], np.arange(A)[None, :], np.array(nxt)] = 1.0
    p0 = np.zeros(S)
    p0[[2, 5, 7, 11]] = [0.48945714935556806, 0.12941431164161268, 0.27635317247337016, 0.10477536652944915]
    mdp = MDP(T, F, 0.95, p0)
    theta = np.array([0.0, -1.0, 1.192092896e-07])
    exact = policy_iteration(mdp, theta=theta, warm_start=None)
    warm = policy_iteration(mdp, theta=theta, warm_start=1)
    R = F @ theta
    _check_warm_against_textbook(mdp, T, R, 0.95, _roundoff(R, 0.95), warm, exact)
    assert exact.bellman_residual <= 1e-9 * 20 and warm.bellman_residual <= 1e-8 * 20


def test_policy_iteration_option_errors():
    mdp, theta = hand_mdp()
    for bad in (0, -1, 2.5, True, "10"):
        with pytest.raises(ValueError, match=r"max_iter must be"):
            policy_iteration(mdp, theta=theta, max_iter=bad)
    for bad in ("always", -1, 1.5, True):
        with pytest.raises(ValueError, match=r"warm_start must be"):
            policy_iteration(mdp, theta=theta, warm_start=bad)
    for bad in (np.zeros(3), np.array([0.0, np.nan]), np.array([np.inf, 0.0])):
        with pytest.raises(ValueError, match=r"initial_values must be a finite array of shape \(2,\)"):
            policy_iteration(mdp, theta=theta, warm_start=5, initial_values=bad)


def test_near_tie_result_describes_the_returned_policy():
    """gamma = 1e-10 makes Q(0, stay) and Q(0, go) differ by 4.4e-10 of max|Q| = 4.5:
    a tie at resolution 1e-9 max|Q|. Whatever PI starts from, the returned policy
    is the lowest-index one, its values are exactly that policy's values, and it
    is within tie / (1 - gamma) of the brute-force optimum."""
    T = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [1.0, 0.0]]])
    mdp = MDP(T, np.eye(2), 1e-10, np.array([1.0, 0.0]))
    R = np.array([0.11821625, 4.50463696])
    V_all = brute_force_values(T, R, 1e-10, all_deterministic_policies(2, 2))
    for init in ([0, 0], [1, 0], [1, 1], [0, 1]):
        res = policy_iteration(mdp, reward=R, initial_policy=np.array(init))
        np.testing.assert_array_equal(res.policy, [0, 0])
        np.testing.assert_allclose(res.values, dense_policy_values(T, R, res.policy, 1e-10), rtol=1e-15, atol=0)
        assert np.all(V_all.max(axis=0) - res.values <= _tie(res.q_values) / (1 - 1e-10))
        np.testing.assert_allclose(occupancy_measure(mdp, res.policy, evaluator=res.evaluator),
                                   occupancy_measure(mdp, res.policy), rtol=0, atol=1e-15)


def test_policy_iteration_needs_more_than_one_step_and_caps_them():
    mdp, theta = hand_mdp()
    # Greedy in r starts at (stay, stay): every action ties on r = theta . phi.
    res = policy_iteration(mdp, theta=theta)
    assert res.n_iter == 2 and res.history.n_changed.tolist() == [1, 0]
    with pytest.raises(ConvergenceError, match=r"max_iter=1"):
        policy_iteration(mdp, theta=theta, max_iter=1)


# ---------------------------------------------------------------- edge cases
@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(min_actions=1, max_actions=1))
def test_single_action_mdps(data, case):
    """With one action there is one policy: V* = V^pi for pi = 0."""
    kwargs, R, eps = _reward(data, case)
    V = dense_policy_values(case.transitions, R, np.zeros(case.n_states, int), case.gamma)
    for res in (policy_iteration(case.mdp, **kwargs), value_iteration(case.mdp, **kwargs, tol=_vi_tol(R))):
        np.testing.assert_array_equal(res.policy, np.zeros(case.n_states, int))
        np.testing.assert_allclose(res.values, V, rtol=0, atol=_vi_tol(R) + eps)
    pi = data.draw(stochastic_policies(case.n_states, 1))
    np.testing.assert_allclose(state_values(case.mdp, pi, **kwargs), V, rtol=0, atol=eps)


@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(min_gamma=0.0, max_gamma=0.0))
def test_gamma_zero_is_myopic(data, case):
    kwargs, R, eps = _reward(data, case)
    R_sa = np.broadcast_to(R[:, None], (case.n_states, case.n_actions)) if R.ndim == 1 else R
    for res in (policy_iteration(case.mdp, **kwargs), value_iteration(case.mdp, **kwargs)):
        np.testing.assert_allclose(res.q_values, R_sa, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.values, R_sa.max(axis=1), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(res.policy, greedy_policy(R_sa))


def test_absorbing_chain_by_hand():
    """0 -> 1 -> 2 deterministically, 2 absorbing; r = (1, 2, 3), gamma = 0.9.
    V(2) = 3 / (1 - 0.9) = 30, V(1) = 2 + 0.9 * 30 = 29, V(0) = 1 + 0.9 * 29 = 27.1.
    From p0 = e_0: d = (1, 0.9, 0.81 / 0.1) = (1, 0.9, 8.1)."""
    T = np.zeros((3, 1, 3))
    T[0, 0, 1] = T[1, 0, 2] = T[2, 0, 2] = 1.0
    mdp = MDP(T, np.array([[1.0], [2.0], [3.0]]), 0.9, np.array([1.0, 0.0, 0.0]))
    res = policy_iteration(mdp, theta=np.array([1.0]))
    np.testing.assert_allclose(res.values, [27.1, 29.0, 30.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(occupancy_measure(mdp, np.zeros(3, int))[:, 0], [1.0, 0.9, 8.1], rtol=0, atol=1e-12)
    assert feature_expectations(mdp, np.zeros(3, int))[0] == pytest.approx(1 + 1.8 + 24.3, abs=1e-12)
