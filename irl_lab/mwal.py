"""MWAL: apprenticeship learning by multiplicative weights (Syed & Schapire 2008).

Syed & Schapire (2008), "A game-theoretic approach to apprenticeship
learning", NIPS. The zero-sum game of :mod:`irl_lab.lpal`: the learner picks
a policy ``psi``, the adversary a reward ``theta = signs * w`` with ``w`` in
the simplex over the ``k`` features, and the learner's payoff is
``w . signs * (mu(psi) - mu_E)`` (normalised units, features in ``[-1, 1]``).
Its value ``v* >= 0``.

MWAL plays the adversary with Freund & Schapire's multiplicative weights and
the learner with a best response (one planner call per round):

1. ``w_t = W_t / sum(W_t)``;
2. ``psi_t`` = an optimal policy for ``theta_t = signs * w_t`` and
   ``mu_t = mu(psi_t)`` (exact);
3. ``W_{t+1,i} = W_{t,i} beta^{G_i}`` with the loss
   ``G_i = (signs_i (mu_t,i - mu_E,i) + 2) / 4`` in ``[0, 1]`` and
   ``beta = 1 / (1 + sqrt(2 ln k / T))``.

It returns the uniform mixture of ``psi_1..psi_T``. With the regret bound of
multiplicative weights (Freund & Schapire 1999),

``min_i signs_i (mu_bar - mu_E)_i >= (1/T) sum_t w_t . signs (mu_t - mu_E) - 4 Delta_T >= v* - 4 Delta_T``,

``Delta_T = sqrt(2 ln k / T) + ln k / T``, so the mixture's value under every
reward in the simplex is at least the expert's plus ``v* - 4 Delta_T``; and
``v* <= min_t w_t . signs (mu_t - mu_E)`` because each ``psi_t`` is a best
response. Both ends are returned, and they bracket the exact ``v*`` of
:func:`irl_lab.lpal`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .lpal import _check_signs, _expert_mu, _policy_from_occupancy
from .mdp import MDP, _check_int
from .occupancy import feature_expectations, occupancy_measure
from .planning import policy_iteration

__all__ = ["MWALResult", "mwal", "mwal_round"]


def mwal_round(log_weights, mu, mu_expert, *, beta: float, signs=None) -> np.ndarray:
    """One multiplicative-weights update of MWAL (step 3), in log space.

    Parameters
    ----------
    log_weights : ndarray (k,)
        ``log W_t``.
    mu, mu_expert : ndarray (k,)
        The best response's and the expert's normalised feature expectations.
    beta : float in (0, 1)
    signs : ndarray (k,) of +1/-1, optional

    Returns
    -------
    ndarray (k,)
        ``log W_{t+1} = log W_t + G log beta`` with
        ``G = (signs (mu - mu_E) + 2) / 4``.
    """
    lw = np.asarray(log_weights, dtype=float)
    mu = np.asarray(mu, dtype=float)
    mu_e = np.asarray(mu_expert, dtype=float)
    k = lw.shape[0] if lw.ndim == 1 else -1
    if lw.ndim != 1 or mu.shape != (k,) or mu_e.shape != (k,):
        raise ValueError(f"log_weights, mu and mu_expert must have one shape (k,), got {lw.shape}, {mu.shape}, {mu_e.shape}")
    if not 0.0 < float(beta) < 1.0:
        raise ValueError(f"beta must lie in (0, 1), got {beta!r}")
    s = np.ones(k) if signs is None else np.asarray(signs, dtype=float)
    G = (s * (mu - mu_e) + 2.0) / 4.0
    if (G < -1e-12).any() or (G > 1 + 1e-12).any():
        raise ValueError("signs * (mu - mu_expert) must lie in [-2, 2]: features must lie in [-1, 1] and mu be normalised")
    out = lw + G * np.log(beta)
    return out - out.max()  # a constant shift leaves w unchanged and keeps exp() in range


@dataclass
class MWALResult:
    """What :func:`mwal` returns.

    Attributes
    ----------
    policy : ndarray (S, A)
        A stationary policy with the mixture's occupancy measure (the average
        of the ``psi_t``'s), hence its feature expectations ``mu_bar``.
    policies : list of int ndarray (S,)
        ``psi_1..psi_T``; the paper's mixture picks one uniformly per episode.
    mixture_weights : ndarray (T,)
        Uniform, ``1/T``.
    mu : ndarray (k,)
        ``mu_bar = (1/T) sum_t mu_t`` (normalised).
    mu_expert : ndarray (k,)
    theta : ndarray (k,)
        ``signs * mean_t w_t``: the adversary's average strategy, a reward in
        the simplex (used to transfer MWAL to other maps).
    value : float
        ``min_i signs_i (mu_bar - mu_E)_i``: the mixture's guaranteed margin
        over the expert under every reward in the simplex.
    value_upper : float
        ``min_t w_t . signs (mu_t - mu_E) >= v*``.
    average_payoff : float
        ``(1/T) sum_t w_t . signs (mu_t - mu_E)``.
    guarantee : float
        ``average_payoff - 4 Delta_T``; ``value >= guarantee`` always.
    history : dict of lists
        Per round: ``w`` (k,), ``payoff`` ``w_t . signs (mu_t - mu_E)``, ``mu`` (k,).
    """

    policy: np.ndarray
    policies: list
    mixture_weights: np.ndarray
    mu: np.ndarray
    mu_expert: np.ndarray
    theta: np.ndarray
    value: float
    value_upper: float
    average_payoff: float
    guarantee: float
    history: dict = field(default_factory=dict)

    @property
    def n_iter(self) -> int:
        return len(self.policies)


def mwal(mdp: MDP, mu_expert, *, n_iter: int = 100, signs=None, init_policy=None) -> MWALResult:
    """Multiplicative Weights Apprenticeship Learning (Syed & Schapire 2008, Algorithm 1).

    Parameters
    ----------
    mdp : MDP
        Features must lie in ``[-1, 1]`` (the loss ``G`` must lie in ``[0, 1]``).
    mu_expert : ndarray (k,), or trajectories
        The expert's *normalised* feature expectations ``(1 - gamma) mu_E``,
        or demonstrations, from which ``mu_hat_E`` is estimated.
    n_iter : int
        Rounds ``T`` (planner calls). The guarantee's slack is ``4 Delta_T``
        (module docstring); the paper's ``T = O(ln k / ((1 - gamma) eps)^2)``.
    signs : ndarray (k,) of +1/-1, optional
        Known signs of the true reward weights (default +1).
    init_policy : int ndarray (S,), optional
        Warm start of the first planner call.

    Returns
    -------
    MWALResult
    """
    mu_e = _expert_mu(mdp, mu_expert, True)
    s = _check_signs(mdp, signs)
    T = _check_int(n_iter, "n_iter", 1)
    feats = mdp.features
    if feats.size and float(np.max(np.abs(feats))) > 1.0 + 1e-12:
        i, j = (int(v) for v in np.unravel_index(np.argmax(np.abs(feats)), feats.shape))
        raise ValueError(f"mwal needs features in [-1, 1]; features[{i}, {j}] = {feats[i, j]:g}")
    k = mdp.n_features
    beta = 1.0 / (1.0 + np.sqrt(2.0 * np.log(k) / T)) if k > 1 else 0.5
    lw = np.zeros(k)
    pol = init_policy
    policies, ws, payoffs, mus = [], [], [], []
    occ = np.zeros((mdp.n_states, mdp.n_actions))
    for _ in range(T):
        w = np.exp(lw)
        w /= w.sum()
        plan = policy_iteration(mdp, theta=s * w, init_policy=pol)
        pol = plan.policy
        mu = feature_expectations(mdp, pol, normalize=True, evaluator=plan.evaluator)
        occ += occupancy_measure(mdp, pol, normalize=True, evaluator=plan.evaluator)
        policies.append(pol)
        ws.append(w)
        mus.append(mu)
        payoffs.append(float(w @ (s * (mu - mu_e))))
        lw = mwal_round(lw, mu, mu_e, beta=beta, signs=s)
    mu_bar = np.mean(mus, axis=0)
    delta = np.sqrt(2.0 * np.log(k) / T) + np.log(k) / T
    avg = float(np.mean(payoffs))
    return MWALResult(
        policy=_policy_from_occupancy(occ / T),
        policies=policies,
        mixture_weights=np.full(T, 1.0 / T),
        mu=mu_bar,
        mu_expert=mu_e,
        theta=s * np.mean(ws, axis=0),
        value=float(np.min(s * (mu_bar - mu_e))),
        value_upper=float(np.min(payoffs)),
        average_payoff=avg,
        guarantee=avg - 4.0 * delta,
        history={"w": ws, "payoff": payoffs, "mu": mus},
    )
