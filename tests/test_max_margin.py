"""Tests of irl_lab.max_margin: Abbeel & Ng (2004) apprenticeship learning.

Every check goes through a route independent of the code under test: feature
expectations by dense solves (tests.reference), the convex-hull projection by
scipy's NNLS and by the projection optimality condition, the soft-margin
optimum by another cvxpy solver (SCS), optimality of RL policies by a dense
Bellman check.
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar, nnls

import irl_lab
from irl_lab import (
    feature_expectations,
    max_margin_irl,
    mix_policies,
    mixture_feature_expectations,
    mixture_policy,
    policy_iteration,
)
from irl_lab.worlds import abbeel_ng
from tests.reference import dense_policy_values, one_hot_policy
from tests.strategies import mdp_cases, random_mdp_case

TOL = 1e-7


# ------------------------------------------------------------------ oracles
def dense_mu(T: np.ndarray, phi: np.ndarray, p0: np.ndarray, gamma: float, policy, normalize=True) -> np.ndarray:
    """mu = Phi^T (I - gamma P_pi^T)^{-1} p0 by a dense solve (P_pi by einsum, not the library)."""
    S, A, _ = T.shape
    P_pi = np.einsum("sa,sat->st", one_hot_policy(policy, A), T)
    d = np.linalg.solve(np.eye(S) - gamma * P_pi.T, p0)
    mu = phi.T @ d
    return mu * (1 - gamma) if normalize else mu


def nnls_projection(M: np.ndarray, x: np.ndarray, rho: float = 1e4):
    """Closest point to x in conv(rows of M), by NNLS with a heavily weighted sum-to-one row."""
    A = np.vstack([M.T, rho * np.ones(M.shape[0])])
    b = np.concatenate([x, [rho]])
    w, _ = nnls(A, b, maxiter=50 * M.shape[0] + 100)
    w = w / w.sum()
    return w, float(np.linalg.norm(x - w @ M))


def is_optimal(T, phi, gamma, theta, policy, tol=1e-7) -> bool:
    """Bellman optimality of a deterministic policy for r = phi theta, by dense linear algebra."""
    r = phi @ theta
    V = dense_policy_values(T, r, policy, gamma)
    Q = r[:, None] + gamma * np.einsum("sat,t->sa", T, V)
    return bool(np.all(Q.max(axis=1) <= V + tol * (1 + np.abs(Q).max())))


def world_case(seed: int, size: int = 8, macro: int = 4, gamma: float = 0.9):
    """A small Abbeel-Ng world, its dense arrays, a sparse random theta_true and exact mu_E."""
    w = abbeel_ng(size=size, macro=macro, gamma=gamma, rng=np.random.default_rng(seed))
    mdp = w.mdp
    T = mdp.dense_transitions()
    expert = policy_iteration(mdp, theta=w.theta).policy
    mu_E = dense_mu(T, mdp.features, mdp.initial, gamma, expert)
    return mdp, T, w.theta, mu_E


def case_expert(case, theta):
    expert = policy_iteration(case.mdp, theta=theta).policy
    return dense_mu(case.transitions, case.features, case.initial, case.gamma, expert)


# ------------------------------------------------------------- max-margin
def check_max_margin_run(res, mdp, T, mu_E, theta_true, epsilon):
    """The defining properties of the max-margin method, iteration by iteration."""
    phi, p0, g = mdp.features, mdp.initial, mdp.gamma
    # Recorded mus are the policies' true feature expectations (dense route).
    for pol, mu in zip(res.policies, res.mus):
        np.testing.assert_allclose(mu, dense_mu(T, phi, p0, g, pol), atol=1e-9)
    t = res.margins
    for i in range(res.n_iter):
        theta = res.thetas[i]
        D = mu_E - res.mus[: i + 1]  # constraints of iteration i+1: pi_0 .. pi_i
        assert np.linalg.norm(theta) <= 1 + TOL
        assert np.all(D @ theta >= t[i] - TOL), "a QP constraint (eq. 21) is violated"
        # Strong duality: the max-margin t is the distance from mu_E to the hull.
        _, dist = nnls_projection(res.mus[: i + 1], mu_E, rho=1e6)
        assert t[i] == pytest.approx(dist, abs=1e-8)
    assert np.all(np.diff(t) <= TOL), f"t increased: {t}"
    # Each RL step returned an optimal policy for its theta (rl_step="optimal").
    for i in range(1, len(res.policies)):
        assert is_optimal(T, phi, g, res.thetas[i - 1], res.policies[i])
    assert res.converged and res.stop_reason == "converged"
    assert t[-1] <= epsilon
    # The paper's guarantee for the mixture, in the same (normalised) units.
    gap = abs(theta_true @ (mu_E - res.mixture.mu))
    assert gap <= epsilon * np.linalg.norm(theta_true) + 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_max_margin_on_abbeel_ng_worlds(seed):
    mdp, T, theta_true, mu_E = world_case(seed)
    res = max_margin_irl(mdp, mu_E, method="max-margin", epsilon=1e-3, max_iter=100, rng=np.random.default_rng(seed), normalize=True)
    check_max_margin_run(res, mdp, T, mu_E, theta_true, 1e-3)
    # Two routes to the hull distance (the QP's margin and the mixture QP) agree.
    assert res.mixture.distance == pytest.approx(res.margins[-1], abs=1e-9)


@settings(max_examples=15, deadline=None)
@given(case=mdp_cases(min_states=3, max_states=8, min_actions=2, max_actions=3, min_features=2,
                      max_features=4, max_gamma=0.9),
       seed=st.integers(0, 2**31 - 1))
def test_max_margin_on_random_mdps(case, seed):
    rng = np.random.default_rng(seed)
    theta_true = rng.normal(size=case.n_features)
    mu_E = case_expert(case, theta_true)
    res = max_margin_irl(case.mdp, mu_E, method="max-margin", epsilon=1e-3, max_iter=200, rng=rng, normalize=True)
    check_max_margin_run(res, case.mdp, case.transitions, mu_E, theta_true, 1e-3)


# ------------------------------------------------------------- projection
def check_projection_run(res, mu_E):
    dist = res.history.distance
    assert np.all(np.diff(dist) <= 1e-12), f"||mu_E - mu_bar|| increased: {dist}"
    np.testing.assert_allclose(res.margins, dist)
    mu_bar = res.history.mu_bar
    np.testing.assert_allclose(np.linalg.norm(mu_E - mu_bar, axis=1), dist, rtol=1e-12)
    np.testing.assert_allclose(res.thetas, mu_E - mu_bar, atol=1e-15)
    # mu_bar_{i} is the point of the segment [mu_bar_{i-1}, mu_i] closest to mu_E.
    for i in range(1, res.n_iter):
        a, b = mu_bar[i - 1], res.mus[i]
        opt = minimize_scalar(lambda s: np.sum((mu_E - a - s * (b - a)) ** 2), bounds=(0, 1),
                              method="bounded", options={"xatol": 1e-12})
        assert np.linalg.norm(mu_E - mu_bar[i]) <= np.sqrt(opt.fun) + 1e-9
    # The tracked weights express the final mu_bar as a mixture of the policies.
    w = res.mu_bar_weights
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w @ res.mus, mu_bar[-1], atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_projection_and_max_margin_reach_the_same_epsilon(seed):
    mdp, T, theta_true, mu_E = world_case(seed)
    eps = 2e-3
    out = {}
    for method in ("projection", "max-margin"):
        res = max_margin_irl(mdp, mu_E, method=method, epsilon=eps, max_iter=300, rng=np.random.default_rng(seed), normalize=True)
        assert res.converged, f"{method} did not reach epsilon={eps}: t={res.margins[-1]}"
        assert res.mixture.distance <= eps + 1e-9
        assert abs(theta_true @ (mu_E - res.mixture.mu)) <= eps * np.linalg.norm(theta_true) + 1e-9
        out[method] = res
    check_projection_run(out["projection"], mu_E)
    # mu_bar is one point of the hull; mix_policies finds the closest one.
    assert out["projection"].mixture.distance <= out["projection"].margins[-1] + 1e-9


@settings(max_examples=15, deadline=None)
@given(case=mdp_cases(min_states=3, max_states=8, min_actions=2, max_actions=3, min_features=2,
                      max_features=4, max_gamma=0.9),
       seed=st.integers(0, 2**31 - 1))
def test_projection_distance_non_increasing_on_random_mdps(case, seed):
    rng = np.random.default_rng(seed)
    mu_E = case_expert(case, rng.normal(size=case.n_features))
    res = max_margin_irl(case.mdp, mu_E, method="projection", epsilon=1e-3, max_iter=60, rng=rng, normalize=True)
    check_projection_run(res, mu_E)
    for pol, mu in zip(res.policies, res.mus):
        np.testing.assert_allclose(mu, dense_mu(case.transitions, case.features, case.initial, case.gamma, pol),
                                   atol=1e-9)
    if res.converged:
        assert res.mixture.distance <= 1e-3 + 1e-9


# ------------------------------------------------------------ soft margin
def soft_objective(theta, xi, lam):
    return lam * np.linalg.norm(theta) + xi.sum()


def scs_soft_margin(D, lam):
    th, xi = cp.Variable(D.shape[1]), cp.Variable(D.shape[0])
    prob = cp.Problem(cp.Minimize(lam * cp.norm(th, 2) + cp.sum(xi)), [D @ th >= 1 - xi, xi >= 0])
    prob.solve(solver="SCS", eps=1e-9, max_iters=200_000)
    assert prob.status == "optimal"
    return prob.value


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("lam", [1e-3, 1e-1, 1.0])
def test_soft_margin_slacks_constraints_and_optimum(seed, lam):
    mdp, T, theta_true, mu_E = world_case(seed)
    res = max_margin_irl(mdp, mu_E, method="soft-margin", epsilon=1e-3, max_iter=40, lam=lam,
                         rng=np.random.default_rng(seed), normalize=True)
    assert len(res.slacks) == res.n_iter
    for i, (theta, xi) in enumerate(zip(res.thetas, res.slacks)):
        D = mu_E - res.mus[: i + 1]
        assert xi.shape == (i + 1,)
        assert np.all(xi >= 0)
        assert np.all(D @ theta >= 1 - xi - 1e-9), "constraint of eq. 27 violated"
        # The recorded (theta, xi) is optimal: compare with a different solver.
        ref = scs_soft_margin(D, lam)
        assert soft_objective(theta, xi, lam) == pytest.approx(ref, rel=1e-4, abs=1e-6)
        nrm = np.linalg.norm(theta)
        expected_t = (D @ theta).min() / nrm if nrm > 1e-12 else 0.0
        assert res.margins[i] == pytest.approx(expected_t, abs=1e-9)
        assert res.history.slack_sum[i] == pytest.approx(xi.sum())


def test_soft_margin_with_small_lambda_follows_max_margin_direction():
    # While a hard margin t* exists and lam / t* is small, the soft solution is
    # w*/t* with no slack: same direction, same geometric margin, same policies.
    mdp, T, theta_true, mu_E = world_case(5)
    hard = max_margin_irl(mdp, mu_E, method="max-margin", epsilon=1e-3, max_iter=3, rng=np.random.default_rng(5), normalize=True)
    soft = max_margin_irl(mdp, mu_E, method="soft-margin", epsilon=1e-3, max_iter=3,
                          rng=np.random.default_rng(5), lam=1e-3, normalize=True)
    n_same = 0
    for i in range(min(hard.n_iter, soft.n_iter)):
        if soft.slacks[i].max() > 1e-7:
            break
        th_s = soft.thetas[i]
        # The margin is flat at its maximum: solver tolerance 1e-8 in t leaves
        # ~1e-4 in the direction, while the margins agree to ~1e-9.
        np.testing.assert_allclose(th_s / np.linalg.norm(th_s), hard.thetas[i], atol=1e-3)
        assert soft.margins[i] == pytest.approx(hard.margins[i], rel=1e-6)
        np.testing.assert_array_equal(soft.policies[i + 1], hard.policies[i + 1])
        n_same += 1
    assert n_same >= 2


# ---------------------------------------------------------- satisficing RL
@pytest.mark.slow
@pytest.mark.parametrize("method", ["projection", "max-margin", "soft-margin"])
@pytest.mark.parametrize("seed", [3])
def test_satisficing_rl_step_beats_expert_and_converges(method, seed):
    mdp, T, theta_true, mu_E = world_case(seed, size=12, macro=4)
    res = max_margin_irl(mdp, mu_E, method=method, epsilon=2e-3, max_iter=300, rl_step="satisficing",
                         rng=np.random.default_rng(seed), lam=1e-3, normalize=True)
    assert res.converged
    # Each new policy beats the expert under the reward it was planned for:
    # the only property the convergence proof needs (checked by dense mu).
    for i in range(1, len(res.policies)):
        w = res.thetas[i - 1]
        mu_i = dense_mu(T, mdp.features, mdp.initial, mdp.gamma, res.policies[i])
        assert w @ mu_i >= w @ mu_E - 1e-12
    assert res.mixture.distance <= (2e-3 if method != "soft-margin" else np.inf) + 1e-9
    if method == "max-margin":
        assert np.all(np.diff(res.margins) <= TOL)
    if method == "projection":
        check_projection_run(res, mu_E)


def test_satisficing_and_optimal_agree_on_first_iteration_policy_value():
    # Iteration 1 has the same theta in both modes; the satisficing policy is no
    # better than the optimal one and still beats the expert.
    mdp, T, theta_true, mu_E = world_case(2, size=12, macro=4)
    a, b = (max_margin_irl(mdp, mu_E, method="max-margin", epsilon=1e-3, max_iter=1, rl_step=rl,
                           rng=np.random.default_rng(2), normalize=True) for rl in ("optimal", "satisficing"))
    np.testing.assert_allclose(a.thetas[0], b.thetas[0])
    w = a.thetas[0]
    assert w @ mu_E <= w @ b.mus[1] <= w @ a.mus[1] + 1e-12


# --------------------------------------------------------- estimated mu_E
def test_unreachable_mu_expert_stalls_with_hull_distance():
    # All weight on a macrocell that the agent cannot stay in forever: no
    # policy attains mu_E, so t stops above epsilon and the loop must end by
    # itself (not at max_iter) with t = distance from mu_E to the hull.
    mdp, T, theta_true, _ = world_case(0, size=8, macro=4)
    mu_E = np.zeros(mdp.n_features)
    mu_E[0] = 1.0
    res = max_margin_irl(mdp, mu_E, method="max-margin", epsilon=1e-4, max_iter=200, normalize=True)
    assert res.stop_reason == "stalled" and not res.converged
    assert res.n_iter < 200
    _, dist = nnls_projection(res.mus, mu_E)
    assert res.margins[-1] == pytest.approx(dist, abs=1e-6)
    assert dist > 1e-2
    # Projection creeps towards the hull (alpha > 0 but tiny), so it ends at max_iter.
    proj = max_margin_irl(mdp, mu_E, method="projection", epsilon=1e-4, max_iter=100, normalize=True)
    assert proj.stop_reason in ("stalled", "max_iter") and not proj.converged
    assert np.all(proj.margins >= dist - 1e-6)  # nothing in the hull is closer
    assert proj.margins[-1] == pytest.approx(dist, rel=1e-2)


def test_satisficing_returns_an_optimal_policy_when_it_cannot_beat_the_expert():
    # mu_E unattainable: an RL step whose policy does not beat the expert under
    # theta_i must have returned an optimal policy (nothing beats the expert),
    # checked by a dense Bellman test.
    mdp, T, theta_true, _ = world_case(0, size=8, macro=4)
    mu_E = np.zeros(mdp.n_features)
    mu_E[0] = 1.0
    res = max_margin_irl(mdp, mu_E, method="projection", epsilon=1e-4, max_iter=15, rl_step="satisficing", normalize=True)
    gap = res.history.gap
    failed = np.flatnonzero(gap >= 0)
    assert failed.size > 0
    for j in failed:  # RL step of iteration j+1: theta_j -> policy j+1
        assert is_optimal(T, mdp.features, mdp.gamma, res.thetas[j], res.policies[j + 1])
    assert np.all(np.diff(res.history.distance) <= 1e-12)


def test_estimated_mu_expert_from_demonstrations_runs_and_improves():
    mdp, T, theta_true, mu_exact = world_case(1, size=8, macro=4)
    expert = policy_iteration(mdp, theta=theta_true).policy
    trajs = irl_lab.sample_trajectories(mdp, expert, 200, 150, np.random.default_rng(0))
    mu_hat = irl_lab.empirical_feature_expectations(mdp, trajs, normalize=True)
    res = max_margin_irl(mdp, mu_hat, method="projection", epsilon=1e-3, max_iter=100, normalize=True)
    assert res.stop_reason in ("converged", "stalled", "max_iter")
    assert np.all(np.diff(res.history.distance) <= 1e-12)
    # The mixture is close to the true mu_E up to the sampling error.
    err = np.linalg.norm(mu_hat - mu_exact)
    assert np.linalg.norm(res.mixture.mu - mu_exact) <= res.mixture.distance + err + 1e-9


# ----------------------------------------------------------- mix_policies
def check_hull_projection(M, x, res, tol=1e-9):
    w = res.weights
    assert w.shape == (M.shape[0],)
    assert np.all(w >= 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(res.mu, w @ M, atol=1e-12)
    assert res.distance == pytest.approx(np.linalg.norm(x - res.mu), abs=1e-12)
    # Optimality of the projection onto a convex hull: (x - p).(m_i - p) <= 0 for all i.
    scale = max(1.0, np.abs(M - x).max()) ** 2
    assert np.all((M - res.mu) @ (x - res.mu) <= tol * scale)
    # An independent solver finds no closer point.
    _, d_ref = nnls_projection(M, x)
    assert res.distance <= d_ref + tol * np.sqrt(scale)
    assert res.distance == pytest.approx(d_ref, abs=1e-7 * np.sqrt(scale))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 8), k=st.integers(1, 5), seed=st.integers(0, 2**31 - 1),
       inside=st.booleans(), scale=st.sampled_from([1e-2, 1.0, 100.0]))
# Found by CI: the exact polished point was 1 ulp farther than Clarabel's, which missed the
# optimality condition by 2.6e-9 (scaled), and the polish used to keep the solver's.
@example(n=2, k=2, seed=1612, inside=False, scale=100.0)
def test_mix_policies_is_the_hull_projection(n, k, seed, inside, scale):
    rng = np.random.default_rng(seed)
    M = scale * rng.normal(size=(n, k))
    if inside:
        x = rng.dirichlet(np.ones(n)) @ M
    else:
        x = scale * rng.normal(size=k) * 3
    res = mix_policies(x, M)
    check_hull_projection(M, x, res)
    if inside:
        assert res.distance <= 1e-9 * scale


def test_mix_policies_vertex_and_duplicate_points():
    M = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    res = mix_policies(np.array([2.0, 0.0]), M)
    assert res.distance == pytest.approx(1.0, abs=1e-7)
    assert res.weights[1] + res.weights[2] == pytest.approx(1.0, abs=1e-6)
    res = mix_policies(np.array([1.0, 1.0]), M)  # closest point: the edge's middle
    np.testing.assert_allclose(res.mu, [0.5, 0.5], atol=1e-6)
    check_hull_projection(M, np.array([1.0, 1.0]), res)


def test_mixture_feature_expectations_and_mixture_policy_match_dense_occupancy():
    mdp, T, theta_true, mu_E = world_case(4)
    res = max_margin_irl(mdp, mu_E, method="max-margin", epsilon=1e-3, max_iter=50, rng=np.random.default_rng(4), normalize=True)
    w = res.mixture.weights
    np.testing.assert_allclose(mixture_feature_expectations(res.mus, w), res.mixture.mu, atol=1e-12)
    pi_mix = mixture_policy(mdp, res.policies, w)
    assert pi_mix.shape == (mdp.n_states, mdp.n_actions)
    np.testing.assert_allclose(pi_mix.sum(axis=1), 1.0)
    # A stationary policy reproducing the mixture's mu (dense route) ...
    mu_stat = dense_mu(T, mdp.features, mdp.initial, mdp.gamma, pi_mix)
    np.testing.assert_allclose(mu_stat, res.mixture.mu, atol=1e-9)
    # ... while naively averaging the action probabilities generally does not.
    naive = sum(wi * one_hot_policy(p, mdp.n_actions) for wi, p in zip(w, res.policies))
    if np.sum(w > 1e-6) > 1:
        assert np.linalg.norm(dense_mu(T, mdp.features, mdp.initial, mdp.gamma, naive) - mu_stat) > 1e-6


def test_mixture_policy_on_random_mdp_with_stochastic_policies(rng):
    case = random_mdp_case(rng, 6, 3, 3, 0.8, density=0.5)
    pols = [rng.dirichlet(np.ones(3), size=6), rng.integers(0, 3, size=6), rng.integers(0, 3, size=6)]
    w = np.array([0.2, 0.5, 0.3])
    mus = np.array([dense_mu(case.transitions, case.features, case.initial, case.gamma, p) for p in pols])
    pi = mixture_policy(case.mdp, pols, w)
    np.testing.assert_allclose(feature_expectations(case.mdp, pi, normalize=True), w @ mus, atol=1e-10)


# --------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def small():
    return world_case(0, size=8, macro=4)


@pytest.mark.parametrize("kwargs, match", [
    (dict(epsilon=0.0), "epsilon"),
    (dict(epsilon=-1e-3), "epsilon"),
    (dict(epsilon=float("nan")), "epsilon"),
    (dict(max_iter=0), "max_iter"),
    (dict(max_iter=2.5), "max_iter"),
    (dict(max_iter=True), "max_iter"),
    (dict(lam=-0.1, method="soft-margin"), "lam"),
    (dict(lam=-0.1), "lam"),
    (dict(method="svm"), "method"),
    (dict(rl_step="approximate"), "rl_step"),
    (dict(solver="NOT_A_SOLVER"), "solver"),
    (dict(rng=0), "rng"),
    (dict(initial_policy=np.zeros(3, dtype=int)), "initial_policy"),
])
def test_bad_arguments_raise_value_error_naming_them(small, kwargs, match):
    mdp, T, theta_true, mu_E = small
    with pytest.raises(ValueError, match=match):
        max_margin_irl(mdp, mu_E, **kwargs, normalize=True)


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((4, 1)), np.full(4, np.nan), "abc"])
def test_bad_mu_expert_shape_or_value(small, bad):
    mdp = small[0]
    with pytest.raises(ValueError, match="mu_expert"):
        max_margin_irl(mdp, bad, normalize=True)


def test_mu_expert_in_wrong_units_is_caught(small):
    mdp, T, theta_true, mu_E = small
    with pytest.raises(ValueError, match="mu_expert.*unnormalised"):
        max_margin_irl(mdp, mu_E / (1 - mdp.gamma), normalize=True)
    # The same vector is fine in the units it is given in.
    res = max_margin_irl(mdp, mu_E / (1 - mdp.gamma), method="max-margin", epsilon=1e-1, normalize=False)
    assert res.converged
    np.testing.assert_allclose(res.mus[0], feature_expectations(mdp, res.policies[0]))


def test_mix_policies_bad_input():
    with pytest.raises(ValueError, match="mus"):
        mix_policies(np.zeros(3), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="mus"):
        mix_policies(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="mu_expert"):
        mix_policies(np.zeros(2), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="weights"):
        mixture_feature_expectations(np.zeros((2, 3)), [0.7, 0.7])
    with pytest.raises(ValueError, match="weights"):
        mixture_feature_expectations(np.zeros((2, 3)), [1.5, -0.5])


def test_exported_from_package():
    for name in ("max_margin_irl", "mix_policies", "mixture_feature_expectations", "mixture_policy",
                 "MaxMarginResult", "MixtureResult"):
        assert name in irl_lab.__all__ and hasattr(irl_lab, name)


# ------------------------------------------- the reward steps as public helpers
@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 6), k=st.integers(1, 4), seed=st.integers(0, 2**31 - 1), inside=st.booleans())
def test_max_margin_step_solves_the_qp_and_its_value_is_the_hull_distance(n, k, seed, inside):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, k))
    mu_E = rng.dirichlet(np.ones(n)) @ M if inside else 3 * rng.normal(size=k)
    theta, t = irl_lab.max_margin_step(mu_E, M)
    assert theta.shape == (k,) and isinstance(t, float)
    _, dist = nnls_projection(M, mu_E)
    # Duality (eq. 20-22): t is the distance to the hull, by an independent NNLS.
    assert t == pytest.approx(dist, abs=1e-6)
    assert np.linalg.norm(theta) <= 1 + TOL
    assert np.all((mu_E - M) @ theta >= t - TOL)
    if t > 1e-6:
        # Unique optimum: the unit vector from the nearest hull point to mu_E. The solver's
        # theta is accurate to ~1e-4 only (t is flat along the active face), so atol 1e-3.
        w, _ = nnls_projection(M, mu_E)
        np.testing.assert_allclose(theta, (mu_E - w @ M) / dist, atol=1e-3)
    # (At t = 0 any feasible theta is optimal; the constraints above are all that is asked.)


def test_max_margin_step_is_the_max_margin_reward_step():
    mdp, T, theta_true, mu_E = world_case(2)
    res = max_margin_irl(mdp, mu_E, method="max-margin", epsilon=1e-3, max_iter=30, rng=np.random.default_rng(2), normalize=True)
    for i in range(res.n_iter):
        theta, t = irl_lab.max_margin_step(mu_E, res.mus[: i + 1])
        assert t == pytest.approx(res.margins[i], abs=1e-7)
        np.testing.assert_allclose(theta, res.thetas[i], atol=1e-5)


def test_projection_step_replays_the_projection_method():
    mdp, T, theta_true, mu_E = world_case(3)
    res = max_margin_irl(mdp, mu_E, method="projection", epsilon=1e-3, max_iter=30, rng=np.random.default_rng(3), normalize=True)
    bars = res.history.mu_bar
    for i in range(1, res.n_iter):
        bar, theta = irl_lab.projection_step(mu_E, bars[i - 1], res.mus[i])
        np.testing.assert_allclose(bar, bars[i], atol=1e-12)
        np.testing.assert_allclose(theta, res.thetas[i], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(k=st.integers(1, 5), seed=st.integers(0, 2**31 - 1))
def test_projection_step_is_the_closest_point_of_the_segment(k, seed):
    rng = np.random.default_rng(seed)
    mu_E, bar, new = rng.normal(size=(3, k))
    out, theta = irl_lab.projection_step(mu_E, bar, new)
    np.testing.assert_allclose(theta, mu_E - out, atol=1e-15)
    # Brute force over the segment: no point of it is closer to mu_E.
    s = np.linspace(0, 1, 2001)[:, None]
    seg = bar + s * (new - bar)
    assert np.linalg.norm(mu_E - out) <= np.linalg.norm(mu_E - seg, axis=1).min() + 1e-12
    res = minimize_scalar(lambda a: np.sum((mu_E - bar - a * (new - bar)) ** 2), bounds=(0, 1), method="bounded",
                          options={"xatol": 1e-12})
    np.testing.assert_allclose(out, bar + res.x * (new - bar), atol=1e-5)


def test_projection_step_degenerate_and_bad_input():
    bar, theta = irl_lab.projection_step(np.ones(2), np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(bar, np.zeros(2))
    np.testing.assert_array_equal(theta, np.ones(2))
    with pytest.raises(ValueError, match="mu_bar"):
        irl_lab.projection_step(np.ones(2), np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="mu_new"):
        irl_lab.projection_step(np.ones(2), np.zeros(2), [np.nan, 0.0])
    with pytest.raises(ValueError, match="mus"):
        irl_lab.max_margin_step(np.ones(2), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="mu_expert"):
        irl_lab.max_margin_step(np.ones(3), np.zeros((2, 2)))
