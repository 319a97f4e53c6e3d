# %% Mistake: the feature map built with np.tile (columns paired with the wrong states).
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)
    return d[:, None] * pi

def feature_expectations(mdp, policy):
    F = np.tile(mdp.features.T, mdp.n_actions)
    return F @ irl_lab.occupancy_measure(mdp, policy).ravel()

def empirical_feature_expectations(mdp, trajectories):
    demos = list(trajectories.states) if isinstance(trajectories, irl_lab.Trajectories) else [np.asarray(s) for s, _ in trajectories]
    return sum((mdp.gamma ** np.arange(len(s))) @ mdp.features[s] for s in demos) / len(demos)

def policy_value(mdp, policy, *, theta):
    return float(mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta))
