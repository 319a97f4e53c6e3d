"""Tests of mmp(method="cutting-plane"): the 1-slack structural-SVM cutting-plane method.

Checked two independent ways: against the exact Bellman-flow QP (Clarabel) on random small
MDPs and terrain maps, and through its certificate (the reported lower and upper bounds must
bracket the QP's optimum, and the upper bound is c(theta) evaluated by planning).
"""
from __future__ import annotations

import numpy as np
import pytest

from irl_lab import Demonstration, mmp, mmp_objective, optimal_policy
from irl_lab.worlds import terrain
from tests.test_max_margin_planning import random_demo, random_demos


def _terrain_demos(rng: np.random.Generator, n: int, maps: int = 2) -> list:
    """Expert routes (optimal under the true terrain costs) on ``maps`` random n x n terrain maps."""
    worlds = [terrain(n, n, rng=rng) for _ in range(maps)]
    return [Demonstration.from_policy(w.mdp, optimal_policy(w.mdp, theta=w.theta)) for w in worlds]


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("lam", [0.1, 0.01])
def test_cutting_plane_agrees_with_the_qp(seed, lam):
    rng = np.random.default_rng(seed)
    true = rng.normal(size=3)
    demos = random_demos(rng, true)
    qp = mmp(demos, lam=lam, method="qp")
    cp = mmp(demos, lam=lam, method="cutting-plane", gap=1e-6, n_iter=500)
    assert cp.status == "optimal" and cp.method == "cutting-plane"
    assert cp.gap <= 1e-6
    c_star = qp.objective
    # The certificate brackets the exact optimum (up to the QP solver's own accuracy).
    slack = 1e-7 * (1 + abs(c_star))
    assert cp.lower_bound <= c_star + slack
    assert cp.upper_bound >= c_star - slack
    # The objective is c(theta) evaluated by planning, and agrees with the QP to 1e-4 relative.
    assert cp.objective == pytest.approx(mmp_objective(cp.theta, demos, lam=lam), rel=1e-12)
    assert cp.objective == pytest.approx(c_star, rel=1e-4, abs=1e-8)
    # Strong convexity turns the objective gap into a bound on theta: ||theta - theta*||^2 <= 2 gap / lam.
    assert np.linalg.norm(cp.theta - qp.theta) ** 2 <= 2 * max(cp.objective - c_star, 0) / lam + 1e-6


def test_cutting_plane_on_terrain_maps_matches_the_qp_and_its_bounds_are_monotone():
    demos = _terrain_demos(np.random.default_rng(7), 12)
    qp = mmp(demos, lam=0.1, method="qp")
    cp = mmp(demos, lam=0.1, method="cutting-plane", gap=1e-5, n_iter=500)
    assert cp.status == "optimal"
    assert cp.lower_bound <= qp.objective + 1e-7 * (1 + qp.objective) <= cp.upper_bound + 2e-7 * (1 + qp.objective)
    assert cp.objective == pytest.approx(qp.objective, rel=1e-4)
    assert np.all(np.diff(cp.history.lower_bound) >= 0)
    assert np.all(np.diff(cp.history.upper_bound) <= 0)
    # Every iteration's objective is an upper bound of the optimum (it is c at that iterate).
    assert np.all(cp.history.objective >= qp.objective - 1e-7 * (1 + qp.objective))


def test_a_time_or_iteration_cap_still_returns_a_valid_certificate():
    demos = _terrain_demos(np.random.default_rng(3), 10)
    qp = mmp(demos, lam=0.01, method="qp")
    cp = mmp(demos, lam=0.01, method="cutting-plane", gap=1e-9, n_iter=3)
    assert cp.status == "max_iter" and cp.n_iter == 3
    assert cp.lower_bound <= qp.objective + 1e-7 * (1 + qp.objective) <= cp.upper_bound + 2e-7 * (1 + qp.objective)
    assert cp.gap == pytest.approx((cp.upper_bound - cp.lower_bound) / cp.upper_bound)


def test_cutting_plane_bad_arguments():
    rng = np.random.default_rng(0)
    _, demo = random_demo(rng, 5, 2, 3, theta=rng.normal(size=3))
    with pytest.raises(ValueError, match="lam > 0"):
        mmp([demo], lam=0.0, method="cutting-plane")
    for bad in (0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="gap must be"):
            mmp([demo], lam=0.1, method="cutting-plane", gap=bad)
    with pytest.raises(ValueError, match="projection=None only"):
        mmp([demo], lam=0.1, method="cutting-plane", projection="nonpositive")
    with pytest.raises(ValueError, match="n_iter"):
        mmp([demo], lam=0.1, method="cutting-plane", n_iter=0)


@pytest.mark.parametrize("lam, gap", [(0.3, 1e-6), (0.05, 1e-3)])
def test_per_iteration_bounds_bracket_the_qp_optimum_at_every_iteration(lam, gap):
    # The book's figure of the bounds (chapter 7) plots these histories against the QP's value.
    w = terrain(8, 8, rng=np.random.default_rng(6), slip=0.1)
    demo = Demonstration.from_policy(w.mdp, optimal_policy(w.mdp, theta=w.theta))
    qp = mmp(demo, lam=lam, method="qp")
    cp = mmp(demo, lam=lam, method="cutting-plane", gap=gap, n_iter=500)
    assert cp.status == "optimal" and cp.gap <= gap
    lo, up = cp.history.lower_bound, cp.history.upper_bound
    assert lo.shape == up.shape == cp.history.objective.shape == (cp.n_iter,) and cp.n_cuts == cp.n_iter
    assert np.all(np.diff(lo) >= 0) and np.all(np.diff(up) <= 0)
    # The histories end at the returned certificate, and the gap is computed from it.
    assert lo[-1] == cp.lower_bound and up[-1] == cp.upper_bound
    assert cp.gap == pytest.approx((up[-1] - lo[-1]) / up[-1], rel=1e-12)
    # Every iteration's bounds bracket the exact optimum (up to Clarabel's accuracy on the QP).
    tol = 1e-7 * (1 + qp.objective)
    assert np.all(lo <= qp.objective + tol) and np.all(up >= qp.objective - tol)
    # U_t is the best c(theta_s) so far, enlarged by the planner's certified value error (>= 0, small).
    c_best = np.minimum.accumulate(cp.history.objective)
    assert np.all(up >= c_best) and np.allclose(up, c_best, rtol=1e-5, atol=0)
    assert cp.objective == pytest.approx(qp.objective, rel=max(gap, 1e-6))
