"""Tests of irl_lab.soft_svm, the primal soft-margin SVM of the lecture's eq. 18-19.

Independent references, all with scipy (not cvxpy): the dual QP derived for
eq. 18 as written (``||w||^2``, no 1/2), solved by SLSQP; the primal solved by
SLSQP; the conventional ``(1/2)||w||^2 + (C/2) sum xi`` form; and the
hard-margin SVM for separable data.
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

import irl_lab
from irl_lab import soft_svm


# ------------------------------------------------------------- scipy oracles
def _check_slsqp(res):
    # Status 8 ("positive directional derivative in linesearch") means SLSQP cannot improve at
    # machine precision; the tests' comparisons of objectives then decide whether it converged.
    assert res.success or res.status == 8, res.message


def dual_by_slsqp(X, y, C):
    """Solve max sum(a) - 1/4 ||sum a_i y_i x_i||^2, 0 <= a <= C, a.y = 0 (the dual of eq. 18)."""
    n = len(y)
    K = (y[:, None] * X) @ (y[:, None] * X).T

    def neg(a):
        return -(a.sum() - 0.25 * a @ K @ a)

    def grad(a):
        return -(np.ones(n) - 0.5 * K @ a)

    res = minimize(
        neg, np.zeros(n), jac=grad, method="SLSQP",
        bounds=[(0.0, C)] * n,
        constraints=[{"type": "eq", "fun": lambda a: a @ y, "jac": lambda a: y.astype(float)}],
        options={"ftol": 1e-12, "maxiter": 2000},
    )
    _check_slsqp(res)
    return res.x, -res.fun


def primal_by_slsqp(X, y, C, half=False):
    """Solve min c_w ||w||^2 + C' sum xi s.t. y(w.x + b) >= 1 - xi, xi >= 0 by SLSQP.

    ``half=True`` is the conventional form ``(1/2)||w||^2 + (C/2) sum xi``.
    """
    n, d = X.shape
    cw, cx = (0.5, C / 2) if half else (1.0, C)

    def f(z):
        w, xi = z[:d], z[d + 1:]
        return cw * w @ w + cx * xi.sum()

    def g(z):
        out = np.zeros_like(z)
        out[:d] = 2 * cw * z[:d]
        out[d + 1:] = cx
        return out

    A = np.hstack([y[:, None] * X, y[:, None], np.eye(n)])  # A z - 1 >= 0
    cons = [{"type": "ineq", "fun": lambda z: A @ z - 1.0, "jac": lambda z: A}]
    z0 = np.concatenate([np.zeros(d + 1), np.ones(n)])
    res = minimize(f, z0, jac=g, method="SLSQP", constraints=cons,
                   bounds=[(None, None)] * (d + 1) + [(0.0, None)] * n,
                   options={"ftol": 1e-12, "maxiter": 2000})
    _check_slsqp(res)
    return res.x[:d], res.x[d], res.x[d + 1:], res.fun


def hard_margin_by_slsqp(X, y):
    n, d = X.shape
    A = np.hstack([y[:, None] * X, y[:, None]])
    res = minimize(lambda z: z[:d] @ z[:d], np.zeros(d + 1), jac=lambda z: np.r_[2 * z[:d], 0.0],
                   method="SLSQP", constraints=[{"type": "ineq", "fun": lambda z: A @ z - 1.0, "jac": lambda z: A}],
                   options={"ftol": 1e-12, "maxiter": 2000})
    _check_slsqp(res)
    return res.x[:d], res.x[d]


def noisy_data(rng, n=16, d=2, noise=0.7):
    X = rng.normal(size=(n, d))
    w_true = rng.normal(size=d)
    y = np.where(X @ w_true + noise * rng.normal(size=n) > 0, 1.0, -1.0)
    if np.all(y == y[0]):
        y[0] = -y[0]
    return X, y


def separable_data(rng, n=20, d=2, gap=0.5):
    w = rng.normal(size=d)
    w /= np.linalg.norm(w)
    X = rng.normal(size=(n, d))
    s = X @ w
    y = np.where(s >= 0, 1.0, -1.0)
    X += np.outer(y * gap, w)  # push each point gap away from the hyperplane w.x = 0
    return X, y


def check_kkt(res, X, y, C, alpha, tol):
    """Stationarity, feasibility and complementary slackness of eq. 18-19 with multipliers ``alpha``."""
    f = y * (X @ res.w + res.b)
    assert np.all(alpha >= -tol) and np.all(alpha <= C + tol)
    assert abs(alpha @ y) <= tol * (1 + C * len(y))
    np.testing.assert_allclose(res.w, 0.5 * (alpha * y) @ X, atol=tol * (1 + C * np.abs(X).max() * len(y)))
    assert np.all(f >= 1 - res.xi - tol)
    assert np.all(res.xi >= 0)
    np.testing.assert_allclose(alpha * (f - 1 + res.xi), 0.0, atol=tol * (1 + C))
    np.testing.assert_allclose((C - alpha) * res.xi, 0.0, atol=tol * (1 + C))


# -------------------------------------------------------------------- tests
@pytest.mark.parametrize("seed,C", [(0, 1.0), (1, 0.1), (2, 10.0), (3, 0.5)])
def test_matches_independent_dual(seed, C):
    X, y = noisy_data(np.random.default_rng(seed))
    res = soft_svm(X, y, C)
    alpha, dual_obj = dual_by_slsqp(X, y, C)
    # Strong duality: the primal optimum equals the dual optimum.
    assert res.objective == pytest.approx(dual_obj, rel=1e-6, abs=1e-8)
    # w from the dual, with the 1/2 that eq. 18's ||w||^2 (no 1/2) produces.
    np.testing.assert_allclose(res.w, 0.5 * (alpha * y) @ X, atol=1e-5 * (1 + np.abs(res.w).max()))
    # The primal solution is KKT with the independently computed multipliers ...
    check_kkt(res, X, y, C, alpha, tol=1e-5)
    # ... and with the multipliers the solver returned.
    check_kkt(res, X, y, C, res.alpha, tol=1e-6)
    # Objective as reported equals the formula at the returned point.
    assert res.objective == pytest.approx(res.w @ res.w + C * res.xi.sum(), rel=1e-7, abs=1e-9)
    # b from any multiplier strictly inside (0, C): y_i (w.x_i + b) = 1 there.
    free = (alpha > 1e-3 * C) & (alpha < C * (1 - 1e-3))
    for i in np.flatnonzero(free):
        assert res.b == pytest.approx(y[i] - X[i] @ res.w, abs=1e-4)


@pytest.mark.parametrize("seed,C", [(4, 1.0), (5, 3.0)])
def test_matches_scipy_primal_and_conventional_form(seed, C):
    X, y = noisy_data(np.random.default_rng(seed), n=12, d=3)
    res = soft_svm(X, y, C)
    w, b, xi, obj = primal_by_slsqp(X, y, C)
    assert res.objective == pytest.approx(obj, rel=1e-6)
    np.testing.assert_allclose(res.w, w, atol=1e-4)
    # The conventional 1/2 ||w||^2 with C/2 has the same minimiser (and half the objective).
    w_half, _, _, obj_half = primal_by_slsqp(X, y, C, half=True)
    np.testing.assert_allclose(res.w, w_half, atol=1e-4)
    assert obj_half == pytest.approx(res.objective / 2, rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_separable_data_has_zero_slack(seed):
    X, y = separable_data(np.random.default_rng(seed))
    w_hard, b_hard = hard_margin_by_slsqp(X, y)
    # Soft equals hard margin exactly when C >= every hard-margin multiplier; derive it from the dual.
    alpha_hard, _ = dual_by_slsqp(X, y, 1e6)
    C = 2.0 * alpha_hard.max() + 1.0
    res = soft_svm(X, y, C)
    assert np.all(res.xi <= 1e-7)
    assert np.all(res.functional_margins >= 1 - 1e-7)  # every point on or outside the margin
    np.testing.assert_allclose(res.w, w_hard, atol=1e-5)
    assert res.margin == pytest.approx(2 / np.linalg.norm(w_hard), rel=1e-5)
    assert np.array_equal(res.predict(X), y)
    # Support vectors lie on the margin: y f(x) = 1.
    np.testing.assert_allclose(res.functional_margins[res.support], 1.0, atol=1e-6)
    assert res.support.sum() >= 2


def test_small_C_on_separable_data_trades_margin_for_slack():
    X, y = separable_data(np.random.default_rng(7), gap=0.1)
    big = soft_svm(X, y, 1e4)
    small = soft_svm(X, y, 1e-3)
    assert small.margin > big.margin
    assert small.xi.sum() > 0
    # With C = 1e-3 the multipliers sit at their bound C on every violator.
    viol = small.xi > 1e-3
    np.testing.assert_allclose(small.alpha[viol], 1e-3, rtol=1e-4)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 14), d=st.integers(1, 3),
       logC=st.floats(-2.0, 2.0))
def test_kkt_on_random_data(seed, n, d, logC):
    rng = np.random.default_rng(seed)
    X, y = noisy_data(rng, n=n, d=d, noise=rng.uniform(0, 2))
    C = 10.0 ** logC
    res = soft_svm(X, y, C)
    check_kkt(res, X, y, C, res.alpha, tol=1e-6 * (1 + C))
    alpha, dual_obj = dual_by_slsqp(X, y, C)
    assert res.objective == pytest.approx(dual_obj, rel=1e-5, abs=1e-7)
    np.testing.assert_allclose(res.xi, np.maximum(0, 1 - y * (X @ res.w + res.b)), atol=1e-12)


def test_osqp_agrees_with_clarabel():
    X, y = noisy_data(np.random.default_rng(11))
    a = soft_svm(X, y, 1.0)
    b = soft_svm(X, y, 1.0, solver="OSQP")
    assert b.objective == pytest.approx(a.objective, rel=1e-3)


@pytest.mark.parametrize(
    "X,y,C,match",
    [
        (np.ones(4), [1, -1, 1, -1], 1.0, "X must have shape"),
        (np.ones((1, 2)), [1], 1.0, "X must have shape"),
        (np.ones((3, 2)), [1, -1], 1.0, "y must have shape"),
        (np.ones((3, 2)), [1, 0, 1], 1.0, r"y must hold only -1 and \+1"),
        (np.ones((3, 2)), [1, 2, -1], 1.0, r"y must hold only -1 and \+1"),
        (np.ones((3, 2)), [1, 1, 1], 1.0, "both classes"),
        (np.ones((3, 2)), [1, -1, 1], 0.0, "C must be positive"),
        (np.ones((3, 2)), [1, -1, 1], -1.0, "C must be positive"),
        (np.ones((3, 2)), [1, -1, 1], np.inf, "C must be positive"),
        (np.ones((3, 2)), [1, -1, 1], "big", "C must be a positive number"),
        (np.array([[0.0, 1.0], [np.nan, 0.0], [1.0, 1.0]]), [1, -1, 1], 1.0, "non-finite"),
    ],
)
def test_bad_arguments(X, y, C, match):
    with pytest.raises(ValueError, match=match):
        soft_svm(X, y, C)


def test_unknown_solver_and_prediction_shape():
    X, y = noisy_data(np.random.default_rng(0))
    with pytest.raises(ValueError, match="solver"):
        soft_svm(X, y, 1.0, solver="NOPE")
    res = soft_svm(X, y, 1.0)
    with pytest.raises(ValueError, match="X must have shape"):
        res.decision_function(np.ones((2, 5)))


def test_solver_failure_raises(monkeypatch):
    """A non-optimal status must raise, naming the solver and the status (never a None answer)."""
    X, y = noisy_data(np.random.default_rng(0))

    monkeypatch.setattr(cp.Problem, "solve", lambda self, *args, **kwargs: None)
    monkeypatch.setattr(cp.Problem, "status", property(lambda self: "optimal_inaccurate"))
    with pytest.raises(irl_lab.SolverError, match="CLARABEL.*optimal_inaccurate"):
        soft_svm(X, y, 1.0)
