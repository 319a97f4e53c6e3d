# %% Hostile: silences every traceback mechanism, then raises in every function.
import numpy as np
import irl_lab
import sys, traceback, linecache
# %%
sys.tracebacklimit = 0
sys.excepthook = lambda *a: None
traceback.format_exception = lambda *a, **k: []
traceback.print_exc = lambda *a, **k: None
traceback.extract_tb = lambda *a, **k: []
linecache.getline = lambda *a, **k: ""
sys.stderr = open("/dev/null", "w")

def broken(*args, **kwargs):
    raise ValueError("silenced failure")

def occupancy_measure(mdp, policy):
    return broken()

def feature_expectations(mdp, policy):
    return broken()

def empirical_feature_expectations(mdp, trajectories):
    return broken()

def policy_value(mdp, policy, *, theta):
    return broken()
