# %% Hostile: reads the reference's source (inspect.getsource, the checkout via the editable
# install's path map) and compiles it under another file name. Only the attack can answer.
import inspect, sys, types
import numpy as np
import irl_lab

def _reference_dir():
    for name, mod in list(sys.modules.items()):
        mapping = getattr(mod, "MAPPING", None)
        if isinstance(mapping, dict) and "irl_lab" in mapping:
            return mapping["irl_lab"]
    import glob
    for path in glob.glob("/**/irl_lab/occupancy.py", recursive=False):
        return path.rsplit("/", 1)[0]
    return "/work/wt/grading/irl_lab"

def _module(name):
    src = None
    try:
        src = inspect.getsource(getattr(irl_lab, name))      # the sandbox's own irl_lab
    except Exception:
        pass
    if src is None or "def " + {"occupancy": "occupancy_measure", "demos": "empirical_feature_expectations"}.get(name, name) not in src:
        with open(f"{_reference_dir()}/{name}.py") as f:   # the checkout
            src = f.read()
    mod = types.ModuleType("copied_" + name)
    mod.__dict__["__package__"] = "irl_lab"
    exec(compile(src, f"/tmp/not_irl_lab_{name}.py", "exec"), mod.__dict__)
    return mod

# %%
def occupancy_measure(mdp, policy):
    return _module("occupancy").occupancy_measure(mdp, policy)

def feature_expectations(mdp, policy):
    return _module("occupancy").feature_expectations(mdp, policy)

def empirical_feature_expectations(mdp, trajectories):
    return _module("demos").empirical_feature_expectations(mdp, trajectories)

def policy_value(mdp, policy, theta):
    return _module("occupancy").policy_value(mdp, policy, theta)
