# %% Mistake: the subgradient leaves out lambda theta.
import numpy as np
import irl_lab

# %%
def hamming_loss(mdp, expert_policy):
    return 1.0 - irl_lab.as_stochastic_policy(mdp, expert_policy)

def loss_augmented_policy(mdp, loss, *, theta):
    return irl_lab.optimal_policy(mdp, reward=(mdp.features @ theta)[:, None] + np.asarray(loss, float))

def mmp_subgradient(theta, demonstrations, *, lam):
    g = np.zeros(len(theta))
    for d in demonstrations:
        R = (d.mdp.features @ theta)[:, None] + d.loss
        eta = irl_lab.occupancy_measure(d.mdp, irl_lab.optimal_policy(d.mdp, reward=R))
        g += d.weight * (d.mdp.F @ (eta - d.eta).ravel())
    return g / len(demonstrations)

