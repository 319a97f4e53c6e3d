"""Tests of irl_lab.mdp: construction, storage, the feature map F, validation.

Reference values come from the dense arrays an MDP was built from
(:class:`tests.strategies.MDPCase`) and from the loop-based oracles in
:mod:`tests.reference`, never from the object under test.
"""
from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import irl_lab
from irl_lab import (
    MDP,
    PolicyEvaluator,
    as_stochastic_policy,
    feature_expectations,
    occupancy_measure,
    optimal_policy,
    policy_iteration,
    policy_value,
    q_values,
    sample_trajectories,
    state_action_reward,
    state_occupancy,
    state_values,
    validate_policy,
    value_iteration,
)
from tests.reference import dense_policy_matrix, one_hot_policy
from tests.strategies import mdp_cases, policies, random_mdp_case, thetas

FAST = settings(max_examples=40, deadline=None)


# ---------------------------------------------------------------- construction
@FAST
@given(case=mdp_cases())
def test_attributes_and_storage_match_the_dense_input(case):
    mdp = case.mdp
    S, A, k = case.transitions.shape[0], case.transitions.shape[1], case.features.shape[1]
    assert (mdp.n_states, mdp.n_actions, mdp.n_features) == (S, A, k)
    assert mdp.gamma == case.gamma
    np.testing.assert_array_equal(mdp.features, case.features)
    np.testing.assert_array_equal(mdp.initial, case.initial)
    assert sp.issparse(mdp.P) and mdp.P.shape == (S * A, S)
    # Row s*A + a is P(.|s, a), checked entry by entry.
    P = mdp.P.toarray()
    for s in range(S):
        for a in range(A):
            np.testing.assert_array_equal(P[s * A + a], case.transitions[s, a])
    np.testing.assert_array_equal(mdp.dense_transitions(), case.transitions)
    # Stored sparse: no explicit zeros kept.
    assert mdp.P.nnz == np.count_nonzero(case.transitions)


@FAST
@given(data=st.data(), case=mdp_cases())
def test_feature_map_columns_and_mu_equals_F_eta(data, case):
    """F is (k, S*A) with column s*A + a equal to phi(s) (lecture eq. 38), and F eta = mu."""
    mdp = case.mdp
    S, A, k = case.n_states, case.n_actions, case.n_features
    F = np.asarray(mdp.F)
    assert F.shape == (k, S * A)
    for s in range(S):
        for a in range(A):
            np.testing.assert_array_equal(F[:, s * A + a], case.features[s])
    pi = data.draw(policies(S, A))
    for normalize in (False, True):
        eta = occupancy_measure(mdp, pi, normalize=normalize)
        mu = feature_expectations(mdp, pi, normalize=normalize)
        assert mu.shape == (k,)
        scale = 1.0 + np.abs(F).sum(axis=1) * eta.sum()
        np.testing.assert_allclose(F @ eta.ravel(), mu, rtol=0, atol=1e-12 * scale.max())


SPARSE_FORMS = {
    "csr_matrix": sp.csr_matrix,
    "csc_matrix": sp.csc_matrix,
    "coo_matrix": sp.coo_matrix,
    "lil_matrix": sp.lil_matrix,
    "csr_array": sp.csr_array,
}


@settings(max_examples=25, deadline=None)
@given(data=st.data(), case=mdp_cases(), form=st.sampled_from(sorted(SPARSE_FORMS)))
def test_sparse_input_gives_the_same_mdp_as_dense(data, case, form):
    S, A = case.n_states, case.n_actions
    flat = case.transitions.reshape(S * A, S)
    sparse_mdp = MDP(SPARSE_FORMS[form](flat), case.features, case.gamma, case.initial)
    dense_mdp = case.mdp
    assert (sparse_mdp.n_states, sparse_mdp.n_actions, sparse_mdp.n_features) == (S, A, case.n_features)
    assert (sparse_mdp.P != dense_mdp.P).nnz == 0
    np.testing.assert_array_equal(np.asarray(sparse_mdp.F), np.asarray(dense_mdp.F))
    np.testing.assert_array_equal(sparse_mdp.dense_transitions(), case.transitions)
    pi = data.draw(policies(S, A))
    theta = data.draw(thetas(case.n_features))
    np.testing.assert_array_equal(occupancy_measure(sparse_mdp, pi), occupancy_measure(dense_mdp, pi))
    np.testing.assert_array_equal(state_values(sparse_mdp, pi, theta=theta), state_values(dense_mdp, pi, theta=theta))
    r1, r2 = policy_iteration(sparse_mdp, theta=theta), policy_iteration(dense_mdp, theta=theta)
    np.testing.assert_array_equal(r1.policy, r2.policy)
    np.testing.assert_array_equal(r1.values, r2.values)


def test_sparse_input_with_explicit_zeros_and_unsorted_indices():
    # 3 states, 1 action. Row 0 is {1: .75, 2: 0 (stored zero), 0: .25}, unsorted.
    data = np.array([0.75, 0.0, 0.25, 1.0, 1.0])
    indices = np.array([1, 2, 0, 2, 0])
    indptr = np.array([0, 3, 4, 5])
    P = sp.csr_matrix((data, indices, indptr), shape=(3, 3))
    dense = np.array([[0.25, 0.75, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    mdp = MDP(P, np.eye(3), 0.5, np.ones(3) / 3)
    np.testing.assert_array_equal(mdp.P.toarray(), dense)
    assert mdp.P.nnz == 4
    ref = MDP(dense[:, None, :], np.eye(3), 0.5, np.ones(3) / 3)
    pi = np.zeros(3, dtype=int)
    np.testing.assert_array_equal(occupancy_measure(mdp, pi), occupancy_measure(ref, pi))
    t1 = sample_trajectories(mdp, pi, 50, 5, np.random.default_rng(0))
    # The stored zero P(2|0,0) = 0 is never sampled.
    after0 = t1.states[:, 1:][t1.states[:, :-1] == 0]
    assert set(np.unique(after0)) <= {0, 1}


def test_sparse_n_actions_argument():
    case = random_mdp_case(np.random.default_rng(0), 4, 3, 2, 0.7, density=0.5)
    flat = sp.csr_matrix(case.transitions.reshape(12, 4))
    mdp = MDP(flat, case.features, case.gamma, case.initial, n_actions=3)
    assert mdp.n_actions == 3
    with pytest.raises(ValueError, match=r"transitions has 12 rows, expected S\*A = 4\*2"):
        MDP(flat, case.features, case.gamma, case.initial, n_actions=2)
    # Dense transitions fix A themselves; a disagreeing n_actions is an error, not ignored.
    assert MDP(case.transitions, case.features, case.gamma, case.initial, n_actions=3).n_actions == 3
    with pytest.raises(ValueError, match=r"n_actions=2 disagrees with transitions of shape \(4, 3, 4\)"):
        MDP(case.transitions, case.features, case.gamma, case.initial, n_actions=2)


def test_mdp_neither_freezes_nor_aliases_the_callers_arrays():
    """An MDP is validated once, so it must own its data: construction must not
    modify or freeze the caller's arrays, and later edits of them must not
    change the MDP (which would silently break its validated invariants)."""
    case = random_mdp_case(np.random.default_rng(1), 3, 2, 2, 0.5, density=1.0)
    T, phi, p0 = case.transitions.copy(), case.features.copy(), case.initial.copy()
    flat = sp.csr_matrix(T.reshape(6, 3))
    flat.data[0] = 0.0  # a stored zero, which the MDP drops from its own copy
    flat.data[1] += T[0, 0, 0]  # keep row (0, 0) a distribution
    snapshot = (flat.data.copy(), flat.indices.copy(), flat.indptr.copy(), flat.nnz)
    expected_flat = flat.toarray()
    m_dense = MDP(T, phi, 0.5, p0)
    m_sparse = MDP(flat, phi, 0.5, p0)
    # Construction left the caller's objects as they were.
    assert phi.flags.writeable and p0.flags.writeable and T.flags.writeable
    for before, after in zip(snapshot[:3], (flat.data, flat.indices, flat.indptr)):
        np.testing.assert_array_equal(after, before)
    assert flat.nnz == snapshot[3]
    # Edits after construction do not reach the MDPs.
    phi[0, 0] += 1.0
    p0[:] = np.eye(3)[2]
    T[0, 0] = np.eye(3)[1]
    flat.data[:] = 0.5
    for m, P_expected in ((m_dense, case.transitions.reshape(6, 3)), (m_sparse, expected_flat)):
        np.testing.assert_array_equal(m.features, case.features)
        np.testing.assert_array_equal(m.initial, case.initial)
        np.testing.assert_array_equal(m.P.toarray(), P_expected)


def test_stored_arrays_are_read_only():
    mdp = random_mdp_case(np.random.default_rng(2), 3, 2).mdp
    with pytest.raises(ValueError):
        mdp.features[0, 0] = 1.0
    with pytest.raises(ValueError):
        mdp.initial[0] = 1.0


@FAST
@given(data=st.data(), case=mdp_cases())
def test_policy_transitions_and_policy_forms(data, case):
    S, A = case.n_states, case.n_actions
    pi = data.draw(policies(S, A))
    np.testing.assert_allclose(
        case.mdp.policy_transitions(pi).toarray(), dense_policy_matrix(case.transitions, pi), rtol=0, atol=1e-14
    )
    stoch = as_stochastic_policy(case.mdp, pi)
    np.testing.assert_array_equal(stoch, one_hot_policy(pi, A))
    v = validate_policy(case.mdp, pi)
    assert v.dtype == (np.int64 if np.asarray(pi).ndim == 1 else float)


def test_deterministic_policy_forms_are_accepted_and_equivalent():
    case = random_mdp_case(np.random.default_rng(3), 4, 3, 2, 0.8, density=0.5)
    mdp = case.mdp
    forms = [
        np.array([2, 0, 1, 1]),
        [2, 0, 1, 1],
        np.array([2, 0, 1, 1], dtype=np.int32),
        np.array([2.0, 0.0, 1.0, 1.0]),  # integer-valued floats are actions
        one_hot_policy([2, 0, 1, 1], 3),
    ]
    theta = np.array([1.0, -2.0])
    ref_v = state_values(mdp, forms[0], theta=theta)
    ref_eta = occupancy_measure(mdp, forms[0])
    for f in forms:
        np.testing.assert_allclose(state_values(mdp, f, theta=theta), ref_v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(occupancy_measure(mdp, f), ref_eta, rtol=0, atol=1e-12)
        t1 = sample_trajectories(mdp, f, 5, 4, np.random.default_rng(0))
        t0 = sample_trajectories(mdp, forms[0], 5, 4, np.random.default_rng(0))
        np.testing.assert_array_equal(t1.states, t0.states)
        np.testing.assert_array_equal(t1.actions, t0.actions)
    np.testing.assert_array_equal(validate_policy(mdp, forms[3]), forms[0])


@FAST
@given(data=st.data(), case=mdp_cases())
def test_state_action_reward_forms(data, case):
    mdp, S, A = case.mdp, case.n_states, case.n_actions
    theta = data.draw(thetas(case.n_features))
    R = state_action_reward(mdp, theta=theta)
    assert R.shape == (S, A)
    for s in range(S):
        for a in range(A):
            assert R[s, a] == pytest.approx(float(np.dot(theta, case.features[s])), abs=1e-12)
    r_s = np.arange(S, dtype=float)
    np.testing.assert_array_equal(state_action_reward(mdp, reward=r_s), np.repeat(r_s[:, None], A, axis=1))
    r_sa = np.arange(S * A, dtype=float).reshape(S, A)
    np.testing.assert_array_equal(state_action_reward(mdp, reward=r_sa), r_sa)


def test_public_contract_is_exported():
    for name in [
        "MDP", "value_iteration", "policy_iteration", "optimal_policy", "state_values",
        "occupancy_measure", "feature_expectations", "policy_value",
        "sample_trajectories", "empirical_feature_expectations",
    ]:
        assert hasattr(irl_lab, name) and name in irl_lab.__all__


# ------------------------------------------------------------------ validation
def _valid_arrays():
    T = np.zeros((3, 2, 3))
    T[0, 0] = [0.5, 0.5, 0.0]
    T[0, 1] = [0.0, 1.0, 0.0]
    T[1, 0] = [0.2, 0.3, 0.5]
    T[1, 1] = [0.0, 0.0, 1.0]
    T[2, 0] = [0.0, 0.0, 1.0]
    T[2, 1] = [1.0, 0.0, 0.0]
    phi = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    p0 = np.array([0.5, 0.25, 0.25])
    return T, phi, 0.9, p0


def _valid_mdp():
    return MDP(*_valid_arrays())


def test_valid_arrays_are_valid():
    mdp = _valid_mdp()
    assert mdp.n_states == 3 and mdp.n_actions == 2


def _with(idx, row):
    T, phi, g, p0 = _valid_arrays()
    T[idx] = row
    return T


def _sparse(T):
    return sp.csr_matrix(T.reshape(-1, T.shape[-1]))


BAD_TRANSITIONS = [
    # (transitions, regex): row sums, negative, non-finite entries name s and a.
    (_with((1, 0), [0.5, 0.4, 0.0]), r"transitions.*s=1, a=0.*sums to 0\.9"),
    (_with((2, 1), [0.6, 0.6, 0.0]), r"transitions.*s=2, a=1.*sums to 1\.2"),
    (_with((0, 1), [0.0, 0.0, 0.0]), r"transitions.*s=0, a=1.*sums to 0"),
    (_with((2, 1), [1.5, -0.5, 0.0]), r"transitions.*negative.*-0\.5.*s=2, a=1"),
    (_with((1, 1), [0.0, np.nan, 1.0]), r"transitions.*non-finite.*s=1, a=1"),
    (_with((0, 0), [np.inf, 0.0, 0.0]), r"transitions.*non-finite.*s=0, a=0"),
    (_with((2, 0), [0.0, -np.inf, 1.0]), r"transitions.*non-finite.*s=2, a=0"),
]


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
@pytest.mark.parametrize("T, pattern", BAD_TRANSITIONS)
def test_invalid_transition_entries(T, pattern, sparse):
    _, phi, g, p0 = _valid_arrays()
    with pytest.raises(ValueError, match=pattern):
        MDP(_sparse(T) if sparse else T, phi, g, p0)


def test_transition_row_sum_tolerance():
    """Rows off by round-off are accepted, rows off by 1e-6 are not."""
    T, phi, g, p0 = _valid_arrays()
    T[1, 0] = [0.1 + 0.2, 0.2, 0.5]  # 0.1 + 0.2 != 0.3 in floating point
    MDP(T, phi, g, p0)
    T[1, 0] = [0.3 + 1e-6, 0.2, 0.5]
    with pytest.raises(ValueError, match=r"s=1, a=0"):
        MDP(T, phi, g, p0)


BAD_SHAPES = [
    (lambda T, phi, p0: (T[:, :, :2], phi, p0), r"transitions must have shape \(S, A, S\)"),
    (lambda T, phi, p0: (T.reshape(6, 3), phi, p0), r"transitions must have shape \(S, A, S\)"),
    (lambda T, phi, p0: (T[None], phi, p0), r"transitions must have shape \(S, A, S\)"),
    (lambda T, phi, p0: (T, phi[:2], p0[:2] / p0[:2].sum()), r"transitions has 3 states but features has 2"),
    (lambda T, phi, p0: (_sparse(T)[:, :2], phi, p0), r"transitions has 2 columns but features has 3 states"),
    (lambda T, phi, p0: (_sparse(T)[:5], phi, p0), r"transitions has 5 rows, not a multiple of S=3"),
    (lambda T, phi, p0: (T, phi[:, 0], p0), r"features must have shape \(S, k\)"),
    (lambda T, phi, p0: (T, phi[None], p0), r"features must have shape \(S, k\)"),
    (lambda T, phi, p0: (T, np.where(np.eye(3, 2) > 0, np.nan, phi), p0), r"features has a non-finite entry"),
    (lambda T, phi, p0: (T, phi, np.array([0.5, 0.5])), r"initial must have shape \(3,\)"),
    (lambda T, phi, p0: (T, phi, p0[None]), r"initial must have shape \(3,\)"),
    (lambda T, phi, p0: (T, phi, np.array([0.5, 0.5, 0.0, 0.0])), r"initial must have shape \(3,\)"),
]


@pytest.mark.parametrize("build, pattern", BAD_SHAPES)
def test_shapes_that_disagree(build, pattern):
    T, phi, g, p0 = _valid_arrays()
    T2, phi2, p02 = build(T, phi, p0)
    with pytest.raises(ValueError, match=pattern):
        MDP(T2, phi2, g, p02)


@pytest.mark.parametrize("gamma", [1.0, -0.1, np.nan, np.inf, 1.5, -np.inf, "abc", None])
def test_gamma_out_of_range(gamma):
    T, phi, _, p0 = _valid_arrays()
    with pytest.raises(ValueError, match=r"gamma .*\[0, 1\)"):
        MDP(T, phi, gamma, p0)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.999999, np.float32(0.9)])
def test_gamma_in_range_is_accepted(gamma):
    T, phi, _, p0 = _valid_arrays()
    assert MDP(T, phi, gamma, p0).gamma == pytest.approx(float(gamma))


@pytest.mark.parametrize(
    "p0, pattern",
    [
        (np.array([0.75, -0.25, 0.5]), r"initial.*negative.*-0\.25.*state 1"),
        (np.array([0.5, 0.25, 0.2]), r"initial must sum to 1.*0\.95"),
        (np.array([0.5, 0.5, 0.5]), r"initial must sum to 1.*1\.5"),
        (np.zeros(3), r"initial must sum to 1"),
        (np.array([np.nan, 0.5, 0.5]), r"initial.*non-finite"),
        (np.array([np.inf, 0.0, 0.0]), r"initial.*non-finite"),
    ],
)
def test_initial_not_a_distribution(p0, pattern):
    T, phi, g, _ = _valid_arrays()
    with pytest.raises(ValueError, match=pattern):
        MDP(T, phi, g, p0)


# Every function that takes a policy validates it the same way (issue 2, item 2).
def _policy_consumers():
    theta = np.array([1.0, -1.0])
    return {
        "validate_policy": lambda m, p: validate_policy(m, p),
        "as_stochastic_policy": lambda m, p: as_stochastic_policy(m, p),
        "MDP.policy_transitions": lambda m, p: m.policy_transitions(p),
        "PolicyEvaluator": lambda m, p: PolicyEvaluator(m, p),
        "state_values": lambda m, p: state_values(m, p, theta=theta),
        "state_occupancy": lambda m, p: state_occupancy(m, p),
        "occupancy_measure": lambda m, p: occupancy_measure(m, p),
        "occupancy_measure(normalize)": lambda m, p: occupancy_measure(m, p, normalize=True),
        "feature_expectations": lambda m, p: feature_expectations(m, p),
        "policy_value": lambda m, p: policy_value(m, p, theta=theta),
        "sample_trajectories": lambda m, p: sample_trajectories(m, p, 3, 2, np.random.default_rng(0)),
    }


BAD_POLICIES = [
    (np.array([0, 1, 0, 1]), r"policy must have shape \(3,\) or \(3, 2\), got shape \(4,\)"),
    (np.array([0, 1]), r"policy must have shape \(3,\) or \(3, 2\), got shape \(2,\)"),
    (np.full((3, 3), 1 / 3), r"policy must have shape \(3,\) or \(3, 2\), got shape \(3, 3\)"),
    (np.full((2, 2), 0.5), r"policy must have shape \(3,\) or \(3, 2\), got shape \(2, 2\)"),
    (np.full((3, 2, 1), 0.5), r"policy must have shape .*got shape \(3, 2, 1\)"),
    (np.array(0), r"policy must have shape .*got shape \(\)"),
    (np.array([0, 2, 1]), r"policy has action 2 at state 1, outside 0\.\.1"),
    (np.array([-1, 0, 1]), r"policy has action -1 at state 0, outside 0\.\.1"),
    (np.array([0.0, 1.0, 0.5]), r"policy .*non-integer action 0\.5 at state 2"),
    (np.array([0.0, np.nan, 1.0]), r"policy .*non-integer action nan at state 1"),
    (np.array(["a", "b", "c"]), r"policy must hold integer actions"),
    (np.array([[0.5, 0.5], [0.5, 0.4], [1.0, 0.0]]), r"policy row at state 1 sums to 0\.9"),
    (np.array([[0.5, 0.5], [0.5, 0.5], [1.0, 1.0]]), r"policy row at state 2 sums to 2"),
    (np.array([[1.5, -0.5], [0.5, 0.5], [1.0, 0.0]]), r"policy has a negative probability -0\.5 at state 0, action 1"),
    (np.array([[0.5, 0.5], [np.nan, 0.5], [1.0, 0.0]]), r"policy has a non-finite entry"),
]


# Each rule once, against the shared validator; then each consumer against one case of
# every family of rules (shape, action range, integrality, row sums, signs, finiteness),
# which shows it routes its policy through that validator rather than a looser copy.
POLICY_FAMILIES = [BAD_POLICIES[i] for i in (0, 6, 8, 11, 13, 14)]


@pytest.mark.parametrize("policy, pattern", BAD_POLICIES)
def test_invalid_policies_are_rejected_by_the_validator(policy, pattern):
    with pytest.raises(ValueError, match=pattern):
        validate_policy(_valid_mdp(), policy)


@pytest.mark.parametrize("consumer", sorted(_policy_consumers()))
@pytest.mark.parametrize("policy, pattern", POLICY_FAMILIES)
def test_every_policy_consumer_uses_the_validator(consumer, policy, pattern):
    with pytest.raises(ValueError, match=pattern):
        _policy_consumers()[consumer](_valid_mdp(), policy)


def test_invalid_initial_policy_names_its_argument():
    mdp = _valid_mdp()
    with pytest.raises(ValueError, match=r"initial_policy has action 5 at state 0"):
        policy_iteration(mdp, theta=np.ones(2), initial_policy=np.array([5, 0, 0]))


def _theta_consumers():
    pi = np.array([0, 1, 0])
    V = np.zeros(3)
    return {
        "policy_value": lambda m, th: policy_value(m, pi, theta=th),
        "state_values": lambda m, th: state_values(m, pi, theta=th),
        "value_iteration": lambda m, th: value_iteration(m, theta=th),
        "policy_iteration": lambda m, th: policy_iteration(m, theta=th),
        "optimal_policy": lambda m, th: optimal_policy(m, theta=th),
        "q_values": lambda m, th: q_values(m, V, theta=th),
        "state_action_reward": lambda m, th: state_action_reward(m, theta=th),
    }


BAD_THETAS = [
    (np.ones(3), r"theta must have shape \(2,\), got shape \(3,\)"),
    (np.ones(1), r"theta must have shape \(2,\), got shape \(1,\)"),
    (np.ones((2, 1)), r"theta must have shape \(2,\), got shape \(2, 1\)"),
    (np.float64(1.0), r"theta must have shape \(2,\), got shape \(\)"),
    (np.array([1.0, np.nan]), r"theta has a non-finite entry"),
    (np.array([np.inf, 0.0]), r"theta has a non-finite entry"),
]
# shape, then finiteness: one case of each family per consumer.
THETA_FAMILIES = [BAD_THETAS[0], BAD_THETAS[4]]


@pytest.mark.parametrize("theta, pattern", BAD_THETAS)
def test_invalid_theta_is_rejected_by_the_validator(theta, pattern):
    with pytest.raises(ValueError, match=pattern):
        _theta_consumers()["state_action_reward"](_valid_mdp(), theta)


@pytest.mark.parametrize("consumer", sorted(_theta_consumers()))
@pytest.mark.parametrize("theta, pattern", THETA_FAMILIES)
def test_every_theta_consumer_uses_the_validator(consumer, theta, pattern):
    with pytest.raises(ValueError, match=pattern):
        _theta_consumers()[consumer](_valid_mdp(), theta)


def _reward_consumers():
    pi = np.array([0, 1, 0])
    return {
        "state_values": lambda m, **kw: state_values(m, pi, **kw),
        "value_iteration": lambda m, **kw: value_iteration(m, **kw),
        "policy_iteration": lambda m, **kw: policy_iteration(m, **kw),
        "optimal_policy": lambda m, **kw: optimal_policy(m, **kw),
        "q_values": lambda m, **kw: q_values(m, np.zeros(3), **kw),
        "state_action_reward": lambda m, **kw: state_action_reward(m, **kw),
    }


BAD_REWARDS = [
    ({"reward": np.ones(4)}, r"reward must have shape \(3,\) or \(3, 2\), got shape \(4,\)"),
    ({"reward": np.ones((3, 3))}, r"reward must have shape \(3,\) or \(3, 2\), got shape \(3, 3\)"),
    ({"reward": np.ones((2, 3))}, r"reward must have shape \(3,\) or \(3, 2\), got shape \(2, 3\)"),
    ({"reward": np.ones((3, 2, 1))}, r"reward must have shape .*got shape \(3, 2, 1\)"),
    ({"reward": 1.0}, r"reward must have shape .*got shape \(\)"),
    ({"reward": np.array([0.0, np.nan, 1.0])}, r"reward has a non-finite entry"),
    ({"reward": np.ones(3), "theta": np.ones(2)}, r"exactly one of reward= or theta="),
    ({}, r"exactly one of reward= or theta="),
]
# shape, finiteness, and the either-or rule: one case of each family per consumer.
REWARD_FAMILIES = [BAD_REWARDS[0], BAD_REWARDS[5], BAD_REWARDS[6]]


@pytest.mark.parametrize("kwargs, pattern", BAD_REWARDS)
def test_invalid_rewards_are_rejected_by_the_validator(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        _reward_consumers()["state_action_reward"](_valid_mdp(), **kwargs)


@pytest.mark.parametrize("consumer", sorted(_reward_consumers()))
@pytest.mark.parametrize("kwargs, pattern", REWARD_FAMILIES)
def test_every_reward_consumer_uses_the_validator(consumer, kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        _reward_consumers()[consumer](_valid_mdp(), **kwargs)


def test_error_messages_are_plain_value_errors():
    """Not a subclass surprise: callers catching ValueError see the message."""
    with pytest.raises(ValueError) as info:
        MDP(_with((1, 0), [0.5, 0.4, 0.0]), *_valid_arrays()[1:])
    assert type(info.value) is ValueError
    assert re.search(r"s=1, a=0", str(info.value))
