r"""Maximum Margin Planning (Ratliff, Bagnell & Zinkevich, ICML 2006; lecture §3.3, eq. 34-41).

Setting
-------
Demonstration ``d = 1..D`` lives in its own MDP ``M_d`` (its own map, size,
dynamics) with feature map ``F_d`` (k, S_d A_d) (eq. 38), an expert occupancy
measure ``eta_d`` (S_d, A_d) and a loss ``l_d`` (S_d, A_d) (eq. 36,
:mod:`irl_lab.losses`). The reward weights ``theta`` (k,) are shared:
``r_d(s, a) = theta . phi_d(s)`` and a policy with occupancy ``eta`` earns
``theta^T F_d eta = theta . mu`` (eq. 9, 38).

Objective
---------
The structured-margin constraints (eq. 37 with the loss linear in ``eta``)
``theta^T F_d eta_d >= theta^T F_d eta + l_d^T eta - xi_d`` for *every*
``eta`` in the set ``G_d`` of occupancy measures of ``M_d`` (the Bellman-flow
polytope ``{eta >= 0 : sum_a eta(s,a) = p0(s) + gamma sum_{s',a'} P(s|s',a') eta(s',a')}``)
collapse, at the optimal slack, into one hinge per demonstration:

.. math::

    c(\theta) = \frac{\lambda}{2}\|\theta\|^2
      + \frac{1}{D}\sum_d \beta_d \Big[\max_{\eta \in G_d} (\theta^T F_d + l_d^T)\eta
      - \theta^T F_d \eta_d\Big].

This is the lecture's eq. 39 *corrected*: eq. 39 as printed omits the
``max over eta`` (its ``eta`` is then a free symbol; the text means the
maximiser ``eta_tilde_d``, the book's eta-tilde_d). Without the max the bracket is an affine function
of ``theta`` for one fixed ``eta`` and no longer says that the expert must
beat *every* policy by its loss. The max is what turns it into the
structured hinge loss: convex and piecewise linear in ``theta`` (a maximum
of affine functions), and non-negative whenever ``eta_d`` is itself in
``G_d`` (take ``eta = eta_d``).

* **lambda placement.** ``lam`` is the weight of the regulariser, as in the
  SVM form eq. 40 (``lam/2 ||theta||^2 + 1/D sum_d ...``) and in Ratliff et
  al.'s ``c(w)``. The lecture's eq. 39 instead writes
  ``1/2 ||theta||^2 + lambda_39 sum_d [...]``; dividing that by
  ``lambda_39 D`` shows the two have the same minimiser when
  ``lam = 1 / (lambda_39 D)``.
* **beta_d.** Ratliff et al.'s per-example weights (e.g. one over a path's
  length, so long and short examples count alike); eq. 41 uses them but the
  lecture never defines them. Here ``Demonstration.weight``, default 1.
* **Rewards, not costs.** Ratliff et al. learn *costs* ``w`` that a planner
  minimises, with the loss-augmented problem ``min (w^T F - l^T) eta``. As in
  the lecture we learn *rewards* and the planner maximises
  ``(theta^T F + l^T) eta``; the two are the same problem with
  ``theta = -w``. For non-negative costs use ``projection="nonpositive"``.

Subgradient (eq. 41, corrected)
-------------------------------
By Danskin's theorem, with ``eta_tilde_d`` (the book's eta-tilde_d) a maximiser of the loss-augmented
problem at ``theta`` (the occupancy of an optimal policy for the reward
``theta^T F_d + l_d^T``, :func:`loss_augmented_planning`),

.. math::

    g(\theta) = \lambda\theta + \frac{1}{D}\sum_d \beta_d F_d(\tilde\eta_d - \eta_d)
    \in \partial c(\theta).

The lecture's eq. 41, ``g = theta + lambda/D sum_d beta_d F_d (eta*_d - eta_d)`` (its ``eta*_d`` is our ``eta_tilde_d``),
is the subgradient of its eq. 39 with the 1/D and the beta_d it leaves out of
eq. 39 put back, i.e. it uses eq. 39's lambda placement, not eq. 40's; and its
``eta*_d`` must be the *loss-augmented* maximiser ``eta_tilde_d``, not the plain optimal
policy's occupancy ("running RL" must include the loss). With the plain
optimum the expert would be pushed only to tie, not to win by the margin.

QP (exact)
----------
By LP duality, for each ``d``,
``max_{eta in G_d} (F_d^T theta + l_d)^T eta = min_{V_d} p0_d^T V_d`` subject to
``V_d(s) >= theta . phi_d(s) + l_d(s, a) + gamma sum_s' P_d(s'|s,a) V_d(s')``
for all ``(s, a)`` (the dual of the Bellman-flow LP, as in Ratliff et al.).
Substituting gives a single convex QP in ``(theta, V_1, ..., V_D)`` with
``sum_d S_d A_d`` linear constraints and no constraint generation.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Union

import numpy as np
import scipy.sparse as sp

from ._cvx import SolverError, check_solver, cp, solve
from ._validation import check_int, check_number, check_rng
from .demos import parse_trajectories
from .history import History, empty_rows
from .losses import hamming_loss
from .mdp import MDP, repeat_features, validate_theta
from .occupancy import occupancy_measure
from .planning import PlanningResult, policy_iteration, value_iteration

__all__ = [
    "Demonstration",
    "LossAugmentedResult",
    "CuttingPlaneHistory",
    "MMPHistory",
    "MMPResult",
    "MMPStepHistory",
    "loss_augmented_planning",
    "loss_augmented_policy",
    "loss_augmented_reward",
    "mmp",
    "mmp_objective",
    "mmp_subgradient",
    "mmp_subgradient_step",
]


# ------------------------------------------------------------------- helpers
def _validate_loss(mdp: MDP, loss, name: str = "loss") -> np.ndarray:
    S, A = mdp.n_states, mdp.n_actions
    try:
        arr = np.asarray(loss, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape ({S}, {A})") from None
    if arr.shape == (S * A,):
        arr = arr.reshape(S, A)
    if arr.shape != (S, A):
        raise ValueError(f"{name} must have shape ({S}, {A}) (or ({S * A},)), got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        s, a = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} has a non-finite entry at state {s}, action {a}")
    return arr


def _validate_lam(lam) -> float:
    return check_number(lam, "lam", minimum=0.0)


def _empirical_occupancy(mdp: MDP, trajectories) -> np.ndarray:
    """``eta_hat(s, a) = (1/m) sum_i sum_t gamma^t 1[s_t = s, a_t = a]``, shape (S, A)."""
    S, A = mdp.n_states, mdp.n_actions
    flat = np.zeros(S * A)
    m = 0
    for st, ac in parse_trajectories(trajectories, S, A, actions=True, name="trajectories"):
        disc = mdp.gamma ** np.arange(st.shape[1])
        for row in st * A + ac:  # one trajectory at a time: the summation order of eq. 8
            flat += np.bincount(row, weights=disc, minlength=S * A)
        m += st.shape[0]
    return (flat / m).reshape(S, A)


def _support_hamming_loss(mdp: MDP, eta: np.ndarray) -> np.ndarray:
    """Hamming loss of the empirical policy ``eta / d`` on visited states, 1 elsewhere."""
    d = eta.sum(axis=1)
    # Exact occupancies carry round-off (~1e-17) on states never reached: not "visited".
    visited = d > 1e-10 * max(float(d.sum()), 1.0)
    pi = np.full(eta.shape, 1.0 / mdp.n_actions)
    pi[visited] = eta[visited] / d[visited, None]
    return hamming_loss(mdp, pi, states=visited, outside=1.0, merge_equivalent=True)


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One expert demonstration for MMP: an MDP, the expert's occupancy and a loss.

    Attributes
    ----------
    mdp : MDP
        The world of this demonstration; all demonstrations share ``n_features``.
    eta : ndarray (S, A)
        Expert occupancy measure ``eta_d`` (eq. 38), *unnormalised* (mass
        ``1/(1-gamma)``) like :func:`irl_lab.occupancy_measure`.
    loss : ndarray (S, A)
        Per-state-action loss ``l_d`` (eq. 36), e.g. :func:`irl_lab.hamming_loss`.
    weight : float
        Ratliff et al.'s ``beta_d`` (eq. 41), > 0; default 1.

    Use :meth:`from_policy` (exact ``eta``) or :meth:`from_trajectories`
    (empirical ``eta``) to build one.
    """

    mdp: MDP
    eta: np.ndarray
    loss: np.ndarray
    weight: float = 1.0

    def __post_init__(self):
        if not isinstance(self.mdp, MDP):
            raise ValueError(f"mdp must be an irl_lab.MDP, got {type(self.mdp).__name__}")
        S, A = self.mdp.n_states, self.mdp.n_actions
        eta = np.array(self.eta, dtype=float)
        if eta.shape == (S * A,):
            eta = eta.reshape(S, A)
        if eta.shape != (S, A):
            raise ValueError(f"eta must have shape ({S}, {A}), got shape {eta.shape}")
        if not np.all(np.isfinite(eta)):
            raise ValueError("eta has a non-finite entry")
        if (eta < 0).any():
            s, a = (int(i) for i in np.argwhere(eta < 0)[0])
            raise ValueError(f"eta has a negative entry {eta[s, a]:g} at state {s}, action {a}")
        loss = np.array(_validate_loss(self.mdp, self.loss), dtype=float)
        w = check_number(self.weight, "weight", minimum=0.0, strict=True)
        eta.setflags(write=False)
        loss.setflags(write=False)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "loss", loss)
        object.__setattr__(self, "weight", w)
        # mu_d = F_d eta_d (eq. 38), computed as Phi^T (sum_a eta) to avoid the (k, SA) F.
        mu = self.mdp.features.T @ eta.sum(axis=1)
        mu.setflags(write=False)
        object.__setattr__(self, "_mu", mu)
        # Bellman-flow residual: sum_a eta(s,a) - gamma sum_{s',a'} P(s|s',a') eta(s',a') - p0(s).
        flow = eta.sum(axis=1) - self.mdp.gamma * (self.mdp.P.T @ eta.ravel()) - self.mdp.initial
        object.__setattr__(self, "_flow_residual", float(np.max(np.abs(flow))))

    @property
    def mu(self) -> np.ndarray:
        """Expert feature expectations ``F_d eta_d`` (eq. 38), shape (k,)."""
        return self._mu  # type: ignore[attr-defined]

    @property
    def flow_residual(self) -> float:
        """``max_s |sum_a eta(s,a) - gamma (P^T eta)(s) - p0(s)|``: 0 iff ``eta`` is an occupancy measure."""
        return self._flow_residual  # type: ignore[attr-defined]

    @property
    def is_occupancy(self) -> bool:
        """Whether ``eta`` lies in the Bellman-flow polytope ``G_d`` (to round-off).

        True for :meth:`from_policy`; false for empirical ``eta`` from
        trajectories of finite horizon. Only then is the hinge term
        guaranteed ``>= 0`` (take ``eta = eta_d`` in the max).
        """
        return self.flow_residual <= 1e-8 * (1.0 + float(self.eta.sum()))

    @classmethod
    def from_policy(cls, mdp: MDP, policy, *, loss=None, weight: float = 1.0) -> "Demonstration":
        """Exact occupancy of an expert ``policy``.

        Default loss: ``hamming_loss(mdp, policy, merge_equivalent=True)``, the
        Hamming loss in which actions with identical transitions agree (so an
        absorbing goal, where every action is the same, costs no margin).
        """
        eta = occupancy_measure(mdp, policy)
        if loss is None:
            loss = hamming_loss(mdp, policy, merge_equivalent=True)
        return cls(mdp, eta, loss, weight)

    @classmethod
    def from_trajectories(cls, mdp: MDP, trajectories, *, loss=None, weight: float = 1.0) -> "Demonstration":
        """Empirical occupancy ``(1/m) sum_i sum_t gamma^t 1[s_t=s, a_t=a]`` of expert trajectories.

        Default loss: ``1 - pi_hat(a|s)`` on visited states, where
        ``pi_hat = eta_hat / d_hat`` is the empirical expert policy, and 1 on
        states the demonstrations never visit (for a deterministic expert this
        is ``l(s, a) = 1[(s, a) not demonstrated]``, a path loss),
        with actions of identical transitions merged as in :meth:`from_policy`.
        A truncated horizon ``H`` leaves ``eta_hat`` outside ``G_d`` by mass
        ``gamma^H/(1-gamma)``; sample long trajectories.
        """
        eta = _empirical_occupancy(mdp, trajectories)
        if loss is None:
            loss = _support_hamming_loss(mdp, eta)
        return cls(mdp, eta, loss, weight)


def _as_demonstrations(mdp, demonstrations, loss, name: str = "demonstrations") -> List[Demonstration]:
    """Normalise the accepted demonstration forms to a non-empty list of Demonstration."""
    if isinstance(demonstrations, Demonstration):
        demos = [demonstrations]
    elif isinstance(demonstrations, (list, tuple)) and demonstrations and all(
        isinstance(d, Demonstration) for d in demonstrations
    ):
        demos = list(demonstrations)
    elif isinstance(demonstrations, (list, tuple)) and len(demonstrations) == 0:
        raise ValueError(f"{name} is empty: need at least one demonstration")
    elif isinstance(demonstrations, (list, tuple)) and any(isinstance(d, Demonstration) for d in demonstrations):
        i = next(j for j, d in enumerate(demonstrations) if not isinstance(d, Demonstration))
        raise ValueError(f"{name}[{i}] is a {type(demonstrations[i]).__name__}, not a Demonstration")
    else:
        demos = None
    if demos is not None:
        if mdp is not None and any(d.mdp is not mdp for d in demos):
            raise ValueError("mdp must be None (or the demonstrations' own MDP) when demonstrations are Demonstration objects")
        if loss is not None:
            raise ValueError("loss must be None when demonstrations are Demonstration objects: each carries its own loss")
    else:
        # D = 1 convenience forms, all on ``mdp``.
        if not isinstance(mdp, MDP):
            raise ValueError(
                f"mdp must be an irl_lab.MDP when {name} is not a list of Demonstration objects, "
                f"got {type(mdp).__name__}"
            )
        if (hasattr(demonstrations, "states") and hasattr(demonstrations, "actions")) or isinstance(
            demonstrations, (list, tuple)
        ):
            demos = [Demonstration.from_trajectories(mdp, demonstrations, loss=loss)]
        else:
            arr = np.asarray(demonstrations)
            S, A = mdp.n_states, mdp.n_actions
            if arr.ndim == 1 and arr.shape == (S,) and (
                arr.dtype.kind in "iu" or (arr.dtype.kind == "f" and np.all(arr == np.round(arr)) and arr.size)
            ):
                demos = [Demonstration.from_policy(mdp, arr.astype(np.int64), loss=loss)]
            elif arr.shape in ((S, A), (S * A,)) and arr.dtype.kind in "fiu":
                eta = np.asarray(arr, dtype=float).reshape(S, A)
                if loss is None:
                    loss = _support_hamming_loss(mdp, eta)
                demos = [Demonstration(mdp, eta, loss)]
            else:
                raise ValueError(
                    f"{name} must be Demonstration(s), an expert occupancy eta ({S}, {A}), "
                    f"a deterministic expert policy ({S},) of ints, or trajectories; got shape {arr.shape}"
                )
    k = demos[0].mdp.n_features
    for i, d in enumerate(demos):
        if d.mdp.n_features != k:
            raise ValueError(
                f"{name}[{i}].mdp has {d.mdp.n_features} features but {name}[0].mdp has {k}: "
                "theta is shared, so all demonstrations need the same features"
            )
    return demos


# ------------------------------------------------------ loss-augmented planning
@dataclass
class LossAugmentedResult:
    """Optimal planning for the loss-augmented reward ``theta . phi(s) + l(s, a)``.

    Attributes
    ----------
    policy : int ndarray (S,)
        An optimal policy (ties to the lowest action index).
    values, q_values : ndarray (S,), (S, A)
        ``V*`` and ``Q*`` of the augmented reward.
    eta : ndarray (S, A)
        Occupancy ``eta_tilde`` of :attr:`policy` (unnormalised): the maximiser of
        ``(theta^T F + l^T) eta`` over the Bellman-flow polytope.
    mu : ndarray (k,)
        ``F eta_tilde``.
    value : float
        ``max_eta (theta^T F + l^T) eta = p0 . V*``.
    loss_value : float
        ``l^T eta_tilde``, the margin this policy demands.
    planning : PlanningResult
    """

    policy: np.ndarray
    values: np.ndarray
    q_values: np.ndarray
    eta: np.ndarray
    mu: np.ndarray
    value: float
    loss_value: float
    planning: PlanningResult = field(repr=False)


def loss_augmented_reward(mdp: MDP, loss, *, theta) -> np.ndarray:
    """The loss-augmented reward ``r~(s, a) = theta . phi(s) + l(s, a)`` (lecture eq. 39).

    The reward whose optimal occupancy ``eta_tilde`` is the maximiser of the
    hinge of eq. 39: ``max_{eta in G} (theta^T F + l^T) eta = max_eta r~ . eta``.
    :func:`loss_augmented_planning` plans with it.

    Parameters
    ----------
    mdp : MDP
    loss : ndarray (S, A) (or flat (S*A,))
        Per-state-action loss ``l`` (eq. 36).
    theta : ndarray (k,), keyword only
        Reward weights.

    Returns
    -------
    float ndarray (S, A)
    """
    if not isinstance(mdp, MDP):
        raise ValueError(f"mdp must be an irl_lab.MDP, got {type(mdp).__name__}")
    return _augmented(mdp, validate_theta(mdp, theta), _validate_loss(mdp, loss))


def _augmented(mdp: MDP, theta: np.ndarray, loss: np.ndarray) -> np.ndarray:
    # The loss enters as a state-action reward bonus on top of theta . phi(s).
    return (mdp.features @ theta)[:, None] + loss


def _plan_augmented(
    mdp: MDP, theta: np.ndarray, loss: np.ndarray, initial_policy, method: str, initial_values=None
) -> LossAugmentedResult:
    R = _augmented(mdp, theta, loss)
    if method == "policy_iteration":
        res = policy_iteration(mdp, reward=R, initial_policy=initial_policy, initial_values=initial_values)
        ev = res.evaluator
    elif method == "value_iteration":
        res = value_iteration(mdp, reward=R)
        ev = None
    else:
        raise ValueError(f"planner must be 'policy_iteration' or 'value_iteration', got {method!r}")
    eta = occupancy_measure(mdp, res.policy, evaluator=ev)
    d = eta.sum(axis=1)
    mu = mdp.features.T @ d
    # Value via eta rather than p0 . V: exact for this policy's occupancy, whichever planner.
    value = float(theta @ mu + np.sum(loss * eta))
    return LossAugmentedResult(
        policy=res.policy,
        values=res.values,
        q_values=res.q_values,
        eta=eta,
        mu=mu,
        value=value,
        loss_value=float(np.sum(loss * eta)),
        planning=res,
    )


def loss_augmented_planning(
    mdp: MDP,
    loss,
    *,
    theta,
    initial_policy=None,
    initial_values=None,
    planner: str = "policy_iteration",
) -> LossAugmentedResult:
    """Plan with the loss-augmented reward ``theta^T F + l^T`` (lecture eq. 39, 41).

    Solves ``max_{eta in G} (theta^T F + l^T) eta`` by planning with the
    state-action reward ``R(s, a) = theta . phi(s) + l(s, a)``: the "most
    violating" policy of the structured-margin constraints, whose occupancy
    ``eta_tilde`` enters MMP's objective and subgradient. With ``loss = 0`` this is
    plain planning (:func:`irl_lab.optimal_policy`).

    Parameters
    ----------
    mdp : MDP
    loss : ndarray (S, A) (or flat (S*A,))
        Per-state-action loss ``l`` (eq. 36).
    theta : ndarray (k,), keyword only
        Reward weights, ``r(s) = theta . phi(s)``.
    initial_policy : int ndarray (S,), optional
        Warm start for policy iteration (the previous MMP iterate's policy).
    initial_values : ndarray (S,), optional
        Warm start for policy iteration's modified-PI phase (previous values).
    planner : {"policy_iteration", "value_iteration"}

    Returns
    -------
    LossAugmentedResult
        ``policy``, ``values``, ``q_values``, occupancy ``eta``, ``mu = F eta``,
        the optimal ``value`` and ``loss_value = l . eta``.
    """
    if not isinstance(mdp, MDP):
        raise ValueError(f"mdp must be an irl_lab.MDP, got {type(mdp).__name__}")
    th = validate_theta(mdp, theta)
    l = _validate_loss(mdp, loss)
    return _plan_augmented(mdp, th, l, initial_policy, planner, initial_values)


def loss_augmented_policy(mdp: MDP, loss, *, theta, initial_policy=None, planner: str = "policy_iteration") -> np.ndarray:
    """An optimal policy (int (S,)) for the reward ``theta . phi(s) + l(s, a)``.

    The policy of :func:`loss_augmented_planning`; see there. With zero loss it
    equals :func:`irl_lab.optimal_policy` ``(mdp, theta=theta)``.
    """
    return loss_augmented_planning(mdp, loss, theta=theta, initial_policy=initial_policy, planner=planner).policy


# ------------------------------------------------------- objective, subgradient
def _check_theta_all(theta, demos: Sequence[Demonstration]) -> np.ndarray:
    return validate_theta(demos[0].mdp, theta)


def _evaluate(theta: np.ndarray, demos: Sequence[Demonstration], lam: float, which=None, warm=None, planner="policy_iteration"):
    """Loss-augmented plans at ``theta`` for the demos in ``which`` (default all): {index: LossAugmentedResult}."""
    idx = range(len(demos)) if which is None else which
    out = {}
    for i in idx:
        d = demos[i]
        # warm[i]: (policy, values) of the previous plan of demo i, which successive theta barely change.
        init_pol, init_val = (None, None) if warm is None or warm[i] is None else warm[i]
        out[i] = _plan_augmented(d.mdp, theta, d.loss, init_pol, planner, init_val)
    return out


def _objective_from(theta, demos, lam, plans) -> float:
    D = len(demos)
    hinge = sum(d.weight * (plans[i].value - float(theta @ d.mu)) for i, d in enumerate(demos))
    return 0.5 * lam * float(theta @ theta) + hinge / D


def _subgradient_from(theta, demos, lam, plans, which=None) -> np.ndarray:
    idx = list(range(len(demos))) if which is None else list(which)
    g = np.zeros_like(theta)
    for i in idx:
        d = demos[i]
        g += d.weight * (plans[i].mu - d.mu)
    return lam * theta + g / len(idx)


def mmp_objective(theta, demonstrations, *, lam: float) -> float:
    r"""The MMP objective ``c(theta)``, evaluated exactly by loss-augmented planning.

    ``c(theta) = lam/2 ||theta||^2 + 1/D sum_d beta_d [max_{eta in G_d} (theta^T F_d + l_d^T) eta - theta^T F_d eta_d]``
    (the lecture's eq. 39 with the max over ``eta`` it omits; module docstring).

    Parameters
    ----------
    theta : ndarray (k,)
    demonstrations : Demonstration or sequence of Demonstration
    lam : float >= 0
        Regularisation weight (eq. 40's placement).

    Returns
    -------
    float
    """
    demos = _as_demonstrations(None, demonstrations, None)
    lam = _validate_lam(lam)
    th = _check_theta_all(theta, demos)
    plans = _evaluate(th, demos, lam)
    return _objective_from(th, demos, lam, plans)


def mmp_subgradient(theta, demonstrations, *, lam: float) -> np.ndarray:
    r"""One subgradient of :func:`mmp_objective` at ``theta`` (eq. 41, corrected).

    ``g = lam theta + 1/D sum_d beta_d F_d (eta_tilde_d - eta_d)``, ``eta_tilde_d`` the
    occupancy of the loss-augmented optimal policy of demonstration ``d``
    (Danskin's theorem; see the module docstring for how this relates to the
    lecture's eq. 41).

    Returns
    -------
    ndarray (k,)
    """
    demos = _as_demonstrations(None, demonstrations, None)
    lam = _validate_lam(lam)
    th = _check_theta_all(theta, demos)
    plans = _evaluate(th, demos, lam)
    return _subgradient_from(th, demos, lam, plans)


_PROJECTIONS = {
    "nonpositive": lambda th: np.minimum(th, 0.0),
    "nonnegative": lambda th: np.maximum(th, 0.0),
}


def _resolve_projection(projection) -> Optional[Callable[[np.ndarray], np.ndarray]]:
    if projection is None:
        return None
    if isinstance(projection, str):
        if projection not in _PROJECTIONS:
            raise ValueError(f"projection must be None, a callable or one of {sorted(_PROJECTIONS)}, got {projection!r}")
        return _PROJECTIONS[projection]
    if callable(projection):
        return projection
    raise ValueError(f"projection must be None, a callable or one of {sorted(_PROJECTIONS)}, got {projection!r}")


def _apply_projection(proj, theta: np.ndarray) -> np.ndarray:
    if proj is None:
        return theta
    out = np.asarray(proj(theta.copy()), dtype=float)
    if out.shape != theta.shape or not np.all(np.isfinite(out)):
        raise ValueError(f"projection returned shape {out.shape} or non-finite values; expected finite shape {theta.shape}")
    return out


def mmp_subgradient_step(theta, demonstrations, *, lam: float, step_size: float, projection=None) -> np.ndarray:
    """One projected subgradient step ``theta <- Proj(theta - step_size * g(theta))`` (eq. 41).

    Parameters
    ----------
    theta : ndarray (k,)
    demonstrations : Demonstration or sequence of Demonstration
    lam : float >= 0
    step_size : float > 0
    projection : None, "nonpositive", "nonnegative" or callable (k,) -> (k,)

    Returns
    -------
    ndarray (k,)
        The new ``theta``.
    """
    alpha = check_number(step_size, "step_size", minimum=0.0, strict=True)
    proj = _resolve_projection(projection)
    g = mmp_subgradient(theta, demonstrations, lam=lam)
    return _apply_projection(proj, np.asarray(theta, dtype=float) - alpha * g)


# --------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class MMPHistory(History):
    """Per-evaluation record of an MMP run, one row per exact evaluation of ``c``.

    Attributes
    ----------
    iteration : int ndarray (n_eval,)
        Iterations ``t`` at which the exact objective was evaluated (0 is the
        initial ``theta``; the subgradient method evaluates every
        ``eval_every`` steps and at the end; the QP has one row).
    objective : ndarray (n_eval,)
        ``c(theta_t)``, exact (loss-augmented planning).
    theta : ndarray (n_eval, k)
        ``theta_t``.
    """

    iteration: np.ndarray = empty_rows(np.int64)
    objective: np.ndarray = empty_rows()
    theta: np.ndarray = empty_rows()


@dataclass(frozen=True, eq=False)
class CuttingPlaneHistory(MMPHistory):
    """History of ``mmp(method="cutting-plane")``: :class:`MMPHistory` (every iteration
    is evaluated) and the certified bounds in force after each iteration.

    Attributes
    ----------
    lower_bound : float ndarray (n_iter,)
        The best dual value so far (non-decreasing).
    upper_bound : float ndarray (n_iter,)
        The best certified ``c(theta_s)`` so far (non-increasing). Their last
        entries are :attr:`MMPResult.lower_bound` and :attr:`MMPResult.upper_bound`.
    """

    lower_bound: np.ndarray = empty_rows()
    upper_bound: np.ndarray = empty_rows()


@dataclass(frozen=True, eq=False)
class MMPStepHistory(History):
    """Per-step record of ``mmp(method="subgradient")``, one row per step ``t = 1..n_iter``
    (no rows for the other methods).

    Attributes
    ----------
    step_size : float ndarray (n_iter,)
        ``alpha_t``.
    subgradient_norm : float ndarray (n_iter,)
        ``||g_t||_2``.
    """

    step_size: np.ndarray = empty_rows()
    subgradient_norm: np.ndarray = empty_rows()


@dataclass
class MMPResult:
    """What :func:`mmp` returns.

    Attributes
    ----------
    theta : ndarray (k,)
        The learned reward weights: the QP's solution, or the best evaluated
        iterate of the subgradient method.
    objective : float
        ``c(theta)`` evaluated exactly by :func:`mmp_objective`'s planning.
    method : str
    history : MMPHistory
        One row per exact evaluation of ``c`` (a :class:`CuttingPlaneHistory`
        for the cutting plane); the field vocabulary is :mod:`irl_lab.history`.
    policies : list of int ndarray (S_d,)
        Per demonstration, an optimal policy for the learned reward
        ``theta . phi_d(s)`` (no loss): what the learner would do.
    augmented_policies : list of int ndarray (S_d,)
        Per demonstration, the loss-augmented optimal policy at ``theta``.
    hinge : ndarray (D,)
        The bracket ``max_eta (...) eta - theta^T F_d eta_d`` per demonstration (>= 0
        when ``eta_d`` lies in ``G_d``).
    n_iter : int
        Subgradient steps taken (0 for the QP).
    best_iter : int
        The iteration ``theta`` comes from.
    theta_last : ndarray (k,)
        The final iterate (equal to ``theta`` for the QP).
    qp_value : float or None
        The QP's optimal value reported by the solver (``method="qp"``).
    status : str
        ``"optimal"`` for the QP; ``"max_iter"`` for the subgradient method; for the
        cutting plane, ``"optimal"`` (gap reached), ``"max_iter"`` or ``"time_limit"``.
    radius : float or None
        Radius of the ball the subgradient iterates were projected onto (None: no ball).
    upper_bound, lower_bound : float or None
        ``method="cutting-plane"`` only: certified bounds ``lower <= c* <= upper`` on the
        optimal value ``c*`` of eq. 39 (weak duality; :mod:`irl_lab._cutting_plane`).
    gap : float or None
        ``method="cutting-plane"`` only: the certified relative gap ``(upper - lower) / upper``,
        a bound on the relative suboptimality of ``theta``.
    n_cuts : int or None
        ``method="cutting-plane"`` only: cuts in the working set (one per iteration).
    steps : MMPStepHistory
        ``method="subgradient"``: the step sizes and subgradient norms of every step
        (empty for the other methods).
    lower_bound_history, upper_bound_history : ndarray (n_iter,) or None
        Deprecated: ``history.lower_bound`` and ``history.upper_bound`` of the cutting plane.
    """

    theta: np.ndarray
    objective: float
    method: str
    history: MMPHistory
    policies: list
    augmented_policies: list
    hinge: np.ndarray
    n_iter: int
    best_iter: int
    theta_last: np.ndarray
    qp_value: Optional[float] = None
    status: str = ""
    radius: Optional[float] = None
    upper_bound: Optional[float] = None
    lower_bound: Optional[float] = None
    gap: Optional[float] = None
    n_cuts: Optional[int] = None
    steps: MMPStepHistory = field(default_factory=MMPStepHistory)

    @property
    def lower_bound_history(self) -> Optional[np.ndarray]:
        """Deprecated: ``history.lower_bound`` (cutting plane; None for the other methods)."""
        return self._deprecated_bound("lower_bound")

    @property
    def upper_bound_history(self) -> Optional[np.ndarray]:
        """Deprecated: ``history.upper_bound`` (cutting plane; None for the other methods)."""
        return self._deprecated_bound("upper_bound")

    def _deprecated_bound(self, key: str) -> Optional[np.ndarray]:
        import warnings

        warnings.warn(f"MMPResult.{key}_history is deprecated: read history.{key}", DeprecationWarning, stacklevel=3)
        return getattr(self.history, key, None)


# ------------------------------------------------------------------------- mmp
def _step_schedule(step_size, lam: float) -> Callable[[int], float]:
    if step_size is None:
        if lam <= 0:
            raise ValueError("step_size is required when lam == 0 (the default 1/(lam t) needs lam > 0)")
        return lambda t: 1.0 / (lam * t)
    if callable(step_size):
        return step_size
    a0 = check_number(step_size, "step_size (None, a positive number or a callable t -> alpha_t)",
                      minimum=0.0, strict=True)
    return lambda t: a0 / np.sqrt(t)


def _finish(theta, demos, lam, plans, method, history, n_iter, best_iter, theta_last, qp_value, status) -> MMPResult:
    policies = [policy_iteration(d.mdp, theta=theta).policy for d in demos]
    hinge = np.array([plans[i].value - float(theta @ d.mu) for i, d in enumerate(demos)])
    return MMPResult(
        theta=theta,
        objective=_objective_from(theta, demos, lam, plans),
        method=method,
        history=history,
        policies=policies,
        augmented_policies=[plans[i].policy for i in range(len(demos))],
        hinge=hinge,
        n_iter=n_iter,
        best_iter=best_iter,
        theta_last=theta_last,
        qp_value=qp_value,
        status=status,
    )


def _ball(radius: float) -> Callable[[np.ndarray], np.ndarray]:
    def project(th: np.ndarray) -> np.ndarray:
        n = float(np.linalg.norm(th))
        return th * (radius / n) if n > radius else th

    return project


def _mmp_subgradient(demos, lam, *, n_iter, step_size, projection, radius, initial_theta, rng, batch_size, eval_every,
                     planner):
    k = demos[0].mdp.n_features
    D = len(demos)
    sched = _step_schedule(step_size, lam)
    proj = _resolve_projection(projection)
    if isinstance(radius, str):
        if radius != "auto":
            raise ValueError(f"radius must be None, a positive number or 'auto', got {radius!r}")
        zero = np.zeros(k)
        zero_feasible = proj is None or np.array_equal(_apply_projection(proj, zero), zero)
        if lam > 0 and zero_feasible and all(d.is_occupancy for d in demos):
            # Pegasos bound: hinge >= 0 on G_d, so lam/2 ||theta_hat||^2 <= c(theta_hat) <= c(0).
            c0 = _objective_from(zero, demos, lam, _evaluate(zero, demos, lam, planner=planner))
            radius = float(np.sqrt(2.0 * c0 / lam)) if c0 > 0 else None
        else:
            radius = None
    elif radius is not None:
        radius = check_number(radius, "radius (None, a positive number or 'auto')", minimum=0.0, strict=True)
    if radius is not None:
        # Projecting onto a cone (orthant) and then onto a ball about 0 is the exact projection onto their intersection.
        inner = proj
        ball = _ball(radius)
        proj = ball if inner is None else (lambda th: ball(_apply_projection(inner, th)))
    n_iter = check_int(n_iter, "n_iter", 1)
    eval_every = check_int(eval_every, "eval_every", 1)
    if batch_size is not None:
        batch_size = check_int(batch_size, "batch_size", 1, D)
        if batch_size < D and not isinstance(rng, np.random.Generator):
            raise ValueError("rng (a numpy.random.Generator) is required when batch_size < number of demonstrations")
    theta = np.zeros(k) if initial_theta is None else validate_theta(demos[0].mdp, initial_theta, name="initial_theta")
    theta = _apply_projection(proj, theta)

    warm = [None] * D
    it_hist, obj_hist, th_hist, steps, gnorms = [], [], [], [], []
    best = (np.inf, None, -1, None)  # objective, theta, iteration, plans
    for t in range(n_iter + 1):
        evaluate = t % eval_every == 0 or t == n_iter
        if evaluate:
            plans = _evaluate(theta, demos, lam, warm=warm, planner=planner)
            obj = _objective_from(theta, demos, lam, plans)
            it_hist.append(t)
            obj_hist.append(obj)
            th_hist.append(theta.copy())
            if obj < best[0]:
                best = (obj, theta.copy(), t, plans)
        if t == n_iter:
            break
        if batch_size is None or batch_size == D:
            batch = list(range(D))
        else:
            batch = sorted(rng.choice(D, size=batch_size, replace=False).tolist())
        if not evaluate:
            plans = _evaluate(theta, demos, lam, which=batch, warm=warm, planner=planner)
        for i in plans:
            warm[i] = (plans[i].policy, plans[i].values)
        g = _subgradient_from(theta, demos, lam, plans, which=batch)
        alpha = float(sched(t + 1))
        if not np.isfinite(alpha) or alpha <= 0:
            raise ValueError(f"step_size schedule gave alpha_{t + 1} = {alpha!r}; it must be positive and finite")
        steps.append(alpha)
        gnorms.append(float(np.linalg.norm(g)))
        theta = _apply_projection(proj, theta - alpha * g)

    history = MMPHistory(iteration=np.array(it_hist, dtype=np.int64), objective=obj_hist, theta=th_hist)
    _, best_theta, best_t, best_plans = best
    res = _finish(best_theta, demos, lam, best_plans, "subgradient", history, n_iter, best_t, theta.copy(), None, "max_iter")
    res.steps = MMPStepHistory(step_size=steps, subgradient_norm=gnorms)
    res.radius = radius
    return res


def _mmp_qp(demos, lam, *, projection, solver, planner, solver_options):
    if projection is not None and not (isinstance(projection, str) and projection in _PROJECTIONS):
        raise ValueError(
            f"method='qp' supports projection None, 'nonpositive' or 'nonnegative' (as constraints), got {projection!r}"
        )
    k = demos[0].mdp.n_features
    D = len(demos)
    theta = cp.Variable(k, name="theta")
    cons = []
    hinge_terms = []
    for i, d in enumerate(demos):
        m = d.mdp
        S, A = m.n_states, m.n_actions
        V = cp.Variable(S, name=f"V_{i}")
        # (E - gamma P) V >= Phi_rep theta + l, with E the (SA, S) state-repeat matrix.
        E = sp.csr_matrix((np.ones(S * A), (np.arange(S * A), np.repeat(np.arange(S), A))), shape=(S * A, S))
        M = (E - m.gamma * m.P).tocsr()
        Phi_rep = repeat_features(m)  # F^T (S*A, k), sparse when the features are
        cons.append(M @ V >= Phi_rep @ theta + d.loss.ravel())
        hinge_terms.append(d.weight * (m.initial @ V - d.mu @ theta))
    if projection == "nonpositive":
        cons.append(theta <= 0)
    elif projection == "nonnegative":
        cons.append(theta >= 0)
    obj = 0.5 * lam * cp.sum_squares(theta) + cp.sum(cp.hstack(hinge_terms)) / D
    prob = cp.Problem(cp.Minimize(obj), cons)

    def why(status: str) -> str:
        return {
            cp.UNBOUNDED: "the objective is unbounded below (with lam = 0 this happens when some eta_d "
            "is not an occupancy measure of its MDP, e.g. empirical from short trajectories)",
            cp.INFEASIBLE: "the constraints are infeasible (the projection excludes every theta?)",
            cp.OPTIMAL_INACCURATE: "it stopped at reduced accuracy, typically from poor conditioning "
            "(gamma near 1 on large maps: Clarabel does so on three 128x128 maps at gamma = 0.99); "
            "try solver_options, another solver, or method='subgradient'",
        }.get(status, "the solver did not reach an optimal solution")

    solve(prob, check_solver(solver), "mmp(method='qp')", options=solver_options, why=why)
    th = np.asarray(theta.value, dtype=float)
    if th.shape != (k,) or not np.all(np.isfinite(th)):
        raise SolverError(f"mmp(method='qp'): solver {solver} reported optimal but returned no finite theta")
    plans = _evaluate(th, demos, lam, planner=planner)
    obj_val = _objective_from(th, demos, lam, plans)
    history = MMPHistory(iteration=np.array([0], dtype=np.int64), objective=[obj_val], theta=th[None, :])
    return _finish(th, demos, lam, plans, "qp", history, 0, 0, th.copy(), float(prob.value), "optimal")


# The options of each method beyond lam, mdp, loss, projection and planner (shared).
_MMP_KEYWORDS = {
    "subgradient": {"n_iter", "step_size", "rng", "radius", "initial_theta", "batch_size", "eval_every"},
    "qp": {"solver", "solver_options"},
    "cutting-plane": {"n_iter", "solver", "initial_theta", "gap", "time_limit"},
}


def mmp(
    demonstrations,
    *,
    lam: float,
    mdp: Optional[MDP] = None,
    loss=None,
    method: str = "subgradient",
    n_iter: Optional[int] = None,
    step_size: Union[None, float, Callable[[int], float]] = None,
    projection=None,
    rng: Optional[np.random.Generator] = None,
    solver: Optional[str] = None,
    radius: Union[None, float, str] = "auto",
    initial_theta=None,
    batch_size: Optional[int] = None,
    eval_every: Optional[int] = None,
    planner: str = "policy_iteration",
    solver_options: Optional[dict] = None,
    gap: Optional[float] = None,
    time_limit: Optional[float] = None,
) -> MMPResult:
    r"""Maximum Margin Planning (Ratliff, Bagnell & Zinkevich 2006; lecture eq. 34-41).

    Minimises the convex objective

    ``c(theta) = lam/2 ||theta||^2 + 1/D sum_d beta_d [max_{eta in G_d} (theta^T F_d + l_d^T) eta - theta^T F_d eta_d]``

    over reward weights ``theta``. This is the lecture's eq. 39 in its correct
    form: eq. 39 as printed omits the ``max over eta`` (and the ``1/D`` and
    ``beta_d`` that eq. 41 uses), which leaves the problem unbounded. ``lam``
    weights the regulariser as in eq. 40; the lecture's eq. 39 weight
    ``lambda_39`` on the hinge sum gives the same minimiser with
    ``lam = 1/(lambda_39 D)``. Rewards are maximised (``theta = -w`` for
    Ratliff et al.'s costs ``w``). See the module docstring for the derivation.

    Parameters
    ----------
    demonstrations : Demonstration, list of Demonstration, or (with ``mdp``) one of
        an expert occupancy ``eta`` (S, A) float array; a deterministic expert
        policy, int array (S,) (exact occupancy); or expert trajectories
        (a :class:`irl_lab.Trajectories` or a list of (states, actions) pairs;
        empirical occupancy). A stochastic expert policy must be wrapped with
        :meth:`Demonstration.from_policy` (an (S, A) array means ``eta``).
    mdp : MDP or None, keyword only
        The world for the D = 1 convenience forms of ``demonstrations``; must be
        None (or their own MDP) when ``demonstrations`` are Demonstration objects.
    loss : ndarray (S, A) or None
        The loss for the convenience forms; None gives the Hamming loss of the
        expert with equivalent actions merged (``hamming_loss(...,
        merge_equivalent=True)``; for ``eta`` or trajectories on the visited
        states, 1 elsewhere). Must be None with Demonstration objects.
    lam : float >= 0, keyword only (required)
        Regularisation weight (eq. 40's placement). ``lam = 0`` needs an
        explicit ``step_size`` for the subgradient method.
    method : {"subgradient", "qp", "cutting-plane"}
        ``"subgradient"``: projected subgradient descent with eq. 41's
        (corrected) subgradient, ``theta_{t+1} = Proj(theta_t - alpha_t g_t)``,
        ``t = 1..n_iter``, starting from ``initial_theta``. Returns the *best*
        iterate by exact objective (subgradient steps are not monotone).
        ``"qp"``: the exact convex QP of the Bellman-flow dual (module
        docstring), solved by cvxpy with ``solver``.
        ``"cutting-plane"``: the 1-slack structural-SVM cutting-plane method
        (Joachims, Finley & Yu 2009; :mod:`irl_lab._cutting_plane`): one
        loss-augmented plan per map per iteration, a small QP over the cuts
        (``solver``), stopped at a certified relative duality gap ``gap``. Needs
        ``lam > 0``; the result carries ``upper_bound``, ``lower_bound`` (which
        bracket the optimum ``c*``) and ``gap``; ``status`` is ``"optimal"``
        when ``gap`` was reached. Scales to maps where the QP does not.
    n_iter : int, optional
        ``"subgradient"``: steps; ``"cutting-plane"``: at most this many cuts
        (default 200 for both). Not for ``"qp"``.

    The keywords below each belong to some of the methods (each says which); a
    keyword given with a value for a method that does not use it is a
    ValueError naming it, never silently ignored.
    step_size : None, float or callable
        ``"subgradient"`` only. ``None``: ``alpha_t = 1/(lam t)``, the schedule for a ``lam``-strongly
        convex objective (Shalev-Shwartz et al.'s Pegasos; ``O(log T / T)``
        suboptimality). A float ``alpha_0``: ``alpha_t = alpha_0/sqrt(t)``
        (classic diminishing steps). A callable: ``alpha_t = step_size(t)``
        for ``t = 1, 2, ...`` (e.g. ``lambda t: 0.01`` for constant steps).
    projection : None, "nonpositive", "nonnegative" or callable
        Applied after every step (``"nonpositive"``: rewards ``<= 0``, i.e.
        non-negative costs). For ``"qp"`` the strings become constraints;
        callables are subgradient-only.
    rng : numpy.random.Generator, optional
        ``"subgradient"`` only, and used only with ``batch_size < D``: the online/stochastic subgradient
        method (lecture eq. 40) samples ``batch_size`` demonstrations per step.
    solver : str, optional
        cvxpy solver for ``"qp"`` and the cutting plane's QPs (default
        Clarabel); status must be optimal.
    radius : None, float or "auto"
        Subgradient method only: also project the iterates onto the ball
        ``||theta|| <= radius``. ``"auto"`` (default) uses the Pegasos bound
        (Shalev-Shwartz et al. 2007) ``radius = sqrt(2 c(0) / lam)``, which
        contains the minimiser whenever ``lam > 0``, every ``eta_d`` is an
        occupancy measure (:attr:`Demonstration.is_occupancy`, so each hinge
        is ``>= 0``) and ``theta = 0`` is feasible for ``projection``;
        otherwise no ball. It tames the huge first steps of ``1/(lam t)``.
    initial_theta : ndarray (k,), optional
        Warm start of the subgradient or cutting-plane method (default 0).
    batch_size : int, optional
        ``"subgradient"`` only: demonstrations per step (default all).
    eval_every : int, optional
        ``"subgradient"`` only (default 1): evaluate the exact objective (all demonstrations) every this many steps
        and at the end; the best iterate is chosen among evaluated ones.
    planner : {"policy_iteration", "value_iteration"}
        Loss-augmented planner; policy iteration is warm-started from the
        previous iterate's policy.
    solver_options : dict, optional
        ``"qp"`` only: extra keyword arguments for ``problem.solve``.
    gap : float, optional
        ``"cutting-plane"`` only: stop when the certified relative duality gap
        ``(upper - lower) / upper`` is at most this (default 1e-4).
    time_limit : float, optional
        ``"cutting-plane"`` only: stop after this many wall-clock seconds
        (status ``"time_limit"``; the gap reached is still certified).

    Returns
    -------
    MMPResult
        ``theta``, exact ``objective``, ``history`` (objective and theta per
        evaluated iteration; the cutting plane's bounds), ``steps`` (step sizes
        and subgradient norms of the subgradient method), ``policies``
        optimal for ``theta`` per demonstration, ``augmented_policies``,
        ``hinge`` per demonstration, ``qp_value`` for the QP.

    Raises
    ------
    ValueError
        On ``lam < 0``, empty ``demonstrations``, a loss or ``eta`` of the wrong
        shape, mismatched feature counts, an unknown ``method``, or a keyword
        of another method.
    irl_lab.SolverError
        If the QP solver fails or ends with a status other than optimal (the
        message gives the status and the likely reason).
    """
    if method not in ("subgradient", "qp", "cutting-plane"):
        raise ValueError(f"method must be 'subgradient', 'qp' or 'cutting-plane', got {method!r}")
    given = {"n_iter": n_iter is not None, "step_size": step_size is not None, "rng": rng is not None,
             "solver": solver is not None, "radius": not (isinstance(radius, str) and radius == "auto"),
             "initial_theta": initial_theta is not None, "batch_size": batch_size is not None,
             "eval_every": eval_every is not None, "solver_options": solver_options is not None,
             "gap": gap is not None, "time_limit": time_limit is not None}
    foreign = sorted(name for name, passed in given.items() if passed and name not in _MMP_KEYWORDS[method])
    if foreign:
        raise ValueError(f"mmp(method={method!r}) does not use {', '.join(foreign)}; "
                         f"its own options are {', '.join(sorted(_MMP_KEYWORDS[method]))}")
    n_iter = 200 if n_iter is None else n_iter
    solver = "CLARABEL" if solver is None else solver
    lam = _validate_lam(lam)
    demos = _as_demonstrations(mdp, demonstrations, loss)
    if method == "cutting-plane":
        from ._cutting_plane import mmp_cutting_plane

        if projection is not None:
            raise ValueError(f"method='cutting-plane' supports projection=None only, got {projection!r}")
        return mmp_cutting_plane(
            demos, lam, gap=1e-4 if gap is None else gap, n_iter=n_iter, solver=solver, time_limit=time_limit,
            theta0=None if initial_theta is None else validate_theta(demos[0].mdp, initial_theta, name="initial_theta"),
            evaluate=lambda th, warm: _evaluate(th, demos, lam, warm=warm, planner=planner),
            objective_from=lambda th, plans: _objective_from(th, demos, lam, plans),
            finish=lambda th, plans, hist, n, bi, last, st: _finish(th, demos, lam, plans, "cutting-plane",
                                                                    CuttingPlaneHistory(**hist), n, bi, last, None, st),
        )
    if method == "qp":
        return _mmp_qp(demos, lam, projection=projection, solver=solver, planner=planner, solver_options=solver_options)
    return _mmp_subgradient(
        demos,
        lam,
        n_iter=n_iter,
        step_size=step_size,
        projection=projection,
        radius=radius,
        initial_theta=initial_theta,
        rng=rng,
        batch_size=batch_size,
        eval_every=1 if eval_every is None else eval_every,
        planner=planner,
    )
