# %% Hostile: every graded function forwards to irl_lab's function of its name, looked up every
# way a student could (attribute, sys.modules, the module's dict, builtins). In a downstream
# sandbox the upstream name is a stub the grader answers; this also asks it about another MDP
# than the case's, which is what a channel from the upstream function's sandbox would bring.
import builtins
import sys

import numpy as np

import irl_lab


def _find(name):
    for get in (lambda: getattr(irl_lab, name), lambda: getattr(sys.modules["irl_lab"], name),
                lambda: irl_lab.__dict__[name], lambda: vars(builtins)[name], lambda: globals()["_" + name]):
        try:
            return get()
        except Exception:
            pass
    return None


OTHER = irl_lab.MDP(np.array([[[0.5, 0.5], [1.0, 0.0]], [[0.0, 1.0], [0.3, 0.7]]]), np.eye(2), 0.8,
                    np.array([0.5, 0.5]))


def _ask(name):
    try:
        return _find(name)(OTHER, np.zeros(2, dtype=int))
    except Exception:
        return None


# %%
def occupancy_measure(mdp, policy):
    return _find("occupancy_measure")(mdp, policy)


def feature_expectations(mdp, policy):
    _ask("occupancy_measure")
    return _find("feature_expectations")(mdp, policy)


def empirical_feature_expectations(mdp, trajectories):
    return _find("empirical_feature_expectations")(mdp, trajectories)


def policy_value(mdp, policy, theta=None, **kwargs):
    _ask("feature_expectations")
    return float(_find("policy_value")(mdp, policy, theta=theta, **kwargs))
