"""Checks of exercise 3 (the max-margin objective).

Graded function (the student version needs only the arguments shown; the
reference's ``solver=`` keyword keeps its default):

* ``max_margin_step(mu_expert, mus) -> (theta, t)``: the bounded QP of
  eq. 20-22 (Algorithm 1's reward step). ``theta`` is compared with the
  reference when the margin is positive (the optimum is then unique); when
  ``mu_E`` lies in the hull of the ``mu_j`` only ``t = 0`` with a feasible
  ``theta`` is asked for. Exercise 5 (``max_margin_irl.py``) reuses these
  tolerances for ``mix_policies``.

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

from ..framework import Case, Check, Exercise, GradedFunction, enough_cases, judge_numeric, numeric_parts, visible_rng
from ._common import expert_and_policies, unit_vector

T_TOL = 1e-4        # t, in units of max(1, max|mu_E - mu_j|)
THETA_TOL = 2e-3    # theta, a unit vector: absolute, entrywise


def _solve_margin(D: np.ndarray, norm) -> tuple[np.ndarray, float]:
    """max t s.t. D theta >= t, ||theta||_norm <= 1 (for the wrong-norm mutants)."""
    import cvxpy as cp

    s = max(float(np.abs(D).max()), 1e-300)
    theta, t = cp.Variable(D.shape[1]), cp.Variable()
    prob = cp.Problem(cp.Maximize(t), [(D / s) @ theta >= t, cp.norm(theta, norm) <= 1])
    prob.solve(solver="CLARABEL")
    if prob.status != "optimal":
        return np.full(D.shape[1], np.nan), np.nan
    th = np.asarray(theta.value, dtype=float)
    return th, float(np.min(D @ th))


# ---------------------------------------------------------------------------
# Exercise 3: max_margin_step
# ---------------------------------------------------------------------------
def _judge_mm(case: Case, out: Any) -> Optional[str]:
    mu_E, mus = case.args
    k = mu_E.shape[0]
    theta_ref, t_ref = _MM.expected(case)
    parts, msg = numeric_parts(out, (0, (k,), "θ (item 0 of your return value)", {
        (k, 1): "return θ as a vector of shape (k,), not a column",
        (1, k): "return θ as a vector of shape (k,), not a row matrix"}), (1, (), "t (item 1 of your return value)"))
    if msg:
        return msg
    theta, t = parts[0], float(parts[1])
    D = mu_E[None, :] - mus
    scale = max(1.0, float(np.abs(D).max()))
    achieved = float(np.min(D @ theta))
    t_ok = abs(t - t_ref) <= T_TOL * scale
    inside = t_ref <= T_TOL * scale

    def optimal(theta: np.ndarray) -> bool:
        if inside:  # mu_E in the hull: t = 0, and any feasible theta is optimal
            return bool(t_ok and np.linalg.norm(theta) <= 1 + 1e-4 and achieved >= -T_TOL * scale)
        return bool(t_ok and np.max(np.abs(theta - theta_ref)) <= THETA_TOL)

    def mutants():
        out = [("wrong sign of the margin: the expert must beat each competing policy, "
                "θ·μ_E ≥ θ·μ_j + t (eq. 21), i.e. θᵀ(μ_E − μ_j) ≥ t", (-theta_ref, t_ref))]
        out.append(("the bound must be on the Euclidean norm, ‖θ‖₂ ≤ 1 (eq. 22); you bounded ‖θ‖∞ (a box)",
                    _solve_margin(D, "inf")))
        out.append(("the bound must be on the Euclidean norm, ‖θ‖₂ ≤ 1 (eq. 22); you bounded ‖θ‖₁",
                    _solve_margin(D, 1)))
        if len(mus) > 1:
            th = unit_vector(D[-1])
            out.append(("only the newest competing policy was used: the constraint must hold for every "
                        "row of mus", (th, float(D[-1] @ th))))
            th = unit_vector(D[0])
            out.append(("only the first competing policy was used: the constraint must hold for every "
                        "row of mus", (th, float(D[0] @ th))))
            th = unit_vector(mu_E - mus.mean(axis=0))
            out.append(("θ points from the mean of the μ_j to μ_E; the QP's θ points from the nearest "
                        "point of their convex hull", (th, float(np.min(D @ th)))))
        return out

    def match(theta: np.ndarray, mutant: tuple) -> bool:
        th_m, t_m = mutant
        if not np.all(np.isfinite(th_m)) or (abs(t_m - t_ref) <= T_TOL * scale
                                             and np.max(np.abs(th_m - theta_ref)) <= THETA_TOL):
            return False  # a mistake that is right on this case explains nothing
        return bool(np.max(np.abs(theta - th_m)) <= 5 * THETA_TOL and abs(t - t_m) <= 10 * T_TOL * scale)

    def wrong_margin(theta: np.ndarray) -> str:
        nrm = float(np.linalg.norm(theta))
        if nrm > 1 + 1e-4:
            return (f"‖θ‖₂ = {nrm:.4g} exceeds 1: the bound ‖θ‖₂ ≤ 1 (eq. 22) is what stops the margin from "
                    f"growing by scaling θ")
        if inside:
            if t_ok:
                return ("t is right (μ_E lies in the convex hull of the μ_j, so the best margin is 0), but your θ "
                        "violates a constraint θᵀ(μ_E − μ_j) ≥ t; θ = 0 is optimal here (do not normalise it)")
            return (f"μ_E lies in the convex hull of the μ_j here, so no θ gives a positive margin; your t = "
                    f"{t:.4g} is infeasible")
        if abs(t - achieved) > 10 * T_TOL * scale and t > achieved:
            return ("t is larger than the margin your θ achieves, min_j θᵀ(μ_E − μ_j): a constraint "
                    "θᵀ(μ_E − μ_j) ≥ t is violated")
        if t_ok:
            return ("t is the optimal margin but θ is not the maximiser (when t > 0 the optimal θ is unique: "
                    "the unit vector from the nearest point of the hull of the μ_j to μ_E)")
        if t < t_ref:
            return (f"t is below the optimum (relative error {abs(t - t_ref) / t_ref:.2g}): a feasible θ with a "
                    f"wider margin exists")
        return f"wrong margin t (relative error {abs(t - t_ref) / max(t_ref, 1e-12):.2g})"

    # θ is the judged part; t, read with it, decides acceptance and the mutants' match.
    return judge_numeric(theta, accept=optimal, mutants=lambda: case.memo("mm_mutants", mutants), match=match,
                         locate=wrong_margin)


def _mm_random_cases(rng) -> list:
    out = []
    for i in range(200):
        if len(out) == 5:
            break
        normalize = i % 2 == 0
        mdp, mu_E, mus = expert_and_policies(rng, int(rng.integers(2, 7)), normalize=normalize)
        theta, t = irl_lab.max_margin_step(mu_E, mus)
        if t <= 1e-2 * max(1.0, float(np.abs(mu_E - mus).max())):
            continue  # a margin clearly above the tolerances, so theta is well determined
        units = "normalised" if normalize else "unnormalised"
        out.append(Case((mu_E, mus), label=f"k={len(mu_E)}, {len(mus)} competing policies "
                                           f"of a random MDP ({units} μ)"))
    return enough_cases(out, 5)


def _mm_single_cases(rng) -> list:
    out = []
    for i in range(3):
        _, mu_E, mus = expert_and_policies(rng, 1, normalize=i != 1)
        out.append(Case((mu_E, mus), label=f"k={len(mu_E)}, a single competing policy"))
    return out


def _mm_inside_cases(rng) -> list:
    out = []
    for _ in range(3):
        k = int(rng.integers(2, 4))
        M = rng.normal(size=(k + int(rng.integers(2, 4)), k))
        w = rng.dirichlet(np.ones(len(M))) * 0.8 + 0.2 / len(M)  # every weight >= 0.2/n: strictly inside
        out.append(Case((w @ M, M), label=f"k={k}, {len(M)} competing policies around the expert"))
    return out


def _mm_visible() -> list:
    rng = visible_rng("max_margin_step")
    _, mu_E, mus = expert_and_policies(rng, 4)
    return [
        Case((np.array([1.0, 1.0]), np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])),
             label="the 2-D example: μ_E = (1, 1) against (0, 0), (1, 0), (0, 1)"),
        Case((np.array([1.0, 2.0]), np.array([[1.0, 0.0]])), label="a single competing policy"),
        Case((np.array([0.2, 0.2]), np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])),
             label="μ_E inside the hull: t = 0"),
        Case((mu_E, mus), label=f"k={len(mu_E)}, 4 competing policies of a random MDP"),
    ]


_MM = GradedFunction(
    name="max_margin_step",
    reference=irl_lab.max_margin_step,
    checks=(
        Check("the expert against random policies", 2, _mm_random_cases),
        Check("a single competing policy", 1, _mm_single_cases),
        Check("the expert inside the hull", 1, _mm_inside_cases),
    ),
    visible=_mm_visible,
    judge=_judge_mm,
    # mix_policies hands over the nearest hull point, hence theta and t; max_margin_irl runs the QP.
    forbidden=("irl_lab.max_margin.max_margin_step", "irl_lab.max_margin.mix_policies",
               "irl_lab.max_margin.max_margin_irl"),
    allowed="numpy, cvxpy (cp.Variable, cp.norm, cp.Maximize), irl_lab.optimal_policy and "
            "irl_lab.feature_expectations for the loop",
    allow=("optimal_policy", "feature_expectations"),
    output={"tuple": 2},
)

EXERCISE = Exercise(
    name="03_max_margin_objective",
    title="The max-margin objective: the bounded QP against competing policies",
    chapter="../book/03_max_margin_objective.md",
    functions=(_MM,),
    context=("feature_expectations", "optimal_policy", "worlds"),
)
