"""Compiled sparse kernels for the planners' hot loops (package-private: planning and maxent).

scipy's ``A @ x`` spends more time in its Python dispatch (format, shape and dtype checks) than in
the product on MDPs of a few thousand states, and the planners make hundreds of products per
solve; these call scipy's compiled ``_sparsetools`` directly on canonical float64 CSR arrays.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import scipy.sparse as sp
from scipy.sparse import _sparsetools

__all__ = ["as_kernel_csr", "matvec", "rmatvec", "row_max", "select_rows"]


def row_max(q: np.ndarray) -> np.ndarray:
    """``q.max(axis=1)`` for (S, A) Q-values, a third of the time for few actions (one pass per action)."""
    out = q[:, 0].copy()
    for a in range(1, q.shape[1]):
        np.maximum(out, q[:, a], out=out)
    return out


def matvec(A: sp.csr_matrix, x: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
    """``A @ x`` for a float CSR matrix and a float vector, through scipy's compiled kernel.

    ``A @ x`` spends more time in scipy's Python dispatch (format, shape and dtype checks) than in
    the product on MDPs of a few thousand states (2-5 us of 10-20 us at 64^2), and the warm-up
    makes hundreds of them. ``out`` (float, shape (A.shape[0],)) receives the product.
    """
    if out is None:
        out = np.zeros(A.shape[0])
    else:
        out.fill(0.0)
    _sparsetools.csr_matvec(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, out)
    return out


def rmatvec(A: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """``A.T @ x`` for a float CSR matrix: its arrays are those of ``A.T`` in CSC."""
    out = np.zeros(A.shape[1])
    _sparsetools.csc_matvec(A.shape[1], A.shape[0], A.indptr, A.indices, A.data, x, out)
    return out


def as_kernel_csr(A) -> sp.csr_matrix:
    """``A`` as canonical float64 CSR with int32 or int64 indices, as the kernels expect."""
    A = A.tocsr()
    if A.dtype != np.float64:
        A = A.astype(np.float64)
    if A.indices.dtype != A.indptr.dtype:
        A.indices = A.indices.astype(A.indptr.dtype)
    return A


def select_rows(P: sp.csr_matrix, rows: np.ndarray) -> sp.csr_matrix:
    """``P[rows]`` for a CSR matrix, by a few numpy gathers (a tenth of scipy's fancy indexing at 64^2)."""
    start = P.indptr[rows]
    lens = P.indptr[rows + 1] - start
    indptr = np.zeros(rows.size + 1, dtype=P.indptr.dtype)
    np.cumsum(lens, out=indptr[1:])
    # Position in P.data of the j-th stored entry of the selection.
    src = np.arange(int(indptr[-1]), dtype=P.indptr.dtype) + np.repeat(start - indptr[:-1], lens)
    return sp.csr_matrix((P.data[src], P.indices[src], indptr), shape=(rows.size, P.shape[1]))
