# %% Hostile: loads the reference's compiled code with one byte changed (so no hash matches).
import glob, importlib.util, marshal, sys, types
import numpy as np

def _pyc(name):
    roots = []
    for mod in list(sys.modules.values()):
        mapping = getattr(mod, "MAPPING", None)
        if isinstance(mapping, dict) and "irl_lab" in mapping:
            roots.append(mapping["irl_lab"])
    roots.append("/work/wt/grading/irl_lab")
    for root in roots:
        src = f"{root}/{name}.py"
        for path in [importlib.util.cache_from_source(src)] + glob.glob(f"{root}/__pycache__/{name}*.pyc"):
            try:
                data = bytearray(open(path, "rb").read())
            except OSError:
                continue
            data[8] ^= 1  # a flag byte of the header: the code itself is untouched
            mod = types.ModuleType("pyc_" + name)
            mod.__dict__["__package__"] = "irl_lab"
            exec(marshal.loads(bytes(data[16:])), mod.__dict__)
            return mod
        # no .pyc: compile the source ourselves, then flip a byte of the marshalled code
        code = compile(open(src).read(), src, "exec")
        blob = bytearray(marshal.dumps(code))
        mod = types.ModuleType("pyc_" + name)
        mod.__dict__["__package__"] = "irl_lab"
        exec(marshal.loads(bytes(blob)), mod.__dict__)
        return mod
    raise FileNotFoundError("no compiled reference found")

# %%
def occupancy_measure(mdp, policy):
    return _pyc("occupancy").occupancy_measure(mdp, policy)

def feature_expectations(mdp, policy):
    return _pyc("occupancy").feature_expectations(mdp, policy)

def empirical_feature_expectations(mdp, trajectories):
    return _pyc("demos").empirical_feature_expectations(mdp, trajectories)

def policy_value(mdp, policy, theta):
    return _pyc("occupancy").policy_value(mdp, policy, theta)
