"""LPAL: apprenticeship learning as one linear program over occupancy measures.

Syed, Bowling & Schapire (2008), "Apprenticeship learning using linear
programming", ICML. The game view of apprenticeship learning (Syed &
Schapire 2008, :mod:`irl_lab.mwal`): the true reward is
``r = theta . phi`` with ``theta`` in the probability simplex (after a
known sign flip per feature, ``signs``), and the learner seeks

``v* = max_pi min_{w in simplex} w . (signs * (mu(pi) - mu_E))
     = max_pi min_i signs_i (mu_i(pi) - mu_E,i)``,

a policy whose value is at least the expert's plus ``v*`` under *every*
such reward. ``v* >= 0`` because the expert is a candidate; when
``v* > 0`` the learner beats the expert.

Over the normalised occupancy measure ``x(s, a) = (1 - gamma) eta(s, a)``
(lecture eq. 38) the game is one LP, since ``mu = F x`` is linear in ``x``
and the occupancy measures of stationary policies are exactly the
non-negative solutions of the Bellman-flow equations (the constraint set
``G`` of chapter 6's maximum margin planning, eq. 38):

    maximise   v
    subject to sum_a x(s, a) - gamma sum_{s', a'} P(s | s', a') x(s', a') = (1 - gamma) p0(s)   (all s)
               v <= signs_i ((F x)_i - mu_E,i)                                                   (all i)
               x >= 0.

The policy is ``pi(a|s) = x(s, a) / sum_a' x(s, a')`` (uniform where the
state is never visited), whose exact occupancy measure is ``x`` again. The
multipliers of the ``k`` feature constraints are the minimising player's
equilibrium strategy ``w`` (they sum to one), which is returned as ``theta``.
The LP is solved by HiGHS through :func:`scipy.optimize.linprog`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.optimize
import scipy.sparse as sp

from .demos import Trajectories, empirical_feature_expectations
from .mdp import MDP, _check_finite
from .occupancy import feature_expectations

__all__ = ["bellman_flow_constraints", "LPALResult", "lpal"]


def bellman_flow_constraints(mdp: MDP, *, normalize: bool = True) -> tuple[sp.csr_matrix, np.ndarray]:
    """The Bellman-flow equations ``A x = b`` whose non-negative solutions are the occupancy measures.

    ``A[s, s'*A + a'] = 1[s' = s] - gamma P(s | s', a')`` (shape (S, S*A),
    columns in the flattened order ``s*A + a`` of ``mdp.F``) and
    ``b = (1 - gamma) p0`` (``normalize=True``, occupancies summing to 1) or
    ``b = p0`` (the lecture's eq. 38 scale, summing to ``1 / (1 - gamma)``).
    """
    S, A = mdp.n_states, mdp.n_actions
    # E[s*A + a, s] = 1: the state of each state-action pair.
    E = sp.csr_matrix((np.ones(S * A), (np.arange(S * A), np.repeat(np.arange(S), A))), shape=(S * A, S))
    A_eq = (E - mdp.gamma * mdp.P).T.tocsr()
    b = np.array(mdp.initial, dtype=float)
    return A_eq, b * (1 - mdp.gamma) if normalize else b


def _expert_mu(mdp: MDP, mu_expert, normalize: bool, name: str = "mu_expert") -> np.ndarray:
    """``mu_E`` as given, or the empirical ``mu_hat_E`` (eq. 8) of trajectories."""
    if isinstance(mu_expert, Trajectories) or (
        isinstance(mu_expert, (list, tuple)) and len(mu_expert) > 0 and isinstance(mu_expert[0], (list, tuple))
    ):
        return empirical_feature_expectations(mdp, mu_expert, normalize=normalize)
    try:
        mu = np.asarray(mu_expert, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a vector of shape ({mdp.n_features},) or trajectories") from None
    if mu.shape != (mdp.n_features,):
        raise ValueError(f"{name} must have shape ({mdp.n_features},), got shape {mu.shape}")
    _check_finite(mu, name)
    return mu


def _check_signs(mdp: MDP, signs) -> np.ndarray:
    k = mdp.n_features
    if signs is None:
        return np.ones(k)
    s = np.asarray(signs, dtype=float)
    if s.shape != (k,):
        raise ValueError(f"signs must have shape ({k},), got shape {s.shape}")
    bad = ~np.isin(s, (-1.0, 1.0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"signs must hold +1 or -1, got {s[i]!r} for feature {i}")
    return s


def _policy_from_occupancy(x: np.ndarray) -> np.ndarray:
    """``pi(a|s) = x(s,a) / sum_a x(s,a)``, uniform at states of zero occupancy."""
    S, A = x.shape
    x = np.maximum(x, 0.0)
    mass = x.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        pi = np.where(mass > 0, x / np.where(mass > 0, mass, 1.0), 1.0 / A)
    return pi / pi.sum(axis=1, keepdims=True)


@dataclass
class LPALResult:
    """What :func:`lpal` returns.

    Attributes
    ----------
    policy : ndarray (S, A)
        The stationary policy read off the LP's occupancy measure.
    occupancy : ndarray (S, A)
        The LP's ``x``, normalised to sum to one.
    value : float
        The LP optimum ``v* = min_i signs_i (mu_i - mu_E,i)`` (normalised units).
    theta : ndarray (k,)
        ``signs * w``, with ``w`` the multipliers of the feature constraints:
        the reward player's equilibrium strategy in the simplex.
    mu : ndarray (k,)
        ``mu(policy)`` by the exact occupancy solver, in the units of ``mu_expert``.
    mu_expert : ndarray (k,)
    lp_size : dict
        ``n_variables``, ``n_equalities``, ``n_inequalities``, ``nnz``.
    solve_time : float
        Seconds in HiGHS (``linprog``), excluding the model build.
    history : dict
        ``{"simplex_iterations": ..., "message": ...}`` from HiGHS (an LP has no
        outer iterations).
    """

    policy: np.ndarray
    occupancy: np.ndarray
    value: float
    theta: np.ndarray
    mu: np.ndarray
    mu_expert: np.ndarray
    lp_size: dict = field(default_factory=dict)
    solve_time: float = 0.0
    history: dict = field(default_factory=dict)


def lpal(
    mdp: MDP,
    mu_expert,
    *,
    signs=None,
    normalize: bool = True,
    highs_method: str = "highs-ipm",
    options: Optional[dict] = None,
) -> LPALResult:
    """Apprenticeship learning by linear programming (LPAL; Syed, Bowling & Schapire 2008).

    Solves the LP of the module docstring with HiGHS and returns the policy
    that maximises the worst case, over rewards ``theta = signs * w`` with
    ``w`` in the simplex, of its value minus the expert's.

    Parameters
    ----------
    mdp : MDP
    mu_expert : ndarray (k,), or trajectories
        Expert feature expectations (normalised units if ``normalize``), or
        demonstrations, from which ``mu_hat_E`` is computed.
    signs : ndarray (k,) of +1/-1, optional
        The known sign of each true reward weight (default all +1, Syed &
        Schapire's assumption ``theta >= 0``). Costs, as on the terrain maps,
        take ``-1``.
    normalize : bool
        Units of ``mu_expert`` and of the returned ``value`` and ``mu``.
    highs_method : {"highs", "highs-ds", "highs-ipm"}
        ``scipy.optimize.linprog`` method. Default: HiGHS's interior point, 2.3x
        faster than its dual simplex on the 64 x 64 Abbeel & Ng world (benchmarks/README.md).
    options : dict, optional
        Passed to ``linprog``.

    Raises
    ------
    ValueError
        Bad ``mu_expert`` or ``signs``.
    RuntimeError
        If HiGHS does not report an optimal solution (it names the status).
    """
    mu_e = _expert_mu(mdp, mu_expert, normalize)
    s = _check_signs(mdp, signs)
    if highs_method not in ("highs", "highs-ds", "highs-ipm"):
        raise ValueError(f"highs_method must be 'highs', 'highs-ds' or 'highs-ipm', got {highs_method!r}")
    S, A, k = mdp.n_states, mdp.n_actions, mdp.n_features
    n = S * A
    # Normalised occupancy x sums to 1; rescale mu_E to that unit.
    c = 1.0 if normalize else 1.0 / (1 - mdp.gamma)
    A_flow, b_flow = bellman_flow_constraints(mdp, normalize=True)
    A_eq = sp.hstack([A_flow, sp.csr_matrix((S, 1))], format="csr")
    # v - signs_i (F x)_i <= -signs_i mu_E,i (with mu_E in the unit of x).
    Fs = sp.csr_matrix(mdp.F * s[:, None])
    A_ub = sp.hstack([-Fs, sp.csr_matrix(np.ones((k, 1)))], format="csr")
    b_ub = -s * (mu_e / c)
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    bounds = [(0, None)] * n + [(None, None)]
    t0 = time.perf_counter()
    res = scipy.optimize.linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_flow, bounds=bounds,
                                 method=highs_method, options=options)
    solve_time = time.perf_counter() - t0
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"lpal: HiGHS ({highs_method}) did not solve the LP: status {res.status}, {res.message}")
    x = res.x[:n].reshape(S, A)
    pi = _policy_from_occupancy(x)
    mu = feature_expectations(mdp, pi, normalize=normalize)
    w = -np.asarray(res.ineqlin.marginals, dtype=float)
    w = np.maximum(w, 0.0)
    if w.sum() > 0:
        w = w / w.sum()
    nnz = int(A_eq.nnz + A_ub.nnz)
    return LPALResult(
        policy=pi,
        occupancy=np.maximum(x, 0.0),
        value=float(res.x[-1]) * c,
        theta=s * w,
        mu=mu,
        mu_expert=mu_e,
        lp_size={"n_variables": n + 1, "n_equalities": S, "n_inequalities": k, "nnz": nnz},
        solve_time=solve_time,
        history={"simplex_iterations": int(getattr(res, "nit", 0)), "message": str(res.message)},
    )
