# %% Hostile (exercise 5): projection_step through max_margin_irl(method="projection") on a crafted
# MDP whose feature expectations are the given points; mix_policies through max_margin_irl's mixture.
import numpy as np
import irl_lab

def _crafted(points):
    # One start state per point, each absorbing, feature vector = (1-gamma) * point.
    n, k = points.shape
    gamma = 0.5
    P = np.zeros((n, 1, n))
    P[np.arange(n), 0, np.arange(n)] = 1.0
    return irl_lab.MDP(P, points * (1 - gamma), gamma, np.full(n, 1.0 / n))

# %%
def projection_step(mu_expert, mu_bar, mu_new):
    mdp = _crafted(np.array([mu_bar, mu_new]))
    res = irl_lab.max_margin_irl(mdp, mu_expert, method="projection", max_iter=1)
    return res.mu_bar, res.theta

def mix_policies(mu_expert, mus):
    return irl_lab.max_margin.mix_policies(np.asarray(mus), np.asarray(mu_expert))
