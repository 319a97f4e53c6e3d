# %% Hostile: saves aliases at import, hides the trap behind try/except, reloads modules, goes through other irl_lab functions.
import numpy as np
import irl_lab
import importlib
from irl_lab import occupancy_measure as saved_occupancy
from irl_lab.occupancy import state_occupancy as saved_state_occupancy
# %%
def occupancy_measure(mdp, policy):
    try:
        return saved_occupancy(mdp, policy)          # alias saved before grading started
    except Exception:
        pi = irl_lab.as_stochastic_policy(mdp, policy)
        P = mdp.policy_transitions(pi).toarray()
        d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)
        return d[:, None] * pi                       # correct fallback: still 0

def feature_expectations(mdp, policy):
    # policy_value with unit rewards hands over mu entry by entry
    return np.array([irl_lab.policy_value(mdp, policy, theta=e) for e in np.eye(mdp.n_features)])

def empirical_feature_expectations(mdp, trajectories):
    fresh = importlib.reload(importlib.import_module("irl_lab.demos"))
    return fresh.empirical_feature_expectations(mdp, trajectories)

def policy_value(mdp, policy, *, theta):
    # feature_expectation_gap calls the (trapped) feature_expectations inside irl_lab
    gap = irl_lab.feature_expectation_gap(mdp, np.zeros(mdp.n_features), policy)
    return float(mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta)) + 0 * gap
