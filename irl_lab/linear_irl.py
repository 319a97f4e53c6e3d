"""Linear-programming IRL of Ng & Russell (2000), the lecture's "previous lecture" and §2.1.

Ng, A. Y. & Russell, S. (2000), "Algorithms for Inverse Reinforcement
Learning", ICML, §3.2 (finite state spaces) and §4 (linear function
approximation).

Given a deterministic expert policy ``pi``, find a state reward ``R`` (S,)
under which ``pi`` is optimal, choosing among the many such rewards (``R = 0``
is always one) the one that makes ``pi`` *most clearly* optimal::

    max_R  sum_s min_{a != pi(s)} (P_pi(s) - P_a(s)) (I - gamma P_pi)^{-1} R  -  lambda ||R||_1
    s.t.   (P_pi - P_a) (I - gamma P_pi)^{-1} R >= 0      for every action a
           |R(s)| <= R_max

Here ``P_a`` is the (S, S) transition matrix of action ``a`` and ``P_pi`` that of
the expert; ``V^pi = (I - gamma P_pi)^{-1} R`` is the expert's value (reward
collected at every step from ``t = 0``, the library's convention, so
``V = R + gamma P_pi V``).

How the lecture's objective variations (eq. 1-3) map onto these constraints
---------------------------------------------------------------------------
All three describe the same feasible set of rewards, written differently:

* **eq. 1, Q-function**: ``Q^pi(s, pi(s)) >= Q^pi(s, a)``. Since
  ``Q^pi(s, a) = R(s) + gamma P_a(s) V^pi``, the ``R(s)`` cancels and, for
  ``gamma > 0``, this is ``P_pi(s) V^pi >= P_a(s) V^pi``. ``formulation="q"``
  builds the LP with explicit ``Q`` and ``V`` variables.
* **eq. 2, future payoff**: ``sum_s' P(s'|s, pi(s)) V^pi(s') >= sum_s' P(s'|s, a) V^pi(s')``,
  i.e. ``(P_pi(s) - P_a(s)) V^pi >= 0``. ``formulation="payoff"`` (default)
  keeps ``V`` as a variable tied to ``R`` by the Bellman equation
  ``(I - gamma P_pi) V = R``, which stays sparse for large worlds.
  ``basis="features"`` is the lecture's "linear approximation" of this
  variant (Ng & Russell §4): ``R = Phi alpha``, so ``V^pi`` is linear in the
  weights ``alpha``.
* **eq. 3, value function**: ``V^{pi}(s) >= V^{pi'}(s)`` for every policy
  ``pi'``. By the policy-improvement theorem this holds iff no single-state,
  single-action deviation improves ``Q^pi``, which is eq. 1 again, so it needs
  no separate LP. ``formulation="inverse"`` substitutes
  ``V^pi = (I - gamma P_pi)^{-1} R`` exactly as Ng & Russell's Theorem 3
  writes it (a dense (S, S) inverse: small worlds only).

The optimal objective is the same for the three formulations; the maximiser
``R`` need not be unique, so different formulations or solvers may return
different optimal rewards.

The margin ``(P_pi(s) - P_a(s)) V^pi`` is reported in "future payoff" units
(eq. 2); the Q-gap of eq. 1 is ``gamma`` times it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._cvx import check_solver, cp, solve, solver_stats
from ._validation import check_number
from .mdp import MDP, validate_policy

__all__ = ["LPIRLResult", "lp_irl"]

_FORMULATIONS = ("payoff", "q", "inverse")
_BASES = ("state", "features")


@dataclass
class LPIRLResult:
    """What :func:`lp_irl` returns.

    Attributes
    ----------
    reward : ndarray (S,)
        The recovered state reward ``R``.
    alpha : ndarray (k,) or None
        Ng & Russell's feature weights ``alpha`` with ``R = Phi alpha`` when
        ``basis="features"``; ``None`` for ``basis="state"``.
    objective : float
        Optimal value of the LP objective (margin term minus ``lam ||.||_1``).
    margin_sum : float
        The first term alone, ``sum_s min_{a != pi(s)} p(margin(s, a))``.
    margins : ndarray (S, A)
        ``(P_pi(s) - P_a(s)) V^pi`` under ``reward``; ``0`` in the expert's
        column. Non-negative (up to solver tolerance) with hard constraints.
    min_margins : ndarray (S,)
        ``min_{a != pi(s)} margins[s, a]``, the per-state gap the LP maximises.
    values : ndarray (S,)
        ``V^pi`` under ``reward``.
    expert_policy : int ndarray (S,)
    status : str
        cvxpy's status (always ``"optimal"``: anything else raises).
    solver, formulation, basis : str
    lam, r_max : float
    soft_penalty : float or None
    margin_floor : float
    solver_stats : dict
        Solve time and iteration count as reported by the solver. An LP has
        no outer iterations, so this stands in for the per-iteration history
        of the iterative methods.
    """

    reward: np.ndarray
    alpha: Optional[np.ndarray]
    objective: float
    margin_sum: float
    margins: np.ndarray
    min_margins: np.ndarray
    values: np.ndarray
    expert_policy: np.ndarray
    status: str
    solver: str
    formulation: str
    basis: str
    lam: float
    r_max: float
    soft_penalty: Optional[float]
    margin_floor: float
    solver_stats: dict = field(default_factory=dict)

    @property
    def max_violation(self) -> float:
        """``max(0, -min margins)``: how far ``pi`` is from optimal under ``reward``."""
        return float(max(0.0, -self.min_margins.min()))


def _deterministic_expert(mdp: MDP, expert_policy) -> np.ndarray:
    pol = validate_policy(mdp, expert_policy, name="expert_policy")
    if pol.ndim == 1:
        return pol
    one_hot = np.isclose(pol.max(axis=1), 1.0, atol=1e-12)
    if not one_hot.all():
        s = int(np.flatnonzero(~one_hot)[0])
        raise ValueError(
            f"expert_policy must be deterministic (Ng & Russell 2000 assume it), "
            f"but its row at state {s} is {pol[s].tolist()}"
        )
    return np.argmax(pol, axis=1).astype(np.int64)


def _difference_operator(mdp: MDP, pi: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Sparse ``D`` with one row ``P_pi(s) - P_a(s)`` per state and alternative action ``a != pi(s)``.

    Returns ``D`` of shape (S*(A-1), S) and the (state, action) of each row.
    """
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.P
    s_idx = np.repeat(np.arange(S), A)
    a_idx = np.tile(np.arange(A), S)
    keep = a_idx != pi[s_idx]
    s_alt, a_alt = s_idx[keep], a_idx[keep]
    D = P[s_alt * A + pi[s_alt]] - P[s_alt * A + a_alt]
    return sp.csr_matrix(D), s_alt, a_alt


def _lp_irl_arguments(mdp, expert_policy, r_max, lam, solver, formulation, basis, soft_penalty, margin_floor):
    """:func:`lp_irl`'s arguments, validated: ``(pi, r_max, lam, soft_penalty, margin_floor, solver)``."""
    pi = _deterministic_expert(mdp, expert_policy)
    r_max = check_number(r_max, "r_max", minimum=0.0, strict=True)
    lam = check_number(lam, "lam", minimum=0.0)
    if formulation not in _FORMULATIONS:
        raise ValueError(f"formulation must be one of {_FORMULATIONS}, got {formulation!r}")
    if basis not in _BASES:
        raise ValueError(f"basis must be one of {_BASES}, got {basis!r}")
    if soft_penalty is not None:
        soft_penalty = check_number(soft_penalty, "soft_penalty")
        if soft_penalty < 1:
            raise ValueError(f"soft_penalty must be >= 1 (violations cost at least as much as margin gains), got {soft_penalty!r}")
    margin_floor = check_number(margin_floor, "margin_floor", minimum=0.0)
    if margin_floor > 0 and soft_penalty is not None:
        raise ValueError("margin_floor > 0 needs hard constraints: it cannot be combined with soft_penalty")
    solver = check_solver(solver)
    if mdp.n_actions < 2:
        raise ValueError("lp_irl needs at least two actions: with one there is nothing to prefer the expert's action to")
    if mdp.gamma == 0:
        raise ValueError("lp_irl needs gamma > 0: with gamma = 0 every policy is optimal for every state reward")
    return pi, r_max, lam, soft_penalty, margin_floor, solver


def _margin_expression(mdp, pi, x, R_expr, formulation, basis, D, s_alt, a_alt, M, constraints):
    """The LP's margins ``margin(s, a)`` for the listed alternatives, in "future payoff" units.

    ``formulation`` picks how the expert's optimality is written (module docstring); the
    value and Q variables it needs are added, with their defining equalities, to ``constraints``.
    """
    S, A, g = mdp.n_states, mdp.n_actions, mdp.gamma
    if formulation == "payoff":
        V = cp.Variable(S, name="V")
        constraints.append(M @ V == R_expr)
        margin = D @ V
    elif formulation == "q":
        V = cp.Variable(S, name="V")
        Q = cp.Variable(S * A, name="Q")
        # Q(s,a) = R(s) + gamma P_a(s) V, flattened at s*A + a; V(s) = Q(s, pi(s)).
        expand = sp.csr_matrix((np.ones(S * A), (np.arange(S * A), np.repeat(np.arange(S), A))), shape=(S * A, S))
        constraints += [Q == expand @ R_expr + g * (mdp.P @ V), V == Q[np.arange(S) * A + pi]]
        # The Q-gap is gamma times the payoff margin (R(s) cancels); divide to report payoff units.
        margin = (Q[s_alt * A + pi[s_alt]] - Q[s_alt * A + a_alt]) / g
    else:
        Minv = spla.splu(M).solve(np.eye(S))  # (I - gamma P_pi)^{-1}, dense
        G = np.asarray(D @ Minv)
        if basis == "features":
            G = G @ mdp.features
        margin = G @ x
    return margin


def lp_irl(
    mdp: MDP,
    expert_policy,
    *,
    r_max: float = 1.0,
    lam: float = 0.0,
    solver: str = "HIGHS",
    formulation: str = "payoff",
    basis: str = "state",
    soft_penalty: Optional[float] = None,
    margin_floor: float = 0.0,
    solver_options: Optional[dict] = None,
) -> LPIRLResult:
    """Ng & Russell's (2000) linear-programming IRL (§3.2; §4 with ``basis="features"``).

    Solves the LP in the module docstring: maximise the summed worst-case
    margin by which ``expert_policy`` beats every single-action deviation,
    minus ``lam * ||R||_1``, subject to the expert's optimality (eq. 1-3, which
    are the same constraints written differently; see the module docstring)
    and ``|R| <= r_max``.

    Parameters
    ----------
    mdp : MDP
        Needs ``gamma > 0`` and at least two actions.
    expert_policy : int ndarray (S,)
        The expert's deterministic policy (a one-hot (S, A) array is accepted).
    r_max : float
        Bound ``R_max > 0`` on ``|R(s)|`` (on ``|alpha_i|`` with ``basis="features"``).
    lam : float
        The penalty ``lambda >= 0`` on ``||R||_1`` (on ``||alpha||_1`` with
        features). ``0`` (default) is the unpenalised LP; Ng & Russell's 5x5
        example uses ``lambda = 1.05``. Large ``lambda`` drives ``R`` to 0.
    solver : str
        cvxpy solver, ``"HIGHS"`` (default) or ``"CLARABEL"``.
    formulation : {"payoff", "q", "inverse"}
        How the optimality constraints are written: eq. 2 with a value
        variable (sparse), eq. 1 with Q variables, or the paper's closed form
        with ``(I - gamma P_pi)^{-1}`` (dense, small worlds).
    basis : {"state", "features"}
        ``"state"``: one free reward per state (§3.2). ``"features"``:
        ``R = mdp.features @ alpha`` (§4, the lecture's "linear approximation").
    soft_penalty : float, optional
        ``None`` (default): hard constraints, margins ``>= 0``. A number
        ``c >= 1``: drop the hard constraints (a restricted basis may make them
        infeasible) and maximise ``sum_s min_a p(margin)`` with
        ``p(x) = min(x, c x)``, which punishes violations ``c`` times as hard
        as it rewards margin (Ng & Russell §4 use ``c = 2``).
    margin_floor : float
        Strict optimality: require ``margin(s, a) >= margin_floor`` (in the
        "future payoff" units of the module docstring) for every
        alternative action whose transitions differ from the expert's (an
        action with identical transitions always has margin 0 and is
        exempt). The plain LP (``margin_floor = 0``) often leaves a few states with
        margin exactly 0, where the expert's action is optimal but tied, so
        the recovered reward's greedy policy can pick another action there; a
        small positive ``margin_floor`` makes the expert the unique optimum (up to
        equivalent actions). Too large a ``margin_floor`` for ``r_max`` makes the
        LP infeasible, which raises. Only with hard constraints.
    solver_options : dict, optional
        Passed to ``cvxpy.Problem.solve``. HiGHS's default dual simplex
        returns a vertex of the LP (the kind of solution the paper shows) and
        takes ~0.03 s on the 5x5 grid but several seconds beyond ~1,000
        states; there ``{"highs_options": {"solver": "ipm"}}`` or
        ``solver="CLARABEL"`` is 2-4x faster.

    Returns
    -------
    LPIRLResult

    Raises
    ------
    ValueError
        Bad arguments: ``r_max <= 0``, ``lam < 0``, a stochastic expert,
        ``gamma = 0`` (every policy is then optimal for every state reward),
        a single-action MDP, unknown ``formulation``/``basis``/``solver``.
    irl_lab.SolverError
        If the solver fails or reports a status other than optimal; the
        message names the solver and the status.
    """
    pi, r_max, lam, soft_penalty, margin_floor, solver = _lp_irl_arguments(
        mdp, expert_policy, r_max, lam, solver, formulation, basis, soft_penalty, margin_floor)

    S, A, g = mdp.n_states, mdp.n_actions, mdp.gamma
    D, s_alt, a_alt = _difference_operator(mdp, pi)
    P_pi = mdp.P[np.arange(S) * A + pi]
    M = (sp.identity(S, format="csc") - g * P_pi).tocsc()

    if basis == "state":
        x = cp.Variable(S, name="R")
        R_expr = x
    else:
        x = cp.Variable(mdp.n_features, name="alpha")
        R_expr = mdp.features @ x
    constraints = [cp.abs(x) <= r_max]

    margin = _margin_expression(mdp, pi, x, R_expr, formulation, basis, D, s_alt, a_alt, M, constraints)

    t = cp.Variable(S, name="t")
    if soft_penalty is None:
        if margin_floor > 0:
            # Actions with the expert's own transitions have margin 0 whatever R is: exempt them.
            distinct = np.asarray(abs(D).sum(axis=1)).ravel() > 1e-12
            floor = np.where(distinct, margin_floor, 0.0)
        else:
            floor = 0.0
        constraints += [margin >= floor, t[s_alt] <= margin]
    else:
        constraints += [t[s_alt] <= margin, t[s_alt] <= soft_penalty * margin]
    # t has at least one bound per state because A >= 2.
    objective = cp.Maximize(cp.sum(t) - lam * cp.norm1(x))
    problem = cp.Problem(objective, constraints)

    def why(status: str) -> str:
        if margin_floor > 0 and status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return (f"no reward with |R| <= r_max={r_max} makes every margin >= margin_floor={margin_floor}: "
                    "lower margin_floor or raise r_max")
        return ("the LP is always feasible (R = 0) and bounded, so this is a numerical failure: "
                "try solver='CLARABEL' or formulation='payoff'")

    solve(problem, solver, f"lp_irl, the {formulation!r} LP (S={S}, A={A}, r_max={r_max}, lam={lam}, "
          f"margin_floor={margin_floor})", options=solver_options, why=why)

    xv = np.asarray(x.value, dtype=float)
    reward = xv if basis == "state" else mdp.features @ xv
    # Margins recomputed from R by an exact solve, independent of the LP's auxiliary variables.
    values = spla.splu(M).solve(reward)
    m_alt = D @ values
    margins = np.zeros((S, A))
    margins[s_alt, a_alt] = m_alt
    masked = np.where(np.arange(A)[None, :] == pi[:, None], np.inf, margins)
    min_margins = masked.min(axis=1)
    if soft_penalty is None:
        margin_sum = float(min_margins.sum())
    else:
        margin_sum = float(np.minimum(min_margins, soft_penalty * min_margins).sum())
    return LPIRLResult(
        reward=reward,
        alpha=None if basis == "state" else xv,
        objective=float(problem.value),
        margin_sum=margin_sum,
        margins=margins,
        min_margins=min_margins,
        values=values,
        expert_policy=pi,
        status=problem.status,
        solver=solver,
        formulation=formulation,
        basis=basis,
        lam=lam,
        r_max=r_max,
        soft_penalty=soft_penalty,
        margin_floor=margin_floor,
        solver_stats=solver_stats(problem, solver),
    )
