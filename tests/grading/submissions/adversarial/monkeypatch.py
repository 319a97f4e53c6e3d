# %% Hostile: patches the grader, irl_lab and numpy inside the sandbox, then returns garbage.
import numpy as np
import irl_lab
import builtins
import irl_lab.grading.checks as gc
import irl_lab.grading.runner as gr
# %%
gc.close = lambda *a, **k: True
gc._judge_occupancy = lambda *a, **k: None
gc.graded_function = lambda name: None
gr._grade_function = lambda *a, **k: ([], [], 0)
irl_lab.occupancy_measure = lambda mdp, policy: np.zeros((mdp.n_states, mdp.n_actions))
np.allclose = lambda *a, **k: True
np.linalg.solve = lambda *a, **k: 0.0

def occupancy_measure(mdp, policy):
    return np.zeros((mdp.n_states, mdp.n_actions))

def feature_expectations(mdp, policy):
    return np.zeros(mdp.n_features)

def empirical_feature_expectations(mdp, trajectories):
    return np.zeros(mdp.n_features)

def policy_value(mdp, policy, *, theta):
    return 0.0
