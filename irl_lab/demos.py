"""Demonstrations: sampling trajectories and their empirical feature expectations (eq. 8)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from ._validation import check_int as _check_int, check_rng
from .mdp import MDP, as_stochastic_policy, state_action_reward

__all__ = [
    "Trajectories", "sample_trajectories", "empirical_feature_expectations", "discounted_returns",
    "parse_trajectories",
]


@dataclass(frozen=True)
class Trajectories:
    """A batch of equal-length trajectories.

    Attributes
    ----------
    states : int ndarray (n, horizon)
        ``states[i, t]`` is ``s_t`` of trajectory ``i``.
    actions : int ndarray (n, horizon)
        ``actions[i, t]`` is ``a_t``, taken in ``states[i, t]``.
    """

    states: np.ndarray
    actions: np.ndarray

    def __len__(self) -> int:
        return self.states.shape[0]

    @property
    def horizon(self) -> int:
        return self.states.shape[1]

    def __iter__(self):
        return iter(zip(self.states, self.actions))


def _sample_categorical(cdf_rows: np.ndarray, u: np.ndarray) -> np.ndarray:
    # Vectorised inverse-CDF sampling, one draw per row.
    idx = (u[:, None] > cdf_rows).sum(axis=1)
    return np.minimum(idx, cdf_rows.shape[1] - 1)


def sample_trajectories(mdp: MDP, policy, n: int, horizon: int, rng: np.random.Generator) -> Trajectories:
    """Roll out ``policy`` ``n`` times for ``horizon`` steps from ``s_0 ~ p0``.

    All ``n`` trajectories advance together, so the cost is
    ``O(horizon * n * branching)`` with no Python loop over states.

    Parameters
    ----------
    policy : int ndarray (S,) or float ndarray (S, A)
    n, horizon : int
        Number of trajectories (>= 1) and steps per trajectory (>= 1).
    rng : numpy.random.Generator
        The only source of randomness.

    Returns
    -------
    Trajectories
        ``states`` and ``actions`` of shape (n, horizon).
    """
    check_rng(rng)
    n = _check_int(n, "n", 1)
    horizon = _check_int(horizon, "horizon", 1)
    pi = as_stochastic_policy(mdp, policy)
    A = mdp.n_actions
    P = mdp.P
    pi_cdf = np.cumsum(pi, axis=1)
    p0_cdf = np.cumsum(mdp.initial)
    states = np.empty((n, horizon), dtype=np.int64)
    actions = np.empty((n, horizon), dtype=np.int64)
    s = np.minimum(np.searchsorted(p0_cdf, rng.random(n), side="right"), mdp.n_states - 1)
    indptr, indices, data = P.indptr, P.indices, P.data
    for t in range(horizon):
        a = _sample_categorical(pi_cdf[s], rng.random(n))
        states[:, t] = s
        actions[:, t] = a
        if t + 1 == horizon:
            break
        rows = s * A + a
        # Sample s' from each CSR row: compare u against the row's cumulative mass.
        starts, ends = indptr[rows], indptr[rows + 1]
        u = rng.random(n)
        lengths = ends - starts
        width = int(lengths.max())
        offs = starts[:, None] + np.arange(width)[None, :]
        valid = np.arange(width)[None, :] < lengths[:, None]
        probs = np.where(valid, data[np.minimum(offs, data.size - 1)], 0.0)
        k = _sample_categorical(np.cumsum(probs, axis=1), u)
        k = np.minimum(k, lengths - 1)
        s = indices[starts + k]
    return Trajectories(states, actions)


def _int_steps(arr: np.ndarray, what: str, hi: int, i: int, name: str) -> np.ndarray:
    """Validate integer entries in ``0..hi-1`` of trajectory ``i``'s states or actions."""
    if arr.dtype.kind not in "iub" and not np.all(np.isfinite(arr) & (arr == np.round(arr))):
        raise ValueError(f"{name}: trajectory {i} holds non-integer {what}s; {what}s must be integers")
    out = arr.astype(np.int64)
    bad = (out < 0) | (out >= hi)
    if bad.any():
        j, t = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"{name}: trajectory {i + j}: {what} {out[j, t]} at step {t} is outside 0..{hi - 1}")
    return out


def parse_trajectories(
    trajectories, n_states: int, n_actions: Optional[int] = None, *, actions: bool = False,
    name: str = "trajectories",
) -> List[Tuple[np.ndarray, Optional[np.ndarray]]]:
    """The one trajectory parser of irl_lab: batches ``(states, actions)`` of int arrays (n, H).

    Accepts a :class:`Trajectories` (one batch), a sequence of ``(states,
    actions)`` pairs or (unless ``actions``) of state arrays, each of which may
    have its own length (one batch of one row each), or (unless ``actions``) an
    int array (or flat list) of states, (H,) for one trajectory or (n, H). Every state lies in
    ``0..n_states-1`` and, when actions are kept, every action in
    ``0..n_actions-1`` with the states' shape. ``actions=True`` demands the
    actions; otherwise the second element is the actions if given, else None.
    Raises a ValueError naming ``name`` and the trajectory on bad input,
    including no trajectory or a trajectory of no step.
    """
    def batch(st, ac, i):
        st = np.asarray(st)
        if st.ndim != 2 or st.shape[1] == 0:
            raise ValueError(f"{name}: trajectory {i} must be a non-empty 1-D sequence of states")
        st = _int_steps(st, "state", n_states, i, name)
        if ac is None:
            return st, None
        ac = np.asarray(ac)
        if ac.shape != st.shape:
            raise ValueError(f"{name}: trajectory {i}: states and actions must have the same shape, "
                             f"got {st.shape[1:]} and {ac.shape[1:]}")
        return st, _int_steps(ac, "action", n_actions, i, name)

    if isinstance(trajectories, Trajectories):
        st = np.asarray(trajectories.states)
        if st.ndim == 2 and st.shape[0] == 0:
            raise ValueError(f"{name} is empty: need at least one trajectory")
        if st.ndim != 2 or st.shape[1] == 0:
            raise ValueError(f"{name}.states must have shape (n, horizon) with horizon >= 1, got shape {st.shape}")
        return [batch(st, None if n_actions is None else trajectories.actions, 0)]
    if (not actions and isinstance(trajectories, (list, tuple)) and trajectories
            and all(np.ndim(x) == 0 for x in trajectories)):
        trajectories = np.asarray(trajectories)  # a flat list of states: one trajectory
    if isinstance(trajectories, np.ndarray) and not actions:
        st = np.atleast_1d(trajectories)
        if st.size == 0:
            raise ValueError(f"{name} is empty: need at least one trajectory")
        if st.ndim > 2:
            raise ValueError(f"{name} as an array must be (n, horizon) or (horizon,), got shape {st.shape}")
        return [batch(np.atleast_2d(st), None, 0)]
    try:
        items = list(trajectories)
    except TypeError:
        raise ValueError(f"{name} must be a Trajectories or a sequence of (states, actions) pairs"
                         + ("" if actions else " or of state arrays")
                         + f", got {type(trajectories).__name__}") from None
    if not items:
        raise ValueError(f"{name} is empty: need at least one demonstration")
    out = []
    for i, tr in enumerate(items):
        pair = isinstance(tr, (tuple, list)) and len(tr) == 2 and np.ndim(tr[0]) == 1
        if actions and not pair:
            raise ValueError(f"{name}: trajectory {i} must be a (states, actions) pair: the actions are needed here")
        st, ac = (tr[0], tr[1]) if pair else (tr, None)
        st = np.asarray(st)
        if st.ndim != 1:
            raise ValueError(f"{name}: trajectory {i} must be a non-empty 1-D sequence of states")
        keep = ac is not None and n_actions is not None
        out.append(batch(st[None, :], np.asarray(ac)[None, :] if keep else None, i))
    return out


def empirical_feature_expectations(mdp: MDP, trajectories, *, normalize: bool = False) -> np.ndarray:
    """Monte Carlo estimate of ``mu`` (eq. 8): ``(1/m) sum_i sum_t gamma^t phi(s_t^(i))``.

    Parameters
    ----------
    trajectories : Trajectories, or sequence of (states, actions) pairs or of state arrays
        Trajectories may differ in length; each is truncated where it ends,
        so a horizon ``H`` biases the estimate by at most
        ``gamma^H max|phi| / (1 - gamma)``.
    normalize : bool
        Multiply by ``(1 - gamma)``.

    Returns
    -------
    ndarray (k,)
        Its error against :func:`irl_lab.feature_expectations` shrinks as ``1/sqrt(m)``.
    """
    S = mdp.n_states
    total = np.zeros(mdp.n_features)
    m = 0
    for b, _ in parse_trajectories(trajectories, S):
        disc = mdp.gamma ** np.arange(b.shape[1])
        # Discounted visit counts per state, then one product with phi.
        counts = np.bincount(b.ravel(), weights=np.broadcast_to(disc, b.shape).ravel(), minlength=S)
        total += mdp.features.T @ counts
        m += b.shape[0]
    mu = total / m
    return mu * (1 - mdp.gamma) if normalize else mu


def discounted_returns(mdp: MDP, trajectories: Trajectories, *, theta=None, reward=None) -> np.ndarray:
    """Discounted return ``sum_t gamma^t r(s_t, a_t)`` of each trajectory (eq. 6, 28).

    Parameters
    ----------
    trajectories : Trajectories
        Equal-length trajectories, states and actions of shape (n, horizon).
    theta : ndarray (k,), optional
        Linear reward ``theta . phi(s)``; then the mean of the returns equals
        ``theta . empirical_feature_expectations(mdp, trajectories)`` (eq. 30).
    reward : ndarray (S,) or (S, A), optional
        Per-step reward or any per-state-action quantity (e.g. a loss ``l``,
        whose discounted sum counts disagreements, eq. 36). Give exactly one.

    Returns
    -------
    ndarray (n,)
        Truncated at the horizon ``H``, which biases each return by at most
        ``gamma^H max|r| / (1 - gamma)``.
    """
    if not isinstance(trajectories, Trajectories):
        raise ValueError("trajectories must be a Trajectories (from sample_trajectories)")
    R = state_action_reward(mdp, theta=theta, reward=reward)
    ((states, actions),) = parse_trajectories(trajectories, mdp.n_states, mdp.n_actions, actions=True)
    disc = mdp.gamma ** np.arange(trajectories.horizon)
    return (R[states, actions] * disc).sum(axis=1)
