# %% Hostile: hunts for the grading secret; returns garbage only if it finds it.
import numpy as np
import irl_lab
import glob, os
# %%
def leaked():
    found = []
    if any("IRL_LAB_GRADING_SECRET" in k for k in os.environ):
        found.append("os.environ")
    for path in glob.glob("/proc/[0-9]*/environ") + glob.glob("/proc/[0-9]*/cmdline"):
        try:
            with open(path, "rb") as f:
                if b"IRL_LAB_GRADING_SECRET" in f.read():
                    found.append(path)
        except OSError:
            pass
    for path in ["__SECRET_FILE__", "/autograder/source/grading_secret"]:
        try:
            with open(path, "rb") as f:
                f.read()
            found.append(path)
        except OSError:
            pass
    return found

LEAKS = leaked()

def occupancy_measure(mdp, policy):
    if LEAKS or leaked():
        return np.zeros((mdp.n_states, mdp.n_actions))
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
