r"""The 1-slack cutting-plane method for Maximum Margin Planning, with a certified duality gap.

Joachims, Finley & Yu (2009), "Cutting-plane training of structural SVMs", Alg. 4 (the
1-slack formulation of Tsochantaridis et al. 2005), applied to MMP's objective
(:mod:`irl_lab.mmp`, the lecture's eq. 39 with its max)

.. math::

    c(\theta) = \frac{\lambda}{2}\|\theta\|^2 + \frac1D \sum_d \beta_d
      \Big[\max_{\eta\in G_d} (\theta^T F_d + l_d^T)\eta - \theta^T F_d\eta_d\Big]
    = \frac{\lambda}{2}\|\theta\|^2 + \max_{(\eta_1..\eta_D)} (a^T\theta + b),

with, for one tuple of occupancies ``(eta_1, ..., eta_D)`` (one per map),
``a = 1/D sum_d beta_d (F_d eta_d' - mu_d)`` and ``b = 1/D sum_d beta_d l_d . eta_d'``:
``c`` is the maximum of the affine "cuts" ``a^T theta + b``. Each iteration plans once per
map with the loss-augmented reward at the current ``theta`` (the most violated tuple, which
is exact: ``c(theta)`` itself), adds that cut, and re-solves the QP over the cuts found so far.

Certificate. Any ``alpha`` in the simplex over the working set gives, by weak duality,

.. math::

    c(\theta) \ge \frac{\lambda}{2}\|\theta\|^2 + \sum_c \alpha_c (a_c^T\theta + b_c)
      \ge \sum_c \alpha_c b_c - \frac{1}{2\lambda}\Big\|\sum_c \alpha_c a_c\Big\|^2
      =: L(\alpha)

for every ``theta``, so ``L(alpha) <= c*``; and every evaluated ``theta_t`` gives
``c(theta_t) >= c*``, where ``c(theta_t)`` is computed from the planner's exact occupancies
and enlarged by the planner's certified value error (``PlanningResult.value_error_bound``),
so the upper bound holds even though the plans are solved to a tolerance. The reported
relative gap ``(U - L) / U`` therefore bounds the relative suboptimality of the returned
``theta``, whatever the accuracy of the small QP solver (its ``alpha`` is projected onto the
simplex before ``L`` is evaluated). The method needs ``O(1/(lambda epsilon))`` iterations
whatever the map size (Joachims et al., Thm. 5).
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ._cvx import SolverError, cp, solve

__all__: list = []


def _project_simplex(v: np.ndarray) -> np.ndarray:
    """Euclidean projection onto the probability simplex (Duchi et al. 2008)."""
    u = np.sort(v)[::-1]
    css = np.cumsum(u)
    ks = np.arange(1, v.size + 1)
    rho = np.nonzero(u - (css - 1.0) / ks > 0)[0][-1]
    tau = (css[rho] - 1.0) / (rho + 1.0)
    return np.maximum(v - tau, 0.0)


def _solve_dual(A: np.ndarray, b: np.ndarray, lam: float, solver: str, alpha0: Optional[np.ndarray]):
    """max_{alpha in simplex} b . alpha - ||A^T alpha||^2 / (2 lam); returns a feasible alpha."""
    n = b.size
    if n == 1:
        return np.ones(1)
    alpha = cp.Variable(n, nonneg=True)
    if alpha0 is not None:
        alpha.value = alpha0
    prob = cp.Problem(cp.Maximize(b @ alpha - cp.sum_squares(A.T @ alpha) / (2.0 * lam)), [cp.sum(alpha) == 1])
    solve(prob, solver, "mmp(method='cutting-plane')'s working-set QP", accept_inaccurate=True)
    if alpha.value is None:
        raise SolverError(f"mmp(method='cutting-plane'): solver {solver} returned no solution of the working-set QP")
    # Feasible by projection, so the lower bound L(alpha) is valid whatever the solver's accuracy.
    return _project_simplex(np.asarray(alpha.value, dtype=float))


def mmp_cutting_plane(demos, lam: float, *, evaluate, objective_from, finish, gap: float, n_iter: int,
                      theta0, solver: str, time_limit: Optional[float]):
    """Run the 1-slack cutting-plane method; see the module docstring.

    ``evaluate(theta, warm) -> {d: LossAugmentedResult}``, ``objective_from(theta, plans)`` and
    ``finish(theta, plans, history, n_iter, best_iter, theta_last, status)`` are the mmp
    module's own helpers, passed in so this module does not import it; ``history`` is a dict
    of the per-iteration arrays (the fields of ``CuttingPlaneHistory``).
    """
    if not lam > 0:
        raise ValueError(f"method='cutting-plane' needs lam > 0 (the dual bound divides by lam), got {lam!r}")
    if not (isinstance(gap, (int, float)) and np.isfinite(gap) and gap > 0):
        raise ValueError(f"gap must be a positive number (relative duality gap), got {gap!r}")
    if isinstance(n_iter, bool) or not isinstance(n_iter, (int, np.integer)) or n_iter < 1:
        raise ValueError(f"n_iter must be a positive integer, got {n_iter!r}")
    D = len(demos)
    k = demos[0].mdp.n_features
    theta = np.zeros(k) if theta0 is None else np.asarray(theta0, dtype=float).copy()
    t_start = time.perf_counter()
    cuts_a, cuts_b = [], []
    warm = [None] * D
    alpha = None
    best = (np.inf, None, -1, None)  # upper bound, theta, iteration, plans
    lower = -np.inf
    it_hist, c_hist, ub_hist, lb_hist, th_hist = [], [], [], [], []
    status = "max_iter"
    t = 0
    for t in range(n_iter):
        plans = evaluate(theta, warm)
        for i in plans:
            warm[i] = (plans[i].policy, plans[i].values)
        # Upper bound: the exact objective of this theta, plus what the plans' tolerance could hide.
        slack = sum(d.weight * float(getattr(plans[i].planning, "value_error_bound", 0.0) or 0.0)
                    for i, d in enumerate(demos)) / D
        c_t = objective_from(theta, plans)
        upper_t = c_t + (slack if np.isfinite(slack) else 0.0)
        if upper_t < best[0]:
            best = (upper_t, theta.copy(), t, plans)
        # The cut of this tuple of plans: c(theta') >= lam/2 |theta'|^2 + a . theta' + b for every theta'.
        a = sum(d.weight * (plans[i].mu - d.mu) for i, d in enumerate(demos)) / D
        b = sum(d.weight * plans[i].loss_value for i, d in enumerate(demos)) / D
        cuts_a.append(np.asarray(a, dtype=float))
        cuts_b.append(float(b))
        A = np.vstack(cuts_a)
        bb = np.array(cuts_b)
        a0 = None if alpha is None else np.append(alpha, 0.0)
        alpha = _solve_dual(A, bb, lam, solver, a0)
        w = A.T @ alpha
        lower = max(lower, float(bb @ alpha - w @ w / (2.0 * lam)))
        it_hist.append(t)
        c_hist.append(c_t)
        ub_hist.append(best[0])
        lb_hist.append(lower)
        th_hist.append(theta.copy())
        rel = (best[0] - lower) / max(abs(best[0]), 1e-300)
        if rel <= gap:
            status = "optimal"
            break
        if time_limit is not None and time.perf_counter() - t_start > time_limit:
            status = "time_limit"
            break
        theta = -w / lam
    upper, best_theta, best_t, best_plans = best
    history = dict(
        iteration=np.array(it_hist, dtype=np.int64),
        objective=np.array(c_hist),
        theta=np.array(th_hist),
        # Per iteration, the certified bounds in force after it: U_t = min_{s<=t} (c(theta_s) + slack_s).
        lower_bound=np.array(lb_hist),
        upper_bound=np.array(ub_hist),
    )
    res = finish(best_theta, best_plans, history, t + 1, best_t, theta.copy(), status)
    res.upper_bound = float(upper)
    res.lower_bound = float(lower)
    res.gap = float((upper - lower) / max(abs(upper), 1e-300))
    res.n_cuts = len(cuts_b)
    return res
