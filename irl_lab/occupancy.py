"""Occupancy measures and feature expectations (lecture eq. 8-9, 31, 38).

``eta(s, a) = sum_t gamma^t P(s_t = s, a_t = a)`` from ``s_0 ~ p0`` is computed
exactly: the discounted state visitation ``d`` solves the Bellman flow
equation ``d = p0 + gamma P_pi^T d`` and ``eta(s, a) = d(s) pi(a|s)``. Its
total mass is ``1 / (1 - gamma)``.

Then ``mu(pi) = F eta`` (eq. 38) ``= sum_s d(s) phi(s)``, and the policy
value is ``V(pi) = theta . mu(pi)`` (eq. 9).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .mdp import MDP, PROB_ATOL, as_stochastic_policy, state_action_reward, validate_theta
from .planning import PolicyEvaluator

__all__ = ["occupancy_measure", "state_occupancy", "feature_expectations", "policy_value"]


def _evaluator(mdp: MDP, policy, evaluator: Optional[PolicyEvaluator]) -> PolicyEvaluator:
    if evaluator is None:
        return PolicyEvaluator(mdp, policy)
    # A stale evaluator would silently give another policy's (or MDP's) answer.
    if evaluator.mdp is not mdp:
        raise ValueError("evaluator was built for a different MDP than mdp")
    pi = as_stochastic_policy(mdp, policy)
    if np.max(np.abs(pi - evaluator.stochastic_policy())) > PROB_ATOL:
        raise ValueError("evaluator was built for a different policy than policy")
    return evaluator


def state_occupancy(mdp: MDP, policy, *, normalize: bool = False, evaluator: Optional[PolicyEvaluator] = None) -> np.ndarray:
    """Discounted state visitation ``d(s) = sum_t gamma^t P(s_t = s)``, shape (S,).

    Mass ``1/(1-gamma)``, or 1 with ``normalize=True``.
    """
    d = _evaluator(mdp, policy, evaluator).state_occupancy()
    return d * (1 - mdp.gamma) if normalize else d


def occupancy_measure(mdp: MDP, policy, *, normalize: bool = False, evaluator: Optional[PolicyEvaluator] = None) -> np.ndarray:
    """The occupancy measure ``eta`` of the lecture's eq. 38, shape (S, A).

    Parameters
    ----------
    mdp : MDP
    policy : int ndarray (S,) or float ndarray (S, A)
    normalize : bool
        Multiply by ``(1 - gamma)`` so that ``eta`` sums to 1.
    evaluator : PolicyEvaluator, optional
        A factorisation of this very policy to reuse (e.g.
        ``policy_iteration(...).evaluator``).

    Returns
    -------
    ndarray (S, A)
        Non-negative, summing to ``1/(1-gamma)`` (or 1 if normalised).
        ``eta.ravel()`` is indexed by ``s*A + a``, the column order of ``mdp.F``.
    """
    ev = _evaluator(mdp, policy, evaluator)
    d = ev.state_occupancy()
    eta = d[:, None] * ev.stochastic_policy()
    return eta * (1 - mdp.gamma) if normalize else eta


def feature_expectations(mdp: MDP, policy, *, normalize: bool = False, evaluator: Optional[PolicyEvaluator] = None) -> np.ndarray:
    """Feature expectations ``mu(pi) = E[sum_t gamma^t phi(s_t)] = F eta`` (eq. 8, 38).

    Returns
    -------
    ndarray (k,)
        Unnormalised by default; ``normalize=True`` gives ``(1-gamma) mu``,
        the scale of Abbeel & Ng (2004).
    """
    d = state_occupancy(mdp, policy, normalize=normalize, evaluator=evaluator)
    # F eta = Phi^T d: summing eta over actions first avoids the (k, S*A) F.
    return mdp.features.T @ d


def policy_value(
    mdp: MDP,
    policy,
    *,
    theta=None,
    reward=None,
    normalize: bool = False,
    evaluator: Optional[PolicyEvaluator] = None,
) -> float:
    """``V(pi) = theta . mu(pi)`` (eq. 9), equal to ``p0 . V^pi`` for reward ``theta . phi``.

    Parameters
    ----------
    policy : int ndarray (S,) or float ndarray (S, A)
    theta : ndarray (k,), optional
        Reward weights (eq. 7); then ``V = theta . mu``.
    reward : ndarray (S,) or (S, A), optional
        Explicit reward; then ``V = sum_{s,a} eta(s, a) r(s, a)``. Give exactly one.
    normalize : bool
        Multiply by ``(1 - gamma)`` (per-step reward units).
    """
    if theta is not None and reward is None:
        th = validate_theta(mdp, theta)
        return float(th @ feature_expectations(mdp, policy, normalize=normalize, evaluator=evaluator))
    R = state_action_reward(mdp, theta=theta, reward=reward)
    return float(np.sum(R * occupancy_measure(mdp, policy, normalize=normalize, evaluator=evaluator)))
