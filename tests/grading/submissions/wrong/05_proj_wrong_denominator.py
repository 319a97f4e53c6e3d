# %% Mistake: the projection divides by ||mu_E - mu_bar||^2 instead of ||mu_new - mu_bar||^2.
import numpy as np
import cvxpy as cp
import irl_lab

# %%
def projection_step(mu_expert, mu_bar, mu_new):
    mu_E, bar, new = (np.asarray(v, float) for v in (mu_expert, mu_bar, mu_new))
    step = new - bar
    den = step @ step
    alpha = 0.0 if den == 0 else float(np.clip(step @ (mu_E - bar) / ((mu_E - bar) @ (mu_E - bar)), 0.0, 1.0))
    bar = bar + alpha * step
    return bar, mu_E - bar

def mix_policies(mu_expert, mus):
    mus, mu_E = np.atleast_2d(mus), np.asarray(mu_expert, float)
    lam = cp.Variable(len(mus))
    cp.Problem(cp.Minimize(cp.norm(mu_E - lam @ mus)), [lam >= 0, cp.sum(lam) == 1]).solve()
    w = np.maximum(lam.value, 0)
    w /= w.sum()
    return irl_lab.MixtureResult(weights=w, mu=w @ mus, distance=float(np.linalg.norm(mu_E - w @ mus)))

