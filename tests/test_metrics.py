"""Tests of irl_lab.metrics: value gap, expected value difference, disagreement, feature gap.

Every value is checked against a dense, independent computation from
``tests.reference`` (Bellman solves with numpy, brute force over all
deterministic policies, truncated power series for mu).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import (
    MDP,
    expected_value_difference,
    feature_expectation_gap,
    feature_expectations,
    optimal_policy,
    policy_disagreement,
    value_gap,
)
from tests.reference import (
    all_deterministic_policies,
    brute_force_values,
    dense_policy_values,
    horizon_for,
    one_hot_policy,
    power_series_occupancy,
)
from tests.strategies import mdp_cases, policies, rewards, thetas


def _start_value(case, policy, R):
    return float(case.initial @ dense_policy_values(case.transitions, R, policy, case.gamma))


# ------------------------------------------------------------------- value_gap
@settings(max_examples=40, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=8, max_actions=3))
def test_value_gap_matches_dense_bellman_solve(data, case):
    S, A = case.n_states, case.n_actions
    pi = data.draw(policies(S, A))
    ref = data.draw(policies(S, A))
    R = data.draw(rewards(S, A))
    expected = _start_value(case, ref, R) - _start_value(case, pi, R)
    got = value_gap(case.mdp, pi, ref, reward=R)
    assert got == pytest.approx(expected, abs=1e-8 * (1 + abs(expected)))
    got_n = value_gap(case.mdp, pi, ref, reward=R, normalize=True)
    assert got_n == pytest.approx((1 - case.gamma) * expected, abs=1e-8 * (1 + abs(expected)))
    # Antisymmetric, zero on the diagonal.
    assert value_gap(case.mdp, ref, pi, reward=R) == pytest.approx(-got, abs=1e-9 * (1 + abs(got)))
    assert value_gap(case.mdp, pi, pi, reward=R) == 0.0


@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=8, max_actions=3))
def test_value_gap_with_theta_equals_theta_dot_mu(data, case):
    """Second route: V(pi) = theta . mu(pi) (eq. 9), mu from the truncated power series."""
    S, A = case.n_states, case.n_actions
    pi, ref = data.draw(policies(S, A)), data.draw(policies(S, A))
    theta = data.draw(thetas(case.n_features))
    H = horizon_for(case.gamma, 1e-10)
    mu = {}
    for name, p in (("pi", pi), ("ref", ref)):
        eta = power_series_occupancy(case.transitions, p, case.initial, case.gamma, H)
        mu[name] = case.features.T @ eta.sum(axis=1)
    expected = theta @ (mu["ref"] - mu["pi"])
    got = value_gap(case.mdp, pi, ref, theta=theta)
    scale = 1 + np.abs(theta).sum() * np.abs(case.features).max() / (1 - case.gamma)
    assert got == pytest.approx(expected, abs=1e-7 * scale)


def test_value_gap_bad_arguments():
    mdp = _two_state_chain()
    with pytest.raises(ValueError, match="exactly one"):
        value_gap(mdp, [0, 0], [1, 0])
    with pytest.raises(ValueError, match="exactly one"):
        value_gap(mdp, [0, 0], [1, 0], theta=[1.0, 0.0], reward=[1.0, 0.0])
    with pytest.raises(ValueError, match="reference_policy"):
        value_gap(mdp, [0, 0], [2, 0], reward=[1.0, 0.0])
    with pytest.raises(ValueError, match="policy"):
        value_gap(mdp, [0, 0, 0], [1, 0], reward=[1.0, 0.0])
    with pytest.raises(ValueError, match="reward"):
        value_gap(mdp, [0, 0], [1, 0], reward=[1.0, 0.0, 3.0])


# --------------------------------------------------- expected_value_difference
def _two_state_chain(gamma=0.9):
    """State 0 (start) -> action 1 moves to the rewarding state 1, action 0 stays; 1 is absorbing."""
    T = np.zeros((2, 2, 2))
    T[0, 0, 0] = 1.0
    T[0, 1, 1] = 1.0
    T[1, :, 1] = 1.0
    return MDP(T, np.eye(2), gamma, [1.0, 0.0])


def test_evd_hand_computed():
    mdp = _two_state_chain(0.9)
    theta = np.array([0.0, 1.0])
    # V(1) = 1 / (1 - gamma) = 10. Optimal: go right at once, V(0) = gamma * 10 = 9; staying forever gets 0.
    assert expected_value_difference(mdp, np.array([1, 0]), theta=theta, normalize=False) == pytest.approx(0.0, abs=1e-12)
    assert expected_value_difference(mdp, np.array([0, 0]), theta=theta, normalize=False) == pytest.approx(9.0)
    assert expected_value_difference(mdp, np.array([0, 0]), theta=theta, normalize=True) == pytest.approx(0.9)  # (1-gamma) * 9
    # Moving with probability 1/2: V(0) = 0.9 (0.5 V(0) + 0.5 * 10), so V(0) = 4.5 / 0.55.
    half = np.array([[0.5, 0.5], [1.0, 0.0]])
    assert expected_value_difference(mdp, half, theta=theta, normalize=False) == pytest.approx(9.0 - 4.5 / 0.55)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=6, max_actions=3, min_gamma=0.1))
def test_evd_against_brute_force_over_all_policies(data, case):
    S, A = case.n_states, case.n_actions
    theta = data.draw(thetas(case.n_features))
    R = case.features @ theta
    pols = all_deterministic_policies(S, A)
    starts = brute_force_values(case.transitions, R, case.gamma, pols) @ case.initial
    best = starts.max()
    pi = data.draw(policies(S, A))
    expected = best - _start_value(case, pi, R)
    scale = 1 + np.abs(R).max() / (1 - case.gamma)
    got = expected_value_difference(case.mdp, pi, theta=theta, normalize=False)
    assert got == pytest.approx(expected, abs=1e-7 * scale)
    assert got >= -1e-9 * scale
    # Zero for an optimal policy, positive for a strictly worse deterministic one.
    assert abs(expected_value_difference(case.mdp, optimal_policy(case.mdp, theta=theta), theta=theta, normalize=True)) <= 1e-9 * scale
    worst = pols[int(np.argmin(starts))]
    if best - starts.min() > 1e-6 * scale:
        assert expected_value_difference(case.mdp, worst, theta=theta, normalize=True) > 0


def test_evd_reference_policy_and_errors():
    mdp = _two_state_chain(0.5)
    theta = np.array([0.0, 1.0])
    got = expected_value_difference(mdp, np.array([0, 0]), theta=theta, reference_policy=np.array([[0.5, 0.5], [1, 0]]), normalize=True)
    assert got == pytest.approx(value_gap(mdp, [0, 0], np.array([[0.5, 0.5], [1, 0]]), theta=theta, normalize=True))
    with pytest.raises(ValueError, match="theta"):
        expected_value_difference(mdp, np.array([0, 0]), theta=np.array([1.0, 2.0, 3.0]), normalize=True)
    with pytest.raises(ValueError, match="theta"):
        expected_value_difference(mdp, np.array([0, 0]), theta=np.array([np.nan, 1.0]), normalize=True)


# --------------------------------------------------------- policy_disagreement
def test_disagreement_identical_and_fully_different():
    a = np.array([0, 1, 2, 3, 1])
    assert policy_disagreement(a, a) == 0.0
    assert policy_disagreement(a, (a + 1) % 4) == 1.0
    assert policy_disagreement(a, np.array([0, 1, 2, 0, 0])) == pytest.approx(2 / 5)
    pi = np.array([[0.2, 0.8], [0.5, 0.5], [1.0, 0.0]])
    assert policy_disagreement(pi, pi) == 0.0
    assert policy_disagreement(np.eye(3)[[0, 1, 2]], np.eye(3)[[1, 2, 0]]) == 1.0


def test_disagreement_weighted_and_stochastic():
    a = np.array([0, 1, 1, 0])
    b = np.array([0, 0, 1, 1])
    w = np.array([1.0, 3.0, 0.0, 4.0])
    # Differences at states 1 and 3: (3 + 4) / 8.
    assert policy_disagreement(a, b, weights=w) == pytest.approx(7 / 8)
    assert policy_disagreement(a, b, weights=2 * w) == pytest.approx(7 / 8)
    # Stochastic against deterministic: 1 - pi(b(s)|s) per state, i.e. total variation.
    pi = np.array([[0.7, 0.3], [0.4, 0.6], [0.0, 1.0], [0.5, 0.5]])
    expected = np.mean([1 - pi[s, b[s]] for s in range(4)])
    assert policy_disagreement(pi, b) == pytest.approx(expected)
    assert policy_disagreement(b, pi) == pytest.approx(expected)
    # One-hot rows give exactly the deterministic rate.
    assert policy_disagreement(one_hot_policy(a, 2), one_hot_policy(b, 2)) == pytest.approx(0.5)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3)), min_size=1, max_size=30))
def test_disagreement_is_the_mismatch_rate(pairs):
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    expected = sum(x != y for x, y in pairs) / len(pairs)
    assert policy_disagreement(a, b) == pytest.approx(expected)
    assert policy_disagreement(one_hot_policy(a, 4), b) == pytest.approx(expected)


def test_disagreement_bad_arguments():
    with pytest.raises(ValueError, match="same states"):
        policy_disagreement(np.array([0, 1]), np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="weights"):
        policy_disagreement(np.array([0, 1]), np.array([0, 0]), weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="weights"):
        policy_disagreement(np.array([0, 1]), np.array([0, 0]), weights=[0.0, 0.0])
    with pytest.raises(ValueError, match="weights"):
        policy_disagreement(np.array([0, 1]), np.array([0, 0]), weights=[1.0])
    with pytest.raises(ValueError, match="policy_a"):
        policy_disagreement(np.array([[0.5, 0.6]]), np.array([0]))
    with pytest.raises(ValueError, match="policy_b"):
        policy_disagreement(np.array([0, 1]), np.array([0, -1]))
    with pytest.raises(ValueError, match="number of actions"):
        policy_disagreement(np.eye(2), np.eye(3)[:2])
    with pytest.raises(ValueError, match="empty"):
        policy_disagreement(np.array([], dtype=int), np.array([], dtype=int))


# ----------------------------------------------------- feature_expectation_gap
@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=8, max_actions=3))
def test_feature_gap_against_power_series(data, case):
    S, A = case.n_states, case.n_actions
    expert, pi = data.draw(policies(S, A)), data.draw(policies(S, A))
    H = horizon_for(case.gamma, 1e-11)

    def mu_norm(p):
        eta = power_series_occupancy(case.transitions, p, case.initial, case.gamma, H)
        return (1 - case.gamma) * case.features.T @ eta.sum(axis=1)

    mu_e = mu_norm(expert)
    expected = np.linalg.norm(mu_e - mu_norm(pi))
    tol = 1e-8 * (1 + np.abs(case.features).max())
    assert feature_expectation_gap(case.mdp, mu_e, pi, normalize=True, kind="policy") == pytest.approx(expected, abs=tol)
    # Zero for the expert, whether given as a policy or as its mu.
    assert feature_expectation_gap(case.mdp, mu_e, expert, normalize=True, kind="policy") == pytest.approx(0.0, abs=tol)
    assert feature_expectation_gap(case.mdp, mu_e, mu_e.copy(), normalize=True, kind="mu") == 0.0
    # The default units are unnormalised, for the inputs and the gap alike: 1/(1 - gamma) times the above.
    mu_e_raw = feature_expectations(case.mdp, expert)
    assert feature_expectation_gap(case.mdp, mu_e_raw, pi, kind="policy") == pytest.approx(
        expected / (1 - case.gamma), abs=tol / (1 - case.gamma)
    )


def test_feature_gap_auto_kind_resolves_k_equals_S():
    mdp = _two_state_chain(0.9)  # one-hot features: k == S == 2
    mu_right = feature_expectations(mdp, np.array([1, 0]), normalize=True)  # [0.1, 0.9]
    # An int array of shape (S,) is a policy, a float array of shape (k,) is mu.
    assert feature_expectation_gap(mdp, mu_right, np.array([1, 0]), normalize=True) == pytest.approx(0.0, abs=1e-12)
    assert feature_expectation_gap(mdp, mu_right, np.array([1.0, 0.0]), normalize=True) == pytest.approx(np.hypot(0.9, 0.9))
    assert feature_expectation_gap(mdp, mu_right, np.array([0, 0]), normalize=True) == pytest.approx(np.hypot(0.9, 0.9))
    with pytest.raises(ValueError, match="neither a policy"):
        feature_expectation_gap(mdp, mu_right, np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="mu_expert"):
        feature_expectation_gap(mdp, np.ones(3), np.array([1, 0]))
    with pytest.raises(ValueError, match="kind"):
        feature_expectation_gap(mdp, mu_right, np.array([1, 0]), kind="both")
    with pytest.raises(ValueError, match="policy_or_mu"):
        feature_expectation_gap(mdp, mu_right, np.array([2, 0]), kind="policy")
