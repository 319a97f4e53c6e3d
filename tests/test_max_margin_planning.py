"""Tests of irl_lab.max_margin_planning: Maximum Margin Planning (Ratliff, Bagnell & Zinkevich 2006; lecture eq. 34-41).

Each property is checked by a second, independent route:

* loss-augmented planning against a Bellman-flow LP solved by scipy/HiGHS and
  against plain planning (zero loss);
* ``mmp_objective`` against brute force over all deterministic policies;
* ``mmp_subgradient`` against the convexity inequality and finite differences;
* the subgradient method against the QP, and the QP against LP duality and
  random perturbations of its solution;
* the learned reward against the demonstrations (reproduction) and against
  held-out terrain maps (generalisation).
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize as sopt
from hypothesis import given, settings
from hypothesis import strategies as st

from irl_lab import occupancy_measure, optimal_policy, policy_iteration, policy_value, sample_trajectories
from irl_lab.losses import hamming_loss, trajectory_distance_loss
from irl_lab.max_margin_planning import (
    Demonstration,
    loss_augmented_planning,
    loss_augmented_policy,
    mmp,
    mmp_objective,
    mmp_subgradient,
    mmp_subgradient_step,
)
from tests.reference import all_deterministic_policies, brute_force_values
from tests.strategies import mdp_cases, random_mdp_case, thetas


# ------------------------------------------------------------------ helpers
def flow_lp_value(T: np.ndarray, p0: np.ndarray, gamma: float, R: np.ndarray) -> float:
    """``max_{eta >= 0} R . eta`` s.t. the Bellman-flow equalities, by HiGHS (independent of irl_lab)."""
    S, A, _ = T.shape
    # sum_a eta(s, a) - gamma sum_{s', a'} T[s', a', s] eta(s', a') = p0(s)
    A_eq = np.zeros((S, S * A))
    for s in range(S):
        A_eq[s, s * A:(s + 1) * A] = 1.0
    A_eq -= gamma * T.reshape(S * A, S).T
    res = sopt.linprog(-R.ravel(), A_eq=A_eq, b_eq=p0, bounds=(0, None), method="highs")
    assert res.status == 0, res.message
    return -res.fun


def random_demos(rng: np.random.Generator, theta, n: int = 2) -> list:
    """``n`` Demonstrations on random MDPs of 4-8 states and 2-3 actions, optimal for ``theta``."""
    return [random_demo(rng, int(rng.integers(4, 9)), int(rng.integers(2, 4)), len(theta), theta=theta)[1]
            for _ in range(n)]


def random_demo(rng: np.random.Generator, S: int, A: int, k: int = 3, gamma: float = 0.9, theta=None):
    """A random MDP and the Demonstration of a policy optimal for a random true theta."""
    case = random_mdp_case(rng, S, A, k, gamma, density=0.4)
    th = rng.normal(size=k) if theta is None else theta
    expert = optimal_policy(case.mdp, theta=th)
    return case, Demonstration.from_policy(case.mdp, expert, loss=hamming_loss(case.mdp, expert))


def visited_disagreements(demo: Demonstration, policy: np.ndarray, absorbing=None) -> int:
    """Number of states the expert visits (d > 1e-9) where ``policy`` picks another action."""
    d = demo.eta.sum(axis=1)
    visited = d > 1e-9
    if absorbing is not None:
        visited &= ~absorbing
    expert_action = np.argmax(demo.eta, axis=1)
    return int(np.sum(visited & (policy != expert_action)))


# ------------------------------------------------------- loss-augmented planning
@settings(max_examples=40, deadline=None)
@given(data=st.data(), case=mdp_cases())
def test_zero_loss_is_plain_planning(data, case):
    theta = data.draw(thetas(case.n_features))
    res = loss_augmented_planning(case.mdp, np.zeros((case.n_states, case.n_actions)), theta=theta)
    plain = policy_iteration(case.mdp, theta=theta)
    np.testing.assert_array_equal(res.policy, optimal_policy(case.mdp, theta=theta))
    np.testing.assert_array_equal(
        loss_augmented_policy(case.mdp, np.zeros(case.n_states * case.n_actions), theta=theta), plain.policy
    )
    np.testing.assert_allclose(res.values, plain.values, rtol=1e-10, atol=1e-10)
    assert res.loss_value == 0.0
    assert res.value == pytest.approx(policy_value(case.mdp, plain.policy, theta=theta), rel=1e-9, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(data=st.data(), case=mdp_cases(max_states=8, max_actions=3))
def test_loss_augmented_value_is_the_flow_lp_optimum(data, case):
    S, A = case.n_states, case.n_actions
    theta = data.draw(thetas(case.n_features))
    seed = data.draw(st.integers(0, 2**32 - 1))
    loss = np.random.default_rng(seed).random((S, A))
    res = loss_augmented_planning(case.mdp, loss, theta=theta)
    R = (case.features @ theta)[:, None] + loss
    lp = flow_lp_value(case.transitions, case.initial, case.gamma, R)
    assert res.value == pytest.approx(lp, rel=1e-7, abs=1e-7)
    assert case.initial @ res.values == pytest.approx(lp, rel=1e-7, abs=1e-7)
    # eta* is a genuine occupancy measure: non-negative and satisfying the flow equalities.
    eta = res.eta
    assert np.all(eta >= 0)
    inflow = np.einsum("sa,sat->t", eta, case.transitions)
    np.testing.assert_allclose(eta.sum(1) - case.gamma * inflow, case.initial, atol=1e-9)
    np.testing.assert_allclose(res.mu, case.features.T @ eta.sum(1), atol=1e-9)
    assert res.loss_value == pytest.approx(float(np.sum(loss * eta)), abs=1e-12)
    # The loss can only raise the optimum, by at most max l / (1 - gamma).
    plain = flow_lp_value(case.transitions, case.initial, case.gamma, R - loss)
    assert plain - 1e-7 <= res.value <= plain + loss.max() / (1 - case.gamma) + 1e-7


# --------------------------------------------------------- objective, subgradient
def brute_force_objective(cases, demos, theta, lam) -> float:
    """c(theta) with the max over G_d taken over every deterministic policy (the polytope's vertices)."""
    total = 0.0
    for case, d in zip(cases, demos):
        S, A = case.n_states, case.n_actions
        R = (case.features @ theta)[:, None] + d.loss
        pols = all_deterministic_policies(S, A)
        best = float(np.max(brute_force_values(case.transitions, R, case.gamma, pols) @ case.initial))
        total += d.weight * (best - float(theta @ (case.features.T @ d.eta.sum(1))))
    return 0.5 * lam * float(theta @ theta) + total / len(demos)


def test_objective_matches_brute_force_over_deterministic_policies():
    rng = np.random.default_rng(5)
    for _ in range(6):
        k = int(rng.integers(1, 4))
        cases, demos = [], []
        for S, A in [(4, 2), (3, 3)][: int(rng.integers(1, 3))]:
            case, d = random_demo(rng, S, A, k, gamma=float(rng.uniform(0.5, 0.95)))
            if rng.random() < 0.5:  # sometimes a random, non-Hamming loss and a weight
                d = Demonstration(case.mdp, d.eta, rng.random((S, A)) * 2, weight=float(rng.uniform(0.5, 2)))
            cases.append(case)
            demos.append(d)
        for _ in range(3):
            theta = rng.normal(size=k) * 3
            lam = float(rng.choice([0.0, 0.1, 2.0]))
            assert mmp_objective(theta, demos, lam=lam) == pytest.approx(
                brute_force_objective(cases, demos, theta, lam), rel=1e-9, abs=1e-9
            )


@st.composite
def demo_sets(draw, max_demos: int = 2):
    """1-2 demonstrations sharing k features, in random MDPs of different sizes."""
    k = draw(st.integers(1, 3))
    cases = [draw(mdp_cases(max_states=7, max_actions=3, min_features=k, max_features=k, max_gamma=0.9))
             for _ in range(draw(st.integers(1, max_demos)))]
    demos = []
    for case in cases:
        expert = draw(st.lists(st.integers(0, case.n_actions - 1), min_size=case.n_states, max_size=case.n_states))
        demos.append(Demonstration.from_policy(case.mdp, np.asarray(expert, dtype=np.int64)))
    return k, demos


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(data=st.data(), ks=demo_sets())
def test_subgradient_satisfies_the_convexity_inequality(data, ks):
    k, demos = ks
    theta = data.draw(thetas(k))
    lam = data.draw(st.sampled_from([0.0, 0.3, 1.0]))
    c = mmp_objective(theta, demos, lam=lam)
    g = mmp_subgradient(theta, demos, lam=lam)
    # Every eta_d here is exact, so each hinge is >= 0 and c >= lam/2 ||theta||^2.
    assert c >= 0.5 * lam * float(theta @ theta) - 1e-9
    for _ in range(5):
        other = data.draw(thetas(k))
        c_other = mmp_objective(other, demos, lam=lam)
        assert c_other >= c + float(g @ (other - theta)) - 1e-8 * (1 + abs(c_other))


@pytest.mark.slow
def test_subgradient_matches_finite_differences():
    rng = np.random.default_rng(17)
    checked = 0
    for trial in range(8):
        _, d1 = random_demo(rng, 6, 3, 3)
        _, d2 = random_demo(rng, 4, 2, 3, gamma=0.7)
        demos = [d1, d2]
        theta = rng.normal(size=3)
        lam = 0.5
        g = mmp_subgradient(theta, demos, lam=lam)
        h = 1e-6
        fd = np.empty(3)
        smooth = True
        base = [loss_augmented_planning(d.mdp, d.loss, theta=theta).policy for d in demos]
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            for sign in (+1, -1):
                pols = [loss_augmented_planning(d.mdp, d.loss, theta=theta + sign * e).policy for d in demos]
                smooth &= all(np.array_equal(p, b) for p, b in zip(pols, base))
            fd[i] = (mmp_objective(theta + e, demos, lam=lam) - mmp_objective(theta - e, demos, lam=lam)) / (2 * h)
        if not smooth:  # a kink within h of theta: not differentiable there
            continue
        checked += 1
        np.testing.assert_allclose(fd, g, rtol=1e-5, atol=1e-6)
    assert checked >= 6


def test_subgradient_step_is_theta_minus_alpha_g():
    rng = np.random.default_rng(2)
    _, d = random_demo(rng, 5, 2, 3)
    theta = rng.normal(size=3)
    g = mmp_subgradient(theta, d, lam=0.2)
    np.testing.assert_allclose(mmp_subgradient_step(theta, d, lam=0.2, step_size=0.05), theta - 0.05 * g)
    np.testing.assert_allclose(
        mmp_subgradient_step(theta, [d], lam=0.2, step_size=0.05, projection="nonpositive"), np.minimum(theta - 0.05 * g, 0)
    )
    # A small enough step decreases c when g != 0 and c is differentiable at theta.
    assert mmp_objective(theta - 1e-4 * g, d, lam=0.2) < mmp_objective(theta, d, lam=0.2)


# --------------------------------------------------------- subgradient vs QP
@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("lam", [1.0, 0.1])
def test_subgradient_and_qp_reach_the_same_objective(seed, lam):
    rng = np.random.default_rng(seed)
    true = rng.normal(size=3)
    demos = random_demos(rng, true)
    qp = mmp(demos, lam=lam, method="qp")
    sg = mmp(demos, lam=lam, method="subgradient", n_iter=300)
    assert qp.status == "optimal"
    # LP duality: the QP's optimal value is c(theta_qp) evaluated by planning.
    assert qp.qp_value == pytest.approx(mmp_objective(qp.theta, demos, lam=lam), rel=1e-6, abs=1e-7)
    assert qp.objective == pytest.approx(mmp_objective(qp.theta, demos, lam=lam), rel=1e-12)
    assert sg.objective == pytest.approx(mmp_objective(sg.theta, demos, lam=lam), rel=1e-12)
    # The QP is the optimum; the subgradient method comes within 1%.
    assert sg.objective >= qp.objective - 1e-6 * (1 + qp.objective)
    assert sg.objective <= 1.01 * qp.objective
    # And theta agrees (strong convexity: ||theta - theta*||^2 <= 2 (c - c*) / lam).
    assert np.linalg.norm(sg.theta - qp.theta) ** 2 <= 2 * (sg.objective - qp.objective) / lam + 1e-5


def test_qp_solution_is_not_improved_by_perturbations():
    rng = np.random.default_rng(4)
    demos = [random_demo(rng, 6, 3, 4)[1], random_demo(rng, 5, 2, 4, gamma=0.8)[1]]
    for lam in (0.05, 1.0):
        qp = mmp(demos, lam=lam, method="qp")
        for scale in (1e-3, 1e-1, 1.0):
            for _ in range(10):
                other = qp.theta + scale * rng.normal(size=4)
                assert mmp_objective(other, demos, lam=lam) >= qp.objective - 1e-6


def test_history_is_exact_and_best_iterate_is_returned():
    rng = np.random.default_rng(8)
    demos = [random_demo(rng, 5, 3, 2)[1], random_demo(rng, 7, 2, 2)[1]]
    lam = 0.5
    res = mmp(demos, lam=lam, n_iter=25, radius=None)
    h = res.history
    np.testing.assert_array_equal(h.iteration, np.arange(26))
    assert h.theta.shape == (26, 2) and res.steps.step_size.shape == (25,)
    for t in (0, 1, 7, 25):
        assert h.objective[t] == pytest.approx(mmp_objective(h.theta[t], demos, lam=lam), rel=1e-12)
    assert res.objective == pytest.approx(h.objective.min(), rel=1e-12)
    np.testing.assert_array_equal(res.theta, h.theta[res.best_iter])
    np.testing.assert_array_equal(res.theta_last, h.theta[-1])
    # Default schedule 1/(lam t), and each step is one mmp_subgradient_step.
    np.testing.assert_allclose(res.steps.step_size, 1.0 / (lam * np.arange(1, 26)))
    for t in (0, 3, 24):
        np.testing.assert_allclose(
            h.theta[t + 1], mmp_subgradient_step(h.theta[t], demos, lam=lam, step_size=res.steps.step_size[t]), rtol=1e-10, atol=1e-12
        )
    # alpha_0 / sqrt(t) with a float step size, and eval_every thins the record.
    res2 = mmp(demos, lam=lam, n_iter=10, step_size=0.3, eval_every=4)
    np.testing.assert_allclose(res2.steps.step_size, 0.3 / np.sqrt(np.arange(1, 11)))
    np.testing.assert_array_equal(res2.history.iteration, [0, 4, 8, 10])


def test_auto_radius_contains_the_optimum_and_bounds_iterates():
    rng = np.random.default_rng(9)
    demos = [random_demo(rng, 6, 3, 3)[1]]
    lam = 0.05
    res = mmp(demos, lam=lam, n_iter=50)
    qp = mmp(demos, lam=lam, method="qp")
    assert res.radius == pytest.approx(np.sqrt(2 * mmp_objective(np.zeros(3), demos, lam=lam) / lam))
    assert np.linalg.norm(qp.theta) <= res.radius
    assert np.all(np.linalg.norm(res.history.theta, axis=1) <= res.radius * (1 + 1e-12))
    # Not applied to empirical occupancies, which need not lie in G_d.
    tr = sample_trajectories(demos[0].mdp, np.argmax(demos[0].eta, 1), 3, 5, rng)
    emp = Demonstration.from_trajectories(demos[0].mdp, tr)
    assert not emp.is_occupancy and demos[0].is_occupancy
    assert mmp(emp, lam=lam, n_iter=3).radius is None


@pytest.mark.slow
def test_projection_nonpositive_in_both_methods():
    rng = np.random.default_rng(12)
    true = -np.abs(rng.normal(size=3))
    demos = [random_demo(rng, 7, 3, 3, theta=true)[1], random_demo(rng, 5, 2, 3, theta=true)[1]]
    lam = 0.5
    free = mmp(demos, lam=lam, method="qp")
    qp = mmp(demos, lam=lam, method="qp", projection="nonpositive")
    sg = mmp(demos, lam=lam, n_iter=300, projection="nonpositive")
    assert np.all(qp.theta <= 1e-8)
    assert np.all(sg.history.theta <= 0)
    assert qp.objective >= free.objective - 1e-7
    assert qp.objective - 1e-6 <= sg.objective <= 1.01 * qp.objective
    # A callable projection (here onto theta_0 = 0) is applied at every step.
    sg0 = mmp(demos, lam=lam, n_iter=5, projection=lambda th: np.concatenate([[0.0], th[1:]]))
    assert np.all(sg0.history.theta[:, 0] == 0)


# ---------------------------------------------------- several demonstrations
def test_several_demonstrations_average_their_hinges():
    rng = np.random.default_rng(21)
    true = rng.normal(size=2)
    demos = [random_demo(rng, S, A, 2, theta=true)[1] for S, A in [(4, 2), (6, 3), (9, 4)]]
    theta = rng.normal(size=2)
    lam = 0.3
    reg = 0.5 * lam * float(theta @ theta)
    singles = [mmp_objective(theta, d, lam=lam) - reg for d in demos]
    assert mmp_objective(theta, demos, lam=lam) == pytest.approx(reg + np.mean(singles), rel=1e-12)
    # Repeating a demonstration does not change the average; its weight scales its hinge.
    assert mmp_objective(theta, [demos[0], demos[0]], lam=lam) == pytest.approx(mmp_objective(theta, demos[0], lam=lam))
    heavy = Demonstration(demos[0].mdp, demos[0].eta, demos[0].loss, weight=3.0)
    assert mmp_objective(theta, heavy, lam=lam) == pytest.approx(reg + 3 * singles[0], rel=1e-12)
    g = mmp_subgradient(theta, demos, lam=lam)
    g_singles = [mmp_subgradient(theta, d, lam=lam) - lam * theta for d in demos]
    np.testing.assert_allclose(g, lam * theta + np.mean(g_singles, axis=0), rtol=1e-12, atol=1e-12)
    res = mmp(demos, lam=lam, method="qp")
    assert len(res.policies) == 3 and [p.shape for p in res.policies] == [(4,), (6,), (9,)]
    assert res.hinge.shape == (3,) and np.all(res.hinge >= -1e-7)


@pytest.mark.slow
def test_online_batches_are_reproducible_and_converge():
    rng = np.random.default_rng(22)
    true = rng.normal(size=3)
    demos = [random_demo(rng, S, 3, 3, theta=true)[1] for S in (5, 6, 7)]
    lam = 1.0
    qp = mmp(demos, lam=lam, method="qp")
    a = mmp(demos, lam=lam, n_iter=150, batch_size=1, rng=np.random.default_rng(1))
    b = mmp(demos, lam=lam, n_iter=150, batch_size=1, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a.history.theta, b.history.theta)
    assert qp.objective - 1e-6 <= a.objective <= 1.05 * qp.objective
    full = mmp(demos, lam=lam, n_iter=20)
    same = mmp(demos, lam=lam, n_iter=20, batch_size=3, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(full.history.theta, same.history.theta)


# ------------------------------------------------------- demonstration forms
def test_convenience_forms_agree():
    rng = np.random.default_rng(30)
    case, _ = random_demo(rng, 6, 3, 3)
    expert = optimal_policy(case.mdp, theta=rng.normal(size=3))
    default = Demonstration.from_policy(case.mdp, expert)
    np.testing.assert_array_equal(default.loss, hamming_loss(case.mdp, expert, merge_equivalent=True))
    np.testing.assert_allclose(default.eta, occupancy_measure(case.mdp, expert))
    np.testing.assert_allclose(default.mu, case.features.T @ default.eta.sum(1))
    a = mmp(expert, lam=0.5, mdp=case.mdp, method="qp")
    b = mmp([default], lam=0.5, method="qp")
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-7)
    loss = rng.random((6, 3))
    c = mmp(default.eta, lam=0.5, mdp=case.mdp, loss=loss, method="qp")
    d = mmp(Demonstration(case.mdp, default.eta, loss), lam=0.5, method="qp")
    np.testing.assert_allclose(c.theta, d.theta, atol=1e-7)


def test_trajectories_form_of_mmp():
    """mmp(mdp, trajectories, ...) is mmp on Demonstration.from_trajectories; a long deterministic rollout ~ exact."""
    rng = np.random.default_rng(32)
    w = terrain_grid(rng, 5, 6)
    expert = optimal_policy(w.mdp, theta=w.theta)
    tr = sample_trajectories(w.mdp, expert, 1, 400, rng)  # deterministic: one rollout, tail 0.95^400/0.05
    a = mmp(tr, lam=0.1, mdp=w.mdp, method="qp")
    b = mmp(Demonstration.from_trajectories(w.mdp, tr), lam=0.1, method="qp")
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-7)
    # Same loss (Hamming on the visited states, 1 off them) with the exact occupancy: same optimum.
    emp = Demonstration.from_trajectories(w.mdp, tr)
    exact_eta = occupancy_measure(w.mdp, expert)
    np.testing.assert_allclose(emp.eta, exact_eta, atol=1e-6)
    exact = mmp(Demonstration(w.mdp, exact_eta, emp.loss), lam=0.1, method="qp")
    assert a.objective == pytest.approx(exact.objective, rel=1e-5, abs=1e-6)


def test_empirical_occupancy_from_trajectories():
    rng = np.random.default_rng(31)
    case = random_mdp_case(rng, 6, 3, 2, 0.8, density=0.5)
    pi = rng.integers(0, 3, size=6)
    tr = sample_trajectories(case.mdp, pi, 50, 30, rng)
    demo = Demonstration.from_trajectories(case.mdp, tr)
    loop = np.zeros((6, 3))
    for states, actions in tr:
        for t, (s, a) in enumerate(zip(states, actions)):
            loop[s, a] += case.gamma ** t
    np.testing.assert_allclose(demo.eta, loop / 50, rtol=1e-12)
    # (states, actions) pairs give the same; the default loss is 0 on demonstrated pairs, 1 off them.
    pairs = [(s, a) for s, a in tr]
    np.testing.assert_array_equal(Demonstration.from_trajectories(case.mdp, pairs).eta, demo.eta)
    seen = demo.eta > 0
    assert np.all(demo.loss[seen] == 0)
    assert np.all(demo.loss[~seen.any(axis=1)] == 1)
    assert np.all(demo.loss[seen.any(axis=1)].sum(axis=1) >= 1)  # other actions at visited states still cost
    # Long trajectories of a deterministic chain converge to the exact occupancy.
    exact = occupancy_measure(case.mdp, pi)
    big = Demonstration.from_trajectories(case.mdp, sample_trajectories(case.mdp, pi, 4000, 60, rng))
    assert np.abs(big.eta - exact).sum() < 0.1 * exact.sum()


# ------------------------------------------------------ learnability on grids
def terrain_grid(rng: np.random.Generator, rows: int, cols: int, gamma: float = 0.95):
    """A deterministic route-planning grid: one-hot terrain (3 types) + bias, absorbing goal with zero features."""
    from irl_lab.worlds import gridworld

    costs = np.array([0.2, 1.0, 3.0])
    kinds = rng.integers(0, 3, size=(rows, cols))
    f = np.zeros((rows, cols, 4))
    f[..., :3] = np.eye(3)[kinds]
    f[..., 3] = 1.0
    goal = (rows - 1, cols - 1)
    f[goal] = 0.0
    init = np.zeros((rows, cols))
    init[0, 0] = 1.0
    return gridworld(rows, cols, features=f, absorbing=[goal], gamma=gamma, initial=init, theta=-np.append(costs, 1.0))


def learnable_worlds(rng: np.random.Generator, n: int):
    """Grids whose expert path is the *unique* optimum under the true theta (Q-gap > 1e-3 on it)."""
    out = []
    while len(out) < n:
        w = terrain_grid(rng, int(rng.integers(4, 8)), int(rng.integers(4, 8)))
        pr = policy_iteration(w.mdp, theta=w.theta)
        on_path = (occupancy_measure(w.mdp, pr.policy).sum(1) > 1e-9) & ~w.absorbing
        q = np.sort(pr.q_values[on_path], axis=1)
        if np.min(q[:, -1] - q[:, -2]) > 1e-3:
            out.append((w, pr.policy))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("loss_kind", ["hamming", "distance"])
@pytest.mark.parametrize("method", ["qp", "subgradient"])
def test_learned_theta_reproduces_the_demonstrations(method, loss_kind):
    rng = np.random.default_rng(40)
    worlds = learnable_worlds(rng, 3)
    assert len({w.shape for w, _ in worlds}) > 1  # demonstrations of different sizes
    if loss_kind == "hamming":
        demos = [Demonstration.from_policy(w.mdp, pi) for w, pi in worlds]
    else:
        demos = []
        for w, pi in worlds:
            eta = occupancy_measure(w.mdp, pi)
            path = np.flatnonzero(eta.sum(1) > 1e-9)
            demos.append(Demonstration(w.mdp, eta, trajectory_distance_loss(w, path, scale=3.0)))
            assert abs(float(np.sum(demos[-1].loss * eta))) <= 1e-12
    res = mmp(demos, lam=1e-2, method=method, **({"n_iter": 300} if method == "subgradient" else {}))
    for (w, pi), d, learned in zip(worlds, demos, res.policies):
        assert visited_disagreements(d, learned, w.absorbing) == 0
        # Same route, so the same value under the true reward.
        assert policy_value(w.mdp, learned, theta=w.theta) == pytest.approx(policy_value(w.mdp, pi, theta=w.theta), rel=1e-9)
    # Not vacuous: an uninformed reward (uniform step cost) does not reproduce them all.
    uniform = np.array([-1.0, -1.0, -1.0, -1.0])
    assert sum(visited_disagreements(d, optimal_policy(w.mdp, theta=uniform), w.absorbing)
               for (w, _), d in zip(worlds, demos)) > 0


def test_learned_costs_generalise_to_held_out_terrain():
    from irl_lab.worlds import terrain

    rng = np.random.default_rng(41)
    train = [terrain(int(rng.integers(8, 12)), int(rng.integers(8, 12)), rng=rng) for _ in range(3)]
    test = [terrain(12, 12, rng=rng) for _ in range(3)]
    demos = [Demonstration.from_policy(w.mdp, optimal_policy(w.mdp, theta=w.theta)) for w in train]
    res = mmp(demos, lam=1e-2, method="qp")
    gaps, baseline = [], []
    uniform = np.zeros(train[0].mdp.n_features)
    uniform[-1] = -1.0  # shortest path, ignoring terrain
    for w in test:
        best = policy_value(w.mdp, optimal_policy(w.mdp, theta=w.theta), theta=w.theta)
        learned = policy_value(w.mdp, optimal_policy(w.mdp, theta=res.theta), theta=w.theta)
        short = policy_value(w.mdp, optimal_policy(w.mdp, theta=uniform), theta=w.theta)
        gaps.append((best - learned) / abs(best))
        baseline.append((best - short) / abs(best))
    # Route cost within 5% of the expert's on every held-out map, far better than ignoring terrain.
    assert max(gaps) <= 0.05
    assert np.mean(baseline) >= 0.2 and np.mean(gaps) <= 0.2 * np.mean(baseline)


# ------------------------------------------------------------------ bad input
def test_bad_arguments_raise_value_errors_naming_them():
    rng = np.random.default_rng(50)
    case, demo = random_demo(rng, 4, 2, 2)
    S, A = 4, 2
    with pytest.raises(ValueError, match="lam"):
        mmp(demo, lam=-0.1)
    with pytest.raises(ValueError, match="lam"):
        mmp(demo, lam=float("nan"))
    with pytest.raises(ValueError, match="lam"):
        mmp_objective(np.zeros(2), demo, lam=-1)
    with pytest.raises(ValueError, match="demonstrations is empty"):
        mmp([], lam=1.0)
    with pytest.raises(ValueError, match="loss"):
        mmp(demo.eta, lam=1.0, mdp=case.mdp, loss=np.zeros((S, A + 1)))
    with pytest.raises(ValueError, match="loss"):
        Demonstration(case.mdp, demo.eta, np.zeros(S))
    with pytest.raises(ValueError, match="loss"):
        loss_augmented_planning(case.mdp, np.zeros((A, S)), theta=np.zeros(2))
    with pytest.raises(ValueError, match="method"):
        mmp(demo, lam=1.0, method="newton")
    with pytest.raises(ValueError, match="loss must be None"):
        mmp([demo], lam=1.0, loss=demo.loss)
    with pytest.raises(ValueError, match="mdp must be None"):
        mmp([demo], lam=1.0, mdp=random_mdp_case(rng, 4, 2, 2).mdp)
    with pytest.raises(ValueError, match=r"demonstrations\[1\]"):
        mmp([demo, demo.eta], lam=1.0)
    other = random_demo(rng, 4, 2, 3)[1]
    with pytest.raises(ValueError, match=r"demonstrations\[1\].mdp has 3 features"):
        mmp([demo, other], lam=1.0)
    with pytest.raises(ValueError, match="mdp must be an irl_lab.MDP"):
        mmp(demo.eta, lam=1.0)
    with pytest.raises(ValueError, match="step_size"):
        mmp(demo, lam=0.0)  # lam = 0 has no default schedule
    with pytest.raises(ValueError, match="step_size"):
        mmp(demo, lam=1.0, step_size=-1.0)
    with pytest.raises(ValueError, match="step_size"):
        mmp_subgradient_step(np.zeros(2), demo, lam=1.0, step_size=0.0)
    with pytest.raises(ValueError, match="n_iter"):
        mmp(demo, lam=1.0, n_iter=0)

    with pytest.raises(ValueError, match="rng"):
        mmp([demo, demo], lam=1.0, batch_size=1)
    with pytest.raises(ValueError, match="batch_size"):
        mmp([demo, demo], lam=1.0, batch_size=3, rng=rng)
    with pytest.raises(ValueError, match="projection"):
        mmp(demo, lam=1.0, projection="l1ball")
    with pytest.raises(ValueError, match="projection"):
        mmp(demo, lam=1.0, method="qp", projection=lambda th: th)
    with pytest.raises(ValueError, match="radius"):
        mmp(demo, lam=1.0, radius=-2.0)
    with pytest.raises(ValueError, match="theta"):
        mmp_objective(np.zeros(3), demo, lam=1.0)
    with pytest.raises(ValueError, match="eta"):
        Demonstration(case.mdp, -demo.eta, demo.loss)
    with pytest.raises(ValueError, match="eta"):
        Demonstration(case.mdp, demo.eta[:3], demo.loss)
    with pytest.raises(ValueError, match="weight"):
        Demonstration(case.mdp, demo.eta, demo.loss, weight=0.0)
    with pytest.raises(ValueError, match="trajectory 0"):
        Demonstration.from_trajectories(case.mdp, [(np.array([0, 1]), np.array([0, 5]))])
    with pytest.raises(ValueError, match="empty"):
        Demonstration.from_trajectories(case.mdp, [])


def test_unbounded_qp_raises_with_the_reason():
    """lam = 0 and an 'expert occupancy' outside G_d (10x too much mass) make the LP unbounded."""
    rng = np.random.default_rng(51)
    case = random_mdp_case(rng, 5, 2, 2, 0.9, feature_kind="indicator")
    expert = optimal_policy(case.mdp, theta=np.array([1.0, -1.0]))
    eta = 10 * occupancy_measure(case.mdp, expert)
    demo = Demonstration(case.mdp, eta, hamming_loss(case.mdp, expert))
    assert not demo.is_occupancy
    with pytest.raises(RuntimeError, match="CLARABEL.*unbounded"):
        mmp(demo, lam=0.0, method="qp")


@pytest.mark.parametrize("method, foreign", [
    ("qp", {"n_iter": 10}), ("qp", {"initial_theta": np.zeros(2)}), ("qp", {"step_size": 0.1}),
    ("qp", {"rng": np.random.default_rng(0)}), ("qp", {"gap": 1e-3}), ("qp", {"radius": None}),
    ("subgradient", {"solver": "SCS"}), ("subgradient", {"gap": 1e-3}), ("subgradient", {"time_limit": 5.0}),
    ("subgradient", {"solver_options": {}}), ("cutting-plane", {"step_size": 0.1}),
    ("cutting-plane", {"batch_size": 1}), ("cutting-plane", {"eval_every": 2}),
    ("cutting-plane", {"solver_options": {}}),
])
def test_mmp_rejects_the_options_of_another_method(rng, method, foreign):
    """No keyword is silently ignored: one meant for another method is an error naming it."""
    demo = random_demo(rng, 4, 2, 2)[1]
    (name,) = foreign
    with pytest.raises(ValueError, match=rf"mmp\(method='{method}'\) does not use {name}"):
        mmp(demo, lam=1.0, method=method, **foreign)
