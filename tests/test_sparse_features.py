"""Sparse features: an MDP built from scipy.sparse features must behave exactly like the dense one.

Every consumer of ``mdp.features`` / ``mdp.F`` is run on the same world twice, once with dense and
once with sparse (CSR) features, and the results compared; ``F`` is checked against its definition
(column ``s*A + a`` is ``phi(s)``) and for being built once.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import irl_lab
from irl_lab import MDP, Demonstration, feature_expectations, mmp, optimal_policy, policy_iteration, policy_value
from irl_lab.worlds import abbeel_ng, terrain


def _pair(size=16, macro=4, seed=0):
    dense = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(seed), sparse_features=False)
    sparse = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(seed), sparse_features=True)
    return dense, sparse


def _sparse_copy(mdp: MDP) -> MDP:
    return MDP(mdp.P, sp.csr_array(mdp.features), mdp.gamma, mdp.initial)


def test_sparse_F_is_the_dense_F_and_is_built_once():
    dense, sparse = _pair()
    assert not dense.mdp.sparse_features and sparse.mdp.sparse_features
    assert sp.issparse(sparse.mdp.features) and sp.issparse(sparse.mdp.F)
    np.testing.assert_array_equal(sparse.mdp.features.toarray(), dense.mdp.features)
    np.testing.assert_array_equal(sparse.mdp.F.toarray(), dense.mdp.F)
    S, A = dense.mdp.n_states, dense.mdp.n_actions
    F = dense.mdp.F
    for col in (0, 1, A, S * A - 1):
        np.testing.assert_array_equal(F[:, col], dense.mdp.features[col // A])
    # Built once, read-only.
    assert dense.mdp.F is F and sparse.mdp.F is sparse.mdp.F
    with pytest.raises(ValueError):
        F[0, 0] = 5.0
    with pytest.raises(ValueError):
        sparse.mdp.F.data[0] = 5.0
    # mu = F eta holds with either form.
    pi = optimal_policy(dense.mdp, theta=dense.theta)
    eta = irl_lab.occupancy_measure(dense.mdp, pi).ravel()
    np.testing.assert_allclose(sparse.mdp.F @ eta, dense.mdp.F @ eta, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(dense.mdp.F @ eta, feature_expectations(dense.mdp, pi), rtol=1e-12, atol=1e-12)


def test_planning_and_feature_expectations_agree_dense_and_sparse():
    dense, sparse = _pair(seed=3)
    a = policy_iteration(dense.mdp, theta=dense.theta)
    b = policy_iteration(sparse.mdp, theta=sparse.theta)
    np.testing.assert_array_equal(a.policy, b.policy)
    np.testing.assert_allclose(a.values, b.values, rtol=1e-13, atol=1e-14)
    for normalize in (False, True):
        np.testing.assert_allclose(feature_expectations(sparse.mdp, b.policy, normalize=normalize),
                                   feature_expectations(dense.mdp, a.policy, normalize=normalize), rtol=1e-13, atol=1e-14)
    assert policy_value(sparse.mdp, b.policy, theta=sparse.theta) == pytest.approx(policy_value(dense.mdp, a.policy, theta=dense.theta))
    np.testing.assert_allclose(sparse.reward(), dense.reward())


def test_max_margin_irl_agrees_dense_and_sparse():
    dense, sparse = _pair(seed=1)
    mu_E = feature_expectations(dense.mdp, optimal_policy(dense.mdp, theta=dense.theta), normalize=True)
    for method in ("projection", "max-margin"):
        ra = irl_lab.max_margin_irl(dense.mdp, mu_E, method=method, epsilon=0.05, max_iter=10, normalize=True, rng=np.random.default_rng(0))
        rb = irl_lab.max_margin_irl(sparse.mdp, mu_E, method=method, epsilon=0.05, max_iter=10, normalize=True, rng=np.random.default_rng(0))
        np.testing.assert_allclose(rb.theta, ra.theta, rtol=1e-7, atol=1e-9)


@pytest.mark.slow
def test_mmp_agrees_dense_and_sparse():
    rng = np.random.default_rng(5)
    worlds = [terrain(8, 8, rng=rng) for _ in range(2)]
    dense = [Demonstration.from_policy(w.mdp, optimal_policy(w.mdp, theta=w.theta)) for w in worlds]
    sparse = [Demonstration.from_policy(_sparse_copy(d.mdp), optimal_policy(d.mdp, theta=w.theta))
              for d, w in zip(dense, worlds)]
    for method, kw in (("qp", {}), ("cutting-plane", {"gap": 1e-7}), ("subgradient", {"n_iter": 30})):
        a = mmp(dense, lam=0.1, method=method, **kw)
        b = mmp(sparse, lam=0.1, method=method, **kw)
        assert b.objective == pytest.approx(a.objective, rel=1e-6)


def test_lp_irl_and_behavior_cloning_accept_sparse_features():
    dense, sparse = _pair(size=8, macro=2, seed=2)
    pi = optimal_policy(dense.mdp, theta=dense.theta)
    a = irl_lab.lp_irl(dense.mdp, pi, basis="features")
    b = irl_lab.lp_irl(sparse.mdp, pi, basis="features")
    np.testing.assert_allclose(b.reward, a.reward, rtol=1e-6, atol=1e-8)
    trajs = irl_lab.sample_trajectories(dense.mdp, pi, 3, 20, rng=np.random.default_rng(0))
    ca = irl_lab.behavior_cloning(dense.mdp, trajs, fallback="nearest")
    cb = irl_lab.behavior_cloning(sparse.mdp, trajs, fallback="nearest")
    np.testing.assert_array_equal(cb.policy, ca.policy)


def test_abbeel_ng_goes_sparse_only_when_dense_features_would_be_large():
    assert not abbeel_ng(size=64, macro=8, rng=np.random.default_rng(0)).mdp.sparse_features      # 4096 x 64
    big = abbeel_ng(size=128, macro=4, rng=np.random.default_rng(0))                               # 16384 x 1024
    assert big.mdp.sparse_features and big.mdp.features.nnz == big.n_states


def test_bad_sparse_features_are_rejected_naming_the_entry():
    dense, _ = _pair(size=4, macro=2)
    phi = sp.lil_array(dense.mdp.features)
    phi[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"features has a non-finite entry nan at index \(3, 1\)"):
        MDP(dense.mdp.P, sp.csr_array(phi), dense.mdp.gamma, dense.mdp.initial)
    with pytest.raises(ValueError, match="features has 5 states|columns but features"):
        MDP(dense.mdp.P, sp.csr_array(np.ones((5, 2))), dense.mdp.gamma, dense.mdp.initial)
