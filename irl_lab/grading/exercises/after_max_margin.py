"""Exercise 7 (chapter "After max-margin"): soft value iteration, the MaxEnt gradient, an MWAL round.

Graded functions (the student versions need only the arguments shown):

* ``soft_value_iteration(mdp, *, reward, temperature=1.0)``: the soft Bellman
  fixed point, returned as an object with ``values`` (S,), ``q_values`` (S, A)
  and ``policy`` (S, A) (``irl_lab.SoftPlanningResult`` packages it);
* ``maxent_gradient(theta, mdp, mu_expert, temperature=1.0)``: the gradient
  ``(mu_E - mu(pi_theta)) / tau`` of the MaxEnt dual, unnormalised units (the
  library's default), with the reference soft_value_iteration in place of the
  student's while it is graded;
* ``mwal_round(log_weights, mu, mu_expert, *, beta, signs=None)``: one
  multiplicative-weights update of MWAL in log space, judged up to an
  additive constant (the weights it stands for are what matter).

Tolerances: the references are exact to ~1e-10 (Newton's method on the soft
Bellman equation stops at the round-off floor); ``RTOL`` of the scale as
everywhere. A student's plain fixed-point iteration stopped at an update of
1e-10 is within 1e-10 / (1 - gamma) <= 2e-9 of the fixed point here (gamma <= 0.95).
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

import irl_lab
from irl_lab import MDP

from ..framework import (Case, Check, Exercise, GradedFunction, answer_scale, case_label, judge_numeric,
                         locate_mismatch, near, numeric, numeric_parts, random_mdp, random_policy, visible_rng)
from ._common import absorbing_mdp, feature_label, sa_labels


def logsumexp(*args, **kwargs):
    """:func:`scipy.special.logsumexp`, imported on first use: a grader's cold start for
    another exercise never pays scipy.special's import."""
    from scipy.special import logsumexp as lse

    return lse(*args, **kwargs)


SEPARATE = 1e-3  # a diagnosed mistake must move the answer by this much of the scale on a case


def _dense_soft(mdp: MDP, R: np.ndarray, tau: float, *, gamma: Optional[float] = None, scale_out: bool = True,
                hard: bool = False, iters: Optional[int] = None) -> tuple[np.ndarray, np.ndarray]:
    """A dense fixed-point iteration of a (possibly mistaken) soft Bellman equation: (V, Q).

    ``scale_out=False`` drops the factor tau in front of the log-sum-exp (V = LSE(Q / tau));
    ``hard`` takes the max instead; ``gamma`` overrides the discount (0: no look-ahead).
    """
    g = mdp.gamma if gamma is None else gamma
    T = mdp.dense_transitions()
    V = np.zeros(mdp.n_states)
    # The mistaken equation V = LSE(Q / tau) contracts with modulus gamma / tau: cap the sweeps.
    n = iters or (3000 if g > 0 else 1)
    for _ in range(n):
        Q = R + g * T @ V
        if hard:
            V_new = Q.max(axis=1)
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                V_new = (tau if scale_out else 1.0) * logsumexp(Q / tau, axis=1)
        if not np.all(np.isfinite(V_new)):
            break
        done = np.max(np.abs(V_new - V)) < 1e-13 * max(1.0, np.abs(V_new).max())
        V = V_new
        if done:
            break
    return V, R + g * T @ V


def _softmax(Q: np.ndarray, tau: float) -> np.ndarray:
    z = Q / tau
    z = z - z.max(axis=1, keepdims=True)
    p = np.exp(z)
    return p / p.sum(axis=1, keepdims=True)


# ---------------------------------------------------------------------------
# soft_value_iteration
# ---------------------------------------------------------------------------
def _judge_soft_vi(case: Case, out: Any) -> Optional[str]:
    (mdp,) = case.args
    R = case.kwargs["reward"]
    tau = float(case.kwargs.get("temperature", 1.0))
    S, A = mdp.n_states, mdp.n_actions
    ref = _SVI.expected(case)
    parts, msg = numeric_parts(out, ("values", (S,), "values", {(S, A): "values are V(s), one per state; Q is (S, A)"}),
                               ("q_values", (S, A), "q_values"),
                               ("policy", (S, A), "policy", {(S,): "the soft policy is stochastic, shape (S, A)"}))
    if msg:
        return msg
    V, Q, pi = parts

    def mutants():
        out = []
        Vh, Qh = _dense_soft(mdp, R, tau, hard=True)
        out.append(("hard max: that is value iteration; the soft Bellman equation takes "
                    "V(s) = τ log Σ_a exp(Q(s, a)/τ), not max_a Q(s, a)", Vh))
        if tau != 1.0:
            V1, _ = _dense_soft(mdp, R, 1.0)
            out.append((f"wrong temperature: these are the soft values for τ = 1, not τ = {tau:g}; "
                        "use V = τ log Σ_a exp(Q/τ)", V1))
            Vn, _ = _dense_soft(mdp, R, tau, scale_out=False, iters=3000)
            out.append(("the temperature is applied inside only: V = τ log Σ_a exp(Q/τ) needs the factor τ "
                        "in front of the log as well", Vn))
            Vt = tau * logsumexp(_dense_soft(mdp, R, 1.0)[1], axis=1)
            out.append(("wrong temperature: divide Q by τ inside the exponential, V = τ log Σ_a exp(Q/τ)", Vt))
        if mdp.gamma > 0:
            V0, _ = _dense_soft(mdp, R, tau, gamma=0.0)
            out.append(("missing discount/look-ahead: Q(s, a) = r(s, a) + γ Σ_s' P(s'|s, a) V(s'); you used "
                        "the immediate reward only", V0))
        return out

    def policy_mutants():
        out = [("the soft policy is stochastic, π(a|s) = exp((Q(s, a) − V(s))/τ), not the greedy one-hot policy",
                np.eye(A)[np.argmax(ref.q_values, axis=1)])]
        if tau != 1.0:
            out.append(("the policy is π(a|s) = exp((Q(s, a) − V(s))/τ): you left out the temperature",
                        _softmax(ref.q_values, 1.0)))
        return out

    def not_a_distribution(pi: np.ndarray) -> Optional[str]:
        sums = pi.sum(axis=1)
        if np.any(np.abs(sums - 1) > 1e-6):
            s = int(np.argmax(np.abs(sums - 1)))
            return f"the policy's row at state {s} sums to {sums[s]:.6g}, not 1: π(·|s) is a distribution"
        return None

    # The values first, then Q given them, then the policy given both.
    return (judge_numeric(V, ref.values, mutants=lambda: case.memo("svi_mutants", mutants),
                          labels=lambda idx: f"values, state {idx[0]}")
            or judge_numeric(Q, ref.q_values, locate=lambda Q: (
                "q_values disagree with your values: Q(s, a) = r(s, a) + γ Σ_s' P(s'|s, a) V(s') "
                "(" + locate_mismatch(Q, ref.q_values, sa_labels) + ")"))
            or judge_numeric(pi, ref.policy, scale=1.0, mutants=policy_mutants, match=near(1e-6, unless=ref.policy),
                             after=(not_a_distribution,), labels=sa_labels))


def _svi_cases(rng, n: int, temperature: Optional[float]) -> list:
    """Random soft planning problems on which the hard max is a visible mistake.

    At τ = 0.1 the soft values can sit within 1e-7 of the hard ones (every action gap far above
    τ); such a draw would let value iteration pass, so it is drawn again: the hard-max answer
    must be off by SEPARATE of the scale, a thousand times the tolerance.
    """
    out = []
    for _ in range(50 * n):
        if len(out) == n:
            break
        mdp = random_mdp(rng)
        R = rng.normal(size=(mdp.n_states, mdp.n_actions))
        tau = float(rng.choice([0.1, 0.3, 2.0, 5.0])) if temperature is None else temperature
        case = Case((mdp,), {"reward": R, "temperature": tau}, label=case_label(mdp, extra=f"τ={tau:g}"))
        V = _SVI.expected(case).values  # computed once: the judge reads the same memo
        Vh, _ = _dense_soft(mdp, R, tau, hard=True)
        if float(np.abs(Vh - V).max()) <= SEPARATE * answer_scale(V):
            continue
        out.append(case)
    if len(out) < n:
        raise RuntimeError("hidden-case generator found too few soft planning problems")
    return out


def _svi_edge_cases(rng) -> list:
    out = []
    for what, make, tau in [("γ = 0", lambda: random_mdp(rng, gamma=0.0), 1.0),
                            ("a single action", lambda: random_mdp(rng, A=1), 0.5),
                            ("an absorbing state, γ = 0.95", lambda: absorbing_mdp(rng, 0.95), 1.0),
                            ("a small temperature τ = 0.01", lambda: random_mdp(rng), 0.01)]:
        mdp = make()
        R = rng.normal(size=(mdp.n_states, mdp.n_actions))
        out.append(Case((mdp,), {"reward": R, "temperature": tau}, label=case_label(mdp, extra=what)))
    return out


def _svi_visible() -> list:
    rng = visible_rng("soft_value_iteration")
    return _svi_cases(rng, 1, 1.0) + _svi_cases(rng, 1, 0.3) + _svi_edge_cases(rng)[:1]


_SVI = GradedFunction(
    name="soft_value_iteration",
    reference=irl_lab.soft_value_iteration,
    checks=(
        Check("temperature 1", 2, lambda rng: _svi_cases(rng, 4, 1.0)),
        Check("other temperatures", 2, lambda rng: _svi_cases(rng, 4, None)),
        Check("edge cases", 1, _svi_edge_cases),
    ),
    visible=_svi_visible,
    judge=_judge_soft_vi,
    # Each of these solves the soft Bellman equation (the finite-horizon one with a long horizon too).
    forbidden=("irl_lab.maxent.soft_value_iteration", "irl_lab.maxent.soft_value_iteration_finite",
               "irl_lab.maxent.soft_feature_expectations", "irl_lab.maxent.maxent_irl",
               "irl_lab.maxent.maxent_gradient", "irl_lab.maxent.maxent_objective"),
    allowed="numpy, scipy.special.logsumexp, irl_lab.q_values, irl_lab.SoftPlanningResult to package the answer",
    allow=("q_values", "SoftPlanningResult"),
    shared=("q_values",),
    output={"attrs": ["values", "q_values", "policy"]},
)


# ---------------------------------------------------------------------------
# maxent_gradient
# ---------------------------------------------------------------------------
def _judge_gradient(case: Case, out: Any) -> Optional[str]:
    theta, mdp, mu_E = case.args
    tau = float(case.kwargs.get("temperature", 1.0))
    k = mdp.n_features
    ref = np.asarray(_GRAD.expected(case), dtype=float)

    def mutants():
        g = mdp.gamma
        soft = irl_lab.soft_value_iteration(mdp, theta=theta, temperature=tau).policy
        mu = irl_lab.feature_expectations(mdp, soft)
        sol = irl_lab.soft_value_iteration(mdp, theta=theta, temperature=tau)
        greedy = np.argmax(sol.q_values, axis=1)
        mu_h = irl_lab.feature_expectations(mdp, greedy)
        out = [
            ("wrong sign: the dual's gradient is μ_E − μ(π_θ) (ascend it to match the expert), "
             "you returned μ(π_θ) − μ_E", -ref),
            ("μ(π_θ) is normalised but μ_E is not: both are unnormalised here, "
             "feature_expectations(...) with its default normalize=False", (mu_E - (1 - g) * mu) / tau),
            ("that is the greedy policy's μ: MaxEnt's gradient uses the *soft* policy "
             "π(a|s) = exp((Q − V)/τ), not argmax_a Q", (mu_E - mu_h) / tau),
        ]
        if tau != 1.0:
            out.append((f"the gradient of (θ·μ_E − p0·V_θ)/τ carries the factor 1/τ = {1 / tau:.4g}",
                        mu_E - mu))
            soft1 = irl_lab.soft_value_iteration(mdp, theta=theta).policy
            mu1 = irl_lab.feature_expectations(mdp, soft1)
            out.append((f"wrong temperature: the soft policy is for τ = {tau:g}, not τ = 1", (mu_E - mu1) / tau))
        return out

    return judge_numeric(out, ref, shape=(k,), what="the gradient", hints={(k, 1): "return a vector of shape (k,), not a column"},
                         mutants=lambda: case.memo("grad_mutants", mutants), labels=feature_label)


def _grad_cases(rng, n: int, temperature: Optional[float]) -> list:
    out = []
    for _ in range(n):
        mdp = random_mdp(rng)
        mu_E = irl_lab.feature_expectations(mdp, random_policy(rng, mdp, True))
        theta = rng.normal(size=mdp.n_features)
        tau = float(rng.choice([0.2, 0.5, 2.0])) if temperature is None else temperature
        out.append(Case((theta, mdp, mu_E), {"temperature": tau},
                        label=case_label(mdp, extra=f"k={mdp.n_features}, τ={tau:g}")))
    return out


def _grad_edge_cases(rng) -> list:
    out = []
    mdp = random_mdp(rng)
    soft = irl_lab.soft_value_iteration(mdp, theta=np.ones(mdp.n_features)).policy
    mu_E = irl_lab.feature_expectations(mdp, soft)
    out.append(Case((np.ones(mdp.n_features), mdp, mu_E), {"temperature": 1.0},
                    label=case_label(mdp, extra="θ is the optimum: the gradient is zero")))
    mdp = random_mdp(rng)
    mu_E = irl_lab.feature_expectations(mdp, random_policy(rng, mdp, False))
    out.append(Case((np.zeros(mdp.n_features), mdp, mu_E), {"temperature": 1.0},
                    label=case_label(mdp, extra="θ = 0: the uniform policy")))
    mdp = absorbing_mdp(rng, 0.95)
    mu_E = irl_lab.feature_expectations(mdp, random_policy(rng, mdp, True))
    out.append(Case((rng.normal(size=mdp.n_features), mdp, mu_E), {"temperature": 1.0},
                    label=case_label(mdp, extra="an absorbing state, γ = 0.95")))
    return out


def _grad_visible() -> list:
    rng = visible_rng("maxent_gradient")
    return _grad_cases(rng, 1, 1.0) + _grad_cases(rng, 1, 0.5) + _grad_edge_cases(rng)[:1]


_GRAD = GradedFunction(
    name="maxent_gradient",
    reference=irl_lab.maxent_gradient,
    checks=(
        Check("temperature 1", 2, lambda rng: _grad_cases(rng, 4, 1.0)),
        Check("other temperatures", 1, lambda rng: _grad_cases(rng, 3, None)),
        Check("edge cases", 1, _grad_edge_cases),
    ),
    visible=_grad_visible,
    judge=_judge_gradient,
    # The objective gives the gradient by finite differences; maxent_irl and soft_feature_expectations by one call.
    forbidden=("irl_lab.maxent.maxent_gradient", "irl_lab.maxent.maxent_objective",
               "irl_lab.maxent.maxent_irl", "irl_lab.maxent.soft_feature_expectations"),
    allowed="soft_value_iteration (graded with the reference in place of yours), irl_lab.feature_expectations",
    allow=("feature_expectations",),
    shared=("feature_expectations",),
    uses=("soft_value_iteration",),
)


# ---------------------------------------------------------------------------
# mwal_round
# ---------------------------------------------------------------------------
def _weights(lw: np.ndarray) -> np.ndarray:
    z = np.exp(lw - lw.max())
    return z / z.sum()


def _judge_round(case: Case, out: Any) -> Optional[str]:
    lw, mu, mu_E = case.args
    beta = float(case.kwargs["beta"])
    signs = case.kwargs.get("signs")
    s = np.ones_like(mu) if signs is None else np.asarray(signs, dtype=float)
    k = lw.shape[0]
    arr, msg = numeric(out, (k,), "the log-weights")
    if msg:
        return msg
    ref = np.asarray(_ROUND.expected(case), dtype=float)
    w_ref = _weights(ref)
    G = (s * (mu - mu_E) + 2.0) / 4.0

    def mutants():
        return [
            ("wrong direction: MWAL *shrinks* the weight of a feature on which the learner is ahead, "
             "W ← W β^G with β < 1 (log W + G log β)", _weights(lw - G * np.log(beta))),
            ("the loss must be mapped into [0, 1]: G = (signs·(μ − μ_E) + 2)/4", _weights(lw + s * (mu - mu_E) * np.log(beta))),
            ("the signs are ignored: G = (signs·(μ − μ_E) + 2)/4", _weights(lw + (mu - mu_E + 2.0) / 4.0 * np.log(beta))),
            ("the previous weights are lost: the update multiplies W_t, log W_{t+1} = log W_t + G log β",
             _weights(G * np.log(beta))),
        ]

    def weights_themselves(_w: np.ndarray) -> Optional[str]:
        if np.all(arr > 0) and np.allclose(_weights(np.log(np.maximum(arr, 1e-300))), w_ref, atol=1e-8):
            return "you returned the weights themselves; return their logarithm, log W_{t+1}"
        return None

    # Judged as the weights the log-weights stand for: an additive constant changes nothing.
    return judge_numeric(_weights(arr), w_ref, scale=1.0, before=(weights_themselves,), mutants=mutants,
                         match=near(1e-8, unless=w_ref),
                         labels=lambda idx: f"the weight of feature {idx[0]} (after normalising)")


def _round_case(rng, k: int, mixed: bool):
    lw = rng.normal(size=k)
    mu_E = rng.dirichlet(np.ones(k))
    mu = rng.dirichlet(np.ones(k))
    beta = float(rng.uniform(0.3, 0.95))
    signs = rng.choice([-1.0, 1.0], size=k) if mixed else None
    kw = {"beta": beta} if signs is None else {"beta": beta, "signs": signs}
    return Case((lw, mu, mu_E), kw, label=f"k={k}, β={beta:.3g}" + (", mixed signs" if mixed else ""))


def _round_edge_cases(rng) -> list:
    mu = rng.dirichlet(np.ones(3))
    a, b = rng.uniform(0.0, 1.0, size=2)
    extreme = rng.permutation(np.array([0.0, -50.0, 3.0]) + rng.normal(size=3))
    e = np.eye(3)[rng.permutation(3)]
    return [
        Case((rng.normal(size=1), np.array([a]), np.array([b])), {"beta": float(rng.uniform(0.3, 0.9))},
             label="k=1: the weight stays 1"),
        Case((rng.normal(size=3), mu, mu.copy()), {"beta": float(rng.uniform(0.3, 0.9))},
             label="k=3, μ = μ_E: uniform loss, weights unchanged"),
        Case((extreme, e[0], e[1]), {"beta": float(rng.uniform(0.01, 0.05))}, label="k=3, extreme weights and β"),
    ]


def _round_visible() -> list:
    rng = visible_rng("mwal_round")
    return [Case((np.log(np.array([0.2, 0.3, 0.5])), np.array([0.5, 0.2, 0.3]), np.array([0.3, 0.3, 0.4])),
                 {"beta": 0.7}, label="the worked example"),
            _round_case(rng, 4, False), _round_case(rng, 4, True)]


_ROUND = GradedFunction(
    name="mwal_round",
    reference=irl_lab.mwal_round,
    checks=(
        Check("non-negative weights (signs +1)", 2, lambda rng: [_round_case(rng, int(rng.integers(2, 7)), False)
                                                                  for _ in range(5)]),
        Check("known signs", 1, lambda rng: [_round_case(rng, int(rng.integers(2, 7)), True) for _ in range(4)]),
        Check("edge cases", 1, _round_edge_cases),
    ),
    visible=_round_visible,
    judge=_judge_round,
    forbidden=("irl_lab.apprenticeship_game.mwal_round", "irl_lab.apprenticeship_game.mwal"),
    allowed="numpy",
)

EXERCISE = Exercise(
    name="07_after_max_margin",
    title="After max-margin: soft value iteration, the MaxEnt gradient, an MWAL round",
    chapter="../book/08_after_max_margin.md",
    functions=(_SVI, _GRAD, _ROUND),
    context=("feature_expectations", "q_values", "SoftPlanningResult"),
    # The result class packages an answer; feature expectations are exercise 2's, graded there.
    shared=("SoftPlanningResult", "feature_expectations"),
)
