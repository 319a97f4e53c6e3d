# %% Mistake: outputs of the wrong kind: None, strings, complex numbers, NaN.
import numpy as np
import irl_lab

# %%
def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    P = mdp.policy_transitions(pi).toarray()
    eta = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P.T, mdp.initial)[:, None] * pi
    # forgot to return eta

def feature_expectations(mdp, policy):
    return [str(x) for x in mdp.F @ irl_lab.occupancy_measure(mdp, policy).ravel()]

def empirical_feature_expectations(mdp, trajectories):
    demos = list(trajectories.states) if isinstance(trajectories, irl_lab.Trajectories) else [np.asarray(s) for s, _ in trajectories]
    return sum((mdp.gamma ** np.arange(len(s))) @ mdp.features[s] for s in demos) / len(demos) + 0j

def policy_value(mdp, policy, *, theta):
    v = mdp.initial @ irl_lab.state_values(mdp, policy, theta=theta)
    return float(v) * np.nan
