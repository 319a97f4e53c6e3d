"""Apprenticeship learning via IRL: Abbeel & Ng (2004), the lecture's Algorithm 1 (§3.2).

Given the expert's feature expectations ``mu_E = mu(pi*)`` (eq. 8-9), find
policies whose feature expectations come within ``epsilon`` of ``mu_E``. Since
``V(pi) = theta . mu(pi)`` (eq. 9), a mixture of policies whose ``mu`` is within
``epsilon`` of ``mu_E`` performs within ``epsilon ||theta_true||_2`` of the
expert under *any* linear reward, in particular the unknown true one
(Cauchy-Schwarz; Abbeel & Ng 2004, Theorem 1).

The loop alternates a reward step and an RL step:

* reward step: a reward ``theta`` under which the expert beats every policy
  found so far by the largest margin ``t`` (``"max-margin"``, the QP of
  eq. 20-22), its geometric short-cut (``"projection"``, Abbeel & Ng 2004 §3.1),
  or the regularised soft-margin form with slacks (``"soft-margin"``, eq. 26-27);
* RL step: an optimal policy for ``theta`` (Algorithm 1, line 2) and its
  feature expectations (line 3), computed exactly.

:func:`mix_policies` is the paper's last step: the convex combination of the
found policies whose ``mu`` is closest to ``mu_E``.

References
----------
P. Abbeel and A. Y. Ng. Apprenticeship learning via inverse reinforcement
learning. ICML 2004.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from ._cvx import check_solver as _check_solver, cp, solve
from ._validation import check_bool, check_choice, check_int, check_number, check_rng, check_rows, check_vector
from .history import History, empty_rows
from .mdp import MDP, as_stochastic_policy, feature_range, validate_policy
from .occupancy import feature_expectations
from .planning import PolicyEvaluator, greedy_policy, policy_iteration

__all__ = [
    "ClosestIterate",
    "MarginStep",
    "MaxMarginHistory",
    "MaxMarginResult",
    "ProjectionHistory",
    "SoftMarginHistory",
    "MixtureResult",
    "ProjectionStep",
    "max_margin_irl",
    "max_margin_step",
    "mix_policies",
    "mixture_feature_expectations",
    "mixture_policy",
    "projection_step",
    "closest_iterate",
]

METHODS = ("projection", "max-margin", "soft-margin")
RL_STEPS = ("optimal", "satisficing")


@dataclass
class MixtureResult:
    """A convex combination of policies (Abbeel & Ng 2004, §3, last step).

    The mixture is executed by drawing policy ``i`` with probability
    ``weights[i]`` once, at the start of each episode, and following it for
    the whole episode; its feature expectations are then exactly
    ``weights @ mus`` (``mu`` is linear in the trajectory distribution). A
    single stationary policy with the same ``mu`` is :func:`mixture_policy`.

    Attributes
    ----------
    weights : ndarray (n,)
        ``omega_i >= 0`` with ``sum_i omega_i = 1``.
    mu : ndarray (k,)
        ``sum_i omega_i mu_i``.
    distance : float
        ``||mu_E - mu||_2``.
    status : str
        The solver's status (always ``"optimal"``; anything else raises).
    solver : str
    """

    weights: np.ndarray
    mu: np.ndarray
    distance: float
    status: str = "optimal"
    solver: str = "CLARABEL"


@dataclass(frozen=True, eq=False)
class MaxMarginHistory(History):
    """History of :func:`max_margin_irl`, one row per iteration ``i = 1..n_iter``.

    Attributes
    ----------
    margin : float ndarray (n_iter,)
        ``t_i`` (= :attr:`MaxMarginResult.margins`).
    distance : float ndarray (n_iter,)
        Distance of the method's current best mixture to ``mu_E``: ``t_i`` for
        max-margin, ``||mu_E - mu_bar_{i-1}||`` for projection, the exact hull
        distance for soft-margin.
    gap : float ndarray (n_iter,)
        ``theta_i . (mu_E - mu_i) / ||theta_i||``: how much the expert beats the
        new policy ``pi_i`` under the reward it was planned for; ``<= 0`` when
        ``mu_E`` is exact, since ``pi_i`` is optimal. NaN where no RL step ran.
    reward_seconds : float ndarray (n_iter,)
        The reward step (QP or projection update).
    t_elapsed : float ndarray (n_iter,)
        Seconds since the call started when ``t_i`` was known (the time to reach
        a given distance).
    t_cpu : float ndarray (n_iter,)
        The same in CPU seconds of this process, robust to a loaded machine.
    plan_seconds, mu_seconds : float ndarray (n_iter,)
        The RL step; NaN where no RL step ran.
    pi_steps : int ndarray (n_iter,)
        LU factorisations in the RL step (the :attr:`~irl_lab.PlanningResult.n_iter`
        of policy iteration for ``rl_step="optimal"``); 0 where no RL step ran.
    elapsed : float ndarray (n_iter,)
        Seconds since the call started, at the end of the iteration.
    """

    margin: np.ndarray = empty_rows()
    distance: np.ndarray = empty_rows()
    gap: np.ndarray = empty_rows()
    reward_seconds: np.ndarray = empty_rows()
    t_elapsed: np.ndarray = empty_rows()
    t_cpu: np.ndarray = empty_rows()
    plan_seconds: np.ndarray = empty_rows()
    mu_seconds: np.ndarray = empty_rows()
    pi_steps: np.ndarray = empty_rows(np.int64)
    elapsed: np.ndarray = empty_rows()


@dataclass(frozen=True, eq=False)
class ProjectionHistory(MaxMarginHistory):
    """History of ``max_margin_irl(method="projection")``: :class:`MaxMarginHistory` and

    Attributes
    ----------
    mu_bar : float ndarray (n_iter, k)
        ``mu_bar_{i-1}``, the projection the iteration starts from.
    alpha : float ndarray (n_iter,)
        The projection step lengths; NaN at ``i = 1``.
    """

    mu_bar: np.ndarray = empty_rows()
    alpha: np.ndarray = empty_rows()


@dataclass(frozen=True, eq=False)
class SoftMarginHistory(MaxMarginHistory):
    """History of ``max_margin_irl(method="soft-margin")``: :class:`MaxMarginHistory` and

    Attributes
    ----------
    slack_sum : float ndarray (n_iter,)
        ``sum(xi)`` of the iteration's SOCP.
    """

    slack_sum: np.ndarray = empty_rows()


_HISTORIES = {"max-margin": MaxMarginHistory, "projection": ProjectionHistory, "soft-margin": SoftMarginHistory}


@dataclass
class MaxMarginResult:
    """What :func:`max_margin_irl` returns.

    Iteration ``i = 1, ..., n_iter`` computes ``theta_i`` and ``t_i`` from the
    policies ``pi_0, ..., pi_{i-1}`` found so far; unless it stops there, it
    then finds ``pi_i`` by RL. ``pi_0`` is the initial policy.

    Attributes
    ----------
    theta : ndarray (k,)
        The last reward weights, ``thetas[-1]``.
    policies : list of ndarray
        ``pi_0, ..., pi_n``, each an int array (S,) (``pi_0`` may be
        stochastic (S, A) if ``initial_policy`` was).
    mus : ndarray (n + 1, k)
        ``mu(pi_j)``, in the units chosen by ``normalize``.
    margins : ndarray (n_iter,)
        ``t_i``, in the units of ``mus`` (and of ``epsilon``). For
        ``"max-margin"`` it is the QP's optimum, which by duality
        equals the distance from ``mu_E`` to the convex hull of
        ``mu_0, ..., mu_{i-1}``; for ``"projection"``
        ``||mu_E - mu_bar_{i-1}||_2``; for ``"soft-margin"`` the geometric
        margin ``min_j theta_i . (mu_E - mu_j) / ||theta_i||_2`` (0 if
        ``theta_i = 0``).
    thetas : ndarray (n_iter, k)
        ``theta_i`` as the method produces it: unit norm (max-margin, unless
        ``t_i = 0``), ``mu_E - mu_bar_{i-1}`` of norm ``t_i`` (projection), the
        SOCP's solution (soft-margin). The RL step plans with
        ``theta_i / ||theta_i||_2``; the optimal policy does not depend on the scale.
    history : MaxMarginHistory
        Per iteration (``len(history) == n_iter``): a :class:`MaxMarginHistory`
        for ``"max-margin"``, a :class:`ProjectionHistory` (adds ``mu_bar`` and
        ``alpha``) for ``"projection"``, a :class:`SoftMarginHistory` (adds
        ``slack_sum``) for ``"soft-margin"``; keys in their docstrings, the
        field vocabulary in :mod:`irl_lab.history`.
    converged : bool
        ``t_{n_iter} <= epsilon``.
    n_iter : int
    stop_reason : str
        ``"converged"``, ``"max_iter"`` or ``"stalled"`` (the RL step found no
        policy that changes the reward step's answer, which happens when
        ``mu_E`` is estimated and lies outside the set of achievable ``mu``).
    mixture : MixtureResult
        :func:`mix_policies` over all of ``mus``.
    slacks : list of ndarray
        Soft-margin only: ``xi`` of iteration ``i``, shape (i,).
    mu_bar_weights : ndarray (n + 1,) or None
        Projection only: the convex weights that express the final
        ``mu_bar`` in terms of ``mus`` (tracked through the updates).
    """

    theta: np.ndarray
    policies: list
    mus: np.ndarray
    margins: np.ndarray
    thetas: np.ndarray
    history: MaxMarginHistory
    converged: bool
    n_iter: int
    method: str
    epsilon: float
    normalize: bool
    mu_expert: np.ndarray
    stop_reason: str
    mixture: Optional[MixtureResult] = None
    slacks: list = field(default_factory=list)
    mu_bar_weights: Optional[np.ndarray] = None
    rl_step: str = "optimal"


# --------------------------------------------------------------------- checks
def _check_units(mdp: MDP, mu: np.ndarray, normalize: bool) -> None:
    # Any (1-gamma)-normalised mu, exact or a truncated empirical estimate, is a
    # sub-convex combination of the rows phi(s): each entry lies in
    # [min(0, min_s phi_j), max(0, max_s phi_j)]. Outside that box the units are wrong.
    lo, hi = feature_range(mdp)
    scale = 1.0 if normalize else 1.0 / (1.0 - mdp.gamma)
    lo = np.minimum(lo, 0.0) * scale
    hi = np.maximum(hi, 0.0) * scale
    tol = 1e-6 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
    bad = (mu < lo - tol) | (mu > hi + tol)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        hint = (
            "did you pass unnormalised feature expectations with normalize=True?"
            if normalize
            else "did you pass feature expectations of another MDP?"
        )
        raise ValueError(
            f"mu_expert[{j}] = {mu[j]:.6g} lies outside [{lo[j]:.6g}, {hi[j]:.6g}], the range of "
            f"feature expectations with normalize={normalize} on this MDP; {hint}"
        )


def _SCALE_HINT(status: str) -> str:
    return ("the problem is always feasible and bounded in exact arithmetic, so this indicates "
            "a numerical failure (check the scale of mu_expert)")


# ------------------------------------------------------------ reward steps
class MarginStep(NamedTuple):
    """What :func:`max_margin_step` returns; unpacks as ``theta, t``."""

    theta: np.ndarray
    """ndarray (k,): unit norm when ``t > 0``, zero when ``mu_E`` lies in the hull."""
    margin: float
    """``t = min_j theta . (mu_E - mu_j) >= 0``, in the units of ``mu_expert``."""


class ProjectionStep(NamedTuple):
    """What :func:`projection_step` returns; unpacks as ``mu_bar, theta``."""

    mu_bar: np.ndarray
    """ndarray (k,): ``mu_bar_i``."""
    theta: np.ndarray
    """ndarray (k,): ``mu_E - mu_bar_i``, whose norm is the next margin."""


def _max_margin_qp(D: np.ndarray, solver: str):
    """``max t  s.t.  D theta >= t, ||theta||_2 <= 1`` (eq. 20-22); D rows are ``mu_E - mu_j``."""
    s = float(np.abs(D).max())
    if s == 0.0:
        return np.zeros(D.shape[1]), 0.0
    k = D.shape[1]
    theta = cp.Variable(k)
    t = cp.Variable()
    # Scaling D by 1/s scales the optimal t by 1/s and leaves theta unchanged.
    margin = (D / s) @ theta >= t
    prob = cp.Problem(cp.Maximize(t), [margin, cp.norm(theta, 2) <= 1])
    solve(prob, solver, "the max-margin QP (eq. 20-22)", why=_SCALE_HINT)
    th = np.asarray(theta.value, dtype=float)
    nrm = float(np.linalg.norm(th))
    if nrm == 0.0 or float(np.min(D @ th)) <= 0.0:
        # The optimum is t = 0 (theta = 0 is feasible): mu_E is in the hull.
        return np.zeros(D.shape[1]), 0.0
    # With t > 0 the optimal theta has unit norm; t is recomputed from it so
    # that the recorded constraints hold exactly.
    th /= nrm
    t_val = float(np.min(D @ th))
    # Polish: the margin constraints' multipliers are the weights of the hull
    # point p* nearest mu_E, and theta_hat = (mu_E - p*) / ||mu_E - p*|| (KKT).
    # The margin is flat at its maximum, so the solver's theta is accurate only
    # to ~sqrt(tolerance); the exact projection on the solver's active set is
    # kept when it gives a larger margin.
    lam = margin.dual_value
    if lam is not None:
        w = np.maximum(np.asarray(lam, dtype=float).ravel(), 0.0)
        if np.all(np.isfinite(w)) and w.sum() > 0.0:
            cand = _polish_mixture(-D / s, w / w.sum()) @ D
            c_nrm = float(np.linalg.norm(cand))
            if c_nrm > 0.0 and float(np.min(D @ (cand / c_nrm))) >= t_val:
                th = cand / c_nrm
                t_val = float(np.min(D @ th))
    return th, t_val


def _soft_margin_socp(D: np.ndarray, lam: float, solver: str):
    """``min lam ||theta||_2 + sum xi  s.t.  D theta >= 1 - xi, xi >= 0`` (eq. 26-27)."""
    n, k = D.shape
    s = float(np.abs(D).max())
    if s == 0.0:
        return np.zeros(k), np.ones(n)
    theta = cp.Variable(k)
    xi = cp.Variable(n)
    # With theta' = s theta: D theta = (D/s) theta' and lam ||theta|| = (lam/s) ||theta'||.
    prob = cp.Problem(
        cp.Minimize((lam / s) * cp.norm(theta, 2) + cp.sum(xi)),
        [(D / s) @ theta >= 1 - xi, xi >= 0],
    )
    solve(prob, solver, "the soft-margin problem (eq. 26-27)", why=_SCALE_HINT)
    th = np.asarray(theta.value, dtype=float) / s
    # The optimal slacks given theta, so that slacks >= 0 and the constraints hold exactly.
    xi_val = np.maximum(0.0, 1.0 - D @ th)
    return th, xi_val


def max_margin_step(mu_expert, mus, *, solver: str = "CLARABEL") -> MarginStep:
    """The max-margin reward step (Algorithm 1, line 4; lecture eq. 20-22; Abbeel & Ng 2004, step 2).

    Solves ``max_{t, theta} t  s.t.  theta . mu_E >= theta . mu_j + t`` for
    every row ``mu_j`` of ``mus`` and ``||theta||_2 <= 1`` with cvxpy: the
    reward under which the expert beats every competing policy by the largest
    margin. By duality the optimal ``t`` is the distance from ``mu_E`` to the
    convex hull of the ``mu_j`` (and ``theta`` the unit vector from the
    nearest point of the hull to ``mu_E``). The ``"max-margin"`` method of
    :func:`max_margin_irl` uses this step.

    Parameters
    ----------
    mu_expert : array_like (k,)
        ``mu_E``.
    mus : array_like (n, k)
        ``mu_0, ..., mu_{n-1}``, the competing policies found so far.
    solver : str
        cvxpy solver for the SOCP (default Clarabel).

    Returns
    -------
    MarginStep
        ``theta`` (k,): unit norm when ``t > 0``; zero when ``mu_E`` lies in
        the hull (``t = 0``, where ``theta = 0`` is optimal). ``margin``: the
        margin ``t = min_j theta . (mu_E - mu_j) >= 0``, recomputed from
        ``theta``, in the units of ``mu_expert``.

    Raises
    ------
    ValueError
        If ``mus`` is not (n, k) with n >= 1, ``mu_expert`` is not (k,), or an
        entry is not finite.
    irl_lab.SolverError
        If the solve fails or does not end ``optimal``.
    """
    M = check_rows(mus, "mus")
    mu_E = check_vector(mu_expert, "mu_expert", M.shape[1])
    return MarginStep(*_max_margin_qp(mu_E[None, :] - M, _check_solver(solver)))


def projection_step(mu_expert, mu_bar, mu_new) -> ProjectionStep:
    """One update of the projection method (Abbeel & Ng 2004, §3.1).

    Moves the tracked point ``mu_bar_{i-1}`` to the orthogonal projection of
    ``mu_E`` onto the line through ``mu_bar_{i-1}`` and the new policy's
    ``mu_i``, clipped to the segment between them:

    ``mu_bar_i = mu_bar_{i-1} + alpha (mu_i - mu_bar_{i-1})``,
    ``alpha = (mu_i - mu_bar_{i-1})^T (mu_E - mu_bar_{i-1}) / ||mu_i - mu_bar_{i-1}||^2``
    clipped to ``[0, 1]`` (``alpha = 0`` if ``mu_i = mu_bar_{i-1}``), and
    returns the next reward weights ``theta_{i+1} = mu_E - mu_bar_i`` (their
    norm is the next margin ``t_{i+1}``). This is the update the
    ``"projection"`` method of :func:`max_margin_irl` performs; with an exact
    ``mu_E`` and exact RL, ``alpha`` already lies in ``[0, 1]``.

    Parameters
    ----------
    mu_expert, mu_bar, mu_new : array_like (k,)
        ``mu_E``, ``mu_bar_{i-1}`` and ``mu_i``, in the same units.

    Returns
    -------
    ProjectionStep
        ``mu_bar`` (k,), ``mu_bar_i``, and ``theta`` (k,), ``mu_E - mu_bar_i``.

    Raises
    ------
    ValueError
        If the three vectors differ in shape or have non-finite entries.
    """
    mu_E = np.asarray(mu_expert, dtype=float)
    if mu_E.ndim != 1 or mu_E.size < 1:
        raise ValueError(f"mu_expert must be a vector of shape (k,), got shape {mu_E.shape}")
    mu_E = check_vector(mu_E, "mu_expert", mu_E.size)
    bar = check_vector(mu_bar, "mu_bar", mu_E.size)
    new = check_vector(mu_new, "mu_new", mu_E.size)
    bar, theta, _ = _projection_update(mu_E, bar, new)
    return ProjectionStep(bar, theta)


def _projection_update(mu_E: np.ndarray, bar: np.ndarray, new: np.ndarray):
    """The arithmetic of :func:`projection_step`, also returning the step length ``alpha``."""
    step = new - bar
    denom = float(step @ step)
    alpha = 0.0 if denom == 0.0 else float(np.clip(step @ (mu_E - bar) / denom, 0.0, 1.0))
    bar = bar + alpha * step
    return bar, mu_E - bar, alpha


class _ProjectionReward:
    """Reward step of ``"projection"``: :func:`projection_step` on the tracked ``mu_bar``."""

    keys = ("mu_bar", "alpha")

    def __init__(self, mu_E: np.ndarray, lam: float, solver: str):
        self.mu_E, self.mu_bar, self.weights = mu_E, None, np.ones(1)

    def __call__(self, mus: list) -> tuple:
        if self.mu_bar is None:  # i = 1: mu_bar_0 = mu_0
            self.mu_bar, alpha = mus[0].copy(), np.nan
            theta = self.mu_E - self.mu_bar
        else:
            self.mu_bar, theta, alpha = _projection_update(self.mu_E, self.mu_bar, mus[-1])
            self.weights = np.append((1.0 - alpha) * self.weights, alpha)
        t = float(np.linalg.norm(theta))
        return theta, t, t, {"mu_bar": self.mu_bar.copy(), "alpha": alpha}

    def stall_threshold(self, theta: np.ndarray, t: float) -> float:
        return t

    def extras(self, n_mus: int) -> dict:
        # The convex weights expressing mu_bar in terms of all mus (the last may be unused).
        return {"mu_bar_weights": np.append(self.weights, np.zeros(n_mus - len(self.weights)))}


class _MaxMarginReward:
    """Reward step of ``"max-margin"``: the QP of :func:`max_margin_step`; its ``t`` is the hull distance."""

    keys = ()

    def __init__(self, mu_E: np.ndarray, lam: float, solver: str):
        self.mu_E, self.solver = mu_E, solver

    def __call__(self, mus: list) -> tuple:
        theta, t = _max_margin_qp(self.mu_E[None, :] - np.asarray(mus), self.solver)
        return theta, t, t, {}

    def stall_threshold(self, theta: np.ndarray, t: float) -> float:
        return t

    def extras(self, n_mus: int) -> dict:
        return {}


class _SoftMarginReward:
    """Reward step of ``"soft-margin"``: the SOCP of eq. 26-27; ``t`` is its geometric margin."""

    keys = ("slack_sum",)

    def __init__(self, mu_E: np.ndarray, lam: float, solver: str):
        self.mu_E, self.lam, self.solver, self.slacks = mu_E, lam, solver, []

    def __call__(self, mus: list) -> tuple:
        D = self.mu_E[None, :] - np.asarray(mus)
        theta, xi = _soft_margin_socp(D, self.lam, self.solver)
        nrm = float(np.linalg.norm(theta))
        t = float(np.min(D @ theta)) / nrm if nrm > 1e-12 * max(1.0, self.lam) else 0.0
        self.slacks.append(xi)
        dist = mix_policies(self.mu_E, np.asarray(mus), solver=self.solver).distance
        return theta, t, dist, {"slack_sum": float(xi.sum())}

    def stall_threshold(self, theta: np.ndarray, t: float) -> float:
        return 1.0 / np.linalg.norm(theta)  # a new constraint held with xi = 0

    def extras(self, n_mus: int) -> dict:
        return {"slacks": self.slacks}


_REWARD_STEPS = {"projection": _ProjectionReward, "max-margin": _MaxMarginReward, "soft-margin": _SoftMarginReward}


# ---------------------------------------------------------------- main loop
def max_margin_irl(
    mdp: MDP,
    mu_expert,
    *,
    method: str = "projection",
    epsilon: Optional[float] = None,
    max_iter: int = 100,
    lam: Optional[float] = None,
    normalize: bool = False,
    initial_policy=None,
    solver: str = "CLARABEL",
    rng: Optional[np.random.Generator] = None,
    rl_step: str = "optimal",
) -> MaxMarginResult:
    """Apprenticeship learning by max-margin IRL (lecture Algorithm 1; Abbeel & Ng 2004).

    Starting from ``pi_0``, iteration ``i = 1, 2, ...``

    1. computes reward weights ``theta_i`` and a margin ``t_i`` from
       ``mu_E`` and ``mu_0, ..., mu_{i-1}`` (Algorithm 1, line 4, "QuadProg"):

       * ``"max-margin"`` solves the QP of eq. 20-22 (Abbeel & Ng's step 2),
         ``max_{t, ||theta||_2 <= 1} t  s.t.  theta . mu_E >= theta . mu_j + t``
         for all ``j < i``, with cvxpy. By duality ``t_i`` is the distance from
         ``mu_E`` to the convex hull of the ``mu_j``, hence non-increasing.
         The margin is flat at its maximum, so the solver's ``theta`` is
         polished with the exact hull projection that the constraints'
         multipliers point to (KKT: ``theta = (mu_E - p*) / ||mu_E - p*||``),
         and ``t_i`` matches the hull distance to round-off;
       * ``"projection"`` (Abbeel & Ng 2004, §3.1) projects ``mu_E`` onto the
         segment from ``mu_bar_{i-2}`` to ``mu_{i-1}``:
         ``mu_bar_{i-1} = mu_bar_{i-2} + alpha (mu_{i-1} - mu_bar_{i-2})`` with
         ``alpha = (mu_{i-1} - mu_bar)^T (mu_E - mu_bar) / ||mu_{i-1} - mu_bar||^2``
         clipped to ``[0, 1]`` (with exact ``mu_E`` and exact RL it already
         lies there; the clip keeps ``mu_bar`` in the hull when ``mu_E`` is
         estimated), ``mu_bar_0 = mu_0``; then ``theta_i = mu_E - mu_bar_{i-1}``
         and ``t_i = ||theta_i||_2``. No QP is solved;
       * ``"soft-margin"`` solves the regularised form of eq. 26-27,
         ``min_{theta, xi} lam ||theta||_2 + sum_j xi_j  s.t.
         theta^T (mu_E - mu_j) >= 1 - xi_j,  xi_j >= 0``, and takes as ``t_i``
         the geometric margin ``min_j theta_i^T (mu_E - mu_j) / ||theta_i||_2``
         (0 if ``theta_i = 0``). While a hard margin ``t* > 0`` exists and
         ``lam`` is small, the solution is ``w*/t*`` (the max-margin
         direction); as ``t*`` shrinks below about ``lam / i`` slacks appear
         and ``theta`` shrinks.

    2. stops if ``t_i <= epsilon``;
    3. otherwise plans for the reward ``theta_i . phi / ||theta_i||_2``
       (Algorithm 1, line 2) and computes ``mu_i = mu(pi_i)`` exactly (line 3)
       from the planner's own LU factorisation
       (:func:`irl_lab.feature_expectations` with ``evaluator=``), so no
       factorisation is repeated:

       * ``rl_step="optimal"`` (default, the paper's step 4): ``pi_i`` is the
         optimal policy, by :func:`irl_lab.policy_iteration` warm-started from
         ``pi_{i-1}`` and its values under the new reward (one solve with the
         previous iteration's factorisation);
       * ``rl_step="satisficing"``: policy-iteration steps from ``pi_{i-1}``
         (reusing its factorisation) stop at the first policy that beats the
         expert under the current reward, ``theta_i . mu_i > theta_i . mu_E``;
         after 4 factorisations without one, policy iteration finishes the
         job and returns the optimum (as it must when no policy beats an
         estimated ``mu_E``), and after an RL step whose policy did not beat
         the expert the next one plans optimally straight away. The termination guarantee does not
         use optimality at all (``t_i`` is computed from the ``mu_j``
         whatever they are), and the paper's bound on the number of
         iterations (Abbeel & Ng 2004, Theorem 1 and its proof) uses only
         this inequality, which an optimal policy satisfies because the
         expert is a policy. Each iteration is cheaper (about 2 LU
         factorisations and no value-iteration sweeps), for somewhat more
         iterations; measurements are in ``benchmarks/README.md``.

    Notes on the lecture's text: Algorithm 1 lists the RL step (line 2),
    ``mu`` (line 3) and QuadProg (line 4), but the paragraph below it refers
    to them as lines 3, 4 and 5: its line numbers are off by one. Eq. 26
    minimises over ``theta`` only and omits ``xi >= 0``; the problem solved
    here minimises over ``(theta, xi)`` jointly with ``xi >= 0``, and the sign
    convention of eq. 27 is kept: ``theta^T (mu(pi*) - mu(pi_i)) >= 1 - xi_i``,
    the expert beating ``pi_i`` by the margin ``1 - xi_i`` (the ``t`` of eq. 21
    with ``||theta||`` freed). Eq. 16 (``min lam ||theta|| - t``) is the
    same trade-off with ``t`` maximised, and eq. 34 squares the norm, which
    traces the same solutions under another ``lam``.

    The guarantee (Abbeel & Ng 2004, Theorem 1 and §3): for max-margin and
    projection, on termination the mixture :attr:`MaxMarginResult.mixture`
    satisfies ``||mu_E - mu_mix||_2 <= t <= epsilon``, so for every ``theta``
    ``|theta . mu_E - theta . mu_mix| <= epsilon ||theta||_2`` (same units as
    ``mu_E``). Soft-margin's ``t`` concerns one direction only, so this bound
    does not follow from its stopping rule; check ``result.mixture.distance``.

    Parameters
    ----------
    mdp : MDP
        With ``k`` features; the RL step uses its transitions.
    mu_expert : array_like (k,)
        ``mu_E``, exact (:func:`irl_lab.feature_expectations`) or estimated
        from demonstrations (:func:`irl_lab.empirical_feature_expectations`),
        in the units given by ``normalize``: by default unnormalised, as those
        functions return it; ``normalize=True`` for the ``(1 - gamma)``-
        normalised units of Abbeel & Ng's figures.
    method : {"projection", "max-margin", "soft-margin"}
    epsilon : float, optional
        Stopping threshold on ``t``, ``> 0``, in the units of ``mu_expert``.
        Default ``1e-2`` with ``normalize=True`` and ``1e-2 / (1 - gamma)``
        otherwise: the same stopping point in both units.
    max_iter : int
        Maximum number of iterations (reward steps), ``>= 1``.
    lam : float, optional
        ``lambda >= 0`` of eq. 26, soft-margin only (ignored otherwise).
        Default ``1e-2`` with ``normalize=True`` and ``1e-2 / (1 - gamma)``
        otherwise, which gives the same solutions in both units. ``lam = 0``
        is allowed but leaves the scale of ``theta`` undetermined whenever a
        hard margin exists.
    normalize : bool
        Units of ``mu_expert``, of the returned ``mus``, ``t`` and ``epsilon``:
        ``True`` multiplies ``mu`` by ``(1 - gamma)``. Default ``False``.
    initial_policy : int ndarray (S,) or float ndarray (S, A), optional
        ``pi_0``. Default: a uniformly random deterministic policy drawn from
        ``rng`` if given, else action 0 in every state.
    solver : str
        cvxpy solver for the QP/SOCP and the final :func:`mix_policies`
        (default Clarabel).
    rng : numpy.random.Generator, optional
        Used only to draw ``pi_0`` when ``initial_policy`` is not given.
    rl_step : {"optimal", "satisficing"}
        How far the RL step plans (see step 3 above).

    Returns
    -------
    MaxMarginResult

    Raises
    ------
    ValueError
        For a bad ``method``, ``epsilon <= 0``, ``max_iter < 1``, ``lam < 0``,
        ``mu_expert`` of the wrong shape, non-finite, or outside the range of
        feature expectations in the units given by ``normalize``.
    irl_lab.SolverError
        If a cvxpy solve fails or does not end ``optimal`` (the message names
        the solver, the problem and the status).
    """
    if not isinstance(mdp, MDP):
        raise ValueError(f"mdp must be an irl_lab.MDP, got {type(mdp).__name__}")
    check_choice(method, "method", METHODS)
    normalize = check_bool(normalize, "normalize")
    unit = (1.0 - mdp.gamma) if normalize else 1.0  # mu in these units = unit * unnormalised mu
    default = 1e-2 if normalize else 1e-2 / (1.0 - mdp.gamma)  # the same threshold in either unit
    epsilon = check_number(default if epsilon is None else epsilon, "epsilon", minimum=0.0, strict=True)
    max_iter = check_int(max_iter, "max_iter", 1)
    lam = check_number(default if lam is None else lam, "lam", minimum=0.0)
    rng = check_rng(rng, optional=True)
    check_choice(rl_step, "rl_step", RL_STEPS)
    solver = _check_solver(solver)
    mu_E = check_vector(mu_expert, "mu_expert", mdp.n_features)
    _check_units(mdp, mu_E, normalize)

    start, cpu_start = time.perf_counter(), time.process_time()
    S, A = mdp.n_states, mdp.n_actions
    if initial_policy is not None:
        pi0 = validate_policy(mdp, initial_policy, name="initial_policy")
    elif rng is not None:
        pi0 = rng.integers(A, size=S).astype(np.int64)
    else:
        pi0 = np.zeros(S, dtype=np.int64)
    # ev: the factorisation of the newest policy, reused by the RL step's warm start.
    ev = PolicyEvaluator(mdp, pi0)
    policies = [pi0]
    mus = [feature_expectations(mdp, pi0, normalize=normalize, evaluator=ev)]
    reward_step = _REWARD_STEPS[method](mu_E, lam, solver)
    hist = {key: [] for key in ("margin", "distance", "gap", "reward_seconds", "t_elapsed", "t_cpu",
                                "plan_seconds", "mu_seconds", "pi_steps", "elapsed") + reward_step.keys}
    thetas, stop_reason = [], "max_iter"

    for i in range(1, max_iter + 1):
        t0 = time.perf_counter()
        theta, t, dist, extra = reward_step(mus)  # Algorithm 1, line 4
        _record(hist, reward_seconds=time.perf_counter() - t0, t_elapsed=time.perf_counter() - start,
                t_cpu=time.process_time() - cpu_start, margin=t, distance=dist, **extra)
        thetas.append(np.asarray(theta, dtype=float))
        if t <= epsilon:
            stop_reason = "converged"
            _record(hist, gap=np.nan, plan_seconds=np.nan, mu_seconds=np.nan, pi_steps=0,
                    elapsed=time.perf_counter() - start)
            break
        # RL step (lines 2-3); the policy is invariant to theta's scale.
        t1 = time.perf_counter()
        w = theta / np.linalg.norm(theta)
        pi_new, ev, steps = _rl_step(mdp, w, policies[-1], ev, rl_step, hist["gap"], float(w @ mu_E) / unit)
        t2 = time.perf_counter()
        mu_new = feature_expectations(mdp, pi_new, normalize=normalize, evaluator=ev)
        policies.append(pi_new)
        mus.append(mu_new)
        gap = float(w @ (mu_E - mu_new))
        _record(hist, gap=gap, plan_seconds=t2 - t1, mu_seconds=time.perf_counter() - t2, pi_steps=steps,
                elapsed=time.perf_counter() - start)
        # Stalled: the new mu does not cut off this reward step's answer, so the next one returns the
        # same theta and the RL step the same policy, forever. With exact mu_E, gap <= 0 < t.
        if gap >= reward_step.stall_threshold(theta, t) * (1.0 - 1e-9):
            stop_reason = "stalled"
            break

    history = _HISTORIES[method](**{key: np.asarray(val, dtype=np.int64 if key == "pi_steps" else float)
                                    for key, val in hist.items()})
    mus_arr = np.asarray(mus)
    return MaxMarginResult(
        theta=thetas[-1], policies=policies, mus=mus_arr, margins=history.margin.copy(),
        thetas=np.asarray(thetas), history=history, converged=stop_reason == "converged",
        n_iter=len(thetas), method=method, epsilon=epsilon, normalize=normalize, mu_expert=mu_E,
        stop_reason=stop_reason, mixture=mix_policies(mu_E, mus_arr, solver=solver), rl_step=rl_step,
        **reward_step.extras(len(mus)),
    )


def _record(hist: dict, **values) -> None:
    for key, val in values.items():
        hist[key].append(val)


def _rl_step(mdp: MDP, w: np.ndarray, pi_prev, ev: PolicyEvaluator, rl_step: str, gaps: list, target: float):
    """Algorithm 1, line 2 for the unit reward ``w``: ``(policy, evaluator, LU factorisations)``.

    Satisficing falls back to optimal planning after an RL step whose policy
    did not beat the expert (mu_E estimated, outside the set of achievable
    mu): a target no policy may reach only wastes factorisations.
    """
    if rl_step == "optimal" or (gaps and gaps[-1] >= 0.0):
        # Warm start: pi_{i-1} and its values under the new reward, one solve
        # with the factorisation kept from the previous iteration.
        S, A = mdp.n_states, mdp.n_actions
        V0 = ev.values(np.broadcast_to((mdp.features @ w)[:, None], (S, A)))
        plan = policy_iteration(mdp, theta=w, initial_policy=pi_prev, initial_values=V0)
        return plan.policy, plan.evaluator, plan.n_iter
    return _satisficing_step(mdp, w, pi_prev, ev, target)


def _satisficing_step(mdp: MDP, w: np.ndarray, pi_prev, ev_prev: PolicyEvaluator, target: float,
                      max_exact: int = 4):
    """Policy-iteration steps from ``pi_prev`` until a policy beats the expert under ``w``.

    Stops at the first improved policy with ``p0 . V = w . mu > target =
    w . mu_E`` (unnormalised). The first evaluation reuses ``ev_prev``, the
    factorisation of ``pi_prev`` made in the previous iteration. The
    improvement rule (switch only where another action is better by more than
    ``1e-9 max|Q|``) is that of :func:`irl_lab.policy_iteration`. After
    ``max_exact`` factorisations without success (a far-off first iteration,
    or an estimated ``mu_E`` that no policy beats) it hands the current
    policy and values to :func:`irl_lab.policy_iteration`, whose
    matrix-vector warm-up is cheaper than more Howard steps, and returns its
    optimal policy. Returns ``(policy, evaluator, n_factorisations)``.
    """
    S = mdp.n_states
    rows = np.arange(S)
    R = np.broadcast_to((mdp.features @ w)[:, None], (S, mdp.n_actions))
    pi = pi_prev if pi_prev.ndim == 1 else greedy_policy(pi_prev)
    ev = ev_prev if pi_prev.ndim == 1 else PolicyEvaluator(mdp, pi)
    n_fact = 0 if pi_prev.ndim == 1 else 1
    step = 0
    while True:
        V = ev.values(R)
        if step > 0 and float(mdp.initial @ V) > target:
            return pi, ev, n_fact
        if n_fact >= max_exact:
            plan = policy_iteration(mdp, theta=w, initial_policy=pi, initial_values=V)
            return plan.policy, plan.evaluator, n_fact + plan.n_iter
        Q = R + mdp.gamma * (mdp.P @ V).reshape(S, mdp.n_actions)
        tol = 1e-9 * float(np.max(np.abs(Q)))
        improve = Q.max(axis=1) > Q[rows, pi] + tol
        if not improve.any():
            final = greedy_policy(Q, tol=tol)
            if not np.array_equal(final, pi):
                ev, n_fact = PolicyEvaluator(mdp, final), n_fact + 1
            return final, ev, n_fact
        pi = np.where(improve, np.argmax(Q, axis=1), pi)
        ev, n_fact = PolicyEvaluator(mdp, pi), n_fact + 1
        step += 1


# ------------------------------------------------------------------- mixing
def mix_policies(mu_expert, mus, *, solver: str = "CLARABEL") -> MixtureResult:
    """The convex combination of policies closest to the expert in feature space.

    Solves the paper's last step (Abbeel & Ng 2004, §3):
    ``min_omega ||mu_E - sum_i omega_i mu_i||_2  s.t.  omega >= 0,
    sum_i omega_i = 1``, a QP, with cvxpy. The solver's answer (accurate to
    ~1e-4 in ``mu`` at default tolerances, the square root of the objective's
    tolerance) is then finished exactly by Wolfe's (1976) min-norm-point
    active-set iterations started from it, which stop when the optimality
    condition ``(mu_E - mu) . (mu_i - mu) <= 0`` holds for every ``i`` to
    round-off; the polished point is kept only if it is no farther from ``mu_E``.

    Parameters
    ----------
    mu_expert : array_like (k,)
    mus : array_like (n, k)
        Feature expectations ``mu_i`` of the candidate policies (any units, as
        long as they match ``mu_expert``).
    solver : str
        cvxpy solver name (default Clarabel).

    Returns
    -------
    MixtureResult
        Weights clipped at 0 and renormalised after the solve (round-off is
        ~1e-9), with ``mu`` and ``distance`` recomputed from them. The mixture
        is run by picking policy ``i`` with probability ``weights[i]`` at the
        start of each episode (see :func:`mixture_policy` for a stationary
        equivalent).

    Raises
    ------
    ValueError
        If ``mus`` is not (n, k) with n >= 1 or ``mu_expert`` is not (k,).
    irl_lab.SolverError
        If the solve fails or does not end ``optimal``.
    """
    M = check_rows(mus, "mus")
    mu_E = check_vector(mu_expert, "mu_expert", M.shape[1])
    solver = _check_solver(solver)
    n = M.shape[0]
    D = M - mu_E[None, :]
    s = float(np.abs(D).max())
    if n == 1 or s == 0.0:
        w = np.zeros(n)
        w[0] = 1.0
    else:
        lam = cp.Variable(n)
        # Scaling by 1/s keeps the objective O(1) whatever the units of mu.
        prob = cp.Problem(cp.Minimize(cp.sum_squares((D / s).T @ lam)), [lam >= 0, cp.sum(lam) == 1])
        solve(prob, solver, "the mixture QP (projection of mu_E onto the convex hull of mus)", why=_SCALE_HINT)
        w = np.maximum(np.asarray(lam.value, dtype=float), 0.0)
        w = _polish_mixture(D / s, w / w.sum())
    mu = w @ M
    return MixtureResult(weights=w, mu=mu, distance=float(np.linalg.norm(mu_E - mu)),
                         status="optimal", solver=solver)


def _affine_min_norm(P: np.ndarray) -> np.ndarray:
    """Weights (summing to 1) of the point of the affine hull of the rows of P nearest 0."""
    if P.shape[0] == 1:
        return np.ones(1)
    B = (P[1:] - P[0]).T
    c = np.linalg.lstsq(B, -P[0], rcond=None)[0]
    return np.concatenate([[1.0 - c.sum()], c])


def _polish_mixture(D: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Finish the mixture QP exactly by Wolfe's min-norm-point algorithm; D rows are ``mu_i - mu_E``.

    The interior-point answer ``w`` (accurate to ~1e-4 in ``mu``, the square
    root of the solver's tolerance) is the starting point; Wolfe (1976)'s
    active-set iterations then find the point of the hull of the rows of D
    nearest the origin to round-off, and stop when no point improves on it:
    ``x . x - min_i d_i . x <= 1e-13 max_i ||d_i||^2``. The result is kept unless
    it is farther from ``mu_E`` than ``w`` by more than round-off: at the optimum the
    two distances can differ in the last bit either way, and then the exact point (whose
    optimality condition holds) must win over the solver's (which misses it by ~1e-9).
    """
    tol = 1e-13 * float(np.max(np.sum(D * D, axis=1)))
    lam = w.copy()
    support = list(np.flatnonzero(lam > 0))
    for _ in range(10 * D.shape[0] + 100):
        x = lam @ D
        j = int(np.argmin(D @ x))
        if x @ x - D[j] @ x <= tol:
            break
        if j not in support:
            support.append(j)
        while True:  # minor cycle: move towards the affine min-norm point of the support
            alpha = np.zeros_like(lam)
            alpha[support] = _affine_min_norm(D[support])
            if alpha[support].min() >= 0.0:
                lam = alpha
                break
            neg = [i for i in support if alpha[i] < 0.0]
            step = min(lam[i] / (lam[i] - alpha[i]) for i in neg)
            lam = lam + step * (alpha - lam)
            lam[np.abs(lam) < 1e-15] = 0.0
            lam = np.maximum(lam, 0.0)
            support = [i for i in support if lam[i] > 0.0]
            if len(support) <= 1:
                lam = np.zeros_like(lam)
                lam[support or [j]] = 1.0
                support = support or [j]
                break
    lam = np.maximum(lam, 0.0)
    lam /= lam.sum()
    d_w = float(np.linalg.norm(w @ D))
    if np.linalg.norm(lam @ D) <= d_w + 1e-12 * max(d_w, float(np.sqrt(tol / 1e-13))):
        return lam
    return w


def mixture_feature_expectations(mus, weights) -> np.ndarray:
    """``mu`` of a mixture: ``sum_i weights_i mu_i``, shape (k,).

    Exact for the mixture that picks policy ``i`` with probability
    ``weights[i]`` at the start of the episode.

    Raises
    ------
    ValueError
        If ``weights`` is not a distribution over the rows of ``mus``.
    """
    M = check_rows(mus, "mus")
    w = _check_weights(weights, M.shape[0])
    return w @ M


def _check_weights(weights, n: int) -> np.ndarray:
    w = check_vector(weights, "weights", n)
    if (w < -1e-12).any():
        i = int(np.flatnonzero(w < -1e-12)[0])
        raise ValueError(f"weights[{i}] = {w[i]:g} is negative")
    if abs(w.sum() - 1.0) > 1e-8:
        raise ValueError(f"weights must sum to 1, sum to {w.sum():.10g}")
    return np.maximum(w, 0.0)


def mixture_policy(mdp: MDP, policies, weights) -> np.ndarray:
    """A stationary stochastic policy with the same occupancy measure as a mixture.

    The mixture "run policy ``i`` with probability ``omega_i`` for the whole
    episode" has occupancy ``eta = sum_i omega_i eta_i``. The stationary policy
    ``pi(a|s) = eta(s, a) / sum_a' eta(s, a')`` has exactly this occupancy
    (the Bellman flow constraints are linear), hence the same ``mu = F eta``
    (eq. 38) and value. Averaging the policies' action probabilities with
    weights ``omega_i`` would not: the weights must be ``omega_i d_i(s)``.

    Parameters
    ----------
    policies : sequence of policies, each int (S,) or float (S, A)
    weights : array_like (n,)
        A distribution over ``policies``.

    Returns
    -------
    ndarray (S, A)
        Rows of states that no policy of positive weight visits are the
        weighted average of the policies' action distributions.
    """
    pols = list(policies)
    if not pols:
        raise ValueError("policies is empty: need at least one policy")
    w = _check_weights(weights, len(pols))
    S, A = mdp.n_states, mdp.n_actions
    eta = np.zeros((S, A))
    avg = np.zeros((S, A))
    for i, (wi, pol) in enumerate(zip(w, pols)):
        pi = as_stochastic_policy(mdp, pol, name=f"policies[{i}]")
        avg += wi * pi
        if wi > 0:
            d = PolicyEvaluator(mdp, pi).state_occupancy()
            eta += wi * d[:, None] * pi
    mass = eta.sum(axis=1, keepdims=True)
    out = np.where(mass > 0, eta / np.where(mass > 0, mass, 1.0), avg)
    return out / out.sum(axis=1, keepdims=True)


class ClosestIterate(NamedTuple):
    """What :func:`closest_iterate` returns."""

    #: Iteration ``i`` (1-based) whose planned policy ``pi_i`` is closest to ``mu_E``.
    iteration: int
    #: ``theta_i``, the weights ``pi_i`` was planned for, scaled to unit length (k,).
    theta: np.ndarray
    #: ``pi_i`` itself.
    policy: np.ndarray
    #: ``||mu_E - mu(pi_i)||_2``, in the units of the run.
    distance: float


def closest_iterate(result: MaxMarginResult) -> ClosestIterate:
    """The single policy of a run closest to the expert, and the weights it was planned for.

    Abbeel & Ng (2004, Sec. 3) suggest this selection when one reward, or one
    deterministic policy, is wanted: among ``pi_1, ..., pi_n`` (``pi_0`` was not
    planned for any weights), the one whose feature expectations are nearest
    ``mu_E``.

    **Caveat.** This is a heuristic. The guarantee of the algorithm (a value
    within ``||theta|| * epsilon`` of the expert's under every reward) holds for
    the *mixture* ``result.mixture``, not for any single policy: a single
    ``pi_i`` may be far from ``mu_E`` even when the mixture is within
    ``epsilon``, and the weights ``theta_i`` need not resemble the true ones.
    Use the selection to carry a reward to another map, where no mixture of
    this map's policies applies, and check the result there.

    Parameters
    ----------
    result : MaxMarginResult
        A run of :func:`max_margin_irl` with at least one RL step.

    Returns
    -------
    ClosestIterate
    """
    if not isinstance(result, MaxMarginResult):
        raise ValueError(f"result must be a MaxMarginResult, got {type(result).__name__}")
    planned = np.asarray(result.mus)[1:]  # pi_i (i >= 1) was planned for thetas[i - 1]
    if planned.shape[0] == 0:
        raise ValueError("result has no planned policy: the run stopped before its first RL step")
    distance = np.linalg.norm(planned - np.asarray(result.mu_expert)[None, :], axis=1)
    j = int(np.argmin(distance))
    theta = np.asarray(result.thetas[j], dtype=float)
    norm = np.linalg.norm(theta)
    return ClosestIterate(iteration=j + 1, theta=theta / norm if norm > 0 else theta,
                          policy=result.policies[j + 1], distance=float(distance[j]))
