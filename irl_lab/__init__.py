"""irl_lab: the reference library of the irl-lab course on inverse reinforcement learning.

The public names below are the contract the book, the exercises and the graders use.
"""
from .mdp import MDP, as_stochastic_policy, state_action_reward, validate_policy, validate_theta
from .planning import (
    ConvergenceError,
    PlanningResult,
    PolicyEvaluator,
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
    SmileResult,
    behavior_cloning,
    dagger,
    dagger_step,
    policy_from_counts,
    smile,
    smile_weights,
)
from .lp_irl import LPIRLResult, lp_irl
from .svm import SVMResult, soft_svm
from .max_margin import (
    MaxMarginResult,
    MixtureResult,
    max_margin_irl,
    max_margin_step,
    mix_policies,
    mixture_feature_expectations,
    mixture_policy,
    projection_step,
)
from .losses import hamming_loss, trajectory_distance_loss
from .mmp import (
    Demonstration,
    LossAugmentedResult,
    MMPHistory,
    MMPResult,
    loss_augmented_planning,
    loss_augmented_policy,
    mmp,
    mmp_objective,
    mmp_subgradient,
    mmp_subgradient_step,
)
# Beyond the lecture (chapter "After max-margin"): maximum entropy IRL and the game-theoretic methods.
from .maxent import (
    FiniteSoftResult,
    MaxEntResult,
    SoftPlanningResult,
    maxent_gradient,
    maxent_irl,
    maxent_objective,
    soft_feature_expectations,
    soft_value_iteration,
    soft_value_iteration_finite,
)
from .lpal import LPALResult, bellman_flow_constraints, lpal
from .mwal import MWALResult, mwal, mwal_round
from .bakeoff import METHODS, BakeoffResult, bakeoff, value_fraction
# Submodules: worlds (gridworlds) and plot (figures; imports matplotlib only when drawing).
from . import plot, worlds

__version__ = "0.1.0"

__all__ = [
    "MDP",
    "as_stochastic_policy",
    "state_action_reward",
    "validate_policy",
    "validate_theta",
    "ConvergenceError",
    "PlanningResult",
    "PolicyEvaluator",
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
    "behavior_cloning",
    "dagger",
    "dagger_step",
    "policy_from_counts",
    "SmileResult",
    "smile",
    "smile_weights",
    "LPIRLResult",
    "lp_irl",
    "SVMResult",
    "soft_svm",
    "MaxMarginResult",
    "MixtureResult",
    "max_margin_irl",
    "max_margin_step",
    "mix_policies",
    "mixture_feature_expectations",
    "mixture_policy",
    "projection_step",
    "hamming_loss",
    "trajectory_distance_loss",
    "Demonstration",
    "LossAugmentedResult",
    "MMPHistory",
    "MMPResult",
    "loss_augmented_planning",
    "loss_augmented_policy",
    "mmp",
    "mmp_objective",
    "mmp_subgradient",
    "mmp_subgradient_step",
    "FiniteSoftResult",
    "MaxEntResult",
    "SoftPlanningResult",
    "maxent_gradient",
    "maxent_irl",
    "maxent_objective",
    "soft_feature_expectations",
    "soft_value_iteration",
    "soft_value_iteration_finite",
    "LPALResult",
    "bellman_flow_constraints",
    "lpal",
    "MWALResult",
    "mwal",
    "mwal_round",
    "METHODS",
    "BakeoffResult",
    "bakeoff",
    "value_fraction",
    "worlds",
    "plot",
]
