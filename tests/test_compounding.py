"""Tests of irl_lab.compounding: finite-horizon costs and the BC-against-DAgger experiment.

The exact T-step cost is checked against a hand-solved two-state chain, against
a dense loop over random small MDPs (hypothesis) and against Monte Carlo
rollouts; the recovery constant against a hand count on a three-row lane; the
experiment against the two bounds of Ross & Bagnell and Ross et al.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import MDP, sample_trajectories, worlds
from irl_lab.compounding import compounding_errors, erring_policy, finite_horizon_cost, recovery_cost
from tests.strategies import mdp_cases, random_stochastic_policy


def lane(cols: int = 41):
    """Road along the top of a 3-row field; the expert drives right and steers back up."""
    surface = np.full((3, cols), "field")
    surface[0, :] = "road"
    phi = np.stack([surface == "road", surface == "field"], axis=-1).astype(float)
    start = np.zeros((3, cols))
    start[0, 0] = 1.0
    world = worlds.gridworld(3, cols, features=phi, slip=0.0, initial=start, feature_names=("road", "field"),
                             cell_labels=surface, name="lane")
    expert = np.where(world.state_cell[:, 0] == 0, 1, 0)  # right on the road, up in the field
    return world, expert, world.mdp.features[:, 1]


def test_two_state_chain_by_hand():
    # State 0 costs 0, state 1 costs 1. Action 0 stays, action 1 moves to the other state.
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[1, 0, 1] = 1.0
    P[0, 1, 1] = P[1, 1, 0] = 1.0
    mdp = MDP(P, features=np.eye(2), gamma=0.9, initial=np.array([1.0, 0.0]))
    cost = np.array([0.0, 1.0])
    # Always switch: 0, 1, 0, 1, ... costs 0 + 1 + 0 + 1 + 0 over five steps.
    assert finite_horizon_cost(mdp, np.array([1, 1]), cost, 5) == pytest.approx(2.0)
    # Switch with probability 1/2 from state 0, stay in 1: step t costs 1 - 2**-t.
    pi = np.array([[0.5, 0.5], [1.0, 0.0]])
    assert finite_horizon_cost(mdp, pi, cost, 4) == pytest.approx(0 + 0.5 + 0.75 + 0.875)


@settings(max_examples=30, deadline=None)
@given(case=mdp_cases(max_states=8, max_actions=3), T=st.integers(1, 12), seed=st.integers(0, 2**31))
def test_finite_horizon_cost_matches_a_dense_loop(case, T, seed):
    mdp = case.mdp
    rng = np.random.default_rng(seed)
    pi = random_stochastic_policy(rng, mdp.n_states, mdp.n_actions)
    cost = rng.random(mdp.n_states)
    P = mdp.dense_transitions()  # (S, A, S)
    p, total = np.asarray(mdp.initial, float), 0.0
    for _ in range(T):
        total += p @ cost
        p = np.einsum("s,sa,sat->t", p, pi, P)
    assert finite_horizon_cost(mdp, pi, cost, T) == pytest.approx(total, rel=1e-10, abs=1e-12)


def test_finite_horizon_cost_matches_monte_carlo():
    world, expert, cost = lane()
    pi = erring_policy(expert, np.ones(world.n_states, bool), 0.2, 4)
    exact = finite_horizon_cost(world.mdp, pi, cost, 30)
    runs = sample_trajectories(world.mdp, pi, 4000, 30, np.random.default_rng(0))
    mc = cost[runs.states].sum(axis=1)
    assert abs(mc.mean() - exact) < 4 * mc.std(ddof=1) / np.sqrt(mc.size)


def test_recovery_cost_by_hand():
    world, expert, cost = lane()
    # One step left after the mistake: a wrong move costs at most one field step.
    assert recovery_cost(world.mdp, expert, cost, 2) == pytest.approx(1.0)
    # With time to pay for it, "down" from the first field row costs two field steps.
    assert recovery_cost(world.mdp, expert, cost, 10) == pytest.approx(2.0)


def test_erring_policy():
    actions = np.array([0, 1, 2])
    labelled = np.array([True, False, True])
    pi = erring_policy(actions, labelled, 0.3, 4)
    assert np.allclose(pi.sum(axis=1), 1.0)
    assert pi[0, 0] == pytest.approx(0.7) and np.allclose(pi[0, 1:], 0.1)
    assert np.array_equal(pi[1], [0, 1, 0, 0])  # unlabelled: the extrapolated action, no error
    with pytest.raises(ValueError, match="epsilon"):
        erring_policy(actions, labelled, 1.0, 4)
    for bad in (None, float("nan"), -0.1, [0.1]):  # each a ValueError naming epsilon, never a TypeError
        with pytest.raises(ValueError, match="epsilon"):
            erring_policy(actions, labelled, bad, 4)
    with pytest.raises(ValueError, match="n_actions"):
        erring_policy(np.zeros(3, int), labelled, 0.1, 1)


def test_bad_input_is_named():
    world, expert, cost = lane()
    with pytest.raises(ValueError, match="cost"):
        finite_horizon_cost(world.mdp, expert, 2 * cost, 5)
    for bad in (0, None, "5", 2.5, True):  # each a ValueError naming horizon, never a TypeError
        with pytest.raises(ValueError, match="horizon"):
            finite_horizon_cost(world.mdp, expert, cost, bad)
    with pytest.raises(ValueError, match="horizons"):
        compounding_errors(world.mdp, expert, cost, [5, 0], epsilon=0.1, n_seeds=2,
                           rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_seeds"):
        compounding_errors(world.mdp, expert, cost, [5], epsilon=0.1, n_seeds=1,
                           rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="expert"):
        compounding_errors(world.mdp, expert.astype(float), cost, [5], epsilon=0.1, n_seeds=2,
                           rng=np.random.default_rng(0))


def test_bc_compounds_and_dagger_does_not():
    """Quadratic against linear growth, each under its bound."""
    world, expert, cost = lane()
    eps, Ts = 0.02, np.array([5, 10, 20, 40])
    res = compounding_errors(world.mdp, expert, cost, Ts, epsilon=eps, n_seeds=4,
                             rng=np.random.default_rng(1), n_rounds=5, n_rollouts=10)
    bc, dg = res.bc.mean(axis=1), res.dagger.mean(axis=1)
    assert np.all(res.expert == 0)  # the expert never leaves the road
    assert res.u == pytest.approx(2.0)
    assert np.all(bc <= Ts**2 * eps + 1e-12)  # Ross & Bagnell's bound
    assert np.all(dg <= res.u * Ts * eps + 0.1)  # DAgger's, with a small slack for finite data
    # Doubling T multiplies BC's loss by about 4 (quadratic) while eps * T is small ...
    assert np.all(bc[1:] / bc[:-1] > 3.3)
    # ... and DAgger's by about 2 once its data cover the recoveries.
    assert dg[-1] / dg[-2] < 2.5
    assert bc[-1] > 5 * dg[-1]
