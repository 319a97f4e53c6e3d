"""Tests of irl_lab.linear_irl (lp_irl), Ng & Russell's (2000) linear-programming IRL.

Independent checks: the optimality constraints are verified with dense numpy
Q-values (not the LP's own margins); the LP optimum is compared with a dense
formulation solved by scipy.optimize.linprog written from the paper's
formula; the three formulations (eq. 1, 2, 3 of the lecture) must reach the
same optimum.
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import irl_lab
from irl_lab import MDP, lp_irl, optimal_policy, value_iteration
from tests.reference import dense_policy_values
from tests.strategies import random_mdp_case


# ------------------------------------------------------------------ worlds
def ng_russell_grid(size=5, slip=0.3, gamma=0.9):
    """Ng & Russell's (2000) 5x5 grid, built here from the paper's description.

    Compass moves (up, right, down, left); with probability ``slip`` the move
    is uniformly random; moves off the grid stay put; reward 1 in the
    upper-right cell, uniform p0.
    """
    S, A = size * size, 4
    deltas = [(-1, 0), (0, 1), (1, 0), (0, -1)]
    T = np.zeros((S, A, S))
    for r in range(size):
        for c in range(size):
            s = r * size + c
            nxt = [min(max(r + dr, 0), size - 1) * size + min(max(c + dc, 0), size - 1) for dr, dc in deltas]
            for a in range(A):
                T[s, a, nxt[a]] += 1 - slip
                for b in range(A):
                    T[s, a, nxt[b]] += slip / A
    R = np.zeros(S)
    R[size - 1] = 1.0
    return MDP(T, np.eye(S), gamma, np.full(S, 1.0 / S)), T, R


def dense_q(T, R, policy, gamma):
    """Q^pi(s, a) = R(s) + gamma sum_s' T[s, a, s'] V^pi(s') by a dense solve."""
    V = dense_policy_values(T, R, policy, gamma)
    return R[:, None] + gamma * np.einsum("sat,t->sa", T, V)


def paper_objective(T, R, pi, gamma, lam):
    """sum_s min_{a != pi(s)} (P_pi(s) - P_a(s)) (I - gamma P_pi)^{-1} R - lam ||R||_1, straight from the paper."""
    S, A, _ = T.shape
    P_pi = T[np.arange(S), pi]
    V = np.linalg.solve(np.eye(S) - gamma * P_pi, R)
    total = 0.0
    for s in range(S):
        total += min((P_pi[s] - T[s, a]) @ V for a in range(A) if a != pi[s])
    return total - lam * np.abs(R).sum()


def linprog_lp_irl(T, pi, gamma, r_max, lam):
    """Optimal value of Ng & Russell's LP via scipy.optimize.linprog, variables z = (R, t, u)."""
    S, A, _ = T.shape
    P_pi = T[np.arange(S), pi]
    Minv = np.linalg.inv(np.eye(S) - gamma * P_pi)
    rows_le, rhs = [], []
    for s in range(S):
        for a in range(A):
            if a == pi[s]:
                continue
            g = (P_pi[s] - T[s, a]) @ Minv  # margin(s, a) = g . R
            rows_le.append(np.concatenate([-g, np.zeros(2 * S)]))  # g.R >= 0
            rhs.append(0.0)
            e = np.zeros(S)
            e[s] = 1.0
            rows_le.append(np.concatenate([-g, e, np.zeros(S)]))  # t_s <= g.R
            rhs.append(0.0)
    I = np.eye(S)
    Z = np.zeros((S, S))
    rows_le += list(np.hstack([I, Z, -I])) + list(np.hstack([-I, Z, -I]))  # |R| <= u
    rhs += [0.0] * (2 * S)
    c = np.concatenate([np.zeros(S), -np.ones(S), lam * np.ones(S)])
    bounds = [(-r_max, r_max)] * S + [(None, None)] * S + [(0, None)] * S
    res = linprog(c, A_ub=np.array(rows_le), b_ub=np.array(rhs), bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return -res.fun


def transition_equivalent(T, pi_a, pi_b):
    """True where the two policies' actions have identical transition rows."""
    S = T.shape[0]
    return np.all(np.isclose(T[np.arange(S), pi_a], T[np.arange(S), pi_b], atol=1e-12), axis=1)


@pytest.fixture(scope="module")
def grid():
    mdp, T, R = ng_russell_grid()
    expert = optimal_policy(mdp, reward=R)
    return mdp, T, R, expert


# ------------------------------------------------------------------ 5x5 grid
@pytest.mark.parametrize("lam", [0.0, 1.05])
def test_expert_optimal_under_recovered_reward(grid, lam):
    mdp, T, R_true, expert = grid
    res = lp_irl(mdp, expert, lam=lam)
    assert res.status == "optimal"
    R = res.reward
    assert R.shape == (25,)
    assert np.all(np.abs(R) <= 1.0 + 1e-9)
    # Constraints (eq. 1): the expert's action maximises Q under R, checked by a dense solve.
    Q = dense_q(T, R, expert, mdp.gamma)
    assert np.all(Q[np.arange(25), expert][:, None] >= Q - 1e-9)
    # Hence the expert attains the optimal value under R (a second, planning-based route).
    V_star = value_iteration(mdp, reward=R, tol=1e-12).values
    np.testing.assert_allclose(dense_policy_values(T, R, expert, mdp.gamma), V_star, atol=1e-9)
    # The reported objective equals the paper's formula evaluated at the returned R.
    assert res.objective == pytest.approx(paper_objective(T, R, expert, mdp.gamma, lam), abs=1e-7)
    # Where the LP leaves a strictly positive margin, R's optimal policy is the expert's.
    strict = res.min_margins > 1e-6
    assert strict.mean() > 0.8
    pi_R = optimal_policy(mdp, reward=R)
    assert np.all(transition_equivalent(T, pi_R, expert)[strict])
    # The reward is largest where the true reward is (the paper's Fig. 2).
    assert np.argmax(R) == np.argmax(R_true) or R[np.argmax(R_true)] == pytest.approx(R.max(), abs=1e-9)


@pytest.mark.parametrize("lam", [0.0, 1.05])
def test_strict_margin_recovers_the_expert_exactly(grid, lam):
    mdp, T, _, expert = grid
    res = lp_irl(mdp, expert, lam=lam, margin_floor=1e-3)
    pi_R = optimal_policy(mdp, reward=res.reward)
    # The recovered reward's optimal policy equals the expert's (up to actions with identical transitions).
    assert np.all(transition_equivalent(T, pi_R, expert))
    distinct = ~np.all(np.isclose(T, T[np.arange(25), expert][:, None, :], atol=1e-12), axis=2)
    assert np.all(res.margins[distinct] >= 1e-3 - 1e-9)
    # The floor costs objective: never more than the unconstrained optimum.
    assert res.objective <= lp_irl(mdp, expert, lam=lam).objective + 1e-9


@pytest.mark.parametrize("lam", [0.0, 0.5, 1.05])
def test_formulations_and_linprog_agree(grid, lam):
    mdp, T, _, expert = grid
    ref = linprog_lp_irl(T, expert, mdp.gamma, 1.0, lam)
    for formulation in ("payoff", "q", "inverse"):
        res = lp_irl(mdp, expert, lam=lam, formulation=formulation)
        assert res.objective == pytest.approx(ref, rel=1e-7, abs=1e-8), formulation
        assert res.max_violation <= 1e-9
    # The same LP with Clarabel, an interior-point solver.
    assert lp_irl(mdp, expert, lam=lam, solver="CLARABEL").objective == pytest.approx(ref, rel=1e-6, abs=1e-7)


def test_lp_beats_the_true_reward(grid):
    """The true reward (scaled to r_max) is feasible, so the LP optimum is at least its objective."""
    mdp, T, R_true, expert = grid
    for lam in (0.0, 1.05):
        res = lp_irl(mdp, expert, lam=lam)
        assert res.objective >= paper_objective(T, R_true, expert, mdp.gamma, lam) - 1e-9


def test_large_penalty_gives_zero_reward(grid):
    """Above a derived threshold lambda* the unique optimum is R = 0 (Ng & Russell's remark on lambda).

    Sum_s t_s <= sum_s |G_s . R| <= c ||R||_1 with c the largest column sum of
    |G| over each state's worst row, so lambda > c makes any R != 0 worse than 0.
    """
    mdp, T, _, expert = grid
    S, A = 25, 4
    P_pi = T[np.arange(S), expert]
    G = np.einsum("sat,tu->sau", P_pi[:, None, :] - T, np.linalg.inv(np.eye(S) - mdp.gamma * P_pi))
    c = np.abs(G).max(axis=1).sum(axis=0).max()
    res = lp_irl(mdp, expert, lam=c * 1.01)
    np.testing.assert_allclose(res.reward, 0.0, atol=1e-9)
    assert res.objective == pytest.approx(0.0, abs=1e-9)
    # Far below it the reward is not zero.
    assert np.abs(lp_irl(mdp, expert, lam=0.0).reward).max() > 0.5


def test_with_the_worlds_package():
    worlds = pytest.importorskip("irl_lab.worlds")
    world = worlds.ng_russell()
    mdp = world.mdp
    expert = optimal_policy(mdp, theta=world.theta)
    res = lp_irl(mdp, expert, lam=1.05, margin_floor=1e-3)
    T = mdp.dense_transitions()
    assert np.all(transition_equivalent(T, optimal_policy(mdp, reward=res.reward), expert))
    ref = linprog_lp_irl(T, expert, mdp.gamma, 1.0, 1.05)
    assert lp_irl(mdp, expert, lam=1.05).objective == pytest.approx(ref, rel=1e-7, abs=1e-8)


# ------------------------------------------------------------- random MDPs
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(2, 7), A=st.integers(2, 3),
       gamma=st.floats(0.1, 0.95), lam=st.sampled_from([0.0, 0.3]),
       formulation=st.sampled_from(["payoff", "q", "inverse"]))
def test_random_mdps(seed, S, A, gamma, lam, formulation):
    rng = np.random.default_rng(seed)
    case = random_mdp_case(rng, S, A, 2, gamma, density=0.5)
    R_true = rng.uniform(-1, 1, size=S)
    expert = optimal_policy(case.mdp, reward=R_true)
    res = lp_irl(case.mdp, expert, lam=lam, formulation=formulation)
    Q = dense_q(case.transitions, res.reward, expert, gamma)
    tol = 1e-7 / (1 - gamma)
    assert np.all(Q[np.arange(S), expert][:, None] >= Q - tol)
    assert np.all(np.abs(res.reward) <= 1 + 1e-9)
    ref = linprog_lp_irl(case.transitions, expert, gamma, 1.0, lam)
    assert res.objective == pytest.approx(ref, rel=1e-6, abs=tol)
    assert res.objective >= paper_objective(case.transitions, R_true, expert, gamma, lam) - tol


def test_feature_basis():
    mdp, T, R_true = ng_russell_grid()
    expert = optimal_policy(mdp, reward=R_true)
    # With one indicator feature per state, alpha is R and the LP is the same.
    full = lp_irl(mdp, expert, lam=0.5, basis="features")
    assert full.objective == pytest.approx(lp_irl(mdp, expert, lam=0.5).objective, rel=1e-7)
    np.testing.assert_allclose(full.reward, mdp.features @ full.alpha)
    # A two-feature basis (row, column distance to the goal corner) with the soft penalty of §4.
    r, c = np.divmod(np.arange(25), 5)
    phi = np.stack([-(r / 4.0), (c / 4.0)], axis=1)
    small = MDP(T, phi, 0.9, np.full(25, 1 / 25))
    res = lp_irl(small, expert, basis="features", soft_penalty=2.0)
    assert res.alpha.shape == (2,)
    np.testing.assert_allclose(res.reward, phi @ res.alpha)
    # Reported objective = sum_s p(min margin) recomputed from the dense formula, p(x) = min(x, 2x).
    P_pi = T[np.arange(25), expert]
    V = np.linalg.solve(np.eye(25) - 0.9 * P_pi, res.reward)
    mins = np.array([min((P_pi[s] - T[s, a]) @ V for a in range(4) if a != expert[s]) for s in range(25)])
    assert res.objective == pytest.approx(np.minimum(mins, 2 * mins).sum(), abs=1e-8)
    assert res.objective >= 0.0 - 1e-12  # alpha = 0 is feasible with objective 0
    # The goal is up and to the right: both weights point there.
    assert res.alpha[0] > 0 and res.alpha[1] > 0


# --------------------------------------------------------------- arguments
def test_bad_arguments(grid):
    mdp, T, _, expert = grid
    with pytest.raises(ValueError, match="r_max"):
        lp_irl(mdp, expert, r_max=-1.0)
    with pytest.raises(ValueError, match="r_max"):
        lp_irl(mdp, expert, r_max=0.0)
    with pytest.raises(ValueError, match="r_max"):
        lp_irl(mdp, expert, r_max=np.nan)
    with pytest.raises(ValueError, match="lam"):
        lp_irl(mdp, expert, lam=-0.1)
    with pytest.raises(ValueError, match="margin_floor"):
        lp_irl(mdp, expert, margin_floor=-1e-3)
    with pytest.raises(ValueError, match="soft_penalty"):
        lp_irl(mdp, expert, soft_penalty=0.5)
    with pytest.raises(ValueError, match="margin_floor"):
        lp_irl(mdp, expert, soft_penalty=2.0, margin_floor=0.1)
    with pytest.raises(ValueError, match="formulation"):
        lp_irl(mdp, expert, formulation="dual")
    with pytest.raises(ValueError, match="basis"):
        lp_irl(mdp, expert, basis="kernel")
    with pytest.raises(ValueError, match="solver"):
        lp_irl(mdp, expert, solver="NOPE")
    with pytest.raises(ValueError, match="expert_policy"):
        lp_irl(mdp, expert[:-1])
    with pytest.raises(ValueError, match="expert_policy"):
        lp_irl(mdp, np.full(25, 4))
    with pytest.raises(ValueError, match="deterministic"):
        lp_irl(mdp, np.full((25, 4), 0.25))
    # A one-hot (S, A) expert is accepted and means the same.
    one_hot = np.eye(4)[expert]
    assert lp_irl(mdp, one_hot).objective == pytest.approx(lp_irl(mdp, expert).objective)
    with pytest.raises(ValueError, match="gamma > 0"):
        lp_irl(MDP(T, np.eye(25), 0.0, np.full(25, 1 / 25)), expert)
    with pytest.raises(ValueError, match="two actions"):
        lp_irl(MDP(T[:, :1], np.eye(25), 0.9, np.full(25, 1 / 25)), np.zeros(25, dtype=int))


def test_infeasible_margin_floor_raises_solver_error(grid):
    mdp, _, _, expert = grid
    with pytest.raises(irl_lab.SolverError, match="HIGHS.*infeasible.*margin_floor"):
        lp_irl(mdp, expert, margin_floor=1.0)
