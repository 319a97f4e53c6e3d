"""Tests of irl_lab.plot: each figure holds exactly the data it claims to show.

Drawing happens on the Agg backend. The checks read the artists back: heat
map arrays against ``world.to_grid``, arrow positions and directions against
the policy, line data against the trajectories' cells.
"""
from __future__ import annotations

import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.quiver import Quiver  # noqa: E402

import irl_lab  # noqa: E402
from irl_lab import plot  # noqa: E402
from irl_lab.worlds import gridworld, ng_russell, parking_lot, terrain  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures(monkeypatch):
    def no_show(*args, **kwargs):
        raise AssertionError("irl_lab.plot must never call pyplot.show")

    monkeypatch.setattr(plt, "show", no_show)
    yield
    plt.close("all")


@pytest.fixture
def world():
    # 4 x 5 with two walls and an absorbing goal, 5 actions so "stay" occurs.
    return gridworld(4, 5, walls=[(1, 1), (2, 3)], absorbing=[(0, 4)], n_actions=5, slip=0.1)


def by_gid(ax, gid):
    return [a for a in ax.get_children() if a.get_gid() == gid]


def heatmap_array(ax):
    (im,) = by_gid(ax, "heatmap")
    return np.ma.filled(im.get_array().astype(float), np.nan), im


def assert_book_frame(ax, world):
    assert ax.get_aspect() == 1.0
    assert list(ax.get_xticks()) == [] and list(ax.get_yticks()) == []
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert (x0, x1) == (-0.5, world.n_cols - 0.5)
    assert (y0, y1) == (world.n_rows - 0.5, -0.5)  # row 0 on top


# --------------------------------------------------------------- heat maps
def test_plot_reward_shows_world_reward(world):
    gen = np.random.default_rng(0)
    r = gen.normal(size=world.n_states)
    ax = plot.plot_reward(world, reward=r, title="r")
    arr, im = heatmap_array(ax)
    np.testing.assert_array_equal(arr, world.to_grid(r))
    assert np.isnan(arr[1, 1]) and np.isnan(arr[2, 3])
    assert im.colorbar is not None and im.colorbar.ax.get_ylabel() == "reward $r(s)$"
    assert ax.get_title() == "r"
    assert_book_frame(ax, world)
    (walls,) = by_gid(ax, "walls")
    assert len(walls.get_paths()) == 2
    # theta and the world's true theta.
    theta = gen.normal(size=world.mdp.n_features)
    arr, _ = heatmap_array(plot.plot_reward(world, theta=theta))
    np.testing.assert_allclose(arr, world.to_grid(world.mdp.features @ theta))
    pl = parking_lot()
    arr, _ = heatmap_array(plot.plot_reward(pl))
    np.testing.assert_allclose(arr, pl.to_grid(pl.mdp.features @ pl.theta))


def test_plot_reward_state_action_and_limits(world):
    r = np.arange(world.n_states, dtype=float)
    ax = plot.plot_reward(world, reward=np.repeat(r[:, None], 5, axis=1), vmin=-1, vmax=50, colorbar=False)
    arr, im = heatmap_array(ax)
    np.testing.assert_array_equal(arr, world.to_grid(r))
    assert im.colorbar is None and im.norm.vmin == -1 and im.norm.vmax == 50
    R = np.random.default_rng(1).normal(size=(world.n_states, 5))
    arr, im = heatmap_array(plot.plot_reward(world, reward=R))
    np.testing.assert_allclose(arr, world.to_grid(R.mean(axis=1)))
    assert "mean over actions" in im.colorbar.ax.get_ylabel()


def test_plot_reward_rejects_bad_input(world):
    with pytest.raises(ValueError, match="at most one"):
        plot.plot_reward(world, reward=np.zeros(world.n_states), theta=np.zeros(world.mdp.n_features))
    with pytest.raises(ValueError, match="no true theta"):
        plot.plot_reward(world)
    with pytest.raises(ValueError, match="reward must have shape"):
        plot.plot_reward(world, reward=np.zeros(world.n_states + 1))
    with pytest.raises(ValueError, match="non-finite"):
        plot.plot_reward(world, reward=np.full(world.n_states, np.nan))
    with pytest.raises(ValueError, match="GridWorld"):
        plot.plot_reward(world.mdp, reward=np.zeros(world.n_states))


def test_plot_values_and_annotations(world):
    r = np.zeros(world.n_states)
    r[world.state(0, 4)] = 1.0
    res = irl_lab.policy_iteration(world.mdp, reward=r)
    ax = plot.plot_values(world, res.q_values, annotate=True, fmt="{:.3f}")
    arr, im = heatmap_array(ax)
    np.testing.assert_allclose(arr, world.to_grid(res.values), atol=1e-9)  # max_a Q = V*
    texts = by_gid(ax, "value-text")
    assert len(texts) == world.n_states
    for t in texts:
        x, y = t.get_position()
        s = world.state(round(y), int(x))
        assert t.get_text() == f"{res.values[s]:.3f}"
    assert im.colorbar.ax.get_ylabel() == "value $V(s)$"


def test_plot_visitation_sums_eta_over_actions(world):
    pi = irl_lab.optimal_policy(world.mdp, reward=np.eye(world.n_states)[world.state(0, 4)])
    eta = irl_lab.occupancy_measure(world.mdp, pi)
    arr, im = heatmap_array(plot.plot_visitation(world, eta))
    np.testing.assert_allclose(arr, world.to_grid(eta.sum(axis=1)))
    assert "visitation" in im.colorbar.ax.get_ylabel()
    d = eta.sum(axis=1)
    d[0] = 0.0
    arr, im = heatmap_array(plot.plot_visitation(world, d, log=True, floor=1e-3))
    np.testing.assert_allclose(arr, world.to_grid(d))
    assert isinstance(im.norm, mcolors.LogNorm)
    assert im.norm.vmax == pytest.approx(d.max())
    assert im.norm.vmin == pytest.approx(max(d[d > 0].min(), 1e-3 * d.max()))
    with pytest.raises(ValueError, match="non-negative"):
        plot.plot_visitation(world, -np.ones(world.n_states))
    with pytest.raises(ValueError, match="zero everywhere"):
        plot.plot_visitation(world, np.zeros(world.n_states), log=True)


# ------------------------------------------------------------------ policy
def _arrows(ax):
    qs = [c for c in ax.collections if isinstance(c, Quiver)]
    assert len(qs) <= 1
    if not qs:
        return np.zeros((0, 2)), np.zeros((0, 2))
    q = qs[0]
    return np.column_stack([q.X, q.Y]), np.column_stack([q.U, q.V])


def test_plot_policy_one_arrow_per_non_absorbing_state(world):
    gen = np.random.default_rng(2)
    pi = gen.integers(0, 4, size=world.n_states)  # moves only
    ax = plot.plot_policy(world, pi)
    xy, uv = _arrows(ax)
    n_live = int((~world.absorbing).sum())
    assert len(xy) == n_live
    live = np.flatnonzero(~world.absorbing)
    np.testing.assert_array_equal(xy, world.state_cell[live][:, ::-1])  # x = col, y = row
    deltas = world.action_deltas[pi[live]]
    np.testing.assert_allclose(uv / np.linalg.norm(uv, axis=1, keepdims=True), deltas[:, ::-1])
    (stars,) = by_gid(ax, "absorbing")
    np.testing.assert_array_equal(stars.get_offsets(), [[4, 0]])
    assert not by_gid(ax, "policy-stay")
    assert_book_frame(ax, world)


def test_plot_policy_arrows_point_the_right_way_on_screen(world):
    # Each action's arrow, in display coordinates (y up), must point where it moves.
    pi = np.zeros(world.n_states, dtype=int)
    expected = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0)}  # up, right, down, left on screen
    for a, (ex, ey) in expected.items():
        pi[:] = a
        ax = plot.plot_policy(world, pi)
        ax.figure.canvas.draw()
        xy, uv = _arrows(ax)
        tail = ax.transData.transform(xy[0])
        head = ax.transData.transform(xy[0] + uv[0])
        d = (head - tail) / np.linalg.norm(head - tail)
        np.testing.assert_allclose(d, (ex, ey), atol=1e-9)
        plt.close(ax.figure)


def test_plot_policy_stay_and_stochastic(world):
    pi = np.full(world.n_states, 4)  # stay everywhere
    pi[world.state(3, 0)] = 1
    ax = plot.plot_policy(world, pi)
    xy, _ = _arrows(ax)
    (dots,) = by_gid(ax, "policy-stay")
    assert len(xy) == 1 and len(dots.get_offsets()) == int((~world.absorbing).sum()) - 1
    # Stochastic, argmax mode: same arrows as the deterministic argmax policy.
    gen = np.random.default_rng(3)
    P = gen.dirichlet(np.ones(5), size=world.n_states)
    det = P.argmax(axis=1)
    ax1 = plot.plot_policy(world, P)
    ax2 = plot.plot_policy(world, det)
    for a, b in zip(_arrows(ax1), _arrows(ax2)):
        np.testing.assert_allclose(a, b)
    # Weighted mode: one arrow per (state, moving action) with probability > 1%,
    # length proportional to the probability relative to the state's maximum.
    P[:, 0] = 0.005
    P /= P.sum(axis=1, keepdims=True)
    ax = plot.plot_policy(world, P, stochastic="weighted")
    xy, uv = _arrows(ax)
    live = ~world.absorbing
    keep = (P > 0.01) & live[:, None]
    keep[:, 4] = False  # "stay" is a dot
    assert len(xy) == keep.sum()
    lengths = np.sort(np.linalg.norm(uv, axis=1))
    ss, aa = np.nonzero(keep)
    rel = P[ss, aa] / P[ss].max(axis=1)
    np.testing.assert_allclose(lengths, np.sort(rel * lengths.max() / rel.max()))
    with pytest.raises(ValueError, match="stochastic"):
        plot.plot_policy(world, P, stochastic="mean")


def test_plot_policy_subsamples_large_grids():
    w = gridworld(100, 60, features=np.ones((100, 60, 1)))
    ax = plot.plot_policy(w, np.zeros(w.n_states, dtype=int))
    xy, _ = _arrows(ax)
    stride = 4  # ceil(100 / 25)
    assert len(xy) == len(range(2, 100, stride)) * len(range(2, 60, stride))
    assert ((xy - 2) % stride == 0).all()
    xy, _ = _arrows(plot.plot_policy(w, np.zeros(w.n_states, dtype=int), stride=10))
    assert len(xy) == 10 * 6
    with pytest.raises(ValueError, match="stride"):
        plot.plot_policy(w, np.zeros(w.n_states, dtype=int), stride=0)


def test_plot_policy_validates_policy(world):
    with pytest.raises(ValueError, match="policy"):
        plot.plot_policy(world, np.full(world.n_states, 7))
    with pytest.raises(ValueError, match="policy"):
        plot.plot_policy(world, np.ones((world.n_states, 5)))


def test_policy_overlays_a_heat_map_without_redrawing_walls(world):
    r = np.arange(world.n_states, dtype=float)
    ax = plot.plot_reward(world, reward=r)
    same = plot.plot_policy(world, np.zeros(world.n_states, dtype=int), ax=ax)
    assert same is ax
    assert len(by_gid(ax, "walls")) == 1 and len(ax.images) == 1


# ------------------------------------------------------------- trajectories
def test_plot_trajectories_line_data_matches_states():
    w = ng_russell()
    pi = irl_lab.optimal_policy(w.mdp, theta=w.theta)
    tr = irl_lab.sample_trajectories(w.mdp, pi, 7, 12, np.random.default_rng(0))
    ax = plot.plot_trajectories(w, tr, max_trajectories=5)
    lines = by_gid(ax, "trajectory")
    assert len(lines) == 5
    for line, states in zip(lines, tr.states[:5]):
        np.testing.assert_array_equal(line.get_xdata(), w.state_cell[states, 1])
        np.testing.assert_array_equal(line.get_ydata(), w.state_cell[states, 0])
    (starts,) = by_gid(ax, "trajectory-start")
    np.testing.assert_array_equal(starts.get_offsets(), w.state_cell[tr.states[:5, 0]][:, ::-1])
    # A list of state arrays, and a list of (states, actions) pairs, give the same lines.
    for form in (list(tr.states), list(tr)):
        ax2 = plot.plot_trajectories(w, form, max_trajectories=5)
        for l1, l2 in zip(lines, by_gid(ax2, "trajectory")):
            np.testing.assert_array_equal(l1.get_xydata(), l2.get_xydata())


def test_plot_trajectories_trims_at_absorbing_and_spreads(world):
    g = world.state(0, 4)
    a, b = world.state(0, 2), world.state(0, 3)
    paths = [np.array([a, b, g, g, g]), np.array([a, a, b])]
    ax = plot.plot_trajectories(world, paths)
    l1, l2 = by_gid(ax, "trajectory")
    np.testing.assert_array_equal(l1.get_xdata(), [2, 3, 4])
    np.testing.assert_array_equal(l2.get_xdata(), [2, 2, 3])
    ax = plot.plot_trajectories(world, paths, trim_absorbing=False, spread=0.4)
    l1, l2 = by_gid(ax, "trajectory")
    np.testing.assert_allclose(l1.get_xdata(), np.array([2, 3, 4, 4, 4]) - 0.2)
    np.testing.assert_allclose(l2.get_ydata(), np.zeros(3) + 0.2)


def test_plot_trajectories_rejects_bad_input(world):
    with pytest.raises(ValueError, match="outside"):
        plot.plot_trajectories(world, [np.array([0, world.n_states])])
    with pytest.raises(ValueError, match="empty"):
        plot.plot_trajectories(world, [])
    with pytest.raises(ValueError, match="non-integer"):
        plot.plot_trajectories(world, [np.array([0.5, 1.0])])
    with pytest.raises(ValueError, match="max_trajectories"):
        plot.plot_trajectories(world, [np.array([0])], max_trajectories=0)


# ------------------------------------------------------------------ labels
@pytest.mark.parametrize("make", [parking_lot, lambda: terrain(12, 15, rng=np.random.default_rng(0))])
def test_plot_labels_codes_and_legend(make):
    w = make()
    ax = plot.plot_labels(w, title="map")
    (im,) = by_gid(ax, "labels")
    codes = np.asarray(im.get_array())
    names = [t.get_text().replace(" ", "_") for t in ax.get_legend().get_texts()]
    assert sorted(names) == sorted(np.unique(w.cell_labels))
    np.testing.assert_array_equal(np.array(names)[codes], w.cell_labels)
    # Each label is drawn in its book colour.
    cmap = im.get_cmap()
    for i, n in enumerate(names):
        assert mcolors.to_hex(cmap(im.norm(i))) == mcolors.to_hex(plot.LABEL_COLORS[n])
    with pytest.raises(ValueError, match="cell_labels"):
        plot.plot_labels(gridworld(2, 2))


def test_label_colors_fall_back_to_palette():
    cols = plot.label_colors(["road", "mystery", "other"], colors={"road": "#000000"})
    assert cols == ["#000000", plot.CATEGORICAL_PALETTE[0], plot.CATEGORICAL_PALETTE[1]]


# ------------------------------------------------------------------ figures
def test_given_axes_are_returned_and_rendering_works(world, tmp_path):
    fig, axs = plt.subplots(1, 3)
    assert plot.plot_reward(world, reward=np.zeros(world.n_states), ax=axs[0]) is axs[0]
    assert plot.plot_visitation(world, np.ones(world.n_states), ax=axs[1], log=True) is axs[1]
    assert plot.plot_trajectories(world, [np.arange(3)], ax=axs[2]) is axs[2]
    out = tmp_path / "fig.png"
    fig.savefig(out)
    assert out.stat().st_size > 1000


@pytest.mark.slow
def test_import_does_not_load_pyplot():
    code = "import sys, irl_lab, irl_lab.plot; assert 'matplotlib.pyplot' not in sys.modules, 'pyplot loaded'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_plot_bakeoff_intervals_draws_mean_and_interval_per_m():
    rows = [{"method": meth, "m": m, "repeat": r, "fraction": v + 0.01 * r, "transfer": float("nan"),
             "seconds": 0.5} for meth, v in (("BC (uniform)", 0.3), ("LPAL", 0.9)) for m in (1, 5)
            for r in range(4)]
    res = irl_lab.BakeoffResult(rows, ("BC (uniform)", "LPAL"), (1, 5), float("nan"))
    fig, ax = plt.subplots()
    irl_lab.plot.plot_bakeoff_intervals(res, key="fraction", ax=ax, title="t")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["m = 1 (control)", "m = 5"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["BC (uniform)", "LPAL"]
    # Each errorbar container's marker sits at the mean, its bar spans the t-interval.
    mean, lo, hi, _ = irl_lab.mean_interval([0.3, 0.31, 0.32, 0.33])
    line = ax.containers[0].lines[0]
    assert np.isclose(line.get_xdata()[0], mean)
    seg = ax.containers[0].lines[2][0].get_segments()[0]
    assert np.allclose(sorted(seg[:, 0]), [lo, hi])
    with pytest.raises(ValueError, match="key"):
        irl_lab.plot.plot_bakeoff_intervals(res, key="value")
    with pytest.raises(ValueError, match="m=2"):
        irl_lab.plot.plot_bakeoff_intervals(res, ms=(2,))
    plt.close("all")
