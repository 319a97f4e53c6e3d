"""Every gridworld figure of the book: reward, values, visitation, policy, trajectories, labels.

All functions take a :class:`irl_lab.worlds.GridWorld`, draw on ``ax`` (a new
figure when ``ax=None``) and return the Axes; none calls ``pyplot.show``.
Cell ``(row, col)`` is drawn centred at ``x = col, y = row`` with row 0 at
the top, so overlays (policy arrows, trajectories) line up with heat maps.
Functions compose: ``ax = plot_reward(world); plot_policy(world, pi, ax=ax)``.

Matplotlib is imported on first use, so ``import irl_lab`` stays cheap and
never touches pyplot's global state; pyplot is used only to make a new figure
when no ``ax`` is given (so notebooks display it). This module stands on
:mod:`irl_lab.mdp` and :mod:`irl_lab.worlds` alone.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Mapping, Optional, Sequence

import numpy as np

from ._validation import check_int
from .demos import parse_trajectories
from .mdp import validate_policy
from .worlds import GridWorld

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = [
    "REWARD_CMAP",
    "VALUE_CMAP",
    "VISITATION_CMAP",
    "WALL_COLOR",
    "WALL_HATCH",
    "POLICY_ARROW_STYLE",
    "ABSORBING_STYLE",
    "TRAJECTORY_STYLE",
    "LABEL_COLORS",
    "CATEGORICAL_PALETTE",
    "plot_reward",
    "plot_values",
    "plot_visitation",
    "plot_policy",
    "plot_trajectories",
    "plot_labels",
    "label_colors",
    "plot_bakeoff",
    "plot_bakeoff_intervals",
]

# ------------------------------------------------------------ book-wide style
#: Colormap of reward heat maps.
REWARD_CMAP = "viridis"
#: Colormap of value heat maps.
VALUE_CMAP = "cividis"
#: Colormap of state-visitation heat maps.
VISITATION_CMAP = "magma"
#: Wall cells: grey, hatched.
WALL_COLOR = "#5a5a5a"
WALL_HATCH = "///"
#: Policy arrows: white with a dark edge, legible on light and dark cells alike.
POLICY_ARROW_STYLE: dict = {"facecolor": "white", "edgecolor": "black", "linewidth": 0.6}
#: Marker of absorbing cells.
ABSORBING_STYLE: dict = {"marker": "*", "s": 170, "facecolor": "white", "edgecolor": "black", "linewidth": 0.9}
#: Trajectory lines.
TRAJECTORY_STYLE: dict = {"color": "#e8590c", "linewidth": 1.8, "alpha": 0.75}
#: Colours of the semantic cell labels of parking_lot and terrain.
LABEL_COLORS: dict = {
    "road": "#8c8c8c",
    "grass": "#9ad48b",
    "forest": "#2f6f3a",
    "water": "#4a90d9",
    "rock": "#a6896b",
    "parked_car": "#d62728",
    "parking_space": "#f4f1de",
    "sidewalk": "#d8c9a3",
    "goal": "#ffd43b",
    "wall": WALL_COLOR,
}
#: Colours for labels not in LABEL_COLORS, in order (colour-blind-safe Okabe-Ito).
CATEGORICAL_PALETTE: tuple = (
    "#e69f00", "#56b4e9", "#009e73", "#f0e442", "#0072b2", "#d55e00", "#cc79a7", "#000000",
)
#: Grids up to this side get thin cell boundary lines.
_GRIDLINE_MAX = 32
#: Default cap on arrows per side for large grids (arrows are then subsampled).
_MAX_ARROWS_PER_SIDE = 25


# -------------------------------------------------------------------- helpers
def _check_world(world) -> GridWorld:
    if not isinstance(world, GridWorld):
        raise ValueError(f"world must be an irl_lab.worlds.GridWorld, got {type(world).__name__}")
    return world


def _new_axes(world: GridWorld, colorbar: bool) -> "Axes":
    import matplotlib.pyplot as plt  # only here: a figure the notebook will display

    rows, cols = world.shape
    width = 4.8
    height = float(np.clip(width * rows / cols, 2.0, 8.0))
    fig, ax = plt.subplots(figsize=(width + (1.0 if colorbar else 0.0), height), layout="constrained")
    return ax


def _frame(ax: "Axes", world: GridWorld, title: Optional[str]) -> None:
    """Equal aspect, the grid's extent, no tick clutter, cell lines on small grids."""
    rows, cols = world.shape
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)  # row 0 at the top
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if max(rows, cols) <= _GRIDLINE_MAX:
        ax.set_xticks(np.arange(-0.5, cols, 1.0), minor=True)
        ax.set_yticks(np.arange(-0.5, rows, 1.0), minor=True)
        ax.grid(which="minor", color="white", linewidth=0.6, alpha=0.6)
        ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)
    if title is not None:
        ax.set_title(title)


def _draw_walls(ax: "Axes", world: GridWorld) -> None:
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    cells = np.argwhere(world.walls)
    if not len(cells):
        return
    rects = [Rectangle((c - 0.5, r - 0.5), 1.0, 1.0) for r, c in cells]
    coll = PatchCollection(
        rects,
        facecolor=WALL_COLOR,
        edgecolor="#3a3a3a",
        linewidth=0.0,
        hatch=WALL_HATCH if len(rects) <= 5000 else None,
        zorder=2,
    )
    coll.set_gid("walls")
    ax.add_collection(coll)


def _prepare(world, ax, title, colorbar: bool, background: bool) -> "Axes":
    """New or given axes with frame and walls; ``background`` greys a blank axes."""
    world = _check_world(world)
    fresh = ax is None
    if fresh:
        ax = _new_axes(world, colorbar)
    if background and not ax.images:
        ax.set_facecolor("#ececec")
    if fresh or not ax.images:
        _draw_walls(ax, world)
    _frame(ax, world, title)
    return ax


def _per_state(world: GridWorld, values, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    S, A = world.n_states, world.n_actions
    if v.shape not in ((S,), (S, A)):
        raise ValueError(f"{name} must have shape ({S},) or ({S}, {A}), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        s = int(np.argwhere(~np.isfinite(v))[0][0])
        raise ValueError(f"{name} has a non-finite value at state {s}")
    return v


def _heatmap(ax, world, per_state, *, cmap, norm=None, colorbar, label, vmin=None, vmax=None):
    import matplotlib as mpl

    grid = np.ma.masked_invalid(world.to_grid(per_state))
    cm = mpl.colormaps[cmap] if isinstance(cmap, str) else cmap
    cm = cm.with_extremes(bad=cm(0.0), under=cm(0.0))  # log-scale zeros show as the lowest colour
    im = ax.imshow(
        grid,
        cmap=cm,
        norm=norm,
        vmin=None if norm is not None else vmin,
        vmax=None if norm is not None else vmax,
        interpolation="nearest",
        origin="upper",
        extent=(-0.5, world.n_cols - 0.5, world.n_rows - 0.5, -0.5),
        zorder=0,
    )
    im.set_gid("heatmap")
    if colorbar:
        cb = ax.figure.colorbar(im, ax=ax, shrink=0.85, pad=0.03)
        cb.set_label(label)
    return im


# ------------------------------------------------------------------ heat maps
def plot_reward(
    world: GridWorld,
    *,
    theta=None,
    reward=None,
    ax: Optional["Axes"] = None,
    cmap=REWARD_CMAP,
    colorbar: bool = True,
    title: Optional[str] = None,
    vmin: Optional[float] = None,
    vmax: Optional[float] = None,
    label: Optional[str] = None,
) -> "Axes":
    """Heat map of a reward over the grid; walls hatched grey.

    Parameters
    ----------
    world : GridWorld
    theta : array (k,), optional
        Reward weights, ``r(s) = theta . phi(s)`` (eq. 7). With neither
        ``reward`` nor ``theta``, the world's true theta is used.
    reward : array (S,) or (S, A), optional
        Explicit reward; an (S, A) reward is shown averaged over actions.
    ax : Axes, optional
    cmap : str or Colormap
    colorbar : bool
        Add a colorbar labelled ``label`` (default "reward r(s)").
    title : str, optional
    vmin, vmax : float, optional
        Colour limits, e.g. to put a learned and the true reward on one scale.

    Returns
    -------
    Axes
        ``ax.images[0]`` holds ``world.to_grid(r)`` (walls masked).
    """
    world = _check_world(world)
    if reward is not None and theta is not None:
        raise ValueError("give at most one of reward= and theta=")
    if reward is not None:
        r = _per_state(world, reward, "reward")
        if r.ndim == 2:
            same = np.allclose(r, r[:, :1])
            r = r[:, 0] if same else r.mean(axis=1)
            if label is None and not same:
                label = "reward, mean over actions"
    else:
        r = world.reward(theta=theta)
    ax = _prepare(world, ax, title, colorbar, background=False)
    _heatmap(ax, world, r, cmap=cmap, colorbar=colorbar, label=label or "reward $r(s)$", vmin=vmin, vmax=vmax)
    return ax


def plot_values(
    world: GridWorld,
    values,
    *,
    ax: Optional["Axes"] = None,
    cmap=VALUE_CMAP,
    colorbar: bool = True,
    title: Optional[str] = None,
    annotate: bool = False,
    fmt: str = "{:.2f}",
    label: str = "value $V(s)$",
) -> "Axes":
    """Heat map of state values ``V(s)``, shape (S,) (or Q-values (S, A): their max).

    ``annotate=True`` writes each value in its cell (small grids only).
    """
    world = _check_world(world)
    v = _per_state(world, values, "values")
    if v.ndim == 2:
        v = v.max(axis=1)
    ax = _prepare(world, ax, title, colorbar, background=False)
    im = _heatmap(ax, world, v, cmap=cmap, colorbar=colorbar, label=label)
    if annotate:
        norm = im.norm
        cm = im.get_cmap()
        for s in range(world.n_states):
            r, c = world.state_cell[s]
            rgb = np.asarray(cm(norm(v[s])))[:3]
            dark = rgb @ np.array([0.299, 0.587, 0.114]) < 0.5
            # Low in the cell, clear of a policy arrow drawn on top.
            ax.text(c, r + 0.37, fmt.format(v[s]), ha="center", va="center", fontsize=6.5,
                    color="white" if dark else "black", gid="value-text", zorder=5)
    return ax


def plot_visitation(
    world: GridWorld,
    d_or_eta,
    *,
    ax: Optional["Axes"] = None,
    log: bool = False,
    cmap=VISITATION_CMAP,
    colorbar: bool = True,
    title: Optional[str] = None,
    label: Optional[str] = None,
    floor: float = 1e-6,
) -> "Axes":
    """Heat map of the state visitation ``d(s)``.

    Parameters
    ----------
    d_or_eta : array (S,) or (S, A)
        A state visitation ``d`` or an occupancy measure ``eta`` (eq. 38), which
        is summed over actions: ``d(s) = sum_a eta(s, a)``. Must be >= 0.
    log : bool
        Logarithmic colour scale from ``floor * max(d)`` up; cells below
        (including never-visited ones) take the lowest colour.

    Returns
    -------
    Axes
        ``ax.images[0]`` holds ``world.to_grid(d)``.
    """
    import matplotlib.colors as mcolors

    world = _check_world(world)
    d = _per_state(world, d_or_eta, "d_or_eta")
    if d.ndim == 2:
        d = d.sum(axis=1)
    if (d < 0).any():
        s = int(np.flatnonzero(d < 0)[0])
        raise ValueError(f"d_or_eta must be non-negative, got {d[s]:g} at state {s}")
    norm = None
    if log:
        top = float(d.max())
        if top <= 0:
            raise ValueError("d_or_eta is zero everywhere: nothing to show on a log scale")
        positive = d[d > 0]
        norm = mcolors.LogNorm(vmin=max(float(positive.min()), floor * top), vmax=top)
    if label is None:
        label = "discounted visitation $d(s)$" + (" (log scale)" if log else "")
    ax = _prepare(world, ax, title, colorbar, background=False)
    _heatmap(ax, world, d, cmap=cmap, norm=norm, colorbar=colorbar, label=label)
    return ax


# --------------------------------------------------------------------- policy
def _subsample_mask(world: GridWorld, stride: int) -> np.ndarray:
    """States whose cell lies on the ``stride`` lattice (centred in each block)."""
    if stride == 1:
        return np.ones(world.n_states, dtype=bool)
    off = stride // 2
    rc = world.state_cell
    return ((rc[:, 0] - off) % stride == 0) & ((rc[:, 1] - off) % stride == 0)


def plot_policy(
    world: GridWorld,
    policy,
    *,
    ax: Optional["Axes"] = None,
    color: Optional[str] = None,
    stride: Optional[int] = None,
    stochastic: str = "argmax",
    show_absorbing: bool = True,
    title: Optional[str] = None,
    arrow_length: float = 0.62,
) -> "Axes":
    """Arrows of a policy, one per non-absorbing cell; absorbing cells get a star.

    Parameters
    ----------
    policy : int array (S,) or float array (S, A)
        Deterministic or stochastic policy.
    color : str, optional
        Arrow face colour (default :data:`POLICY_ARROW_STYLE`).
    stride : int, optional
        Draw every ``stride``-th cell in each direction; default 1 up to
        25 x 25 grids, larger beyond so that about 25 arrows span a side.
    stochastic : {"argmax", "weighted"}
        For an (S, A) policy: one full-length arrow for the most likely action
        (ties to the lowest index), or one arrow from the cell centre per
        action with probability > 1%, its length proportional to that
        probability relative to the state's most likely action.
    show_absorbing : bool
    arrow_length : float
        Length, in cells, of a certain (probability 1) move.

    Returns
    -------
    Axes
        The arrows are a Quiver with gid ``"policy"``; "stay" actions are dots
        (gid ``"policy-stay"``), absorbing cells stars (gid ``"absorbing"``).
    """
    world = _check_world(world)
    pol = validate_policy(world.mdp, policy)
    if stochastic not in ("argmax", "weighted"):
        raise ValueError(f"stochastic must be 'argmax' or 'weighted', got {stochastic!r}")
    if stride is None:
        stride = max(1, int(np.ceil(max(world.shape) / _MAX_ARROWS_PER_SIDE)))
    else:
        stride = check_int(stride, "stride", 1)
    ax = _prepare(world, ax, title, colorbar=False, background=True)

    S, A = world.n_states, world.n_actions
    shown = _subsample_mask(world, stride) & ~world.absorbing
    if pol.ndim == 1:
        states = np.flatnonzero(shown)
        acts = pol[states]
        weight = np.ones(states.size)
    elif stochastic == "argmax":
        states = np.flatnonzero(shown)
        acts = np.argmax(pol[states], axis=1)
        weight = np.ones(states.size)
    else:
        ss, aa = np.nonzero((pol > 0.01) & shown[:, None])
        states, acts = ss, aa
        weight = pol[ss, aa] / pol[ss].max(axis=1)
    weighted = pol.ndim == 2 and stochastic == "weighted"

    deltas = world.action_deltas[acts].astype(float)
    moving = np.any(deltas != 0, axis=1)
    rc = world.state_cell[states].astype(float)
    # Weighted arrows start at the centre (a compass rose); the others are centred.
    length = (0.75 if weighted else 1.0) * arrow_length * stride * weight
    style = dict(POLICY_ARROW_STYLE)
    if color is not None:
        style["facecolor"] = color
    if moving.any():
        q = ax.quiver(
            rc[moving, 1],
            rc[moving, 0],
            deltas[moving, 1] * length[moving],
            deltas[moving, 0] * length[moving],
            angles="xy",
            scale_units="xy",
            scale=1.0,
            units="xy",
            width=(0.06 if weighted else 0.11) * stride,
            headwidth=3.2,
            headlength=2.8,
            headaxislength=2.5,
            pivot="tail" if weighted else "middle",
            minshaft=1.0,
            minlength=0.0,
            zorder=4,
            **style,
        )
        q.set_gid("policy")
    if (~moving).any():
        sizes = 30.0 * np.clip(weight[~moving], 0.2, 1.0)
        dots = ax.scatter(rc[~moving, 1], rc[~moving, 0], s=sizes, marker="o", zorder=4,
                          facecolor=style["facecolor"], edgecolor=style["edgecolor"], linewidth=0.6)
        dots.set_gid("policy-stay")
    if show_absorbing and world.absorbing.any():
        ab = world.state_cell[world.absorbing]
        stars = ax.scatter(ab[:, 1], ab[:, 0], zorder=5, **ABSORBING_STYLE)
        stars.set_gid("absorbing")
    return ax


# --------------------------------------------------------------- trajectories
def _trajectory_states(world: GridWorld, trajectories) -> list:
    """Trajectories, an int array (n, H) or (H,), or a list of state arrays or pairs: 1-D state arrays."""
    return [row for st, _ in parse_trajectories(trajectories, world.n_states) for row in st]


def plot_trajectories(
    world: GridWorld,
    trajectories,
    *,
    ax: Optional["Axes"] = None,
    max_trajectories: int = 20,
    color: Optional[str] = None,
    alpha: Optional[float] = None,
    linewidth: Optional[float] = None,
    spread: float = 0.0,
    trim_absorbing: bool = True,
    show_start: bool = True,
    title: Optional[str] = None,
) -> "Axes":
    """Overlay state paths on the grid.

    Parameters
    ----------
    trajectories : irl_lab.Trajectories, int array (n, H) or (H,), or list of state arrays
        (or of ``(states, actions)`` pairs).
    max_trajectories : int
        Draw only the first this many.
    spread : float
        Shift trajectory ``i`` of ``n`` by ``(i / (n - 1) - 1/2) * spread``
        cells diagonally, so that overlapping paths stay distinguishable
        (deterministic; 0 draws them exactly through cell centres).
    trim_absorbing : bool
        Stop each path at its first absorbing state, where it would sit still.
    show_start : bool
        Mark each path's first state with a circle.

    Returns
    -------
    Axes
        One Line2D per trajectory (gid ``"trajectory"``) with x = column and
        y = row of its states.
    """
    world = _check_world(world)
    max_trajectories = check_int(max_trajectories, "max_trajectories", 1)
    paths = _trajectory_states(world, trajectories)[:max_trajectories]
    ax = _prepare(world, ax, title, colorbar=False, background=True)
    style = dict(TRAJECTORY_STYLE)
    for key, val in (("color", color), ("alpha", alpha), ("linewidth", linewidth)):
        if val is not None:
            style[key] = val
    n = len(paths)
    starts = []
    for i, st in enumerate(paths):
        if trim_absorbing:
            hit = np.flatnonzero(world.absorbing[st])
            if hit.size:
                st = st[: hit[0] + 1]
        shift = (i / (n - 1) - 0.5) * spread if n > 1 else 0.0
        rc = world.state_cell[st].astype(float) + shift
        (line,) = ax.plot(rc[:, 1], rc[:, 0], zorder=3, solid_capstyle="round", **style)
        line.set_gid("trajectory")
        starts.append(rc[0])
    if show_start:
        st0 = np.array(starts)
        m = ax.scatter(st0[:, 1], st0[:, 0], s=28, marker="o", zorder=4,
                       facecolor="white", edgecolor=style["color"], linewidth=1.4)
        m.set_gid("trajectory-start")
    return ax


# --------------------------------------------------------------------- labels
def label_colors(labels: Sequence[str], *, colors: Optional[Mapping[str, str]] = None) -> list:
    """Colour of each label: ``colors``, then :data:`LABEL_COLORS`, then :data:`CATEGORICAL_PALETTE`."""
    table = dict(LABEL_COLORS)
    if colors:
        table.update(colors)
    out, spare = [], 0
    for lab in labels:
        if lab in table:
            out.append(table[lab])
        else:
            out.append(CATEGORICAL_PALETTE[spare % len(CATEGORICAL_PALETTE)])
            spare += 1
    return out


def plot_labels(
    world: GridWorld,
    *,
    ax: Optional["Axes"] = None,
    colors: Optional[Mapping[str, str]] = None,
    legend: bool = True,
    title: Optional[str] = None,
) -> "Axes":
    """Map of the semantic cell labels (parking_lot, terrain) in categorical colours.

    Returns
    -------
    Axes
        ``ax.images[0]`` holds, per cell, the index of its label in the
        legend order (labels in order of first appearance, row-major); the
        legend, outside the right edge, names each colour.
    """
    import matplotlib.colors as mcolors
    from matplotlib.patches import Patch

    world = _check_world(world)
    if world.cell_labels is None:
        raise ValueError(f"world {world.name!r} has no cell_labels to plot")
    labels = world.cell_labels
    flat = labels.ravel()
    _, first = np.unique(flat, return_index=True)
    names = [str(flat[i]) for i in np.sort(first)]
    index = {n: i for i, n in enumerate(names)}
    codes = np.vectorize(index.__getitem__, otypes=[np.int64])(labels)
    cols = label_colors(names, colors=colors)
    ax = _prepare(world, ax, title, colorbar=False, background=False)
    im = ax.imshow(
        codes,
        cmap=mcolors.ListedColormap(cols),
        vmin=-0.5,
        vmax=len(names) - 0.5,
        interpolation="nearest",
        origin="upper",
        extent=(-0.5, world.n_cols - 0.5, world.n_rows - 0.5, -0.5),
        zorder=0,
    )
    im.set_gid("labels")
    if legend:
        handles = [Patch(facecolor=c, edgecolor="#444444", label=n.replace("_", " ")) for n, c in zip(names, cols)]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False, fontsize=8)
    return ax


# ------------------------------------------------------------------- bake-off
#: Line styles of the bake-off's method families: imitation dashed, IRL solid, game-theoretic dotted.
_BAKEOFF_FAMILY = {
    "BC (uniform)": "--", "BC (nearest)": "--", "DAgger": "--", "SMILe": "--",
    "LP-IRL": "-", "max-margin": "-", "projection": "-", "MMP": "-", "MaxEnt": "-",
    "MWAL": ":", "LPAL": ":",
}


#: Eleven distinguishable colours: Okabe-Ito's eight (black last) and three of Tol's.
_BAKEOFF_COLORS = CATEGORICAL_PALETTE[:7] + ("#882255", "#44aa99", "#999933", "#000000")


def plot_bakeoff(result, *, key: str = "fraction", ax: Optional["Axes"] = None,
                 title: Optional[str] = None, methods: Optional[Sequence[str]] = None) -> "Axes":
    """Median ``key`` (``"fraction"``, ``"transfer"`` or ``"seconds"``) against m, one line per method.

    ``result`` is an :class:`irl_lab.BakeoffResult` (anything with ``rows``,
    ``methods`` and ``ms``). The band shows the range over repeats. Methods
    with no finite value of ``key`` (e.g. no transfer for behaviour cloning)
    are left out.
    """
    import matplotlib.pyplot as plt

    if key not in ("fraction", "transfer", "seconds"):
        raise ValueError(f"key must be 'fraction', 'transfer' or 'seconds', got {key!r}")
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.0))
    ms = np.asarray(result.ms, dtype=float)
    names = list(result.methods if methods is None else methods)
    for i, meth in enumerate(names):
        med, lo, hi = [], [], []
        for m in result.ms:
            xs = np.array([r[key] for r in result.rows if r["method"] == meth and r["m"] == m], dtype=float)
            xs = xs[np.isfinite(xs)]
            med.append(np.median(xs) if xs.size else np.nan)
            lo.append(xs.min() if xs.size else np.nan)
            hi.append(xs.max() if xs.size else np.nan)
        if not np.isfinite(med).any():
            continue
        color = _BAKEOFF_COLORS[i % len(_BAKEOFF_COLORS)]
        ax.plot(ms, med, _BAKEOFF_FAMILY.get(meth, "-"), marker="o", ms=3.5, color=color, label=meth, lw=1.6)
        ax.fill_between(ms, lo, hi, color=color, alpha=0.12, lw=0)
    ax.set_xscale("log")
    ax.set_xticks(ms)
    ax.set_xticklabels([str(m) for m in result.ms])
    ax.minorticks_off()
    if key == "seconds":
        ax.set_yscale("log")
    ax.set_xlabel("number m of expert trajectories")
    ax.set_ylabel({"fraction": "value / expert's value", "transfer": "value / expert's, held-out maps",
                   "seconds": "wall time per call (s)"}[key])
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    return ax


#: Okabe-Ito colours and markers of the numbers m in :func:`plot_bakeoff_intervals`.
_INTERVAL_STYLES = (("#0072b2", "o"), ("#e69f00", "s"), ("#009e73", "D"), ("#d55e00", "^"), ("#cc79a7", "v"))


def plot_bakeoff_intervals(result, *, key: str = "fraction", ms: Optional[Sequence[int]] = None,
                           ax: Optional["Axes"] = None, title: Optional[str] = None,
                           methods: Optional[Sequence[str]] = None, level: float = 0.95,
                           control_m: Optional[int] = 1) -> "Axes":
    """Mean ``key`` with its confidence interval, one row per method and one marker per m.

    ``result`` is an :class:`irl_lab.BakeoffResult` whose repeats are
    independent worlds; the bars are :meth:`~irl_lab.BakeoffResult.interval`
    (Student-t, ``level``). Methods are listed top to bottom in the order of
    ``result.methods``; methods without a finite value of ``key`` are left out.
    ``control_m`` (default 1) is marked "control" in the legend: at m = 1
    DAgger and SMILe run one round, i.e. behaviour cloning on a fresh draw.
    """
    import matplotlib.pyplot as plt

    if key not in ("fraction", "transfer", "seconds"):
        raise ValueError(f"key must be 'fraction', 'transfer' or 'seconds', got {key!r}")
    ms = tuple(result.ms if ms is None else ms)
    for m in ms:
        if m not in result.ms:
            raise ValueError(f"m={m!r} is not in the result; it has {tuple(result.ms)}")
    if len(ms) > len(_INTERVAL_STYLES):
        raise ValueError(f"at most {len(_INTERVAL_STYLES)} values of m, got {len(ms)}")
    iv = result.interval(key=key, level=level)
    names = [mt for mt in (result.methods if methods is None else methods)
             if np.isfinite(iv[mt][0][[result.ms.index(m) for m in ms]]).any()]
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 0.32 * len(names) + 1.2))
    offsets = (np.arange(len(ms)) - (len(ms) - 1) / 2) * 0.22
    n_max = 0
    for j, m in enumerate(ms):
        i = result.ms.index(m)
        color, marker = _INTERVAL_STYLES[j]
        mean = np.array([iv[mt][0][i] for mt in names])
        lo = np.array([iv[mt][1][i] for mt in names])
        hi = np.array([iv[mt][2][i] for mt in names])
        n_max = max([n_max] + [int(iv[mt][3][i]) for mt in names])
        y = np.arange(len(names)) + offsets[j]
        label = f"m = {m}" + (" (control)" if control_m is not None and m == control_m else "")
        ax.errorbar(mean, y, xerr=np.vstack([mean - lo, hi - mean]), fmt=marker, color=color, ms=4.5,
                    capsize=2.5, elinewidth=1.2, label=label)
    ax.set_yticks(np.arange(len(names)), names)
    ax.set_ylim(len(names) - 0.5, -0.5)
    if key == "seconds":
        ax.set_xscale("log")
    ax.set_xlabel({"fraction": "value / expert's value", "transfer": "value / expert's value, held-out maps",
                   "seconds": "wall time per call (s)"}[key]
                  + f"\n(mean and {level:.0%} interval over {n_max} worlds)")
    if title:
        ax.set_title(title, loc="left")
    ax.grid(True, axis="x", alpha=0.3)
    # Above the axes, right-aligned: the rows' markers can reach any part of the plot.
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=len(ms), fontsize=8, frameon=False,
              handletextpad=0.3, columnspacing=1.0, borderaxespad=0.2)
    return ax
