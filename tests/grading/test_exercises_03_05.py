"""Exercises 3 (the max-margin objective) and 5 (max-margin IRL): the judges accept answers computed
here by other methods (NNLS, least squares) and diagnose mistakes (wrong submissions and hidden cases:
test_exercises.py, over the registry)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

from irl_lab.grading import checks as C

EX3 = C.exercise("03_max_margin_objective")
EX5 = C.exercise("05_max_margin_irl")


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
