"""A correct notebook never pays for a solver's luck: the model solutions of the cvxpy exercises,
which call ``problem.solve()`` with cvxpy's default solver as a student would, pass every hidden
case for many secrets (hidden cases change with each notebook file; a fixed secret would test one
draw). Before ``svm_analogy.student_solvable``, OSQP stopped at its iteration limit on about one
C = 1000 edge case in twenty, or missed the tolerance on w on a small edge case, and a correct
notebook lost a point (the class-folder test, once in a few runs)."""
from __future__ import annotations

import re
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

import irl_lab
from irl_lab.grading import checks as C
from irl_lab.grading.exercises import svm_analogy

from ._support import SOLUTIONS

# Twelve draws, plus four on which the soft SVM's edge cases used to fail the default-solver
# solution: 46 and 56 (OSQP's status optimal_inaccurate and user_limit at C = 1000), 44 and 244
# (w off by more than W_TOL on the repeated points and on the single feature).
SECRETS = [f"fairness-{i}".encode() for i in (*range(12), 44, 46, 56, 244)]


def solution_function(exercise: str, name: str):
    """``name`` as defined in the model solution's code cell (the cell holds only definitions)."""
    text = (SOLUTIONS / f"{exercise}.solution.md").read_text()
    cells = re.findall(r"```\{code-cell\}[^\n]*\n(.*?)```", text, re.S)
    (cell,) = [c for c in cells if re.search(rf"^def {name}\(", c, re.M)]
    import cvxpy as cp

    namespace = {"np": np, "cp": cp, "irl_lab": irl_lab, "SimpleNamespace": SimpleNamespace}
    exec(compile(cell, f"{exercise}.solution.md", "exec"), namespace)
    return namespace[name]


@pytest.mark.parametrize("exercise, name", [("03_max_margin_objective", "max_margin_step"),
                                            ("04_svm_analogy", "soft_svm"),
                                            ("05_max_margin_irl", "mix_policies")])
def test_the_default_solver_solution_passes_every_hidden_case_of_many_secrets(exercise, name):
    ex = C.exercise(exercise)
    f, student = ex.function(name), solution_function(exercise, name)
    failures = []
    for secret in SECRETS:
        for chk in f.checks:
            for case in C.hidden_cases(ex.name, f.name, chk.title, secret):
                args, kwargs = case.materialised()
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        verdict = f.judge(case, f.to_data(student(*args, **kwargs)))
                except RuntimeError as e:  # the solution's own status check
                    verdict = str(e)
                if verdict is not None:
                    failures.append((secret, chk.title, case.label, verdict))
    assert not failures, failures[:5]


def test_student_solvable_rejects_a_data_set_osqp_cannot_finish():
    # Found by drawing C = 1000 edge-case data sets until OSQP (cvxpy's defaults) stopped at its
    # iteration limit: the filter must say no, and a well-posed easy set must pass.
    import cvxpy as cp

    rng = np.random.default_rng(0)
    bad = None
    for _ in range(400):
        X, y = svm_analogy._blobs(rng, 20, 2, gap=1.0, spread=1.0)
        w, b, xi = cp.Variable(2), cp.Variable(), cp.Variable(20)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(w) + 1000.0 * cp.sum(xi)),
                          [cp.multiply(y, X @ w + b) >= 1 - xi, xi >= 0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver="OSQP")
        if prob.status != cp.OPTIMAL:
            bad = (X, y)
            break
    assert bad is not None, "no hard data set found: the test lost its witness"
    assert not svm_analogy.student_solvable(*bad, 1000.0)
    X, y = svm_analogy._blobs(np.random.default_rng(1), 20, 2, gap=6.0, spread=0.5)
    assert svm_analogy.student_solvable(X, y, 1.0)
