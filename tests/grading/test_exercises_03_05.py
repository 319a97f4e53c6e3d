"""Exercises 3 (the max-margin objective) and 5 (max-margin IRL): wrong submissions get the partial
scores and reasons intended, the judges accept answers computed here by other methods (NNLS, least
squares) and diagnose mistakes, and the hidden cases stay secret."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

from irl_lab.grading import checks as C

from ._exercises import assert_graded_as, assert_hidden_cases_are_secret, grade_wrong

EX3 = C.exercise("03_max_margin_objective")
EX5 = C.exercise("05_max_margin_irl")

WRONG3 = {
    "03_mm_sign_flipped": {"max_margin_step: the expert against random policies": "wrong sign of the margin",
                           "max_margin_step: a single competing policy": "wrong sign of the margin"},
    "03_mm_last_policy_only": {"max_margin_step: the expert against random policies": "only the newest",
                               "max_margin_step: the expert inside the hull": "only the newest"},
}
WRONG5 = {
    "05_proj_no_clip": {"projection_step: clipping α to [0, 1]": "α was not clipped to [0, 1]",
                        "projection_step: edge cases": "α was not clipped to [0, 1]"},
    "05_proj_wrong_denominator": {
        "projection_step: steps of the projection method": "the denominator is the squared length of the step",
        "projection_step: clipping α to [0, 1]": "the denominator is the squared length of the step",
        "projection_step: edge cases": "contains nan"},
    "05_mix_no_sum_constraint": {"mix_policies": "not 1: the mixture's probabilities must add up to one"},
    "05_mix_closest_vertex": {"mix_policies": "you picked the single policy closest to μ_E",
                              # right whenever the nearest point is a vertex, as it may be here
                              "mix_policies: a single policy, repeated policies": None},
}


@pytest.fixture(scope="module")
def wrong3():
    return grade_wrong(EX3.name, WRONG3)


@pytest.fixture(scope="module")
def wrong5():
    return grade_wrong(EX5.name, WRONG5)


@pytest.mark.parametrize("name", sorted(WRONG3))
def test_wrong_submission_exercise_3(wrong3, name):
    assert_graded_as(wrong3[name], EX3, WRONG3[name])


@pytest.mark.parametrize("name", sorted(WRONG5))
def test_wrong_submission_exercise_5(wrong5, name):
    assert_graded_as(wrong5[name], EX5, WRONG5[name])


@pytest.mark.parametrize("ex, table", [(EX3, WRONG3), (EX5, WRONG5)], ids=["03", "05"])
def test_every_graded_function_has_a_wrong_submission(ex, table):
    assert {key.split(":")[0] for spec in table.values() for key in spec} == {f.name for f in ex.functions}


@pytest.mark.parametrize("ex", [EX3, EX5], ids=["03", "05"])
def test_hidden_cases_are_secret_and_not_the_visible_ones(ex):
    assert_hidden_cases_are_secret(ex)


# -- judges against answers and mistakes computed here by other methods ----------------------
FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def hull_projection(M, x, rho=1e4):
    """Closest point of conv(rows of M) to x, by NNLS with a heavily weighted sum-to-one row."""
    w, _ = nnls(np.vstack([M.T, rho * np.ones(len(M))]), np.concatenate([x, [rho]]), maxiter=100 * len(M))
    w /= w.sum()
    return w, w @ M


@FAST
@given(seed=st.integers(0, 2**31), n=st.integers(1, 5), k=st.integers(2, 4))
def test_max_margin_judge_accepts_the_hull_distance_and_names_the_flipped_sign(seed, n, k):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, k))
    mu_E = 3 * rng.normal(size=k)
    case = C.Case((mu_E, M), label="t")
    judge = EX3.function("max_margin_step").judge
    _, p = hull_projection(M, mu_E)
    d = float(np.linalg.norm(mu_E - p))
    if d < 1e-2:
        return
    # Duality: the optimal theta points from the nearest hull point to mu_E, and t is the distance.
    assert judge(case, ((mu_E - p) / d, np.asarray(d))) is None
    assert "wrong sign of the margin" in judge(case, (-(mu_E - p) / d, np.asarray(d)))
    assert "exceeds 1" in judge(case, (2 * (mu_E - p) / d, np.asarray(2 * d)))
    assert "shape" in judge(case, (np.zeros(k + 1), np.asarray(d)))


@FAST
@given(seed=st.integers(0, 2**31), k=st.integers(1, 4))
def test_projection_judge_accepts_least_squares_and_names_the_missing_clip(seed, k):
    rng = np.random.default_rng(seed)
    mu_E, bar, new = rng.normal(size=(3, k))
    step = new - bar
    # The line search as a 1-D least-squares problem, then the clip.
    a = float(np.linalg.lstsq(step[:, None], mu_E - bar, rcond=None)[0][0])
    case = C.Case((mu_E, bar, new), label="t")
    judge = EX5.function("projection_step").judge
    clipped = bar + min(max(a, 0.0), 1.0) * step
    assert judge(case, (clipped, mu_E - clipped)) is None
    if not 0.0 <= a <= 1.0 and abs(min(max(a, 0), 1) - a) * np.linalg.norm(step) > 1e-3:
        free = bar + a * step
        assert "not clipped" in judge(case, (free, mu_E - free))
    if np.linalg.norm(mu_E - clipped) > 1e-3:
        assert "wrong sign" in judge(case, (clipped, clipped - mu_E))


@FAST
@given(seed=st.integers(0, 2**31), n=st.integers(2, 6), k=st.integers(2, 4))
def test_mixture_judge_accepts_nnls_and_names_the_usual_mistakes(seed, n, k):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, k))
    mu_E = 2 * rng.normal(size=k)
    case = C.Case((mu_E, M), label="t")
    judge = EX5.function("mix_policies").judge

    def out(w, mu=None, d=None):
        mu = w @ M if mu is None else mu
        return {"weights": w, "mu": mu, "distance": np.asarray(np.linalg.norm(mu_E - mu) if d is None else d)}

    w, p = hull_projection(M, mu_E)
    assert judge(case, out(w)) is None
    assert "sum to" in judge(case, out(2 * w))
    assert "is negative" in judge(case, out(w + 1.5 * (np.eye(n)[1] - np.eye(n)[0])))
    d = np.linalg.norm(mu_E - p)
    if abs(d - d * d) > 1e-2:
        assert "squared distance" in judge(case, out(w, d=d * d))
    i = int(np.argmin(np.linalg.norm(M - mu_E, axis=1)))
    if np.linalg.norm(M[i] - p) > 1e-2:
        assert "single policy closest" in judge(case, out(np.eye(n)[i]))
