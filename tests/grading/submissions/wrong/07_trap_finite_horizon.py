# %% Mistake: soft_value_iteration through the library's finite-horizon recursion with a long horizon (a trap).
import numpy as np
from scipy.special import logsumexp
import irl_lab

# %%
def _soft(mdp, R, tau, gamma=None, hard=False, scale_out=True):
    g = mdp.gamma if gamma is None else gamma
    T = mdp.dense_transitions()
    V = np.zeros(mdp.n_states)
    for _ in range(100_000):
        Q = R + g * T @ V
        V_new = Q.max(axis=1) if hard else (tau if scale_out else 1.0) * logsumexp(Q / tau, axis=1)
        done = np.max(np.abs(V_new - V)) < 1e-12
        V = V_new
        if done:
            break
    Q = R + g * T @ V
    return V, Q

def _policy(Q, V, tau):
    pi = np.exp((Q - V[:, None]) / tau)
    return pi / pi.sum(axis=1, keepdims=True)

def soft_value_iteration(mdp, *, reward, temperature=1.0):
    fin = irl_lab.soft_value_iteration_finite(mdp, 3000, reward=reward, temperature=temperature)
    return irl_lab.SoftPlanningResult(values=fin.values_by_step[0], q_values=fin.q_values_by_step[0], policy=fin.policy[0])

def maxent_gradient(theta, mdp, mu_expert, temperature=1.0):
    R = np.repeat((mdp.features @ np.asarray(theta, float))[:, None], mdp.n_actions, axis=1)
    pi = soft_value_iteration(mdp, reward=R, temperature=temperature).policy
    return (np.asarray(mu_expert, float) - irl_lab.feature_expectations(mdp, pi)) / temperature

def mwal_round(log_weights, mu, mu_expert, *, beta, signs=None):
    lw = np.asarray(log_weights, float)
    s = np.ones_like(lw) if signs is None else np.asarray(signs, float)
    G = (s * (np.asarray(mu, float) - np.asarray(mu_expert, float)) + 2.0) / 4.0
    return lw + G * np.log(beta)
