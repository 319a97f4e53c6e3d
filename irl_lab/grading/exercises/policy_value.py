"""Exercise 2 (chapter 2): occupancy measure, feature expectations, policy value.

The flow-equation mutants it diagnoses with (:func:`._common.state_mutants`) are shared
with other exercises.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

import irl_lab
from irl_lab import MDP, Trajectories

from ..framework import (RTOL, Case, Check, Exercise, GradedFunction, answer_scale, case_label, judge_numeric,
                         policy_cases, random_mdp, random_policy, relative_error, visible_rng)
from ._common import absorbing_mdp, dense_flow, feature_label, sa_labels, state_mutants, value_scale


def _flow_message(kind: str, what: str, mdp: MDP) -> str:
    g = mdp.gamma
    return {
        "start0": f"{what} starts every trajectory in state 0; the start state is drawn from p0 (mdp.initial)",
        "uniform": f"{what} ignores p0: it matches a uniform start distribution; use mdp.initial",
        "transposed": (f"transposed P: you solved d = p0 + γ P_π d, but mass flows along P(s′|s,a), "
                       f"so the flow equation is d = p0 + γ P_πᵀ d"),
        "from_t1": f"{what} misses the t = 0 term: s_0 ~ p0 counts with weight γ⁰ = 1",
        "normalised": (f"off by a factor (1−γ): you returned the normalised {what} (mass 1); this "
                       f"function returns the unnormalised one, whose mass is 1/(1−γ) = {1 / (1 - g):.4g} "
                       f"here — drop the factor (1−γ)"),
        "divided": (f"off by a factor 1/(1−γ): your {what} is (1−γ)⁻¹ times too large — "
                    f"did you divide by (1−γ) on top of summing the discounted series?"),
    }[kind]


def _judge_occupancy(case: Case, out: Any) -> Optional[str]:
    mdp, policy = case.args
    S, A, g = mdp.n_states, mdp.n_actions, mdp.gamma
    eta = _OCC.expected(case)

    def mutants():
        pi = irl_lab.as_stochastic_policy(mdp, policy)
        out = [(_flow_message(kind, "η", mdp), d[:, None] * pi) for kind, d in state_mutants(mdp, policy)]
        d = dense_flow(mdp, policy)
        out.append(("η(s, a) must be d(s)·π(a|s): you did not multiply the state occupancy by the policy",
                    np.repeat(d[:, None], A, axis=1)))
        out.append(("η(s, a) = d(s)/|A| ignores the policy: weight each action by π(a|s)",
                    np.repeat(d[:, None] / A, A, axis=1)))
        return out

    def not_an_occupancy(arr: np.ndarray) -> Optional[str]:
        neg = arr < -RTOL * answer_scale(eta)
        if neg.any():
            s, a = (int(i) for i in np.argwhere(neg)[0])
            return f"η has a negative entry at state {s}, action {a}; an occupancy measure is never negative"
        mass, want = float(arr.sum()), 1.0 / (1.0 - g)
        if abs(mass - want) > 1e-6 * want:
            return (f"total mass {mass:.6g}, but an occupancy measure sums to 1/(1−γ) = {want:.6g} "
                    f"for γ = {g:.3g} (did you truncate the discounted sum, or mis-scale it?)")
        pi = irl_lab.as_stochastic_policy(mdp, policy)
        d = arr.sum(axis=1)
        for s in range(S):
            if d[s] > 1e-9 and not np.allclose(arr[s] / d[s], pi[s], rtol=1e-5, atol=1e-8):
                return f"η(s, ·) is not proportional to π(·|s) at state {s}: η(s, a) must be d(s)·π(a|s)"
        return None

    return judge_numeric(out, eta, shape=(S, A), what="η", hints={
        (S,): "that is the state occupancy d(s); η is over state-action pairs, η(s, a) = d(s)·π(a|s)",
        (S * A,): "return the (S, A) array, not the flattened vector",
        (A, S): "rows are states and columns actions: return shape (S, A)",
    }, mutants=lambda: case.memo("occ_mutants", mutants), after=(not_an_occupancy,), labels=sa_labels)


def _edge_cases(rng) -> list:
    """γ = 0, an absorbing state with γ = 0.99, one action, one state, and a random MDP (with labels)."""
    cases = []
    m = random_mdp(rng, gamma=0.0)
    cases.append((m, random_policy(rng, m, True), ""))
    m = absorbing_mdp(rng, 0.99)
    cases.append((m, random_policy(rng, m, True), "an absorbing state"))
    m = random_mdp(rng, A=1)
    cases.append((m, np.zeros(m.n_states, dtype=int), "a single action"))
    m = random_mdp(rng, S=1, A=3)
    cases.append((m, random_policy(rng, m, True), "a single state"))
    m = random_mdp(rng)
    cases.append((m, random_policy(rng, m, False), ""))
    return cases


def _occ_edge_cases(rng) -> list:
    return [Case((m, p), label=case_label(m, p, x)) for m, p, x in _edge_cases(rng)]


def _example_mdp() -> MDP:
    """The 3-state example of the exercise notebook (public)."""
    P = np.zeros((3, 2, 3))
    P[0, 0] = [0.9, 0.1, 0.0]  # action 0: mostly stay
    P[0, 1] = [0.1, 0.8, 0.1]  # action 1: move right
    P[1, 0] = [0.1, 0.9, 0.0]
    P[1, 1] = [0.0, 0.1, 0.9]
    P[2, 0] = [0.0, 0.0, 1.0]
    P[2, 1] = [0.0, 0.0, 1.0]
    features = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    return MDP(P, features, 0.9, np.array([0.6, 0.4, 0.0]))


def _occ_visible() -> list:
    ex = _example_mdp()
    rng = visible_rng("occupancy_measure")
    m1 = random_mdp(rng)
    p1 = random_policy(rng, m1, True)
    return [
        Case((ex, np.array([1, 1, 0])), label="the example MDP, policy [1, 1, 0]"),
        Case((ex, np.array([[0.5, 0.5], [0.2, 0.8], [1.0, 0.0]])), label="the example MDP, a stochastic policy"),
        Case((m1, p1), label=case_label(m1, p1)),
    ]


_OCC = GradedFunction(
    name="occupancy_measure",
    reference=irl_lab.occupancy_measure,
    checks=(
        Check("deterministic policies", 2, lambda rng: policy_cases(rng, 4, stochastic=False)),
        Check("stochastic policies", 2, lambda rng: policy_cases(rng, 4, stochastic=True)),
        Check("edge cases", 1, _occ_edge_cases),
    ),
    visible=_occ_visible,
    judge=_judge_occupancy,
    # The flow-equation solvers: anything that hands over d or η directly.
    # The flow-equation solvers, and policy evaluation (unit rewards give d state by state).
    forbidden=(
        "irl_lab.occupancy.occupancy_measure",
        "irl_lab.occupancy.state_occupancy",
        "irl_lab.planning.PolicyEvaluator",
        "irl_lab.planning.state_values",
    ),
    allowed="mdp.P, mdp.policy_transitions, irl_lab.as_stochastic_policy",
    allow=("as_stochastic_policy",),
)


# -- feature expectations ----------------------------------------------------------
def _judge_mu(case: Case, out: Any) -> Optional[str]:
    mdp, policy = case.args
    S, A, k, g = mdp.n_states, mdp.n_actions, mdp.n_features, mdp.gamma
    mu = _MU.expected(case)
    phi = mdp.features

    def mutants():
        pi = irl_lab.as_stochastic_policy(mdp, policy)
        d = dense_flow(mdp, policy)
        eta = (d[:, None] * pi).ravel()
        j = np.arange(S * A)
        # This exercise's own mistakes first: they win when a case cannot tell two apart.
        # F with columns in the wrong order: np.tile pairs column j with state j mod S.
        out = [("your F pairs columns with the wrong states: column s·A + a of F must be φ(s) "
                "(np.repeat, not np.tile, or use mdp.F)", phi[j % S].T @ eta)]
        # η flattened column-major: entry j taken from η[j mod S, j // S].
        eta_T = (d[:, None] * pi).T.ravel()
        out.append(("η was flattened in the wrong order: η.ravel() (row-major) matches mdp.F's "
                    "column s·A + a", phi[j // A].T @ eta_T))
        out.append(("μ ignores the dynamics: it equals Σ_s p0(s) φ(s) / (1−γ), as if the agent never "
                    "moved from its start state", phi.T @ mdp.initial / (1 - g)))
        out += [(_flow_message(kind, "μ", mdp), phi.T @ dm) for kind, dm in state_mutants(mdp, policy)]
        return out

    return judge_numeric(out, mu, shape=(k,), what="μ", hints={
        (k, 1): "return a vector of shape (k,), not a column",
        (S, A): "that looks like η; μ = F η is a vector over features",
        (S,): "μ has one entry per feature (k of them), not per state",
    }, mutants=lambda: case.memo("mu_mutants", mutants), labels=feature_label)


def _mu_edge_cases(rng) -> list:
    cases = [Case((m, p), label=case_label(m, p, x)) for m, p, x in _edge_cases(rng)]
    m = random_mdp(rng, features="onehot")
    p = random_policy(rng, m, True)
    cases.append(Case((m, p), label=case_label(m, p, "indicator features")))
    return cases


def _mu_visible() -> list:
    ex = _example_mdp()
    rng = visible_rng("feature_expectations")
    m1 = random_mdp(rng)
    p1 = random_policy(rng, m1, False)
    return [
        Case((ex, np.array([1, 1, 0])), label="the example MDP, policy [1, 1, 0]"),
        Case((m1, p1), label=case_label(m1, p1)),
    ]


_MU = GradedFunction(
    name="feature_expectations",
    reference=irl_lab.feature_expectations,
    checks=(
        Check("random MDPs and policies", 2, lambda rng: policy_cases(rng, 5, stochastic="alternate")),
        Check("edge cases", 1, _mu_edge_cases),
    ),
    visible=_mu_visible,
    judge=_judge_mu,
    # policy_value with unit θ's would hand over μ entry by entry.
    forbidden=("irl_lab.occupancy.feature_expectations", "irl_lab.occupancy.policy_value"),
    allowed="irl_lab.occupancy_measure (graded with it in place of yours), mdp.F",
    uses=("occupancy_measure",),
)


# -- empirical feature expectations ----------------------------------------------
def _traj_states(trajectories) -> list:
    if isinstance(trajectories, Trajectories):
        return list(trajectories.states)
    return [np.asarray(s) for s, _ in trajectories]


def _judge_emp(case: Case, out: Any) -> Optional[str]:
    mdp, trajs = case.args
    k, g = mdp.n_features, mdp.gamma
    mu = _EMP.expected(case)
    phi = mdp.features

    def mutants():
        seqs = _traj_states(trajs)
        m = len(seqs)
        undisc = np.mean([phi[s].sum(axis=0) for s in seqs], axis=0)
        late = np.mean([(g ** np.arange(1, len(s) + 1)) @ phi[s] for s in seqs], axis=0)
        tavg = np.mean([phi[s].mean(axis=0) for s in seqs], axis=0)
        first = (g ** np.arange(len(seqs[0]))) @ phi[seqs[0]]
        out = [
            ("not discounted: each step must be weighted by γᵗ (t = 0, 1, ...)", undisc),
            ("off by a factor (1−γ): you returned the normalised estimate; this function "
             "returns the unnormalised one, (1/m) Σ_i Σ_t γᵗ φ(s_t)", mu * (1 - g)),
            ("off by a factor m: divide the sum over demonstrations by their number m", mu * m),
            ("the discount starts one step late: the first state gets weight γ⁰ = 1, not γ", late),
            ("you averaged φ over time steps; μ̂ is a discounted sum over steps, "
             "averaged over demonstrations", tavg),
            ("only the first demonstration was used: average over all of them", first),
        ]
        if isinstance(trajs, Trajectories) and trajs.actions.max() < mdp.n_states:
            acts = list(trajs.actions)
            out.append(("φ must be evaluated at the states s_t, not at the actions a_t",
                        np.mean([(g ** np.arange(len(a))) @ phi[a] for a in acts], axis=0)))
        return out

    return judge_numeric(out, mu, shape=(k,), what="μ̂", hints={(k, 1): "return a vector of shape (k,), not a column"},
                         mutants=lambda: case.memo("emp_mutants", mutants), labels=feature_label)


def _emp_cases(rng) -> list:
    out = []
    for _ in range(4):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=True)
        n, H = int(rng.integers(3, 11)), int(rng.integers(5, 21))
        tr = irl_lab.sample_trajectories(mdp, pol, n, H, rng)
        out.append(Case((mdp, tr), label=case_label(mdp, extra=f"{n} demonstrations of {H} steps")))
    return out


def _emp_ragged_cases(rng) -> list:
    out = []
    for _ in range(3):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=True)
        n = int(rng.integers(3, 8))
        lengths = rng.integers(1, 16, size=n)
        lengths[0] = 1  # a one-step demonstration
        pairs = []
        for H in lengths:
            tr = irl_lab.sample_trajectories(mdp, pol, 1, int(H), rng)
            pairs.append((tr.states[0], tr.actions[0]))
        out.append(Case((mdp, pairs), label=case_label(mdp, extra=f"{n} demonstrations of lengths 1 to {lengths.max()}")))
    return out


def _emp_visible() -> list:
    ex = _example_mdp()
    states = np.array([[0, 1, 2, 2], [1, 2, 2, 2]])
    actions = np.array([[1, 1, 0, 0], [1, 0, 0, 0]])
    rng = visible_rng("empirical_feature_expectations")
    m1 = random_mdp(rng)
    tr = irl_lab.sample_trajectories(m1, random_policy(rng, m1, True), 5, 8, rng)
    return [
        Case((ex, Trajectories(states, actions)), label="the example MDP, two demonstrations"),
        Case((ex, [(np.array([0, 0, 1]), np.array([0, 1, 1])), (np.array([2]), np.array([0]))]),
             label="the example MDP, demonstrations of lengths 3 and 1"),
        Case((m1, tr), label=case_label(m1, extra="5 demonstrations of 8 steps")),
    ]


_EMP = GradedFunction(
    name="empirical_feature_expectations",
    reference=irl_lab.empirical_feature_expectations,
    checks=(
        Check("equal-length demonstrations", 2, _emp_cases),
        Check("demonstrations of different lengths", 1, _emp_ragged_cases),
    ),
    visible=_emp_visible,
    judge=_judge_emp,
    # discounted_returns with theta = e_j returns the j-th component of the estimate.
    # Demonstration.from_trajectories(...).mu is the same estimate.
    forbidden=("irl_lab.demos.empirical_feature_expectations", "irl_lab.demos.discounted_returns",
               "Demonstration"),
    allowed="numpy, irl_lab.Trajectories",
    allow=("Trajectories",),
)


# -- policy value ------------------------------------------------------------------
def _judge_value(case: Case, out: Any) -> Optional[str]:
    mdp, policy = case.args
    theta = case.kwargs["theta"]
    v = float(_VALUE.expected(case))

    def mutants():
        out = [(_flow_message(kind, "V(π)", mdp), float(theta @ (mdp.features.T @ d)))
               for kind, d in state_mutants(mdp, policy)]
        out.insert(0, ("wrong sign: V(π) = +θ·μ(π)", -v))
        return [(m, np.float64(x)) for m, x in out]

    return judge_numeric(out, np.float64(v), shape=(), what="V(π)", scale=value_scale(mdp, theta),
                         mutants=lambda: case.memo("v_mutants", mutants), locate=lambda arr: relative_error(arr, v))


def _value_cases(rng) -> list:
    out = []
    for i in range(5):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=bool(i % 2))
        theta = rng.normal(size=mdp.n_features)
        out.append(Case((mdp, pol), {"theta": theta}, label=case_label(mdp, pol)))
    return out


def _value_edge_cases(rng) -> list:
    cases = []
    for m, p, x in _edge_cases(rng):
        cases.append(Case((m, p), {"theta": rng.normal(size=m.n_features)}, label=case_label(m, p, x)))
    m = random_mdp(rng)
    p = random_policy(rng, m, True)
    # Negative features and weights of mixed sign: V(π) < 0 here.
    theta = -np.abs(rng.normal(size=m.n_features))
    m = MDP(m.P, np.abs(m.features), m.gamma, m.initial)
    cases.append(Case((m, p), {"theta": theta}, label=case_label(m, p, "negative rewards")))
    return cases


def _value_visible() -> list:
    ex = _example_mdp()
    rng = visible_rng("policy_value")
    m1 = random_mdp(rng)
    p1 = random_policy(rng, m1, True)
    return [
        Case((ex, np.array([1, 1, 0])), {"theta": np.array([0.0, 1.0])}, label="the example MDP, reward φ₁ (reach state 2)"),
        Case((ex, np.array([0, 0, 0])), {"theta": np.array([1.0, -1.0])}, label="the example MDP, policy [0, 0, 0]"),
        Case((m1, p1), {"theta": rng.normal(size=m1.n_features)}, label=case_label(m1, p1)),
    ]


_VALUE = GradedFunction(
    name="policy_value",
    reference=irl_lab.policy_value,
    checks=(
        Check("random MDPs and rewards", 2, _value_cases),
        Check("edge cases", 1, _value_edge_cases),
    ),
    visible=_value_visible,
    judge=_judge_value,
    forbidden=("irl_lab.occupancy.policy_value",),
    allowed="irl_lab.feature_expectations and irl_lab.occupancy_measure (graded with them in place of yours), "
            "irl_lab.state_values",
    output="array",
    allow=("state_values",),
    # With unit rewards state_values hands over occupancies: policy_value's sandbox accepts that.
    shared=("state_values", "state_occupancy"),
    uses=("feature_expectations", "occupancy_measure"),
)

EXERCISE = Exercise(
    name="02_policy_value",
    title="Occupancy measures, feature expectations and the policy value",
    chapter="../book/02_policy_value.md",
    functions=(_OCC, _MU, _EMP, _VALUE),
    context=("sample_trajectories", "state_values"),
)
