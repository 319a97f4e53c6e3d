"""Compiled sparse kernels for the planners' hot loops (package-private: planning and maxent).

scipy's ``A @ x`` spends more time in its Python dispatch (format, shape and dtype checks) than in
the product on MDPs of a few thousand states, and the planners make hundreds of products per
solve; these call scipy's compiled ``_sparsetools`` directly on canonical float64 CSR arrays.
"""
from __future__ import annotations

import weakref
from typing import Optional

import numpy as np
import scipy.sparse as sp
from scipy.sparse import _sparsetools

__all__ = ["action_major", "as_kernel_csr", "matvec", "rmatvec", "row_max", "row_pick", "select_rows",
           "selected_rows_kernel"]


def row_max(q: np.ndarray) -> np.ndarray:
    """``q.max(axis=1)`` for (S, A) Q-values, a third of the time for few actions (one pass per action)."""
    out = q[:, 0].copy()
    for a in range(1, q.shape[1]):
        np.maximum(out, q[:, a], out=out)
    return out


def row_pick(q: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``q[arange(S), actions]`` for an (S, A) array; by one flat ``take`` (a quarter of the time) when C-contiguous."""
    S, A = q.shape
    if not q.flags.c_contiguous:  # e.g. a broadcast reward: ravel would copy all of it
        return q[np.arange(S), actions]
    return q.ravel().take(np.arange(S) * A + actions)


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


_MISSING = object()


def _cached(cache: dict, A):
    """What ``cache`` holds for the matrix ``A`` (the very object, still alive), else ``_MISSING``.
    Sparse matrices are unhashable: entries are keyed by id, with a weak reference to check it."""
    hit = cache.get(id(A))
    return hit[1] if hit is not None and hit[0]() is A else _MISSING


def _cache(cache: dict, A, value):
    """Keep ``value`` in ``cache`` for as long as ``A`` lives (not at all if ``A`` cannot be
    weakly referenced); returns ``value``."""
    key = id(A)
    try:
        ref = weakref.ref(A, lambda _, key=key: cache.pop(key, None))
    except TypeError:
        return value
    cache[key] = (ref, value)
    return value


_ACTION_MAJOR: dict = {}


def action_major(P: sp.csr_matrix) -> tuple:
    """``(P_a, P_a^T)``: the (S A, S) transition matrix with its rows reordered from ``s A + a``
    to ``a S + s``, and its transpose, both kernel CSR and built once per matrix. A product
    with it gives ``(A, S)``-shaped results, whose per-action rows are contiguous: the row
    maxima, sums and broadcasts of a soft backup over few actions run on contiguous vectors
    instead of strided columns (12% of MaxEnt's finite-horizon plan at 64^2)."""
    hit = _cached(_ACTION_MAJOR, P)
    if hit is not _MISSING:
        return hit
    S = P.shape[1]
    A = P.shape[0] // S if S else 0
    order = (np.arange(A)[:, None] + A * np.arange(S)[None, :]).ravel()
    Pa = as_kernel_csr(select_rows(P, order))
    # The transpose as CSR too: a loop of products with it gathers by rows instead of
    # scattering (rmatvec), about a quarter faster.
    return _cache(_ACTION_MAJOR, P, (Pa, as_kernel_csr(Pa.T.tocsr())))


def as_kernel_csr(A) -> sp.csr_matrix:
    """``A`` as canonical float64 CSR with int32 or int64 indices, as the kernels expect."""
    A = A.tocsr()
    if A.dtype != np.float64:
        A = A.astype(np.float64)
    if A.indices.dtype != A.indptr.dtype:
        A.indices = A.indices.astype(A.indptr.dtype)
    return A


def select_rows(P: sp.csr_matrix, rows: np.ndarray) -> sp.csr_matrix:
    """``P[rows]`` for a CSR matrix, by a few numpy gathers (a tenth of scipy's fancy indexing at 64^2).

    Where ``P``'s rows are padded already (by :func:`selected_rows_kernel`, e.g. an MDP's ``P`` after
    a warm-up), the gathers are row-wise ``take``s of the padded rows and the padding is dropped by a
    mask, which keeps explicit zeros of ``P``.
    """
    pad = _padded(P, build=False)
    if pad is not None:
        cols, vals, valid, lens = pad
        indptr = np.zeros(rows.size + 1, dtype=P.indptr.dtype)
        np.cumsum(lens.take(rows), out=indptr[1:])  # a row-wise sum of the mask costs 20x more
        keep = valid.take(rows, axis=0).ravel()
        return sp.csr_matrix((vals.take(rows, axis=0).ravel()[keep], cols.take(rows, axis=0).ravel()[keep], indptr),
                             shape=(rows.size, P.shape[1]))
    start = P.indptr[rows]
    lens = P.indptr[rows + 1] - start
    indptr = np.zeros(rows.size + 1, dtype=P.indptr.dtype)
    np.cumsum(lens, out=indptr[1:])
    # Position in P.data of the j-th stored entry of the selection.
    src = np.arange(int(indptr[-1]), dtype=P.indptr.dtype) + np.repeat(start - indptr[:-1], lens)
    return sp.csr_matrix((P.data[src], P.indices[src], indptr), shape=(rows.size, P.shape[1]))


#: Per transition matrix (by id; sparse matrices are unhashable): a weak reference to it and its rows
#: padded to one width (see :func:`selected_rows_kernel`); an entry goes when its matrix does.
_PADDED: dict = {}


def _padded(P: sp.csr_matrix, build: bool = True):
    """``P``'s rows as (n_rows, w) column, value and stored-entry mask arrays, padded with zeros in
    column 0, and the row lengths (n_rows,), or None when padding would more than double the stored entries (rows of very unequal
    length)."""
    pad = _cached(_PADDED, P)
    if pad is not _MISSING:
        return pad
    if not build:
        return None
    lens = np.diff(P.indptr)
    width = int(lens.max()) if lens.size else 0
    pad = None
    if width and width * lens.size <= 2 * P.nnz:
        row = np.repeat(np.arange(lens.size), lens)
        slot = np.arange(P.nnz) - np.repeat(P.indptr[:-1], lens)
        cols = np.zeros((lens.size, width), dtype=P.indptr.dtype)  # the kernel wants one index dtype
        vals = np.zeros((lens.size, width))  # float64, as the kernel wants
        cols[row, slot] = P.indices
        vals[row, slot] = P.data
        valid = np.zeros((lens.size, width), dtype=bool)
        valid[row, slot] = True
        pad = (cols, vals, valid, lens)
    return _cache(_PADDED, P, pad)


#: Matrices with more rows are not padded: the padding (13 bytes per slot) costs more to build than
#: it saves on the few rounds a large MDP's warm-up makes (512^2: 214 ms to build, 7 ms saved per
#: round), and 230 MiB at 1024^2.
PAD_MAX_ROWS = 1 << 17


def selected_rows_kernel(P: sp.csr_matrix, rows: np.ndarray, scale: float = 1.0) -> tuple:
    """``scale * P[rows]`` as the ``(indptr, indices, data)`` arrays of a CSR matrix, for
    :func:`scipy.sparse._sparsetools.csr_matvec` only (rows may hold explicit zeros and repeated
    columns, which a product ignores but a factorisation must not see).

    The hot loop of the planners' warm-up selects the rows of a policy once per round; on a grid
    every row holds at most five entries, and gathering from rows padded to that width (cached per
    ``P``, up to :data:`PAD_MAX_ROWS` rows) takes a tenth of :func:`select_rows` at 64^2.
    """
    pad = _padded(P) if P.shape[0] <= PAD_MAX_ROWS else None
    if pad is None:
        sel = as_kernel_csr(select_rows(P, rows))
        if scale != 1.0:
            sel.data *= scale  # the selection's own copy
        return sel.indptr, sel.indices, sel.data
    cols, vals = pad[:2]
    width = cols.shape[1]
    indptr = np.arange(0, width * (rows.size + 1), width, dtype=P.indptr.dtype)
    # take along axis 0: numpy's fancy indexing of 2-D rows costs 15x more here.
    data = vals.take(rows, axis=0).ravel()
    if scale != 1.0:
        data *= scale
    return indptr, cols.take(rows, axis=0).ravel(), data
