"""Exercise 4 (the soft-margin SVM): the judge accepts other solvers and any optimal bias and
diagnoses the usual slips (wrong submissions and hidden cases: test_exercises.py, over the registry)."""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from irl_lab.grading import checks as C

EX = C.exercise("04_svm_analogy")


def _svm(X, y, C, half=False, solver="OSQP"):
    n, d = X.shape
    w, b, xi = cp.Variable(d), cp.Variable(), cp.Variable(n)
    obj = (0.5 if half else 1.0) * cp.sum_squares(w) + C * cp.sum(xi)
    cp.Problem(cp.Minimize(obj), [cp.multiply(y, X @ w + b) >= 1 - xi, xi >= 0]).solve(solver=solver)
    w, b = np.asarray(w.value), float(b.value)
    xi = np.maximum(0, 1 - y * (X @ w + b))
    return {"w": w, "b": np.asarray(b), "xi": xi, "objective": np.asarray(w @ w + C * xi.sum())}


@pytest.mark.parametrize("seed", range(4))
def test_svm_judge_accepts_another_solver_and_names_the_half(seed):
    case = C.hidden_cases(EX.name, "soft_svm", "overlapping classes", bytes([seed]))[0]
    judge = EX.function("soft_svm").judge
    X, y, Cc = case.args
    good = _svm(X, y, Cc)
    assert judge(case, good) is None
    assert "without the ½" in judge(case, _svm(X, y, Cc, half=True))
    # The slacks and the objective must belong to the returned (w, b).
    assert "slack of point" in judge(case, {**good, "xi": good["xi"] + 0.5})
    half_obj = 0.5 * good["w"] @ good["w"] + Cc * good["xi"].sum()
    assert "½ in front" in judge(case, {**good, "objective": np.asarray(half_obj)})
    # A b far from optimal is caught through the objective it gives.
    assert "b is not" in judge(case, {**good, "b": np.asarray(float(good["b"]) + 1.0),
                                      "xi": np.maximum(0, 1 - y * (X @ good["w"] + float(good["b"]) + 1.0))})


def test_svm_judge_accepts_any_optimal_bias():
    # Two points per class on the x axis, one feature: with a tiny C the slack term is
    # linear in b over an interval where the classes balance, so b is not unique there.
    X = np.array([[-2.0], [-1.0], [1.0], [2.0]])
    y = np.array([-1.0, -1.0, 1.0, 1.0])
    case = C.Case((X, y, 1e-3), label="t")
    judge = EX.function("soft_svm").judge
    ref = _svm(X, y, 1e-3, solver="CLARABEL")
    for b in (-0.2, 0.0, 0.3):
        xi = np.maximum(0, 1 - y * (X @ ref["w"] + b))
        f = ref["w"] @ ref["w"] + 1e-3 * xi.sum()
        assert judge(case, {"w": ref["w"], "b": np.asarray(b), "xi": xi, "objective": np.asarray(f)}) is None
