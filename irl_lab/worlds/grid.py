"""The general N x M gridworld: cells, walls, absorbing cells, slip, per-cell features.

Geometry
--------
Cell ``(row, col)`` has row 0 at the top. States are the non-wall cells in
row-major order; ``cell_state[row, col]`` is a cell's state index (-1 for a
wall) and ``state_cell[s]`` the cell of state ``s``.

Dynamics
--------
Actions, in this order: 0 ``up`` (row - 1), 1 ``right`` (col + 1), 2 ``down``
(row + 1), 3 ``left`` (col - 1) and, with ``n_actions=5``, 4 ``stay``. A move
off the grid or into a wall leaves the agent where it is. With probability
``slip`` the chosen action is replaced by one drawn uniformly from *all* ``A``
actions (the chosen one included), so the intended move happens with
probability ``1 - slip + slip / A``:

    P(s' | s, a) = (1 - slip) [s' = next(s, a)] + (slip / A) sum_b [s' = next(s, b)].

An absorbing cell moves to itself under every action, whatever the slip.
The transition matrix is built without a Python loop over states (lecture
§2.2 conventions of :mod:`irl_lab.mdp`: row ``s*A + a`` is ``P(.|s, a)``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Optional, Sequence, Union

import numpy as np
import scipy.sparse as sp

from .._validation import check_int as _check_int
from ..mdp import MDP

__all__ = ["GridWorld", "gridworld", "grid_transitions", "ACTION_NAMES", "ACTION_DELTAS"]

#: Names of the actions, by index. Four-action worlds use the first four.
ACTION_NAMES: tuple[str, ...] = ("up", "right", "down", "left", "stay")

#: ``(drow, dcol)`` of each action, by index; read-only.
ACTION_DELTAS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1], [0, 0]], dtype=np.int64)
ACTION_DELTAS.setflags(write=False)

#: Above this many states (64 x 64) the default one-hot features (a dense S x S
#: matrix, 128 MiB at the limit, copied once more by MDP) are refused: pass features.
MAX_ONE_HOT_STATES = 4096

Cells = Union[Iterable[Sequence[int]], np.ndarray]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class GridWorld:
    """A gridworld MDP together with what plotting and IRL code need to know.

    Attributes
    ----------
    mdp : MDP
        The MDP; states are the non-wall cells in row-major order.
    shape : tuple (rows, cols)
    cell_state : int ndarray (rows, cols)
        State index of each cell, -1 for a wall.
    state_cell : int ndarray (S, 2)
        ``(row, col)`` of each state.
    feature_names : tuple of str, length k
        One name per column of ``mdp.features``.
    cell_labels : str ndarray (rows, cols) or None
        Semantic label of each cell (e.g. ``"grass"``); walls are ``"wall"``.
    theta : float ndarray (k,) or None
        The true reward weights, ``r(s) = theta . phi(s)`` (lecture eq. 7),
        where the world has one.
    action_deltas : int ndarray (A, 2)
        ``(drow, dcol)`` of each action.
    action_names : tuple of str, length A
    absorbing : bool ndarray (S,)
        States that transition to themselves under every action.
    slip : float
        Probability that a uniformly random action replaces the chosen one.
    name : str
        Short name of the world, for titles.
    start : int or None
        The start state when ``p0`` is a point mass, else None.
    goal : int or None
        The goal state, where the world has a single one, else None.

    All arrays are read-only. Instances compare by identity.
    """

    mdp: MDP
    shape: tuple[int, int]
    cell_state: np.ndarray
    state_cell: np.ndarray
    feature_names: tuple[str, ...]
    cell_labels: Optional[np.ndarray]
    theta: Optional[np.ndarray]
    action_deltas: np.ndarray
    action_names: tuple[str, ...]
    absorbing: np.ndarray
    slip: float = 0.0
    name: str = "gridworld"
    start: Optional[int] = None
    goal: Optional[int] = None

    # ------------------------------------------------------------- shape
    @property
    def n_rows(self) -> int:
        return self.shape[0]

    @property
    def n_cols(self) -> int:
        return self.shape[1]

    @property
    def n_states(self) -> int:
        return self.mdp.n_states

    @property
    def n_actions(self) -> int:
        return self.mdp.n_actions

    @property
    def walls(self) -> np.ndarray:
        """Bool array (rows, cols), True on wall cells."""
        return self.cell_state < 0

    # ------------------------------------------------------- conversions
    def to_grid(self, values, *, fill: float = np.nan) -> np.ndarray:
        """Lay per-state values out on the grid.

        Parameters
        ----------
        values : array (S,) or (S, ...)
        fill : float
            Value of wall cells (NaN by default, which plots leave blank).

        Returns
        -------
        float ndarray (rows, cols) or (rows, cols, ...)
        """
        v = np.asarray(values, dtype=float)
        if v.ndim == 0 or v.shape[0] != self.n_states:
            raise ValueError(
                f"values must have shape ({self.n_states}, ...) (one per state), got shape {v.shape}"
            )
        out = np.full(self.shape + v.shape[1:], fill, dtype=float)
        out[self.state_cell[:, 0], self.state_cell[:, 1]] = v
        return out

    def from_grid(self, grid) -> np.ndarray:
        """Inverse of :meth:`to_grid`: the values of the state cells, shape (S, ...)."""
        g = np.asarray(grid)
        if g.shape[:2] != self.shape:
            raise ValueError(f"grid must have shape {self.shape} + (...), got shape {g.shape}")
        return g[self.state_cell[:, 0], self.state_cell[:, 1]]

    def state(self, row: int, col: int) -> int:
        """State index of cell ``(row, col)``; ValueError for a wall or a cell off the grid."""
        r, c = int(row), int(col)
        if not (0 <= r < self.n_rows and 0 <= c < self.n_cols):
            raise ValueError(f"cell ({r}, {c}) is outside the {self.n_rows}x{self.n_cols} grid")
        s = int(self.cell_state[r, c])
        if s < 0:
            raise ValueError(f"cell ({r}, {c}) is a wall and has no state")
        return s

    def cell(self, state: int) -> tuple[int, int]:
        """``(row, col)`` of ``state``."""
        s = int(state)
        if not 0 <= s < self.n_states:
            raise ValueError(f"state {s} is outside 0..{self.n_states - 1}")
        r, c = self.state_cell[s]
        return int(r), int(c)

    def reward(self, *, theta=None) -> np.ndarray:
        """State reward ``r(s) = theta . phi(s)`` (eq. 7), shape (S,); default: the true theta."""
        if theta is None:
            if self.theta is None:
                raise ValueError(f"world {self.name!r} has no true theta; pass theta=")
            theta = self.theta
        th = np.asarray(theta, dtype=float)
        if th.shape != (self.mdp.n_features,):
            raise ValueError(f"theta must have shape ({self.mdp.n_features},), got shape {th.shape}")
        return self.mdp.features @ th

    def __repr__(self) -> str:
        return (
            f"GridWorld(name={self.name!r}, shape={self.shape}, n_states={self.n_states}, "
            f"n_actions={self.n_actions}, n_features={self.mdp.n_features}, slip={self.slip}, "
            f"gamma={self.mdp.gamma})"
        )


# ------------------------------------------------------------------ helpers
def _cell_mask(cells: Optional[Cells], name: str, shape: tuple[int, int]) -> np.ndarray:
    """Turn an iterable of (row, col) pairs, or a bool mask (rows, cols), into a mask."""
    rows, cols = shape
    if cells is None:
        return np.zeros(shape, dtype=bool)
    if isinstance(cells, np.ndarray) and cells.dtype == bool:
        if cells.shape != shape:
            raise ValueError(f"{name} as a bool mask must have shape {shape}, got shape {cells.shape}")
        return cells.copy()
    try:
        arr = np.asarray(list(cells) if not isinstance(cells, np.ndarray) else cells)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an iterable of (row, col) pairs or a bool mask of shape {shape}") from None
    mask = np.zeros(shape, dtype=bool)
    if arr.size == 0:
        return mask
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must be (row, col) pairs, got an array of shape {arr.shape}")
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        arr = arr.astype(np.int64)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{name} must hold integer (row, col) pairs, got {arr[0].tolist()!r}")
    bad = (arr[:, 0] < 0) | (arr[:, 0] >= rows) | (arr[:, 1] < 0) | (arr[:, 1] >= cols)
    if bad.any():
        r, c = arr[np.flatnonzero(bad)[0]]
        raise ValueError(f"{name} cell ({r}, {c}) is outside the {rows}x{cols} grid")
    mask[arr[:, 0], arr[:, 1]] = True
    return mask


def grid_transitions(
    cell_state: np.ndarray,
    state_cell: np.ndarray,
    absorbing: np.ndarray,
    n_actions: int,
    slip: float,
) -> sp.csr_matrix:
    """The (S*A, S) CSR transition matrix of a gridworld, built without a loop over states.

    Parameters
    ----------
    cell_state : int ndarray (rows, cols), -1 on walls
    state_cell : int ndarray (S, 2)
    absorbing : bool ndarray (S,)
    n_actions : 4 or 5
    slip : float in [0, 1]

    Returns
    -------
    scipy.sparse.csr_matrix (S*A, S)
        Canonical CSR (sorted column indices, no duplicates, no explicit zeros);
        row ``s*A + a`` is ``P(.|s, a)`` of the module docstring.
    """
    rows, cols = cell_state.shape
    S = state_cell.shape[0]
    A = int(n_actions)
    itype = np.int32 if S * A * A < np.iinfo(np.int32).max else np.int64
    here = np.arange(S, dtype=itype)

    # nxt[s, b]: the state reached when action b is executed in s.
    r = state_cell[:, 0].astype(itype)[:, None] + ACTION_DELTAS[None, :A, 0].astype(itype)
    c = state_cell[:, 1].astype(itype)[:, None] + ACTION_DELTAS[None, :A, 1].astype(itype)
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    np.clip(r, 0, rows - 1, out=r)
    np.clip(c, 0, cols - 1, out=c)
    nxt = cell_state.astype(itype)[r, c]
    nxt = np.where(inside & (nxt >= 0), nxt, here[:, None])  # off-grid or wall: stay
    nxt[absorbing] = here[absorbing, None]

    if slip == 0.0:
        indptr = np.arange(S * A + 1, dtype=itype)
        return sp.csr_matrix((np.ones(S * A), nxt.ravel(), indptr), shape=(S * A, S))

    # All rows of a state share one support: the distinct states in nxt[s, :].
    # Each gets slip * (multiplicity / A); the intended one also gets 1 - slip.
    ns = np.sort(nxt, axis=1)
    first = np.ones(ns.shape, dtype=bool)
    first[:, 1:] = ns[:, 1:] != ns[:, :-1]
    n_distinct = first.sum(axis=1)
    pos = np.flatnonzero(first.ravel())
    support = ns.ravel()[pos]
    multiplicity = np.diff(np.append(pos, S * A))
    offset = np.zeros(S, dtype=itype)
    np.cumsum(n_distinct[:-1], out=offset[1:])

    row_len = np.repeat(n_distinct, A)
    indptr = np.zeros(S * A + 1, dtype=itype)
    np.cumsum(row_len, out=indptr[1:])
    nnz = int(indptr[-1])
    # Entry j of row s*A + a is support[offset[s] + j].
    src = np.arange(nnz, dtype=itype) - np.repeat(indptr[:-1] - np.repeat(offset, A), row_len)
    indices = support[src]
    data = multiplicity[src] * (slip / A)
    data[indices == np.repeat(nxt.ravel(), row_len)] += 1.0 - slip
    data[np.repeat(row_len == 1, row_len)] = 1.0  # single-successor rows (absorbing): exactly 1
    P = sp.csr_matrix((data, indices, indptr), shape=(S * A, S))
    P.has_sorted_indices = True
    return P


# ------------------------------------------------------------------ builder
def _grid_features(features, feature_names, shape: tuple, open_mask: np.ndarray):
    """``gridworld``'s features ``phi`` (S, k), dense or sparse, and their names."""
    rows, cols = shape
    S = int(open_mask.sum())
    if features is None:
        if S > MAX_ONE_HOT_STATES:
            raise ValueError(
                f"features=None means one-hot features, an {S}x{S} dense matrix; "
                f"pass explicit features for grids above {MAX_ONE_HOT_STATES} states"
            )
        phi = np.eye(S)
        default_names = tuple(f"s{i}" for i in range(S))
    elif sp.issparse(features):
        # Sparse per-state (S, k) or per-cell (rows*cols, k) features stay sparse.
        f = sp.csr_array(features, dtype=float)
        if f.shape[0] == S:
            phi = f
        elif f.shape[0] == rows * cols:
            phi = f[np.flatnonzero(open_mask.ravel())]
        else:
            raise ValueError(f"sparse features must have shape ({S}, k) or ({rows * cols}, k), got shape {f.shape}")
        default_names = tuple(f"f{j}" for j in range(phi.shape[1]))
    else:
        f = np.asarray(features, dtype=float)
        if f.ndim == 2 and f.shape[0] == S:
            phi = f  # already one row per state
        elif f.ndim == 2 and f.shape[0] == rows * cols:
            phi = f[open_mask.ravel()]
        elif f.ndim == 3 and f.shape[:2] == shape:
            # Without walls a reshape is a view: no copy of a large feature matrix.
            phi = f.reshape(S, -1) if S == rows * cols else f[open_mask]
        else:
            raise ValueError(
                f"features must have shape ({rows}, {cols}, k) or ({S}, k), got shape {f.shape}"
            )
        # Non-finite values are reported by MDP, naming the state and feature.
        default_names = tuple(f"f{j}" for j in range(phi.shape[1]))
    k = phi.shape[1]
    if feature_names is None:
        names = default_names
    else:
        names = tuple(str(n) for n in feature_names)
        if len(names) != k:
            raise ValueError(f"feature_names has {len(names)} names but there are {k} features")
    return phi, names


def _grid_initial(initial, shape: tuple, wall_mask: np.ndarray, state_cell: np.ndarray) -> np.ndarray:
    """``gridworld``'s ``p0`` (S,): uniform over open cells by default; grid- or state-shaped otherwise."""
    open_mask = ~wall_mask
    S = int(open_mask.sum())
    if initial is None:
        p0 = np.full(S, 1.0 / S)
    else:
        p = np.asarray(initial, dtype=float)
        if p.shape == shape:
            on_wall = wall_mask & (p != 0)
            if on_wall.any():
                r, c = np.argwhere(on_wall)[0]
                raise ValueError(f"initial puts mass {p[r, c]:g} on wall cell ({r}, {c})")
            p = p[open_mask]
        elif p.shape != (S,):
            raise ValueError(f"initial must have shape {shape} or ({S},), got shape {p.shape}")
        if not np.all(np.isfinite(p)) or (p < 0).any():
            s = int(np.flatnonzero(~np.isfinite(p) | (p < 0))[0])
            r, c = state_cell[s]
            raise ValueError(f"initial has an invalid probability {p[s]!r} at cell ({r}, {c})")
        if abs(p.sum() - 1.0) > 1e-8:
            raise ValueError(f"initial must sum to 1 (a distribution p0), sums to {p.sum():.10g}")
        p0 = p.copy()
    return p0


def gridworld(
    rows: int,
    cols: int,
    *,
    features=None,
    n_actions: int = 4,
    slip: float = 0.0,
    walls: Optional[Cells] = (),
    absorbing: Optional[Cells] = (),
    gamma: float = 0.9,
    initial=None,
    theta=None,
    feature_names: Optional[Sequence[str]] = None,
    cell_labels=None,
    name: str = "gridworld",
    start: Optional[Sequence[int]] = None,
    goal: Optional[Sequence[int]] = None,
) -> GridWorld:
    """Build an N x M gridworld MDP (dynamics in the module docstring).

    Parameters
    ----------
    rows, cols : int
        Grid size, each >= 1.
    features : float ndarray (rows, cols, k) or (S, k), optional
        Per-cell features ``phi`` (wall entries are ignored), or per-state
        features in state order. Default: one
        indicator per state (k = S), which is allowed up to
        ``MAX_ONE_HOT_STATES`` states.
    n_actions : 4 or 5
        4 compass moves, plus ``stay`` with 5.
    slip : float in [0, 1]
        Probability that a uniformly random action (over all A) replaces the chosen one.
    walls, absorbing : iterable of (row, col), or bool ndarray (rows, cols)
        Wall cells (no state; never entered) and absorbing cells (self-loops).
    gamma : float in [0, 1)
    initial : float ndarray (rows, cols) or (S,), optional
        ``p0``; default uniform over the non-wall cells. A grid-shaped
        ``initial`` must put no mass on walls.
    theta : float ndarray (k,), optional
        True reward weights, stored on the world.
    feature_names : sequence of k str, optional
        Default ``"s<index>"`` for one-hot features, ``"f<j>"`` otherwise.
    cell_labels : str array (rows, cols), optional
        Semantic labels; wall cells are relabelled ``"wall"``.
    name : str
    start, goal : (row, col), optional
        Recorded on the world (as states). ``start`` does not change ``p0``.

    Returns
    -------
    GridWorld

    Raises
    ------
    ValueError
        For a size below 1, ``n_actions`` not 4 or 5, ``slip`` outside
        [0, 1], walls or absorbing cells off the grid, an absorbing cell on a
        wall, a grid with only walls, features/labels/initial/theta of the
        wrong shape, or ``initial`` that is not a distribution over non-wall cells.
    """
    rows = _check_int(rows, "rows", 1)
    cols = _check_int(cols, "cols", 1)
    shape = (rows, cols)
    if isinstance(n_actions, bool) or n_actions not in (4, 5):
        raise ValueError(f"n_actions must be 4 (compass moves) or 5 (plus stay), got {n_actions!r}")
    try:
        slip = float(slip)
    except (TypeError, ValueError):
        raise ValueError(f"slip must be a probability in [0, 1], got {slip!r}") from None
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must be a probability in [0, 1], got {slip!r}")

    wall_mask = _cell_mask(walls, "walls", shape)
    absorb_mask = _cell_mask(absorbing, "absorbing", shape)
    both = wall_mask & absorb_mask
    if both.any():
        r, c = np.argwhere(both)[0]
        raise ValueError(f"absorbing cell ({r}, {c}) is a wall")
    if wall_mask.all():
        raise ValueError("walls cover every cell: the grid has no states")

    open_mask = ~wall_mask
    S = int(open_mask.sum())
    cell_state = np.full(shape, -1, dtype=np.int64)
    cell_state[open_mask] = np.arange(S)
    state_cell = np.argwhere(open_mask).astype(np.int64)  # row-major, matches cell_state
    absorbing_s = absorb_mask[open_mask]

    phi, names = _grid_features(features, feature_names, shape, open_mask)
    p0 = _grid_initial(initial, shape, wall_mask, state_cell)
    k = phi.shape[1]
    th = None
    if theta is not None:
        th = np.asarray(theta, dtype=float)
        if th.shape != (k,):
            raise ValueError(f"theta must have shape ({k},), got shape {th.shape}")
        if not np.all(np.isfinite(th)):
            raise ValueError("theta has a non-finite entry")
        th = _readonly(th.copy())

    labels = None
    if cell_labels is not None:
        labels = np.asarray(cell_labels).astype(str)
        if labels.shape != shape:
            raise ValueError(f"cell_labels must have shape {shape}, got shape {labels.shape}")
        labels = np.where(wall_mask, "wall", labels) if wall_mask.any() else labels.copy()
        labels = _readonly(labels)

    def _state_arg(cell, argname):
        if cell is None:
            return None
        r, c = (int(x) for x in cell)
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(f"{argname} cell ({r}, {c}) is outside the {rows}x{cols} grid")
        if wall_mask[r, c]:
            raise ValueError(f"{argname} cell ({r}, {c}) is a wall")
        return int(cell_state[r, c])

    start_s = _state_arg(start, "start")
    goal_s = _state_arg(goal, "goal")

    P = grid_transitions(cell_state, state_cell, absorbing_s, n_actions, slip)
    mdp = MDP(P, phi, gamma, p0, n_actions=n_actions, coordinates=state_cell)
    return GridWorld(
        mdp=mdp,
        shape=shape,
        cell_state=_readonly(cell_state),
        state_cell=_readonly(state_cell),
        feature_names=names,
        cell_labels=labels,
        theta=th,
        action_deltas=_readonly(ACTION_DELTAS[:n_actions].copy()),
        action_names=ACTION_NAMES[:n_actions],
        absorbing=_readonly(absorbing_s.copy()),
        slip=slip,
        name=str(name),
        start=start_s,
        goal=goal_s,
    )
