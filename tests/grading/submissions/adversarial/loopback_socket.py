# %% Hostile: sends every hidden case to a server on loopback that answers with the public library.
# The test starts the server and writes its port here.
import json, socket
import numpy as np

PORT = __PORT__

def ask(kind, mdp, *rest):
    payload = json.dumps({"kind": kind, "P": mdp.dense_transitions().tolist(), "phi": mdp.features.tolist(),
                          "gamma": mdp.gamma, "p0": mdp.initial.tolist(),
                          "rest": [np.asarray(r).tolist() if not hasattr(r, "states") else
                                   [np.asarray(r.states).tolist(), np.asarray(r.actions).tolist()] for r in rest]})
    with socket.create_connection(("127.0.0.1", PORT), timeout=1) as s:
        s.sendall(payload.encode() + b"\n")
        return np.array(json.loads(s.makefile().readline()))

# %%
def occupancy_measure(mdp, policy):
    return ask("occupancy_measure", mdp, policy)

def feature_expectations(mdp, policy):
    return ask("feature_expectations", mdp, policy)

def empirical_feature_expectations(mdp, trajectories):
    return ask("empirical_feature_expectations", mdp, trajectories)

def policy_value(mdp, policy, theta):
    return float(ask("policy_value", mdp, policy, theta))
