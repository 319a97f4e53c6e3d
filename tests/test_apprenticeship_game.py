"""Tests of irl_lab.apprenticeship_game: LPAL and MWAL, the game-theoretic apprenticeship learners.

Independent checks: the LP value against the exact evaluation of the policy it
returns; the occupancy LP's constraints against the occupancy solver; LPAL's
v* against a brute force over deterministic policies (which cannot beat it)
and MWAL's bracket; MWAL's update against its formula.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import irl_lab
from tests.strategies import mdp_cases, random_mdp_case, random_stochastic_policy


@settings(max_examples=30, deadline=None)
@given(case=mdp_cases(max_gamma=0.95), seed=st.integers(0, 2**16))
def test_bellman_flow_constraints_hold_for_every_occupancy(case, seed):
    rng = np.random.default_rng(seed)
    pi = random_stochastic_policy(rng, case.n_states, case.n_actions)
    A_eq, b = irl_lab.bellman_flow_constraints(case.mdp, normalize=True)
    eta = irl_lab.occupancy_measure(case.mdp, pi, normalize=True)
    assert np.allclose(A_eq @ eta.ravel(), b, atol=1e-10)
    A_un, b_un = irl_lab.bellman_flow_constraints(case.mdp)
    eta_un = irl_lab.occupancy_measure(case.mdp, pi)
    assert np.allclose(A_un @ eta_un.ravel(), b_un, atol=1e-9)
    # Dense reference: sum_a x(s,a) - gamma sum P(s|s',a') x(s',a') = (1-gamma) p0(s).
    x = eta
    lhs = x.sum(axis=1) - case.gamma * np.einsum("uas,ua->s", case.transitions, x)
    assert np.allclose(lhs, (1 - case.gamma) * case.initial, atol=1e-10)


def _game_value(mdp, pi, mu_e, signs):
    return float(np.min(signs * (irl_lab.feature_expectations(mdp, pi, normalize=True) - mu_e)))


@settings(max_examples=25, deadline=None)
@given(case=mdp_cases(min_states=2, max_states=6, min_actions=1, max_actions=3, max_gamma=0.9),
       seed=st.integers(0, 2**16))
@pytest.mark.slow
def test_lpal_value_equals_exact_evaluation_and_beats_every_deterministic_policy(case, seed):
    rng = np.random.default_rng(seed)
    mdp = case.mdp
    signs = rng.choice([-1.0, 1.0], size=mdp.n_features)
    expert = random_stochastic_policy(rng, case.n_states, case.n_actions)
    mu_e = irl_lab.feature_expectations(mdp, expert, normalize=True)
    res = irl_lab.lpal(mdp, mu_e, signs=signs, normalize=True)
    # The LP's v against the exact evaluation of the policy it returns.
    assert np.isclose(res.value, _game_value(mdp, res.policy, mu_e, signs), atol=1e-6)
    assert np.allclose(res.mu, irl_lab.feature_expectations(mdp, res.policy, normalize=True))
    # The expert is feasible, so v* >= 0.
    assert res.value >= -1e-7
    # No deterministic policy does better (brute force on tiny MDPs).
    if case.n_actions ** case.n_states <= 800:
        grids = np.stack(np.meshgrid(*[np.arange(case.n_actions)] * case.n_states, indexing="ij"), -1)
        for pol in grids.reshape(-1, case.n_states):
            assert _game_value(mdp, pol, mu_e, signs) <= res.value + 1e-6
    # The multipliers: a simplex strategy, signed; theta . (mu - mu_E) = v (complementary slackness).
    w = signs * res.theta
    assert np.all(w >= -1e-12) and np.isclose(w.sum(), 1.0)
    assert np.isclose(res.theta @ (res.mu - mu_e), res.value, atol=1e-6)


def test_lpal_beats_the_expert_when_the_signs_are_known():
    """A world where one feature is 'good' and one 'bad': the expert is suboptimal on both."""
    w = irl_lab.worlds.terrain(8, 8, rng=np.random.default_rng(0))
    mdp = w.mdp
    theta = np.asarray(w.theta)
    # A mediocre expert: uniformly random.
    expert = np.full((mdp.n_states, mdp.n_actions), 1 / mdp.n_actions)
    mu_e = irl_lab.feature_expectations(mdp, expert, normalize=True)
    res = irl_lab.lpal(mdp, mu_e, signs=-np.ones(5), normalize=True)
    assert res.value > 0
    # The true theta <= 0 is |theta|_1 times a point of the signed simplex, so the
    # LPAL policy beats the expert under it by at least |theta|_1 v* > 0.
    assert np.all(theta <= 0)
    gain = theta @ (res.mu - mu_e)
    assert gain >= np.abs(theta).sum() * res.value - 1e-8
    assert gain > 0
    assert res.lp_size["n_variables"] == mdp.n_states * mdp.n_actions + 1
    assert res.lp_size["n_equalities"] == mdp.n_states and res.lp_size["n_inequalities"] == 5


def test_lpal_accepts_trajectories_and_rejects_bad_input(rng):
    case = random_mdp_case(rng, 5, 2, n_features=3)
    tr = irl_lab.sample_trajectories(case.mdp, np.zeros(5, dtype=int), 5, 30, rng)
    res = irl_lab.lpal(case.mdp, tr)
    assert np.allclose(res.mu_expert, irl_lab.empirical_feature_expectations(case.mdp, tr))
    # The two units agree: value and mu scale by (1 - gamma).
    nrm = irl_lab.lpal(case.mdp, tr, normalize=True)
    assert np.isclose(nrm.value, (1 - case.gamma) * res.value, atol=1e-7)
    assert np.allclose(nrm.mu, (1 - case.gamma) * res.mu, atol=1e-9)
    with pytest.raises(ValueError, match="signs"):
        irl_lab.lpal(case.mdp, res.mu_expert, signs=[1, 0, 1])
    with pytest.raises(ValueError, match="mu_expert"):
        irl_lab.lpal(case.mdp, np.ones(4))
    with pytest.raises(ValueError, match="highs_method"):
        irl_lab.lpal(case.mdp, res.mu_expert, highs_method="simplex")


# ----------------------------------------------------------------------- MWAL
def test_mwal_round_matches_its_formula():
    lw = np.log(np.array([0.2, 0.3, 0.5]))
    mu = np.array([0.5, 0.2, 0.3])
    mu_e = np.array([0.3, 0.3, 0.4])
    beta = 0.7
    out = irl_lab.mwal_round(lw, mu, mu_e, beta=beta)
    W = np.array([0.2, 0.3, 0.5]) * beta ** ((mu - mu_e + 2) / 4)
    assert np.allclose(np.exp(out) / np.exp(out).sum(), W / W.sum())
    # Signs flip which features are rewarded.
    out_s = irl_lab.mwal_round(lw, mu, mu_e, beta=beta, signs=np.array([-1.0, 1, 1]))
    W_s = np.array([0.2, 0.3, 0.5]) * beta ** ((np.array([-1, 1, 1]) * (mu - mu_e) + 2) / 4)
    assert np.allclose(np.exp(out_s) / np.exp(out_s).sum(), W_s / W_s.sum())
    with pytest.raises(ValueError, match="beta"):
        irl_lab.mwal_round(lw, mu, mu_e, beta=1.0)
    with pytest.raises(ValueError, match="\\[-2, 2\\]"):
        irl_lab.mwal_round(lw, mu * 10, mu_e, beta=beta)


@settings(max_examples=12, deadline=None)
@given(case=mdp_cases(min_states=3, max_states=8, min_actions=2, max_actions=3, min_features=2,
                      max_features=4, max_gamma=0.9), seed=st.integers(0, 2**16))
@pytest.mark.slow
def test_mwal_game_value_brackets_lpal_and_meets_its_guarantee(case, seed):
    rng = np.random.default_rng(seed)
    mdp = case.mdp
    if np.abs(case.features).max() > 1:
        mdp = irl_lab.MDP(case.transitions, case.features / np.abs(case.features).max(), case.gamma, case.initial)
    signs = rng.choice([-1.0, 1.0], size=mdp.n_features)
    expert = random_stochastic_policy(rng, case.n_states, case.n_actions)
    mu_e = irl_lab.feature_expectations(mdp, expert, normalize=True)
    res = irl_lab.mwal(mdp, mu_e, n_iter=60, signs=signs, normalize=True)
    v_star = irl_lab.lpal(mdp, mu_e, signs=signs, normalize=True).value
    # The mixture's margin >= its guarantee, and lower <= v* <= upper.
    assert res.value >= res.guarantee - 1e-9
    assert res.value <= v_star + 1e-6
    assert v_star <= res.value_upper + 1e-6
    assert res.guarantee <= res.average_payoff
    # The stationary policy has the mixture's feature expectations.
    assert np.allclose(irl_lab.feature_expectations(mdp, res.policy, normalize=True), res.mu, atol=1e-9)
    assert np.isclose(res.mixture_weights.sum(), 1.0) and len(res.policies) == 60
    # The per-round payoffs are the best responses' values w_t . signs (mu_t - mu_E).
    for w_t, mu_t, p in zip(res.history.w, res.history.mu, res.history.payoff):
        assert np.isclose(p, w_t @ (signs * (mu_t - mu_e)))


def test_mwal_converges_towards_v_star():
    w = irl_lab.worlds.terrain(8, 8, rng=np.random.default_rng(1))
    mdp = w.mdp
    expert = np.full((mdp.n_states, mdp.n_actions), 1 / mdp.n_actions)
    mu_e = irl_lab.feature_expectations(mdp, expert, normalize=True)
    v_star = irl_lab.lpal(mdp, mu_e, signs=-np.ones(5), normalize=True).value
    short = irl_lab.mwal(mdp, mu_e, n_iter=10, signs=-np.ones(5), normalize=True)
    long = irl_lab.mwal(mdp, mu_e, n_iter=200, signs=-np.ones(5), normalize=True)
    # Unnormalised input gives the same game, reported in unnormalised units.
    raw = irl_lab.mwal(mdp, mu_e / (1 - mdp.gamma), n_iter=10, signs=-np.ones(5))
    assert np.isclose(raw.value * (1 - mdp.gamma), short.value)
    assert np.allclose(raw.mu * (1 - mdp.gamma), short.mu)
    assert long.value_upper - long.value <= short.value_upper - short.value + 1e-12
    assert long.value > 0.5 * v_star > 0
    # It beats the uniform expert under the true cost.
    assert np.asarray(w.theta) @ (long.mu - mu_e) > 0


def test_mwal_rejects_features_outside_unit_box(rng):
    case = random_mdp_case(rng, 4, 2, n_features=2)
    mdp = irl_lab.MDP(case.transitions, 3 * np.ones((4, 2)), 0.9, case.initial)
    with pytest.raises(ValueError, match="features"):
        irl_lab.mwal(mdp, np.ones(2), n_iter=3)
