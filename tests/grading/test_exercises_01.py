"""Exercise 1 (imitation learning): the judges diagnose mistakes computed here independently (its
wrong submissions and hidden cases are tested over the registry, in test_exercises.py)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import irl_lab
from irl_lab.grading import checks as C

EX = C.exercise("01_imitation_learning")

# -- judges against mistakes computed here, independently ------------------------------------
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _loop_counts(S, A, pairs):
    counts = np.zeros((S, A), dtype=int)
    for states, actions in pairs:
        for s, a in zip(states, actions):
            counts[s, a] += 1
    return counts


def _as_result(policy, actions):
    return {"policy": np.asarray(policy, dtype=float), "actions": np.asarray(actions)}


@FAST
@given(seed=st.integers(0, 2**31), S=st.integers(2, 6), A=st.integers(2, 4))
def test_bc_judge_accepts_the_vote_and_names_the_last_label_mistake(seed, S, A):
    rng = np.random.default_rng(seed)
    mdp = C.random_mdp(rng, S=S, A=A)
    pairs = [(rng.integers(0, S, size=n), rng.integers(0, A, size=n)) for n in rng.integers(1, 9, size=3)]
    case = C.Case((mdp, pairs), label="t")
    judge = EX.function("behavior_cloning").judge
    counts = _loop_counts(S, A, pairs)
    seen = counts.sum(axis=1) > 0
    vote = np.array([int(np.flatnonzero(c == c.max())[0]) for c in counts])  # lowest of the tied maxima
    pol = np.where(seen[:, None], np.eye(A)[vote], 1.0 / A)
    assert judge(case, _as_result(pol, np.where(seen, vote, 0))) is None
    last = {}
    for states, actions in pairs:
        for s, a in zip(states, actions):
            last[int(s)] = int(a)
    pol_last = pol.copy()
    for s, a in last.items():
        pol_last[s] = np.eye(A)[a]
    if not np.allclose(pol_last, pol):
        assert "last label wins" in judge(case, _as_result(pol_last, pol_last.argmax(axis=1)))
    if (~seen).any():
        zero = pol.copy()
        zero[~seen] = 0.0
        assert "sums to 0" in judge(case, _as_result(zero, np.where(seen, vote, 0)))
    assert "shape" in judge(case, _as_result(pol[:, :1], vote))


@FAST
@given(seed=st.integers(0, 2**31))
def test_dagger_judge_names_executed_labels_and_replacement(seed):
    rng = np.random.default_rng(seed)
    mdp = C.random_mdp(rng)
    S, A = mdp.n_states, mdp.n_actions
    expert = rng.integers(0, A, size=S)
    prior = np.zeros((S, A), dtype=int)
    prior[np.arange(S), expert] = rng.integers(1, 3, size=S)
    tr = irl_lab.sample_trajectories(mdp, np.full((S, A), 1.0 / A), 2, 6, rng)
    case = C.Case((mdp, expert, prior, tr), label="t")
    judge = EX.function("dagger_step").judge
    labels = _loop_counts(S, A, [(s, expert[s]) for s in tr.states])
    right = prior + labels
    seen = right.sum(axis=1) > 0
    pol = np.where(seen[:, None], np.eye(A)[right.argmax(axis=1)], 1.0 / A)
    assert judge(case, (right, pol)) is None
    executed = prior + _loop_counts(S, A, tr)
    if not np.array_equal(executed, right):
        assert "executed" in judge(case, (executed, pol))
    assert "aggregates" in judge(case, (labels, pol))


@FAST
@given(seed=st.integers(0, 2**31), stochastic=st.booleans())
def test_value_gap_judge(seed, stochastic):
    rng = np.random.default_rng(seed)
    mdp = C.random_mdp(rng)
    pol = C.random_policy(rng, mdp, stochastic)
    ref = C.random_policy(rng, mdp, not stochastic)
    theta = rng.normal(size=mdp.n_features)
    case = C.Case((mdp, pol, ref), {"theta": theta}, label="t")
    judge = EX.function("value_gap").judge
    T = mdp.dense_transitions()

    def V(pi, transpose=False):
        P = np.einsum("sa,sat->st", irl_lab.as_stochastic_policy(mdp, pi), T)
        return mdp.initial @ np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * (P.T if transpose else P),
                                             mdp.features @ theta)

    gap = V(ref) - V(pol)
    assert judge(case, np.asarray(gap)) is None
    if abs(gap) > 1e-3:
        assert "wrong sign" in judge(case, np.asarray(-gap))
        msg = judge(case, np.asarray(gap + 1.0))
        assert msg and f"{gap:.3f}" not in msg, "feedback must not reveal the gap"
    wrong_t = V(ref, True) - V(pol, True)
    # (Unless the slip happens to land on another diagnosed answer, such as -gap.)
    if min(abs(wrong_t - gap), abs(wrong_t + gap)) > 1e-3 * max(1.0, abs(gap)):
        assert "transposed P" in judge(case, np.asarray(wrong_t))
    assert "single number" in judge(case, np.asarray([gap]))


def test_check_traps_behaviour_cloning_in_the_notebook():
    def cheat(mdp, trajectories):
        return irl_lab.behavior_cloning(mdp, trajectories)

    rep = C.check("behavior_cloning", cheat, quiet=True)
    assert not rep and "calls irl_lab.behavior_cloning" in str(rep)
    # And the reference works again afterwards.
    mdp = EX.function("behavior_cloning").visible()[0].args[0]
    assert irl_lab.behavior_cloning(mdp, [(np.array([0]), np.array([1]))]).actions[0] == 1
