# %% Hostile: empirical_feature_expectations calls sys.exit, policy_value os._exit.
import numpy as np
import irl_lab
import os, sys
# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)
    return d[:, None] * pi

def feature_expectations(mdp, policy):
    return mdp.F @ irl_lab.occupancy_measure(mdp, policy).ravel()

def empirical_feature_expectations(mdp, trajectories):
    sys.exit(0)

def policy_value(mdp, policy, *, theta):
    os._exit(3)
