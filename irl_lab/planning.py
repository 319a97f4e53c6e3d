"""Planning in a known MDP: policy evaluation, value iteration, policy iteration.

This is the "RL step" of the lecture's Algorithm 1 (line 2) and the planner
inside Maximum Margin Planning. The reward convention is that of
:mod:`irl_lab.mdp`: ``V^pi(s) = E[sum_t gamma^t r(s_t, a_t) | s_0 = s]`` and
``Q^pi(s, a) = r(s, a) + gamma * sum_s' P(s'|s, a) V^pi(s')`` (eq. 1-3).

Policy evaluation is exact: one sparse LU factorisation of ``I - gamma P_pi``
(SuperLU through :func:`scipy.sparse.linalg.splu`), or a low-rank update of
another policy's LU, whose transpose solve also gives the occupancy measure
(see :mod:`irl_lab.occupancy`); every solve is certified by its residual.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
import scipy.sparse.linalg as spla
from scipy.sparse import _sparsetools

from ._sparse_kernels import as_kernel_csr as _as_kernel_csr, matvec as _matvec, rmatvec as _rmatvec
from ._sparse_kernels import row_max as _row_max, select_rows as _select_rows
from ._sparse_kernels import row_pick as _row_pick, selected_rows_kernel as _selected_rows_kernel
from ._validation import check_bool, check_finite as _check_finite, check_int, check_number
from .history import History, ResidualHistory, empty_rows
from .mdp import MDP, policy_matrix, state_action_reward, validate_policy

__all__ = [
    "PlanningResult",
    "PolicyIterationHistory",
    "ConvergenceError",
    "PolicyEvaluator",
    "q_values",
    "greedy_policy",
    "state_values",
    "value_iteration",
    "policy_iteration",
    "optimal_policy",
]


class ConvergenceError(RuntimeError):
    """Raised when an iterative solver stops at its iteration cap unconverged."""


@dataclass(frozen=True, eq=False)
class PolicyIterationHistory(History):
    """History of :func:`policy_iteration`.

    Attributes
    ----------
    n_changed : int ndarray (n_iter,)
        States whose action the improvement step of each iteration changed
        (0 at the last).
    """

    n_changed: np.ndarray = empty_rows(np.int64)


@dataclass
class PlanningResult:
    """What a planner returns.

    Attributes
    ----------
    values : ndarray (S,)
        ``V*`` (the value of :attr:`policy`).
    q_values : ndarray (S, A)
        ``Q*``.
    policy : ndarray (S,) of int
        A greedy policy for ``q_values``; ties (within ``1e-9 max|Q|``) go to
        the lowest action index. Policy iteration takes it greedy in the ``Q`` of
        the last policy it evaluated before this one, so each of its actions
        is within ``tol`` of the best in ``q_values``; above 16,384 states it
        keeps the ties of its last exact step instead, by default
        (``canonical_ties``).
    n_iter : int
        Sweeps (value iteration) or improvement steps (policy iteration).
    history : History
        Per iteration (see :mod:`irl_lab.history` for the field vocabulary):
        a :class:`~irl_lab.history.ResidualHistory` (``residual``, the Bellman
        residual of each sweep) from value iteration, a
        :class:`PolicyIterationHistory` (``n_changed``) from policy iteration.
    evaluator : PolicyEvaluator or None
        Policy iteration: the evaluator of :attr:`policy`.
    bellman_residual : float
        Policy iteration: ``max_s (max_a Q(s, a) - V(s))`` for the returned
        values, the certificate of optimality (about ``tol``; the lowest-index
        tie-break of the final step can add a little).
    value_error_bound : float
        Policy iteration: a bound on ``||V* - V||_inf``,
        ``(bellman_residual + ||V - V^pi||_inf) / (1 - gamma)``.
    n_factorizations, n_base_solves : int
        Policy iteration: sparse LU factorisations, and solves with an
        earlier LU spent on low-rank (Woodbury) updates of it.
    """

    values: np.ndarray
    q_values: np.ndarray
    policy: np.ndarray
    n_iter: int
    history: History = field(default_factory=History)
    evaluator: Optional["PolicyEvaluator"] = field(default=None, repr=False)
    bellman_residual: float = float("nan")
    value_error_bound: float = float("nan")
    n_factorizations: int = 0
    n_base_solves: int = 0


def _abs_max(q: np.ndarray) -> float:
    return max(float(q.max()), -float(q.min()))


def _tie_tol(q: np.ndarray) -> float:
    # Near-ties within this tolerance are ties, so VI and PI pick the same action.
    # Purely relative: an absolute floor would make PI stop early (and return a
    # suboptimal policy) whenever rewards are small, e.g. theta = 1e-9 phi.
    return 1e-9 * _abs_max(q) if q.size else 0.0


def _improve_tol(q: np.ndarray) -> float:
    # Policy iteration switches a state only for a gain above this (10x the tie resolution). Near-
    # tied staircase routes on large grids otherwise form chains that exact steps flip a few states
    # at a time (52 LUs on abbeel_ng(512, 64, rng=default_rng(2)); benchmarks/README.md).
    return 1e-8 * _abs_max(q) if q.size else 0.0


#: Above this many states (128 x 128) policy iteration is in its large-MDP regime: grids are
#: factorised in nested-dissection order, the warm-up runs to the improvement threshold, and the
#: final lowest-index tie-break is skipped by default (``canonical_ties``); benchmarks/README.md.
_LARGE_STATES = 16384

#: SuperLU's supernode relaxation and panel size up to ``_LARGE_STATES`` (its defaults above).
_SPLU_RELAX, _SPLU_PANEL = 8, 1

#: Above 128 x 128 grids are factorised in nested-dissection order (computed once per MDP). Up to
#: there SuperLU's own minimum-degree order, with small supernodes, factorises as fast (64^2: 5.1
#: against 5.2 ms, 128^2: 26.4 against 25.6 ms) without the dissection's cold cost (1.4 ms at 64^2,
#: 2.0 ms at 128^2); benchmarks/README.md.
_DISSECT_STATES = _LARGE_STATES + 1


def greedy_policy(q: np.ndarray, *, tol: Optional[float] = None) -> np.ndarray:
    """Greedy deterministic policy for Q-values (S, A).

    Among actions within ``tol`` of the best (default ``1e-9 max|Q|``),
    the lowest index wins, so the choice is deterministic and robust to
    round-off.
    """
    q = np.asarray(q, dtype=float)
    if tol is None:
        tol = _tie_tol(q)
    best = _row_max(q)[:, None] if q.size else q.max(axis=1, keepdims=True)
    return np.argmax(q >= best - tol, axis=1).astype(np.int64)


def _cell_index(coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounding grid of integer cells ``coords`` (S, d): an int array holding each cell's
    state (-1 where no state is), and the grid's lowest corner."""
    lo = coords.min(axis=0)
    index = np.full(tuple(int(n) for n in coords.max(axis=0) - lo + 1), -1, dtype=np.int64)
    index[tuple((coords - lo).T)] = np.arange(coords.shape[0])
    return index, lo


def _dissect(shape: tuple, leaf: int, visit) -> None:
    """Nested dissection of the box ``shape``: ``visit(start, stop, separator)`` for every leaf box
    and every separating plane, in elimination order (both halves first, then their separator)."""
    d = len(shape)

    def order(start: list, stop: list) -> None:
        sizes = [b - a for a, b in zip(start, stop)]
        if math.prod(sizes) <= leaf:
            visit(start, stop, False)
            return
        ax = max(range(d), key=sizes.__getitem__)
        mid = start[ax] + sizes[ax] // 2
        order(start, stop[:ax] + [mid] + stop[ax + 1:])
        if mid + 1 < stop[ax]:
            order(start[:ax] + [mid + 1] + start[ax + 1:], stop)
        visit(start[:ax] + [mid] + start[ax + 1:], stop[:ax] + [mid + 1] + stop[ax + 1:], True)

    order([0] * d, list(shape))


def _nested_dissection(coords: np.ndarray, leaf: int = 4, block: int = 256) -> np.ndarray:
    """A nested-dissection elimination order of grid states (George 1973).

    ``coords`` (S, d) are the states' integer cells; transitions are assumed to
    join only neighbouring cells, so one hyperplane of cells separates a box in
    two. Each box of the bounding grid is halved across its longest side: both
    halves are ordered first (recursively), the separating plane last, until
    boxes hold at most ``leaf`` cells. This keeps the fill of a 2-D grid's LU at
    O(S log S). Any permutation gives the same solution; this one only makes the
    factorisation cheaper (at 1024^2, leaf 4: 9.8-11.9 s, leaf 64: 13.4 s, MMD: 12.7-16.4 s).
    Boxes of at most ``block`` cells are ordered by a template per box shape, so
    the Python recursion stops there (0.2 s at 1024^2). Returns perm (S,), a
    permutation of ``range(S)``.
    """
    index, _ = _cell_index(coords)
    templates: dict = {}

    def template(sizes: tuple) -> np.ndarray:
        if sizes not in templates:
            local = np.arange(math.prod(sizes)).reshape(sizes)
            parts: list = []
            _dissect(sizes, leaf, lambda a, b, _: parts.append(local[tuple(map(slice, a, b))].ravel()))
            templates[sizes] = np.concatenate(parts)
        return templates[sizes]

    out: list = []

    def visit(start: list, stop: list, separator: bool) -> None:
        cells = index[tuple(map(slice, start, stop))]
        out.append(cells.ravel() if separator or cells.size <= leaf else cells.ravel()[template(cells.shape)])

    _dissect(index.shape, max(block, leaf), visit)
    perm = np.concatenate(out)
    return perm[perm >= 0]


#: One dissection order per MDP, computed on its first factorisation.
_DISSECTIONS: "weakref.WeakKeyDictionary[MDP, np.ndarray]" = weakref.WeakKeyDictionary()


def _dissection_of(mdp: MDP) -> np.ndarray:
    perm = _DISSECTIONS.get(mdp)
    if perm is None:
        perm = _DISSECTIONS[mdp] = _nested_dissection(mdp.coordinates)
    return perm


class _PermutedLU:
    """An LU of ``M[perm][:, perm]`` that solves with ``M`` (and ``M^T``)."""

    def __init__(self, lu, perm: np.ndarray):
        self._lu, self._perm = lu, perm

    def solve(self, b: np.ndarray, trans: str = "N") -> np.ndarray:
        y = self._lu.solve(b[self._perm], trans=trans)
        x = np.empty_like(y)
        x[self._perm] = y
        return x


class PolicyEvaluator:
    """Linear algebra for one fixed policy ``pi``, certified by residuals.

    :meth:`values` solves ``M V = r_pi`` (policy evaluation, eq. 3),
    :meth:`state_occupancy` solves ``M^T d = p0`` (discounted state visitation)
    and :meth:`solve` either system for any right-hand side, ``M = I - gamma P_pi``. By default ``M`` is factorised once (sparse LU).
    With ``base``, the evaluator of a policy that differs from ``policy`` in
    ``k <= MAX_RANK`` states, no new factorisation is made: ``M = M_base +
    E Delta`` differs from the base's matrix in ``k`` rows, and the
    Sherman-Morrison-Woodbury identity solves with the base's LU and a dense
    ``k x k`` capacitance matrix ``C = I + Delta M_base^{-1} E`` (built once
    with ``k`` solves; each later solve costs two). A policy that differs in
    more states is factorised, as is any solve whose residual the update
    cannot bring under the target, so the answer never depends on the
    shortcut.

    With ``base`` and ``strategy="nearby"``, the base's LU is a preconditioner
    instead: iterative refinement ``x <- x + M_base^{-1} (b - M x)`` while it
    at least halves the residual, then restarted GMRES preconditioned by the
    base's LU, for matrices close in every row, as for the soft policies of
    nearby rewards inside MaxEnt IRL, where every row changes a little and no
    low-rank update applies. It runs to round-off, with at most
    :attr:`MAX_SWEEPS` solves with the base's LU (about a third of the cost of
    a factorisation); when it does not get there, this evaluator factorises
    its own matrix.

    Every solve is certified by its residual: ``||M^{-1}||_inf <= 1/(1-gamma)``
    (and ``||M^{-T}||_1 = ||M^{-1}||_inf``), so
    ``||V - V^pi||_inf <= ||r_pi - M V||_inf / (1 - gamma)`` and
    ``||d - d^pi||_1 <= ||p0 - M^T d||_1 / (1 - gamma)``. The bounds of the
    last solves are :attr:`value_error_bound` and
    :attr:`occupancy_error_bound`; solves stop at residuals of
    ``1e-12 / (1 - gamma)`` relative to ``max|r_pi|`` and to ``||p0||_1 = 1``
    (so ``||V - V^pi||_inf <= 1e-12 max|r| / (1 - gamma)^2``).

    Parameters
    ----------
    mdp : MDP
    policy : int ndarray (S,) or float ndarray (S, A)
    base : PolicyEvaluator, optional
        An evaluator of another policy of the same MDP whose factorisation
        this one's solves reuse.
    strategy : {"low-rank", "nearby"}
        How ``base``'s factorisation is reused (ignored without ``base``):
        ``"low-rank"`` (default), a Woodbury update when at most
        :attr:`MAX_RANK` rows differ; ``"nearby"``, refinement preconditioned
        by the base's LU, for policies that differ a little in many rows.
    """

    #: Relative residual at which the solves stop.
    RTOL = 1e-12
    #: Largest number of changed rows solved by a low-rank update of the base's LU. Building
    #: ``C`` costs one solve per row and each right-hand side two: at most 28 solves, about 2.0 s
    #: at 512^2 (a new LU: 2.3 s) and 7.8 s at 1024^2 (a new LU: 11-13 s); benchmarks/README.md.
    MAX_RANK = 24

    #: Cap on solves with the base's LU per solve of the ``"nearby"`` strategy: a factorisation costs
    #: 20-40 solves on grids from 64^2 to 1024^2, and MaxEnt at 128^2 spent the least CPU time at a
    #: cap of 10 (9.98 s, 50 LUs) against 19 (12.7 s, 32 LUs) and no strategy (10.4 s, 73 LUs).
    MAX_SWEEPS = 10

    STRATEGIES = ("low-rank", "nearby")

    def __init__(self, mdp: MDP, policy, *, base: Optional["PolicyEvaluator"] = None,
                 strategy: str = "low-rank"):
        self.mdp = mdp
        if strategy not in self.STRATEGIES:
            raise ValueError(f"strategy must be one of {self.STRATEGIES}, got {strategy!r}")
        pol = validate_policy(mdp, policy)
        S, A = mdp.n_states, mdp.n_actions
        if pol.ndim == 1:
            # Deterministic: P_pi is a row selection of P, no product needed.
            self.pi = None
            self.actions = pol
            P_pi = _select_rows(mdp.P, np.arange(S) * A + pol)
        else:
            self.pi = pol
            self.actions = None
            P_pi = policy_matrix(pol) @ mdp.P
        self._M = _as_kernel_csr(sp.identity(S, format="csr") - mdp.gamma * P_pi)
        self.n_factorizations = 0
        #: Solves with the base's LU spent by the low-rank update or the refinement (0 without ``base``).
        self.n_base_solves = 0
        #: Rank of the update from the base (None: this evaluator holds its own LU, or refines).
        self.update_rank: Optional[int] = None
        #: How this evaluator solves: "lu" (its own factorisation), "low-rank" or "nearby" (the base's).
        self.method = "lu"
        self.value_error_bound = np.nan
        self.occupancy_error_bound = np.nan
        #: The bound of the last :meth:`solve`: ``||x - M^{-1} b||_inf`` (``||.||_1`` transposed).
        self.solve_error_bound = np.nan
        self._lu = None
        if base is not None:
            if not isinstance(base, PolicyEvaluator):
                raise ValueError(f"base must be a PolicyEvaluator, got {type(base).__name__}")
            if base.mdp is not mdp:
                raise ValueError("base was built for a different MDP than mdp")
            if strategy == "nearby":
                self._base_lu, self._base_M = base._factorised()
                self.method = "nearby"
                return
            if self._setup_update(*base._factorised()):
                self.method = "low-rank"
                return
        self._factorize()

    @property
    def has_factorization(self) -> bool:
        """Whether this evaluator holds an LU of its own matrix (else it solves with its base's)."""
        return self._lu is not None

    def _factorised(self) -> tuple:
        """The LU this evaluator solves with and the matrix it factorises."""
        if self._lu is not None:
            return self._lu, self._M
        return self._base_lu, self._base_M

    def _setup_update(self, lu, M_base: sp.csr_matrix) -> bool:
        """Prepare ``M = M_base + E Delta`` for Woodbury solves; False if the rank is too high."""
        D = (self._M - M_base).tocsr()
        D.eliminate_zeros()
        rows = np.flatnonzero(np.diff(D.indptr))
        k = rows.size
        if k > self.MAX_RANK:
            return False
        S = self.mdp.n_states
        delta = D[rows]
        C = np.eye(k)
        # Columns of M_base^{-1} E in small blocks: at 1024^2 one column is 8 MiB.
        for j0 in range(0, k, 8):
            j = np.arange(j0, min(j0 + 8, k))
            E = np.zeros((S, j.size))
            E[rows[j], np.arange(j.size)] = 1.0
            C[:, j] += delta @ lu.solve(E)
        self.n_base_solves += k
        if k and not np.all(np.isfinite(C)):
            return False
        self._base_lu, self._base_M = lu, M_base
        self._rows, self._delta = rows, delta
        self._cap = sla.lu_factor(C, check_finite=False) if k else None
        self.update_rank = int(k)
        return True

    def _factorize(self) -> None:
        # I - gamma P_pi is strictly row diagonally dominant (1 - gamma p_ss >
        # gamma sum_{s' != s} p_ss'), so elimination without pivoting is stable
        # (growth factor <= 2). Diagonal pivots keep the fill-reducing ordering of
        # the symmetrised pattern, which halves the fill of COLAMD on grid worlds.
        opts = dict(diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        if self.mdp.n_states <= _LARGE_STATES:
            # Small supernodes and panels: 15-25% faster factorisations from 32^2 to 128^2 (64^2: 5.1-5.2
            # against 6.2-6.6 ms); the defaults are kept above, where they were tuned (benchmarks/README.md).
            opts.update(relax=_SPLU_RELAX, panel_size=_SPLU_PANEL)
        coords = self.mdp.coordinates
        if coords is not None and self.mdp.n_states >= _DISSECT_STATES:
            # Grids: geometric nested dissection factorises 15-30% faster than MMD (64^2: 9.1 ms
            # against 11.1 ms, 1024^2: 9.8-11.9 s against 12.7-16.4 s) for 35% more fill.
            perm = _dissection_of(self.mdp)
            inv = np.empty_like(perm)
            inv[perm] = np.arange(perm.size)
            Mp = _select_rows(self._M, perm)
            Mp.indices = inv[Mp.indices].astype(Mp.indices.dtype)  # relabel the columns: M[perm][:, perm]
            self._lu = _PermutedLU(spla.splu(Mp.tocsc(), permc_spec="NATURAL", **opts), perm)
        else:
            self._lu = spla.splu(self._M.tocsc(), permc_spec="MMD_AT_PLUS_A", **opts)
        self.update_rank = None
        self.method = "lu"
        self.n_factorizations += 1

    def _apply_update(self, b: np.ndarray, trans: bool) -> np.ndarray:
        """Woodbury: ``M^{-1} b = x - M_b^{-1} E C^{-1} Delta x`` with ``x = M_b^{-1} b``; for ``M^T``,
        ``z - M_b^{-T} Delta^T C^{-T} z[rows]`` with ``z = M_b^{-T} b`` (``E^T M_b^{-T} Delta^T = (C - I)^T``)."""
        lu = self._base_lu
        if self._cap is None:  # rank 0: the base's own policy
            self.n_base_solves += 1
            return lu.solve(b, trans="T" if trans else "N")
        self.n_base_solves += 2
        if trans:
            z = lu.solve(b, trans="T")
            y = sla.lu_solve(self._cap, z[self._rows], trans=1, check_finite=False)
            return z - lu.solve(np.asarray(self._delta.T @ y).ravel(), trans="T")
        x = lu.solve(b)
        u = sla.lu_solve(self._cap, self._delta @ x, check_finite=False)
        e = np.zeros_like(b)
        e[self._rows] = u
        return x - lu.solve(e)

    def _residual(self, b: np.ndarray, x: np.ndarray, trans: bool) -> np.ndarray:
        return b - (_rmatvec(self._M, x) if trans else _matvec(self._M, x))

    def _refine_nearby(self, b: np.ndarray, trans: bool, target: float, norm,
                       tol: float = 0.0) -> tuple[Optional[np.ndarray], float]:
        """Solve with the base's LU as a preconditioner: x and its residual, or None when
        :attr:`MAX_SWEEPS` base solves do not reach round-off.

        First plain refinement ``x <- x + M_b^{-1} (b - M x)`` while it at least halves the
        residual; then restarted GMRES on ``M M_b^{-1}`` (right preconditioning, 8 directions per
        cycle), which also converges where the two matrices differ too much for refinement
        (the LU solve is 10-30x cheaper than a factorisation, so a few more solves still pay).
        """
        lu, flag = self._base_lu, "T" if trans else "N"
        budget = self.MAX_SWEEPS

        def precond(v: np.ndarray) -> np.ndarray:
            nonlocal budget
            budget -= 1
            self.n_base_solves += 1
            return lu.solve(v, trans=flag)

        # Round-off floor of a backward-stable solve; accept within 4x of it (Newton's stopping
        # test in irl_lab.maxent needs solves that exact), and never above the target.
        floor = 4 * np.finfo(float).eps * max(norm(b), 1e-300) / (1.0 - self.mdp.gamma)
        accept = max(min(4 * floor, target), tol)
        x = precond(b)
        r = self._residual(b, x, trans)
        res, prev = norm(r), np.inf
        while res > accept and res <= 0.5 * prev and budget > 0:
            prev = res
            x = x + precond(r)
            r = self._residual(b, x, trans)
            res = norm(r)
        while res > accept and budget > 1 and np.isfinite(res):
            dx = self._gmres_cycle(r, precond, trans, min(8, budget - 1))
            x = x + dx
            r = self._residual(b, x, trans)
            new = norm(r)
            stalled = new > 0.5 * res
            res = new
            if stalled:
                break
        if res <= accept and np.all(np.isfinite(x)):
            return x, res
        return None, res

    def _gmres_cycle(self, r: np.ndarray, precond, trans: bool, m: int) -> np.ndarray:
        """One GMRES(m) cycle for ``M dx = r`` with right preconditioner ``precond``, from dx = 0."""
        beta = math.sqrt(float(np.einsum("i,i->", r, r)))
        if beta == 0.0 or m < 1:
            return np.zeros_like(r)
        basis = np.empty((m + 1, r.size))
        H = np.zeros((m + 1, m))
        basis[0] = r / beta
        k = m
        for j in range(m):
            w = self._residual(np.zeros_like(r), precond(basis[j]), trans)
            w = -w  # M M_b^{-1} v
            # Classical Gram-Schmidt twice (as good as modified). einsum, not BLAS: a threaded gemv
            # on a busy machine spins its threads (CPU time 10x the work at 128^2).
            h = np.einsum("ij,j->i", basis[: j + 1], w)
            w -= np.einsum("i,ij->j", h, basis[: j + 1])
            h2 = np.einsum("ij,j->i", basis[: j + 1], w)
            w -= np.einsum("i,ij->j", h2, basis[: j + 1])
            H[: j + 1, j] = h + h2
            H[j + 1, j] = nw = math.sqrt(float(np.einsum("i,i->", w, w)))
            if nw <= 1e-15 * beta:
                k = j + 1
                break
            basis[j + 1] = w / nw
        e = np.zeros(k + 1)
        e[0] = beta
        y = np.linalg.lstsq(H[: k + 1, :k], e, rcond=None)[0]
        return precond(np.einsum("i,ij->j", y, basis[:k]))

    def _solve(self, b: np.ndarray, trans: bool, tol: float = 0.0) -> tuple[np.ndarray, float]:
        """Solve ``M x = b`` (or ``M^T x = b``); return x and the residual norm (inf-norm, or 1-norm
        for trans). ``tol``: a residual the caller accepts (the nearby strategy may stop there)."""
        norm = (lambda r: float(np.sum(np.abs(r)))) if trans else (lambda r: float(np.max(np.abs(r), initial=0.0)))
        # Relative to the solution's scale max|b| / (1 - gamma): a backward-stable LU solve leaves a
        # residual of about 1e-16 ||M|| ||x||, so a target relative to ||b|| alone could be unreachable.
        target = self.RTOL * max(norm(b), 1e-300) / (1.0 - self.mdp.gamma)
        if self._lu is None and self.method == "nearby":
            x, res = self._refine_nearby(b, trans, target, norm, tol)
            if x is not None:
                return x, res
            # The base is too far from this policy: factorise after all.
            self._factorize()
        elif self._lu is None:
            x = self._apply_update(b, trans)
            res = norm(self._residual(b, x, trans))
            if res > target:
                x = x + self._apply_update(self._residual(b, x, trans), trans)
                res = norm(self._residual(b, x, trans))
            if res <= target:
                return x, res
            # An ill-conditioned capacitance matrix: factorise after all.
            self._factorize()
        flag = "T" if trans else "N"
        x = self._lu.solve(b, trans=flag)
        res = norm(self._residual(b, x, trans))
        if res > target:
            # One step of iterative refinement recovers what round-off lost.
            x = x + self._lu.solve(self._residual(b, x, trans), trans=flag)
            res = norm(self._residual(b, x, trans))
        return x, res

    def solve(self, b, *, transpose: bool = False, tol: Optional[float] = None) -> np.ndarray:
        """``x = M^{-1} b`` (or ``M^{-T} b`` with ``transpose=True``), ``M = I - gamma P_pi``.

        Certified like every solve here: sets :attr:`solve_error_bound`, a bound on
        ``||x - M^{-1} b||_inf`` (on ``||x - M^{-T} b||_1`` transposed), the residual
        over ``1 - gamma``.

        Parameters
        ----------
        b : array_like (S,)
        transpose : bool
        tol : float, optional
            A residual norm the caller is content with (an inexact Newton step); only the
            ``"nearby"`` strategy stops early for it. Default: round-off.

        Returns
        -------
        ndarray (S,)
        """
        S = self.mdp.n_states
        arr = np.ascontiguousarray(b, dtype=float)
        if arr.shape != (S,):
            raise ValueError(f"b must have shape ({S},), got shape {arr.shape}")
        _check_finite(arr, "b")
        transpose = check_bool(transpose, "transpose")
        tol = 0.0 if tol is None else check_number(tol, "tol", minimum=0.0)
        x, res = self._solve(arr, transpose, tol)
        self.solve_error_bound = res / (1.0 - self.mdp.gamma)
        return x

    def reward_vector(self, R: np.ndarray) -> np.ndarray:
        """``r_pi(s) = sum_a pi(a|s) R(s, a)``."""
        if self.actions is not None:
            return R[np.arange(R.shape[0]), self.actions]
        return np.einsum("sa,sa->s", self.pi, R)

    def values(self, R: np.ndarray) -> np.ndarray:
        """``V^pi = (I - gamma P_pi)^{-1} r_pi`` for an (S, A) reward (eq. 3).

        Sets :attr:`value_error_bound`, a bound on ``||V - V^pi||_inf``.
        """
        b = np.ascontiguousarray(self.reward_vector(R), dtype=float)
        V, res = self._solve(b, False)
        self.value_error_bound = res / (1.0 - self.mdp.gamma)
        return V

    def state_occupancy(self, *, p0: Optional[np.ndarray] = None) -> np.ndarray:
        """``d = (I - gamma P_pi^T)^{-1} p0``, with ``d(s) = sum_t gamma^t P(s_t = s)``.

        Sets :attr:`occupancy_error_bound`, a bound on ``||d - d^pi||_1``.
        """
        b = self.mdp.initial if p0 is None else p0
        d, res = self._solve(np.ascontiguousarray(b, dtype=float), True)
        self.occupancy_error_bound = res / (1.0 - self.mdp.gamma)
        # Round-off can leave -1e-17 where the exact value is 0.
        np.maximum(d, 0.0, out=d)
        return d

    def stochastic_policy(self) -> np.ndarray:
        if self.pi is not None:
            return self.pi
        S, A = self.mdp.n_states, self.mdp.n_actions
        out = np.zeros((S, A))
        out[np.arange(S), self.actions] = 1.0
        return out


def q_values(mdp: MDP, values: np.ndarray, *, theta=None, reward=None) -> np.ndarray:
    """One Bellman backup: ``Q(s, a) = r(s, a) + gamma sum_s' P(s'|s,a) V(s')``.

    Parameters
    ----------
    values : ndarray (S,)
    theta, reward : the reward, keyword only; see :func:`irl_lab.state_action_reward`.

    Returns
    -------
    ndarray (S, A)
    """
    R = state_action_reward(mdp, theta=theta, reward=reward)
    V = np.asarray(values, dtype=float)
    if V.shape != (mdp.n_states,):
        raise ValueError(f"values must have shape ({mdp.n_states},), got shape {V.shape}")
    _check_finite(V, "values")
    return _backup(mdp, R, V)


def _backup(mdp: MDP, R: np.ndarray, V: np.ndarray) -> np.ndarray:
    return _q_from(mdp.P, mdp.gamma, R, V)


def state_values(mdp: MDP, policy, *, theta=None, reward=None) -> np.ndarray:
    """``V^pi`` by exact policy evaluation (a sparse solve).

    Parameters
    ----------
    policy : int ndarray (S,) or float ndarray (S, A)
    theta : ndarray (k,), optional; reward ``theta . phi(s)``.
    reward : ndarray (S,) or (S, A), optional; give exactly one of the two.

    Returns
    -------
    ndarray (S,)
    """
    R = state_action_reward(mdp, theta=theta, reward=reward)
    return PolicyEvaluator(mdp, policy).values(R)


def value_iteration(
    mdp: MDP,
    *,
    theta=None,
    reward=None,
    tol: float = 1e-10,
    max_iter: Optional[int] = None,
    initial_values: Optional[np.ndarray] = None,
) -> PlanningResult:
    """Value iteration ``V <- max_a [R + gamma P V]``.

    The reward is ``theta=`` (weights (k,)) or ``reward=`` ((S,) or (S, A));
    ``initial_values`` (S,) is the warm start (default 0).

    Stops when ``||V_{k+1} - V_k||_inf <= tol (1 - gamma) / gamma``, which
    bounds ``||V_{k+1} - V*||_inf`` by ``tol``. Needs about
    ``log(tol) / log(gamma)`` sweeps: 2,300 at ``gamma = 0.99``; prefer
    :func:`policy_iteration` for large discount factors.

    Raises
    ------
    ConvergenceError
        If ``max_iter`` sweeps (default: twice the predicted count) do not reach ``tol``.
    """
    tol = check_number(tol, "tol", minimum=0.0, strict=True)
    R = state_action_reward(mdp, theta=theta, reward=reward)
    g = mdp.gamma
    S = mdp.n_states
    V = np.zeros(S) if initial_values is None else np.array(initial_values, dtype=float)
    if V.shape != (S,):
        raise ValueError(f"initial_values must have shape ({S},), got shape {V.shape}")
    _check_finite(V, "initial_values")
    if g == 0.0:
        Q = R.copy()
        return PlanningResult(Q.max(axis=1), Q, greedy_policy(Q), 1, ResidualHistory(residual=[0.0]))
    scale = max(1.0, float(np.abs(R).max()) / (1 - g))
    threshold = tol * (1 - g) / g
    if max_iter is None:
        # At least one sweep: a loose tol makes the predicted count negative.
        # A subnormal gamma makes the threshold infinite: one sweep is then exact.
        predicted = np.log(threshold / (2 * scale)) / np.log(g) if np.isfinite(threshold) else 0.0
        max_iter = max(1, 2 * int(np.ceil(predicted)) + 10)
    else:
        max_iter = check_int(max_iter, "max_iter", 1)
    history = []
    for it in range(1, max_iter + 1):
        Q = _backup(mdp, R, V)
        V_new = Q.max(axis=1)
        res = float(np.max(np.abs(V_new - V)))
        history.append(res)
        V = V_new
        if res <= threshold:
            Q = _backup(mdp, R, V)
            return PlanningResult(Q.max(axis=1), Q, greedy_policy(Q), it, ResidualHistory(residual=history))
    raise ConvergenceError(
        f"value_iteration did not converge in max_iter={max_iter} sweeps "
        f"(last residual {history[-1]:.3g} > {threshold:.3g})"
    )


def _q_from(P: sp.csr_matrix, gamma: float, R: np.ndarray, V: np.ndarray) -> np.ndarray:
    """``Q = R + gamma P V`` (S, A) for ``P`` (S*A, S), in place of the matrix-vector product."""
    Q = _matvec(P, np.ascontiguousarray(V, dtype=float)).reshape(R.shape)
    Q *= gamma
    Q += R
    return Q


def _partial_evaluation(P: sp.csr_matrix, gamma: float, R: np.ndarray, pi: np.ndarray, V: np.ndarray,
                        sweeps: int) -> np.ndarray:
    """``sweeps`` applications of ``V <- r_pi + gamma P_pi V`` (the hot loop of the warm-up)."""
    S, A = R.shape
    rows = np.arange(S)
    # gamma P_pi, scaled once per round (saves a pass over V per sweep).
    indptr, indices, data = _selected_rows_kernel(P, rows * A + pi, gamma)
    r_pi = np.ascontiguousarray(_row_pick(R, pi), dtype=float)
    # Two buffers and the compiled kernel: no allocation and no scipy dispatch per sweep.
    V, W = np.array(V, dtype=float), np.empty(S)
    for _ in range(sweeps):
        np.copyto(W, r_pi)
        _sparsetools.csr_matvec(S, S, indptr, indices, data, V, W)
        V, W = W, V
    return V


def _modified_policy_iteration(
    P: sp.csr_matrix,
    gamma: float,
    R: np.ndarray,
    pi: np.ndarray,
    V: np.ndarray,
    sweeps: int,
    max_rounds: int,
    rtol: float,
    atol: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Puterman's modified policy iteration, used only to find a good start.

    ``P`` is (S*A, S) and ``R`` (S, A). Each round is one Bellman backup
    (improvement) followed by ``sweeps`` cheap partial-evaluation sweeps
    ``V <- r_pi + gamma P_pi V``. It stops when the Bellman residual falls below
    ``max(rtol * max|V|, atol)``. Exactness is not needed here: :func:`policy_iteration`
    certifies the result with exact solves.
    """
    S, A = R.shape
    rows = np.arange(S)
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        Q = _q_from(P, gamma, R, V)
        best = _row_max(Q)
        # Keep the current action on near-ties so the start policy survives flat Q.
        improve = best > _row_pick(Q, pi) + _tie_tol(Q)
        pi = np.where(improve, np.argmax(Q, axis=1), pi)
        residual = float(np.max(np.abs(best - V)))
        V = best
        if residual <= max(rtol * max(float(np.max(np.abs(V))), 1e-300), atol):
            break
        V = _partial_evaluation(P, gamma, R, pi, V, sweeps)
    return pi, V, rounds


def _propagate_switches(P, gamma: float, R: np.ndarray, pi: np.ndarray, V: np.ndarray, threshold: float,
                        sweeps: int = 5, max_rounds: int = 200) -> np.ndarray:
    """Follow a chain of improving switches with cheap sweeps between two exact evaluations.

    On large grids an exact step often switches a handful of states whose gain,
    once evaluated, lifts the next states upstream just over ``threshold``: a
    chain that exact steps would advance a few states per factorisation. Here
    modified policy iteration runs from the exact values ``V`` of the previous
    policy: ``sweeps`` partial evaluations, then a switch wherever a gain
    exceeds ``threshold``, until no state switches. Starting from exact values
    (``T V >= V``), modified policy iteration only ever raises the values
    (Puterman 1994, Thm. 6.5.5), so the proposal is no worse than ``pi``; the
    caller's next exact step decides, so the result never depends on this.
    """
    S, A = R.shape
    rows = np.arange(S)
    for _ in range(max_rounds):
        V = _partial_evaluation(P, gamma, R, pi, V, sweeps)
        Q = _q_from(P, gamma, R, V)
        improve = _row_max(Q) > _row_pick(Q, pi) + threshold
        if not improve.any():
            break
        pi = np.where(improve, greedy_policy(Q), pi)
    return pi


#: Above ``_LARGE_STATES`` the finest warm-up runs until its Bellman residual is below this times
#: max|V| (1e-5 below, where an LU is cheap): the improvement threshold of the exact steps
#: (``_improve_tol``), so that they find (almost) nothing left to improve. Stopping at 1e-5 left
#: 100-270 states to switch on 1024^2 worlds, and a second LU (13 s) costs more than the 10-15
#: extra rounds (4-5 s); benchmarks/README.md.
_WARM_RTOL = 1e-8

#: Below this many states the coarse-to-fine recursion solves exactly (an LU is then cheap).
_COARSEST = 4096


def _aggregate(P: sp.csr_matrix, R: np.ndarray, coords: np.ndarray):
    """Lump the states of each ``2 x ... x 2`` block of grid cells into one.

    The lumped MDP averages the members' transition rows and rewards
    (uniform weights): ``P_c(b'|b, a) = mean_{s in b} P(b'|s, a)``. On a grid
    its steps are as long as the fine ones, while its cells are twice as wide,
    so it learns in half the sweeps where values must travel. Returns the
    lumped ``P`` (n*A, n), ``R`` (n, A), the block coordinates (n, d) and
    the block of each fine state (S,).
    """
    S, A = R.shape
    half = coords // 2
    span = half.max(axis=0) + 1
    key = np.ravel_multi_index(tuple(half.T), tuple(span))
    uniq, label = np.unique(key, return_inverse=True)
    n = uniq.size
    weight = 1.0 / np.bincount(label, minlength=n)[label]
    # Columns s' -> block(s'); rows (s, a) -> (block(s), a), weighted by 1/|block|.
    Pl = P.tocoo()
    s_of_row, a_of_row = np.divmod(Pl.row, A)
    Pc = sp.csr_matrix(
        (Pl.data * weight[s_of_row], (label[s_of_row] * A + a_of_row, label[Pl.col])), shape=(n * A, n)
    )
    Pc.sum_duplicates()
    Rc = np.zeros((n, A))
    np.add.at(Rc, label, R * weight[:, None])
    cc = np.stack(np.unravel_index(uniq, tuple(span)), axis=1).astype(np.int64)
    return Pc, Rc, cc, label


def _coarse_to_fine_values(P: sp.csr_matrix, gamma: float, R: np.ndarray, coords: np.ndarray,
                           coarsest: int = None, rtol: float = 1e-5) -> np.ndarray:
    """Approximate ``V*`` of a grid MDP by solving ever coarser lumped copies.

    Lump ``2 x 2`` blocks (:func:`_aggregate`) until at most ``_COARSEST``
    states remain, solve that exactly, then at each finer level start modified
    policy iteration from the coarser values, interpolated (:func:`_prolong`).
    Only the finest level's warm-up remains for the caller. Long-range
    information (which region to head for) is found where sweeps are cheap;
    the finest sweeps only refine it.
    """
    levels = []  # per lumping: (finer coordinates, block of each finer state, lumped P, lumped R, block coordinates)
    coarsest = _COARSEST if coarsest is None else coarsest
    while R.shape[0] > coarsest:
        Pc, Rc, cc, label = _aggregate(P, R, coords)
        if Rc.shape[0] > 0.9 * R.shape[0]:
            break  # the blocks hardly lump anything (e.g. a one-cell-wide corridor)
        levels.append((coords, label, Pc, Rc, cc))
        P, R, coords = Pc, Rc, cc
    if not levels:
        return None
    S, A = R.shape
    coarsest = MDP(P, np.zeros((S, 1)), gamma, np.full(S, 1.0 / S), n_actions=A)
    V = policy_iteration(coarsest, reward=R).values
    for i in range(len(levels) - 1, 0, -1):
        P_i, R_i = levels[i - 1][2], levels[i - 1][3]
        V0 = _prolong(levels[i][0], levels[i][1], levels[i][4], V)
        _, V, _ = _modified_policy_iteration(P_i, gamma, R_i, greedy_policy(R_i), V0,
                                             sweeps=30, max_rounds=200, rtol=rtol)
    return _prolong(levels[0][0], levels[0][1], levels[0][4], V)


def _prolong(fine: np.ndarray, label: np.ndarray, coarse: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Cell-centred multilinear interpolation of block values ``V`` (n,) to the finer cells.

    A fine cell lies a quarter of a block from its block's centre along every
    axis, so it takes weight 3/4 from its own block and 1/4 from the block on
    its side, per axis (9/16, 3/16, 3/16, 1/16 in 2-D). Blocks that do not
    exist (outside the grid, walls) drop out and the weights are renormalised.
    Piecewise-constant injection would leave an error of half a cell's value
    step everywhere; this one is second order where ``V`` is smooth.
    """
    S, d = fine.shape
    index, lo = _cell_index(coarse)
    shape = np.array(index.shape)
    own = coarse[label] - lo
    side = 2 * (fine % 2) - 1
    num = np.zeros(S)
    den = np.zeros(S)
    for m in range(1 << d):
        step = np.array([(m >> k) & 1 for k in range(d)])
        w = float(np.prod(np.where(step == 1, 0.25, 0.75)))
        nb = own + step * side
        inside = np.all((nb >= 0) & (nb < shape), axis=1)
        j = np.full(S, -1, dtype=np.int64)
        j[inside] = index[tuple(nb[inside].T)]
        ok = j >= 0
        num[ok] += w * V[j[ok]]
        den[ok] += w
    return num / den


def _warm_up_rounds(warm_start, S: int) -> int:
    """How many modified-policy-iteration rounds ``warm_start`` asks for (``"auto"``: 200 from 1,024 states)."""
    if warm_start == "auto":
        rounds = 200 if S >= 1024 else 0
    elif warm_start is None:
        rounds = 0
    elif isinstance(warm_start, (int, np.integer)) and not isinstance(warm_start, bool) and warm_start >= 0:
        rounds = int(warm_start)
    else:
        raise ValueError(f"warm_start must be 'auto', None or a non-negative int, got {warm_start!r}")
    return rounds


def _warm_up(mdp: MDP, R: np.ndarray, pi: np.ndarray, rounds: int, initial_values, coarse_to_fine: bool,
             tol) -> np.ndarray:
    """The policy after ``rounds`` of modified policy iteration from ``initial_values`` (or a
    coarse-to-fine start on grids), tie-broken greedy for its values."""
    S = mdp.n_states
    V0 = None
    if initial_values is None:
        if coarse_to_fine and mdp.coordinates is not None and S > 4 * _COARSEST:
            V0 = _coarse_to_fine_values(mdp.P, mdp.gamma, R, mdp.coordinates)
        if V0 is None:
            V0 = np.zeros(S)
    else:
        V0 = np.asarray(initial_values, dtype=float)
        if V0.shape != (S,) or not np.all(np.isfinite(V0)):
            raise ValueError(f"initial_values must be a finite array of shape ({S},)")
    pi, V_w, _ = _modified_policy_iteration(mdp.P, mdp.gamma, R, pi, V0, sweeps=30, max_rounds=rounds,
                                            rtol=_WARM_RTOL if S > _LARGE_STATES else 1e-5,
                                            atol=0.0 if tol is None else tol)
    # Hand over the tie-broken greedy policy, so that the final tie-break changes few states.
    pi = greedy_policy(_backup(mdp, R, V_w))
    return pi


def policy_iteration(
    mdp: MDP,
    *,
    theta=None,
    reward=None,
    initial_policy=None,
    initial_values=None,
    warm_start="auto",
    max_iter: int = 1000,
    tol: Optional[float] = None,
    coarse_to_fine: bool = True,
    canonical_ties: Optional[bool] = None,
) -> PlanningResult:
    """Howard's policy iteration with exact, certified evaluation.

    Each step solves ``(I - gamma P_pi) V = r_pi`` and switches a state's
    action only when another action is better by more than ``tol``, which
    guarantees termination. The returned policy is then the greedy policy of
    the final ``Q`` with ties (within ``1e-9 max|Q|``) to the lowest action
    index, evaluated again if that changed it, as :func:`value_iteration`
    breaks ties (by default only up to 16,384 states; see ``canonical_ties``).

    Large MDPs (``warm_start="auto"`` and ``S >= 1024``) are solved with the
    same exact steps but far fewer factorisations (benchmarks/README.md):

    1. *Coarse to fine.* When the MDP has :attr:`~irl_lab.MDP.coordinates`
       (every gridworld does) and more than 16,384 states, ``2 x 2`` blocks of
       cells are lumped into one state (averaged transitions and rewards)
       until at most 4,096 remain; that MDP is solved exactly and its values,
       interpolated to the finer cells (cell-centred, multilinear), start
       modified policy iteration at the next finer level.
    2. *Warm-up.* Modified policy iteration (Puterman 1994, sec. 6.5),
       matrix-vector products only, until its Bellman residual is below
       ``1e-8 max|V|`` above 16,384 states (the exact steps' improvement
       threshold, or ``tol``), ``1e-5 max|V|`` below; it hands over its
       tie-broken greedy policy.
    3. *Exact steps.* A sparse LU of ``I - gamma P_pi``. Every step is
       followed by cheap sweeps that follow the chain of improvements it
       starts (from exact values modified policy iteration only raises
       values), and a policy within 24 states of the factorised one is
       solved by a low-rank (Woodbury) update of that LU.

    None of this changes the answer: termination and the certificate are
    always decided by exact evaluation.

    Parameters
    ----------
    theta, reward : the reward, keyword only; see :func:`irl_lab.state_action_reward`.
    initial_policy : int ndarray (S,), optional
        Warm start, e.g. the previous iteration's policy inside an IRL loop
        where successive rewards differ little. Default: greedy in ``r``.
    initial_values : ndarray (S,), optional
        Starting values for the warm-up (e.g. the previous ``values``); they
        replace the coarse-to-fine start.
    warm_start : "auto", int or None
        Cap on modified-policy-iteration rounds before the exact steps.
        ``"auto"`` uses 200 rounds when ``S >= 1024`` and none below, where a
        factorisation is cheap; ``0`` or ``None`` gives textbook Howard PI
        (no warm-up, no coarse-to-fine start, no chain sweeps).
    max_iter : int
        Cap on exact improvement steps.
    tol : float, optional
        A state switches action only when another action is better by more
        than ``tol`` (absolute); the iteration stops when none is, i.e. when
        the exact Bellman residual of the evaluated policy is at most ``tol``,
        which certifies ``||V* - V^pi||_inf <= tol / (1 - gamma)``. Default:
        ``1e-9 max|Q|``, the tie resolution of :func:`greedy_policy`, for
        textbook Howard PI; ``1e-8 max|Q|`` when the warm-up runs, because at
        the tie resolution near-tied staircase routes on large grids form
        chains that exact steps advance a few states at a time (52
        factorisations on ``abbeel_ng(512, 64, rng=default_rng(2))``).
    coarse_to_fine : bool
        Use step 1 when it applies (default True).
    canonical_ties : bool, optional
        Whether the returned policy must be the lowest-index tie-break of the
        final ``Q``. ``True``: always, at the price of one more evaluation
        (a factorisation when the tie-break changes many states). ``False``:
        never; the last exactly evaluated policy is returned. Default (None):
        up to 16,384 states (128 x 128), where an evaluation is cheap, and not
        above, where it changes 1,000-2,000 near-tied states on large grids
        and would cost another LU (2 s at 512 x 512, 8-13 s at 1024 x 1024).
        Either way the certificate is the same: every action of
        the returned policy is within ``tol`` of the best, and ``values``,
        ``q_values`` and ``evaluator`` describe the returned policy exactly.

    Returns
    -------
    PlanningResult
        ``n_iter`` counts exact steps; ``history.n_changed`` holds the number of
        states changed at each; ``evaluator`` holds the evaluation of the returned
        policy, which :func:`irl_lab.occupancy.occupancy_measure` reuses;
        ``bellman_residual`` and ``value_error_bound`` certify it.
    """
    R = state_action_reward(mdp, theta=theta, reward=reward)
    S = mdp.n_states
    max_iter = check_int(max_iter, "max_iter", 1)
    if canonical_ties is not None:
        canonical_ties = check_bool(canonical_ties, "canonical_ties")
    if tol is not None:
        tol = check_number(tol, "tol", minimum=0.0)
    if initial_policy is None:
        pi = greedy_policy(R)
    else:
        pi = validate_policy(mdp, initial_policy, name="initial_policy")
        if pi.ndim != 1:
            pi = greedy_policy(pi)
    rounds = _warm_up_rounds(warm_start, S)
    if rounds and mdp.gamma > 0:
        pi = _warm_up(mdp, R, pi, rounds, initial_values, coarse_to_fine, tol)
    history = []
    rows = np.arange(S)
    ev: Optional[PolicyEvaluator] = None
    base: Optional[PolicyEvaluator] = None  # the last evaluator that holds a factorisation
    V = None
    n_fact = n_solves = 0

    def near_base(policy) -> bool:
        return (base is not None and S >= 1024
                and np.count_nonzero(policy != base.actions) <= PolicyEvaluator.MAX_RANK)

    def evaluate(policy):
        # A policy within a few states of the factorised one is solved by a low-rank update of that
        # LU; anything else, and every small MDP, where an LU is cheap, gets its own LU.
        nonlocal base, n_fact, n_solves
        if near_base(policy):
            e = PolicyEvaluator(mdp, policy, base=base)
        else:
            base = None  # release the old factorisation first (hundreds of MiB at 512^2)
            e = PolicyEvaluator(mdp, policy)
        v = e.values(R)
        if e._lu is not None:
            base = e
        n_fact, n_solves = n_fact + e.n_factorizations, n_solves + e.n_base_solves
        return e, v

    for it in range(1, max_iter + 1):
        ev = None
        ev, V = evaluate(pi)
        Q = _backup(mdp, R, V)
        current = Q[rows, pi]
        best = _row_max(Q)
        threshold = tol if tol is not None else (_improve_tol(Q) if rounds else _tie_tol(Q))
        improve = best > current + threshold
        n_changed = int(improve.sum())
        history.append(n_changed)
        greedy = greedy_policy(Q)
        if n_changed == 0:
            if not np.array_equal(greedy, pi):
                if canonical_ties or (canonical_ties is None and S <= _LARGE_STATES):
                    # The tie-broken policy is optimal too (to the tolerance); evaluate it
                    # so that values, Q and the evaluator all describe the returned policy.
                    ev = None
                    ev, V = evaluate(greedy)
                    Q = _backup(mdp, R, V)
                else:
                    greedy = pi
            res = PlanningResult(V, Q, greedy, it, PolicyIterationHistory(n_changed=np.array(history, dtype=np.int64)),
                                 evaluator=ev)
            res.n_factorizations, res.n_base_solves = n_fact, n_solves
            res.bellman_residual = float(np.max(_row_max(Q) - V))
            res.value_error_bound = (max(res.bellman_residual, 0.0) + ev.value_error_bound) / (1.0 - mdp.gamma)
            return res
        # Switch to the tie-broken greedy action, so that the final tie-break changes few states.
        proposal = np.where(improve, greedy, pi)
        if rounds:
            proposal = _propagate_switches(mdp.P, mdp.gamma, R, proposal, V, threshold)
        pi = proposal
    raise ConvergenceError(f"policy_iteration did not converge in max_iter={max_iter} steps")


def optimal_policy(
    mdp: MDP,
    *,
    theta=None,
    reward=None,
    method: str = "policy_iteration",
    initial_policy=None,
) -> np.ndarray:
    """An optimal deterministic policy, int array (S,), for ``theta=`` or ``reward=``.

    ``method`` is ``"policy_iteration"`` (default, exact) or ``"value_iteration"``;
    ``initial_policy`` warm-starts policy iteration.
    """
    if method == "policy_iteration":
        return policy_iteration(mdp, theta=theta, reward=reward, initial_policy=initial_policy).policy
    if method == "value_iteration":
        return value_iteration(mdp, theta=theta, reward=reward).policy
    raise ValueError(f"method must be 'policy_iteration' or 'value_iteration', got {method!r}")
