"""Checks of exercise 1 (imitation learning): behaviour cloning, one DAgger round, the value gap.

The graded functions and what is compared (the student versions need only
the arguments shown; the references' extra keyword arguments keep their
defaults):

* ``behavior_cloning(mdp, trajectories)``: the ``.policy`` (S, A) and
  ``.actions`` (S,) of the returned result, with the reference's defaults:
  majority vote, ties to the lowest action, the uniform fallback on states no
  demonstration visits (where ``.actions`` is then 0). ``.counts``,
  ``.visited`` and the other fields are not graded.
* ``dagger_step(mdp, expert_policy, counts, trajectories)``: the returned
  ``(counts, policy)``, i.e. relabelling by the oracle, aggregation and
  retraining by majority vote with the uniform fallback.
* ``value_gap(mdp, policy, reference_policy, *, theta=None)``: called with
  ``theta=`` only (the reference's ``reward=`` and ``normalize=`` are not
  used).

Everything judged here is exact arithmetic (counting, one sparse solve per
policy), so the tolerances are those of :mod:`.checks`: counts and actions
must match exactly, probabilities and values to ``RTOL`` of their scale.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

import irl_lab
from irl_lab import MDP, Trajectories

from ..framework import (RTOL, Case, Check, Exercise, GradedFunction, case_label, enough_cases, judge_numeric, near,
                         numeric_parts, random_mdp, random_policy, relative_error, visible_rng)
from ._common import int_vector, state_mutants, value_scale

__all__ = ["int_vector", "example_road"]


# ---------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------
def _row_problem(pol: np.ndarray, what: str, visited: Optional[np.ndarray] = None) -> Optional[str]:
    """A message if some row of a (S, A) policy is not a probability distribution."""
    neg = pol < -1e-12
    if neg.any():
        s = int(np.argwhere(neg)[0][0])
        return f"{what} has a negative probability in row {s}"
    sums = pol.sum(axis=1)
    bad = np.abs(sums - 1.0) > 1e-8
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        where = ""
        if visited is not None and not visited[s]:
            where = (" (a state no demonstration visits: the fallback there is a distribution too, "
                     "the uniform one)")
        return f"row {s} of {what} sums to {sums[s]:.6g}, not 1{where}"
    return None


def _pairs(trajectories) -> list:
    """Demonstrations as a list of (states, actions) 1-D int arrays, in order."""
    if isinstance(trajectories, Trajectories):
        return [(np.asarray(s), np.asarray(a)) for s, a in zip(trajectories.states, trajectories.actions)]
    return [(np.asarray(s), np.asarray(a)) for s, a in trajectories]


def _flat(trajectories) -> tuple[np.ndarray, np.ndarray]:
    ps = _pairs(trajectories)
    return np.concatenate([s for s, _ in ps]).astype(np.int64), np.concatenate([a for _, a in ps]).astype(np.int64)


def _count(S: int, A: int, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    return np.bincount(states * A + actions, minlength=S * A).reshape(S, A)


def _bc_from_counts(counts: np.ndarray, *, ties_high: bool = False, frequency: bool = False,
                    fallback: str = "uniform") -> tuple[np.ndarray, np.ndarray]:
    """Behaviour cloning from counts, with switches for plausible mistakes: (policy, actions)."""
    S, A = counts.shape
    visited = counts.sum(axis=1) > 0
    if ties_high:
        major = A - 1 - np.argmax(counts[:, ::-1], axis=1)
    else:
        major = np.argmax(counts, axis=1)
    pol = np.zeros((S, A))
    if frequency:
        pol[visited] = counts[visited] / counts[visited].sum(axis=1, keepdims=True)
    else:
        pol[visited, major[visited]] = 1.0
    if fallback == "uniform":
        pol[~visited] = 1.0 / A
    elif fallback == "action0":
        pol[~visited, 0] = 1.0
    best = pol.max(axis=1, keepdims=True)
    actions = np.argmax(pol >= best - 1e-12, axis=1)
    return pol, actions


def _bc_by_order(S: int, A: int, states: np.ndarray, actions: np.ndarray, last: bool) -> tuple:
    """'Last (or first) label wins': each visited state keeps the action seen last (first)."""
    pol = np.full((S, A), 1.0 / A)
    chosen = {}
    for s, a in zip(states, actions):
        if last or int(s) not in chosen:
            chosen[int(s)] = int(a)
    for s, a in chosen.items():
        pol[s] = 0.0
        pol[s, a] = 1.0
    return pol, np.argmax(pol >= pol.max(axis=1, keepdims=True) - 1e-12, axis=1)


def _unreachable_mdp(rng: np.random.Generator, n_unreachable: int) -> MDP:
    """A random MDP whose last ``n_unreachable`` states are never reached (no mass flows there)."""
    base = random_mdp(rng, S=int(rng.integers(5, 9)), A=int(rng.integers(2, 5)))
    S = base.n_states
    T = base.dense_transitions()
    live = S - n_unreachable
    T[:, :, live:] = 0.0
    T[:, :, :live] += 1e-3 * (T[:, :, :live].sum(axis=2, keepdims=True) == 0)
    T /= T.sum(axis=2, keepdims=True)
    p0 = base.initial.copy()
    p0[live:] = 0.0
    p0 /= p0.sum()
    return MDP(T, base.features, base.gamma, p0)


def _noisy_expert(rng: np.random.Generator, mdp: MDP, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic expert and the stochastic policy that slips off it with probability eps."""
    S, A = mdp.n_states, mdp.n_actions
    expert = rng.integers(0, A, size=S)
    return expert, (1 - eps) * np.eye(A)[expert] + eps / A


def example_road() -> MDP:
    """The 4-state road of the exercise notebook (public): action 0 drives on, action 1 brakes."""
    P = np.zeros((4, 2, 4))
    for s in range(3):
        P[s, 0, s + 1] = 0.8
        P[s, 0, s] = 0.2
        P[s, 1, s] = 1.0
    P[3, :, 3] = 1.0
    features = np.eye(4)[:, [0, 3]]
    return MDP(P, features, 0.9, np.array([1.0, 0.0, 0.0, 0.0]))


# ---------------------------------------------------------------------------
# behavior_cloning
# ---------------------------------------------------------------------------
def _judge_bc(case: Case, out: Any) -> Optional[str]:
    mdp, trajs = case.args
    S, A = mdp.n_states, mdp.n_actions
    exp = _BC.expected(case)
    parts, msg = numeric_parts(out, ("policy", (S, A), ".policy", {
        (S,): "that is one action per state; .policy is the (S, A) table of action probabilities",
        (A, S): "rows are states and columns actions: shape (S, A)"}),
        ("actions", lambda v: int_vector(v, S, A, ".actions")))
    if msg:
        return msg
    pol, act = parts
    visited = np.asarray(exp.visited)

    def mutants():
        states, actions = _flat(trajs)
        counts = _count(S, A, states, actions)
        first_s, first_a = _pairs(trajs)[0]
        return [
            ("the last label wins: you kept the action seen last in each state; behaviour cloning takes "
             "the majority vote over all the demonstrations", _bc_by_order(S, A, states, actions, True)),
            ("the first label wins: you kept the action seen first in each state; take the majority vote",
             _bc_by_order(S, A, states, actions, False)),
            ("ties go to the wrong action: when two actions are seen equally often, pick the lowest index "
             "(np.argmax does)", _bc_from_counts(counts, ties_high=True)),
            ("that is the frequency vote (the empirical action distribution); behaviour cloning here puts "
             "all the mass on the majority action", _bc_from_counts(counts, frequency=True)),
            ("at states no demonstration visits, the fallback is the uniform distribution over actions; "
             "you put all the mass on action 0", _bc_from_counts(counts, fallback="action0")),
            ("only the first demonstration was used: count the state-action pairs of all of them",
             _bc_from_counts(_count(S, A, first_s.astype(np.int64), first_a.astype(np.int64)))),
        ]

    def wrong_row(pol: np.ndarray) -> str:
        err = np.abs(pol - exp.policy).max(axis=1)
        s = int(np.argmax(err))
        n_bad = int(np.sum(err > RTOL))
        if visited[s]:
            return (f"wrong .policy row at state {s}, a state the demonstrations visit "
                    f"({n_bad} of {S} rows are wrong)")
        return (f"wrong .policy row at state {s}, a state no demonstration visits: the fallback there is the "
                f"uniform distribution ({n_bad} of {S} rows are wrong)")

    def wrong_action(act: np.ndarray) -> str:
        s = int(np.flatnonzero(act != exp.actions)[0])
        if visited[s]:
            return (f".actions is wrong at state {s}: it must be the majority action there, the action "
                    f"on which .policy puts its mass")
        return (f".actions is wrong at state {s}, a state no demonstration visits: there .actions is the "
                f"most probable action of the uniform fallback row, ties to the lowest index (action 0)")

    # The policy first: a wrong .actions beside a right .policy has its own feedback.
    return (judge_numeric(pol, exp.policy, require=(lambda p: _row_problem(p, ".policy", visited),),
                          mutants=lambda: [(m, mp) for m, (mp, _) in case.memo("bc_mutants", mutants)],
                          match=near(1e-6, unless=exp.policy), locate=wrong_row)
            or judge_numeric(act, accept=lambda a: bool(np.array_equal(a, exp.actions)), locate=wrong_action))


def _bc_majority_cases(rng) -> list:
    """Noisy experts with every state visited, where the last label and the majority disagree."""
    out = []
    for _ in range(200):
        if len(out) == 4:
            break
        mdp = random_mdp(rng)
        S, A = mdp.n_states, mdp.n_actions
        _, pi = _noisy_expert(rng, mdp, float(rng.uniform(0.3, 0.6)))
        n, H = int(rng.integers(4, 10)), int(rng.integers(6, 16))
        for _ in range(10):
            tr = irl_lab.sample_trajectories(mdp, pi, n, H, rng)
            states, actions = _flat(tr)
            counts = _count(S, A, states, actions)
            if (counts.sum(axis=1) > 0).all():
                last, _ = _bc_by_order(S, A, states, actions, True)
                if not np.allclose(last, _bc_from_counts(counts)[0]):
                    out.append(Case((mdp, tr), label=case_label(mdp, extra=f"{n} demonstrations of {H} steps "
                                                                       "by a noisy expert")))
                    break
    return enough_cases(out, 4)


def _bc_unseen_cases(rng) -> list:
    out = []
    for i in range(3):
        mdp = _unreachable_mdp(rng, 1 + i % 2)
        # A deterministic expert: unanimous votes, so only the fallback is at stake here.
        _, pi = _noisy_expert(rng, mdp, 0.0)
        n, H = int(rng.integers(3, 8)), int(rng.integers(5, 12))
        tr = irl_lab.sample_trajectories(mdp, pi, n, H, rng)
        out.append(Case((mdp, tr), label=case_label(mdp, extra=f"{n} demonstrations of {H} steps, "
                                                          "some states never visited")))
    return out


def _tied_pairs(rng, S: int, A: int) -> list:
    """Ragged (states, actions) demonstrations whose counts tie at the top in some visited states."""
    counts = np.zeros((S, A), dtype=np.int64)
    for s in range(S):  # every state visited: the fallback has a check of its own
        top = int(rng.integers(1, 4))
        if rng.random() < 0.6 and A >= 2:
            a, b = sorted(rng.choice(A, size=2, replace=False))
            counts[s, a] = counts[s, b] = top
        else:
            counts[s, int(rng.integers(A))] = top
        others = rng.integers(0, top, size=A) * (counts[s] == 0)
        counts[s] += others
    if not counts.any():
        counts[0, 0] = 1
    pairs = np.repeat(np.arange(S * A), counts.ravel())
    rng.shuffle(pairs)
    cuts = np.sort(rng.choice(np.arange(1, len(pairs)), size=min(len(pairs) - 1, int(rng.integers(1, 5))),
                              replace=False)) if len(pairs) > 1 else np.array([], dtype=int)
    return [(chunk // A, chunk % A) for chunk in np.split(pairs, cuts)]


def _bc_ties_cases(rng) -> list:
    out = []
    for _ in range(200):
        if len(out) == 3:
            break
        mdp = random_mdp(rng, S=int(rng.integers(4, 8)), A=int(rng.integers(2, 5)))
        S, A = mdp.n_states, mdp.n_actions
        pairs = _tied_pairs(rng, S, A)
        counts = _count(S, A, *_flat(pairs))
        # Keep only data where breaking ties the other way, or taking the first or the last label
        # instead of the vote, would change the answer.
        right = _bc_from_counts(counts)[1]
        states, actions = _flat(pairs)
        if all(not np.array_equal(other, right) for other in (
                _bc_from_counts(counts, ties_high=True)[1], _bc_by_order(S, A, states, actions, True)[1],
                _bc_by_order(S, A, states, actions, False)[1])):
            lens = [len(s) for s, _ in pairs]
            out.append(Case((mdp, pairs), label=case_label(mdp, extra=f"{len(pairs)} demonstrations of lengths "
                                                                   f"{min(lens)} to {max(lens)}, tied votes")))
    return enough_cases(out, 3)


def _bc_visible() -> list:
    road = example_road()
    demos = Trajectories(np.array([[0, 1, 2, 3], [0, 0, 1, 2], [0, 1, 1, 2]]),
                         np.array([[0, 0, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]]))
    rng = visible_rng("behavior_cloning")
    m1 = random_mdp(rng)
    _, pi = _noisy_expert(rng, m1, 0.4)
    tr = irl_lab.sample_trajectories(m1, pi, 6, 10, rng)
    return [
        Case((road, demos), label="the example road, three demonstrations"),
        Case((road, [(np.array([0, 1]), np.array([0, 1])), (np.array([1, 2, 2]), np.array([0, 1, 0]))]),
             label="the example road, demonstrations of lengths 2 and 3 (ties in states 1 and 2)"),
        Case((m1, tr), label=case_label(m1, extra="6 demonstrations of 10 steps by a noisy expert")),
    ]


_BC = GradedFunction(
    name="behavior_cloning",
    reference=irl_lab.behavior_cloning,
    checks=(
        Check("majority vote", 2, _bc_majority_cases),
        Check("states no demonstration visits", 1, _bc_unseen_cases),
        Check("tied votes, demonstrations of different lengths", 1, _bc_ties_cases),
    ),
    visible=_bc_visible,
    judge=_judge_bc,
    # policy_from_counts is behaviour cloning from a count table; dagger runs it too.
    forbidden=("irl_lab.imitation.behavior_cloning", "irl_lab.imitation.policy_from_counts",
               "irl_lab.imitation.dagger", "irl_lab.imitation.dagger_step"),
    allowed="numpy (np.bincount, np.argmax), irl_lab.BCResult to package the answer",
    allow=("BCResult",),
    shared=("BCResult",),
    output={"attrs": ["policy", "actions"]},
)


# ---------------------------------------------------------------------------
# dagger_step
# ---------------------------------------------------------------------------
def _judge_dagger(case: Case, out: Any) -> Optional[str]:
    mdp, expert, prior, trajs = case.args
    S, A = mdp.n_states, mdp.n_actions
    exp_counts, exp_pol = _DAGGER.expected(case)
    parts, msg = numeric_parts(out, (0, (S, A), "the returned counts (item 0)", {
        (S,): "counts is the (S, A) table of labelled state-action pairs"}), (1, (S, A), "the returned policy (item 1)", {
        (S,): "return the learner as an (S, A) table of action probabilities, as behaviour cloning does"}))
    if msg:
        return msg
    counts, pol = parts
    states, executed = _flat(trajs)
    labels = expert[states]
    new = _count(S, A, states, labels)

    def count_mutants():
        uniq = np.zeros((S, A), dtype=np.int64)
        for tr_s, _ in _pairs(trajs):
            s_u = np.unique(tr_s)
            uniq += _count(S, A, s_u, expert[s_u])
        once = np.zeros((S, A), dtype=np.int64)
        s_all = np.unique(states)
        once[s_all, expert[s_all]] = 1
        return [
            ("you labelled each visited state with the action that was executed there; DAgger asks the "
             "oracle instead: the label of state s is expert_policy[s], whatever the mixture did",
             prior + _count(S, A, states, executed)),
            ("you replaced the dataset by this round's labels; DAgger aggregates: add them to the counts "
             "of the earlier rounds (D ← D ∪ Dᵢ)", new),
            ("you labelled each state once per trajectory; every visit is a labelled example, count it "
             "each time", prior + uniq),
            ("you labelled each state once per round; every visit is a labelled example, count it each time",
             prior + once),
            ("the earlier counts were added twice", 2 * prior + new),
            ("you returned the earlier counts unchanged: add this round's labels", prior),
        ]

    def wrong_count(counts: np.ndarray) -> str:
        err = np.abs(counts - exp_counts)
        s, a = (int(i) for i in np.unravel_index(int(np.argmax(err)), err.shape))
        return f"wrong count at state {s}, action {a} ({int(np.sum(err > 0))} of {S * A} entries are wrong)"

    labelled = exp_counts.sum(axis=1) > 0

    def policy_mutants():
        return [
            ("the learner was not retrained: the policy must be behaviour cloning on the aggregated counts "
             "you return", _bc_from_counts(prior)[0]),
            ("the learner was trained on this round's labels only; retrain it on the whole aggregated dataset",
             _bc_from_counts(new)[0]),
            ("states never labelled must get the uniform fallback; you put all the mass on action 0",
             _bc_from_counts(exp_counts, fallback="action0")[0]),
            ("ties go to the wrong action: when two actions are labelled equally often, pick the lowest index",
             _bc_from_counts(exp_counts, ties_high=True)[0]),
            ("that is the frequency vote; the learner is behaviour cloning by majority vote",
             _bc_from_counts(exp_counts, frequency=True)[0]),
        ]

    def wrong_row(pol: np.ndarray) -> str:
        err = np.abs(pol - exp_pol).max(axis=1)
        s = int(np.argmax(err))
        where = "a labelled state" if labelled[s] else "a state never labelled (the fallback is uniform)"
        return f"wrong policy row at state {s}, {where} ({int(np.sum(err > RTOL))} of {S} rows are wrong)"

    # The counts first: the policy is judged against the counts the student should have returned.
    return (judge_numeric(counts, accept=lambda c: bool(np.array_equal(c, exp_counts)), mutants=count_mutants,
                          match=lambda c, m: bool(np.array_equal(c, m) and not np.array_equal(m, exp_counts)),
                          locate=wrong_count)
            or judge_numeric(pol, exp_pol, require=(lambda p: _row_problem(p, "the returned policy", labelled),),
                             mutants=policy_mutants, match=near(1e-6, unless=exp_pol), locate=wrong_row))


def _cover(rng, mdp: MDP, tr: Trajectories, states: np.ndarray) -> Trajectories:
    """Add one rollout-length trajectory through ``states`` (so they are visited this round)."""
    H = tr.states.shape[1]
    extra = np.resize(rng.permutation(states), H) if len(states) else rng.integers(0, mdp.n_states, size=H)
    acts = rng.integers(0, mdp.n_actions, size=H)
    return Trajectories(np.vstack([tr.states, extra]), np.vstack([tr.actions, acts]))


def _dagger_round(rng, mdp: MDP, expert: np.ndarray, prior: np.ndarray) -> Trajectories:
    """Rollouts of the mixture beta expert + (1 - beta) learner, the learner being BC on ``prior``."""
    A = mdp.n_actions
    learner = _bc_from_counts(prior)[0] if prior.any() else np.full((mdp.n_states, A), 1.0 / A)
    beta = float(rng.uniform(0.0, 0.6))
    mixture = beta * np.eye(A)[expert] + (1 - beta) * learner
    n, H = int(rng.integers(2, 5)), int(rng.integers(6, 14))
    return irl_lab.sample_trajectories(mdp, mixture, n, H, rng)


def _dagger_cases(rng, first: bool, unseen: bool) -> list:
    out, want = [], (3 if unseen else 4)
    for _ in range(200):
        if len(out) == want:
            break
        mdp = _unreachable_mdp(rng, 1) if unseen else random_mdp(rng)
        S, A = mdp.n_states, mdp.n_actions
        expert = rng.integers(0, A, size=S)
        prior = np.zeros((S, A), dtype=np.int64)
        if not first:
            # Earlier rounds: expert labels in states visited before, with some repeats.
            seen = rng.choice(S - (1 if unseen else 0), size=int(rng.integers(1, S)), replace=False)
            prior[seen, expert[seen]] = rng.integers(1, 6, size=len(seen))
        tr = _dagger_round(rng, mdp, expert, prior)
        states = _flat(tr)[0]
        if not unseen:
            # Every state labelled after this round, so only the aggregation and the vote are tested.
            missing = np.setdiff1d(np.arange(S), states)
            tr = _cover(rng, mdp, tr, missing) if len(missing) else tr
            states = _flat(tr)[0]
        executed = _flat(tr)[1]
        if np.all(executed == expert[states]):
            continue  # the executed actions must differ from the labels somewhere
        label = case_label(mdp, extra=("first round" if first else "after earlier rounds")
                       + f", {tr.states.shape[0]} rollouts of {tr.states.shape[1]} steps")
        out.append(Case((mdp, expert, prior, tr), label=label))
    return enough_cases(out, want)


def _dagger_visible() -> list:
    road = example_road()
    expert = np.array([0, 0, 0, 1])
    tr = Trajectories(np.array([[0, 0, 1, 2], [0, 1, 1, 1]]), np.array([[1, 0, 1, 0], [0, 1, 1, 0]]))
    prior = np.zeros((4, 2), dtype=np.int64)
    prior[[0, 1, 2], 0] = [2, 1, 1]
    rng = visible_rng("dagger_step")
    m1 = random_mdp(rng)
    e1 = rng.integers(0, m1.n_actions, size=m1.n_states)
    p1 = np.zeros((m1.n_states, m1.n_actions), dtype=np.int64)
    p1[np.arange(m1.n_states), e1] = rng.integers(0, 3, size=m1.n_states)
    return [
        Case((road, expert, np.zeros((4, 2), dtype=np.int64), tr), label="the example road, first round"),
        Case((road, expert, prior, tr), label="the example road, after an earlier round"),
        Case((m1, e1, p1, _dagger_round(rng, m1, e1, p1)), label=case_label(m1, extra="after earlier rounds")),
    ]


_DAGGER = GradedFunction(
    name="dagger_step",
    reference=irl_lab.dagger_step,
    checks=(
        Check("first round", 1, lambda rng: _dagger_cases(rng, first=True, unseen=False)),
        Check("aggregating with earlier rounds", 2, lambda rng: _dagger_cases(rng, first=False, unseen=False)),
        Check("states never labelled", 1, lambda rng: _dagger_cases(rng, first=False, unseen=True)),
    ),
    visible=_dagger_visible,
    judge=_judge_dagger,
    forbidden=("irl_lab.imitation.dagger_step", "irl_lab.imitation.dagger"),
    allowed="numpy, irl_lab.behavior_cloning (graded with it in place of yours)",
    uses=("behavior_cloning",),
    output={"tuple": 2},
)


# ---------------------------------------------------------------------------
# value_gap
# ---------------------------------------------------------------------------
def gap_parts(mdp: MDP, policy, theta: np.ndarray) -> float:
    """V(pi) = p0 . (I - gamma P_pi)^-1 r, by a dense solve (parent side, independent of irl_lab's LU)."""
    P_pi = mdp.policy_transitions(irl_lab.as_stochastic_policy(mdp, policy)).toarray()
    V = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi, mdp.features @ theta)
    return float(mdp.initial @ V)


# p0 . V^pi for V^pi = (I - gamma P_pi)^-1 r equals theta . Phi^T d for the flow solution d, so each
# wrong d of chapter 2's checks is the value of one slip in the Bellman route.
_VALUE_SLIPS = {  # the commoner slips first, for cases where two coincide
    "normalised": "off by a factor (1−γ): the value gap is in unnormalised units, "
                  "V(π) = E[Σ_t γᵗ r(s_t)]",
    "divided": "off by a factor 1/(1−γ): did you divide by (1−γ) on top of summing the discounted series?",
    "start0": "your values start every trajectory in state 0: V(π) averages V^π(s) over the start "
              "distribution p0 (mdp.initial)",
    "uniform": "you averaged V^π(s) uniformly over states: weight them by p0 (mdp.initial)",
    "transposed": "transposed P: the Bellman equation is V^π = r + γ P_π V^π with P_π(s, s′) = "
                  "Σ_a π(a|s) P(s′|s, a), rows indexed by the current state s (mdp.policy_transitions)",
    "from_t1": "the reward of step t = 0 is missing: V^π(s) = r(s) + γ Σ_s′ P_π(s, s′) V^π(s′)",
}


def _judge_gap(case: Case, out: Any) -> Optional[str]:
    mdp, policy, reference = case.args
    theta = case.kwargs["theta"]
    gap = float(_GAP.expected(case))

    def mutants():
        v_pol = {k: float(theta @ (mdp.features.T @ d)) for k, d in state_mutants(mdp, policy)}
        v_ref = {k: float(theta @ (mdp.features.T @ d)) for k, d in state_mutants(mdp, reference)}
        v_pol["exact"], v_ref["exact"] = gap_parts(mdp, policy, theta), gap_parts(mdp, reference, theta)
        vp, vr = v_pol["exact"], v_ref["exact"]
        out = [("wrong sign: the gap is V(reference) − V(policy), positive when the policy is worse", -gap)]
        # Slips in evaluating both policies: p0 . V with V from the wrong equation or the wrong start.
        out += [(_VALUE_SLIPS[k], v_ref[k] - v_pol[k]) for k in _VALUE_SLIPS]
        out += [
            ("you returned V(reference) alone: subtract V(policy)", vr),
            ("you returned V(policy) alone: the gap is V(reference) − V(policy)", vp),
        ]
        return [(m, np.float64(x)) for m, x in out]

    # The scale of either value (|V| <= max|r| / (1 - gamma)), hence of the gap.
    return judge_numeric(out, np.float64(gap), shape=(), what="the value gap", scale=value_scale(mdp, theta),
                         mutants=lambda: case.memo("gap_mutants", mutants), locate=lambda arr: relative_error(arr, gap))


def _gap_cases(rng) -> list:
    out = []
    for i in range(5):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=bool(i % 2))
        ref = random_policy(rng, mdp, stochastic=not bool(i % 2))
        theta = rng.normal(size=mdp.n_features)
        out.append(Case((mdp, pol, ref), {"theta": theta},
                        label=case_label(mdp, extra=("stochastic" if i % 2 else "deterministic") + " policy, "
                                     + ("deterministic" if i % 2 else "stochastic") + " reference")))
    return out


def _gap_optimal_cases(rng) -> list:
    out = []
    for gamma in (0.0, 0.99, None):
        mdp = random_mdp(rng, gamma=gamma)
        theta = rng.normal(size=mdp.n_features)
        ref = irl_lab.optimal_policy(mdp, theta=theta)
        pol = random_policy(rng, mdp, stochastic=True)
        out.append(Case((mdp, pol, ref), {"theta": theta}, label=case_label(mdp, extra="reference = the optimal policy")))
    mdp = random_mdp(rng, S=1, A=3)
    out.append(Case((mdp, random_policy(rng, mdp, True), random_policy(rng, mdp, False)),
                    {"theta": rng.normal(size=mdp.n_features)}, label=case_label(mdp, extra="a single state")))
    return out


def _gap_visible() -> list:
    road = example_road()
    theta = np.array([0.0, 1.0])
    rng = visible_rng("value_gap")
    m1 = random_mdp(rng)
    return [
        Case((road, np.array([1, 1, 1, 1]), np.array([0, 0, 0, 0])), {"theta": theta},
             label="the example road: always brake, against always drive on"),
        Case((road, np.full((4, 2), 0.5), np.array([0, 0, 0, 0])), {"theta": theta},
             label="the example road: a coin flip, against always drive on"),
        Case((m1, random_policy(rng, m1, True), random_policy(rng, m1, False)),
             {"theta": rng.normal(size=m1.n_features)}, label=case_label(m1)),
    ]


_GAP = GradedFunction(
    name="value_gap",
    reference=irl_lab.value_gap,
    checks=(
        Check("random MDPs and policies", 2, _gap_cases),
        Check("optimal references and edge cases", 1, _gap_optimal_cases),
    ),
    visible=_gap_visible,
    judge=_judge_gap,
    # Everything that evaluates a policy in one call: here the point is the Bellman solve.
    forbidden=("irl_lab.metrics.value_gap", "irl_lab.metrics.expected_value_difference",
               "irl_lab.occupancy.policy_value", "irl_lab.occupancy.feature_expectations",
               "irl_lab.occupancy.occupancy_measure", "irl_lab.occupancy.state_occupancy",
               "irl_lab.planning.state_values", "irl_lab.planning.PolicyEvaluator"),
    allowed="mdp.policy_transitions, irl_lab.as_stochastic_policy, np.linalg.solve",
    allow=("as_stochastic_policy",),
)

EXERCISE = Exercise(
    name="01_imitation_learning",
    title="Behaviour cloning, DAgger and the value gap",
    chapter="../book/01_imitation_learning.md",
    functions=(_BC, _DAGGER, _GAP),
    context=("optimal_policy", "sample_trajectories", "worlds"),
    # optimal_policy is not shared: on a one-action MDP it evaluates a policy (value_gap's answer).
    shared=("irl_lab._validation", "sample_trajectories", "worlds"),
)
