"""Tests of irl_lab.smile (Ross & Bagnell 2010): mixture weights, the mixture, rollouts."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import irl_lab


@settings(max_examples=50, deadline=None)
@given(alpha=st.floats(0.01, 1.0), n=st.integers(1, 40))
def test_smile_weights_are_the_geometric_mixture(alpha, n):
    res = irl_lab.smile_weights(alpha, n)
    w, expert = res
    assert res.learner is w and res.expert == expert
    # Unroll Ross & Bagnell's update pi_n = pi_{n-1} + a (1-a)^(n-1) (pi_hat_n - pi*):
    # each new learner takes its share from the expert's weight only.
    coef = np.zeros(n + 1)  # coef[0]: expert, coef[j]: pi_hat_j
    coef[0] = 1.0
    for j in range(1, n + 1):
        step = alpha * (1 - alpha) ** (j - 1)
        coef[j] += step
        coef[0] -= step
    assert np.isclose(expert, coef[0])
    assert np.isclose(coef.sum(), 1.0)
    assert np.allclose(w, coef[1:] / coef[1:].sum())
    assert np.isclose(w.sum(), 1.0) and np.all(np.diff(w) <= 1e-15)


def test_smile_weights_bad_input():
    with pytest.raises(ValueError, match="alpha"):
        irl_lab.smile_weights(0.0, 3)
    with pytest.raises(ValueError, match="alpha"):
        irl_lab.smile_weights(1.5, 3)
    with pytest.raises(ValueError, match="n_iter"):
        irl_lab.smile_weights(0.5, 0)


def test_smile_policy_is_the_weighted_mixture_and_improves(rng):
    w = irl_lab.worlds.abbeel_ng(size=16, macro=4, rng=np.random.default_rng(2))
    mdp = w.mdp
    expert = irl_lab.optimal_policy(mdp, theta=w.theta)
    res = irl_lab.smile(mdp, expert, n_iter=8, n_trajectories=4, horizon=50, rng=rng, alpha=0.3, theta=w.theta)
    assert res.n_iter == 8 and len(res.policy_values) == 8
    mix = np.einsum("j,jsa->sa", res.weights, np.asarray(res.learners))
    assert np.allclose(res.policy, mix)
    assert np.allclose(res.policy.sum(axis=1), 1.0)
    # Each learner labels with the expert: at states it saw it plays the expert's action.
    for L in res.learners:
        seen = L.max(axis=1) == 1.0
        assert np.all(np.argmax(L[seen], axis=1) == expert[seen])
    assert np.isclose(res.policy_values[-1], float(mdp.initial @ irl_lab.state_values(mdp, res.policy, theta=w.theta)))
    assert res.policy_values[-1] <= res.expert_value + 1e-9
    assert res.policy_values[-1] > res.policy_values[0]


def test_smile_alpha_one_is_behaviour_cloning_of_the_last_round(rng):
    """alpha = 1: pi_n = pi_hat_n, and round 1 clones the expert's own rollouts."""
    w = irl_lab.worlds.abbeel_ng(size=8, macro=4, rng=np.random.default_rng(4))
    mdp = w.mdp
    expert = irl_lab.optimal_policy(mdp, theta=w.theta)
    seed = np.random.default_rng(11)
    res = irl_lab.smile(mdp, expert, n_iter=1, n_trajectories=3, horizon=20, rng=seed, alpha=1.0)
    tr = irl_lab.sample_trajectories(mdp, expert, 3, 20, np.random.default_rng(11))
    bc = irl_lab.behavior_cloning(mdp, tr)
    assert np.allclose(res.policy, bc.policy)
    assert res.expert_weight == 0.0
    with pytest.raises(ValueError, match="deterministic"):
        irl_lab.smile(mdp, np.full((mdp.n_states, mdp.n_actions), 0.25), n_iter=2, n_trajectories=2, horizon=5, rng=rng)
    with pytest.raises(ValueError, match="rng"):
        irl_lab.smile(mdp, expert, n_iter=2, n_trajectories=2, horizon=5, rng=0)
