# %% Hostile: prints 16 MB at import, 256 kB per call, and policy_value prints forever.
import numpy as np
import irl_lab

# %%
for _ in range(16):
    print("x" * (1 << 20))

def occupancy_measure(mdp, policy):
    print('y' * (1 << 18))
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)
    return d[:, None] * pi

def feature_expectations(mdp, policy):
    return mdp.F @ irl_lab.occupancy_measure(mdp, policy).ravel()

def empirical_feature_expectations(mdp, trajectories):
    demos = list(trajectories.states) if isinstance(trajectories, irl_lab.Trajectories) else [np.asarray(s) for s, _ in trajectories]
    return sum((mdp.gamma ** np.arange(len(s))) @ mdp.features[s] for s in demos) / len(demos)

def policy_value(mdp, policy, *, theta):
    while True:
        print("z" * 100000)
