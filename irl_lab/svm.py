"""The primal soft-margin SVM of the lecture's SVM analogy (eq. 18-19, §3.1.1).

The lecture sets max-margin IRL (eq. 20-27) beside the soft-margin SVM::

    min_{w, b, xi}  ||w||^2 + C sum_i xi_i                       (eq. 18)
    s.t.            y_i (w . x_i + b) >= 1 - xi_i,  xi_i >= 0     (eq. 19)

Two notes on the lecture's text:

* eq. 18 is implemented **as written**, with ``||w||^2`` and no ``1/2``. The
  conventional ``(1/2)||w||^2 + C' sum xi`` has the same minimiser with
  ``C' = C / 2`` (multiply eq. 18 by 1/2), so the ``1/2`` only rescales ``C``
  by 2. Its dual variables are ``alpha' = alpha / 2``.
* eq. 19 omits ``xi_i >= 0``; without it the problem is unbounded (any
  ``xi_i -> -inf`` lowers the objective), so it is included (an erratum).

Dual (derived for eq. 18 as written; stationarity of the Lagrangian in ``w``
gives ``2 w = sum_i alpha_i y_i x_i``)::

    max_alpha  sum_i alpha_i - (1/4) || sum_i alpha_i y_i x_i ||^2
    s.t.       0 <= alpha_i <= C,   sum_i alpha_i y_i = 0

with ``w = (1/2) sum_i alpha_i y_i x_i`` and the KKT conditions
``alpha_i (y_i f(x_i) - 1 + xi_i) = 0``, ``(C - alpha_i) xi_i = 0``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._cvx import check_solver, cp, solve, solver_stats
from ._validation import check_number

__all__ = ["SVMResult", "hinge_objective", "soft_svm"]


@dataclass
class SVMResult:
    """What :func:`soft_svm` returns.

    Attributes
    ----------
    w : ndarray (d,)
        Weight vector.
    b : float
        Bias. Unique except in degenerate cases (no multiplier strictly
        between 0 and C), where any value in an interval is optimal.
    xi : ndarray (n,)
        Slacks ``xi_i = max(0, 1 - y_i (w . x_i + b))`` at the optimum.
    alpha : ndarray (n,)
        Lagrange multipliers of the margin constraints (eq. 19) in the
        scaling of eq. 18: ``w = (1/2) sum_i alpha_i y_i x_i``,
        ``0 <= alpha_i <= C``. Read from the solver's dual solution.
    objective : float
        ``||w||^2 + C sum xi`` at the optimum.
    margin : float
        Geometric width of the margin band, ``2 / ||w||`` (``inf`` if ``w = 0``).
    functional_margins : ndarray (n,)
        ``y_i (w . x_i + b)``.
    support : bool ndarray (n,)
        Support vectors: ``alpha_i > 1e-6 C``.
    C : float
    status : str
        cvxpy's status (always ``"optimal"``; anything else raises).
    solver : str
    solver_stats : dict
        Solve time and iteration count reported by the solver (a QP has no
        outer iterations, so this stands in for a history).
    """

    w: np.ndarray
    b: float
    xi: np.ndarray
    alpha: np.ndarray
    objective: float
    margin: float
    functional_margins: np.ndarray
    support: np.ndarray
    C: float
    status: str
    solver: str
    solver_stats: dict = field(default_factory=dict)

    def decision_function(self, X) -> np.ndarray:
        """``w . x + b`` for each row of ``X`` (m, d)."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.w.shape[0]:
            raise ValueError(f"X must have shape (m, {self.w.shape[0]}), got shape {X.shape}")
        return X @ self.w + self.b

    def predict(self, X) -> np.ndarray:
        """Labels in {-1, +1}: the sign of :meth:`decision_function`, 0 mapped to +1."""
        return np.where(self.decision_function(X) >= 0, 1, -1)


def _validate(X, y, C) -> tuple[np.ndarray, np.ndarray, float]:
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("X must be a numeric array of shape (n, d)") from None
    if X.ndim != 2 or X.shape[0] < 2 or X.shape[1] < 1:
        raise ValueError(f"X must have shape (n, d) with n >= 2 and d >= 1, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        i, j = (int(v) for v in np.argwhere(~np.isfinite(X))[0])
        raise ValueError(f"X has a non-finite entry {X[i, j]!r} at ({i}, {j})")
    y_arr = np.asarray(y)
    if y_arr.shape != (X.shape[0],):
        raise ValueError(f"y must have shape ({X.shape[0]},) to match X, got shape {y_arr.shape}")
    try:
        y_f = y_arr.astype(float)
    except (TypeError, ValueError):
        raise ValueError("y must hold the labels -1 and +1") from None
    bad = ~np.isin(y_f, (-1.0, 1.0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"y must hold only -1 and +1, got {y_arr[i]!r} at index {i}")
    if np.all(y_f == y_f[0]):
        raise ValueError(f"y must contain both classes -1 and +1, got only {int(y_f[0]):+d}")
    C = check_number(C, "C", minimum=0.0, strict=True)
    return X, y_f, C


def soft_svm(X, y, C: float, *, solver: str = "CLARABEL") -> SVMResult:
    """Primal soft-margin SVM, the lecture's eq. 18-19, solved as a QP with cvxpy.

    Minimises ``||w||^2 + C sum_i xi_i`` subject to
    ``y_i (w . x_i + b) >= 1 - xi_i`` and ``xi_i >= 0`` (see the module
    docstring for the missing ``1/2`` and the missing ``xi >= 0`` of the
    lecture). Equivalent to the conventional SVM with ``C' = C / 2``.

    Parameters
    ----------
    X : ndarray (n, d)
        Inputs, ``n >= 2``.
    y : ndarray (n,)
        Labels, each ``-1`` or ``+1``, both classes present.
    C : float
        Slack penalty, ``C > 0``.
    solver : str
        cvxpy QP solver: ``"CLARABEL"`` (default) or ``"OSQP"`` (lower accuracy).

    Returns
    -------
    SVMResult
        ``w``, ``b``, slacks ``xi``, multipliers ``alpha``, the margin
        ``2 / ||w||`` and the support-vector mask.

    Raises
    ------
    ValueError
        Bad shapes, labels outside {-1, +1} or a single class, ``C <= 0``, an
        unknown solver.
    irl_lab.SolverError
        If the solver fails or its status is not optimal.
    """
    X, y, C = _validate(X, y, C)
    solver = check_solver(solver)
    n, d = X.shape
    w = cp.Variable(d, name="w")
    b = cp.Variable(name="b")
    xi = cp.Variable(n, name="xi")
    margin_con = cp.multiply(y, X @ w + b) >= 1 - xi
    problem = cp.Problem(cp.Minimize(cp.sum_squares(w) + C * cp.sum(xi)), [margin_con, xi >= 0])
    solve(problem, solver, f"soft_svm, the QP of eq. 18-19 (n={n}, d={d}, C={C})",
          why=lambda status: "the QP is always feasible and bounded, so this is a numerical failure: "
                             "try solver='CLARABEL' or rescale X")
    w_v = np.asarray(w.value, dtype=float)
    b_v = float(b.value)
    f = y * (X @ w_v + b_v)
    # Slacks from their closed form: the solver's xi can carry -1e-9 round-off.
    xi_v = np.maximum(0.0, 1.0 - f)
    alpha = np.clip(np.asarray(margin_con.dual_value, dtype=float), 0.0, C)
    norm_w = float(np.linalg.norm(w_v))
    return SVMResult(
        w=w_v,
        b=b_v,
        xi=xi_v,
        alpha=alpha,
        objective=float(problem.value),
        margin=2.0 / norm_w if norm_w > 0 else np.inf,
        functional_margins=f,
        support=alpha > 1e-6 * C,
        C=C,
        status=problem.status,
        solver=solver,
        solver_stats=solver_stats(problem, solver),
    )


def hinge_objective(theta, X, *, lam: float, margins=1.0) -> float:
    """The regularised hinge objective of eq. 40, with the slacks of eq. 34-37 eliminated.

    ``(lam / 2) ||theta||^2 + (1/n) sum_i max(0, margins_i - theta . x_i)``.

    Each row ``x_i`` is one data point already multiplied by its label, the
    form max-margin IRL gives it (``x_i = mu(pi*) - mu(pi_i)``, every label
    +1, no bias; chapter 4). With ``margins = 1`` this is eq. 40 and the
    finite-set soft-margin problem eq. 34-35 after substituting the smallest
    feasible slacks ``xi_i = max(0, 1 - theta . x_i)``; with per-row
    ``margins = l(pi*, pi_i)`` it is the structured version eq. 37. The
    regulariser is placed as in eq. 39-40 (``lam/2``, averaged hinges), so
    ``lam`` means what it means in :func:`irl_lab.mmp`; eq. 34's own
    ``lambda_34 ||theta||^2 + sum_i xi_i`` has the same minimisers for
    ``lambda_34 = n * lam / 2``.

    Parameters
    ----------
    theta : float ndarray (k,)
        The point of evaluation.
    X : float ndarray (n, k)
        Labelled data points, one per row.
    lam : float
        Regularisation weight, ``>= 0``.
    margins : float or float ndarray (n,)
        Required margin of each row, ``>= 0`` (1 for the fixed margin).

    Returns
    -------
    float
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[0] == 0 or not np.all(np.isfinite(X)):
        raise ValueError(f"X must be a finite (n, k) array with n >= 1, got shape {X.shape}")
    w = np.asarray(theta, dtype=float)
    if w.shape != (X.shape[1],) or not np.all(np.isfinite(w)):
        raise ValueError(f"theta must be a finite vector of shape ({X.shape[1]},), got {w.shape}")
    lam = check_number(lam, "lam", minimum=0.0)
    m = np.broadcast_to(np.asarray(margins, dtype=float), (X.shape[0],))
    if not np.all(np.isfinite(m)) or m.min() < 0:
        raise ValueError("margins must be finite and >= 0, one per row of X (or a scalar)")
    return float(0.5 * lam * w @ w + np.maximum(0.0, m - X @ w).mean())
