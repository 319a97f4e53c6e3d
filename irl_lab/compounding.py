"""Compounding errors: behaviour cloning against DAgger as the horizon grows (lecture §1).

The bounds of Ross & Bagnell (2010) and Ross, Gordon & Bagnell (2011) compare
two learners whose classifier errs with the same probability ``epsilon`` per
step, each on the distribution of states it was trained on. Over ``T`` steps,
with costs in [0, 1],

* behaviour cloning, trained on the expert's states, loses at most
  ``T**2 * epsilon`` against the expert;
* DAgger, trained on the states its own policies visit, loses at most
  ``u * T * epsilon`` (plus lower-order terms), where ``u`` bounds what one
  wrong action costs when the expert takes over afterwards.

:func:`compounding_errors` measures both losses at a *fixed* per-step error.
The learners are trained as the two algorithms train them, with tabular
cloning (:func:`irl_lab.behavior_cloning`, which extrapolates to unvisited
states from the nearest visited one), and their classification error is made
explicit: in a state it has labels for, a learner takes the labelled action
with probability ``1 - epsilon`` and one of the other actions, uniformly,
otherwise. Its costs are then computed exactly over the finite horizon
(:func:`finite_horizon_cost`); the seeds only vary DAgger's training rollouts.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ._validation import check_int, check_number
from .demos import Trajectories, sample_trajectories
from .imitation import behavior_cloning
from .mdp import MDP

__all__ = [
    "CompoundingResult",
    "compounding_errors",
    "erring_policy",
    "finite_horizon_cost",
    "recovery_cost",
]


def _check_cost(mdp: MDP, cost) -> np.ndarray:
    c = np.asarray(cost, dtype=float)
    if c.shape != (mdp.n_states,):
        raise ValueError(f"cost must have shape ({mdp.n_states},), got {c.shape}")
    if not np.all(np.isfinite(c)) or c.min() < 0 or c.max() > 1:
        raise ValueError("cost must be finite and in [0, 1] per step (the bounds assume it)")
    return c


def _check_horizon(horizon, name: str = "horizon") -> int:
    return check_int(horizon, name, 1)


def _check_epsilon(epsilon) -> float:
    e = check_number(epsilon, "epsilon", minimum=0.0)
    if e >= 1.0:
        raise ValueError(f"epsilon must be in [0, 1) (a per-step error rate), got {epsilon!r}")
    return e


def _policy_matrix(mdp: MDP, policy) -> np.ndarray:
    pi = np.asarray(policy)
    S, A = mdp.n_states, mdp.n_actions
    if pi.shape == (S,):
        if not np.issubdtype(pi.dtype, np.integer) or pi.min() < 0 or pi.max() >= A:
            raise ValueError(f"a deterministic policy must hold actions 0..{A - 1}")
        return np.eye(A)[pi]
    if pi.shape != (S, A):
        raise ValueError(f"policy must have shape ({S},) or ({S}, {A}), got {pi.shape}")
    pi = pi.astype(float)
    if pi.min() < 0 or not np.allclose(pi.sum(axis=1), 1.0):
        raise ValueError("policy rows must be probability distributions")
    return pi


def finite_horizon_cost(mdp: MDP, policy, cost, horizon: int) -> float:
    """Exact expected ``T``-step cost ``J_T(pi) = E[sum_{t=0}^{T-1} c(s_t)]`` from ``s_0 ~ p0``.

    Undiscounted, as in the imitation-learning bounds: the state distribution is
    pushed forward ``T - 1`` times through ``P_pi``.

    Parameters
    ----------
    mdp : MDP
    policy : int ndarray (S,) or float ndarray (S, A)
    cost : float ndarray (S,)
        Per-step cost of each state, in [0, 1].
    horizon : int
        ``T >= 1``.

    Returns
    -------
    float
    """
    c = _check_cost(mdp, cost)
    T = _check_horizon(horizon)
    pi = _policy_matrix(mdp, policy)
    P = mdp.P  # (S*A, S): row s*A + a
    p = np.asarray(mdp.initial, dtype=float)
    total = 0.0
    for t in range(T):
        total += float(p @ c)
        if t + 1 < T:
            p = P.T @ (p[:, None] * pi).ravel()
    return total


def recovery_cost(mdp: MDP, expert, cost, horizon: int) -> float:
    """``u``: the most one wrong action can cost when the expert acts afterwards.

    ``u = max over t < T, s, a of Q_t(s, a) - V_t(s)``, with ``V_t`` and ``Q_t``
    the expert's expected cost over the remaining ``t`` steps (computed by
    backward induction). This is the constant of the DAgger bound.

    Parameters
    ----------
    mdp : MDP
    expert : int ndarray (S,)
    cost : float ndarray (S,)
    horizon : int

    Returns
    -------
    float
    """
    c = _check_cost(mdp, cost)
    T = _check_horizon(horizon)
    pi = _policy_matrix(mdp, expert)
    S, A = mdp.n_states, mdp.n_actions
    P = mdp.P
    V = c.copy()  # one step left
    worst = 0.0
    for _ in range(1, T):
        Q = c[:, None] + (P @ V).reshape(S, A)
        V = np.sum(pi * Q, axis=1)
        worst = max(worst, float((Q - V[:, None]).max()))
    return worst


def erring_policy(actions, labelled, epsilon: float, n_actions: int) -> np.ndarray:
    """A learner whose classifier errs with probability ``epsilon`` where it has labels.

    Parameters
    ----------
    actions : int ndarray (S,)
        The learned action of every state (extrapolated where unlabelled).
    labelled : bool ndarray (S,)
        States the learner was trained on.
    epsilon : float
        Per-step error in labelled states: the learned action with probability
        ``1 - epsilon``, each other action with ``epsilon / (A - 1)``.
    n_actions : int

    Returns
    -------
    float ndarray (S, A)
        Unlabelled states keep their learned action, deterministically.
    """
    a = np.asarray(actions)
    lab = np.asarray(labelled, dtype=bool)
    e = _check_epsilon(epsilon)
    A = int(n_actions)
    if A < 2:
        raise ValueError(f"n_actions must be >= 2 for a wrong action to exist, got {n_actions!r}")
    if a.ndim != 1 or lab.shape != a.shape or a.min() < 0 or a.max() >= A:
        raise ValueError("actions and labelled must be (S,) arrays, actions in 0..n_actions-1")
    onehot = np.eye(A)[a]
    noisy = (1 - e) * onehot + e * (1 - onehot) / (A - 1)
    return np.where(lab[:, None], noisy, onehot)


@dataclass(frozen=True)
class CompoundingResult:
    """Costs against the horizon at a fixed per-step error.

    Attributes
    ----------
    horizons : int ndarray (n_T,)
    epsilon : float
    expert : float ndarray (n_T,)
        ``J_T`` of the expert.
    bc, dagger : float ndarray (n_T, n_seeds)
        ``J_T(learner) - J_T(expert)`` per horizon and seed. Behaviour cloning
        is trained on the expert's own (deterministic) rollouts, so its rows
        repeat across seeds when the world has no slip.
    u : float
        :func:`recovery_cost` at the largest horizon.
    """

    horizons: np.ndarray
    epsilon: float
    expert: np.ndarray
    bc: np.ndarray
    dagger: np.ndarray
    u: float


def compounding_errors(
    mdp: MDP,
    expert,
    cost,
    horizons: Sequence[int],
    *,
    epsilon: float,
    n_seeds: int,
    rng: np.random.Generator,
    n_rounds: int = 10,
    n_rollouts: int = 2,
    beta: float = 0.5,
    n_demos: int = 2,
    nearest_by=None,
) -> CompoundingResult:
    """Behaviour cloning and DAgger at per-step error ``epsilon``, for each horizon ``T``.

    For every ``T`` and seed, behaviour cloning clones ``n_demos`` expert
    rollouts of ``T`` steps; DAgger runs ``n_rounds`` rounds of ``n_rollouts``
    rollouts of ``T`` steps of the mixture "expert with probability
    ``beta**i``, else the current (erring) learner", labels every visited state
    with the expert's action, and re-clones all labels gathered so far. Both
    clone with ``fallback="nearest"``: an unvisited state copies the action of
    the nearest visited one, which is how a classifier extrapolates. Each final
    learner acts through :func:`erring_policy` and is scored exactly by
    :func:`finite_horizon_cost`.

    Parameters
    ----------
    mdp : MDP
    expert : int ndarray (S,)
    cost : float ndarray (S,)
        Per-step cost in [0, 1].
    horizons : sequence of int
        The horizons ``T`` (each >= 1).
    epsilon : float
        Per-step error of both learners on their training states, in [0, 1).
    n_seeds : int
        Independent repetitions (>= 2, for a standard error).
    rng : numpy.random.Generator
        Source of every seed.
    n_rounds, n_rollouts, n_demos : int
    beta : float
        DAgger's mixing schedule ``beta_i = beta**i`` (``beta_0 = 1``).
    nearest_by : float ndarray (S, d), optional
        State embedding for the nearest-state extrapolation (for grid worlds,
        the cell coordinates). Default: the features.

    Returns
    -------
    CompoundingResult
    """
    c = _check_cost(mdp, cost)
    pi_star = np.asarray(expert)
    if pi_star.shape != (mdp.n_states,) or not np.issubdtype(pi_star.dtype, np.integer):
        raise ValueError(f"expert must be a deterministic policy, an int array of shape ({mdp.n_states},)")
    Ts = np.array([_check_horizon(T, "horizons") for T in horizons], dtype=int)
    if Ts.size == 0:
        raise ValueError("horizons must not be empty")
    e = _check_epsilon(epsilon)
    for name, v, lo in (("n_seeds", n_seeds, 2), ("n_rounds", n_rounds, 1), ("n_rollouts", n_rollouts, 1),
                        ("n_demos", n_demos, 1)):
        if isinstance(v, bool) or int(v) != v or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    if not 0.0 <= float(beta) <= 1.0:
        raise ValueError(f"beta must be in [0, 1], got {beta!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator")
    A = mdp.n_actions

    def clone(states: np.ndarray):
        states = np.asarray(states, dtype=int)
        bc = behavior_cloning(mdp, Trajectories(states, pi_star[states]), fallback="nearest",
                              nearest_by=nearest_by)
        return bc.actions, bc.visited

    expert_cost = np.array([finite_horizon_cost(mdp, pi_star, c, T) for T in Ts])
    bc_loss = np.zeros((Ts.size, n_seeds))
    dagger_loss = np.zeros((Ts.size, n_seeds))
    for j in range(n_seeds):
        seed_rng = np.random.default_rng(rng.integers(2**63))
        for i, T in enumerate(Ts):
            demos = sample_trajectories(mdp, pi_star, n_demos, T, seed_rng)
            actions, visited = clone(demos.states)
            bc_loss[i, j] = finite_horizon_cost(mdp, erring_policy(actions, visited, e, A), c, T) - expert_cost[i]

            seen = np.empty((0, T), dtype=int)
            learner = np.eye(A)[pi_star]  # round 0: beta_0 = 1, the expert drives
            for k in range(n_rounds):
                b = float(beta) ** k
                mixture = b * np.eye(A)[pi_star] + (1 - b) * learner
                roll = sample_trajectories(mdp, mixture, n_rollouts, T, seed_rng)
                seen = np.vstack([seen, roll.states])
                actions, visited = clone(seen)
                learner = erring_policy(actions, visited, e, A)
            dagger_loss[i, j] = finite_horizon_cost(mdp, learner, c, T) - expert_cost[i]
    return CompoundingResult(horizons=Ts, epsilon=e, expert=expert_cost, bc=bc_loss, dagger=dagger_loss,
                             u=recovery_cost(mdp, pi_star, c, int(Ts.max())))
