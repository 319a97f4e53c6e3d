"""The projection method's RL step is warm-started (previous policy, its values under the new
reward); the certified optimal plan must not depend on it: warm-started runs equal cold ones."""
from __future__ import annotations

import numpy as np
import pytest

import irl_lab
import irl_lab.max_margin as max_margin
from irl_lab.worlds import abbeel_ng


@pytest.mark.parametrize("size, seed", [(16, 0), (16, 1), (16, 2), (32, 0)])  # 32^2: the warm-up path
def test_warm_started_projection_equals_cold(size, seed, monkeypatch):
    w = abbeel_ng(size=size, macro=size // 4, rng=np.random.default_rng(seed))
    mdp = w.mdp
    mu_e = irl_lab.feature_expectations(mdp, irl_lab.optimal_policy(mdp, theta=w.theta), normalize=True)
    warm = irl_lab.max_margin_irl(mdp, mu_e, method="projection", epsilon=1e-6, max_iter=15, normalize=True)
    seen = []
    cold_pi = max_margin.policy_iteration

    def cold(mdp_, *, theta=None, initial_policy=None, initial_values=None, **kw):
        seen.append(initial_policy is not None and initial_values is not None)
        return cold_pi(mdp_, theta=theta, **kw)  # drop the warm start

    monkeypatch.setattr(max_margin, "policy_iteration", cold)
    cold_run = irl_lab.max_margin_irl(mdp, mu_e, method="projection", epsilon=1e-6, max_iter=15, normalize=True)
    assert seen and all(seen)  # the loop does pass a warm start, which this run dropped
    assert warm.n_iter == cold_run.n_iter
    for a, b in zip(warm.policies, cold_run.policies):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(warm.mus, cold_run.mus, rtol=0, atol=1e-12)
    np.testing.assert_allclose(warm.thetas, cold_run.thetas, rtol=0, atol=1e-10)
