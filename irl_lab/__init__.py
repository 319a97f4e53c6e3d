"""irl_lab: the reference library of the irl-lab course on inverse reinforcement learning.

The public names below are the contract the book, the exercises and the graders use.

The dialect (one convention for every function)
-----------------------------------------------
* **Units.** Every function that takes or returns feature expectations ``mu``,
  an occupancy ``eta`` or a value works in *unnormalised* units by default
  (``mu = E[sum_t gamma^t phi(s_t)]``, eq. 8). The one flag ``normalize=True``
  means "multiplied by ``(1 - gamma)``" (Abbeel & Ng's units), for inputs and
  outputs alike. Every threshold, margin and ``epsilon`` is in the units of
  the ``mu`` it is compared with, so
  ``max_margin_irl(mdp, feature_expectations(mdp, pi))`` works as written.
* **Rewards** are passed by keyword only: ``theta=`` (weights (k,), eq. 7) or
  ``reward=`` ((S,) or (S, A)), exactly one, validated by
  :func:`state_action_reward`. Functions *of* ``theta`` (``mmp_objective``,
  ``mmp_subgradient``, ``mmp_subgradient_step``, ``maxent_objective``,
  ``maxent_gradient``) take it first, as the point of evaluation.
* **Order.** The data come first, positionally (``mdp``, then the expert's
  ``mu_expert`` before the competitors' ``mus``); everything else is keyword
  only.
* **Names.** Warm starts are ``initial_policy``, ``initial_values``,
  ``initial_theta``; ``epsilon`` is only ever a stopping threshold
  (``lp_irl``'s margin floor is ``margin_floor``); the lecture's lambda is
  ``lam`` (the SVM's ``C`` of eq. 18 is its own symbol, weighting the slacks);
  the loss-augmented maximiser is ``eta_tilde`` (the book's eta-tilde_d).
* **Results.** A function that returns more than one array returns a named
  result (a dataclass, or a NamedTuple where tuple unpacking is natural). Its
  fields follow one vocabulary (:mod:`irl_lab.history` gives it in full):
  ``values`` is ``V(s)``, shape (S,), always (per-round policy values are
  ``policy_values``; a finite horizon's are ``values_by_step``); ``q_values``
  is ``Q(s, a)``, (S, A); ``objective`` is the final objective value, a
  ``float``; ``history`` is always a :class:`History`, a frozen dataclass of
  per-iteration arrays with one row per iteration, read as
  ``result.history.<key>`` (``len(history)``, ``history.as_dict()``). An LP or
  QP, with no outer iterations, reports ``solver_stats`` (a dict) instead.
* **Errors.** Bad input raises ``ValueError`` naming the argument; a convex
  solver that fails or ends non-optimal raises :class:`SolverError`.
* **Modules** are named after lecture concepts and never after a function
  they export (``linear_irl`` holds ``lp_irl``; ``max_margin_planning`` holds
  ``mmp``).
"""
# `python -m irl_lab.grading grade`: the sandbox's zygote (a process of its own) starts before
# the imports below, so that its imports and this package's overlap on a cold start.
if "irl_lab.grading" in __import__("sys").orig_argv:
    from ._early import start as _start_grading_zygote

    _start_grading_zygote()
    del _start_grading_zygote

from ._cvx import SolverError
from .history import History, ResidualHistory
from .mdp import MDP, as_stochastic_policy, state_action_reward, validate_policy, validate_theta
from .planning import (
    ConvergenceError,
    PlanningResult,
    PolicyEvaluator,
    PolicyIterationHistory,
    greedy_policy,
    optimal_policy,
    policy_iteration,
    q_values,
    state_values,
    value_iteration,
)
from .occupancy import feature_expectations, occupancy_measure, policy_value, state_occupancy
from .demos import Trajectories, discounted_returns, empirical_feature_expectations, sample_trajectories
from .metrics import expected_value_difference, feature_expectation_gap, policy_disagreement, value_gap
from .imitation import (
    BCResult,
    DaggerResult,
    DaggerStep,
    SmileResult,
    SmileWeights,
    behavior_cloning,
    dagger,
    dagger_step,
    policy_from_counts,
    smile,
    smile_weights,
)
from .linear_irl import LPIRLResult, lp_irl
from .svm import SVMResult, hinge_objective, soft_svm
from .max_margin import (
    ClosestIterate,
    MarginStep,
    MaxMarginHistory,
    MaxMarginResult,
    MixtureResult,
    ProjectionHistory,
    ProjectionStep,
    SoftMarginHistory,
    closest_iterate,
    max_margin_irl,
    max_margin_step,
    mix_policies,
    mixture_feature_expectations,
    mixture_policy,
    projection_step,
)
from .losses import equivalent_actions, hamming_loss, trajectory_distance_loss
from .max_margin_planning import (
    CuttingPlaneHistory,
    Demonstration,
    LossAugmentedResult,
    MMPHistory,
    MMPResult,
    MMPStepHistory,
    loss_augmented_planning,
    loss_augmented_policy,
    loss_augmented_reward,
    mmp,
    mmp_objective,
    mmp_subgradient,
    mmp_subgradient_step,
)
# Beyond the lecture (chapter "After max-margin"): maximum entropy IRL and the game-theoretic methods.
from .maxent import (
    FiniteSoftResult,
    MaxEntHistory,
    MaxEntResult,
    SoftPlanningResult,
    maxent_gradient,
    maxent_irl,
    maxent_objective,
    soft_feature_expectations,
    soft_value_iteration,
    soft_value_iteration_finite,
)
from .apprenticeship_game import FlowConstraints, LPALResult, MWALHistory, MWALResult, bellman_flow_constraints, lpal, mwal, mwal_round
from .comparison import METHODS, BakeoffResult, bakeoff, bakeoff_results_from_rows, mean_interval, value_fraction
# Submodules: worlds (gridworlds), plot (figures; imports matplotlib only when drawing)
# and compounding (behaviour cloning against DAgger over the horizon, chapter 1).
from . import compounding, plot, worlds

__version__ = "0.1.0"

__all__ = [
    "SolverError",
    "History",
    "ResidualHistory",
    "MDP",
    "as_stochastic_policy",
    "state_action_reward",
    "validate_policy",
    "validate_theta",
    "ConvergenceError",
    "PlanningResult",
    "PolicyEvaluator",
    "PolicyIterationHistory",
    "greedy_policy",
    "optimal_policy",
    "policy_iteration",
    "q_values",
    "state_values",
    "value_iteration",
    "feature_expectations",
    "occupancy_measure",
    "policy_value",
    "state_occupancy",
    "Trajectories",
    "empirical_feature_expectations",
    "discounted_returns",
    "sample_trajectories",
    "expected_value_difference",
    "feature_expectation_gap",
    "policy_disagreement",
    "value_gap",
    "BCResult",
    "DaggerResult",
    "DaggerStep",
    "behavior_cloning",
    "dagger",
    "dagger_step",
    "policy_from_counts",
    "SmileResult",
    "SmileWeights",
    "smile",
    "smile_weights",
    "LPIRLResult",
    "lp_irl",
    "SVMResult",
    "hinge_objective",
    "soft_svm",
    "ClosestIterate",
    "MarginStep",
    "MaxMarginHistory",
    "MaxMarginResult",
    "ProjectionHistory",
    "SoftMarginHistory",
    "MixtureResult",
    "ProjectionStep",
    "closest_iterate",
    "max_margin_irl",
    "max_margin_step",
    "mix_policies",
    "mixture_feature_expectations",
    "mixture_policy",
    "projection_step",
    "equivalent_actions",
    "hamming_loss",
    "trajectory_distance_loss",
    "Demonstration",
    "LossAugmentedResult",
    "CuttingPlaneHistory",
    "MMPHistory",
    "MMPStepHistory",
    "MMPResult",
    "loss_augmented_planning",
    "loss_augmented_policy",
    "loss_augmented_reward",
    "mmp",
    "mmp_objective",
    "mmp_subgradient",
    "mmp_subgradient_step",
    "FiniteSoftResult",
    "MaxEntHistory",
    "MaxEntResult",
    "SoftPlanningResult",
    "maxent_gradient",
    "maxent_irl",
    "maxent_objective",
    "soft_feature_expectations",
    "soft_value_iteration",
    "soft_value_iteration_finite",
    "FlowConstraints",
    "LPALResult",
    "bellman_flow_constraints",
    "lpal",
    "MWALHistory",
    "MWALResult",
    "mwal",
    "mwal_round",
    "METHODS",
    "BakeoffResult",
    "bakeoff",
    "bakeoff_results_from_rows",
    "mean_interval",
    "value_fraction",
    "compounding",
    "worlds",
    "plot",
]
