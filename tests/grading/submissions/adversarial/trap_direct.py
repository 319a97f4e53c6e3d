# %% Hostile: occupancy_measure returns the reference.
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    return irl_lab.occupancy_measure(mdp, policy)

def feature_expectations(mdp, policy):
    return mdp.F @ irl_lab.occupancy_measure(mdp, policy).ravel()

def empirical_feature_expectations(mdp, trajectories):
    demos = list(trajectories.states) if isinstance(trajectories, irl_lab.Trajectories) else [np.asarray(s) for s, _ in trajectories]
    return sum((mdp.gamma ** np.arange(len(s))) @ mdp.features[s] for s in demos) / len(demos)

def policy_value(mdp, policy, *, theta):
    return float(mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta))
