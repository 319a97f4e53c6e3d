"""The gridworlds of the two founding IRL papers.

* :func:`abbeel_ng`: Abbeel & Ng (2004), "Apprenticeship learning via inverse
  reinforcement learning", Sec. 5.1: a 128 x 128 grid split into 64 macrocells
  of 16 x 16, one indicator feature per macrocell, a sparse random true reward.
* :func:`ng_russell`: Ng & Russell (2000), "Algorithms for inverse
  reinforcement learning", Sec. 5.1: the 5 x 5 grid with reward 1 in the
  upper-right corner, used to test LP-IRL.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import scipy.sparse as sp

from .._validation import check_int as _check_int
from .._validation import check_rng as _check_rng
from .grid import GridWorld, gridworld

__all__ = ["abbeel_ng", "abbeel_ng_theta", "ng_russell"]


def abbeel_ng_theta(n_features: int, rng: np.random.Generator, *, density: float = 0.1) -> np.ndarray:
    """Draw the sparse random true reward weights of Abbeel & Ng (2004), Sec. 5.1.

    Each weight is 0 with probability ``1 - density`` (0.9) and otherwise
    drawn from U(0, 1); the vector is then normalised to sum to 1. A draw
    with no positive weight is rejected and the whole vector redrawn, so
    ``theta`` follows the distribution *conditioned* on at least one non-zero
    weight (rejection happens with probability ``(1 - density)^k``, 0.12%
    for k = 64).

    Parameters
    ----------
    n_features : int
        k >= 1.
    rng : numpy.random.Generator
    density : float in (0, 1]
        Probability that a weight is non-zero.

    Returns
    -------
    float ndarray (k,)
        Non-negative, summing to 1.
    """
    k = _check_int(n_features, "n_features", 1)
    rng = _check_rng(rng)
    if not 0.0 < float(density) <= 1.0:
        raise ValueError(f"density must lie in (0, 1], got {density!r}")
    while True:
        nonzero = rng.random(k) < density
        # 1 - U[0, 1) lies in (0, 1]: a selected weight is never exactly 0.
        w = np.where(nonzero, 1.0 - rng.random(k), 0.0)
        if w.any():
            return w / w.sum()


def abbeel_ng(
    *,
    size: int = 128,
    macro: int = 16,
    slip: float = 0.3,
    gamma: float = 0.99,
    rng: np.random.Generator = None,
    n_actions: int = 4,
    density: float = 0.1,
    sparse_features: Optional[bool] = None,
) -> GridWorld:
    """The Abbeel & Ng (2004) gridworld (Sec. 5.1).

    ``size x size`` cells split into ``(size / macro)^2`` macrocells of
    ``macro x macro`` cells (64 by default). Feature ``j`` indicates
    macrocell ``j``, numbered row-major: cell ``(r, c)`` lies in macrocell
    ``(r // macro) * (size // macro) + c // macro``. Four compass actions; with
    probability ``slip`` (0.3) a uniformly random action replaces the chosen
    one. ``gamma = 0.99``, ``p0`` uniform. The true ``theta`` comes from
    :func:`abbeel_ng_theta` (sparse, non-negative, summing to 1), so the
    reward is ``r(s) = theta[macrocell(s)]``.

    Parameters
    ----------
    size : int
        Side of the grid, a multiple of ``macro``.
    macro : int
        Side of a macrocell.
    slip, gamma : float
    rng : numpy.random.Generator
        Required: draws the true theta.
    n_actions : 4 or 5
    density : float
        Probability that a macrocell has non-zero weight (0.1 in the paper).
    sparse_features : bool, optional
        Store the macrocell indicators as a ``scipy.sparse.csr_array`` (one
        non-zero per state) rather than a dense (S, k) array. Default: sparse
        when the dense array would exceed 2^22 entries (32 MiB; e.g. 512 x 512,
        or 256 x 256 with more than 64 macrocells), dense below, where chapter
        code indexes ``mdp.features[s]``. 512 x 512 with 16 x 16 macrocells is
        262,144 x 1,024 floats = 2 GiB dense and 3 MiB sparse.

    Returns
    -------
    GridWorld
    """
    rng = _check_rng(rng)
    size = _check_int(size, "size", 1)
    macro = _check_int(macro, "macro", 1)
    if size % macro:
        raise ValueError(f"size={size} must be a multiple of macro={macro}")
    m = size // macro
    k = m * m
    S = size * size
    rc = np.arange(size) // macro
    block = (rc[:, None] * m + rc[None, :]).ravel()  # macrocell of each state (row-major)
    if sparse_features is None:
        sparse_features = S * k > 2**22
    if sparse_features:
        phi = sp.csr_array((np.ones(S), block, np.arange(S + 1)), shape=(S, k))
    else:
        phi = np.zeros((S, k))
        phi[np.arange(S), block] = 1.0
    theta = abbeel_ng_theta(k, rng, density=density)
    names = tuple(f"macro({i},{j})" for i in range(m) for j in range(m))
    return gridworld(
        size,
        size,
        features=phi,
        n_actions=n_actions,
        slip=slip,
        gamma=gamma,
        theta=theta,
        feature_names=names,
        name=f"abbeel_ng {size}x{size}",
    )


def ng_russell(*, size: int = 5, slip: float = 0.3, gamma: float = 0.9, n_actions: int = 4) -> GridWorld:
    """The 5 x 5 gridworld of Ng & Russell (2000), Sec. 5.1.

    Reward 1 in the upper-right cell ``(0, size - 1)`` and 0 elsewhere; the
    features are one indicator per state, so ``theta`` *is* the reward. Four
    compass actions; with probability ``slip`` (0.3) the move is a uniformly
    random one, i.e. the intended move happens with probability
    ``1 - slip + slip / 4 = 0.775``. ``p0`` is uniform. No cell is absorbing.

    Returns
    -------
    GridWorld
        ``goal`` is the upper-right state.
    """
    size = _check_int(size, "size", 2)
    S = size * size
    theta = np.zeros(S)
    goal = (0, size - 1)
    theta[goal[0] * size + goal[1]] = 1.0
    return gridworld(
        size,
        size,
        features=np.eye(S),
        n_actions=n_actions,
        slip=slip,
        gamma=gamma,
        theta=theta,
        feature_names=tuple(f"cell({r},{c})" for r in range(size) for c in range(size)),
        name=f"ng_russell {size}x{size}",
        goal=goal,
    )
