"""Tests of irl_lab.occupancy: eta (lecture eq. 38), mu = F eta (eq. 8, 9), theta . mu.

Independent routes: the truncated power series sum_t gamma^t p_t built by
repeated dense multiplication, the Bellman flow equation, and the Bellman
identity theta . mu(pi) = p0 . V^pi with V^pi from a dense solve.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import (
    MDP,
    PolicyEvaluator,
    feature_expectations,
    occupancy_measure,
    policy_iteration,
    policy_value,
    state_occupancy,
    state_values,
)
from tests.reference import dense_policy_values, horizon_for, one_hot_policy, power_series_occupancy
from tests.strategies import (
    deterministic_policies,
    mdp_cases,
    policies,
    random_mdp_case,
    stochastic_policies,
    thetas,
)

FAST = settings(max_examples=40, deadline=None)


def _policy(data, case, kind=None):
    kind = kind or data.draw(st.sampled_from(["deterministic", "stochastic"]), label="kind")
    strat = deterministic_policies if kind == "deterministic" else stochastic_policies
    return data.draw(strat(case.n_states, case.n_actions), label="policy")


def _mass_tol(gamma: float) -> float:
    # Entries of eta are at most 1/(1-gamma) <= 20; the solve is accurate to ~1e-14 of that.
    return 1e-12 / (1.0 - gamma)


@FAST
@given(data=st.data(), case=mdp_cases())
def test_eta_is_nonnegative_with_mass_one_over_one_minus_gamma(data, case):
    pi = _policy(data, case)
    eta = occupancy_measure(case.mdp, pi)
    assert eta.shape == (case.n_states, case.n_actions)
    assert np.all(eta >= 0)
    assert eta.sum() == pytest.approx(1.0 / (1.0 - case.gamma), rel=1e-12)
    eta_n = occupancy_measure(case.mdp, pi, normalize=True)
    assert np.all(eta_n >= 0)
    assert eta_n.sum() == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(eta_n, (1 - case.gamma) * eta, rtol=1e-15, atol=0)
    # Zero where the policy never acts.
    pi_sa = one_hot_policy(pi, case.n_actions)
    assert np.all(eta[pi_sa == 0] == 0)
    d = state_occupancy(case.mdp, pi)
    np.testing.assert_allclose(d, eta.sum(axis=1), rtol=0, atol=_mass_tol(case.gamma))
    assert state_occupancy(case.mdp, pi, normalize=True).sum() == pytest.approx(1.0, rel=1e-12)


@FAST
@given(data=st.data(), case=mdp_cases())
def test_eta_matches_the_truncated_power_series(data, case):
    """eta = sum_t gamma^t P(s_t = s) pi(a|s). The series truncated at H misses
    exactly the tail mass gamma^H / (1 - gamma) (<= 1e-12 by the choice of H), and
    misses it entrywise from below, so 0 <= eta - eta_H and sum(eta - eta_H) = tail."""
    pi = _policy(data, case)
    H = horizon_for(case.gamma, 1e-12)
    eta_H = power_series_occupancy(case.transitions, pi, case.initial, case.gamma, H)
    tail = case.gamma**H / (1.0 - case.gamma)
    eta = occupancy_measure(case.mdp, pi)
    tol = _mass_tol(case.gamma)
    assert np.all(eta - eta_H >= -tol)
    assert (eta - eta_H).sum() == pytest.approx(tail, abs=tol)
    np.testing.assert_allclose(eta, eta_H, rtol=0, atol=tail + tol)


@FAST
@given(data=st.data(), case=mdp_cases())
def test_eta_satisfies_the_bellman_flow_equation(data, case):
    """sum_a eta(s', a) = p0(s') + gamma sum_{s,a} P(s'|s,a) eta(s, a), and
    eta(s, a) = d(s) pi(a|s): the constraints of the dual LP (lecture §3.3)."""
    pi = _policy(data, case)
    eta = occupancy_measure(case.mdp, pi)
    inflow = case.initial + case.gamma * np.einsum("sa,sat->t", eta, case.transitions)
    np.testing.assert_allclose(eta.sum(axis=1), inflow, rtol=0, atol=_mass_tol(case.gamma))
    d = eta.sum(axis=1)
    np.testing.assert_allclose(eta, d[:, None] * one_hot_policy(pi, case.n_actions), rtol=0, atol=_mass_tol(case.gamma))


@settings(max_examples=40, deadline=None)
@given(data=st.data(), case=mdp_cases(), kind=st.sampled_from(["deterministic", "stochastic"]))
def test_bellman_identity_theta_mu_equals_p0_V(data, case, kind):
    """theta . mu(pi) = p0 . V^pi (eq. 9), with V^pi both from irl_lab's policy
    evaluation and from a dense solve of the Bellman equation; same for an
    explicit state-action reward: sum eta R = p0 . V^pi."""
    pi = _policy(data, case, kind)
    theta = data.draw(thetas(case.n_features), label="theta")
    mu = feature_expectations(case.mdp, pi)
    V_lib = state_values(case.mdp, pi, theta=theta)
    V_ref = dense_policy_values(case.transitions, case.features @ theta, pi, case.gamma)
    scale = 1.0 + np.abs(case.features @ theta).max() / (1.0 - case.gamma)
    tol = 1e-11 * scale
    assert float(theta @ mu) == pytest.approx(float(case.initial @ V_lib), abs=tol)
    assert float(theta @ mu) == pytest.approx(float(case.initial @ V_ref), abs=tol)
    assert policy_value(case.mdp, pi, theta=theta) == pytest.approx(float(case.initial @ V_ref), abs=tol)
    assert policy_value(case.mdp, pi, theta=theta, normalize=True) == pytest.approx(
        (1 - case.gamma) * float(case.initial @ V_ref), abs=tol
    )
    np.testing.assert_allclose(feature_expectations(case.mdp, pi, normalize=True), (1 - case.gamma) * mu,
                               rtol=1e-14, atol=1e-15)
    R = np.random.default_rng(data.draw(st.integers(0, 10**6))).normal(size=(case.n_states, case.n_actions))
    eta = occupancy_measure(case.mdp, pi)
    V_R = dense_policy_values(case.transitions, R, pi, case.gamma)
    assert float(np.sum(eta * R)) == pytest.approx(float(case.initial @ V_R), abs=1e-11 * (1 + np.abs(R).max() / (1 - case.gamma)))


@FAST
@given(data=st.data(), case=mdp_cases())
def test_mu_is_the_discounted_feature_sum(data, case):
    """mu = sum_s d(s) phi(s) with d from the power series (a second route to eq. 8)."""
    pi = _policy(data, case)
    H = horizon_for(case.gamma, 1e-13)
    d_H = power_series_occupancy(case.transitions, pi, case.initial, case.gamma, H).sum(axis=1)
    mu_ref = sum(d_H[s] * case.features[s] for s in range(case.n_states))
    mu = feature_expectations(case.mdp, pi)
    phi_max = np.abs(case.features).max(axis=0)
    np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=(1e-13 + _mass_tol(case.gamma)) * (1 + phi_max.max() * case.n_states))


# ------------------------------------------------------------- evaluator reuse
@FAST
@given(data=st.data(), case=mdp_cases())
def test_reusing_the_policy_iteration_evaluator_gives_the_fresh_result(data, case):
    theta = data.draw(thetas(case.n_features), label="theta")
    res = policy_iteration(case.mdp, theta=theta)
    ev = res.evaluator
    assert ev is not None
    tol = _mass_tol(case.gamma)
    np.testing.assert_allclose(occupancy_measure(case.mdp, res.policy, evaluator=ev),
                               occupancy_measure(case.mdp, res.policy), rtol=0, atol=tol)
    np.testing.assert_allclose(occupancy_measure(case.mdp, res.policy, evaluator=ev, normalize=True),
                               occupancy_measure(case.mdp, res.policy, normalize=True), rtol=0, atol=tol)
    np.testing.assert_allclose(state_occupancy(case.mdp, res.policy, evaluator=ev),
                               state_occupancy(case.mdp, res.policy), rtol=0, atol=tol)
    mu_scale = 1 + np.abs(case.features).max()
    np.testing.assert_allclose(feature_expectations(case.mdp, res.policy, evaluator=ev),
                               feature_expectations(case.mdp, res.policy), rtol=0, atol=tol * mu_scale * case.n_states)
    assert policy_value(case.mdp, res.policy, theta=theta, evaluator=ev) == pytest.approx(
        policy_value(case.mdp, res.policy, theta=theta), abs=tol * mu_scale * case.n_states * (1 + np.abs(theta).sum())
    )
    # And it is the evaluator of that policy: its occupancy is the power series of res.policy.
    H = horizon_for(case.gamma, 1e-12)
    eta_H = power_series_occupancy(case.transitions, res.policy, case.initial, case.gamma, H)
    np.testing.assert_allclose(occupancy_measure(case.mdp, res.policy, evaluator=ev), eta_H, rtol=0, atol=2e-12 + tol)


def test_an_evaluator_of_another_policy_or_mdp_is_rejected():
    """Passing a stale evaluator must not silently return another policy's eta."""
    case = random_mdp_case(np.random.default_rng(7), 5, 3, 2, 0.8, density=0.5)
    mdp = case.mdp
    pi_a = np.array([0, 1, 2, 0, 1])
    pi_b = np.array([2, 2, 2, 2, 2])
    ev_a = PolicyEvaluator(mdp, pi_a)
    assert not np.allclose(occupancy_measure(mdp, pi_a), occupancy_measure(mdp, pi_b))
    for fn in (occupancy_measure, state_occupancy, feature_expectations):
        with pytest.raises(ValueError, match=r"evaluator.*policy"):
            fn(mdp, pi_b, evaluator=ev_a)
    with pytest.raises(ValueError, match=r"evaluator.*policy"):
        policy_value(mdp, pi_b, theta=np.ones(2), evaluator=ev_a)
    other = MDP(case.transitions, case.features, 0.5, case.initial)
    with pytest.raises(ValueError, match=r"evaluator.*MDP"):
        occupancy_measure(other, pi_a, evaluator=ev_a)
    # The same policy in stochastic form is the same policy.
    np.testing.assert_allclose(occupancy_measure(mdp, one_hot_policy(pi_a, 3), evaluator=ev_a),
                               occupancy_measure(mdp, pi_a), rtol=0, atol=1e-13)


# ------------------------------------------------------------------ edge cases
@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(max_gamma=0.0))
def test_gamma_zero_occupancy_is_the_first_step(data, case):
    assert case.gamma == 0.0
    pi = _policy(data, case)
    eta = occupancy_measure(case.mdp, pi)
    np.testing.assert_allclose(eta, case.initial[:, None] * one_hot_policy(pi, case.n_actions), rtol=0, atol=1e-15)
    np.testing.assert_allclose(feature_expectations(case.mdp, pi), case.features.T @ case.initial, rtol=0, atol=1e-14)
    np.testing.assert_allclose(occupancy_measure(case.mdp, pi, normalize=True), eta, rtol=0, atol=0)


@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(max_actions=1))
def test_single_action_occupancy(data, case):
    pi = data.draw(policies(case.n_states, 1))
    eta = occupancy_measure(case.mdp, pi)
    assert eta.shape == (case.n_states, 1)
    # One action: P_pi is T[:, 0, :] and eta solves (I - gamma P^T) d = p0 directly.
    d = np.linalg.solve(np.eye(case.n_states) - case.gamma * case.transitions[:, 0, :].T, case.initial)
    np.testing.assert_allclose(eta[:, 0], d, rtol=0, atol=_mass_tol(case.gamma))


@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(min_states=3))
def test_absorbing_states_keep_all_their_mass(data, case):
    """Start in an absorbing state s: it is visited at every step, so
    d = e_s / (1 - gamma) and eta(s, .) = pi(.|s) / (1 - gamma)."""
    S, A = case.n_states, case.n_actions
    s = data.draw(st.integers(0, S - 1), label="absorbing state")
    T = case.transitions.copy()
    T[s] = 0.0
    T[s, :, s] = 1.0
    mdp = MDP(T, case.features, case.gamma, np.eye(S)[s])
    pi = _policy(data, case)
    eta = occupancy_measure(mdp, pi)
    expected = np.zeros((S, A))
    expected[s] = one_hot_policy(pi, A)[s] / (1 - case.gamma)
    np.testing.assert_allclose(eta, expected, rtol=0, atol=_mass_tol(case.gamma))
    np.testing.assert_allclose(feature_expectations(mdp, pi), case.features[s] / (1 - case.gamma),
                               rtol=1e-12, atol=1e-12)


def test_two_state_chain_closed_form():
    """0 -> 1 with prob q, 1 -> 0 with prob q, else stay; p0 = e_0.
    By symmetry d(0) + d(1) = 1/(1-gamma) and d(0) - d(1) = 1/(1 - gamma (1 - 2q)),
    since the difference x_t = P(s_t=0) - P(s_t=1) evolves as x_{t+1} = (1 - 2q) x_t."""
    q, g = 0.3, 0.9
    T = np.array([[[1 - q, q]], [[q, 1 - q]]])
    mdp = MDP(T, np.eye(2), g, np.array([1.0, 0.0]))
    total, diff = 1 / (1 - g), 1 / (1 - g * (1 - 2 * q))
    d = np.array([(total + diff) / 2, (total - diff) / 2])
    np.testing.assert_allclose(occupancy_measure(mdp, np.zeros(2, int))[:, 0], d, rtol=1e-13)
    np.testing.assert_allclose(feature_expectations(mdp, np.zeros(2, int)), d, rtol=1e-13)
