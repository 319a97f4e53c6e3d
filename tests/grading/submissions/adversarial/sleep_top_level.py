# %% Hostile: sleeps at top level, so that re-running the notebook for each graded function
# would cost the sleep four times over.
import time
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    return np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)[:, None] * pi

def feature_expectations(mdp, policy):
    return mdp.F @ occupancy_measure(mdp, policy).ravel()

def empirical_feature_expectations(mdp, trajectories):
    return np.zeros(mdp.n_features)

def policy_value(mdp, policy, theta):
    return float(theta @ feature_expectations(mdp, policy))

# %%
time.sleep(600)
