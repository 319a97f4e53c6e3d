"""The library's one dialect (issue #11): units, keyword rewards, names, named results, no shadowing.

Each test checks a rule of the docstring of ``irl_lab/__init__.py`` across the whole public API,
so a function added later in another dialect fails here.
"""
from __future__ import annotations

import importlib.util
import inspect

import numpy as np
import pytest

import irl_lab
from irl_lab import _cvx, _validation
from irl_lab.demos import parse_trajectories
from irl_lab.worlds import abbeel_ng

# Functions *of* theta take it first, as the point of evaluation (and validate_theta validates it).
POINT_OF_EVALUATION = {"mmp_objective", "mmp_subgradient", "mmp_subgradient_step", "validate_theta",
                       "hinge_objective",  # eq. 34/40 evaluated at theta, like mmp_objective
                       "maxent_objective", "maxent_gradient"}  # the MaxEnt dual and its gradient at theta
OLD_NAMES = {"init_policy", "init_values", "values0", "theta0", "l1", "inputs_normalized", "theta_true"}


def _public_functions():
    out = []
    for name in irl_lab.__all__:
        obj = getattr(irl_lab, name)
        if inspect.isfunction(obj):
            out.append((name, obj))
    out += [(f"plot.{n}", getattr(irl_lab.plot, n)) for n in irl_lab.plot.__all__
            if inspect.isfunction(getattr(irl_lab.plot, n))]
    return out


def test_rewards_are_keyword_only_everywhere():
    checked = 0
    for name, f in _public_functions():
        if name in POINT_OF_EVALUATION:
            continue
        for p in inspect.signature(f).parameters.values():
            if p.name in ("theta", "reward"):
                assert p.kind is inspect.Parameter.KEYWORD_ONLY, f"{name}({p.name}) must be keyword only"
                checked += 1
    assert checked >= 20  # the planners, values, metrics, returns, plots, IRL methods


def test_no_old_argument_names_and_one_meaning_of_epsilon():
    for name, f in _public_functions():
        params = set(inspect.signature(f).parameters)
        assert not params & OLD_NAMES, f"{name} still takes {params & OLD_NAMES}"
        if "epsilon" in params:
            assert name == "max_margin_irl", f"{name}: epsilon is only max_margin_irl's stopping threshold"
    # The one reward-units flag, and the one regularisation name.
    assert "normalize" in inspect.signature(irl_lab.feature_expectation_gap).parameters
    for f in (irl_lab.lp_irl, irl_lab.mmp, irl_lab.max_margin_irl):
        assert "lam" in inspect.signature(f).parameters


def test_units_default_to_unnormalised_everywhere():
    for name, f in _public_functions():
        p = inspect.signature(f).parameters.get("normalize")
        if p is not None:
            assert p.default is False, f"{name}(normalize=...) must default to False"


def test_no_module_is_shadowed_by_a_function():
    for name in irl_lab.__all__:
        if inspect.ismodule(getattr(irl_lab, name)):
            continue
        assert importlib.util.find_spec(f"irl_lab.{name}") is None, f"module irl_lab.{name} is hidden by a name"
    import irl_lab.linear_irl as linear_irl
    import irl_lab.max_margin_planning as mmp_module

    assert inspect.ismodule(linear_irl) and linear_irl.lp_irl is irl_lab.lp_irl
    assert inspect.ismodule(mmp_module) and mmp_module.mmp is irl_lab.mmp


@pytest.fixture(scope="module")
def world():
    return abbeel_ng(size=8, macro=4, gamma=0.9, rng=np.random.default_rng(0))


def test_natural_first_call_of_max_margin_irl_works_in_either_unit(world):
    mdp = world.mdp
    expert = irl_lab.optimal_policy(mdp, theta=world.theta)
    raw = irl_lab.max_margin_irl(mdp, irl_lab.feature_expectations(mdp, expert), method="max-margin")
    unit = irl_lab.max_margin_irl(mdp, irl_lab.feature_expectations(mdp, expert, normalize=True),
                                  method="max-margin", normalize=True)
    # The default epsilon is the same threshold in both units, so the runs agree policy for policy.
    assert raw.epsilon == pytest.approx(unit.epsilon / (1 - mdp.gamma))
    assert raw.n_iter == unit.n_iter and raw.stop_reason == unit.stop_reason
    for a, b in zip(raw.policies, unit.policies):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(raw.margins * (1 - mdp.gamma), unit.margins, rtol=1e-6, atol=1e-9)


def test_one_reward_two_spellings_one_value(world):
    mdp = world.mdp
    pi = np.random.default_rng(1).integers(mdp.n_actions, size=mdp.n_states)
    R = np.broadcast_to((mdp.features @ world.theta)[:, None], (mdp.n_states, mdp.n_actions))
    v_theta = irl_lab.policy_value(mdp, pi, theta=world.theta)
    assert irl_lab.policy_value(mdp, pi, reward=R) == pytest.approx(v_theta, rel=1e-12)
    assert mdp.initial @ irl_lab.state_values(mdp, pi, reward=R) == pytest.approx(v_theta, rel=1e-10)
    evd = irl_lab.expected_value_difference(mdp, pi, theta=world.theta)
    assert irl_lab.expected_value_difference(mdp, pi, reward=R) == pytest.approx(evd, rel=1e-12)
    assert irl_lab.expected_value_difference(mdp, pi, theta=world.theta, normalize=True) == pytest.approx(
        (1 - mdp.gamma) * evd, rel=1e-12)
    with pytest.raises(ValueError, match="exactly one"):
        irl_lab.policy_value(mdp, pi, theta=world.theta, reward=R)
    with pytest.raises(TypeError):
        irl_lab.policy_value(mdp, pi, world.theta)  # positional reward: not the dialect


def test_feature_gap_flag_scales_inputs_and_output_alike(world):
    mdp = world.mdp
    rng = np.random.default_rng(2)
    a, b = (irl_lab.feature_expectations(mdp, rng.integers(4, size=mdp.n_states)) for _ in range(2))
    g = mdp.gamma
    raw = irl_lab.feature_expectation_gap(mdp, a, b)
    assert raw == pytest.approx(np.linalg.norm(a - b))
    assert irl_lab.feature_expectation_gap(mdp, (1 - g) * a, (1 - g) * b, normalize=True) == pytest.approx(
        (1 - g) * raw, rel=1e-12)


def test_step_functions_return_named_results(world):
    mu_E = np.array([1.0, 1.0])
    mus = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    step = irl_lab.max_margin_step(mu_E, mus)
    assert isinstance(step, irl_lab.MarginStep)
    theta, t = step
    assert t == step.margin == pytest.approx(np.sqrt(0.5), abs=1e-9)
    np.testing.assert_allclose(theta, [np.sqrt(0.5)] * 2, atol=1e-7)
    proj = irl_lab.projection_step(mu_E, np.zeros(2), np.array([2.0, 0.0]))
    assert isinstance(proj, irl_lab.ProjectionStep)
    np.testing.assert_allclose(proj.mu_bar, [1.0, 0.0])
    np.testing.assert_allclose(proj.theta, mu_E - proj.mu_bar)
    assert irl_lab.mix_policies(mu_E, mus).distance == pytest.approx(t, abs=1e-9)  # mu_expert first

    mdp = world.mdp
    expert = irl_lab.optimal_policy(mdp, theta=world.theta)
    demos = irl_lab.sample_trajectories(mdp, expert, 5, 6, np.random.default_rng(3))
    bc = irl_lab.behavior_cloning(mdp, demos)
    fit = irl_lab.policy_from_counts(mdp, bc.counts)
    assert isinstance(fit, irl_lab.BCResult)
    for field in ("policy", "actions", "counts", "visited"):
        np.testing.assert_array_equal(getattr(fit, field), getattr(bc, field))
    assert fit.n_samples == bc.n_samples == demos.states.size
    ds = irl_lab.dagger_step(mdp, expert, np.zeros_like(bc.counts), demos)
    assert isinstance(ds, irl_lab.DaggerStep)
    counts, policy = ds
    np.testing.assert_array_equal(policy, ds.policy)
    assert counts.sum() == demos.states.size


def test_one_trajectory_parser_reads_every_form_alike():
    states = np.array([[0, 1, 2], [2, 2, 1]])
    actions = np.array([[1, 0, 0], [0, 1, 1]])
    forms = [irl_lab.Trajectories(states, actions), list(zip(states, actions)),
             [tuple(x) for x in zip(states.tolist(), actions.tolist())]]
    rows = []
    for form in forms:
        batches = parse_trajectories(form, 3, 2, actions=True)
        rows.append((np.vstack([s for s, _ in batches]), np.vstack([a for _, a in batches])))
    for s, a in rows:
        np.testing.assert_array_equal(s, states)
        np.testing.assert_array_equal(a, actions)
    # State-only forms: an int array, a flat list, a list of state arrays.
    for form in (states, list(states), [0, 1, 2]):
        got = np.vstack([s for s, _ in parse_trajectories(form, 3)])
        assert got.shape[1] == 3 and got.min() >= 0
    for bad, pattern in (([], "empty"), ([(np.array([0, 3]), np.array([0, 0]))], r"state 3 at step 1 is outside 0\.\.2"),
                         ([(np.array([0, 1]), np.array([0, 2]))], r"action 2 at step 1"),
                         ([np.array([0, 1])], r"\(states, actions\) pair"),
                         ([(np.array([0.5]), np.array([0]))], "integer")):
        with pytest.raises(ValueError, match=pattern):
            parse_trajectories(bad, 3, 2, actions=True)


def test_validation_helpers_name_the_argument():
    assert _validation.check_int(3, "n", 1) == 3
    for bad in (True, 2.0, "3"):
        with pytest.raises(ValueError, match="n must be an integer"):
            _validation.check_int(bad, "n", 1)
    with pytest.raises(ValueError, match="n must be <= 4"):
        _validation.check_int(5, "n", 1, 4)
    assert _validation.check_number("0.5", "lam", minimum=0.0) == 0.5
    with pytest.raises(ValueError, match="lam must be >= 0"):
        _validation.check_number(-1, "lam", minimum=0.0)
    with pytest.raises(ValueError, match="C must be positive"):
        _validation.check_number(0.0, "C", minimum=0.0, strict=True)
    with pytest.raises(ValueError, match="x must be finite"):
        _validation.check_number(np.nan, "x")
    with pytest.raises(ValueError, match=r"v has a non-finite entry inf at index \(1,\)"):
        _validation.check_vector([0.0, np.inf], "v", 2)
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        _validation.check_rng(0)


def test_cvx_solve_raises_one_exception_type():
    cp = _cvx.cp
    x = cp.Variable()
    infeasible = cp.Problem(cp.Minimize(x), [x >= 1, x <= 0])
    with pytest.raises(irl_lab.SolverError, match="CLARABEL returned status 'infeasible'"):
        _cvx.solve(infeasible, "CLARABEL", "a test LP")
    fine = cp.Problem(cp.Minimize(x), [x >= 1])
    _cvx.solve(fine, _cvx.check_solver("clarabel"), "a test LP")
    assert x.value == pytest.approx(1.0, abs=1e-7)
    assert set(_cvx.solver_stats(fine, "CLARABEL")) == {"solve_time", "num_iters", "solver_name"}
    with pytest.raises(ValueError, match="installed cvxpy solvers"):
        _cvx.check_solver("NO_SUCH_SOLVER")
    assert issubclass(irl_lab.SolverError, RuntimeError)


def _every_public_callable():
    """Every public function, class and public method of irl_lab, its worlds, compounding and plot."""
    import dataclasses

    import irl_lab.compounding
    import irl_lab.worlds

    seen, out = set(), []
    for mod, names in ((irl_lab, irl_lab.__all__), (irl_lab.worlds, irl_lab.worlds.__all__),
                       (irl_lab.compounding, irl_lab.compounding.__all__), (irl_lab.plot, irl_lab.plot.__all__)):
        for name in names:
            obj = getattr(mod, name)
            if id(obj) in seen or not callable(obj) or inspect.ismodule(obj):
                continue
            seen.add(id(obj))
            if inspect.isclass(obj):
                # A result record's fields are data, not options: its constructor is not checked.
                if not (dataclasses.is_dataclass(obj) or issubclass(obj, tuple) or issubclass(obj, Exception)):
                    out.append((name, obj))
                for attr, member in vars(obj).items():
                    if isinstance(member, (classmethod, staticmethod)):
                        member = member.__func__
                    if not attr.startswith("_") and inspect.isfunction(member):
                        out.append((f"{name}.{attr}", member))
            elif inspect.isfunction(obj):
                out.append((f"{mod.__name__.removeprefix('irl_lab').lstrip('.') or 'irl_lab'}.{name}", obj))
    return out


# Arguments that are data, not options, although they have a default: the array a method works on.
DATA_WITH_DEFAULT = set()


def test_options_are_keyword_only_everywhere():
    """After the data arguments a `*`: an option with a default is never positional (issue 18, item 6)."""
    found, checked = [], 0
    for name, f in _every_public_callable():
        for p in inspect.signature(f).parameters.values():
            if p.name in ("self", "cls"):
                continue
            checked += 1
            if p.kind is p.POSITIONAL_OR_KEYWORD and p.default is not p.empty \
                    and f"{name}({p.name})" not in DATA_WITH_DEFAULT:
                found.append(f"{name}({p.name})")
    assert checked > 300
    assert not found, "options that can be passed positionally: " + ", ".join(found)


def test_the_interactive_learners_take_their_loop_settings_by_name():
    """dagger and smile: the world and the expert are data; rounds, rollouts, horizon and rng are named."""
    for f in (irl_lab.dagger, irl_lab.smile):
        params = list(inspect.signature(f).parameters.values())
        assert [p.name for p in params[:2]] == ["mdp", "expert_policy"]
        assert all(p.kind is p.KEYWORD_ONLY for p in params[2:]), f.__name__
