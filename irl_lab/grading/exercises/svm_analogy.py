"""Checks of exercise 4 (the SVM analogy): the soft-margin SVM of eq. 18-19 in cvxpy.

Graded function: ``soft_svm(X, y, C)`` (the reference's ``solver=`` keyword
keeps its default). Judged: the ``.w``, ``.b``, ``.xi`` and ``.objective`` of
the returned result, against eq. 18 *as written* (``||w||^2 + C sum xi``, no
1/2) with ``xi >= 0``:

* ``w`` is unique (the objective is strictly convex in ``w``) and is compared
  with the reference's;
* ``b`` need not be unique (any value in an interval can be optimal when no
  multiplier lies strictly between 0 and C), so it is judged by the objective
  it achieves together with ``w``: ``||w||^2 + C sum_i max(0, 1 - y_i(w.x_i + b))``
  must be optimal;
* ``xi`` must be the slacks of the returned ``(w, b)`` and ``objective`` the
  optimal value.

Every hidden case is one that the students' solvers solve to status "optimal" at their
default settings (``student_solvable``), so that a correct notebook never pays for OSQP's
iteration limit.

Tolerances. The student solves with cvxpy's default QP solver (OSQP here,
with polishing), Clarabel, or SCS. Measured on data sets like these against
the reference (Clarabel): ``w`` within 9e-6 (OSQP, Clarabel) and 2e-5 (SCS) of
``max(1, max|w|)``; the objective at the returned ``(w, b)`` within 1e-8
(OSQP) and 2.5e-4 (SCS) of the optimum, relative; the reported objective within
2e-6. The tolerances below (1e-4 for ``w``, 1e-3 for objectives and slacks)
leave a factor of 4 over SCS and 10 over the others. Each diagnosed mistake
changes ``w`` by more than 1e-2 of its scale on the cases used: the
generators reject data sets where it would not.
"""
from __future__ import annotations

import warnings
from typing import Any, Optional

import numpy as np

import irl_lab

from ..framework import Case, Check, Exercise, GradedFunction, judge_numeric, numeric_parts, visible_rng

W_TOL = 1e-4     # w, in units of max(1, max|w*|)
OBJ_TOL = 1e-3   # objectives, relative to max(1, f*)
XI_TOL = 1e-3    # slacks, in units of max(1, max xi)
SEPARATE = 1e-2  # a mistake must move w by this much (of the scale) to be used in a case


def _solve(X: np.ndarray, y: np.ndarray, C: float, *, bias: bool = True, slack: str = "linear"):
    """Variants of the primal SVM for the mutants: (w, b) or None if the problem has no solution."""
    import cvxpy as cp

    n, d = X.shape
    w, xi = cp.Variable(d), cp.Variable(n)
    b = cp.Variable() if bias else 0.0
    if slack == "none":  # the hard-margin SVM
        prob = cp.Problem(cp.Minimize(cp.sum_squares(w)), [cp.multiply(y, X @ w + b) >= 1])
    else:
        penalty = cp.sum(xi) if slack == "linear" else cp.sum_squares(xi)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(w) + C * penalty),
                          [cp.multiply(y, X @ w + b) >= 1 - xi, xi >= 0])
    try:
        prob.solve(solver="CLARABEL")
    except cp.error.SolverError:
        return None
    if prob.status != "optimal":
        return None
    return np.asarray(w.value, dtype=float), float(b.value) if bias else 0.0


OSQP_MAX_ITER = 10_000  # cvxpy's default for OSQP


def student_solvable(X: np.ndarray, y: np.ndarray, C: float, *, reference=None) -> bool:
    """Whether a correct notebook passes this data set whatever solver it leaves cvxpy to pick.

    Eq. 18-19, written as the exercise writes it, is solved with cvxpy's default solver and with
    OSQP at its default settings (Clarabel is the reference's own solver). Each must end with
    status "optimal" within half of OSQP's iteration limit, give ``w`` within half of ``W_TOL`` of
    the reference's, and reach the optimal objective within half of ``OBJ_TOL``. OSQP, cvxpy's
    default for this QP, stopped at its iteration limit on about one C = 1000 edge case in twenty
    and missed ``W_TOL`` on about one small edge case in a hundred; a correct notebook must not lose
    a point to that, so the generators draw again. ``reference`` is ``irl_lab.soft_svm(X, y, C)``
    when the caller has it already.
    """
    import cvxpy as cp

    n, d = X.shape
    ref = irl_lab.soft_svm(X, y, C) if reference is None else reference  # the generators have it
    w_scale, f_scale = max(1.0, float(np.abs(ref.w).max())), max(1.0, float(ref.objective))
    tried: set = set()
    for solver in (None, "OSQP"):
        if solver in tried:
            continue
        w, b, xi = cp.Variable(d), cp.Variable(), cp.Variable(n)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(w) + C * cp.sum(xi)),
                          [cp.multiply(y, X @ w + b) >= 1 - xi, xi >= 0])
        try:
            with warnings.catch_warnings():  # "solution may be inaccurate": the status says so
                warnings.simplefilter("ignore")
                prob.solve() if solver is None else prob.solve(solver=solver)
        except cp.error.SolverError:
            return False
        name, iters = prob.solver_stats.solver_name, prob.solver_stats.num_iters
        tried.add(name)
        if prob.status != cp.OPTIMAL or w.value is None or b.value is None:
            return False
        if name == "OSQP" and iters is not None and iters > OSQP_MAX_ITER // 2:
            return False
        w_s, b_s = np.asarray(w.value, dtype=float), float(b.value)
        if float(np.abs(w_s - ref.w).max()) > 0.5 * W_TOL * w_scale:
            return False
        if _objective(X, y, C, w_s, b_s) > ref.objective + 0.5 * OBJ_TOL * f_scale:
            return False
    return True


def _objective(X, y, C, w, b) -> float:
    return float(w @ w + C * np.maximum(0.0, 1.0 - y * (X @ w + b)).sum())


def _mutants(X: np.ndarray, y: np.ndarray, C: float) -> list:
    """(message, w) of plausible mistakes."""
    n = len(y)
    out = [
        ("you minimised ½‖w‖² + C Σ ξᵢ: eq. 18 is ‖w‖² + C Σ ξᵢ, without the ½ (with the ½ your C is "
         "effectively twice the lecture's)", _solve(X, y, 2 * C)),
        ("your C is half the lecture's: eq. 18 is ‖w‖² + C Σ ξᵢ", _solve(X, y, C / 2)),
        ("no bias: the decision function is w·x + b, and b is a variable of the problem; without it the "
         "boundary must pass through the origin", _solve(X, y, C, bias=False)),
        ("no slack: that is the hard-margin SVM; the soft margin lets point i fall short by ξᵢ ≥ 0 at "
         "cost C ξᵢ", _solve(X, y, C, slack="none")),
        ("the slacks enter eq. 18 linearly, C Σ ξᵢ, not squared", _solve(X, y, C, slack="squared")),
        ("eq. 18 charges C Σ ξᵢ, the sum of the slacks, not C times their mean", _solve(X, y, C / n)),
    ]
    return [(m, s[0]) for m, s in out if s is not None]


def _judge_svm(case: Case, out: Any) -> Optional[str]:
    X, y, C = case.args
    n, d = X.shape
    ref = _SVM.expected(case)
    parts, msg = numeric_parts(out, ("w", (d,), ".w", {(d, 1): "return w as a vector of shape (d,), not a column"}),
                               ("b", (), ".b"),
                               ("xi", (n,), ".xi", {(n, 1): "return the slacks as a vector of shape (n,)"}),
                               ("objective", (), ".objective"))
    if msg:
        return msg
    w, b, xi, obj = parts[0], float(parts[1]), parts[2], float(parts[3])
    w_scale = max(1.0, float(np.abs(ref.w).max()))

    def match(w: np.ndarray, m: np.ndarray) -> bool:
        far = float(np.abs(m - ref.w).max()) > SEPARATE * w_scale  # a mistake that matters on this case
        return bool(far and float(np.abs(w - m).max()) <= 10 * W_TOL * max(1.0, float(np.abs(m).max())))

    def wrong_w(w: np.ndarray) -> str:
        j = int(np.argmax(np.abs(w - ref.w)))
        return f"wrong w (worst at feature {j}); the objective at your (w, b) is not the minimum of eq. 18"

    # w is unique and judged first; b, the slacks and the objective are then judged given it.
    return (judge_numeric(w, accept=lambda w: float(np.abs(w - ref.w).max()) <= W_TOL * w_scale,
                          mutants=lambda: case.memo("svm_mutants", lambda: _mutants(X, y, C)), match=match,
                          locate=wrong_w)
            or _judge_given_w(X, y, C, ref, w, b, xi, obj))


def _judge_given_w(X, y, C, ref, w: np.ndarray, b: float, xi: np.ndarray, obj: float) -> Optional[str]:
    """b through the objective it achieves with w (b need not be unique), the slacks, the reported objective."""
    f_scale = max(1.0, float(ref.objective))
    f_wb = _objective(X, y, C, w, b)
    if f_wb > ref.objective + OBJ_TOL * f_scale:
        return ("w is right but b is not: with your b the objective ‖w‖² + C Σ max(0, 1 − yᵢ(w·xᵢ + b)) "
                "is above its minimum (b is a variable of the problem, optimised with w)")
    if xi.min() < -XI_TOL:
        i = int(np.argmin(xi))
        return (f"ξ[{i}] is negative: eq. 19 needs ξᵢ ≥ 0 (without it the problem is unbounded: a negative "
                f"slack would be rewarded)")
    hinge = np.maximum(0.0, 1.0 - y * (X @ w + b))
    if float(np.abs(xi - hinge).max()) > XI_TOL * max(1.0, float(hinge.max())):
        i = int(np.argmax(np.abs(xi - hinge)))
        return (f"ξ[{i}] is not the slack of point {i} at your (w, b): at the optimum "
                f"ξᵢ = max(0, 1 − yᵢ(w·xᵢ + b))")
    if abs(obj - ref.objective) > OBJ_TOL * f_scale:
        half = 0.5 * float(w @ w) + C * float(hinge.sum())
        if abs(obj - half) <= OBJ_TOL * f_scale:
            return ".objective has a ½ in front of ‖w‖²: eq. 18 is ‖w‖² + C Σ ξᵢ"
        return ".objective is not the optimal value of eq. 18, ‖w‖² + C Σ ξᵢ at your solution"
    return None


# ---------------------------------------------------------------------------
# Data sets
# ---------------------------------------------------------------------------
def _blobs(rng, n: int, d: int, gap: float, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """Two Gaussian clouds ``gap`` apart along a random direction, centred away from the origin."""
    y = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    y[:2] = [1.0, -1.0]
    u = rng.normal(size=d)
    u /= np.linalg.norm(u)
    centre = rng.normal(size=d) * 2.0  # so that the bias matters
    X = centre + np.outer(y, u) * gap / 2 + rng.normal(size=(n, d)) * spread
    return X, y


def _separated(X, y, C, reference, hard: bool, bias: bool = True) -> bool:
    """Whether the mistakes the wrong submissions make change w clearly on this data set."""
    scale = max(1.0, float(np.abs(reference.w).max()))
    checks = [_solve(X, y, 2 * C)] + ([_solve(X, y, C, bias=False)] if bias else [])
    if hard:
        checks.append(_solve(X, y, C, slack="none"))
    return all(s is not None and float(np.abs(s[0] - reference.w).max()) > SEPARATE * scale for s in checks)


def _svm_overlap_cases(rng) -> list:
    out = []
    for _ in range(200):
        if len(out) == 5:
            break
        n, d = int(rng.integers(12, 31)), int(rng.integers(2, 4))
        X, y = _blobs(rng, n, d, gap=float(rng.uniform(1.0, 2.5)), spread=1.0)
        C = float(np.exp(rng.uniform(np.log(0.1), np.log(10.0))))
        ref = irl_lab.soft_svm(X, y, C)
        if (ref.xi.max() > 1.0 and _separated(X, y, C, ref, hard=False)  # a misclassified point
                and student_solvable(X, y, C, reference=ref)):
            out.append(Case((X, y, C), label=f"n={n} points in d={d}, overlapping classes, C={C:.3g}"))
    if len(out) < 5:
        raise RuntimeError("hidden-case generator found too few overlapping data sets")
    return out


def _svm_separable_cases(rng) -> list:
    out = []
    for _ in range(200):
        if len(out) == 4:
            break
        n, d = int(rng.integers(10, 25)), int(rng.integers(2, 4))
        X, y = _blobs(rng, n, d, gap=float(rng.uniform(5.0, 8.0)), spread=0.8)
        C = float(np.exp(rng.uniform(np.log(0.005), np.log(0.05))))  # cheap slack: soft != hard
        if _solve(X, y, C, slack="none") is None:
            continue  # not separable after all
        ref = irl_lab.soft_svm(X, y, C)
        if _separated(X, y, C, ref, hard=True) and student_solvable(X, y, C, reference=ref):
            out.append(Case((X, y, C), label=f"n={n} points in d={d}, separable classes, small C={C:.3g}"))
    if len(out) < 4:
        raise RuntimeError("hidden-case generator found too few separable data sets")
    return out


def _solvable_draw(draw, C: float, what: str):
    for _ in range(50):
        X, y = draw()
        if student_solvable(X, y, C):
            return X, y
    raise RuntimeError(f"hidden-case generator found no {what} that the students' solvers solve")


def _repeated(rng):
    X, y = _blobs(rng, 14, 2, gap=2.0, spread=1.0)
    return np.vstack([X, X[:3]]), np.concatenate([y, -y[:3]])  # three points repeated, labels flipped


def _svm_edge_cases(rng) -> list:
    X1, y1 = _solvable_draw(lambda: _blobs(rng, 16, 1, gap=1.5, spread=1.0), 1.0, "single-feature data set")
    X2, y2 = _solvable_draw(lambda: (rng.normal(size=(2, 3)), np.array([1.0, -1.0])), 0.5, "two-point data set")
    X3, y3 = _solvable_draw(lambda: _blobs(rng, 20, 2, gap=1.0, spread=1.0), 1000.0, "overlapping data set")
    X4, y4 = _solvable_draw(lambda: _repeated(rng), 2.0, "data set with repeated points")
    return [
        Case((X1, y1, 1.0), label="a single feature, C=1"),
        Case((X2, y2, 0.5), label="two points, C=0.5"),
        Case((X3, y3, 1000.0), label="n=20 overlapping points, a large C=1000"),
        Case((X4, y4, 2.0), label="repeated points with opposite labels, C=2"),
    ]


def _svm_mirrored_cases(rng) -> list:
    """The analogy of chapter 4: x_j = mu_E - mu_j labelled +1, mirrored as -x_j labelled -1.

    By symmetry b = 0 is optimal. C is drawn below the hard-margin regime, so that slacks
    (and the factor 2 of the textbook convention) matter.
    """
    from ._common import expert_and_policies

    out = []
    for _ in range(200):
        if len(out) == 3:
            break
        _, mu_E, mus = expert_and_policies(rng, int(rng.integers(3, 7)))
        D = mu_E - mus
        X, y = np.vstack([D, -D]), np.r_[np.ones(len(D)), -np.ones(len(D))]
        hard = _solve(X, y, 1.0, slack="none")
        if hard is None:
            continue
        # Slack becomes worth buying once C is of the order of ||w_hard||^2 / n.
        C = float(np.exp(rng.uniform(np.log(0.05), np.log(0.5)))) * float(hard[0] @ hard[0]) / len(D)
        ref = irl_lab.soft_svm(X, y, C)
        if _separated(X, y, C, ref, hard=True, bias=False) and student_solvable(X, y, C, reference=ref):
            out.append(Case((X, y, C), label=f"mirrored feature-expectation differences of {len(D)} policies "
                                             f"(k={D.shape[1]}), C={C:.3g}"))
    if len(out) < 3:
        raise RuntimeError("hidden-case generator found too few mirrored data sets")
    return out


def _svm_visible() -> list:
    rng = np.random.default_rng(1)  # the chapter's two clouds
    X = np.vstack([rng.normal([1.0, 1.0], 0.8, size=(20, 2)), rng.normal([-1.0, -0.6], 0.8, size=(20, 2))])
    y = np.r_[np.ones(20), -np.ones(20)]
    r2 = visible_rng("soft_svm")
    X2, y2 = _blobs(r2, 15, 3, gap=4.0, spread=0.8)
    return [
        Case((np.array([[2.0, 2.0], [0.0, 0.0], [2.0, 0.0]]), np.array([1.0, -1.0, -1.0]), 10.0),
             label="three points, C=10"),
        Case((X, y, 1.0), label="the chapter's two clouds, C=1"),
        Case((X2, y2, 0.05), label="n=15 points in d=3, separable, C=0.05"),
    ]


_SVM = GradedFunction(
    name="soft_svm",
    reference=irl_lab.soft_svm,
    checks=(
        Check("overlapping classes", 2, _svm_overlap_cases),
        Check("separable classes, small C", 1, _svm_separable_cases),
        Check("edge cases", 1, _svm_edge_cases),
        Check("mirrored data, the IRL analogy", 1, _svm_mirrored_cases),
    ),
    visible=_svm_visible,
    judge=_judge_svm,
    forbidden=("irl_lab.svm.soft_svm",),
    allowed="numpy, cvxpy (cp.Variable, cp.sum_squares, cp.multiply), types.SimpleNamespace or "
            "irl_lab.SVMResult to package the answer",
    allow=("SVMResult",),
    shared=("SVMResult",),
    output={"attrs": ["w", "b", "xi", "objective"]},
)

EXERCISE = Exercise(
    name="04_svm_analogy",
    title="The soft-margin SVM in cvxpy",
    chapter="../book/04_svm_analogy.md",
    functions=(_SVM,),
    context=("feature_expectations", "optimal_policy", "max_margin_step", "mix_policies", "worlds"),
    # The cvxpy wrapper and the validators: soft_svm's reference reaches them, and so does the
    # notebook's max-margin comparison (exercises 3 and 5, graded there).
    shared=("irl_lab._cvx", "irl_lab._validation"),
)
