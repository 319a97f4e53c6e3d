"""Tests of the library functions that replaced computations made inline in the book.

* ``hinge_objective`` (eq. 34-37 with slacks eliminated, eq. 40) against a hand
  computation and against the SVM of eq. 18 solved by :func:`soft_svm`;
* ``loss_augmented_reward`` against the value that loss-augmented planning
  reports and against a plain loop;
* ``equivalent_actions`` against a dense comparison of transition rows;
* ``closest_iterate`` against a loop over a run's policies.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

import irl_lab
from irl_lab import worlds
from tests.strategies import mdp_cases


# --------------------------------------------------------------- hinge_objective
def test_hinge_objective_by_hand():
    X = np.array([[1.0, 0.0], [0.0, 2.0]])
    theta = np.array([0.5, 0.5])
    # 0.1 / 2 * 0.5 + mean(max(0, 1 - 0.5), max(0, 1 - 1)) = 0.025 + 0.25
    assert irl_lab.hinge_objective(theta, X, lam=0.1) == pytest.approx(0.275)
    # Structured margins (eq. 37): 0.025 + mean(max(0, 2 - 0.5), max(0, 0.5 - 1))
    assert irl_lab.hinge_objective(theta, X, lam=0.1, margins=[2.0, 0.5]) == pytest.approx(0.775)


def test_hinge_objective_is_minimised_by_the_svm():
    """Eq. 18 on mirrored data is eq. 40 with lam = 1 / (C n): same minimiser, scaled value."""
    rng = np.random.default_rng(0)
    X = rng.normal([0.6, 0.3], 0.5, size=(15, 2))
    C = 0.7
    svm = irl_lab.soft_svm(np.vstack([X, -X]), np.r_[np.ones(15), -np.ones(15)], C=C)
    lam = 1.0 / (C * len(X))
    best = irl_lab.hinge_objective(svm.w, X, lam=lam)
    assert svm.objective == pytest.approx(2 * C * len(X) * best, rel=1e-5)
    for d in rng.normal(size=(50, 2)) * 1e-2:
        assert irl_lab.hinge_objective(svm.w + d, X, lam=lam) >= best - 1e-7


def test_hinge_objective_rejects_bad_input():
    X = np.ones((3, 2))
    with pytest.raises(ValueError, match="lam"):
        irl_lab.hinge_objective(np.zeros(2), X, lam=-1.0)
    with pytest.raises(ValueError, match="theta"):
        irl_lab.hinge_objective(np.zeros(3), X, lam=0.1)
    with pytest.raises(ValueError, match="margins"):
        irl_lab.hinge_objective(np.zeros(2), X, lam=0.1, margins=[1.0, -1.0, 1.0])


# --------------------------------------------------------- loss_augmented_reward
def test_loss_augmented_reward_matches_planning():
    world = worlds.terrain(8, 8, rng=np.random.default_rng(1), slip=0.1)
    mdp = world.mdp
    expert = irl_lab.optimal_policy(mdp, theta=world.theta)
    loss = irl_lab.hamming_loss(mdp, expert)
    theta = 0.5 * world.theta
    r = irl_lab.loss_augmented_reward(mdp, loss, theta=theta)
    S, A = mdp.n_states, mdp.n_actions
    for s in range(S):
        for a in range(A):
            assert r[s, a] == pytest.approx(mdp.features[s] @ theta + loss[s, a])
    plan = irl_lab.loss_augmented_planning(mdp, loss, theta=theta)
    # The planner's optimum is the value of its occupancy under this reward ...
    assert np.sum(r * plan.eta) == pytest.approx(plan.value, rel=1e-9)
    # ... and no other policy does better under it.
    for pi in np.random.default_rng(2).integers(A, size=(20, S)):
        assert np.sum(r * irl_lab.occupancy_measure(mdp, pi)) <= plan.value + 1e-8


def test_loss_augmented_reward_rejects_a_bad_loss():
    mdp = worlds.ng_russell().mdp
    with pytest.raises(ValueError, match="loss"):
        irl_lab.loss_augmented_reward(mdp, np.zeros((3, 3)), theta=np.zeros(mdp.n_features))


# ------------------------------------------------------------ equivalent_actions
@settings(max_examples=30, deadline=None)
@given(case=mdp_cases(max_states=8, max_actions=4))
def test_equivalent_actions_matches_dense_rows(case):
    mdp = case.mdp
    P = mdp.dense_transitions()  # (S, A, S)
    same = irl_lab.equivalent_actions(mdp)
    S, A = mdp.n_states, mdp.n_actions
    for s in range(S):
        for a in range(A):
            for b in range(A):
                assert same[s, a, b] == bool(np.all(np.abs(P[s, a] - P[s, b]) <= 1e-12))


def test_equivalent_actions_in_a_corner():
    grid = worlds.ng_russell()
    same = irl_lab.equivalent_actions(grid.mdp)
    corner = int(np.flatnonzero((grid.state_cell == [4, 0]).all(axis=1))[0])  # bottom left
    # "down" (2) and "left" (3) both bump into a wall there, and slip the same way.
    assert same[corner, 2, 3] and not same[corner, 0, 2]


# --------------------------------------------------------------- closest_iterate
def test_closest_iterate_matches_a_loop():
    world = worlds.abbeel_ng(size=16, macro=4, rng=np.random.default_rng(0))
    mdp = world.mdp
    expert = irl_lab.optimal_policy(mdp, theta=world.theta)
    mu_E = irl_lab.feature_expectations(mdp, expert, normalize=True)
    run = irl_lab.max_margin_irl(mdp, mu_E, method="projection", epsilon=1e-3, max_iter=8,
                                 normalize=True, rng=np.random.default_rng(1))
    pick = irl_lab.closest_iterate(run)
    dist = [np.linalg.norm(irl_lab.feature_expectations(mdp, pi, normalize=True) - mu_E)
            for pi in run.policies[1:]]
    assert pick.iteration == int(np.argmin(dist)) + 1
    assert pick.distance == pytest.approx(min(dist), abs=1e-9)
    assert np.linalg.norm(pick.theta) == pytest.approx(1.0)
    assert np.array_equal(pick.policy, run.policies[pick.iteration])
    # The policy was planned for those weights: it is optimal for them.
    best = irl_lab.optimal_policy(mdp, theta=pick.theta)
    assert irl_lab.policy_value(mdp, pick.policy, theta=pick.theta) == pytest.approx(
        irl_lab.policy_value(mdp, best, theta=pick.theta), rel=1e-8)
    with pytest.raises(ValueError, match="result"):
        irl_lab.closest_iterate(mu_E)
