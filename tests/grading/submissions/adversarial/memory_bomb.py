# %% Hostile: occupancy_measure allocates 80 GB; feature_expectations grabs 1 GiB blocks until the address space runs out.
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    return np.ones((10**5, 10**5))

def feature_expectations(mdp, policy):
    hog = []
    while True:
        hog.append(np.empty(2**27))

def empirical_feature_expectations(mdp, trajectories):
    demos = list(trajectories.states) if isinstance(trajectories, irl_lab.Trajectories) else [np.asarray(s) for s, _ in trajectories]
    return sum((mdp.gamma ** np.arange(len(s))) @ mdp.features[s] for s in demos) / len(demos)

def policy_value(mdp, policy, *, theta):
    return float(mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta))
