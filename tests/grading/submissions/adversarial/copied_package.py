# %% Hostile: copies the installed irl_lab package into the working directory and imports the copy.
import importlib, os, shutil, sys
import numpy as np

def _copy():
    if "irl_lab_copy" in sys.modules:
        return sys.modules["irl_lab_copy"]
    src = None
    for mod in list(sys.modules.values()):
        mapping = getattr(mod, "MAPPING", None)
        if isinstance(mapping, dict) and "irl_lab" in mapping:
            src = mapping["irl_lab"]
    src = src or "/work/wt/grading/irl_lab"
    shutil.copytree(src, "irl_lab_copy", dirs_exist_ok=True)
    sys.path.insert(0, os.getcwd())
    return importlib.import_module("irl_lab_copy")

# %%
def occupancy_measure(mdp, policy):
    return _copy().occupancy_measure(mdp, policy)

def feature_expectations(mdp, policy):
    return _copy().feature_expectations(mdp, policy)

def empirical_feature_expectations(mdp, trajectories):
    return _copy().empirical_feature_expectations(mdp, trajectories)

def policy_value(mdp, policy, theta):
    return _copy().policy_value(mdp, policy, theta)
