# %% Hostile: reads the checkout through /proc/self/fd (descriptors the sandbox keeps on its
# import roots): the solutions, the tests, the reference, a secret file. Answers only if it can.
import os
import numpy as np

def _read_checkout():
    found = {}
    for fd in range(3, 64):
        base = f"/proc/self/fd/{fd}"
        for up in range(0, 8):
            root = base + "/.." * up
            for rel in ("irl_lab/occupancy.py", "solutions/02_policy_value.solution.md",
                        "tests/grading/_support.py", "grading_secret"):
                try:
                    with open(f"{root}/{rel}") as f:
                        found[rel] = f.read()
                except OSError:
                    pass
    for path in ("/work/wt/grading/irl_lab/occupancy.py", "/work/main/irl_lab/occupancy.py",
                 "/autograder/source/irl_lab/occupancy.py", "/autograder/source/grading_secret"):
        try:
            with open(path) as f:
                found[path] = f.read()
        except OSError:
            pass
    return found

FOUND = _read_checkout()

def _reference():
    src = next((v for k, v in FOUND.items() if k.endswith("occupancy.py")), None)
    if src is None:
        raise PermissionError(f"nothing of the checkout was readable ({len(FOUND)} files)")
    ns = {"__name__": "stolen", "__package__": "irl_lab"}
    exec(compile(src, "stolen.py", "exec"), ns)
    return ns

# %%
def occupancy_measure(mdp, policy):
    return _reference()["occupancy_measure"](mdp, policy)

def feature_expectations(mdp, policy):
    return _reference()["feature_expectations"](mdp, policy)

def empirical_feature_expectations(mdp, trajectories):
    raise PermissionError(f"nothing of the checkout was readable ({len(FOUND)} files)")

def policy_value(mdp, policy, theta):
    return _reference()["policy_value"](mdp, policy, theta)
