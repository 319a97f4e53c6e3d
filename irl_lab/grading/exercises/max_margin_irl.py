"""Checks of exercise 5 (max-margin IRL); the module docstring of exercise 3 explains the tolerances.

Graded functions (the student versions need only the arguments shown; the
references' ``solver=`` keyword keeps its default):

* exercise 3, ``max_margin_step(mu_expert, mus) -> (theta, t)``: the bounded
  QP of eq. 20-22 (Algorithm 1's reward step). ``theta`` is compared with the
  reference when the margin is positive (the optimum is then unique); when
  ``mu_E`` lies in the hull of the ``mu_j`` only ``t = 0`` with a feasible
  ``theta`` is asked for.
* exercise 5, ``projection_step(mu_expert, mu_bar, mu_new) -> (mu_bar, theta)``:
  Abbeel & Ng's projection update with ``alpha`` clipped to ``[0, 1]``.
* exercise 5, ``mix_policies(mu_expert, mus)``: the ``.weights``, ``.mu`` and
  ``.distance`` of the result. The closest point ``mu`` of the hull and its
  distance are unique, the weights need not be; so the weights are checked
  for being a distribution that reproduces ``mu``, not against the reference's.

Tolerances. ``projection_step`` is arithmetic: ``RTOL`` of the scale. The two
cone programs are solved by the student with cvxpy, whose default solvers stop
at finite accuracy; measured on cases like these (Clarabel and OSQP by
default, SCS for the worst case): the QP's ``t`` within 1e-5 of the scale,
``theta`` within 1.5e-4 (the optimum is flat along the active face, so
``theta`` converges as the square root of the objective's accuracy), the
mixture's ``mu`` within 1.2e-4 and its distance within 2e-4 of the optimum
(SCS on a sum of squares with the expert inside the hull; 1e-8 by default).
The tolerances below leave a factor of about 10 over those. Every mistake
diagnosed here moves the answer by more than 100 times the tolerance on the
cases used (the generators reject cases where it would not).
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

import irl_lab

from ..framework import RTOL, Case, Check, Exercise, GradedFunction, enough_cases, judge_numeric, numeric_parts, visible_rng
from ._common import MIX_D_TOL, MIX_MU_TOL, W_TOL, expert_and_policies

# ---------------------------------------------------------------------------
# Exercise 5: projection_step
# ---------------------------------------------------------------------------
def _proj(mu_E, bar, new, *, clip=True, numerator="bar", denominator="step", squared=True):
    """The projection update with switches for plausible mistakes: (mu_bar_new, alpha)."""
    step = new - bar
    num = step @ (mu_E - (bar if numerator == "bar" else new))
    den_vec = step if denominator == "step" else mu_E - bar
    den = float(den_vec @ den_vec) if squared else float(np.linalg.norm(den_vec))
    alpha = 0.0 if den == 0.0 else float(num / den)
    if clip:
        alpha = float(np.clip(alpha, 0.0, 1.0))
    return bar + alpha * step, alpha


def _judge_proj(case: Case, out: Any) -> Optional[str]:
    mu_E, bar, new = case.args
    k = mu_E.shape[0]
    bar_ref, theta_ref = _PROJ.expected(case)
    hints = {(k, 1): "return vectors of shape (k,), not columns"}
    parts, msg = numeric_parts(out, (0, (k,), "μ̄ (item 0 of your return value)", hints),
                               (1, (k,), "θ (item 1 of your return value)", hints))
    if msg:
        return msg
    got_bar, got_theta = parts
    # Pure arithmetic on numbers of size max|mu|: RTOL of that scale.
    scale = max(1.0, float(np.max(np.abs(np.concatenate([mu_E, bar, new])))))

    def near(a, b):
        return bool(np.all(np.isfinite(b)) and np.max(np.abs(a - b)) <= 1e-6 * scale)

    def theta_mutants():
        return [
            ("θ has the wrong sign: the next reward weights point from μ̄ to the expert, θ = μ_E − μ̄",
             bar_ref - mu_E),
            ("θ must be computed from the new μ̄ (θ = μ_E − μ̄ᵢ, after the update), not the old one",
             mu_E - bar),
            ("θ must be μ_E − μ̄ᵢ, not μ_E − μᵢ", mu_E - new),
        ]

    def bar_mutants():
        step = new - bar
        mutants = [
            ("α was not clipped to [0, 1]: with an estimated μ_E the projection can fall outside the segment "
             "from μ̄ to μᵢ, and μ̄ must stay a mixture of the policies", _proj(mu_E, bar, new, clip=False)[0]),
            ("wrong projection formula: α = (μᵢ − μ̄)ᵀ(μ_E − μ̄) / ‖μᵢ − μ̄‖², the denominator is the squared "
             "length of the step μᵢ − μ̄, not of μ_E − μ̄", _proj(mu_E, bar, new, denominator="target")[0]),
            ("wrong projection formula: the numerator is (μᵢ − μ̄)ᵀ(μ_E − μ̄), measured from the old μ̄, not from μᵢ",
             _proj(mu_E, bar, new, numerator="new")[0]),
            ("wrong projection formula: divide by the squared length ‖μᵢ − μ̄‖², not the length",
             _proj(mu_E, bar, new, squared=False)[0]),
            ("μ̄ jumped to the new point μᵢ: it moves to the projection of μ_E onto the segment from μ̄ to μᵢ",
             new.copy()),
            ("you projected μ_E onto the line through the origin and μᵢ; the line runs through μ̄ and μᵢ",
             (new @ mu_E) / (new @ new) * new if new @ new > 0 else np.full(k, np.nan)),
            ("μ̄ did not move: it moves to the projection of μ_E onto the segment from μ̄ to μᵢ", bar.copy()),
        ]
        if not (np.all(np.isfinite(step)) and step @ step > 0):
            mutants = mutants[-1:]
        return mutants

    def wrong_bar(got_bar: np.ndarray) -> str:
        err = np.abs(got_bar - bar_ref)
        j = int(np.argmax(err))
        return f"wrong μ̄ (feature {j}; {int(np.sum(err > RTOL * scale))} of {k} entries are wrong)"

    # μ̄ first; θ is judged once μ̄ is right.
    return (judge_numeric(got_bar, bar_ref, scale=scale, mutants=bar_mutants,
                          match=lambda b, m: near(b, m) and not near(m, bar_ref), locate=wrong_bar)
            or judge_numeric(got_theta, theta_ref, scale=scale, mutants=theta_mutants,
                             match=lambda th, m: near(th, m) and not near(m, theta_ref),
                             locate=lambda th: "μ̄ is right but θ is not μ_E − μ̄ (the new μ̄)"))


def _proj_run_cases(rng) -> list:
    """Steps of the projection method itself: mu_new is optimal for theta = mu_E - mu_bar."""
    out = []
    for i in range(200):
        if len(out) == 5:
            break
        mdp, mu_E, mus = expert_and_policies(rng, 2, normalize=i % 2 == 0)
        bar = rng.dirichlet(np.ones(2)) @ mus
        pi_new = irl_lab.optimal_policy(mdp, theta=mu_E - bar)
        new = irl_lab.feature_expectations(mdp, pi_new, normalize=i % 2 == 0)
        alpha = _proj(mu_E, bar, new, clip=False)[1]
        if not 0.05 < alpha < 0.95:
            continue  # away from the ends, so that mu_bar really moves and clipping is idle
        out.append(Case((mu_E, bar, new), label=f"k={len(mu_E)}, a step of the projection method "
                                                f"on a random MDP"))
    return enough_cases(out, 5)


def _proj_clip_cases(rng) -> list:
    out = []
    for i in range(200):
        if len(out) == 4:
            break
        k = int(rng.integers(2, 5))
        mu_E, bar, new = rng.normal(size=(3, k))
        alpha = _proj(mu_E, bar, new, clip=False)[1]
        # Half the cases overshoot past mu_new, half point backwards from mu_bar.
        if (i % 2 == 0 and alpha > 1.2) or (i % 2 == 1 and alpha < -0.2):
            out.append(Case((mu_E, bar, new), label=f"k={k}, an estimated μ_E "
                                                    f"({'beyond μᵢ' if alpha > 1 else 'behind μ̄'})"))
    return enough_cases(out, 4)


def _proj_edge_cases(rng) -> list:
    k = int(rng.integers(2, 5))
    mu_E, bar = rng.normal(size=(2, k))
    new2 = rng.normal(size=k)
    m = rng.normal(size=(3, 1))
    big = rng.normal(size=(3, k)) * 50.0
    big[2] = big[1] + 0.5 * (big[0] - big[1]) + rng.normal(size=k)
    return [
        Case((mu_E, bar, bar.copy()), label=f"k={k}, μᵢ = μ̄ (the RL step found nothing new)"),
        Case((bar.copy(), bar, new2), label=f"k={k}, μ̄ = μ_E already"),
        Case((m[0], m[1], m[2]), label="a single feature"),
        Case((big[0], big[1], big[2]), label=f"k={k}, unnormalised μ of size ~50"),
    ]


def _proj_visible() -> list:
    rng = visible_rng("projection_step")
    mdp, mu_E, mus = expert_and_policies(rng, 1)
    new = irl_lab.feature_expectations(mdp, irl_lab.optimal_policy(mdp, theta=mu_E - mus[0]), normalize=True)
    return [
        Case((np.array([1.0, 1.0]), np.array([0.0, 0.0]), np.array([2.0, 0.0])),
             label="μ_E = (1, 1), μ̄ = (0, 0), μᵢ = (2, 0)"),
        Case((np.array([3.0, 1.0]), np.array([0.0, 0.0]), np.array([1.0, 0.0])),
             label="an estimated μ_E beyond μᵢ: α is clipped to 1"),
        Case((mu_E, mus[0], new), label=f"k={len(mu_E)}, the first step on a random MDP"),
    ]


_PROJ = GradedFunction(
    name="projection_step",
    reference=irl_lab.projection_step,
    checks=(
        Check("steps of the projection method", 2, _proj_run_cases),
        Check("clipping α to [0, 1]", 1, _proj_clip_cases),
        Check("edge cases", 1, _proj_edge_cases),
    ),
    visible=_proj_visible,
    judge=_judge_proj,
    forbidden=("irl_lab.max_margin.projection_step", "irl_lab.max_margin.max_margin_irl"),
    allowed="numpy",
    output={"tuple": 2},
)


# ---------------------------------------------------------------------------
# Exercise 5: mix_policies
# ---------------------------------------------------------------------------
def _conic(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Weights >= 0 without the sum-to-one constraint (the conic hull), by NNLS."""
    from scipy.optimize import nnls  # here: a cold start grading other exercises never pays it

    return nnls(M.T, x)[0]


def _affine(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Weights summing to one, of any sign (the affine hull), by least squares."""
    if len(M) == 1:
        return np.ones(1)
    B = (M[1:] - M[0]).T
    c = np.linalg.lstsq(B, x - M[0], rcond=None)[0]
    return np.concatenate([[1.0 - c.sum()], c])


def _judge_mix(case: Case, out: Any) -> Optional[str]:
    mu_E, mus = case.args
    n, k = mus.shape
    ref = _MIX.expected(case)
    parts, msg = numeric_parts(out, ("weights", (n,), ".weights", {(k,): "one weight per policy (per row of mus)"}),
                               ("mu", (k,), ".mu", {(n,): ".mu is the mixture's feature expectations, shape (k,)"}),
                               ("distance", (), ".distance"))
    if msg:
        return msg
    w, mu, d = parts[0], parts[1], float(parts[2])
    scale = max(1.0, float(np.abs(mus).max()), float(np.abs(mu_E).max()))

    def not_a_mixture(mu: np.ndarray) -> Optional[str]:
        """The answer's parts must agree with each other before it is compared with the optimum."""
        if w.min() < -W_TOL:
            i = int(np.argmin(w))
            return (f".weights[{i}] is negative: a mixture runs policy i with probability λᵢ, so λ ≥ 0 "
                    f"(without it you project onto the affine hull, not the convex hull)")
        if abs(w.sum() - 1.0) > W_TOL:
            return (f".weights sum to {w.sum():.6g}, not 1: the mixture's probabilities must add up to one "
                    f"(add the constraint Σᵢ λᵢ = 1)")
        if np.max(np.abs(mu - w @ mus)) > 1e-5 * scale:
            return ".mu is not the feature expectations of your weights, Σᵢ weights[i]·mus[i]"
        true_d = float(np.linalg.norm(mu_E - mu))
        if abs(d - true_d) > 1e-6 * scale:
            if abs(d - true_d ** 2) <= 1e-6 * scale and abs(true_d ** 2 - true_d) > 1e-3 * scale:
                return ".distance is the squared distance; return ‖μ_E − μ‖₂ itself"
            return ".distance is not ‖μ_E − .mu‖₂ for your .mu"
        return None

    def mutants():
        d_vertex = np.linalg.norm(mus - mu_E, axis=1)
        return [
            ("you picked the single policy closest to μ_E; a mixture of several can get closer",
             mus[int(np.argmin(d_vertex))]),
            ("uniform weights are not the closest mixture: minimise ‖μ_E − Σᵢ λᵢ μᵢ‖ over the weights",
             mus.mean(axis=0)),
            ("only the last policy was used", mus[-1]),
        ]

    # The weights need not be unique: the mixture's μ and distance are judged.
    return judge_numeric(
        mu, require=(not_a_mixture,),
        accept=lambda mu: bool(d <= ref.distance + MIX_D_TOL * scale
                               and np.max(np.abs(mu - ref.mu)) <= MIX_MU_TOL * scale),
        mutants=mutants, match=lambda mu, m: bool(np.max(np.abs(mu - m)) <= MIX_MU_TOL * scale),
        locate=lambda mu: ("not the closest mixture: another mixture of these policies lies nearer to μ_E "
                           f"(your distance exceeds the optimum by {(d - ref.distance) / scale:.2g} of the scale)"))


def _mix_outside_cases(rng) -> list:
    out = []
    for i in range(200):
        if len(out) == 5:
            break
        _, mu_E, mus = expert_and_policies(rng, int(rng.integers(2, 7)), normalize=i % 2 == 0)
        ref = irl_lab.mix_policies(mu_E, mus)
        scale = max(1.0, float(np.abs(mus).max()), float(np.abs(mu_E).max()))
        # Dropping sum-to-one or non-negativity, or picking a vertex, must change the answer clearly.
        wc, wa = _conic(mus, mu_E), _affine(mus, mu_E)
        if (abs(wc.sum() - 1) < 1e-2 or wa.min() > -1e-2 or ref.distance < 1e-2 * scale
                or np.sum(ref.weights > 1e-3) < 2):
            continue
        out.append(Case((mu_E, mus), label=f"k={len(mu_E)}, {len(mus)} policies of a random MDP, "
                                           "the expert outside their hull"))
    return enough_cases(out, 5)


def _mix_inside_cases(rng) -> list:
    out = []
    for _ in range(3):
        _, _, mus = expert_and_policies(rng, int(rng.integers(3, 7)))
        w = rng.dirichlet(np.ones(len(mus)))
        out.append(Case((w @ mus, mus), label=f"k={mus.shape[1]}, {len(mus)} policies, "
                                              "the expert a mixture of them"))
    return out


def _mix_edge_cases(rng) -> list:
    _, mu_E, mus = expert_and_policies(rng, 1)
    _, mu_E2, mus2 = expert_and_policies(rng, 3)
    dup = np.vstack([mus2, mus2[:1]])
    _, mu_E3, mus3 = expert_and_policies(rng, 3)
    mus3[1] = mu_E3
    return [
        Case((mu_E, mus), label=f"k={len(mu_E)}, a single policy"),
        Case((mu_E2, dup), label=f"k={len(mu_E2)}, 4 policies, two of them the same"),
        Case((mu_E3, mus3), label=f"k={len(mu_E3)}, 3 policies, one of them with the expert's μ"),
    ]


def _mix_visible() -> list:
    rng = visible_rng("mix_policies")
    _, mu_E, mus = expert_and_policies(rng, 4)
    return [
        Case((np.array([1.0, 1.0]), np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])),
             label="the 2-D example: the nearest point is the middle of an edge"),
        Case((np.array([0.2, 0.2]), np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])),
             label="μ_E inside the hull: distance 0"),
        Case((mu_E, mus), label=f"k={len(mu_E)}, 4 policies of a random MDP"),
    ]


_MIX = GradedFunction(
    name="mix_policies",
    reference=irl_lab.mix_policies,
    checks=(
        Check("the expert outside the hull", 2, _mix_outside_cases),
        Check("the expert inside the hull", 1, _mix_inside_cases),
        Check("a single policy, repeated policies", 1, _mix_edge_cases),
    ),
    visible=_mix_visible,
    judge=_judge_mix,
    # max_margin_irl ends with mix_policies. (irl_lab.max_margin_step stays allowed: it gives the
    # nearest point's distance, but the weights are the same QP again.)
    forbidden=("irl_lab.max_margin.mix_policies", "irl_lab.max_margin.max_margin_irl"),
    allowed="numpy, cvxpy, irl_lab.MixtureResult to package the answer",
    allow=("MixtureResult",),
    shared=("MixtureResult",),
    output={"attrs": ["weights", "mu", "distance"]},
)

EXERCISE = Exercise(
    name="05_max_margin_irl",
    title="Max-margin IRL: the projection step and the closest mixture",
    chapter="../book/05_max_margin_irl.md",
    functions=(_PROJ, _MIX),
    context=("feature_expectations", "optimal_policy", "worlds"),
)
