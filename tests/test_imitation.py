"""Tests of irl_lab.imitation: behaviour cloning (passive IL) and DAgger (interactive IL).

Behaviour cloning is checked against counts made by a plain Python loop over
the demonstrations; DAgger's bookkeeping against independent re-sampling and
dense policy evaluation; and DAgger's advantage over behaviour cloning on a
world built for compounding error, statistically over seeds.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from irl_lab import (
    MDP,
    Trajectories,
    behavior_cloning,
    dagger,
    dagger_step,
    optimal_policy,
    sample_trajectories,
    value_gap,
)
from tests.reference import dense_policy_values
from tests.strategies import deterministic_policies, mdp_cases, random_stochastic_policy


def loop_counts(S, A, pairs):
    counts = np.zeros((S, A), dtype=int)
    for states, actions in pairs:
        for s, a in zip(states, actions):
            counts[int(s), int(a)] += 1
    return counts


# ----------------------------------------------------------- behaviour cloning
@settings(max_examples=40, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=10, max_actions=4),
       n=st.integers(1, 5), horizon=st.integers(1, 12), seed=st.integers(0, 2**32 - 1))
def test_bc_matches_deterministic_expert_on_visited_states(data, case, n, horizon, seed):
    S, A = case.n_states, case.n_actions
    expert = data.draw(deterministic_policies(S, A))
    demos = sample_trajectories(case.mdp, expert, n, horizon, np.random.default_rng(seed))
    res = behavior_cloning(case.mdp, demos)
    counts = loop_counts(S, A, demos)
    np.testing.assert_array_equal(res.counts, counts)
    visited = counts.sum(axis=1) > 0
    np.testing.assert_array_equal(res.visited, visited)
    assert res.n_samples == n * horizon
    # The defining property: the clone acts as the expert wherever the expert was seen.
    np.testing.assert_array_equal(res.actions[visited], expert[visited])
    np.testing.assert_array_equal(res.policy[visited], np.eye(A)[expert[visited]])
    # Documented fallback: uniform over actions on unseen states.
    np.testing.assert_allclose(res.policy[~visited], 1.0 / A)
    assert np.all(res.actions[~visited] == 0)
    # The "default" fallback plays default_action there instead, and changes nothing else.
    d = behavior_cloning(case.mdp, demos, fallback="default", default_action=A - 1)
    np.testing.assert_array_equal(d.actions[~visited], A - 1)
    np.testing.assert_array_equal(d.actions[visited], expert[visited])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(2, 8), A=st.integers(1, 4), n=st.integers(1, 4))
def test_bc_majority_vote_and_frequencies_for_a_noisy_demonstrator(seed, S, A, n):
    rng = np.random.default_rng(seed)
    case_T = rng.dirichlet(np.ones(S), size=(S, A))
    mdp = MDP(case_T, np.eye(S), 0.9, np.full(S, 1.0 / S))
    noisy = random_stochastic_policy(rng, S, A)
    demos = sample_trajectories(mdp, noisy, n, 10, rng)
    counts = loop_counts(S, A, demos)
    res = behavior_cloning(mdp, demos)
    for s in range(S):
        if counts[s].sum() == 0:
            continue
        top = max(counts[s])
        lowest_best = min(a for a in range(A) if counts[s, a] == top)  # ties: lowest action
        assert res.actions[s] == lowest_best
        assert res.policy[s, lowest_best] == 1.0
    freq = behavior_cloning(mdp, demos, vote="frequency")
    seen = counts.sum(axis=1) > 0
    np.testing.assert_allclose(freq.policy[seen], counts[seen] / counts[seen].sum(axis=1, keepdims=True))
    np.testing.assert_allclose(freq.policy.sum(axis=1), 1.0)


def test_bc_accepts_pairs_of_varying_length():
    mdp = MDP(np.full((4, 2, 4), 0.25), np.eye(4), 0.9, np.full(4, 0.25))
    pairs = [(np.array([0, 1, 1]), np.array([1, 0, 0])), ([2], [1]), (np.array([1]), np.array([1]))]
    res = behavior_cloning(mdp, pairs)
    np.testing.assert_array_equal(res.counts, [[0, 1], [2, 1], [0, 1], [0, 0]])
    np.testing.assert_array_equal(res.actions[:3], [1, 0, 1])
    np.testing.assert_array_equal(res.visited, [True, True, True, False])
    assert res.coverage == 0.75
    # A Trajectories batch and the equivalent list of pairs give the same clone.
    tr = Trajectories(np.array([[0, 1], [2, 2]]), np.array([[1, 0], [1, 1]]))
    a = behavior_cloning(mdp, tr)
    b = behavior_cloning(mdp, [(np.array([0, 1]), np.array([1, 0])), (np.array([2, 2]), np.array([1, 1]))])
    np.testing.assert_array_equal(a.counts, b.counts)


def test_bc_nearest_fallback():
    # A 1-D chain; coordinates are the state indices.
    S = 7
    mdp = MDP(np.full((S, 3, S), 1.0 / S), np.arange(S, dtype=float)[:, None], 0.5, np.full(S, 1.0 / S))
    pairs = [(np.array([1, 5]), np.array([2, 1]))]
    res = behavior_cloning(mdp, pairs, fallback="nearest")
    # 0 -> 1; 2 -> 1; 3 is equidistant from 1 and 5 -> lowest index 1; 4, 6 -> 5.
    np.testing.assert_array_equal(res.actions, [2, 2, 2, 2, 1, 1, 1])
    np.testing.assert_array_equal(res.policy, np.eye(3)[res.actions])
    # With a different embedding the neighbours change: state 3 sits next to 5 here.
    emb = np.array([0.0, 1.0, 2.0, 4.9, 5.5, 5.0, 6.0])[:, None]
    res2 = behavior_cloning(mdp, pairs, fallback="nearest", nearest_by=emb)
    assert res2.actions[3] == 1


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(2, 40), d=st.integers(1, 3),
       levels=st.integers(1, 4), n_seen=st.integers(1, 40))
def test_bc_nearest_fallback_against_brute_force(seed, S, d, levels, n_seen):
    """Keys on a coarse integer lattice, so exact distance ties are everywhere."""
    rng = np.random.default_rng(seed)
    keys = rng.integers(0, levels, size=(S, d)).astype(float)
    A = 3
    mdp = MDP(np.full((S, A, S), 1.0 / S), keys, 0.5, np.full(S, 1.0 / S))
    states = rng.integers(0, S, size=min(n_seen, S))
    actions = rng.integers(0, A, size=states.size)
    res = behavior_cloning(mdp, [(states, actions)], fallback="nearest")
    counts = loop_counts(S, A, [(states, actions)])
    seen = [s for s in range(S) if counts[s].sum() > 0]
    for s in range(S):
        if counts[s].sum() > 0:
            continue
        dist = [np.sqrt(((keys[s] - keys[v]) ** 2).sum()) for v in seen]
        nearest = min(v for v, dv in zip(seen, dist) if dv <= min(dist) + 1e-12)
        assert res.actions[s] == res.actions[nearest], (s, nearest)


@pytest.mark.parametrize(
    "trajectories,kwargs,match",
    [
        ([], {}, "empty"),
        ([(np.array([], dtype=int), np.array([], dtype=int))], {}, "empty"),
        ([(np.array([0, 1]), np.array([0]))], {}, "same shape"),
        ([(np.array([0, 4]), np.array([0, 0]))], {}, "state 4"),
        ([(np.array([0, 1]), np.array([0, 2]))], {}, "action 2"),
        ([(np.array([0.5]), np.array([0]))], {}, "integers"),
        ([np.array([0, 1])], {}, "pair"),
        (42, {}, "Trajectories"),
        ([(np.array([0]), np.array([0]))], {"fallback": "random"}, "fallback"),
        ([(np.array([0]), np.array([0]))], {"vote": "mean"}, "vote"),
        ([(np.array([0]), np.array([0]))], {"fallback": "default", "default_action": 5}, "default_action"),
        ([(np.array([0]), np.array([0]))], {"fallback": "nearest", "nearest_by": np.ones((3, 1))}, "nearest_by"),
    ],
)
def test_bc_bad_arguments(trajectories, kwargs, match):
    mdp = MDP(np.full((4, 2, 4), 0.25), np.eye(4), 0.9, np.full(4, 0.25))
    with pytest.raises(ValueError, match=match):
        behavior_cloning(mdp, trajectories, **kwargs)


# ----------------------------------------------------------------------- DAgger
def ditch_world(length=8, depth=5, slip=0.15, n_actions=4, gamma=0.95):
    """A corridor to an absorbing goal, with a ditch of ``depth`` levels below every corridor cell.

    Corridor cell ``j``: action 0 moves on to ``j + 1`` (the goal after the
    last cell), any other action stays; with probability ``slip`` the agent
    falls into the first level of ditch ``j`` whatever it does. In ditch
    ``j`` at level ``k`` exactly one action, ``(j + k) % A``, climbs a level
    (with probability ``1 - slip``); every other action sinks a level (the
    bottom level sinks to itself). Reward 1 per step in the goal.

    Built for compounding error: the expert falls in with probability
    ``slip`` per step and climbs straight out, so its demonstrations rarely
    show the deeper levels. A clone that falls in and acts uniformly at
    random there (its fallback) sinks: it climbs with probability
    ``p_up = (1 - slip) / A`` and sinks otherwise, so leaving level ``k`` takes
    of the order of ``((1 - p_up) / p_up)^k`` steps. Behaviour cloning loses most of its
    value whenever it reaches an unseen level, while DAgger, which labels the
    states the *learner* reaches, is taught how to climb out.
    """
    L, K, A = length, depth, n_actions
    G = L
    S = L + 1 + L * K

    def ditch(j, k):
        return L + 1 + j * K + (k - 1)

    T = np.zeros((S, A, S))
    for j in range(L):
        T[j, 0, j + 1 if j + 1 < L else G] += 1 - slip
        T[j, 1:, j] += 1 - slip
        T[j, :, ditch(j, 1)] += slip
        for k in range(1, K + 1):
            s, good = ditch(j, k), (j + k) % A
            up, down = (j if k == 1 else ditch(j, k - 1)), ditch(j, min(k + 1, K))
            T[s, :, down] = 1.0
            T[s, good, down] = slip
            T[s, good, up] += 1 - slip
    T[G, :, G] = 1.0
    p0 = np.zeros(S)
    p0[0] = 1.0
    R = np.zeros(S)
    R[G] = 1.0
    return MDP(T, np.eye(S), gamma, p0), T, R


@pytest.fixture(scope="module")
def ditch():
    mdp, T, R = ditch_world()
    expert = optimal_policy(mdp, reward=R)
    return mdp, T, R, expert


def test_ditch_world_expert_climbs_out(ditch):
    mdp, T, R, expert = ditch
    L, K, A = 8, 5, 4
    assert np.all(expert[:L] == 0)
    for j in range(L):
        for k in range(1, K + 1):
            assert expert[L + 1 + j * K + k - 1] == (j + k) % A


@pytest.mark.slow
def test_dagger_beats_behaviour_cloning_statistically(ditch):
    """Mean value gap of DAgger <= that of BC, by a one-sided paired t-test over 20 seeds.

    Same data budget for both: BC gets ``n_iter * n_trajectories`` expert
    trajectories of the same horizon as DAgger's rollouts. Each seed gives one
    paired difference ``d = gap_BC - gap_DAgger``; the seeds are independent,
    so ``mean(d) / (sd(d) / sqrt(m))`` is a t statistic with ``m - 1`` degrees
    of freedom, and we require the 1% one-sided critical value (2.54). Offline,
    on seeds 0-99 in blocks of 20, t ranged over 3.2-6.6 (BC's mean normalised
    gap 0.0104, DAgger's 0.0037), while two independent BC runs against each
    other (the null) gave t in [-0.9, 1.4]; replacing DAgger's mixture
    rollouts by expert rollouts makes this test fail (t = 2.25).
    """
    mdp, T, R, expert = ditch
    n_iter, n_traj, horizon, m = 50, 2, 30, 20
    diffs, gaps_bc, gaps_da = [], [], []
    for seed in range(m):
        rng = np.random.default_rng(seed)
        demos = sample_trajectories(mdp, expert, n_iter * n_traj, horizon, rng)
        bc = behavior_cloning(mdp, demos)
        da = dagger(mdp, expert, n_iter=n_iter, n_trajectories=n_traj, horizon=horizon, rng=rng, beta=0.5)
        gaps_bc.append(value_gap(mdp, bc.policy, expert, reward=R, normalize=True))
        gaps_da.append(value_gap(mdp, da.policy, expert, reward=R, normalize=True))
        # Equal budgets, as claimed.
        assert bc.n_samples == da.dataset_sizes[-1]
    d = np.array(gaps_bc) - np.array(gaps_da)
    t = d.mean() / (d.std(ddof=1) / np.sqrt(m))
    assert np.mean(gaps_da) <= np.mean(gaps_bc)
    assert t > stats.t.ppf(0.99, df=m - 1), (t, np.mean(gaps_bc), np.mean(gaps_da))
    # Every learner is at least as good as chance would allow: gaps are non-negative (expert optimal).
    assert min(gaps_bc + gaps_da) >= -1e-12


@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=8, max_actions=3),
       n_iter=st.integers(1, 5), n_traj=st.integers(1, 3), horizon=st.integers(1, 8),
       seed=st.integers(0, 2**32 - 1), p=st.floats(0.0, 1.0))
def test_dagger_bookkeeping(data, case, n_iter, n_traj, horizon, seed, p):
    S, A = case.n_states, case.n_actions
    expert = data.draw(deterministic_policies(S, A))
    R = np.random.default_rng(seed).uniform(-1, 1, size=S)
    res = dagger(case.mdp, expert, n_iter=n_iter, n_trajectories=n_traj, horizon=horizon, rng=np.random.default_rng(seed), beta=p, reward=R)
    assert res.n_iter == n_iter and len(res.policy_values) == n_iter
    np.testing.assert_allclose(res.betas, [p ** i for i in range(n_iter)])
    assert res.dataset_sizes == [(i + 1) * n_traj * horizon for i in range(n_iter)]
    # Oracle labels only: every count sits in the expert's column.
    off = res.counts.copy()
    off[np.arange(S), expert] = 0
    assert not off.any()
    labelled = res.counts.sum(axis=1) > 0
    assert sum(res.new_states) == labelled.sum()
    assert res.coverage[-1] == pytest.approx(labelled.mean())
    assert all(a <= b for a, b in zip(res.coverage, res.coverage[1:]))
    # The learner is the expert on every labelled state, uniform elsewhere.
    np.testing.assert_array_equal(res.actions[labelled], expert[labelled])
    np.testing.assert_allclose(res.policy[~labelled], 1.0 / A)
    assert res.policies[-1] is res.policy
    # Recorded values by an independent dense solve.
    for pol, v in zip(res.policies, res.policy_values):
        assert v == pytest.approx(case.initial @ dense_policy_values(case.transitions, R, pol, case.gamma), abs=1e-8 * (1 + 1 / (1 - case.gamma)))
    assert res.expert_value == pytest.approx(case.initial @ dense_policy_values(case.transitions, R, expert, case.gamma), abs=1e-8 / (1 - case.gamma))
    assert res.best_index == int(np.argmax(res.policy_values))
    assert res.best_policy is res.policies[res.best_index]


def test_dagger_with_beta_one_is_behaviour_cloning_on_expert_rollouts(ditch):
    mdp, T, R, expert = ditch
    res = dagger(mdp, expert, n_iter=4, n_trajectories=3, horizon=10, rng=np.random.default_rng(5), beta=[1.0] * 4)
    rng = np.random.default_rng(5)
    pairs = []
    for _ in range(4):
        tr = sample_trajectories(mdp, np.eye(4)[expert], 3, 10, rng)
        pairs += list(tr)
    np.testing.assert_array_equal(res.counts, loop_counts(mdp.n_states, 4, pairs))
    np.testing.assert_array_equal(res.policy, behavior_cloning(mdp, pairs).policy)


def test_dagger_rolls_out_the_learner():
    """With beta_i = 0 the learner alone drives the rollouts, and only its states get labelled."""
    # Chain 0 -> 1 -> 2 under action 0 (deterministic); action 1 stays put.
    T = np.zeros((3, 2, 3))
    T[0, 0, 1] = T[1, 0, 2] = T[2, 0, 2] = 1.0
    T[[0, 1, 2], 1, [0, 1, 2]] = 1.0
    mdp = MDP(T, np.eye(3), 0.9, [1.0, 0.0, 0.0])
    expert = np.array([0, 0, 0])
    stay = np.array([1, 1, 1])
    one = dagger(mdp, expert, n_iter=1, n_trajectories=2, horizon=5, rng=np.random.default_rng(0), beta=[0.0], initial_policy=stay)
    # Iteration 0 follows "stay": only state 0 is seen, 2 x 5 times, labelled "move" (the oracle).
    np.testing.assert_array_equal(one.counts, [[10, 0], [0, 0], [0, 0]])
    # So iteration 1's learner moves on to 1 (then acts uniformly), and state 1 gets labelled.
    res = dagger(mdp, expert, n_iter=2, n_trajectories=2, horizon=5, rng=np.random.default_rng(0), beta=[0.0, 0.0], initial_policy=stay)
    assert res.new_states[0] == 1 and res.new_states[1] >= 1
    assert res.counts[1, 0] > 0
    # The expert alone (beta = 1) would have labelled all three states at once.
    full = dagger(mdp, expert, n_iter=1, n_trajectories=1, horizon=5, rng=np.random.default_rng(0), beta=1.0)
    assert full.new_states[0] == 3
    # Demonstrations seed the dataset (and the initial learner).
    seeded = dagger(mdp, expert, n_iter=1, n_trajectories=1, horizon=3, rng=np.random.default_rng(0), beta=[0.0],
                    demonstrations=[(np.array([0, 1]), np.array([0, 0]))])
    assert seeded.counts[0, 0] >= 1 and seeded.dataset_sizes[0] == 2 + 3


def test_dagger_beta_schedules():
    mdp = MDP(np.full((3, 2, 3), 1 / 3), np.eye(3), 0.9, np.full(3, 1 / 3))
    expert = np.array([0, 1, 0])
    rng = np.random.default_rng(0)
    assert dagger(mdp, expert, n_iter=3, n_trajectories=1, horizon=2, rng=rng, beta=0.0).betas == [1.0, 0.0, 0.0]
    assert dagger(mdp, expert, n_iter=3, n_trajectories=1, horizon=2, rng=rng, beta=lambda i: 1.0 / (i + 1)).betas == [1.0, 0.5, 1 / 3]
    assert dagger(mdp, expert, n_iter=2, n_trajectories=1, horizon=2, rng=rng, beta=(0.3, 0.2)).betas == [0.3, 0.2]
    assert dagger(mdp, expert, n_iter=2, n_trajectories=1, horizon=2, rng=rng).policy_values is None  # no reward: no values, no best
    assert dagger(mdp, expert, n_iter=2, n_trajectories=1, horizon=2, rng=rng).best_index is None


@pytest.mark.parametrize(
    "args,kwargs,match",
    [
        ((0, 1, 2), {}, "n_iter"),
        ((2, 0, 2), {}, "n_trajectories"),
        ((2, 1, 0), {}, "horizon"),
        ((2.0, 1, 2), {}, "n_iter"),
        ((2, 1, 2), {"beta": 1.5}, "beta"),
        ((2, 1, 2), {"beta": -0.1}, "beta"),
        ((2, 1, 2), {"beta": np.nan}, "beta"),
        ((2, 1, 2), {"beta": [1.0]}, "n_iter=2"),
        ((2, 1, 2), {"beta": [1.0, 2.0]}, "iteration 1"),
        ((2, 1, 2), {"beta": lambda i: 1.0 - 2 * i}, "iteration 1"),
        ((2, 1, 2), {"reward": np.ones(4)}, "reward"),
        ((2, 1, 2), {"fallback": "none"}, "fallback"),
    ],
)
def test_dagger_bad_arguments(args, kwargs, match):
    mdp = MDP(np.full((3, 2, 3), 1 / 3), np.eye(3), 0.9, np.full(3, 1 / 3))
    with pytest.raises(ValueError, match=match):
        dagger(mdp, np.array([0, 1, 0]), **dict(zip(("n_iter", "n_trajectories", "horizon"), args)),
               rng=np.random.default_rng(0), **kwargs)


def test_dagger_bad_expert_and_rng():
    mdp = MDP(np.full((3, 2, 3), 1 / 3), np.eye(3), 0.9, np.full(3, 1 / 3))
    with pytest.raises(ValueError, match="deterministic"):
        dagger(mdp, np.full((3, 2), 0.5), n_iter=1, n_trajectories=1, horizon=1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="expert_policy"):
        dagger(mdp, np.array([0, 2, 0]), n_iter=1, n_trajectories=1, horizon=1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng"):
        dagger(mdp, np.array([0, 1, 0]), n_iter=1, n_trajectories=1, horizon=1, rng=0)


# ------------------------------------------------------------ one DAgger round
def test_dagger_step_replays_dagger(ditch):
    """dagger_step, fed dagger's own rollouts (same generator draws), reproduces every learner."""
    mdp, T, R, expert = ditch
    S, A = mdp.n_states, mdp.n_actions
    res = dagger(mdp, expert, n_iter=5, n_trajectories=2, horizon=12, rng=np.random.default_rng(11), beta=0.5)
    rng = np.random.default_rng(11)
    counts, learner = np.zeros((S, A), dtype=np.int64), np.full((S, A), 1.0 / A)
    for i in range(5):
        mixture = 0.5 ** i * np.eye(A)[expert] + (1 - 0.5 ** i) * learner
        tr = sample_trajectories(mdp, mixture, 2, 12, rng)
        before = counts.copy()
        counts, learner = dagger_step(mdp, expert, counts, tr)
        np.testing.assert_array_equal(before, counts - loop_counts(S, A, [(s, expert[s]) for s in tr.states]))
        np.testing.assert_array_equal(learner, res.policies[i])
    np.testing.assert_array_equal(counts, res.counts)


@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=8, max_actions=4), seed=st.integers(0, 2**32 - 1))
def test_dagger_step_relabels_aggregates_and_retrains(data, case, seed):
    S, A = case.n_states, case.n_actions
    expert = data.draw(deterministic_policies(S, A))
    rng = np.random.default_rng(seed)
    prior = rng.integers(0, 3, size=(S, A)) * (rng.random((S, A)) < 0.3)
    tr = sample_trajectories(case.mdp, random_stochastic_policy(rng, S, A), 3, 6, rng)
    counts, policy = dagger_step(case.mdp, expert, prior, tr)
    # Loop oracle: the expert's label at every visited state, added to the prior counts.
    expected = prior + loop_counts(S, A, [(s, expert[s]) for s in tr.states])
    np.testing.assert_array_equal(counts, expected)
    assert prior is not counts and counts.dtype.kind in "iu"
    # Retrained on everything, exactly as behaviour cloning on the aggregated pairs.
    pairs = [(np.repeat(np.arange(S), expected[:, a]), np.full(expected[:, a].sum(), a)) for a in range(A)]
    pairs = [p for p in pairs if p[0].size]
    np.testing.assert_array_equal(policy, behavior_cloning(case.mdp, pairs).policy)


def test_dagger_step_bad_input(ditch):
    mdp, T, R, expert = ditch
    S, A = mdp.n_states, mdp.n_actions
    tr = sample_trajectories(mdp, expert, 1, 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="counts"):
        dagger_step(mdp, expert, np.zeros((S, A + 1), int), tr)
    with pytest.raises(ValueError, match="counts"):
        dagger_step(mdp, expert, -np.ones((S, A), int), tr)
    with pytest.raises(ValueError, match="expert_policy"):
        dagger_step(mdp, np.full((S, A), 1.0 / A), np.zeros((S, A), int), tr)
