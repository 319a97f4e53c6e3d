"""Tests of irl_lab.demos: sampling trajectories and empirical feature expectations (eq. 8).

The statistical tests use fixed seeds and tolerances DERIVED from
concentration bounds or exact sampling distributions at a stated failure
probability (1e-6), never tuned to the observed error; each docstring gives
the derivation. Every such test also asserts it has power: a wrong target
(another policy's mu, or a rate other than 1/sqrt(n)) lies outside its band.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import (
    MDP,
    Trajectories,
    empirical_feature_expectations,
    feature_expectations,
    optimal_policy,
    sample_trajectories,
)
from tests.reference import horizon_for, power_series_occupancy
from tests.strategies import mdp_cases, policies, random_mdp_case, random_stochastic_policy

DELTA = 1e-6  # failure probability of every statistical test in this module


def _hoeffding_mu_tolerance(features: np.ndarray, gamma: float, horizon: int, n: int, delta: float) -> np.ndarray:
    r"""Per-feature tolerance for |mu_hat_j - mu_j| holding with probability >= 1 - delta.

    Derivation. Rollout i gives X_ij = sum_{t<H} gamma^t phi_j(s_t^i). Each term
    lies in [m_j, M_j] (m_j = min_s phi_j(s), M_j = max_s phi_j(s)), so X_ij lies
    in an interval of width w_j = c_H (M_j - m_j), c_H = (1 - gamma^H)/(1 - gamma).
    The rollouts are i.i.d., so Hoeffding gives
    P(|mean_i X_ij - E X_j| >= eps) <= 2 exp(-2 n eps^2 / w_j^2); a union bound over
    the k features at delta/k each gives eps_j = w_j sqrt(ln(2k/delta) / (2n)).
    Truncation at H drops sum_{t>=H} gamma^t E phi_j(s_t), which is at most
    b_j = gamma^H max_s |phi_j(s)| / (1 - gamma) in size. Tolerance: eps_j + b_j.
    """
    k = features.shape[1]
    c_H = (1 - gamma**horizon) / (1 - gamma)
    width = c_H * (features.max(axis=0) - features.min(axis=0))
    eps = width * np.sqrt(np.log(2 * k / delta) / (2 * n))
    bias = gamma**horizon * np.abs(features).max(axis=0) / (1 - gamma)
    return eps + bias


MC_CASES = [
    # (seed, S, A, k, gamma, feature kind, policy kind)
    (11, 8, 3, 3, 0.9, "gaussian", "stochastic"),
    (12, 6, 2, 4, 0.8, "indicator", "optimal"),
    (13, 12, 4, 2, 0.5, "binary", "stochastic"),
    (14, 5, 3, 3, 0.0, "gaussian", "stochastic"),
]


@pytest.mark.parametrize("seed, S, A, k, gamma, kind, policy_kind", MC_CASES)
def test_monte_carlo_mu_matches_exact_mu_within_hoeffding_bound(seed, S, A, k, gamma, kind, policy_kind):
    """mean of n discounted rollouts = mu(pi) from eta, within the Hoeffding
    tolerance of :func:`_hoeffding_mu_tolerance` (n = 20000, delta = 1e-6).

    Power check: the same estimate is NOT within that tolerance of mu for a
    clearly different policy (or, at gamma = 0, initial distribution), so a
    sampler following the wrong policy or dynamics would fail here.
    """
    rng = np.random.default_rng(seed)
    case = random_mdp_case(rng, S, A, k, gamma, density=0.4, feature_kind=kind, n_absorbing=1)
    mdp = case.mdp
    theta = rng.normal(size=k)
    if policy_kind == "optimal":
        pi, other = optimal_policy(mdp, theta=theta), optimal_policy(mdp, theta=-theta)
    else:
        pi, other = random_stochastic_policy(rng, S, A), random_stochastic_policy(rng, S, A)
    n = 20000
    # Horizon so the truncation bias is small next to the Hoeffding term.
    H = horizon_for(gamma, 1e-3) if gamma > 0 else 1
    traj = sample_trajectories(mdp, pi, n, H, np.random.default_rng(seed + 1000))
    mu_hat = empirical_feature_expectations(mdp, traj)
    mu = feature_expectations(mdp, pi)
    tol = _hoeffding_mu_tolerance(case.features, gamma, H, n, DELTA)
    assert np.all(np.abs(mu_hat - mu) <= tol), (mu_hat, mu, tol)
    # Normalised scale: the same bound times (1 - gamma).
    mu_hat_n = empirical_feature_expectations(mdp, traj, normalize=True)
    np.testing.assert_allclose(mu_hat_n, (1 - gamma) * mu_hat, rtol=1e-14, atol=1e-15)
    assert np.all(np.abs(mu_hat_n - feature_expectations(mdp, pi, normalize=True)) <= (1 - gamma) * tol)
    # Power: another policy's mu is outside the band (with gamma = 0, mu = Phi^T p0
    # whatever the policy, so the wrong target is the mu of another p0 instead).
    if gamma > 0:
        mu_other = feature_expectations(mdp, other)
    else:
        mu_other = feature_expectations(MDP(case.transitions, case.features, gamma, np.ones(S) / S), pi)
    assert np.any(np.abs(mu_hat - mu_other) > tol), "test has no power against a wrong policy"


@pytest.mark.slow
def test_monte_carlo_error_shrinks_like_one_over_sqrt_n():
    r"""RMS error at n and at 16 n differ by a factor of 4, within a derived band.

    Set-up: Y_i = theta . sum_{t<H} gamma^t phi(s_t^i) for i.i.d. rollouts, with
    exact mean m_H = theta . Phi^T d_H, where d_H is the truncated power series
    (computed independently, so there is no truncation bias). For each of R
    disjoint groups of n rollouts, e_r = theta . mu_hat_r - m_H, and
    MS(n) = (1/R) sum_r e_r^2.

    Derivation of the band. By the CLT e_r ~ N(0, sigma^2 / n), so
    R MS(n) / (sigma^2 / n) ~ chi^2_R, independently for the two group sizes
    (disjoint rollouts). Hence MS(n) / MS(16 n) = 16 F with F ~ F(R, R), and
    rho = RMS(n) / RMS(16 n) = 4 sqrt(F). With probability 1 - delta,
    rho lies in [4 sqrt(F_{delta/2}), 4 sqrt(F_{1 - delta/2})]; for R = 100 and
    delta = 1e-6 that is about [2.43, 6.60]. The normal approximation is good
    here: n >= 64 averages of bounded variables, and non-normality only changes
    Var(e^2) by a relative O(kurtosis / n), small next to this band.

    Power: a 1/n rate (rho = 16) or no convergence (rho = 1) falls outside it.
    """
    rng = np.random.default_rng(2024)
    case = random_mdp_case(rng, 7, 3, 3, 0.8, density=0.5, feature_kind="gaussian")
    mdp = case.mdp
    pi = random_stochastic_policy(rng, 7, 3)
    theta = rng.normal(size=3)
    H = 30
    d_H = power_series_occupancy(case.transitions, pi, case.initial, case.gamma, H).sum(axis=1)
    m_H = float(theta @ (case.features.T @ d_H))
    R, n0 = 100, 64
    traj = sample_trajectories(mdp, pi, R * 17 * n0, H, np.random.default_rng(99))

    def ms(start: int, size: int) -> float:
        errs = []
        for r in range(R):
            sl = slice(start + r * size, start + (r + 1) * size)
            mu_hat = empirical_feature_expectations(mdp, Trajectories(traj.states[sl], traj.actions[sl]))
            errs.append(float(theta @ mu_hat) - m_H)
        return float(np.mean(np.square(errs)))

    rho = np.sqrt(ms(0, n0) / ms(R * n0, 16 * n0))
    lo = 4 * np.sqrt(scipy.stats.f.ppf(DELTA / 2, R, R))
    hi = 4 * np.sqrt(scipy.stats.f.ppf(1 - DELTA / 2, R, R))
    assert 2.3 < lo < hi < 7.0  # the band is the one stated in the docstring
    assert lo <= rho <= hi, (rho, lo, hi)
    assert not (lo <= 1.0 <= hi) and not (lo <= 16.0 <= hi)


# ------------------------------------------------------------ sampler structure
@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(), n=st.integers(1, 20), horizon=st.integers(1, 15))
def test_trajectories_are_well_formed_and_feasible(data, case, n, horizon):
    """Shapes and dtypes, and every sampled step has positive probability under p0, pi and P."""
    pi = data.draw(policies(case.n_states, case.n_actions), label="policy")
    seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
    traj = sample_trajectories(case.mdp, pi, n, horizon, np.random.default_rng(seed))
    assert isinstance(traj, Trajectories)
    assert traj.states.shape == traj.actions.shape == (n, horizon)
    assert traj.states.dtype.kind == traj.actions.dtype.kind == "i"
    assert len(traj) == n and traj.horizon == horizon
    assert len(list(traj)) == n
    s, a = traj.states, traj.actions
    assert np.all(case.initial[s[:, 0]] > 0)
    pi_sa = np.eye(case.n_actions)[pi] if pi.ndim == 1 else pi
    assert np.all(pi_sa[s, a] > 0)
    if pi.ndim == 1:
        np.testing.assert_array_equal(a, pi[s])
    assert np.all(case.transitions[s[:, :-1], a[:, :-1], s[:, 1:]] > 0)
    # Same seed, same trajectories.
    again = sample_trajectories(case.mdp, pi, n, horizon, np.random.default_rng(seed))
    np.testing.assert_array_equal(again.states, s)
    np.testing.assert_array_equal(again.actions, a)


def test_sampling_is_deterministic_given_the_seed_and_only_the_seed():
    case = random_mdp_case(np.random.default_rng(3), 9, 3, 2, 0.9, density=0.5)
    pi = random_stochastic_policy(np.random.default_rng(4), 9, 3)
    t1 = sample_trajectories(case.mdp, pi, 200, 30, np.random.default_rng(123))
    t2 = sample_trajectories(case.mdp, pi, 200, 30, np.random.default_rng(123))
    np.testing.assert_array_equal(t1.states, t2.states)
    np.testing.assert_array_equal(t1.actions, t2.actions)
    t3 = sample_trajectories(case.mdp, pi, 200, 30, np.random.default_rng(124))
    assert not np.array_equal(t1.states, t3.states)
    # One generator used twice advances: the two batches differ.
    g = np.random.default_rng(123)
    a, b = sample_trajectories(case.mdp, pi, 200, 30, g), sample_trajectories(case.mdp, pi, 200, 30, g)
    np.testing.assert_array_equal(a.states, t1.states)
    assert not np.array_equal(a.states, b.states)
    # No hidden global state: seeding numpy's legacy global RNG changes nothing.
    np.random.seed(0)
    t4 = sample_trajectories(case.mdp, pi, 200, 30, np.random.default_rng(123))
    np.testing.assert_array_equal(t4.states, t1.states)


def _pooled_chi_square(counts: np.ndarray, probs: np.ndarray, min_expected: float = 5.0):
    """Pearson chi-square over rows with all expected support counts >= min_expected.

    counts, probs: (m, K). Returns (statistic, degrees of freedom, rows used).
    """
    stat, df, used = 0.0, 0, 0
    for c, p in zip(counts, probs):
        N = c.sum()
        support = p > 0
        if N == 0 or support.sum() < 2 or np.min(N * p[support]) < min_expected:
            continue
        e = N * p[support]
        stat += float(np.sum((c[support] - e) ** 2 / e))
        df += int(support.sum()) - 1
        used += 1
    return stat, df, used


def test_initial_states_are_distributed_as_p0():
    """s_0 ~ p0. Two checks at delta = 1e-6: (a) Hoeffding per state,
    |freq(s) - p0(s)| <= sqrt(ln(2S/delta) / (2n)) (union bound over S states);
    (b) Pearson chi-square on the support, p-value >= delta. States with
    p0 = 0 never occur (an exact check)."""
    S, A, n = 10, 2, 40000
    p0 = np.array([0.4, 0.0, 0.2, 0.15, 0.0, 0.1, 0.05, 0.05, 0.05, 0.0])
    case = random_mdp_case(np.random.default_rng(8), S, A, 2, 0.9, density=0.3)
    mdp = MDP(case.transitions, case.features, 0.9, p0)
    traj = sample_trajectories(mdp, np.zeros(S, int), n, 1, np.random.default_rng(31))
    counts = np.bincount(traj.states[:, 0], minlength=S)
    assert np.all(counts[p0 == 0] == 0)
    tol = np.sqrt(np.log(2 * S / DELTA) / (2 * n))
    assert np.all(np.abs(counts / n - p0) <= tol)
    stat, df, used = _pooled_chi_square(counts[None], p0[None])
    assert used == 1 and df == 6
    assert scipy.stats.chi2.sf(stat, df) >= DELTA
    # Power: a wrong p0 (uniform on the support) is rejected by both checks.
    wrong = (p0 > 0) / (p0 > 0).sum()
    assert np.any(np.abs(counts / n - wrong) > tol)
    assert scipy.stats.chi2.sf(_pooled_chi_square(counts[None], wrong[None])[0], df) < DELTA


@pytest.mark.parametrize("density", [0.3, 1.0], ids=["sparse rows", "full rows"])
def test_steps_follow_the_policy_and_the_transitions(density):
    """a_t ~ pi(.|s_t) and s_{t+1} ~ P(.|s_t, a_t).

    Given that (s, a) is visited N_sa times, its successive next states are
    i.i.d. draws from P(.|s, a) (each step uses fresh uniforms), so with a union
    bound over all S*A*S cells, |freq - P| <= sqrt(ln(2 S A S / delta) / (2 N_sa))
    holds for every cell with probability >= 1 - delta (Hoeffding, conditionally
    on the counts). The same holds for actions given states. A pooled Pearson
    chi-square over rows with expected counts >= 5 must have p-value >= delta.
    Impossible next states and actions never occur (exact). Full rows (8 Dirichlet
    probabilities each) give many small cells, where the chi-square test is most
    sensitive to a sampler that misplaces a little mass.
    """
    S, A = 8, 3
    case = random_mdp_case(np.random.default_rng(21), S, A, 2, 0.9, density=density, n_absorbing=0)
    T = case.transitions
    pi = random_stochastic_policy(np.random.default_rng(22), S, A, zero_fraction=0.2)
    traj = sample_trajectories(case.mdp, pi, 5000, 25, np.random.default_rng(23))
    s, a = traj.states, traj.actions
    # Actions given states.
    act_counts = np.zeros((S, A))
    np.add.at(act_counts, (s.ravel(), a.ravel()), 1)
    assert np.all(act_counts[pi == 0] == 0)
    N_s = act_counts.sum(axis=1)
    visited = N_s > 0
    tol_a = np.sqrt(np.log(2 * S * A / DELTA) / (2 * N_s[visited]))[:, None]
    assert np.all(np.abs(act_counts[visited] / N_s[visited, None] - pi[visited]) <= tol_a)
    # Next states given state-action pairs.
    nxt = np.zeros((S, A, S))
    np.add.at(nxt, (s[:, :-1].ravel(), a[:, :-1].ravel(), s[:, 1:].ravel()), 1)
    assert np.all(nxt[T == 0] == 0)
    N_sa = nxt.sum(axis=2)
    seen = N_sa > 0
    assert seen.sum() >= 0.8 * S * A  # most pairs visited, so the test covers P
    freq = nxt[seen] / N_sa[seen][:, None]
    tol_t = np.sqrt(np.log(2 * S * A * S / DELTA) / (2 * N_sa[seen]))[:, None]
    assert np.all(np.abs(freq - T[seen]) <= tol_t)
    stat, df, used = _pooled_chi_square(nxt.reshape(S * A, S), T.reshape(S * A, S))
    assert used >= 10
    assert scipy.stats.chi2.sf(stat, df) >= DELTA
    stat_a, df_a, _ = _pooled_chi_square(act_counts, pi)
    assert scipy.stats.chi2.sf(stat_a, df_a) >= DELTA
    # Power: the transitions of a different action are rejected.
    T_wrong = np.roll(T, 1, axis=1)
    assert not np.all(np.abs(freq - T_wrong[seen]) <= tol_t)


# --------------------------------------------- empirical feature expectations
def test_empirical_feature_expectations_by_hand():
    """Two trajectories of lengths 3 and 1 with gamma = 1/2:
    mu_hat = ((phi(0) + phi(1)/2 + phi(1)/4) + phi(2)) / 2."""
    T = np.zeros((3, 1, 3))
    T[:, 0, 0] = 1.0
    phi = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, -1.0]])
    mdp = MDP(T, phi, 0.5, np.array([1.0, 0.0, 0.0]))
    expected = ((phi[0] + 0.5 * phi[1] + 0.25 * phi[1]) + phi[2]) / 2
    forms = [
        [(np.array([0, 1, 1]), np.array([0, 0, 0])), (np.array([2]), np.array([0]))],
        [np.array([0, 1, 1]), np.array([2])],
        [[0, 1, 1], [2]],
        [(np.array([0.0, 1.0, 1.0]), np.array([0, 0, 0])), ([2], [0])],
    ]
    for f in forms:
        np.testing.assert_allclose(empirical_feature_expectations(mdp, f), expected, rtol=0, atol=1e-15)
        np.testing.assert_allclose(empirical_feature_expectations(mdp, f, normalize=True), expected / 2,
                                   rtol=0, atol=1e-15)
    # Trajectories of equal length: the batch form equals the list form.
    states = np.array([[0, 1, 2], [2, 2, 0]])
    tr = Trajectories(states, np.zeros_like(states))
    exp2 = ((phi[0] + phi[1] / 2 + phi[2] / 4) + (phi[2] + phi[2] / 2 + phi[0] / 4)) / 2
    np.testing.assert_allclose(empirical_feature_expectations(mdp, tr), exp2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(empirical_feature_expectations(mdp, list(tr)), exp2, rtol=0, atol=1e-15)


@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(), n=st.integers(1, 10), horizon=st.integers(1, 12))
def test_empirical_feature_expectations_match_a_plain_loop(data, case, n, horizon):
    pi = data.draw(policies(case.n_states, case.n_actions), label="policy")
    traj = sample_trajectories(case.mdp, pi, n, horizon, np.random.default_rng(data.draw(st.integers(0, 10**6))))
    expected = np.zeros(case.n_features)
    for i in range(n):
        for t in range(horizon):
            expected += case.gamma**t * case.features[traj.states[i, t]]
    expected /= n
    got = empirical_feature_expectations(case.mdp, traj)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(empirical_feature_expectations(case.mdp, list(traj)), got, rtol=1e-12, atol=1e-12)


# -------------------------------------------------------------------- errors
def _mdp():
    return random_mdp_case(np.random.default_rng(0), 3, 2, 2, 0.9, density=0.5).mdp


@pytest.mark.parametrize("rng", [np.random.RandomState(0), 0, None, np.random, "seed", np.random.PCG64(0)])
def test_sample_trajectories_requires_a_generator(rng):
    with pytest.raises(ValueError, match=r"rng must be a numpy\.random\.Generator"):
        sample_trajectories(_mdp(), np.zeros(3, int), 2, 2, rng)


@pytest.mark.parametrize(
    "n, horizon, pattern",
    [
        (0, 5, r"n must be >= 1, got 0"),
        (-3, 5, r"n must be >= 1, got -3"),
        (2.5, 5, r"n must be an integer"),
        (True, 5, r"n must be an integer"),
        ("3", 5, r"n must be an integer"),
        (3, 0, r"horizon must be >= 1, got 0"),
        (3, -1, r"horizon must be >= 1"),
        (3, 2.0, r"horizon must be an integer"),
    ],
)
def test_sample_trajectories_rejects_bad_sizes(n, horizon, pattern):
    with pytest.raises(ValueError, match=pattern):
        sample_trajectories(_mdp(), np.zeros(3, int), n, horizon, np.random.default_rng(0))


def test_sample_trajectories_accepts_numpy_integers(rng):
    t = sample_trajectories(_mdp(), np.zeros(3, int), np.int64(4), np.int32(3), rng)
    assert t.states.shape == (4, 3) and t.actions.shape == (4, 3)


@pytest.mark.parametrize(
    "trajectories, pattern",
    [
        ([], r"trajectories is empty"),
        ((), r"trajectories is empty"),
        (Trajectories(np.zeros((0, 4), int), np.zeros((0, 4), int)), r"trajectories is empty"),
        (Trajectories(np.zeros((3, 0), int), np.zeros((3, 0), int)), r"trajectories\.states must have shape \(n, horizon\) with horizon >= 1"),
        ([np.array([], dtype=int)], r"trajectory 0 must be a non-empty"),
        ([np.array([0, 1]), np.array([], dtype=int)], r"trajectory 1 must be a non-empty"),
        ([np.array([0, 1, 3])], r"state 3 at step 2 is outside 0\.\.2"),
        ([np.array([0, 1]), np.array([2, -1])], r"state -1 at step 1 is outside 0\.\.2"),
        (Trajectories(np.array([[0, 1], [5, 0]]), np.zeros((2, 2), int)), r"state 5 at step 0 is outside 0\.\.2"),
        (Trajectories(np.array([0, 1, 2]), np.zeros(3, int)), r"trajectories\.states must have shape \(n, horizon\)"),
        ([np.array([0.0, 1.5])], r"integer states"),
        ([np.array([[0, 1], [1, 0]])], r"trajectory 0 must be a non-empty 1-D"),
        (5, r"trajectories must be a Trajectories or a sequence"),
    ],
)
def test_empirical_feature_expectations_rejects_bad_trajectories(trajectories, pattern):
    with pytest.raises(ValueError, match=pattern):
        empirical_feature_expectations(_mdp(), trajectories)


def test_discounted_returns_match_a_plain_loop_and_theta_dot_mu_hat(rng):
    from irl_lab import discounted_returns, empirical_feature_expectations, sample_trajectories

    case = random_mdp_case(rng, 7, 3, n_features=4, gamma=0.8)
    mdp = case.mdp
    pi = random_stochastic_policy(rng, 7, 3)
    trajs = sample_trajectories(mdp, pi, 50, 30, rng)
    R = rng.normal(size=(7, 3))
    got = discounted_returns(mdp, trajs, reward=R)
    want = [sum(mdp.gamma ** t * R[s, a] for t, (s, a) in enumerate(zip(ss, aa)))
            for ss, aa in zip(trajs.states, trajs.actions)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # A linear reward: the mean return is theta . mu_hat (eq. 28-30), computed by another route.
    theta = rng.normal(size=4)
    mean_return = discounted_returns(mdp, trajs, theta=theta).mean()
    np.testing.assert_allclose(mean_return, theta @ empirical_feature_expectations(mdp, trajs), rtol=1e-12)


def test_discounted_returns_rejects_bad_input(rng):
    from irl_lab import Trajectories, discounted_returns

    mdp = random_mdp_case(rng, 4, 2, n_features=2).mdp
    good = Trajectories(np.zeros((2, 3), int), np.zeros((2, 3), int))
    with pytest.raises(ValueError, match="trajectories must be a Trajectories"):
        discounted_returns(mdp, [(np.zeros(3, int), np.zeros(3, int))], reward=np.zeros(4))
    with pytest.raises(ValueError, match="outside"):
        discounted_returns(mdp, Trajectories(np.full((1, 2), 4), np.zeros((1, 2), int)), reward=np.zeros(4))
    with pytest.raises(ValueError, match="reward must have shape"):
        discounted_returns(mdp, good, reward=np.zeros(5))
