"""Case builders and judging pieces that several exercise modules share (never an exercise).

The flow-equation mutants (:func:`state_mutants`) diagnose the same slips in exercises 1, 2, 6
and 7; :func:`expert_and_policies` builds the max-margin cases of exercises 3, 4 and 5. Sibling
exercise modules import these from here, never from each other.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

import irl_lab
from irl_lab import MDP

from ..framework import numeric, random_mdp, random_policy

__all__ = ["dense_flow", "state_mutants", "sa_labels", "feature_label", "value_scale", "absorbing_mdp", "unit_vector", "int_vector",
           "expert_and_policies", "MIX_MU_TOL", "MIX_D_TOL", "W_TOL"]

MIX_MU_TOL = 1e-3   # the mixture's mu, in units of max(1, max|mu_j|)
MIX_D_TOL = 1e-3    # its distance above the optimum, same units
W_TOL = 1e-4        # weights: negativity and |sum - 1|


def dense_flow(mdp: MDP, policy, *, p0=None, transpose: bool = True) -> np.ndarray:
    """d solving (I - gamma P_pi^T) d = p0, or with P_pi untransposed (a classic slip)."""
    P_pi = mdp.policy_transitions(policy).toarray()
    M = np.eye(mdp.n_states) - mdp.gamma * (P_pi.T if transpose else P_pi)
    return np.linalg.solve(M, mdp.initial if p0 is None else p0)


def state_mutants(mdp: MDP, policy) -> list:
    """(kind, d) for plausible wrong state visitations, kind naming the mistake."""
    S = mdp.n_states
    e0 = np.zeros(S)
    e0[0] = 1.0
    d = dense_flow(mdp, policy)
    # Order matters only when two mistakes give the same answer on a case (e.g.
    # γd = d - p0 when all mass sits in absorbing states): the commoner is named.
    return [
        ("normalised", d * (1 - mdp.gamma)),
        ("divided", d / (1 - mdp.gamma)),
        ("start0", dense_flow(mdp, policy, p0=e0)),
        ("uniform", dense_flow(mdp, policy, p0=np.full(S, 1.0 / S))),
        ("transposed", dense_flow(mdp, policy, transpose=False)),
        ("from_t1", d - mdp.initial),
    ]


def sa_labels(idx: tuple) -> str:
    return f"state {idx[0]}, action {idx[1]}"


def feature_label(idx: tuple) -> str:
    return f"feature {idx[0]}"


def value_scale(mdp: MDP, theta: np.ndarray) -> float:
    """The scale of a value under the reward θ·φ: max(1, max|r| / (1 − γ)), a bound on |V|."""
    return max(1.0, float(np.max(np.abs(mdp.features @ theta))) / (1 - mdp.gamma))


def absorbing_mdp(rng, gamma: float) -> MDP:
    """A chain that drains into an absorbing last state; starts anywhere but state 0."""
    S, A = int(rng.integers(3, 6)), 2
    P = np.zeros((S, A, S))
    for s in range(S - 1):
        P[s, 0, s + 1] = 1.0
        P[s, 1] = rng.dirichlet(np.ones(S))
    P[S - 1, :, S - 1] = 1.0
    p0 = np.zeros(S)
    p0[1:] = rng.dirichlet(np.ones(S - 1))
    return MDP(P, rng.normal(size=(S, 3)), gamma, p0)


def unit_vector(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else np.zeros_like(v)


def int_vector(out: Any, n: int, high: int, what: str) -> tuple[Optional[np.ndarray], Optional[str]]:
    """An output that must be an integer vector of shape (n,) with entries in 0..high-1."""
    hints = {(n, high): (f"that looks like a stochastic policy; {what} holds one action per state "
                         f"(an int array of shape ({n},))")}
    arr, msg = numeric(out, (n,), what, hints)
    if msg:
        return None, msg
    if not np.all(arr == np.round(arr)):
        i = int(np.flatnonzero(arr != np.round(arr))[0])
        return None, f"{what} should hold whole numbers (action indices), got a fraction at state {i}"
    bad = (arr < 0) | (arr >= high)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return None, f"{what} has an action outside 0..{high - 1} at state {i}"
    return arr.astype(np.int64), None


def expert_and_policies(rng: np.random.Generator, n: int, *, normalize: bool = True,
                        mdp: Optional[MDP] = None) -> tuple:
    """A random MDP, the feature expectations of an optimal expert and of ``n`` random policies."""
    mdp = mdp if mdp is not None else random_mdp(rng, S=int(rng.integers(4, 9)), A=int(rng.integers(2, 4)),
                                                 k=int(rng.integers(2, 5)))
    theta_true = rng.normal(size=mdp.n_features)
    expert = irl_lab.optimal_policy(mdp, theta=theta_true)
    mu_E = irl_lab.feature_expectations(mdp, expert, normalize=normalize)
    mus = np.array([irl_lab.feature_expectations(mdp, random_policy(rng, mdp, stochastic=False), normalize=normalize)
                    for _ in range(n)])
    return mdp, mu_E, mus
