"""The hot-path shortcuts of planning.py against the textbook computations they replace.

* ``_matvec`` / ``_rmatvec`` / ``_select_rows`` (scipy's compiled CSR kernel without its Python
  dispatch, row selection by numpy gathers) against scipy's own products and fancy indexing;
* ``PolicyEvaluator.solve`` (public, certified) against dense solves, both ways, with every
  strategy of reusing a base's LU (own LU, low-rank update, nearby refinement);
* the warm-up (modified policy iteration through the kernel) plus exact steps against textbook
  Howard policy iteration and value iteration on hypothesis-generated small MDPs.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import PolicyEvaluator, policy_iteration, value_iteration
from irl_lab import _sparse_kernels as kernels
from irl_lab import planning
from irl_lab.mdp import state_action_reward
from tests.reference import dense_value_iteration
from tests.strategies import mdp_cases, policies, random_mdp_case, rewards


@pytest.mark.parametrize("seed", range(4))
def test_kernel_products_and_row_selection_match_scipy(seed):
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 40)), int(rng.integers(1, 40))
    A = sp.random(n, m, density=float(rng.uniform(0, 0.5)), random_state=seed, format="csr")
    if seed % 2:  # duplicates and unsorted indices: the kernel sums them as scipy does
        coo = A.tocoo()
        A = sp.csr_matrix((np.r_[coo.data, coo.data[::-1]], (np.r_[coo.row, coo.row[::-1]], np.r_[coo.col, coo.col[::-1]])),
                          shape=A.shape)
        A.has_canonical_format = False
    x, y = rng.normal(size=m), rng.normal(size=n)
    np.testing.assert_allclose(kernels.matvec(A, x), A @ x, rtol=1e-14, atol=1e-14)
    out = np.full(n, 7.0)  # the output buffer is overwritten, not accumulated into
    np.testing.assert_allclose(kernels.matvec(A, x, out), A @ x, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(kernels.rmatvec(A, y), A.T @ y, rtol=1e-14, atol=1e-14)
    rows = rng.integers(0, n, size=int(rng.integers(0, 2 * n)))
    sel = kernels.select_rows(A, rows)
    np.testing.assert_array_equal(sel.toarray(), A[rows].toarray())
    assert sel.shape == (rows.size, m)


@pytest.mark.parametrize("seed", range(6))
def test_selected_rows_kernel_is_the_scaled_row_selection(seed):
    # Padded rows (a grid's equal-length rows) and the fallback (one long row makes padding wasteful).
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 60)), int(rng.integers(1, 40))
    A = sp.random(n, m, density=float(rng.uniform(0.05, 0.5)), random_state=seed, format="csr")
    if seed % 3 == 2:
        A = sp.vstack([A, sp.csr_matrix(np.ones((1, m)))]).tocsr()
        A = sp.vstack([A] + [sp.csr_matrix((1, m))] * 3 * m).tocsr()  # many empty rows
    padded = kernels._padded(A) is not None
    assert padded == (np.diff(A.indptr).max(initial=0) * A.shape[0] <= 2 * A.nnz and A.nnz > 0)
    rows = rng.integers(0, A.shape[0], size=int(rng.integers(0, 2 * A.shape[0])))
    scale = float(rng.uniform(0.1, 1.0))
    indptr, indices, data = kernels.selected_rows_kernel(A, rows, scale)
    sel = sp.csr_matrix((data, indices, indptr), shape=(rows.size, m))
    np.testing.assert_allclose(sel.toarray(), scale * A[rows].toarray(), rtol=1e-15, atol=0)
    x = rng.normal(size=m)
    out = np.zeros(rows.size)
    from scipy.sparse import _sparsetools
    _sparsetools.csr_matvec(rows.size, m, indptr, indices, data, x, out)
    np.testing.assert_allclose(out, scale * (A[rows] @ x), rtol=1e-13, atol=1e-13)
    # Once padded, select_rows gathers from the padding: the same canonical matrix as scipy's,
    # explicit zeros included.
    A.data[:: 3] = 0.0  # stored zeros (the cache is of the arrays' pattern; refresh it)
    kernels._PADDED.pop(id(A), None)
    kernels._padded(A)
    sel2 = kernels.select_rows(A, rows)
    ref = A[rows]
    np.testing.assert_array_equal(sel2.indptr, ref.indptr)
    np.testing.assert_array_equal(sel2.indices, ref.indices)
    np.testing.assert_array_equal(sel2.data, ref.data)
    key = id(A)
    assert key in kernels._PADDED
    del A, sel
    import gc
    gc.collect()
    assert key not in kernels._PADDED  # the cache does not keep a dead matrix's rows


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30), m=st.integers(1, 6), ties=st.booleans())
def test_row_kernels_match_numpy(seed, n, m, ties):
    rng = np.random.default_rng(seed)
    q = rng.integers(0, 3, size=(n, m)).astype(float) if ties else rng.normal(size=(n, m))
    np.testing.assert_array_equal(kernels.row_max(q), q.max(axis=1))
    a = rng.integers(0, m, size=n)
    np.testing.assert_array_equal(kernels.row_pick(q, a), q[np.arange(n), a])
    np.testing.assert_array_equal(kernels.row_pick(np.broadcast_to(q[:, :1], (n, m)), a), q[:, 0])


@settings(max_examples=40, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=10, max_actions=3))
def test_solve_is_the_dense_solve_both_ways_and_certified(data, case):
    mdp = case.mdp
    pol = data.draw(policies(case.n_states, case.n_actions))
    b = data.draw(rewards(case.n_states, 1)).ravel()
    pi = np.eye(case.n_actions)[pol] if pol.ndim == 1 else pol
    M = np.eye(case.n_states) - case.gamma * np.einsum("sa,sat->st", pi, case.transitions)
    ev = PolicyEvaluator(mdp, pol)
    for transpose, ref, norm in ((False, np.linalg.solve(M, b), np.inf), (True, np.linalg.solve(M.T, b), 1)):
        x = ev.solve(b, transpose=transpose)
        err = np.linalg.norm(x - ref, ord=norm)
        assert err <= ev.solve_error_bound + 1e-12 * max(1.0, np.abs(ref).max())
        assert ev.solve_error_bound <= 1e-11 * max(1.0, np.abs(b).max()) / (1 - case.gamma) ** 2
    # The same answers through another policy's LU, by either strategy.
    other = PolicyEvaluator(mdp, np.zeros(case.n_states, dtype=np.int64))
    for strategy in PolicyEvaluator.STRATEGIES:
        e2 = PolicyEvaluator(mdp, pol, base=other, strategy=strategy)
        for transpose, ref in ((False, np.linalg.solve(M, b)), (True, np.linalg.solve(M.T, b))):
            x = e2.solve(b, transpose=transpose)
            np.testing.assert_allclose(x, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_solve_rejects_bad_input():
    case = random_mdp_case(np.random.default_rng(0), 5, 2)
    ev = PolicyEvaluator(case.mdp, np.zeros(5, dtype=np.int64))
    with pytest.raises(ValueError, match="b must have shape"):
        ev.solve(np.ones(4))
    with pytest.raises(ValueError, match="b"):
        ev.solve(np.array([1.0, np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="transpose"):
        ev.solve(np.ones(5), transpose="yes")
    with pytest.raises(ValueError, match="strategy"):
        PolicyEvaluator(case.mdp, np.zeros(5, dtype=np.int64), base=ev, strategy="woodbury")


def test_nearby_strategy_on_a_deterministic_neighbour_and_its_bookkeeping():
    rng = np.random.default_rng(3)
    case = random_mdp_case(rng, 40, 3, gamma=0.9, density=0.2)
    mdp = case.mdp
    pi = rng.integers(0, 3, 40)
    base = PolicyEvaluator(mdp, pi)
    pi2 = pi.copy()
    pi2[:2] = (pi2[:2] + 1) % 3
    R = rng.normal(size=(40, 3))
    ref = PolicyEvaluator(mdp, pi2)
    ev = PolicyEvaluator(mdp, pi2, base=base, strategy="nearby")
    np.testing.assert_allclose(ev.values(R), ref.values(R), rtol=0, atol=1e-12 * np.abs(R).max() / (1 - 0.9))
    assert ev.value_error_bound <= 1e-12 * np.abs(R).max() / (1 - 0.9) ** 2
    assert ev.method in ("nearby", "lu") and ev.n_factorizations + (ev.method == "nearby") == 1
    lowrank = PolicyEvaluator(mdp, pi2, base=base)
    assert lowrank.method == "low-rank" and lowrank.update_rank == 2 and not lowrank.has_factorization


@settings(max_examples=40, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=12, max_actions=4, min_gamma=0.5))
def test_warm_up_path_agrees_with_textbook_policy_iteration_and_value_iteration(data, case):
    """Forcing the warm-up (kernel matvecs, row gathers, chain sweeps, low-rank updates) on small
    MDPs: the same optimal values as textbook Howard PI (``warm_start=0``) and value iteration,
    and a policy within the certified tolerance of the best action everywhere."""
    mdp = case.mdp
    R = data.draw(rewards(case.n_states, case.n_actions))
    Rsa = state_action_reward(mdp, reward=R)
    V_star, _ = dense_value_iteration(case.transitions, Rsa, case.gamma)
    scale = max(1.0, np.abs(Rsa).max()) / (1 - case.gamma)
    textbook = policy_iteration(mdp, reward=R, warm_start=0)
    vi = value_iteration(mdp, reward=R, tol=1e-11)
    for ws in (3, 200):
        fast = policy_iteration(mdp, reward=R, warm_start=ws)
        np.testing.assert_allclose(fast.values, textbook.values, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(fast.values, V_star, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(fast.values, vi.values, rtol=0, atol=1e-7 * scale)
        Q = Rsa + case.gamma * np.einsum("sat,t->sa", case.transitions, fast.values)
        assert np.all(Q[np.arange(case.n_states), fast.policy] >= Q.max(axis=1) - 1e-7 * scale)
        assert fast.value_error_bound >= float(np.max(np.abs(fast.values - V_star))) - 1e-12 * scale



def test_the_action_major_transitions_are_exact_cached_and_released():
    rng = np.random.default_rng(3)
    S, A = 13, 3
    P = kernels.as_kernel_csr(sp.random(S * A, S, density=0.3, random_state=4, format="csr"))
    Pa, PaT = kernels.action_major(P)
    assert kernels.action_major(P)[0] is Pa  # built once per matrix
    dense = P.toarray().reshape(S, A, S)
    np.testing.assert_array_equal(Pa.toarray(), dense.transpose(1, 0, 2).reshape(A * S, S))
    np.testing.assert_array_equal(PaT.toarray(), Pa.toarray().T)
    x = rng.normal(size=S)
    np.testing.assert_allclose(kernels.matvec(Pa, x).reshape(A, S), (P @ x).reshape(S, A).T, rtol=1e-13, atol=1e-13)
    y = rng.normal(size=(A, S))
    np.testing.assert_allclose(kernels.matvec(PaT, y.ravel()), P.T @ y.T.ravel(), rtol=1e-13, atol=1e-13)
    key = id(P)
    del P
    import gc
    gc.collect()
    assert key not in kernels._ACTION_MAJOR  # the cache does not keep a dead matrix's copies
