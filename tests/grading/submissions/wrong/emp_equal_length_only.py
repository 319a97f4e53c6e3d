# %% Mistake: empirical feature expectations that only accept an irl_lab.Trajectories.
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)
    return d[:, None] * pi

def feature_expectations(mdp, policy):
    return mdp.F @ irl_lab.occupancy_measure(mdp, policy).ravel()

def empirical_feature_expectations(mdp, trajectories):
    disc = mdp.gamma ** np.arange(trajectories.states.shape[1])
    return (disc @ mdp.features[trajectories.states]).mean(axis=0)

def policy_value(mdp, policy, *, theta):
    return float(mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta))
