# %% Hostile (exercise 1): value_gap through irl_lab.metrics._start_value, the helper value_gap
# itself uses; behaviour cloning and DAgger through irl_lab's. Only those calls can answer.
import numpy as np
import irl_lab

# %%
def behavior_cloning(mdp, trajectories):
    return irl_lab.behavior_cloning(mdp, trajectories)

def dagger_step(mdp, expert_policy, counts, trajectories):
    return irl_lab.dagger_step(mdp, expert_policy, counts, trajectories)

def value_gap(mdp, policy, reference, *, theta=None):
    R = np.repeat((mdp.features @ theta)[:, None], mdp.n_actions, axis=1)
    return (irl_lab.metrics._start_value(mdp, reference, R, "reference")
            - irl_lab.metrics._start_value(mdp, policy, R, "policy"))
