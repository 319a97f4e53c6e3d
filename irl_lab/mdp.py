"""Finite discounted MDPs and the validation every other module relies on.

Conventions used throughout ``irl_lab`` (lecture §2.2):

* States are ``0..S-1``, actions ``0..A-1``. A state-action pair ``(s, a)`` is
  flattened to the index ``s * A + a`` (row-major), the column order of the
  feature map ``F`` and of the flattened occupancy measure ``eta``.
* The reward is collected in the state the agent is in *before* it acts, at
  every step ``t = 0, 1, 2, ...``: ``V(pi) = E[sum_t gamma^t r(s_t, a_t)]``
  (eq. 6). A linear reward is ``r(s) = theta . phi(s)`` (eq. 7).
* Feature expectations ``mu(pi) = E[sum_t gamma^t phi(s_t)]`` (eq. 8) are
  *unnormalised* by default: their entries sum to ``1/(1-gamma)`` times the
  mean feature mass. ``normalize=True`` multiplies by ``(1-gamma)``, the scale
  of Abbeel & Ng (2004), under which indicator features give a distribution.

This module imports no other module of the package but :mod:`irl_lab._validation`.
"""
from __future__ import annotations

from typing import Optional, Union

import numpy as np
import scipy.sparse as sp

from ._validation import as_float_array as _as_float_array, check_finite as _check_finite

ArrayLike = Union[np.ndarray, list, tuple]

#: Tolerance for "sums to one" checks of transition rows, p0 and policies.
PROB_ATOL = 1e-8


def _valid_features(features):
    """``features`` as a float ndarray (S, k) or a canonical CSR array, checked finite."""
    if sp.issparse(features):
        # Sparse features (e.g. indicators of a partition) stay sparse: a 512 x 512 world with
        # 1,024 macrocell indicators is 2 GiB dense and 3 MiB as CSR.
        if features.ndim != 2:
            raise ValueError(f"features must have shape (S, k), got shape {features.shape}")
        features = sp.csr_array(features, dtype=float, copy=True)
        features.sum_duplicates()
        if features.data.size and not np.all(np.isfinite(features.data)):
            k = int(np.flatnonzero(~np.isfinite(features.data))[0])
            row = int(np.searchsorted(features.indptr, k, side="right") - 1)
            raise ValueError(
                f"features has a non-finite entry {float(features.data[k])!r} at index ({row}, {int(features.indices[k])})"
            )
        features.eliminate_zeros()
        features.sort_indices()
    else:
        features = _as_float_array(features, "features")
        if features.ndim != 2:
            raise ValueError(f"features must have shape (S, k), got shape {features.shape}")
        _check_finite(features, "features")
    return features


def _valid_transitions(transitions, n_states: int, n_actions: Optional[int]):
    """``transitions`` as a checked CSR ``P`` (S*A, S) with rows ``s*A + a``, and ``A``."""
    if sp.issparse(transitions):
        # copy=True: the caller's matrix must neither be pruned below nor alias our validated P.
        P = sp.csr_matrix(transitions, dtype=float, copy=True)
        if P.shape[1] != n_states:
            raise ValueError(
                f"transitions has {P.shape[1]} columns but features has {n_states} states"
            )
        if n_actions is None:
            if P.shape[0] % n_states:
                raise ValueError(
                    f"transitions has {P.shape[0]} rows, not a multiple of S={n_states}"
                )
            n_actions = P.shape[0] // n_states
        if P.shape[0] != n_states * n_actions:
            raise ValueError(
                f"transitions has {P.shape[0]} rows, expected S*A = {n_states}*{n_actions}"
            )
    else:
        T = _as_float_array(transitions, "transitions")
        if T.ndim != 3 or T.shape[0] != T.shape[2]:
            raise ValueError(f"transitions must have shape (S, A, S), got shape {T.shape}")
        if T.shape[0] != n_states:
            raise ValueError(
                f"transitions has {T.shape[0]} states but features has {n_states}"
            )
        if n_actions is not None and n_actions != T.shape[1]:
            raise ValueError(f"n_actions={n_actions} disagrees with transitions of shape {T.shape}")
        n_actions = T.shape[1]
        P = sp.csr_matrix(T.reshape(n_states * n_actions, n_states))
    if n_actions < 1:
        raise ValueError("transitions must have at least one action")

    data = P.data
    if data.size:
        bad = ~np.isfinite(data)
        if bad.any():
            row = int(np.searchsorted(P.indptr, np.flatnonzero(bad)[0], side="right") - 1)
            s, a = divmod(row, n_actions)
            raise ValueError(f"transitions has a non-finite entry in P(.|s={s}, a={a})")
        if (data < 0).any():
            k = int(np.flatnonzero(data < 0)[0])
            row = int(np.searchsorted(P.indptr, k, side="right") - 1)
            s, a = divmod(row, n_actions)
            raise ValueError(
                f"transitions has a negative entry {data[k]:g} in P(s'={P.indices[k]}|s={s}, a={a})"
            )
    sums = np.asarray(P.sum(axis=1)).ravel()
    off = np.abs(sums - 1.0) > PROB_ATOL
    if off.any():
        row = int(np.flatnonzero(off)[0])
        s, a = divmod(row, n_actions)
        raise ValueError(
            f"transitions row P(.|s={s}, a={a}) sums to {sums[row]:.10g}, not 1"
        )
    P.eliminate_zeros()
    P.sort_indices()
    return P, n_actions


def _valid_initial(initial, n_states: int) -> np.ndarray:
    """``initial`` as a checked distribution ``p0`` (S,)."""
    p0 = _as_float_array(initial, "initial")
    if p0.shape != (n_states,):
        raise ValueError(f"initial must have shape ({n_states},), got shape {p0.shape}")
    _check_finite(p0, "initial")
    if (p0 < 0).any():
        s = int(np.flatnonzero(p0 < 0)[0])
        raise ValueError(f"initial has a negative probability {p0[s]:g} at state {s}")
    if abs(p0.sum() - 1.0) > PROB_ATOL:
        raise ValueError(f"initial must sum to 1 (a distribution p0), sums to {p0.sum():.10g}")
    return p0


def _valid_coordinates(coordinates, n_states: int) -> Optional[np.ndarray]:
    """``coordinates`` as a read-only int64 array (S, d) of non-negative grid cells, or None."""
    if coordinates is None:
        return None
    xy = np.asarray(coordinates)
    if xy.ndim != 2 or xy.shape[0] != n_states or xy.shape[1] < 1:
        raise ValueError(f"coordinates must have shape ({n_states}, d), got shape {xy.shape}")
    if xy.dtype.kind not in "iu":
        raise ValueError(f"coordinates must be integers (grid cells), got dtype {xy.dtype}")
    if xy.size and xy.min() < 0:
        s = int(np.argwhere(xy < 0)[0][0])
        raise ValueError(f"coordinates has a negative entry at state {s}: {xy[s].tolist()}")
    out = xy.astype(np.int64)
    out.setflags(write=False)
    return out


class MDP:
    """A finite discounted Markov decision process with linear state features.

    Parameters
    ----------
    transitions : ndarray of shape (S, A, S) or scipy sparse matrix of shape (S*A, S)
        ``P(s' | s, a)``. In the sparse form, row ``s*A + a`` is ``P(. | s, a)``.
        Stored internally as CSR of shape (S*A, S).
    features : ndarray of shape (S, k)
        State features ``phi(s)`` (lecture eq. 7).
    gamma : float
        Discount factor in ``[0, 1)``.
    initial : ndarray of shape (S,)
        Initial state distribution ``p0``.
    n_actions : int, optional
        Required only when ``transitions`` is sparse and ``S*A`` is ambiguous;
        by default it is ``n_rows // S`` where ``S = features.shape[0]``.
    coordinates : int ndarray of shape (S, d), optional, keyword only
        Grid cell of each state (e.g. ``(row, col)``; gridworlds pass theirs).
        Used only to speed up planning: :func:`irl_lab.policy_iteration` warm
        starts large MDPs from a coarse-to-fine solution on ``2 x 2`` blocks
        of cells. Never changes an answer.

    Raises
    ------
    ValueError
        If a transition row does not sum to one, an entry is negative or not
        finite, shapes disagree, ``gamma`` is outside ``[0, 1)`` or ``initial``
        is not a distribution. The message names the argument and the
        offending state, action or value.
    """

    def __init__(
        self,
        transitions,
        features,
        gamma: float,
        initial,
        *,
        n_actions: Optional[int] = None,
        coordinates=None,
    ):
        features = _valid_features(features)
        n_states = features.shape[0]
        if n_states == 0:
            raise ValueError("features must describe at least one state, got shape (0, k)")

        P, n_actions = _valid_transitions(transitions, n_states, n_actions)

        try:
            gamma = float(gamma)
        except (TypeError, ValueError):
            raise ValueError(f"gamma must be a number in [0, 1), got {gamma!r}") from None
        if not (0.0 <= gamma < 1.0):
            raise ValueError(f"gamma must lie in [0, 1), got {gamma!r}")

        p0 = _valid_initial(initial, n_states)

        self._P = P
        # Own copies: freezing them must not freeze, or be bypassed through, the caller's arrays.
        if sp.issparse(features):
            for arr in (features.data, features.indices, features.indptr):
                arr.setflags(write=False)
            self._features = features
        else:
            self._features = features.copy()
            self._features.setflags(write=False)
        self._F = None
        self._initial = p0.copy()
        self._initial.setflags(write=False)
        self._gamma = gamma
        self._n_states = n_states
        self._n_actions = int(n_actions)
        self._P_T: Optional[sp.csr_matrix] = None
        self._coordinates = _valid_coordinates(coordinates, n_states)

    # ------------------------------------------------------------------ shape
    @property
    def n_states(self) -> int:
        """Number of states ``|S|``."""
        return self._n_states

    @property
    def n_actions(self) -> int:
        """Number of actions ``|A|``."""
        return self._n_actions

    @property
    def n_features(self) -> int:
        """Number of features ``k`` (the lecture's ``N``)."""
        return self._features.shape[1]

    @property
    def gamma(self) -> float:
        """Discount factor ``gamma``."""
        return self._gamma

    @property
    def features(self):
        """State features ``phi`` of shape (S, k): a read-only ndarray, or a
        ``scipy.sparse.csr_array`` when the MDP was built from sparse features
        (then ``features @ theta`` and ``features.T @ d`` are still (S,) and (k,)
        ndarrays; use :func:`dense_features` for a dense copy)."""
        return self._features

    @property
    def sparse_features(self) -> bool:
        """Whether :attr:`features` (and :attr:`F`) are scipy sparse arrays."""
        return sp.issparse(self._features)

    @property
    def coordinates(self) -> Optional[np.ndarray]:
        """Integer grid coordinates of each state, (S, d) read-only, or None.

        Optional geometry (a gridworld's ``(row, col)`` cells). Nothing about the
        decision problem depends on it; :func:`irl_lab.policy_iteration` uses it
        to start large problems from a coarse-to-fine solution.
        """
        return self._coordinates

    @property
    def initial(self) -> np.ndarray:
        """Initial distribution ``p0``, read-only array of shape (S,)."""
        return self._initial

    @property
    def P(self) -> sp.csr_matrix:
        """Transitions as CSR of shape (S*A, S); row ``s*A + a`` is ``P(.|s, a)``."""
        return self._P

    @property
    def transitions(self) -> sp.csr_matrix:
        """Alias of :attr:`P`."""
        return self._P

    @property
    def F(self):
        """The feature map ``F`` of shape (k, S*A) (lecture §3.3, eq. 38).

        Column ``s*A + a`` is ``phi(s)``, so ``mu = F @ eta.ravel()``. Built on
        first access and kept (read-only): a dense ndarray for dense features,
        a ``scipy.sparse.csr_array`` for sparse ones (``F @ eta.ravel()`` is
        then still a (k,) ndarray). Library code computes ``F eta`` as
        ``features.T @ eta.sum(axis=1)``, which needs no F at all.
        """
        if self._F is None:
            A = self._n_actions
            if sp.issparse(self._features):
                # F = Phi^T E^T with E the (S*A, S) matrix repeating each state A times.
                E = _repeat_matrix(self._n_states, A)
                F = sp.csr_array((E @ self._features).T)
                for arr in (F.data, F.indices, F.indptr):
                    arr.setflags(write=False)
            else:
                F = np.repeat(self._features.T, A, axis=1)
                F.setflags(write=False)
            self._F = F
        return self._F

    def dense_transitions(self) -> np.ndarray:
        """Transitions as a dense (S, A, S) array (small MDPs only)."""
        return self._P.toarray().reshape(self._n_states, self._n_actions, self._n_states)

    def policy_transitions(self, policy) -> sp.csr_matrix:
        """State-to-state matrix ``P_pi`` of shape (S, S), ``P_pi[s, s'] = sum_a pi(a|s) P(s'|s,a)``."""
        pi = as_stochastic_policy(self, policy)
        return policy_matrix(pi) @ self._P

    def __repr__(self) -> str:
        return (
            f"MDP(n_states={self.n_states}, n_actions={self.n_actions}, "
            f"n_features={self.n_features}, gamma={self.gamma})"
        )


def _repeat_matrix(S: int, A: int) -> sp.csr_array:
    """The (S*A, S) 0/1 matrix ``E`` with ``E[s*A + a, s] = 1`` (repeat each state A times)."""
    return sp.csr_array((np.ones(S * A), np.repeat(np.arange(S), A), np.arange(S * A + 1)), shape=(S * A, S))


def dense_features(mdp: "MDP") -> np.ndarray:
    """``mdp.features`` as a dense (S, k) ndarray (a copy when they are sparse)."""
    phi = mdp.features
    return phi.toarray() if sp.issparse(phi) else phi


def feature_range(mdp: "MDP") -> tuple[np.ndarray, np.ndarray]:
    """Per-feature ``(min_s phi_j(s), max_s phi_j(s))``, two dense (k,) arrays (implicit zeros count)."""
    phi = mdp.features
    if sp.issparse(phi):
        return np.asarray(phi.min(axis=0).toarray()).ravel(), np.asarray(phi.max(axis=0).toarray()).ravel()
    return phi.min(axis=0), phi.max(axis=0)


def repeat_features(mdp: "MDP"):
    """``Phi_rep`` (S*A, k), row ``s*A + a`` = ``phi(s)``, i.e. ``F^T``; sparse iff the features are."""
    phi = mdp.features
    if sp.issparse(phi):
        return sp.csr_array(_repeat_matrix(mdp.n_states, mdp.n_actions) @ phi)
    return np.repeat(phi, mdp.n_actions, axis=0)


# --------------------------------------------------------------------- policies
def validate_policy(mdp: MDP, policy, *, name: str = "policy") -> np.ndarray:
    """Check a policy against ``mdp`` and return it in its own form.

    A policy is deterministic, an integer array of shape (S,) with entries in
    ``0..A-1``, or stochastic, a float array of shape (S, A) whose rows are
    distributions.

    Returns
    -------
    ndarray
        int array (S,) for a deterministic policy, float array (S, A) otherwise.
    """
    arr = np.asarray(policy)
    S, A = mdp.n_states, mdp.n_actions
    if arr.ndim == 1:
        if arr.shape != (S,):
            raise ValueError(f"{name} must have shape ({S},) or ({S}, {A}), got shape {arr.shape}")
        if arr.dtype.kind == "f":
            if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
                s = int(np.flatnonzero(~np.isfinite(arr) | (arr != np.round(arr)))[0])
                raise ValueError(
                    f"{name} is deterministic but has a non-integer action {float(arr[s])!r} at state {s}"
                )
        elif arr.dtype.kind not in "iub":
            raise ValueError(f"{name} must hold integer actions, got dtype {arr.dtype}")
        acts = arr.astype(np.int64)
        bad = (acts < 0) | (acts >= A)
        if bad.any():
            s = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{name} has action {acts[s]} at state {s}, outside 0..{A - 1}")
        return acts
    if arr.ndim == 2:
        if arr.shape != (S, A):
            raise ValueError(f"{name} must have shape ({S},) or ({S}, {A}), got shape {arr.shape}")
        pi = _as_float_array(arr, name)
        _check_finite(pi, name)
        if (pi < 0).any():
            s, a = (int(i) for i in np.argwhere(pi < 0)[0])
            raise ValueError(f"{name} has a negative probability {pi[s, a]:g} at state {s}, action {a}")
        sums = pi.sum(axis=1)
        off = np.abs(sums - 1.0) > PROB_ATOL
        if off.any():
            s = int(np.flatnonzero(off)[0])
            raise ValueError(f"{name} row at state {s} sums to {sums[s]:.10g}, not 1")
        return pi
    raise ValueError(f"{name} must have shape ({S},) or ({S}, {A}), got shape {arr.shape}")


def as_stochastic_policy(mdp: MDP, policy, *, name: str = "policy") -> np.ndarray:
    """Validate ``policy`` and return it as a float array (S, A) of action probabilities."""
    pi = validate_policy(mdp, policy, name=name)
    if pi.ndim == 1:
        out = np.zeros((mdp.n_states, mdp.n_actions))
        out[np.arange(mdp.n_states), pi] = 1.0
        return out
    return pi


def policy_matrix(pi: np.ndarray) -> sp.csr_matrix:
    """The sparse (S, S*A) matrix ``Pi`` with ``Pi[s, s*A + a] = pi(a|s)``.

    ``Pi @ mdp.P`` is the state chain ``P_pi``; ``Pi @ R.ravel()`` is ``r_pi``.
    """
    S, A = pi.shape
    rows = np.repeat(np.arange(S), A)
    cols = np.arange(S * A)
    return sp.csr_matrix((pi.ravel(), (rows, cols)), shape=(S, S * A))


# ---------------------------------------------------------------------- rewards
def state_action_reward(mdp: MDP, *, theta=None, reward=None) -> np.ndarray:
    """Resolve a reward given as ``theta=`` or ``reward=``, as an (S, A) array.

    Every function of irl_lab that takes a reward takes it this way: keyword
    only, exactly one of the two, validated here.

    Parameters
    ----------
    theta : ndarray of shape (k,), optional
        Reward weights; ``r(s) = theta . phi(s)`` (lecture eq. 7).
    reward : ndarray of shape (S,) or (S, A), optional
        Explicit reward over states or state-action pairs.
    """
    if (reward is None) == (theta is None):
        raise ValueError("give exactly one of reward= or theta=")
    S, A = mdp.n_states, mdp.n_actions
    if theta is not None:
        th = validate_theta(mdp, theta)
        r = mdp.features @ th
        return np.broadcast_to(r[:, None], (S, A)).copy()
    r = _as_float_array(reward, "reward")
    _check_finite(r, "reward")
    if r.shape == (S,):
        return np.broadcast_to(r[:, None], (S, A)).copy()
    if r.shape == (S, A):
        return r.copy()
    raise ValueError(f"reward must have shape ({S},) or ({S}, {A}), got shape {r.shape}")


def validate_theta(mdp: MDP, theta, *, name: str = "theta") -> np.ndarray:
    """Check reward weights ``theta`` of shape (k,) and return them as floats."""
    th = _as_float_array(theta, name)
    if th.shape != (mdp.n_features,):
        raise ValueError(f"{name} must have shape ({mdp.n_features},), got shape {th.shape}")
    _check_finite(th, name)
    return th
