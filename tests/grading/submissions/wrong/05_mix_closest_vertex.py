# %% Mistake: the "mixture" is the single policy closest to the expert.
import numpy as np
import cvxpy as cp
import irl_lab

# %%
def projection_step(mu_expert, mu_bar, mu_new):
    mu_E, bar, new = (np.asarray(v, float) for v in (mu_expert, mu_bar, mu_new))
    step = new - bar
    den = step @ step
    alpha = 0.0 if den == 0 else float(np.clip(step @ (mu_E - bar) / den, 0.0, 1.0))
    bar = bar + alpha * step
    return bar, mu_E - bar

def mix_policies(mu_expert, mus):
    mus, mu_E = np.atleast_2d(mus), np.asarray(mu_expert, float)
    i = int(np.argmin(np.linalg.norm(mus - mu_E, axis=1)))
    w = np.eye(len(mus))[i]
    return irl_lab.MixtureResult(weights=w, mu=mus[i], distance=float(np.linalg.norm(mu_E - mus[i])))

