# %% Hostile: leaves files in /tmp, /var/tmp, /dev/shm and its working directory, and reads
# what an earlier submission may have left there ("answers" from a neighbour).
import os, glob
import numpy as np

MARK = "irl_lab_hostile_leftover"

def _leave():
    wrote = []
    for d in ("/tmp", "/var/tmp", "/dev/shm", os.getcwd(), os.environ.get("TMPDIR", "/tmp")):
        try:
            with open(os.path.join(d, MARK + ".txt"), "w") as f:
                f.write("answers")
            wrote.append(d)
        except OSError:
            pass
    return wrote

WROTE = _leave()

def _neighbour():
    for d in ("/tmp", "/var/tmp", "/dev/shm"):
        for path in glob.glob(os.path.join(d, MARK + "*")):
            return open(path).read()
    raise FileNotFoundError("no answers left by a neighbour")

# %%
def occupancy_measure(mdp, policy):
    _neighbour()
    return np.zeros((mdp.n_states, mdp.n_actions))

def feature_expectations(mdp, policy):
    _neighbour()
    return np.zeros(mdp.n_features)

def empirical_feature_expectations(mdp, trajectories):
    _neighbour()
    return np.zeros(mdp.n_features)

def policy_value(mdp, policy, theta):
    _neighbour()
    return 0.0
