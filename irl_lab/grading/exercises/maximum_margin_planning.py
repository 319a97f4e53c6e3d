"""Checks of exercise 6 (maximum margin planning): the Hamming loss, loss-augmented planning and
one subgradient of the MMP objective.

Graded functions (the student versions need only the arguments shown):

* ``hamming_loss(mdp, expert_policy)``: the (S, A) loss with the reference's
  defaults (all states, ``merge_equivalent=False``): ``1[a != pi_E(s)]`` for a
  deterministic expert, ``1 - pi_E(a|s)`` for a stochastic one.
* ``loss_augmented_policy(mdp, loss, *, theta)``: *an* optimal deterministic
  policy for the reward ``theta . phi(s) + l(s, a)``. Any optimal policy is
  accepted: it is judged by Bellman optimality against the reference's Q-values
  (the hidden cases have a clear best action in every state, so this is the
  reference's policy in practice).
* ``mmp_subgradient(theta, demonstrations, *, lam)``: ``lam theta + 1/D sum_d
  beta_d F_d (eta_tilde_d - eta_d)`` with ``eta_tilde_d`` the occupancy of the
  loss-augmented optimal policy (the lecture's eq. 41 with eq. 40's placement
  of ``lam``; see :mod:`irl_lab.max_margin_planning`). Demonstrations arrive as a list of
  :class:`irl_lab.Demonstration`.

Tolerances: everything here is exact (a policy, an occupancy from one linear
solve, sums), so ``RTOL`` of the scale, as in :mod:`.checks`. Optimality of a
policy allows ``1e-7`` of ``max|Q|``; the hidden cases keep every state's best
action ahead of the next by more than ``1e-4`` of it, so that a planner stopped
early (value iteration to ``1e-8``) still picks it, and the subgradient is
unique (no tie between loss-augmented optimal policies).
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

import irl_lab
from irl_lab import MDP, Demonstration

from ..framework import (Case, Check, Exercise, GradedFunction, case_label, enough_cases, judge_numeric, policy_cases,
                         random_mdp, random_policy, visible_rng)
from ._common import absorbing_mdp, feature_label, int_vector, sa_labels

OPT_TOL = 1e-7   # Bellman optimality of a policy, relative to max(1, max|Q|)
GAP_MIN = 1e-4   # hidden cases: best action ahead of the next by this much, same units


def _q_star(mdp: MDP, R: np.ndarray) -> np.ndarray:
    """Q* of the (S, A) reward R, by policy iteration (exact) and one backup."""
    pol = irl_lab.optimal_policy(mdp, reward=R)
    V = irl_lab.state_values(mdp, pol, reward=R)
    return irl_lab.q_values(mdp, V, reward=R)


def _augmented(mdp: MDP, theta: np.ndarray, loss: np.ndarray, sign: float = 1.0) -> np.ndarray:
    return (mdp.features @ theta)[:, None] + sign * loss


def _clear_gaps(Q: np.ndarray) -> bool:
    """Every state has a best action ahead of the runner-up by GAP_MIN of the scale."""
    if Q.shape[1] < 2:
        return True
    top2 = np.sort(Q, axis=1)[:, -2:]
    return bool(np.min(top2[:, 1] - top2[:, 0]) > GAP_MIN * max(1.0, float(np.abs(Q).max())))


def _optimal(Q: np.ndarray, pol: np.ndarray) -> np.ndarray:
    """Boolean (S,): is pol(s) optimal in s for these Q-values?"""
    tol = OPT_TOL * max(1.0, float(np.abs(Q).max()))
    return Q[np.arange(len(pol)), pol] >= Q.max(axis=1) - tol


# ---------------------------------------------------------------------------
# hamming_loss
# ---------------------------------------------------------------------------
def _judge_hamming(case: Case, out: Any) -> Optional[str]:
    mdp, expert = case.args
    S, A = mdp.n_states, mdp.n_actions
    ref = _HAM.expected(case)

    def mutants():
        out = [("inverted: your loss is 1 where the action agrees with the expert; l(s, a) = 1[a ≠ π_E(s)] "
                "is 0 on agreement and 1 on disagreement", 1.0 - ref)]
        if np.ndim(expert) == 2:
            major = np.ones((S, A))
            major[np.arange(S), np.argmax(irl_lab.as_stochastic_policy(mdp, expert), axis=1)] = 0.0
            out.append(("for a stochastic expert the loss is l(s, a) = 1 − π_E(a|s), the probability that "
                        "an action drawn from the expert differs from a; you used its most likely action only",
                        major))
        out.append(("the loss is not normalised by the number of actions: l(s, a) = 1[a ≠ π_E(s)]", ref / A))
        return out

    return judge_numeric(out, ref, shape=(S, A), what="the loss", hints={
        (S,): "one loss per state-action pair: return shape (S, A)",
        (S * A,): "return the (S, A) array, not the flattened vector",
        (A, S): "rows are states and columns actions: shape (S, A)"}, mutants=mutants, labels=sa_labels)


def _terrain() -> MDP:
    """The 2 x 3 grid of the exercise notebook (public): four actions, slip 0.1, a goal corner."""
    from irl_lab import worlds

    phi = np.zeros((2, 3, 2))
    phi[:, :, 0] = 1.0           # every cell costs
    phi[1, 2] = [0.0, 1.0]       # the goal
    return worlds.gridworld(2, 3, features=phi, slip=0.1, gamma=0.9, absorbing=[(1, 2)]).mdp


def _ham_visible() -> list:
    world = _terrain()
    rng = visible_rng("hamming_loss")
    m1 = random_mdp(rng)
    return [
        Case((world, np.array([1, 1, 2, 1, 1, 0])), label="the example grid, a deterministic expert"),
        Case((world, np.full((6, 4), 0.25)), label="the example grid, a uniformly random expert"),
        Case((m1, random_policy(rng, m1, True)), label=case_label(m1, extra="stochastic expert")),
    ]


_HAM = GradedFunction(
    name="hamming_loss",
    reference=irl_lab.hamming_loss,
    checks=(
        Check("deterministic experts", 2, lambda rng: policy_cases(rng, 4, stochastic=False)),
        Check("stochastic experts", 1, lambda rng: policy_cases(rng, 3, stochastic=True)),
    ),
    visible=_ham_visible,
    judge=_judge_hamming,
    forbidden=("irl_lab.losses.hamming_loss",),
    allowed="numpy, irl_lab.as_stochastic_policy",
    allow=("as_stochastic_policy",),
)


# ---------------------------------------------------------------------------
# loss_augmented_policy
# ---------------------------------------------------------------------------
def _judge_lap(case: Case, out: Any) -> Optional[str]:
    mdp, loss = case.args
    theta = case.kwargs["theta"]
    S, A = mdp.n_states, mdp.n_actions
    pol, msg = int_vector(out, S, A, "the policy")
    if msg:
        return msg
    Q = case.memo("Q", lambda: _q_star(mdp, _augmented(mdp, theta, loss)))

    def optimal(p: np.ndarray) -> bool:
        return bool(_optimal(Q, p).all())

    def mutants():
        R_plain = _augmented(mdp, theta, np.zeros_like(loss))
        return [
            ("that is plain planning for θ·φ(s): loss-augmented planning adds the loss to the reward, "
             "R(s, a) = θ·φ(s) + l(s, a)", irl_lab.optimal_policy(mdp, reward=R_plain)),
            ("you subtracted the loss: the most violating policy maximises θ·φ(s) + l(s, a), the reward "
             "plus the margin it demands", irl_lab.optimal_policy(mdp, reward=_augmented(mdp, theta, loss, -1.0))),
            ("you planned for the loss alone: the augmented reward is θ·φ(s) + l(s, a)",
             irl_lab.optimal_policy(mdp, reward=np.asarray(loss, dtype=float))),
            ("you maximised the immediate reward θ·φ(s) + l(s, a) only; plan for the discounted sum "
             "(value or policy iteration with γ)", np.argmax(_augmented(mdp, theta, loss), axis=1)),
        ]

    def match(p: np.ndarray, m: np.ndarray) -> bool:
        return bool(np.array_equal(p, m)) and not optimal(m)

    def plain_or_subtracted(p: np.ndarray) -> Optional[str]:
        # Where the expert is already optimal for θ alone, subtracting its loss changes nothing:
        # the two mistakes give the same policy, so name both rather than guess.
        (_, plain), (_, minus) = case.memo("lap_mutants", mutants)[:2]
        if match(p, plain) and match(p, minus):
            return ("that is plain planning for θ·φ(s), or you subtracted the loss (on this case both give "
                    "this policy): loss-augmented planning adds the loss to the reward, R(s, a) = θ·φ(s) + l(s, a)")
        return None

    def not_optimal(p: np.ndarray) -> str:
        ok = _optimal(Q, p)
        s = int(np.flatnonzero(~ok)[0])
        return (f"not optimal for the loss-augmented reward at state {s} ({int((~ok).sum())} of {S} states): "
                f"another action there has a higher Q-value")

    return judge_numeric(pol, accept=optimal, before=(plain_or_subtracted,),
                         mutants=lambda: case.memo("lap_mutants", mutants), match=match, locate=not_optimal)


def _lap_case(rng, mdp: MDP, loss_kind: str):
    theta = rng.normal(size=mdp.n_features)
    if loss_kind == "hamming":
        expert = rng.integers(0, mdp.n_actions, size=mdp.n_states)
        loss = np.ones((mdp.n_states, mdp.n_actions))
        loss[np.arange(mdp.n_states), expert] = 0.0
    else:
        loss = rng.uniform(0.0, 2.0, size=(mdp.n_states, mdp.n_actions)) * (rng.random((mdp.n_states, mdp.n_actions)) < 0.7)
    return theta, loss


def _lap_cases(rng, loss_kind: str, n: int) -> list:
    out = []
    for _ in range(200):
        if len(out) == n:
            break
        mdp = random_mdp(rng)
        theta, loss = _lap_case(rng, mdp, loss_kind)
        Q = _q_star(mdp, _augmented(mdp, theta, loss))
        if not _clear_gaps(Q):
            continue
        # Forgetting the loss, or subtracting it, must give a non-optimal policy here.
        plain = irl_lab.optimal_policy(mdp, theta=theta)
        minus = irl_lab.optimal_policy(mdp, reward=_augmented(mdp, theta, loss, -1.0))
        if _optimal(Q, plain).all() or _optimal(Q, minus).all():
            continue
        what = "the Hamming loss of a random expert" if loss_kind == "hamming" else "a random non-negative loss"
        out.append(Case((mdp, loss), {"theta": theta}, label=case_label(mdp, extra=what)))
    return enough_cases(out, n)


def _lap_edge_cases(rng) -> list:
    out = []
    specs = [("myopic", lambda: random_mdp(rng, gamma=0.0)),
             ("a single action", lambda: random_mdp(rng, A=1)),
             ("zero loss (plain planning)", lambda: random_mdp(rng)),
             ("an absorbing state", lambda: absorbing_mdp(rng, 0.99))]
    for what, make in specs:
        for _ in range(100):
            mdp = make()
            theta, loss = _lap_case(rng, mdp, "hamming")
            if what.startswith("zero"):
                loss = np.zeros_like(loss)
            if what.startswith("an absorbing"):
                loss[-1] = 0.0  # every action of the absorbing state is the same: no margin there
            Q = _q_star(mdp, _augmented(mdp, theta, loss))
            if what.startswith("an absorbing"):
                Q = Q[:-1]
            if _clear_gaps(Q):
                out.append(Case((mdp, loss), {"theta": theta}, label=case_label(mdp, extra=what)))
                break
    return enough_cases(out, 4)


def _lap_visible() -> list:
    world = _terrain()
    expert = np.array([1, 1, 2, 1, 1, 0])
    ham = np.ones((6, 4))
    ham[np.arange(6), expert] = 0.0
    ham[5] = 0.0
    rng = visible_rng("loss_augmented_policy")
    for _ in range(200):  # a case on which forgetting and subtracting the loss are told apart
        m1 = random_mdp(rng)
        t1, l1 = _lap_case(rng, m1, "hamming")
        Q = _q_star(m1, _augmented(m1, t1, l1))
        plain = irl_lab.optimal_policy(m1, theta=t1)
        minus = irl_lab.optimal_policy(m1, reward=_augmented(m1, t1, l1, -1.0))
        if (_clear_gaps(Q) and not _optimal(Q, plain).all() and not _optimal(Q, minus).all()
                and not np.array_equal(plain, minus)):
            break
    return [
        Case((world, ham), {"theta": np.array([-0.1, 1.0])}, label="the example grid, the expert's Hamming loss"),
        Case((world, np.zeros((6, 4))), {"theta": np.array([-0.1, 1.0])}, label="the example grid, zero loss"),
        Case((m1, l1), {"theta": t1}, label=case_label(m1, extra="the Hamming loss of a random expert")),
    ]


_LAP = GradedFunction(
    name="loss_augmented_policy",
    reference=irl_lab.loss_augmented_policy,
    checks=(
        Check("the Hamming loss of a random expert", 2, lambda rng: _lap_cases(rng, "hamming", 4)),
        Check("other non-negative losses", 1, lambda rng: _lap_cases(rng, "random", 3)),
        Check("edge cases", 1, _lap_edge_cases),
    ),
    visible=_lap_visible,
    judge=_judge_lap,
    # loss_augmented_planning is the same plan with its occupancy (its helpers are derived).
    forbidden=("irl_lab.max_margin_planning.loss_augmented_policy", "irl_lab.max_margin_planning.loss_augmented_planning"),
    allowed="irl_lab.optimal_policy, irl_lab.policy_iteration, irl_lab.value_iteration (with a reward= "
            "of shape (S, A))",
    allow=("optimal_policy", "policy_iteration", "value_iteration"),
    # The exercise is to call a planner on the augmented reward: the planners are shared.
    shared=("optimal_policy", "policy_iteration", "value_iteration"),
)


# ---------------------------------------------------------------------------
# mmp_subgradient
# ---------------------------------------------------------------------------
def _plan_eta(d: Demonstration, R: np.ndarray) -> np.ndarray:
    return irl_lab.occupancy_measure(d.mdp, irl_lab.optimal_policy(d.mdp, reward=R))


def _judge_subgradient(case: Case, out: Any) -> Optional[str]:
    theta, demos = case.args
    lam = case.kwargs["lam"]
    k = theta.shape[0]
    ref = np.asarray(_SUB.expected(case), dtype=float)

    def mutants():
        D = len(demos)

        def term(etas, weights=True):
            return sum((d.weight if weights else 1.0) * (d.mdp.features.T @ (e - d.eta).sum(axis=1))
                       for d, e in zip(demos, etas))

        aug = [_plan_eta(d, _augmented(d.mdp, theta, d.loss)) for d in demos]
        plain = [_plan_eta(d, _augmented(d.mdp, theta, np.zeros_like(d.loss))) for d in demos]
        minus = [_plan_eta(d, _augmented(d.mdp, theta, d.loss, -1.0)) for d in demos]
        data = term(aug) / D
        out = [
            ("wrong sign of the data term: the subgradient of max_η (θᵀF + lᵀ)η − θᵀF η_d is "
             "F(η̃ − η_d), the loss-augmented optimum minus the expert", lam * theta - data),
            ("η̃ must be the occupancy of the loss-augmented optimal policy, planned for θ·φ(s) + l(s, a); "
             "you planned for θ·φ(s) alone (plain RL)", lam * theta + term(plain) / D),
            ("the loss was subtracted when planning η̃: the augmented reward is θ·φ(s) + l(s, a)",
             lam * theta + term(minus) / D),
            ("the data term vanished: you used the expert's occupancy η_d in place of the loss-augmented "
             "optimum η̃", lam * theta),
            ("the regulariser is missing: the gradient of (λ/2)‖θ‖² is λθ", data),
            ("λ is in the wrong place: the objective is (λ/2)‖θ‖² + (1/D) Σ_d β_d [...], so the "
             "subgradient is λθ + (1/D) Σ_d β_d F_d(η̃_d − η_d), not θ + λ (...)", theta + lam * data),
            ("the gradient of (λ/2)‖θ‖² is λθ, not 2λθ", 2 * lam * theta + data),
            ("the gradient of (λ/2)‖θ‖² is λθ, not λθ/2", 0.5 * lam * theta + data),
        ]
        if D > 1:
            out.append(("average over the demonstrations: the data term has a factor 1/D", lam * theta + D * data))
        if any(d.weight != 1.0 for d in demos):
            out.append(("each demonstration's term is weighted by its β_d (Demonstration.weight)",
                        lam * theta + term(aug, weights=False) / D))
        return out

    return judge_numeric(out, ref, shape=(k,), what="the subgradient",
                         hints={(k, 1): "return a vector of shape (k,), not a column"},
                         scale=max(1.0, float(np.abs(ref).max()), float(np.abs(lam * theta).max())),
                         mutants=lambda: case.memo("sub_mutants", mutants), labels=feature_label)


def _demo_ok(d: Demonstration, theta: np.ndarray) -> bool:
    """A clear loss-augmented optimum (a unique subgradient) that plain planning would miss."""
    Q = _q_star(d.mdp, _augmented(d.mdp, theta, d.loss))
    if not _clear_gaps(Q):
        return False
    plain = irl_lab.optimal_policy(d.mdp, theta=theta)
    return not _optimal(Q, plain).all()


def _expert_demo(rng, k: int, *, from_trajectories: bool = False, weight: float = 1.0) -> Demonstration:
    mdp = random_mdp(rng, S=int(rng.integers(4, 8)), A=int(rng.integers(2, 4)), k=k)
    expert = irl_lab.optimal_policy(mdp, theta=rng.normal(size=k))
    if from_trajectories:
        tr = irl_lab.sample_trajectories(mdp, expert, int(rng.integers(5, 10)), 60, rng)
        return Demonstration.from_trajectories(mdp, tr, weight=weight)
    return Demonstration.from_policy(mdp, expert, weight=weight)


def _sub_cases(rng, n_demos: int, n: int) -> list:
    out = []
    for _ in range(200):
        if len(out) == n:
            break
        k = int(rng.integers(2, 5))
        weighted = n_demos > 1
        demos = [_expert_demo(rng, k, weight=float(rng.uniform(0.5, 2.0)) if weighted else 1.0)
                 for _ in range(n_demos)]
        theta = rng.normal(size=k)
        lam = float(np.exp(rng.uniform(np.log(0.01), np.log(1.0))))
        if not all(_demo_ok(d, theta) for d in demos):
            continue
        what = "one demonstration" if n_demos == 1 else f"{n_demos} weighted demonstrations in different MDPs"
        out.append(Case((theta, demos), {"lam": lam}, label=f"k={k}, {what}, λ={lam:.3g}"))
    return enough_cases(out, n)


def _sub_edge_cases(rng) -> list:
    out = []
    for what in ("λ = 0", "a demonstration from trajectories (empirical η)", "a large θ"):
        for _ in range(200):
            k = int(rng.integers(2, 5))
            d = _expert_demo(rng, k, from_trajectories=what.startswith("a demonstration"))
            theta = rng.normal(size=k) * (20.0 if what == "a large θ" else 1.0)
            lam = 0.0 if what == "λ = 0" else float(rng.uniform(0.05, 0.5))
            Q = _q_star(d.mdp, _augmented(d.mdp, theta, d.loss))
            if _clear_gaps(Q):
                out.append(Case((theta, [d]), {"lam": lam}, label=f"k={k}, {what}" + (f", λ={lam:.3g}" if lam else "")))
                break
    return enough_cases(out, 3)


def _sub_visible() -> list:
    world = _terrain()
    expert = np.array([1, 1, 2, 1, 1, 0])
    d = Demonstration.from_policy(world, expert)
    rng = visible_rng("mmp_subgradient")
    cases = _sub_cases(rng, 1, 1) + _sub_cases(rng, 2, 1)
    return [Case((np.array([-0.1, 1.0]), [d]), {"lam": 0.1}, label="the example grid, one demonstration, λ=0.1")] + cases


_SUB = GradedFunction(
    name="mmp_subgradient",
    reference=irl_lab.mmp_subgradient,
    checks=(
        Check("one demonstration", 2, lambda rng: _sub_cases(rng, 1, 4)),
        Check("several weighted demonstrations", 2, lambda rng: _sub_cases(rng, 2, 3)),
        Check("edge cases", 1, _sub_edge_cases),
    ),
    visible=_sub_visible,
    judge=_judge_subgradient,
    # The objective would give the subgradient by finite differences, mmp by one step.
    forbidden=("irl_lab.max_margin_planning.mmp_subgradient", "irl_lab.max_margin_planning.mmp_subgradient_step",
               "irl_lab.max_margin_planning.mmp_objective", "irl_lab.max_margin_planning.mmp",
               # Demonstration's constructors compute a Hamming loss (hamming_loss's reference).
               "Demonstration.from_policy", "Demonstration.from_trajectories"),
    allowed="irl_lab.loss_augmented_policy (graded with it in place of yours), irl_lab.occupancy_measure, "
            "and a demonstration's .mdp, .eta, .loss, .weight, .mu",
    allow=("occupancy_measure", "Demonstration"),
    # A subgradient is naturally written with a planner on the augmented reward (the context's
    # optimal_policy) rather than through loss_augmented_policy: the planners are shared here too.
    shared=("occupancy_measure", "Demonstration", "optimal_policy", "policy_iteration", "value_iteration"),
    uses=("loss_augmented_policy",),
)

EXERCISE = Exercise(
    name="06_maximum_margin_planning",
    title="Maximum margin planning: the Hamming loss, loss-augmented planning, the subgradient",
    chapter="../book/06_structured_margins.md",
    functions=(_HAM, _LAP, _SUB),
    context=("optimal_policy", "value_iteration", "Demonstration", "worlds"),
)
