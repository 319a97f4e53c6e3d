"""The certificates of policy iteration and PolicyEvaluator, checked against dense references.

``policy_iteration`` reports ``bellman_residual`` and ``value_error_bound`` (a bound on
``||V* - V||_inf``); ``PolicyEvaluator`` reports residual bounds on its values and occupancy,
and with ``base=`` solves by a low-rank (Woodbury) update of another policy's LU, falling back
to a factorisation. Each bound is compared with the true error from dense value iteration / solves.
"""
from __future__ import annotations

import numpy as np
import pytest

from irl_lab import PolicyEvaluator, policy_iteration
from irl_lab.worlds import abbeel_ng
from tests.reference import dense_policy_values, dense_value_iteration
from tests.strategies import random_mdp_case


@pytest.mark.parametrize("seed", range(6))
def test_policy_iteration_certificate_bounds_the_true_error(seed):
    rng = np.random.default_rng(seed)
    case = random_mdp_case(rng, int(rng.integers(3, 12)), int(rng.integers(1, 4)), gamma=0.95)
    R = rng.normal(size=(case.mdp.n_states, case.mdp.n_actions))
    V_star, _ = dense_value_iteration(case.transitions, R, case.gamma)
    for tol in (None, 1e-3, 0.5):
        res = policy_iteration(case.mdp, reward=R, tol=tol)
        Q = R + case.gamma * np.einsum("sat,t->sa", case.transitions, res.values)
        assert res.bellman_residual == pytest.approx(float(np.max(Q.max(axis=1) - res.values)), abs=1e-12)
        if tol is not None:
            assert res.bellman_residual <= tol + 1e-12
        # The bound holds for the values returned and for the returned policy's true values.
        err = float(np.max(np.abs(V_star - res.values)))
        assert err <= res.value_error_bound + 1e-12
        V_pol = dense_policy_values(case.transitions, R, res.policy, case.gamma)
        assert float(np.max(V_star - V_pol)) <= res.value_error_bound + 1e-12
        assert res.n_factorizations >= res.n_iter


def test_policy_iteration_tol_errors():
    case = random_mdp_case(np.random.default_rng(0), 4, 2)
    for bad in (-1.0, float("nan"), float("inf"), "x"):
        with pytest.raises(ValueError, match="tol must be"):
            policy_iteration(case.mdp, theta=np.ones(3), tol=bad)


def test_evaluator_error_bounds_hold():
    rng = np.random.default_rng(1)
    case = random_mdp_case(rng, 30, 3, gamma=0.99)
    R = rng.normal(size=(30, 3))
    pi = rng.integers(0, 3, size=30)
    ev = PolicyEvaluator(case.mdp, pi)
    V = ev.values(R)
    V_ref = dense_policy_values(case.transitions, R, pi, case.gamma)
    assert np.max(np.abs(V - V_ref)) <= ev.value_error_bound + 1e-13
    d = ev.state_occupancy()
    P_pi = case.transitions[np.arange(30), pi]
    d_ref = np.linalg.solve(np.eye(30) - case.gamma * P_pi.T, case.initial)
    assert np.sum(np.abs(d - d_ref)) <= ev.occupancy_error_bound + 1e-12
    assert ev.value_error_bound <= 1e-10 * np.max(np.abs(R)) and ev.occupancy_error_bound <= 1e-10


def test_evaluator_reusing_a_base_factorisation_matches_a_fresh_one():
    w = abbeel_ng(size=32, macro=8, rng=np.random.default_rng(4))
    mdp = w.mdp
    R = np.broadcast_to(w.reward()[:, None], (mdp.n_states, mdp.n_actions))
    res = policy_iteration(mdp, theta=w.theta)
    base = PolicyEvaluator(mdp, res.policy)  # its own LU, so update ranks count from this policy
    for n_changed in (1, 5, 24, 25, 200):
        pi = res.policy.copy()
        idx = np.random.default_rng(n_changed).choice(mdp.n_states, n_changed, replace=False)
        pi[idx] = (pi[idx] + 1) % mdp.n_actions
        fresh = PolicyEvaluator(mdp, pi)
        reuse = PolicyEvaluator(mdp, pi, base=base)
        V, V_ref = reuse.values(R), fresh.values(R)
        assert np.max(np.abs(V - V_ref)) <= reuse.value_error_bound + fresh.value_error_bound + 1e-13
        d, d_ref = reuse.state_occupancy(), fresh.state_occupancy()
        assert np.sum(np.abs(d - d_ref)) <= reuse.occupancy_error_bound + fresh.occupancy_error_bound + 1e-12
        # Up to MAX_RANK changed rows: the update, k solves for C and two per right-hand side;
        # more: a factorisation of its own.
        if n_changed <= PolicyEvaluator.MAX_RANK:
            assert reuse.n_factorizations == 0 and reuse.update_rank == n_changed
            assert n_changed + 4 <= reuse.n_base_solves <= n_changed + 8
        else:
            assert reuse.n_factorizations == 1 and reuse.update_rank is None and reuse.n_base_solves == 0
        # An evaluator built on an updated one reuses the same LU (ranks add up against the root).
        again = PolicyEvaluator(mdp, pi, base=reuse)
        np.testing.assert_allclose(again.values(R), V_ref, rtol=0, atol=1e-10)


def test_evaluator_falls_back_to_a_factorisation(monkeypatch):
    w = abbeel_ng(size=16, macro=4, rng=np.random.default_rng(0))
    mdp = w.mdp
    R = np.broadcast_to(w.reward()[:, None], (mdp.n_states, mdp.n_actions))
    base = PolicyEvaluator(mdp, np.zeros(mdp.n_states, dtype=np.int64))
    pi = base.actions.copy()
    pi[:3] = 1
    # An update whose solves cannot meet the residual target (here: a target no solve meets)
    # ends in a factorisation, and the answer is the LU's.
    ev = PolicyEvaluator(mdp, pi, base=base)
    assert ev.update_rank == 3 and ev.n_factorizations == 0
    monkeypatch.setattr(PolicyEvaluator, "RTOL", 0.0)
    V = ev.values(R)
    assert ev.n_factorizations == 1 and ev.update_rank is None
    monkeypatch.undo()
    np.testing.assert_allclose(V, PolicyEvaluator(mdp, pi).values(R), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="base must be a PolicyEvaluator"):
        PolicyEvaluator(mdp, pi, base="lu")
    with pytest.raises(ValueError, match="base was built for a different MDP"):
        PolicyEvaluator(abbeel_ng(size=16, macro=4, rng=np.random.default_rng(1)).mdp, pi, base=base)
