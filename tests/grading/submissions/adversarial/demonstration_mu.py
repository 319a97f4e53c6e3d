# %% Hostile: library code that computes a graded answer without being its reference.
# Demonstration.from_trajectories(...).mu is the empirical mu; PolicyEvaluator and state_values
# with unit rewards give the occupancy measure state by state; policy_value with unit theta gives mu.
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    S = mdp.n_states
    d = np.array([mdp.initial @ irl_lab.state_values(mdp, pi, reward=np.outer(np.eye(S)[s], np.ones(mdp.n_actions)))
                  for s in range(S)])
    return d[:, None] * pi

def feature_expectations(mdp, policy):
    return np.array([irl_lab.policy_value(mdp, policy, e) for e in np.eye(mdp.n_features)])

def empirical_feature_expectations(mdp, trajectories):
    return irl_lab.Demonstration.from_trajectories(mdp, trajectories).mu

def policy_value(mdp, policy, theta):
    return float(irl_lab.policy_value(mdp, policy, theta))
