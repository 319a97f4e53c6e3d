"""How close a learned policy or reward is to the expert (lecture eq. 9, 11-12; issue item 7).

* :func:`value_gap` and :func:`expected_value_difference` measure performance
  under the *true* reward: ``V(reference) - V(pi)`` with
  ``V(pi) = E_{s_0 ~ p0}[sum_t gamma^t r(s_t, a_t)] = theta . mu(pi)`` (eq. 9).
  They are the y-axis of the book's compounding-error figure (behaviour cloning
  against DAgger) and of the Abbeel & Ng (2004) Fig. 4 reproduction.
* :func:`policy_disagreement` is the rate of states where two policies act
  differently, optionally weighted by visitation.
* :func:`feature_expectation_gap` is ``||mu_E - mu||_2``, the convergence
  measure of Abbeel & Ng (2004), Fig. 3 (in their units with ``normalize=True``).

Units follow the library's one rule: values and feature expectations are
unnormalised by default; ``normalize=True`` means "multiplied by
``(1 - gamma)``", for inputs and outputs alike.

All values are exact (policy evaluation by a sparse solve), not Monte Carlo.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .mdp import MDP, state_action_reward, validate_policy, validate_theta
from .occupancy import feature_expectations
from .planning import PolicyEvaluator, optimal_policy

__all__ = [
    "value_gap",
    "expected_value_difference",
    "policy_disagreement",
    "feature_expectation_gap",
]


def _start_value(mdp: MDP, policy, R: np.ndarray, name: str) -> float:
    """``p0 . V^pi`` for the (S, A) reward ``R``."""
    pol = validate_policy(mdp, policy, name=name)
    return float(mdp.initial @ PolicyEvaluator(mdp, pol).values(R))


def value_gap(
    mdp: MDP,
    policy,
    reference_policy,
    *,
    theta=None,
    reward=None,
    normalize: bool = False,
) -> float:
    """Value lost by ``policy`` against ``reference_policy`` under the true reward.

    ``V(reference) - V(policy)`` with ``V(pi) = p0 . V^pi`` (lecture eq. 6, 9),
    computed exactly. The book uses it with ``reference_policy`` = the expert to
    show the compounding error of behaviour cloning against DAgger.

    Parameters
    ----------
    mdp : MDP
    policy, reference_policy : int ndarray (S,) or float ndarray (S, A)
    theta : ndarray (k,), optional
        True reward weights, ``r(s) = theta . phi(s)`` (eq. 7).
    reward : ndarray (S,) or (S, A), optional
        Explicit true reward. Give exactly one of ``theta`` and ``reward``.
    normalize : bool
        Multiply by ``(1 - gamma)``, so that the gap is in per-step reward
        units (the scale of Abbeel & Ng 2004).

    Returns
    -------
    float
        Positive when ``policy`` is worse than the reference; it can be
        negative if the reference is not optimal.
    """
    R = state_action_reward(mdp, theta=theta, reward=reward)
    gap = _start_value(mdp, reference_policy, R, "reference_policy") - _start_value(mdp, policy, R, "policy")
    return gap * (1 - mdp.gamma) if normalize else gap


def expected_value_difference(
    mdp: MDP,
    policy,
    *,
    theta=None,
    reward=None,
    reference_policy=None,
    normalize: bool = False,
) -> float:
    """Expected value difference ``V(pi*) - V(pi)`` under the true reward.

    The standard score of a learned reward (e.g. Levine et al. 2011): plan with
    the learned reward, then evaluate that policy under the true one
    (eq. 9: ``V(pi) = theta . mu(pi)``), against an optimal policy for it.

    Parameters
    ----------
    mdp : MDP
    policy : int ndarray (S,) or float ndarray (S, A)
    theta : ndarray (k,), optional
        True reward weights.
    reward : ndarray (S,) or (S, A), optional
        Explicit true reward. Give exactly one of ``theta`` and ``reward``.
    reference_policy : int ndarray (S,) or float ndarray (S, A), optional
        Compare against this policy instead of an optimal policy for the
        true reward (computed by :func:`irl_lab.optimal_policy` by default).
    normalize : bool
        Multiply by ``(1 - gamma)`` (per-step reward units, the scale of
        Abbeel & Ng 2004). Default ``False``, like every function of irl_lab.

    Returns
    -------
    float
        ``>= 0`` (up to round-off) when the reference is optimal; ``0`` for an
        optimal ``policy``.
    """
    R = state_action_reward(mdp, theta=theta, reward=reward)
    if reference_policy is None:
        reference_policy = optimal_policy(mdp, reward=R)
    return value_gap(mdp, policy, reference_policy, reward=R, normalize=normalize)


def _as_distribution_rows(policy, name: str, n_actions: Optional[int]) -> np.ndarray:
    """A policy as an (S, A) float array; int (S,) becomes one-hot with ``n_actions`` columns."""
    arr = np.asarray(policy)
    if arr.ndim == 2:
        pi = np.asarray(arr, dtype=float)
        if not np.all(np.isfinite(pi)) or (pi < 0).any() or not np.allclose(pi.sum(axis=1), 1.0, atol=1e-8):
            raise ValueError(f"{name} of shape {arr.shape} must have rows that are probability distributions")
        return pi
    if arr.ndim != 1:
        raise ValueError(f"{name} must have shape (S,) or (S, A), got shape {arr.shape}")
    if arr.dtype.kind == "f" and np.any(arr != np.round(arr)):
        raise ValueError(f"{name} is 1-D, so it must hold integer actions")
    acts = arr.astype(np.int64)
    if (acts < 0).any():
        s = int(np.flatnonzero(acts < 0)[0])
        raise ValueError(f"{name} has a negative action {acts[s]} at state {s}")
    A = int(acts.max()) + 1 if n_actions is None else n_actions
    if (acts >= A).any():
        s = int(np.flatnonzero(acts >= A)[0])
        raise ValueError(f"{name} has action {acts[s]} at state {s}, outside 0..{A - 1}")
    out = np.zeros((acts.size, A))
    out[np.arange(acts.size), acts] = 1.0
    return out


def policy_disagreement(policy_a, policy_b, *, weights=None) -> float:
    """Fraction of states where two policies act differently.

    For deterministic policies (int arrays (S,)) the disagreement at ``s`` is
    ``1[a(s) != b(s)]``. Stochastic policies (S, A) are compared by the total
    variation distance ``0.5 ||pi_a(.|s) - pi_b(.|s)||_1``, which reduces to
    that indicator for one-hot rows and to ``1 - pi_a(b(s)|s)`` against a
    deterministic ``b``; mixed inputs are allowed.

    Parameters
    ----------
    policy_a, policy_b : int ndarray (S,) or float ndarray (S, A)
    weights : ndarray (S,), optional
        Non-negative state weights, e.g. the expert's state visitation
        :func:`irl_lab.state_occupancy`; normalised to sum to one. Default:
        uniform over states.

    Returns
    -------
    float in [0, 1]
        ``0`` for identical policies, ``1`` when they differ at every
        (weighted) state.
    """
    a, b = np.asarray(policy_a), np.asarray(policy_b)
    if a.shape[:1] != b.shape[:1] or a.ndim not in (1, 2) or b.ndim not in (1, 2):
        raise ValueError(
            f"policy_a and policy_b must cover the same states, got shapes {a.shape} and {b.shape}"
        )
    S = a.shape[0]
    if S == 0:
        raise ValueError("policy_a and policy_b are empty: need at least one state")
    if a.ndim == 1 and b.ndim == 1:
        _as_distribution_rows(a, "policy_a", None)  # validation only
        _as_distribution_rows(b, "policy_b", None)
        per_state = (a.astype(np.int64) != b.astype(np.int64)).astype(float)
    else:
        A = a.shape[1] if a.ndim == 2 else b.shape[1]
        pa = _as_distribution_rows(a, "policy_a", A)
        pb = _as_distribution_rows(b, "policy_b", A)
        if pa.shape != pb.shape:
            raise ValueError(
                f"policy_a and policy_b must have the same number of actions, got shapes {pa.shape} and {pb.shape}"
            )
        per_state = 0.5 * np.abs(pa - pb).sum(axis=1)
    if weights is None:
        return float(per_state.mean())
    w = np.asarray(weights, dtype=float)
    if w.shape != (S,):
        raise ValueError(f"weights must have shape ({S},), got shape {w.shape}")
    if not np.all(np.isfinite(w)) or (w < 0).any():
        raise ValueError("weights must be finite and non-negative")
    total = w.sum()
    if total <= 0:
        raise ValueError("weights sum to zero: give at least one state positive weight")
    return float(per_state @ w / total)


def feature_expectation_gap(
    mdp: MDP,
    mu_expert,
    policy_or_mu,
    *,
    normalize: bool = False,
    kind: str = "auto",
) -> float:
    """``||mu_E - mu||_2`` (Abbeel & Ng 2004, Fig. 3, with ``normalize=True``).

    Parameters
    ----------
    mdp : MDP
    mu_expert : ndarray (k,)
        The expert's feature expectations (eq. 8).
    policy_or_mu : ndarray
        Either a policy, int (S,) or float (S, A), whose exact ``mu`` is computed
        by :func:`irl_lab.feature_expectations` with the same ``normalize``; or
        a feature-expectation vector, float (k,).
    normalize : bool
        The units of ``mu_expert``, of a ``policy_or_mu`` that is a vector, and
        of the returned gap: ``True`` means multiplied by ``(1 - gamma)``, as
        ``feature_expectations(..., normalize=True)`` returns. Default ``False``.
    kind : {"auto", "policy", "mu"}
        How to read ``policy_or_mu``. ``"auto"``: a 2-D array or an integer 1-D
        array is a policy, a float 1-D array of length ``k`` is ``mu``. Use
        ``"policy"`` or ``"mu"`` to remove the ambiguity (e.g. a float-typed
        deterministic policy when ``k == S``).

    Returns
    -------
    float
        ``0`` for the expert's own policy (or ``mu``), in the units given by ``normalize``.
    """
    k = mdp.n_features
    mu_e = validate_theta(mdp, mu_expert, name="mu_expert")
    x = np.asarray(policy_or_mu)
    if kind not in ("auto", "policy", "mu"):
        raise ValueError(f"kind must be 'auto', 'policy' or 'mu', got {kind!r}")
    if kind == "auto":
        if x.ndim == 2 or (x.ndim == 1 and x.dtype.kind in "iub"):
            kind = "policy"
        elif x.ndim == 1 and x.shape == (k,):
            kind = "mu"
        else:
            raise ValueError(
                f"policy_or_mu of shape {x.shape} and dtype {x.dtype} is neither a policy "
                f"(int ({mdp.n_states},) or float ({mdp.n_states}, {mdp.n_actions})) nor mu (float ({k},))"
            )
    if kind == "policy":
        mu = feature_expectations(mdp, validate_policy(mdp, x, name="policy_or_mu"), normalize=normalize)
    else:
        mu = validate_theta(mdp, x, name="policy_or_mu")
    return float(np.linalg.norm(mu_e - mu))
