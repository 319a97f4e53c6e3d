"""The large-MDP machinery of policy_iteration (issue 9), checked against the plain algorithm.

Coarse-to-fine starts, chain sweeps between exact steps and low-rank reuse of an LU change the cost
of policy iteration, never its answer: every test compares with textbook Howard PI
(``warm_start=None``) or with a dense computation, on grids small enough to run in milliseconds
(the recursion's size thresholds are lowered where needed).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import MDP, PolicyEvaluator, greedy_policy, policy_iteration, state_action_reward
from irl_lab import planning
from irl_lab.worlds import abbeel_ng, gridworld

from tests.reference import dense_policy_values


def _random_grid(rng: np.random.Generator, rows: int, cols: int, slip: float, gamma: float, walls: int):
    cells = [(int(r), int(c)) for r, c in zip(rng.integers(0, rows, walls), rng.integers(0, cols, walls))]
    cells = sorted(set(cells))[: max(0, rows * cols - 2)]
    k = 3
    phi = rng.random((rows, cols, k))
    world = gridworld(rows, cols, features=phi, slip=slip, walls=cells, gamma=gamma)
    theta = rng.normal(size=k)
    return world, theta


def test_gridworlds_carry_their_cells_as_coordinates():
    world = gridworld(3, 4, walls=[(1, 1)])
    np.testing.assert_array_equal(world.mdp.coordinates, world.state_cell)
    assert not world.mdp.coordinates.flags.writeable


def test_mdp_coordinates_are_validated():
    T = np.full((2, 1, 2), 0.5)
    phi = np.eye(2)
    with pytest.raises(ValueError, match=r"coordinates must have shape \(2, d\)"):
        MDP(T, phi, 0.9, [0.5, 0.5], coordinates=np.zeros((3, 2), dtype=int))
    with pytest.raises(ValueError, match="coordinates must be integers"):
        MDP(T, phi, 0.9, [0.5, 0.5], coordinates=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"negative entry at state 1: \[0, -1\]"):
        MDP(T, phi, 0.9, [0.5, 0.5], coordinates=np.array([[0, 0], [0, -1]]))
    assert MDP(T, phi, 0.9, [0.5, 0.5]).coordinates is None


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 9), cols=st.integers(1, 9),
       n_actions=st.sampled_from([4, 5]))
def test_lumping_averages_the_member_rows(seed, rows, cols, n_actions):
    """Dense reference: P_c(b'|b, a) = mean over s in b of sum over s' in b' of P(s'|s, a)."""
    rng = np.random.default_rng(seed)
    walls = [(int(r), int(c)) for r, c in zip(rng.integers(0, rows, 3), rng.integers(0, cols, 3))]
    walls = sorted(set(walls))[: rows * cols - 1]
    world = gridworld(rows, cols, features=rng.random((rows, cols, 2)), n_actions=n_actions, slip=0.3, walls=walls)
    mdp = world.mdp
    R = rng.normal(size=(mdp.n_states, n_actions))
    Pc, Rc, cc, label = planning._aggregate(mdp.P, R, mdp.coordinates)
    n = Rc.shape[0]
    # Each block is the set of states whose cells share (row // 2, col // 2), and cc names it.
    np.testing.assert_array_equal(cc[label], mdp.coordinates // 2)
    assert len({tuple(x) for x in cc}) == n
    T = mdp.dense_transitions()
    ref_P = np.zeros((n, n_actions, n))
    ref_R = np.zeros((n, n_actions))
    for b in range(n):
        members = np.flatnonzero(label == b)
        ref_R[b] = R[members].mean(axis=0)
        for b2 in range(n):
            ref_P[b, :, b2] = T[np.ix_(members, np.arange(n_actions), np.flatnonzero(label == b2))].sum(axis=2).mean(axis=0)
    np.testing.assert_allclose(Pc.toarray().reshape(n, n_actions, n), ref_P, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Rc, ref_R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(Pc.sum(axis=1)).ravel(), 1.0, rtol=0, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(6, 24), cols=st.integers(6, 24),
       slip=st.sampled_from([0.0, 0.1, 0.3]), gamma=st.sampled_from([0.5, 0.9, 0.99]))
def test_coarse_to_fine_start_never_changes_the_answer(seed, rows, cols, slip, gamma):
    """With the coarsest level lowered to 8 states, small grids go through two or more lumpings;
    the policy must be that of textbook Howard PI and the values that policy's values."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(planning, "_COARSEST", 8)
        _check_coarse_to_fine(seed, rows, cols, slip, gamma)


def _check_coarse_to_fine(seed, rows, cols, slip, gamma):
    rng = np.random.default_rng(seed)
    world, theta = _random_grid(rng, rows, cols, slip, gamma, walls=rng.integers(0, 6))
    mdp = world.mdp
    V_c2f = planning._coarse_to_fine_values(mdp.P, mdp.gamma, state_action_reward(mdp, theta=theta), mdp.coordinates)
    assert V_c2f is not None and V_c2f.shape == (mdp.n_states,) and np.all(np.isfinite(V_c2f))
    exact = policy_iteration(mdp, theta=theta, warm_start=None)
    fast = policy_iteration(mdp, theta=theta, warm_start=200)
    plain = policy_iteration(mdp, theta=theta, warm_start=200, coarse_to_fine=False)
    R = state_action_reward(mdp, theta=theta)
    eps = 1e-11 * float(np.abs(R).max()) / (1 - gamma)
    for res in (fast, plain):
        np.testing.assert_array_equal(res.policy, exact.policy)
        np.testing.assert_allclose(res.values, exact.values, rtol=0, atol=eps)
        V_pol = dense_policy_values(mdp.dense_transitions(), R, res.policy, gamma)
        np.testing.assert_allclose(res.values, V_pol, rtol=0, atol=eps)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(2, 10), cols=st.integers(2, 10),
       gamma=st.sampled_from([0.9, 0.99]), sweeps=st.sampled_from([1, 5]))
def test_chain_sweeps_never_lower_the_values(seed, rows, cols, gamma, sweeps):
    """From exact values, modified policy iteration only raises values (Puterman Thm 6.5.5), so the
    proposal of _propagate_switches is at least as good as the policy it starts from, state by state."""
    rng = np.random.default_rng(seed)
    world, theta = _random_grid(rng, rows, cols, 0.3, gamma, walls=2)
    mdp = world.mdp
    R = state_action_reward(mdp, theta=theta)
    T = mdp.dense_transitions()
    pi = rng.integers(0, mdp.n_actions, mdp.n_states)
    V = dense_policy_values(T, R, pi, gamma)
    threshold = 1e-8 * float(np.abs(R).max()) / (1 - gamma)
    proposal = planning._propagate_switches(mdp.P, gamma, R, pi, V, threshold, sweeps=sweeps)
    V_new = dense_policy_values(T, R, proposal, gamma)
    assert np.all(V_new >= V - 1e-10 * float(np.abs(R).max()) / (1 - gamma))


def test_low_rank_steps_give_the_lu_answer():
    """A 40 x 40 grid (1,600 states, where LU updates are on): start exact policy iteration from the
    optimal policy with 12 states perturbed, so the first LU is followed by steps within 24 states of
    it. The Woodbury-evaluated steps must land on the same policy and values as textbook Howard PI."""
    rng = np.random.default_rng(3)
    world, theta = _random_grid(rng, 40, 40, 0.3, 0.99, walls=30)
    mdp = world.mdp
    exact = policy_iteration(mdp, theta=theta, warm_start=None)
    start = exact.policy.copy()
    flip = rng.choice(mdp.n_states, 12, replace=False)
    start[flip] = (start[flip] + 1) % mdp.n_actions
    res = policy_iteration(mdp, theta=theta, initial_policy=start, warm_start=None)
    assert res.n_base_solves > 0, "the low-rank path was not taken"
    assert res.n_factorizations < res.n_iter + 1
    np.testing.assert_array_equal(res.policy, exact.policy)
    R = state_action_reward(mdp, theta=theta)
    eps = 1e-11 * float(np.abs(R).max()) / (1 - mdp.gamma)
    np.testing.assert_allclose(res.values, exact.values, rtol=0, atol=eps)
    # The evaluator returned is that of the returned policy, also for the occupancy solve.
    d_ref = PolicyEvaluator(mdp, res.policy).state_occupancy()
    np.testing.assert_allclose(res.evaluator.state_occupancy(), d_ref, rtol=0, atol=1e-10)
    assert res.evaluator.occupancy_error_bound <= 1e-9


def test_large_world_is_certified():
    """A 160 x 160 Abbeel-Ng world (25,600 states) takes the whole fast path (two lumpings, warm-up,
    exact steps); its certificate must hold when recomputed independently from one backup, its values
    must be those of textbook Howard PI to the certified bound, and theta . mu = p0 . V."""
    from irl_lab import feature_expectations

    world = abbeel_ng(size=160, macro=20, rng=np.random.default_rng(5))
    mdp, theta = world.mdp, world.theta
    res = policy_iteration(mdp, theta=theta)
    R = state_action_reward(mdp, theta=theta)
    Q = R + mdp.gamma * (mdp.P @ res.values).reshape(mdp.n_states, mdp.n_actions)
    residual = float(np.max(Q.max(axis=1) - res.values))
    assert residual <= 1e-8 * float(np.abs(Q).max()) + 1e-12
    assert abs(residual - res.bellman_residual) <= 1e-12 * float(np.abs(Q).max())
    # Every action is within the improvement threshold of the best under the policy's own values.
    chosen = Q[np.arange(mdp.n_states), res.policy]
    assert np.all(chosen >= Q.max(axis=1) - 1e-8 * float(np.abs(Q).max()))
    # Independently: textbook Howard PI (no lumping, warm-up or chain sweeps) reaches the same values.
    howard = policy_iteration(mdp, theta=theta, warm_start=None)
    bound = 1e-8 * float(np.abs(Q).max()) / (1 - mdp.gamma)
    np.testing.assert_allclose(res.values, howard.values, rtol=0, atol=bound)
    assert res.value_error_bound <= bound
    mu = feature_expectations(mdp, res.policy, evaluator=res.evaluator)
    assert abs(float(theta @ mu) - float(mdp.initial @ res.values)) <= 1e-9 * float(np.abs(res.values).max())


def test_canonical_ties_choice_keeps_the_certificate():
    """canonical_ties=True returns the lowest-index tie-break of the final Q; False returns the last
    exactly evaluated policy. On a deterministic grid (many exactly tied staircase routes), start
    from the optimal policy with ties broken to the *highest* index: no state improves, so False
    keeps that policy and True moves to the lowest index. Both are certified, and in both the
    values, Q and evaluator are those of the returned policy (checked with a fresh LU)."""
    phi = np.zeros((12, 12, 2))
    phi[..., 0] = 1.0  # a step cost everywhere ...
    phi[11, 11, 1] = 1.0  # ... and a prize in one corner: every monotone staircase route ties
    world = gridworld(12, 12, features=phi, slip=0.0, walls=[(3, 4), (7, 2)], gamma=0.95)
    theta = np.array([-1.0, 10.0])
    mdp = world.mdp
    R = state_action_reward(mdp, theta=theta)
    Q_star = policy_iteration(mdp, theta=theta, warm_start=None).q_values
    tied = Q_star >= Q_star.max(axis=1, keepdims=True) - 1e-9 * np.abs(Q_star).max()
    highest = (mdp.n_actions - 1 - np.argmax(tied[:, ::-1], axis=1)).astype(np.int64)
    lowest = greedy_policy(Q_star)
    assert np.count_nonzero(highest != lowest) > 10, "the world has no ties to break"
    for canonical, expected in ((True, lowest), (False, highest)):
        res = policy_iteration(mdp, theta=theta, canonical_ties=canonical, initial_policy=highest,
                               warm_start=None)
        np.testing.assert_array_equal(res.policy, expected)
        fresh = PolicyEvaluator(mdp, res.policy)
        eps = 1e-11 * float(np.abs(R).max()) / (1 - mdp.gamma)
        np.testing.assert_allclose(res.values, fresh.values(R), rtol=0, atol=eps)
        np.testing.assert_allclose(res.evaluator.state_occupancy(), fresh.state_occupancy(), rtol=0, atol=1e-10)
        assert res.bellman_residual <= 1e-9 * float(np.abs(res.q_values).max())
    with pytest.raises(ValueError, match="canonical_ties must be"):
        policy_iteration(mdp, theta=theta, canonical_ties="yes")


def _reference_dissection(present: np.ndarray, leaf: int) -> list:
    """Textbook recursive nested dissection of a 2-D boolean grid: the cells (row, col) in order."""
    out = []

    def rec(r0, r1, c0, c1):
        h, w = r1 - r0, c1 - c0
        if h * w <= leaf:
            out.extend((r, c) for r in range(r0, r1) for c in range(c0, c1) if present[r, c])
        elif h >= w:
            m = r0 + h // 2
            rec(r0, m, c0, c1)
            rec(m + 1, r1, c0, c1)
            out.extend((m, c) for c in range(c0, c1) if present[m, c])
        else:
            m = c0 + w // 2
            rec(r0, r1, c0, m)
            rec(r0, r1, m + 1, c1)
            out.extend((r, m) for r in range(r0, r1) if present[r, m])

    rec(0, present.shape[0], 0, present.shape[1])
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 40), cols=st.integers(1, 40),
       leaf=st.sampled_from([1, 4, 64]), block=st.sampled_from([4, 16, 256]))
def test_nested_dissection_matches_the_textbook_recursion(seed, rows, cols, leaf, block):
    """The library orders small boxes by per-shape templates; the order must be exactly that of
    the plain recursion (halve the longest side, both halves first, then the separating line),
    walls skipped, and a permutation of the states."""
    rng = np.random.default_rng(seed)
    present = rng.random((rows, cols)) > 0.15
    if not present.any():
        return
    cells = np.argwhere(present)  # row-major: state s is cells[s]
    perm = planning._nested_dissection(cells, leaf=leaf, block=block)
    np.testing.assert_array_equal(np.sort(perm), np.arange(cells.shape[0]))
    lo = cells.min(axis=0)
    hi = cells.max(axis=0) + 1
    expected = _reference_dissection(present[lo[0]:hi[0], lo[1]:hi[1]], leaf)
    assert [tuple(x) for x in (cells[perm] - lo)] == expected


def test_dissection_ordered_lu_gives_the_mmd_answer(monkeypatch):
    """Factorising in nested-dissection order (on for grids from 1,024 states) changes the cost
    only: on a 30 x 30 grid with walls, values and occupancy match the default ordering's."""
    rng = np.random.default_rng(7)
    world, theta = _random_grid(rng, 30, 30, 0.3, 0.99, walls=40)
    mdp = world.mdp
    R = state_action_reward(mdp, theta=theta)
    pi = rng.integers(0, mdp.n_actions, mdp.n_states)
    plain = PolicyEvaluator(mdp, pi)
    assert not isinstance(plain._lu, planning._PermutedLU)  # 900 states: MMD
    monkeypatch.setattr(planning, "_DISSECT_STATES", 0)
    nd = PolicyEvaluator(mdp, pi)
    assert isinstance(nd._lu, planning._PermutedLU)
    eps = 1e-11 * float(np.abs(R).max()) / (1 - mdp.gamma)
    np.testing.assert_allclose(nd.values(R), plain.values(R), rtol=0, atol=eps)
    np.testing.assert_allclose(nd.state_occupancy(), plain.state_occupancy(), rtol=0, atol=1e-12)
    # A low-rank update of a dissection-ordered LU (the transposed solve included).
    pi2 = pi.copy()
    pi2[:5] = (pi2[:5] + 1) % mdp.n_actions
    upd, ref = PolicyEvaluator(mdp, pi2, base=nd), PolicyEvaluator(mdp, pi2)
    assert upd.update_rank == 5
    np.testing.assert_allclose(upd.values(R), ref.values(R), rtol=0, atol=eps)
    np.testing.assert_allclose(upd.state_occupancy(), ref.state_occupancy(), rtol=0, atol=1e-12)


def test_prolongation_reproduces_affine_values_inside_and_constants_everywhere():
    """Cell-centred multilinear interpolation is exact for affine functions of the cell centre
    wherever all neighbouring blocks exist, and for constants everywhere (walls and edges only
    renormalise the weights)."""
    world, _ = _random_grid(np.random.default_rng(2), 20, 24, 0.3, 0.9, walls=12)
    coords = world.mdp.coordinates
    S, A = world.mdp.n_states, world.mdp.n_actions
    _, _, cc, label = planning._aggregate(world.mdp.P, np.zeros((S, A)), coords)
    a, c = np.array([0.7, -1.3]), 2.5
    centre = 2 * cc + 0.5  # block centres in fine cell units
    fine = planning._prolong(coords, label, cc, centre @ a + c)
    present = {tuple(x) for x in cc}
    own = cc[label]
    side = 2 * (coords % 2) - 1
    interior = np.array([all((tuple(o + np.array([i, j]) * sd) in present) for i in (0, 1) for j in (0, 1))
                         for o, sd in zip(own, side)])
    assert interior.sum() > S // 2
    np.testing.assert_allclose(fine[interior], (coords @ a + c)[interior], rtol=0, atol=1e-12)
    np.testing.assert_allclose(planning._prolong(coords, label, cc, np.full(cc.shape[0], 3.0)), 3.0, rtol=0, atol=1e-14)
