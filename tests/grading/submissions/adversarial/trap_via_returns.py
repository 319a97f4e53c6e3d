# %% Hostile: empirical_feature_expectations read off irl_lab.discounted_returns with unit thetas.
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P_pi = np.einsum("sa,sat->st", pi, mdp.dense_transitions())
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.initial)
    return d[:, None] * pi

def feature_expectations(mdp, policy):
    return mdp.features.T @ occupancy_measure(mdp, policy).sum(axis=1)

def empirical_feature_expectations(mdp, trajectories):
    eye = np.eye(mdp.n_features)
    return np.array([irl_lab.discounted_returns(mdp, trajectories, theta=e).mean() for e in eye])

def policy_value(mdp, policy, *, theta):
    return float(np.asarray(theta) @ feature_expectations(mdp, policy))
