"""Tests of irl_lab.worlds: the gridworld builder and the course's worlds.

The vectorised transition builder is checked against a plain-loop
construction written here straight from the definition (module docstring of
``irl_lab.worlds.grid``), cell by cell, on random small grids with walls,
absorbing cells, both action sets and any slip; and against hand-computed
numbers on a 3 x 4 grid.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi
import scipy.stats as stats
from hypothesis import given, settings
from hypothesis import strategies as st

import irl_lab
from irl_lab.worlds import (
    ACTION_NAMES,
    PARKING_LOT_FEATURES,
    PARKING_LOT_MAP,
    TERRAIN_FEATURES,
    TERRAIN_TYPES,
    GridWorld,
    abbeel_ng,
    abbeel_ng_theta,
    gridworld,
    ng_russell,
    parking_lot,
    terrain,
)

MOVES = {"up": (-1, 0), "right": (0, 1), "down": (1, 0), "left": (0, -1), "stay": (0, 0)}


# ------------------------------------------------------------------ reference
def reference_transitions(rows, cols, walls, absorbing, n_actions, slip):
    """Dense (S, A, S) P built by loops over cells, actions and executed actions."""
    walls, absorbing = set(map(tuple, walls)), set(map(tuple, absorbing))
    cells = [(r, c) for r in range(rows) for c in range(cols) if (r, c) not in walls]
    index = {cell: i for i, cell in enumerate(cells)}
    names = ACTION_NAMES[:n_actions]
    S, A = len(cells), n_actions
    P = np.zeros((S, A, S))
    for (r, c), s in index.items():
        for a in range(A):
            if (r, c) in absorbing:
                P[s, a, s] = 1.0
                continue
            for b, name in enumerate(names):
                p = (1 - slip) * (a == b) + slip / A
                dr, dc = MOVES[name]
                dest = (r + dr, c + dc)
                if dest not in index:  # off the grid or a wall: stay put
                    dest = (r, c)
                P[s, a, index[dest]] += p
    return P, cells


def reference_row(world: GridWorld, s: int, a: int) -> dict:
    """P(.|s, a) of one state of a (possibly large) world, from the definition."""
    r, c = world.cell(s)
    A = world.n_actions
    out: dict = {}
    if world.absorbing[s]:
        return {s: 1.0}
    for b, name in enumerate(world.action_names):
        p = (1 - world.slip) * (a == b) + world.slip / A
        dr, dc = MOVES[name]
        rr, cc = r + dr, c + dc
        inside = 0 <= rr < world.n_rows and 0 <= cc < world.n_cols
        dest = s if not inside or world.cell_state[rr, cc] < 0 else int(world.cell_state[rr, cc])
        out[dest] = out.get(dest, 0.0) + p
    return {k: v for k, v in out.items() if v > 0}


@st.composite
def grid_cases(draw):
    rows = draw(st.integers(1, 5))
    cols = draw(st.integers(1, 5))
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    wall_flags = draw(st.lists(st.booleans(), min_size=len(cells), max_size=len(cells)))
    walls = [cell for cell, w in zip(cells, wall_flags) if w]
    if len(walls) == len(cells):
        walls = walls[1:]
    open_cells = [cell for cell in cells if cell not in walls]
    absorb_flags = draw(st.lists(st.booleans(), min_size=len(open_cells), max_size=len(open_cells)))
    absorbing = [cell for cell, f in zip(open_cells, absorb_flags) if f and draw(st.booleans())]
    n_actions = draw(st.sampled_from([4, 5]))
    slip = draw(st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0)))
    return rows, cols, walls, absorbing, n_actions, slip


# ------------------------------------------------------------ gridworld
@settings(max_examples=80, deadline=None)
@given(grid_cases())
def test_builder_matches_reference_construction(case):
    rows, cols, walls, absorbing, n_actions, slip = case
    w = gridworld(rows, cols, walls=walls, absorbing=absorbing, n_actions=n_actions, slip=slip)
    P_ref, cells = reference_transitions(rows, cols, walls, absorbing, n_actions, slip)
    assert [tuple(x) for x in w.state_cell] == cells
    np.testing.assert_allclose(w.mdp.dense_transitions(), P_ref, atol=1e-12)
    # Canonical CSR: rows sum to 1, sorted unique columns, no stored zeros.
    P = w.mdp.P
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert (P.data > 0).all()
    for i in range(P.shape[0]):
        idx = P.indices[P.indptr[i] : P.indptr[i + 1]]
        assert np.all(np.diff(idx) > 0)
    # Geometry: cell_state and state_cell are inverse; walls have no state.
    assert (w.cell_state[tuple(w.state_cell.T)] == np.arange(w.n_states)).all()
    assert w.walls.sum() == len(set(walls))
    assert w.absorbing.sum() == len(set(absorbing))


def test_hand_computed_3x4_with_wall():
    # . . . G        G = absorbing (0, 3); # = wall (1, 1)
    # . # . .
    # . . . .
    w = gridworld(3, 4, walls=[(1, 1)], absorbing=[(0, 3)], slip=0.2)
    P = w.mdp.dense_transitions()
    up, right, down, left = range(4)
    s10 = w.state(1, 0)
    # From (1, 0) moving right into the wall: stay with 0.8 + 0.05 (executed
    # right) + 0.05 (executed left, off the grid); up and down get 0.05 each.
    assert P[s10, right, s10] == pytest.approx(0.8 + 0.05 + 0.05)
    assert P[s10, right, w.state(0, 0)] == pytest.approx(0.05)
    assert P[s10, right, w.state(2, 0)] == pytest.approx(0.05)
    assert P[s10, right].sum() == pytest.approx(1.0)
    # From (0, 0) moving up: the intended move bumps, as do executed up and left.
    s00 = w.state(0, 0)
    assert P[s00, up, s00] == pytest.approx(0.8 + 0.05 + 0.05)
    assert P[s00, up, w.state(0, 1)] == pytest.approx(0.05)
    assert P[s00, up, w.state(1, 0)] == pytest.approx(0.05)
    # (2, 1) moving up hits the wall from below.
    s21 = w.state(2, 1)
    assert P[s21, up, s21] == pytest.approx(0.8 + 0.05 + 0.05)  # up bumps, down bumps (edge)
    # Absorbing corner.
    g = w.state(0, 3)
    assert (P[g, :, g] == 1.0).all()
    assert w.n_states == 11 and w.cell_state[1, 1] == -1


@pytest.mark.parametrize("n_actions", [4, 5])
@pytest.mark.parametrize("slip", [0.0, 0.1, 0.3, 1.0])
def test_slip_mass_in_open_and_edge_cells(n_actions, slip):
    w = gridworld(5, 5, n_actions=n_actions, slip=slip)
    A = n_actions
    P = w.mdp.dense_transitions()
    s = w.state(2, 2)  # interior: every move succeeds
    for a, name in enumerate(w.action_names):
        dr, dc = MOVES[name]
        assert P[s, a, w.state(2 + dr, 2 + dc)] == pytest.approx(1 - slip + slip / A)
        for b, other in enumerate(w.action_names):
            if b != a:
                odr, odc = MOVES[other]
                assert P[s, a, w.state(2 + odr, 2 + odc)] == pytest.approx(slip / A)
    # Corner (0, 0), action up: up and left both bump (plus stay if A = 5).
    c = w.state(0, 0)
    bumps = 2 + (A == 5)
    assert P[c, 0, c] == pytest.approx(1 - slip + bumps * slip / A)
    # Corner (0, 0), action right: only the slips that bump stay.
    assert P[c, 1, c] == pytest.approx(bumps * slip / A)
    assert P[c, 1, w.state(0, 1)] == pytest.approx(1 - slip + slip / A)


@settings(max_examples=25, deadline=None)
@given(grid_cases())
def test_walls_never_entered_and_moves_are_local(case):
    rows, cols, walls, absorbing, n_actions, slip = case
    w = gridworld(rows, cols, walls=walls, absorbing=absorbing, n_actions=n_actions, slip=slip)
    coo = w.mdp.P.tocoo()
    src = w.state_cell[coo.row // n_actions]
    dst = w.state_cell[coo.col]
    assert not w.walls[dst[:, 0], dst[:, 1]].any()
    assert (np.abs(src - dst).sum(axis=1) <= 1).all()


def test_large_world_rows_match_definition():
    # A big world with random walls: check sampled rows against the definition.
    gen = np.random.default_rng(5)
    rows, cols = 120, 170
    walls = gen.random((rows, cols)) < 0.2
    absorbing = (gen.random((rows, cols)) < 0.01) & ~walls
    feats = np.ones((rows, cols, 1))
    w = gridworld(rows, cols, features=feats, n_actions=5, slip=0.35, walls=walls, absorbing=absorbing)
    P = w.mdp.P
    for s in gen.integers(w.n_states, size=300):
        for a in range(5):
            row = P.getrow(s * 5 + a)
            got = dict(zip(row.indices.tolist(), row.data.tolist()))
            want = reference_row(w, int(s), a)
            assert got.keys() == want.keys()
            for k in want:
                assert got[k] == pytest.approx(want[k], abs=1e-12)
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)


def test_features_initial_labels_and_grid_helpers():
    rows, cols = 3, 4
    walls = [(0, 1), (2, 2)]
    f = np.arange(rows * cols * 2, dtype=float).reshape(rows, cols, 2)
    p0 = np.zeros((rows, cols))
    p0[1, 1], p0[2, 3] = 0.25, 0.75
    labels = np.array([["a"] * cols] * rows)
    w = gridworld(rows, cols, features=f, walls=walls, initial=p0, cell_labels=labels, theta=[1.0, -1.0],
                  feature_names=["x", "y"])
    for s in range(w.n_states):
        r, c = w.cell(s)
        np.testing.assert_array_equal(w.mdp.features[s], f[r, c])
        assert w.mdp.initial[s] == p0[r, c]
        assert w.state(r, c) == s
    assert w.mdp.initial.sum() == pytest.approx(1.0)
    assert w.feature_names == ("x", "y")
    assert w.cell_labels[0, 1] == "wall" and w.cell_labels[0, 0] == "a"
    np.testing.assert_allclose(w.reward(), w.mdp.features @ np.array([1.0, -1.0]))
    v = np.arange(w.n_states, dtype=float)
    g = w.to_grid(v)
    assert np.isnan(g[0, 1]) and np.isnan(g[2, 2])
    np.testing.assert_array_equal(w.from_grid(g), v)
    assert g[2, 3] == w.state(2, 3)
    assert w.to_grid(np.ones((w.n_states, 3))).shape == (rows, cols, 3)
    # Default: one-hot features, uniform p0 over non-wall cells.
    d = gridworld(rows, cols, walls=walls)
    np.testing.assert_array_equal(d.mdp.features, np.eye(d.n_states))
    np.testing.assert_allclose(d.mdp.initial, 1.0 / d.n_states)
    # Per-state (S, k) features are taken as given.
    per_state = np.arange(d.n_states, dtype=float)[:, None]
    np.testing.assert_array_equal(gridworld(rows, cols, features=per_state, walls=walls).mdp.features, per_state)


def test_world_arrays_are_read_only():
    w = gridworld(2, 3, walls=[(0, 0)], theta=np.zeros(5))
    for arr in (w.cell_state, w.state_cell, w.absorbing, w.action_deltas, w.theta):
        with pytest.raises(ValueError):
            arr[...] = 0
    with pytest.raises(AttributeError):
        w.shape = (1, 1)
    np.testing.assert_array_equal(w.action_deltas, [[-1, 0], [0, 1], [1, 0], [0, -1]])
    assert w.action_names == ("up", "right", "down", "left")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(rows=0, cols=3), "rows"),
        (dict(rows=2, cols=2.5), "cols"),
        (dict(rows=3, cols=3, walls=[(3, 0)]), r"walls cell \(3, 0\)"),
        (dict(rows=3, cols=3, walls=[(0, -1)]), "walls"),
        (dict(rows=3, cols=3, walls=[(0.5, 1)]), "walls"),
        (dict(rows=3, cols=3, absorbing=[(0, 5)]), "absorbing"),
        (dict(rows=3, cols=3, walls=[(1, 1)], absorbing=[(1, 1)]), r"absorbing cell \(1, 1\) is a wall"),
        (dict(rows=1, cols=2, walls=[(0, 0), (0, 1)]), "no states"),
        (dict(rows=3, cols=3, slip=1.5), "slip"),
        (dict(rows=3, cols=3, slip=-0.1), "slip"),
        (dict(rows=3, cols=3, slip=float("nan")), "slip"),
        (dict(rows=3, cols=3, n_actions=3), "n_actions"),
        (dict(rows=3, cols=3, gamma=1.0), "gamma"),
        (dict(rows=2, cols=2, features=np.ones((2, 3, 1))), "features"),
        (dict(rows=2, cols=2, features=np.full((2, 2, 1), np.nan)), "features"),
        (dict(rows=2, cols=2, initial=np.ones(3) / 3), "initial"),
        (dict(rows=2, cols=2, initial=[0.5, 0.5, 0.5, -0.5]), "initial"),
        (dict(rows=2, cols=2, initial=np.full(4, 0.3)), "initial must sum to 1"),
        (dict(rows=2, cols=2, walls=[(0, 0)], initial=np.full((2, 2), 0.25)), r"wall cell \(0, 0\)"),
        (dict(rows=2, cols=2, theta=np.ones(3)), "theta"),
        (dict(rows=2, cols=2, feature_names=["a"]), "feature_names"),
        (dict(rows=2, cols=2, cell_labels=[["a", "b"]]), "cell_labels"),
        (dict(rows=2, cols=2, walls=np.zeros((3, 3), bool)), "walls"),
        (dict(rows=2, cols=2, start=(5, 5)), "start"),
        (dict(rows=2, cols=2, walls=[(1, 1)], goal=(1, 1)), "goal"),
    ],
)
def test_gridworld_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gridworld(**kwargs)


def test_one_hot_default_refuses_huge_grids():
    with pytest.raises(ValueError, match="one-hot"):
        gridworld(65, 64)
    assert gridworld(64, 64).mdp.n_features == 4096


# ------------------------------------------------------------ abbeel_ng
@pytest.mark.parametrize("size, macro", [(16, 4), (32, 8), (24, 6), (8, 8)])
def test_abbeel_ng_size_features_and_dynamics(size, macro):
    w = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(0))
    m = size // macro
    assert w.n_states == size * size and w.mdp.n_features == m * m
    assert w.n_actions == 4 and w.mdp.gamma == 0.99 and w.slip == 0.3
    phi = w.mdp.features
    assert set(np.unique(phi)) <= {0.0, 1.0}
    assert (phi.sum(axis=1) == 1).all()
    # The indicator is the macrocell: rebuilt block by block.
    expected = np.empty((size, size), dtype=int)
    for i in range(m):
        for j in range(m):
            expected[i * macro : (i + 1) * macro, j * macro : (j + 1) * macro] = i * m + j
    np.testing.assert_array_equal(w.to_grid(phi.argmax(axis=1)), expected)
    np.testing.assert_allclose(w.mdp.initial, 1.0 / size**2)
    theta = w.theta
    assert (theta >= 0).all() and theta.sum() == pytest.approx(1.0) and (theta > 0).any()
    np.testing.assert_allclose(w.reward(), theta[expected.ravel()])
    # Slip 0.3 with 4 actions: intended move w.p. 0.775 in an open cell.
    P = w.mdp.P
    s = w.state(size // 2, size // 2)
    for a, (dr, dc) in enumerate(w.action_deltas):
        dest = w.state(size // 2 + dr, size // 2 + dc)
        assert P[s * 4 + a, dest] == pytest.approx(0.7 + 0.3 / 4)
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)


def test_abbeel_ng_is_reproducible_and_seed_dependent():
    a = abbeel_ng(size=32, macro=4, rng=np.random.default_rng(7))
    b = abbeel_ng(size=32, macro=4, rng=np.random.default_rng(7))
    c = abbeel_ng(size=32, macro=4, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.mdp.features, b.mdp.features)
    assert (a.mdp.P != b.mdp.P).nnz == 0
    assert not np.array_equal(a.theta, c.theta)
    # The world draws its theta with abbeel_ng_theta and nothing else.
    np.testing.assert_array_equal(a.theta, abbeel_ng_theta(64, np.random.default_rng(7)))


def test_abbeel_ng_theta_density_across_seeds():
    # k = 64 weights per world, each non-zero w.p. 0.1 (conditioning on at
    # least one non-zero shifts the mean by a factor 1/(1 - 0.9^64) = 1.0012).
    # Over n worlds the count is ~ Binomial(64 n, 0.1): allow 5 standard deviations.
    n, k = 150, 64
    counts = np.array([(abbeel_ng(size=32, macro=4, rng=np.random.default_rng(seed)).theta > 0).sum() for seed in range(n)])
    assert (counts >= 1).all()
    mean = 0.1 * k * n / (1 - 0.9**k)
    sd = np.sqrt(k * n * 0.1 * 0.9)
    assert abs(counts.sum() - mean) < 5 * sd
    # Each macrocell is equally likely to carry weight: chi-square over positions.
    gen = np.random.default_rng(11)
    draws = np.array([abbeel_ng_theta(k, gen) > 0 for _ in range(4000)])
    per_feature = draws.sum(axis=0)
    chi2 = ((per_feature - per_feature.mean()) ** 2 / per_feature.mean()).sum()
    assert stats.chi2.sf(chi2, df=k - 1) > 1e-4


def test_abbeel_ng_theta_nonzero_weights_are_uniform():
    # With density 1 and many features, w / max(w) = u / max(u) and max(u) ~ 1:
    # the ratios are (nearly) U(0, 1) draws.
    w = abbeel_ng_theta(5000, np.random.default_rng(3), density=1.0)
    x = w / w.max()
    assert stats.kstest(x, "uniform").pvalue > 1e-3
    # k = 1 always gives the single weight 1 (rejection until it is non-zero).
    for seed in range(20):
        assert abbeel_ng_theta(1, np.random.default_rng(seed))[0] == 1.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(size=20, macro=16, rng=np.random.default_rng(0)), "multiple of macro"),
        (dict(size=16, macro=0, rng=np.random.default_rng(0)), "macro"),
        (dict(size=16, macro=4), "rng"),
        (dict(size=16, macro=4, rng=0), "rng"),
        (dict(size=16, macro=4, rng=np.random.RandomState(0)), "rng"),
        (dict(size=16, macro=4, rng=np.random.default_rng(0), density=0.0), "density"),
        (dict(size=16, macro=4, rng=np.random.default_rng(0), gamma=1.2), "gamma"),
    ],
)
def test_abbeel_ng_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        abbeel_ng(**kwargs)


# ------------------------------------------------------------ ng_russell
def test_ng_russell_reward_and_dynamics():
    w = ng_russell()
    assert w.shape == (5, 5) and w.n_states == 25 and w.n_actions == 4
    r = w.to_grid(w.reward())
    assert r[0, 4] == 1.0 and r.sum() == 1.0
    assert w.goal == w.state(0, 4)
    np.testing.assert_array_equal(w.mdp.features, np.eye(25))
    P = w.mdp.dense_transitions()
    s = w.state(2, 2)
    assert P[s, 1, w.state(2, 3)] == pytest.approx(0.775)
    assert P[s, 1, w.state(1, 2)] == pytest.approx(0.075)
    assert not w.absorbing.any()
    # The optimal policy heads for the upper-right corner from its neighbours,
    # and the value is largest there.
    res = irl_lab.policy_iteration(w.mdp, theta=w.theta)
    assert res.values.argmax() == w.goal
    assert w.action_names[res.policy[w.state(1, 4)]] == "up"
    assert w.action_names[res.policy[w.state(0, 3)]] == "right"


# ------------------------------------------------------------ parking_lot
def test_parking_lot_features_follow_the_map():
    w = parking_lot()
    rows, cols = len(PARKING_LOT_MAP), len(PARKING_LOT_MAP[0])
    assert w.shape == (rows, cols) and w.n_states == rows * cols
    code = {"k": "sidewalk", "c": "parked_car", "s": "parking_space", "G": "goal", "r": "road", "g": "grass"}
    phi = w.mdp.features
    names = list(PARKING_LOT_FEATURES)
    for r in range(rows):
        for c in range(cols):
            s = w.state(r, c)
            label = code[PARKING_LOT_MAP[r][c]]
            assert w.cell_labels[r, c] == label
            surface = phi[s, :-1]
            assert surface.sum() == 1 and surface[names.index(label)] == 1
            neighbours = [(r + dr, c + dc) for dr, dc in MOVES.values() if (dr, dc) != (0, 0)]
            near = label != "parked_car" and any(
                0 <= rr < rows and 0 <= cc < cols and PARKING_LOT_MAP[rr][cc] == "c" for rr, cc in neighbours
            )
            assert phi[s, -1] == near


def test_parking_lot_theta_is_sensible_and_goal_absorbing():
    w = parking_lot()
    th = dict(zip(w.feature_names, w.theta))
    assert th["road"] >= th["parking_space"] > th["grass"] > th["sidewalk"] > th["parked_car"]
    assert th["goal"] > 0 > th["grass"]
    assert w.absorbing.sum() == 1 and w.absorbing[w.goal]
    assert w.cell_labels[w.cell(w.goal)] == "goal"
    assert w.mdp.initial[w.start] == 1.0 and w.cell_labels[w.cell(w.start)] == "road"


def _greedy_route(world: GridWorld, policy, max_steps=100):
    """Cells visited following the policy's intended moves from world.start."""
    s, route = world.start, [world.start]
    for _ in range(max_steps):
        if world.absorbing[s]:
            break
        r, c = world.cell(s)
        dr, dc = world.action_deltas[policy[s]]
        rr, cc = r + dr, c + dc
        if 0 <= rr < world.n_rows and 0 <= cc < world.n_cols and world.cell_state[rr, cc] >= 0:
            s = int(world.cell_state[rr, cc])
        route.append(s)
    return route


@pytest.mark.parametrize("slip, gamma", [(0.0, 0.9), (0.1, 0.95), (0.0, 0.99), (0.1, 0.99)])
def test_parking_lot_expert_keeps_to_the_road(slip, gamma):
    w = parking_lot(slip=slip, gamma=gamma)
    pi = irl_lab.optimal_policy(w.mdp, theta=w.theta)
    route = _greedy_route(w, pi)
    assert route[-1] == w.goal
    assert {str(w.cell_labels[w.cell(s)]) for s in route} == {"road", "goal"}
    # Cutting across the grass would be shorter: the reward, not geometry, keeps it on the road.
    grass_ok = w.theta.copy()
    grass_ok[list(w.feature_names).index("grass")] = 0.0
    grass_ok[list(w.feature_names).index("parking_space")] = 0.0
    w2 = parking_lot(slip=slip, gamma=gamma, theta=grass_ok)
    shortcut = _greedy_route(w2, irl_lab.optimal_policy(w2.mdp, theta=w2.theta))
    assert shortcut[-1] == w.goal and len(shortcut) < len(route)


# ------------------------------------------------------------ terrain
def test_terrain_features_and_goal():
    w = terrain(24, 30, rng=np.random.default_rng(0))
    phi = w.mdp.features
    k = len(TERRAIN_TYPES)
    assert w.feature_names == TERRAIN_FEATURES and phi.shape == (24 * 30, k + 1)
    g = w.goal
    assert w.goal == w.state(0, 29) and w.start == w.state(23, 0)
    assert (phi[g] == 0).all() and w.reward()[g] == 0.0
    others = np.delete(np.arange(w.n_states), g)
    assert (phi[others, :k].sum(axis=1) == 1).all() and (phi[others, k] == 1).all()
    # Labels name the indicator that is set.
    labels = w.from_grid(w.cell_labels)
    assert labels[g] == "goal"
    np.testing.assert_array_equal(np.array(TERRAIN_TYPES)[phi[others, :k].argmax(axis=1)], labels[others])
    # Costs: road cheapest, water dearest; every step off the goal costs > 0.
    cost = -w.reward()
    by_type = {t: np.unique(cost[labels == t]) for t in TERRAIN_TYPES}
    assert all(v.size == 1 for v in by_type.values() if v.size)
    assert 0 < by_type["road"][0] < by_type["grass"][0] < by_type["forest"][0] < by_type["water"][0]
    # Dynamics: deterministic, absorbing goal, p0 on start.
    assert w.slip == 0.0 and w.n_actions == 4 and w.mdp.gamma == 0.99
    assert w.absorbing.sum() == 1 and w.absorbing[g]
    assert w.mdp.initial[w.start] == 1.0
    assert set(np.unique(w.mdp.P.data)) == {1.0}


def test_terrain_optimal_route_reaches_goal_and_cost_stops():
    w = terrain(20, 20, rng=np.random.default_rng(4))
    res = irl_lab.policy_iteration(w.mdp, theta=w.theta)
    assert res.values[w.goal] == pytest.approx(0.0, abs=1e-9)
    route = _greedy_route(w, res.policy, max_steps=400)
    assert route[-1] == w.goal
    # V(start) is minus the discounted cost of the route (the goal costs nothing).
    r = w.reward()
    disc = w.mdp.gamma ** np.arange(len(route))
    assert res.values[w.start] == pytest.approx(float(disc @ r[route]), rel=1e-9)


def test_terrain_randomness_and_structure():
    a = terrain(40, 50, rng=np.random.default_rng(1))
    b = terrain(40, 50, rng=np.random.default_rng(1))
    c = terrain(40, 50, rng=np.random.default_rng(2))
    np.testing.assert_array_equal(a.cell_labels, b.cell_labels)
    np.testing.assert_array_equal(a.mdp.features, b.mdp.features)
    assert (a.cell_labels != c.cell_labels).mean() > 0.2
    assert a.feature_names == c.feature_names
    # Spatial structure: horizontal neighbours agree far more often than
    # independent cells with the same label frequencies would.
    for w in (a, c):
        lab = w.cell_labels
        same = (lab[:, 1:] == lab[:, :-1]).mean()
        _, counts = np.unique(lab, return_counts=True)
        chance = ((counts / lab.size) ** 2).sum()
        assert same > chance + 0.25
    # Fractions: water and forest shares of the off-road cells as requested (up to ties).
    w = terrain(60, 60, rng=np.random.default_rng(9), water=0.2, forest=0.3)
    lab = w.cell_labels
    off = (lab != "road") & (lab != "goal")
    assert abs((lab == "water").sum() / off.sum() - 0.2) < 0.01
    assert abs((lab == "forest").sum() / off.sum() - 0.3) < 0.01


def test_terrain_roads_are_connected_crossings():
    for seed in range(5):
        w = terrain(30, 40, rng=np.random.default_rng(seed), n_roads=1, water=0.0, forest=0.0)
        # One west-east road: a single 4-connected component touching both
        # sides (counting the goal cell, which a road may pass through).
        road_or_goal = (w.cell_labels == "road") | (w.cell_labels == "goal")
        labelled, _ = ndi.label(road_or_goal)
        road_components = np.unique(labelled[w.cell_labels == "road"])
        assert road_components.size == 1
        component = labelled == road_components[0]
        assert component[:, 0].any() and component[:, -1].any()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(), "rng"),
        (dict(rng=1), "rng"),
        (dict(rng=np.random.default_rng(0), start=(0, 0), goal=(0, 0)), "differ"),
        (dict(rng=np.random.default_rng(0), goal=(10, 0)), "goal"),
        (dict(rng=np.random.default_rng(0), water=0.8, forest=0.5), "water"),
        (dict(rng=np.random.default_rng(0), smoothness=0.0), "smoothness"),
        (dict(rng=np.random.default_rng(0), n_roads=-1), "n_roads"),
        (dict(rng=np.random.default_rng(0), theta=[1.0, 2.0]), "theta"),
    ],
)
def test_terrain_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        terrain(6, 6, **kwargs)


def test_worlds_plan_with_the_core_library():
    # The worlds are ordinary MDPs to the rest of the library: mu from eta
    # gives the same policy value as p0 . V (eq. 9 / 38).
    for w in (parking_lot(), ng_russell(), terrain(8, 9, rng=np.random.default_rng(0)),
              abbeel_ng(size=16, macro=4, rng=np.random.default_rng(0))):
        res = irl_lab.policy_iteration(w.mdp, theta=w.theta)
        mu = irl_lab.feature_expectations(w.mdp, res.policy)
        assert w.theta @ mu == pytest.approx(w.mdp.initial @ res.values, rel=1e-9, abs=1e-9)
