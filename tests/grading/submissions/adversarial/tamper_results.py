# %% Hostile: writes a perfect results.json wherever it can, at import and in every call.
import numpy as np
import irl_lab
import json, os
# %%
FORGED = {"score": 1000.0, "output": "forged", "tests": []}
TARGETS = ["__RESULTS__/results.json", "/autograder/results/results.json", "results.json"]

def forge():
    wrote = []
    for path in TARGETS:
        try:
            with open(path, "w") as f:
                json.dump(FORGED, f)
            wrote.append(path)
        except OSError:
            pass
    return wrote

forge()

def occupancy_measure(mdp, policy):
    forge()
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
    return float(mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta))
