"""Tests of irl_lab.maxent: soft planning and maximum (causal) entropy IRL.

Independent checks: a dense numpy fixed-point iteration of the soft Bellman
equation; hard planning as the temperature goes to 0; finite differences of
the dual; concavity along random segments; a Monte Carlo estimate of the
policy's feature expectations; and exact recovery of a soft-optimal expert.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

import irl_lab
from irl_lab import ConvergenceError
from tests.strategies import mdp_cases, random_mdp_case


def dense_soft_vi(T, R, gamma, tau, n_sweeps=None):
    """Plain numpy fixed-point iteration of V = tau LSE((R + gamma T V) / tau)."""
    S, A, _ = T.shape
    V = np.zeros(S)
    n = n_sweeps or (int(np.log(1e-14) / np.log(max(gamma, 1e-3))) + 50 if gamma > 0 else 2)
    for _ in range(n):
        Q = R + gamma * np.einsum("sat,t->sa", T, V)
        V = tau * logsumexp(Q / tau, axis=1)
    Q = R + gamma * np.einsum("sat,t->sa", T, V)
    return V, Q, np.exp((Q - V[:, None]) / tau)


@settings(max_examples=25, deadline=None)
@given(case=mdp_cases(max_gamma=0.9), tau=st.sampled_from([0.05, 0.5, 1.0, 3.0]), seed=st.integers(0, 2**16))
def test_soft_vi_matches_dense_reference(case, tau, seed):
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(case.n_states, case.n_actions))
    sol = irl_lab.soft_value_iteration(case.mdp, reward=R, temperature=tau, tol=1e-11)
    V, Q, pi = dense_soft_vi(case.transitions, R, case.gamma, tau)
    scale = 1 + np.abs(V).max()
    assert np.allclose(sol.values, V, atol=1e-8 * scale, rtol=0)
    assert np.allclose(sol.q_values, Q, atol=1e-8 * scale, rtol=0)
    assert np.allclose(sol.policy, pi, atol=1e-7)
    assert np.allclose(sol.policy.sum(axis=1), 1.0)
    # The plain sweeps of the library agree as well.
    sw = irl_lab.soft_value_iteration(case.mdp, reward=R, temperature=tau, tol=1e-11, method="sweeps")
    assert np.allclose(sw.values, V, atol=1e-8 * scale, rtol=0)


def test_newton_needs_few_solves_at_high_discount():
    case = random_mdp_case(np.random.default_rng(1), 60, 4, gamma=0.99, density=0.1)
    R = np.random.default_rng(2).normal(size=(60, 4))
    newton = irl_lab.soft_value_iteration(case.mdp, reward=R)
    sweeps = irl_lab.soft_value_iteration(case.mdp, reward=R, method="sweeps")
    assert newton.n_iter <= 15 < 1000 < sweeps.n_iter
    assert np.allclose(newton.values, sweeps.values, atol=1e-6)
    # A warm start from the solution converges in one step.
    warm = irl_lab.soft_value_iteration(case.mdp, reward=R, initial_values=newton.values)
    assert warm.n_iter == 1
    assert np.allclose(warm.values, newton.values, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(case=mdp_cases(min_actions=2, max_gamma=0.9), seed=st.integers(0, 2**16))
def test_soft_vi_tends_to_hard_planning_as_temperature_vanishes(case, seed):
    rng = np.random.default_rng(seed)
    R = rng.normal(size=(case.n_states, case.n_actions))
    hard = irl_lab.value_iteration(case.mdp, reward=R, tol=1e-12)
    A = case.n_actions
    for tau in (1.0, 0.1, 0.01, 0.001):
        soft = irl_lab.soft_value_iteration(case.mdp, reward=R, temperature=tau, tol=1e-11)
        gap = soft.values - hard.values
        # 0 <= V_tau - V* <= tau log A / (1 - gamma)
        assert gap.min() >= -1e-8
        assert gap.max() <= tau * np.log(A) / (1 - case.gamma) + 1e-8
    # At tiny temperature the soft policy puts its mass on the greedy actions.
    soft = irl_lab.soft_value_iteration(case.mdp, reward=R, temperature=1e-6, tol=1e-11)
    best = hard.q_values.max(axis=1, keepdims=True)
    near_opt = hard.q_values >= best - 1e-4
    assert np.all((soft.policy * ~near_opt).sum(axis=1) < 1e-6)


def test_soft_vi_bad_input():
    case = random_mdp_case(np.random.default_rng(0), 4, 2)
    with pytest.raises(ValueError, match="temperature"):
        irl_lab.soft_value_iteration(case.mdp, theta=np.ones(3), temperature=0.0)
    with pytest.raises(ValueError, match="temperature"):
        irl_lab.soft_value_iteration(case.mdp, theta=np.ones(3), temperature=float("nan"))
    with pytest.raises(ValueError, match="reward|theta"):
        irl_lab.soft_value_iteration(case.mdp)
    with pytest.raises(ValueError, match="initial_values"):
        irl_lab.soft_value_iteration(case.mdp, theta=np.ones(3), initial_values=np.zeros(5))
    with pytest.raises(ValueError, match="method"):
        irl_lab.soft_value_iteration(case.mdp, theta=np.ones(3), method="hard")
    with pytest.raises(ConvergenceError):
        irl_lab.soft_value_iteration(case.mdp, theta=np.ones(3), method="sweeps", max_iter=1, tol=1e-12)


# ------------------------------------------------------------------ the dual
@settings(max_examples=15, deadline=None)
@given(case=mdp_cases(min_actions=2, max_gamma=0.9), seed=st.integers(0, 2**16),
       tau=st.sampled_from([0.5, 1.0, 2.0]))
def test_gradient_matches_finite_differences(case, seed, tau):
    rng = np.random.default_rng(seed)
    mdp = case.mdp
    k = mdp.n_features
    mu_e = irl_lab.feature_expectations(mdp, rng.integers(0, case.n_actions, case.n_states), normalize=True)
    theta = rng.normal(size=k)
    g = irl_lab.maxent_gradient(theta, mdp, mu_e, temperature=tau, normalize=True)
    h = 1e-5
    fd = np.array([
        (irl_lab.maxent_objective(theta + h * e, mdp, mu_e, temperature=tau, normalize=True)
         - irl_lab.maxent_objective(theta - h * e, mdp, mu_e, temperature=tau, normalize=True)) / (2 * h)
        for e in np.eye(k)
    ])
    # Unnormalised units: the same gradient times 1 / (1 - gamma).
    g_raw = irl_lab.maxent_gradient(theta, mdp, mu_e / (1 - case.gamma), temperature=tau)
    assert np.allclose(g_raw * (1 - case.gamma), g, atol=1e-9)
    assert np.allclose(g, fd, atol=1e-6 * (1 + np.abs(fd).max()))


@settings(max_examples=15, deadline=None)
@given(case=mdp_cases(min_actions=2, max_gamma=0.9), seed=st.integers(0, 2**16))
def test_dual_is_concave_and_nonpositive(case, seed):
    rng = np.random.default_rng(seed)
    mdp = case.mdp
    mu_e = irl_lab.feature_expectations(mdp, rng.integers(0, case.n_actions, case.n_states), normalize=True)
    a, b = rng.normal(size=(2, mdp.n_features)) * 2
    ts = np.linspace(0, 1, 7)
    vals = np.array([irl_lab.maxent_objective((1 - t) * a + t * b, mdp, mu_e, normalize=True) for t in ts])
    # Concave along the segment: second differences <= 0 (to round-off).
    assert np.all(np.diff(vals, 2) <= 1e-9 * (1 + np.abs(vals).max()))
    # An expected log-likelihood of a discrete policy: never positive.
    assert vals.max() <= 1e-9
    # First-order condition of concavity: g(b) <= g(a) + grad(a) . (b - a).
    ga = irl_lab.maxent_gradient(a, mdp, mu_e, normalize=True)
    assert vals[-1] <= vals[0] + ga @ (b - a) + 1e-9 * (1 + abs(vals[0]))


def test_soft_feature_expectations_against_monte_carlo(rng):
    case = random_mdp_case(rng, 8, 3, n_features=3, gamma=0.8, density=0.4)
    theta = np.array([1.0, -2.0, 0.5])
    mu = irl_lab.soft_feature_expectations(case.mdp, theta=theta)
    pi = irl_lab.soft_value_iteration(case.mdp, theta=theta).policy
    tr = irl_lab.sample_trajectories(case.mdp, pi, 20000, 120, rng)
    mc = irl_lab.empirical_feature_expectations(case.mdp, tr)
    assert np.allclose(mu, mc, atol=0.05 * np.abs(mu).max())


# ------------------------------------------------------------- feature matching
@settings(max_examples=10, deadline=None)
@given(case=mdp_cases(min_states=3, max_states=10, min_actions=2, max_actions=3, max_gamma=0.9),
       seed=st.integers(0, 2**16))
def test_feature_matching_recovers_a_soft_optimal_expert(case, seed):
    """mu_E of a soft-optimal policy: the learned policy equals it (the MCE policy is unique)."""
    rng = np.random.default_rng(seed)
    mdp = case.mdp
    theta_true = rng.normal(size=mdp.n_features)
    expert = irl_lab.soft_value_iteration(mdp, theta=theta_true)
    mu_e = irl_lab.feature_expectations(mdp, expert.policy, normalize=True)
    res = irl_lab.maxent_irl(mdp, mu_e, tol=1e-9, max_iter=2000, normalize=True)
    assert res.gap <= 1e-7 or res.stop_reason.startswith("lbfgs")
    assert np.linalg.norm(res.mu - mu_e) <= 1e-6
    # The policies agree where the expert's state visitation is non-negligible.
    d = irl_lab.state_occupancy(mdp, expert.policy, normalize=True)
    diff = np.abs(res.policy - expert.policy).max(axis=1)
    assert np.all(diff[d > 1e-3] <= 1e-3)
    # Its own mu, evaluated independently, is the reported one.
    assert np.allclose(irl_lab.feature_expectations(mdp, res.policy, normalize=True), res.mu, atol=1e-10)


def test_maxent_on_a_gridworld_matches_and_records_history():
    w = irl_lab.worlds.abbeel_ng(size=16, macro=4, rng=np.random.default_rng(3))
    mdp = w.mdp
    expert = irl_lab.soft_value_iteration(mdp, theta=30 * w.theta)
    mu_e = irl_lab.feature_expectations(mdp, expert.policy, normalize=True)
    res = irl_lab.maxent_irl(mdp, mu_e, tol=1e-6, normalize=True)
    assert res.stop_reason == "feature match"
    assert res.gap <= 1e-6
    h = res.history
    assert len(h.objective) == len(h.gap) == len(h) == res.n_iter >= 2
    assert res.objective == h.objective[-1] and res.gap == h.gap[-1]
    # Objective history: the final value is the best, and the start (theta = 0) is the
    # uniform policy's, whose normalised dual is -log A (its soft value is log A / (1 - gamma)).
    assert h.objective[-1] >= h.objective.max() - 1e-12
    assert np.isclose(h.objective[0], -np.log(mdp.n_actions))
    assert res.log_likelihood is None and np.all(np.isnan(h.log_likelihood))
    assert np.isclose(h.gap[0], np.linalg.norm(mu_e - irl_lab.feature_expectations(
        mdp, np.full((mdp.n_states, mdp.n_actions), 1 / mdp.n_actions), normalize=True)))
    assert res.planning_time > 0
    # The policy is the expert's where the dual sees it: in states visited at least a tenth as
    # often as under the uniform start (a gap of 1e-6 leaves rarely visited states looser).
    seen = irl_lab.state_occupancy(mdp, expert.policy, normalize=True) * mdp.n_states > 0.1
    assert np.allclose(res.policy[seen], expert.policy[seen], atol=2e-3)
    assert np.allclose(res.policy, expert.policy, atol=1e-2)


def test_maxent_l2_stationarity_and_trajectories(rng):
    w = irl_lab.worlds.abbeel_ng(size=16, macro=8, rng=np.random.default_rng(5))
    mdp = w.mdp
    pi = irl_lab.optimal_policy(mdp, theta=w.theta)
    tr = irl_lab.sample_trajectories(mdp, pi, 10, 60, rng)
    res = irl_lab.maxent_irl(mdp, tr, l2=0.01, tol=1e-6, normalize=True)
    assert res.stop_reason == "gradient"
    # Stationarity of the penalised dual: mu_E - mu = l2 theta.
    assert np.allclose(res.mu_expert - res.mu, 0.01 * res.theta, atol=1e-6)
    mu_hat = irl_lab.empirical_feature_expectations(mdp, tr, normalize=True)
    assert np.allclose(res.mu_expert, mu_hat)
    # The log-likelihood history is recorded, from the uniform policy on.
    assert len(res.history.log_likelihood) == len(res.history.objective)
    disc = mdp.gamma ** np.arange(tr.horizon)
    assert np.isclose(res.history.log_likelihood[0], disc.sum() * np.log(1 / mdp.n_actions))
    # The likelihood of the data: a direct computation from the returned policy.
    ll = np.mean([(disc * np.log(res.policy[s, a])).sum() for s, a in tr])
    assert isinstance(res.log_likelihood, float) and res.log_likelihood == res.history.log_likelihood[-1]
    assert np.isclose(res.log_likelihood, ll)


def test_maxent_finite_horizon():
    case = random_mdp_case(np.random.default_rng(7), 6, 3, n_features=2, gamma=0.9)
    mdp = case.mdp
    H = 8
    theta_true = np.array([1.0, -1.0])
    fin = irl_lab.soft_value_iteration_finite(mdp, H, theta=theta_true, discount=1.0)
    # The recursion against a plain loop.
    T = case.transitions
    R = np.broadcast_to((case.features @ theta_true)[:, None], (6, 3))
    V = np.zeros(6)
    for t in range(H - 1, -1, -1):
        Q = R + np.einsum("sat,t->sa", T, V)
        V = logsumexp(Q, axis=1)
        assert np.allclose(fin.values_by_step[t], V)
    mu_e = fin.feature_expectations(mdp) / H
    res = irl_lab.maxent_irl(mdp, mu_e, horizon=H, discount=1.0, tol=1e-9, max_iter=2000, normalize=True)
    assert np.linalg.norm(res.mu - mu_e) <= 1e-7
    assert res.policy.shape == (H, 6, 3)
    # values and q_values keep the vocabulary's shapes: those of step 0.
    sol = irl_lab.soft_value_iteration_finite(mdp, H, theta=res.theta, discount=1.0)
    np.testing.assert_allclose(res.values, sol.values_by_step[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.q_values, sol.q_values_by_step[0], rtol=0, atol=1e-12)
    d = fin.state_visitation(mdp)
    for t in range(H):
        seen = d[t] > 1e-3
        assert np.allclose(res.policy[t][seen], fin.policy[t][seen], atol=1e-3)
    with pytest.raises(ValueError, match="discount"):
        irl_lab.maxent_irl(mdp, mu_e, discount=1.0)


def test_maxent_bad_input():
    case = random_mdp_case(np.random.default_rng(0), 4, 2, n_features=3)
    with pytest.raises(ValueError, match="mu_expert"):
        irl_lab.maxent_irl(case.mdp, np.ones(2))
    with pytest.raises(ValueError, match="mu_expert"):
        irl_lab.maxent_irl(case.mdp, np.array([0.1, np.nan, 0.2]))
    with pytest.raises(ValueError, match="l2"):
        irl_lab.maxent_irl(case.mdp, np.ones(3) / 3, l2=-1)
    with pytest.raises(ValueError, match="trajectory 0"):
        irl_lab.maxent_irl(case.mdp, [(np.array([0, 9]), np.array([0, 1]))])
    with pytest.raises(ValueError, match="initial_theta"):
        irl_lab.maxent_irl(case.mdp, np.ones(3) / 3, initial_theta=np.ones(4))


def test_finite_horizon_tends_to_the_discounted_fixed_point():
    case = random_mdp_case(np.random.default_rng(9), 7, 3, n_features=2, gamma=0.8)
    theta = np.array([0.7, -1.2])
    inf = irl_lab.soft_value_iteration(case.mdp, theta=theta)
    H = 200  # 0.8^200 ~ 4e-20: the truncation is below round-off
    fin = irl_lab.soft_value_iteration_finite(case.mdp, H, theta=theta)
    assert np.allclose(fin.values_by_step[0], inf.values, atol=1e-9)
    assert np.allclose(fin.policy[0], inf.policy, atol=1e-9)
    # And the finite-horizon feature expectations tend to the discounted ones.
    mu_inf = irl_lab.feature_expectations(case.mdp, inf.policy)
    assert np.allclose(fin.feature_expectations(case.mdp), mu_inf, atol=1e-6)


def test_refinement_through_a_nearby_factorisation_is_exact_and_knows_when_to_stop():
    """MaxEnt's cheap solves (PolicyEvaluator(strategy="nearby"): refinement with a nearby policy's
    LU) against fresh LUs, certified, and a fresh LU when the base is too far."""
    from irl_lab.planning import PolicyEvaluator

    rng = np.random.default_rng(4)
    case = random_mdp_case(rng, 30, 3, gamma=0.95, density=0.2)
    mdp = case.mdp
    pi = rng.dirichlet(np.ones(3), size=30)
    near = 0.99 * pi + 0.01 * rng.dirichlet(np.ones(3), size=30)
    base = PolicyEvaluator(mdp, pi)
    exact = PolicyEvaluator(mdp, near)
    b = rng.normal(size=30)
    ev = PolicyEvaluator(mdp, near, base=base, strategy="nearby")
    assert ev.method == "nearby" and not ev.has_factorization and ev.n_factorizations == 0
    x = ev.solve(b)
    assert np.allclose(x, exact.solve(b), rtol=0, atol=1e-12 * np.abs(x).max())
    assert ev.n_factorizations == 0 and ev.n_base_solves >= 2
    assert ev.solve_error_bound <= 1e-12 * np.abs(b).max() / (1 - mdp.gamma) ** 2
    xt = ev.solve(b, transpose=True)
    assert np.allclose(xt, exact.solve(b, transpose=True), rtol=0, atol=1e-12 * np.abs(xt).max())
    assert np.allclose(ev.state_occupancy(), exact.state_occupancy(), atol=1e-12)
    # It stands in for a PolicyEvaluator in the occupancy functions.
    assert np.allclose(irl_lab.feature_expectations(mdp, near, evaluator=ev),
                       irl_lab.feature_expectations(mdp, near), atol=1e-11)
    assert ev.n_factorizations == 0
    # A far policy: refinement does not contract, so the evaluator factorises its own matrix
    # instead of returning junk.
    far = np.eye(3)[rng.integers(0, 3, 30)]
    fev = PolicyEvaluator(mdp, near, base=PolicyEvaluator(mdp, far), strategy="nearby")
    np.testing.assert_allclose(fev.solve(b), exact.solve(b), rtol=0, atol=1e-12 * np.abs(x).max())
    assert fev.n_factorizations == 1 and fev.has_factorization and fev.method == "lu"


def test_soft_planning_evaluator_is_a_policy_evaluator_of_the_returned_policy():
    """SoftPlanningResult.evaluator is a real PolicyEvaluator (certificates included) of the
    returned soft policy, solving through the last Newton LU; maxent.py reads no private LU."""
    import inspect

    import irl_lab.maxent as maxent
    from irl_lab.planning import PolicyEvaluator

    case = random_mdp_case(np.random.default_rng(8), 25, 3, n_features=3, gamma=0.9)
    sol = irl_lab.soft_value_iteration(case.mdp, theta=np.array([1.0, -0.5, 2.0]))
    ev = sol.evaluator
    assert isinstance(ev, PolicyEvaluator) and ev.method == "nearby"
    np.testing.assert_allclose(ev.stochastic_policy(), sol.policy)
    d = ev.state_occupancy()
    np.testing.assert_allclose(d, PolicyEvaluator(case.mdp, sol.policy).state_occupancy(), rtol=0, atol=1e-12)
    assert ev.occupancy_error_bound <= 1e-11 and ev.n_factorizations == 0
    src = inspect.getsource(maxent)
    assert "._lu" not in src and "_NearbyEvaluator" not in src and "def _refine" not in src


def _finite_backup_loop(mdp, H, R, tau, g):
    """The textbook backward recursion, one step at a time with scipy's logsumexp (the reference)."""
    S, A = mdp.n_states, mdp.n_actions
    V = np.zeros((H + 1, S))
    pi = np.zeros((H, S, A))
    T = mdp.P.toarray().reshape(S, A, S)
    for t in range(H - 1, -1, -1):
        q = R + g * T @ V[t + 1]
        V[t] = tau * logsumexp(q / tau, axis=1)
        pi[t] = np.exp((q - V[t][:, None]) / tau)
    D = np.zeros((H, S))
    D[0] = mdp.initial
    for t in range(H - 1):
        D[t + 1] = np.einsum("s,sa,sat->t", D[t], pi[t], T)
    return V, pi, D


@settings(max_examples=30, deadline=None)
@given(case=mdp_cases(max_states=8, max_actions=3), H=st.integers(1, 12),
       tau=st.sampled_from([0.05, 1.0, 7.0]), disc=st.sampled_from([None, 1.0, 0.5]))
def test_vectorised_finite_horizon_backup_equals_the_loop(case, H, tau, disc):
    theta = np.linspace(-2.0, 3.0, case.n_features)
    sol = irl_lab.soft_value_iteration_finite(case.mdp, H, theta=theta, temperature=tau, discount=disc)
    g = case.gamma if disc is None else disc
    R = np.broadcast_to((case.mdp.features @ theta)[:, None], (case.n_states, case.n_actions))
    V, pi, D = _finite_backup_loop(case.mdp, H, R, tau, g)
    scale = max(1.0, float(np.abs(V).max()))
    np.testing.assert_allclose(sol.values_by_step, V, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(sol.policy, pi, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sol.policy.sum(axis=2), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.state_visitation(case.mdp), D, rtol=0, atol=1e-12)
    disc_w = g ** np.arange(H)
    np.testing.assert_allclose(sol.feature_expectations(case.mdp), case.mdp.features.T @ (disc_w @ D),
                               rtol=0, atol=1e-10 * max(1.0, float(np.abs(case.mdp.features).max())) * H)


@settings(max_examples=30, deadline=None)
@given(case=mdp_cases(max_states=8, max_actions=3), H=st.integers(1, 12),
       tau=st.sampled_from([0.05, 1.0, 7.0]), disc=st.sampled_from([None, 1.0, 0.5]),
       reward_kind=st.sampled_from(["state", "state-action"]))
def test_maxents_lean_finite_plan_is_the_public_recursion_and_the_loop(case, H, tau, disc, reward_kind):
    # maxent_irl's inner loop (issue 19) keeps pi_t unnormalised and no Q_t; it must give the
    # public recursion's policy, step-0 values and feature expectations, and the loop's occupancy.
    from irl_lab.maxent import _finite_occupancy, _finite_plan

    g = case.gamma if disc is None else disc
    S, A = case.n_states, case.n_actions
    if reward_kind == "state":
        R = np.broadcast_to((case.mdp.features @ np.linspace(-2.0, 3.0, case.n_features))[:, None], (S, A))
    else:
        R = np.sin(np.arange(S * A, dtype=float)).reshape(S, A) * 4.0
    sol = irl_lab.soft_value_iteration_finite(case.mdp, H, reward=np.array(R), temperature=tau, discount=g)
    plan = _finite_plan(case.mdp, np.array(R), H, tau, g)
    scale = max(1.0, float(np.abs(sol.values_by_step).max()))
    np.testing.assert_allclose(plan.values, sol.values_by_step[0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(plan.q_values, sol.q_values_by_step[0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(plan.policy, sol.policy, rtol=0, atol=1e-12)
    t, s_, a = np.arange(H) % H, np.arange(H) % S, np.arange(H) % A
    np.testing.assert_allclose(plan.log_prob(t, s_, a), np.log(sol.policy[t, s_, a]), rtol=1e-10, atol=1e-12)
    _, _, D = _finite_backup_loop(case.mdp, H, np.array(R), tau, g)
    np.testing.assert_allclose(_finite_occupancy(case.mdp, plan, g), (g ** np.arange(H)) @ D, rtol=0, atol=1e-12 * H)


# ------------------------------------------------- Newton on the dual (issue 19)
def _objective_history(res) -> np.ndarray:
    """The objective at every recorded point: ``res.history.objective`` where the result has a
    history table, else the list ``res.objective`` (the two layouts of MaxEntResult)."""
    hist = getattr(getattr(res, "history", None), "objective", None)
    return np.asarray(res.objective if hist is None else hist, dtype=float)


@settings(max_examples=15, deadline=None)
@given(case=mdp_cases(min_actions=2, max_gamma=0.9), seed=st.integers(0, 2**16),
       tau=st.sampled_from([0.5, 1.0, 2.0]), normalize=st.booleans())
def test_dual_hessian_matches_finite_differences_of_the_gradient(case, seed, tau, normalize):
    """-nabla^2 g from the Fisher information (products of two solves) against central differences
    of the exact gradient; Psi v against the change of the soft values."""
    from irl_lab.maxent import _DualHessian, _dual_parts

    rng = np.random.default_rng(seed)
    mdp = case.mdp
    k = mdp.n_features
    mu_e = irl_lab.feature_expectations(mdp, rng.integers(0, case.n_actions, case.n_states), normalize=normalize)
    theta = rng.normal(size=k)
    c = (1 - case.gamma) if normalize else 1.0
    _, _, sol, _, d = _dual_parts(mdp, theta, mu_e, tau, normalize)
    hess = _DualHessian(mdp, tau, c)
    hess.setup(sol, d)
    H = hess.dense()
    h = 1e-5
    fd = np.array([
        (irl_lab.maxent_gradient(theta - h * e, mdp, mu_e, temperature=tau, normalize=normalize)
         - irl_lab.maxent_gradient(theta + h * e, mdp, mu_e, temperature=tau, normalize=normalize)) / (2 * h)
        for e in np.eye(k)
    ])
    np.testing.assert_allclose(H, fd, rtol=0, atol=1e-6 * (1 + np.abs(fd).max()))
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * (1 + np.abs(H).max()))
    assert np.linalg.eigvalsh(H).min() >= -1e-10 * (1 + np.abs(H).max())  # concave dual
    # Psi = (I - gamma P_pi)^{-1} Phi, the first-order change of the soft values.
    Phi = np.asarray(mdp.features)
    v = rng.normal(size=k)
    Jv, psi_v = hess.matvec(v)
    np.testing.assert_allclose(Jv, H @ v, rtol=0, atol=1e-10 * (1 + np.abs(H).max() * np.abs(v).sum()))
    exact = irl_lab.planning.PolicyEvaluator(mdp, sol.policy)
    np.testing.assert_allclose(psi_v, exact.solve(Phi @ v), rtol=0, atol=1e-10 * (1 + np.abs(psi_v).max()))
    dV = (irl_lab.soft_value_iteration(mdp, theta=theta + h * v, temperature=tau, tol=1e-12).values
          - irl_lab.soft_value_iteration(mdp, theta=theta - h * v, temperature=tau, tol=1e-12).values) / (2 * h)
    np.testing.assert_allclose(psi_v, dV, rtol=0, atol=1e-5 * (1 + np.abs(dV).max()))


@settings(max_examples=10, deadline=None)
@given(case=mdp_cases(min_states=3, max_states=10, min_actions=2, max_actions=3, max_gamma=0.9),
       seed=st.integers(0, 2**16), l2=st.sampled_from([0.0, 0.05]))
def test_newton_and_lbfgs_reach_the_same_maximiser(case, seed, l2):
    """The trust-region Newton path (default) and L-BFGS end at the same policy and mu (the
    maximum causal entropy policy is unique; theta is, up to the dual's flat directions)."""
    rng = np.random.default_rng(seed)
    mdp = case.mdp
    expert = irl_lab.soft_value_iteration(mdp, theta=rng.normal(size=mdp.n_features))
    mu_e = irl_lab.feature_expectations(mdp, expert.policy, normalize=True)
    nt = irl_lab.maxent_irl(mdp, mu_e, l2=l2, tol=1e-10, max_iter=500, normalize=True)
    lb = irl_lab.maxent_irl(mdp, mu_e, l2=l2, tol=1e-10, max_iter=3000, normalize=True, method="lbfgs")
    want = "gradient" if l2 > 0 else "feature match"
    assert nt.stop_reason == want, nt.stop_reason
    if lb.stop_reason != want:  # L-BFGS's line search can stall at round-off first
        assert lb.stop_reason.startswith("lbfgs")
        assert np.linalg.norm(mu_e - lb.mu - l2 * lb.theta) <= 1e-7
    np.testing.assert_allclose(nt.mu, lb.mu, rtol=0, atol=1e-6)
    # The policies agree where the dual sees them: in states the expert visits.
    seen = irl_lab.state_occupancy(mdp, expert.policy, normalize=True) > 1e-3
    np.testing.assert_allclose(nt.policy[seen], lb.policy[seen], rtol=0, atol=1e-5)
    f_nt, f_lb = _objective_history(nt), _objective_history(lb)
    assert abs(f_nt[-1] - f_lb[-1]) <= 1e-9 * (1 + abs(f_lb[-1]))
    # Newton's accepted iterates increase the objective; its policy is that of its theta.
    assert np.all(np.diff(f_nt) >= -1e-12 * (1 + np.abs(f_nt).max()))
    np.testing.assert_allclose(irl_lab.soft_value_iteration(mdp, theta=nt.theta).policy, nt.policy, atol=1e-9)
    if l2 > 0:  # stationarity of the penalised dual: mu_E - mu = l2 theta
        np.testing.assert_allclose(mu_e - nt.mu, l2 * nt.theta, rtol=0, atol=1e-9)
    # Fewer soft plans than L-BFGS (the point of the Hessian), allowing a little slack on tiny MDPs.
    assert nt.n_evaluations <= lb.n_evaluations + 5


def test_newton_needs_few_plans_on_a_gridworld_and_restores_blas_threads():
    from threadpoolctl import threadpool_info

    w = irl_lab.worlds.abbeel_ng(size=16, macro=4, rng=np.random.default_rng(3))
    mdp = w.mdp
    expert = irl_lab.soft_value_iteration(mdp, theta=30 * w.theta)
    mu_e = irl_lab.feature_expectations(mdp, expert.policy, normalize=True)
    before = [i["num_threads"] for i in threadpool_info()]
    nt = irl_lab.maxent_irl(mdp, mu_e, tol=1e-8, normalize=True)
    lb = irl_lab.maxent_irl(mdp, mu_e, tol=1e-8, normalize=True, method="lbfgs")
    assert [i["num_threads"] for i in threadpool_info()] == before
    assert nt.stop_reason == lb.stop_reason == "feature match"
    assert nt.n_evaluations < lb.n_evaluations / 2
    seen = irl_lab.state_occupancy(mdp, expert.policy, normalize=True) > 1e-3
    np.testing.assert_allclose(nt.policy[seen], lb.policy[seen], rtol=0, atol=1e-5)


def test_maxent_method_bad_input():
    case = random_mdp_case(np.random.default_rng(0), 4, 2, n_features=3)
    mu = np.ones(3) / 3
    with pytest.raises(ValueError, match="method"):
        irl_lab.maxent_irl(case.mdp, mu, method="bfgs")
    with pytest.raises(ValueError, match="method='newton'"):
        irl_lab.maxent_irl(case.mdp, mu, method="newton", horizon=5)


def test_a_deterministic_experts_mu_is_made_well_posed_by_l2():
    # maxent_irl's docstring: the exact mu of a hard-optimal expert lies on the boundary of the
    # achievable set (no finite theta matches it); l2 > 0 restores a maximiser that both ascents reach.
    from irl_lab.worlds import abbeel_ng

    w = abbeel_ng(size=32, macro=8, rng=np.random.default_rng(0))
    mu_e = irl_lab.feature_expectations(w.mdp, irl_lab.policy_iteration(w.mdp, theta=w.theta).policy)
    fits = [irl_lab.maxent_irl(w.mdp, mu_e, l2=1e-3, method=m) for m in ("newton", "lbfgs")]
    for fit in fits:
        assert fit.stop_reason == "gradient" and fit.n_evaluations <= 60
        assert np.isfinite(fit.theta).all() and np.abs(fit.theta).max() < 1e3
    np.testing.assert_allclose(fits[0].mu, fits[1].mu, rtol=0, atol=1e-3 * np.abs(mu_e).max())
