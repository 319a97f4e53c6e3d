"""One meaning per result field (issue 18, item 7): the vocabulary of :mod:`irl_lab.history`.

``values`` is V(s) of shape (S,), ``q_values`` Q(s, a) of shape (S, A), ``objective`` a float and
``history`` a :class:`irl_lab.History` of equal-length per-iteration arrays, in every result.
Every public result record of the library is found by walking the ``__all__`` of its modules, so
a new result is checked the day it is exported: statically (its annotations) and at run time (a
real instance from a small world, one per method).
"""
from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import typing
import warnings

import numpy as np
import pytest

import irl_lab
from irl_lab import History

# The fields the vocabulary gives one meaning.
VOCABULARY = ("values", "q_values", "objective", "history", "policy_values")


def _public_results() -> dict[str, type]:
    """Every dataclass or NamedTuple named in the ``__all__`` of irl_lab or one of its library modules."""
    mods = [irl_lab] + [importlib.import_module(m.name)
                        for m in pkgutil.walk_packages(irl_lab.__path__, prefix="irl_lab.")
                        if not m.name.startswith("irl_lab.grading") and "._" not in m.name]
    out = {}
    for mod in mods:
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if isinstance(obj, type) and obj.__module__.startswith("irl_lab") and (
                    dataclasses.is_dataclass(obj) or (issubclass(obj, tuple) and hasattr(obj, "_fields"))):
                out[f"{obj.__module__}.{obj.__name__}"] = obj
    return out


def _field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)] if dataclasses.is_dataclass(cls) else list(cls._fields)


def _hints(cls: type) -> dict:
    return typing.get_type_hints(cls)


RESULTS = _public_results()


def test_the_walk_finds_the_results():
    names = {c.__name__ for c in RESULTS.values()}
    assert {"PlanningResult", "SoftPlanningResult", "MaxEntResult", "MaxMarginResult", "MMPResult", "LPALResult",
            "MWALResult", "DaggerResult", "SmileResult", "LPIRLResult", "SVMResult", "FiniteSoftResult",
            "CompoundingResult", "GridWorld"} <= names
    assert len(RESULTS) >= 30


@pytest.mark.parametrize("qualname", sorted(RESULTS))
def test_vocabulary_fields_are_declared_with_their_one_type(qualname):
    """history: a History subclass; objective: float; values and q_values: arrays; nothing else."""
    cls = RESULTS[qualname]
    if issubclass(cls, History):
        for name, hint in _hints(cls).items():
            assert hint is np.ndarray, f"{qualname}.{name}: every field of a history is an array, got {hint}"
        return
    hints = _hints(cls)
    for name in _field_names(cls):
        hint = hints.get(name)
        if name == "history":
            assert isinstance(hint, type) and issubclass(hint, History), f"{qualname}.history is {hint}, not a History"
        elif name == "objective":
            assert hint is float, f"{qualname}.objective is {hint}, not float (the final value; per iteration: history)"
        elif name in ("values", "q_values"):
            assert hint is np.ndarray, f"{qualname}.{name} is {hint}"
        elif name.endswith("_history"):
            pytest.fail(f"{qualname}.{name}: per-iteration records go in history")
        # A History-typed field of another name (MMPResult.steps) is checked like history at run time.


# ------------------------------------------------------------------ run-time instances
def _world():
    w = irl_lab.worlds.gridworld(3, 4, slip=0.1)
    theta = np.random.default_rng(1).normal(size=w.mdp.n_features)
    pi = irl_lab.policy_iteration(w.mdp, theta=theta)
    mu = irl_lab.feature_expectations(w.mdp, pi.policy)
    return w.mdp, theta, pi.policy, mu


def _instances():
    """(label, result) for every method of every result with a vocabulary field."""
    mdp, theta, expert, mu = _world()
    rng = np.random.default_rng(0)
    traj = irl_lab.sample_trajectories(mdp, expert, 4, 6, np.random.default_rng(2))
    demo = irl_lab.Demonstration.from_policy(mdp, expert)
    X = np.array([[2.0, 1.0], [1.0, 2.0], [-1.0, -1.5], [-2.0, -0.5]])
    y = np.array([1, 1, -1, -1])
    out = [
        ("value_iteration", irl_lab.value_iteration(mdp, theta=theta)),
        ("policy_iteration", irl_lab.policy_iteration(mdp, theta=theta)),
        ("soft newton", irl_lab.soft_value_iteration(mdp, theta=theta)),
        ("soft sweeps", irl_lab.soft_value_iteration(mdp, theta=theta, method="sweeps")),
        ("soft finite", irl_lab.soft_value_iteration_finite(mdp, 5, theta=theta)),
        ("maxent", irl_lab.maxent_irl(mdp, mu, max_iter=15)),
        ("maxent trajectories", irl_lab.maxent_irl(mdp, traj, max_iter=15, l2=0.1)),
        ("maxent finite", irl_lab.maxent_irl(mdp, mu, max_iter=5, horizon=6)),
        ("loss-augmented", irl_lab.loss_augmented_planning(mdp, irl_lab.hamming_loss(mdp, expert), theta=theta)),
        ("lp_irl", irl_lab.lp_irl(mdp, expert)),
        ("soft_svm", irl_lab.soft_svm(X, y, 1.0)),
        ("lpal", irl_lab.lpal(mdp, mu)),
        ("mwal", irl_lab.mwal(mdp, mu, n_iter=6)),
        ("dagger", irl_lab.dagger(mdp, expert, n_iter=3, n_trajectories=2, horizon=5, rng=rng, theta=theta)),
        ("dagger no reward", irl_lab.dagger(mdp, expert, n_iter=2, n_trajectories=1, horizon=3, rng=rng)),
        ("smile", irl_lab.smile(mdp, expert, n_iter=3, n_trajectories=2, horizon=5, rng=rng, theta=theta)),
        ("behaviour cloning", irl_lab.behavior_cloning(mdp, traj)),
    ]
    for method in ("projection", "max-margin", "soft-margin"):
        out.append((f"max_margin_irl {method}", irl_lab.max_margin_irl(mdp, mu, method=method, max_iter=4)))
    out.append(("mmp subgradient", irl_lab.mmp(demo, lam=0.1, n_iter=7, eval_every=3)))
    out.append(("mmp qp", irl_lab.mmp(demo, lam=0.1, method="qp")))
    out.append(("mmp cutting-plane", irl_lab.mmp(demo, lam=0.1, method="cutting-plane", n_iter=6)))
    return mdp, out


@pytest.fixture(scope="module")
def instances():
    return _instances()


def _check_history(label: str, name: str, h) -> None:
    assert isinstance(h, History), f"{label}: .{name} is a {type(h).__name__}, not an irl_lab.History"
    arrays = h.as_dict()
    assert arrays and list(arrays) == list(h.keys())
    for key, arr in arrays.items():
        assert isinstance(arr, np.ndarray) and arr.ndim >= 1, f"{label}: {name}.{key} is not an array"
        assert arr.shape[0] == len(h), f"{label}: {name}.{key} has {arr.shape[0]} rows, the history {len(h)}"
        assert getattr(h, key) is arr
        assert not arr.flags.writeable, f"{label}: {name}.{key} can be written to"


def test_every_instance_speaks_the_vocabulary(instances):
    mdp, runs = instances
    S, A = mdp.n_states, mdp.n_actions
    for label, res in runs:
        names = _field_names(type(res))
        for name in names:
            v = getattr(res, name)
            if name == "values":
                assert isinstance(v, np.ndarray) and v.shape == (S,), f"{label}: values is not V(s) of shape ({S},)"
            elif name == "q_values":
                assert isinstance(v, np.ndarray) and v.shape == (S, A), f"{label}: q_values is not Q(s, a)"
            elif name == "objective":
                assert isinstance(v, float) and not isinstance(v, bool), f"{label}: objective is a {type(v).__name__}"
            elif name == "history":
                _check_history(label, name, v)
            elif isinstance(v, History):
                _check_history(label, name, v)
            elif name == "policy_values" and v is not None:
                assert np.shape(v) == (res.n_iter,), f"{label}: one policy value per round"
            assert not (isinstance(v, (dict, list)) and "history" in name), f"{label}: {name} is a {type(v).__name__}"


def test_every_result_with_a_vocabulary_field_has_an_instance_here(instances):
    """A result exported tomorrow with a ``values`` or a ``history`` must be added to _instances."""
    _, runs = instances
    covered = {type(res) for _, res in runs}
    for qualname, cls in RESULTS.items():
        if issubclass(cls, History):
            continue
        hints = _hints(cls)
        speaks = [n for n in _field_names(cls)
                  if n in VOCABULARY or (isinstance(hints.get(n), type) and issubclass(hints[n], History))]
        if speaks:
            assert cls in covered, f"{qualname} has {speaks} but no instance is checked"


def test_iterative_methods_record_their_iterations(instances):
    """The histories are the method's own: one row per iteration (or per evaluation) it reports."""
    _, runs = instances
    res = dict(runs)
    for label in ("value_iteration", "policy_iteration", "soft newton", "soft sweeps"):
        assert len(res[label].history) == res[label].n_iter >= 1, label
    assert res["value_iteration"].history.keys() == ("residual",)
    assert res["soft newton"].history.keys() == ("residual",)
    assert res["policy_iteration"].history.n_changed[-1] == 0
    for label in ("maxent", "maxent trajectories", "maxent finite"):
        r = res[label]
        assert len(r.history) == r.n_iter >= 2
        assert r.objective == r.history.objective[-1] and r.gap == r.history.gap[-1]
    assert res["maxent"].log_likelihood is None and np.isnan(res["maxent"].history.log_likelihood).all()
    assert res["maxent trajectories"].log_likelihood == res["maxent trajectories"].history.log_likelihood[-1]
    for method, extra in (("projection", {"mu_bar", "alpha"}), ("max-margin", set()), ("soft-margin", {"slack_sum"})):
        r = res[f"max_margin_irl {method}"]
        assert len(r.history) == r.n_iter and {"margin", "distance", "gap"} | extra <= set(r.history.keys())
        np.testing.assert_array_equal(r.history.margin, r.margins)
    sg = res["mmp subgradient"]
    np.testing.assert_array_equal(sg.history.iteration, [0, 3, 6, 7])
    assert len(sg.steps) == 7 and sg.objective == sg.history.objective.min()
    assert len(res["mmp qp"].history) == 1 and len(res["mmp qp"].steps) == 0
    cp = res["mmp cutting-plane"]
    assert len(cp.history) == cp.n_iter and cp.history.upper_bound[-1] == cp.upper_bound
    assert len(res["mwal"].history) == res["mwal"].n_iter == 6
    assert res["mwal"].history.w.shape == (6, irl_lab.worlds.gridworld(3, 4).mdp.n_features)
    assert "history" not in _field_names(irl_lab.LPALResult) and "simplex_iterations" in res["lpal"].solver_stats
    assert res["dagger no reward"].policy_values is None


def test_finite_horizon_values_are_named_by_step(instances):
    mdp, runs = instances
    fin = dict(runs)["soft finite"]
    assert not hasattr(fin, "values") and not hasattr(fin, "q_values")
    assert fin.values_by_step.shape == (6, mdp.n_states) and fin.q_values_by_step.shape == (5, mdp.n_states, mdp.n_actions)


# ------------------------------------------------------------------ the History type
@dataclasses.dataclass(frozen=True, eq=False)
class _Demo(History):
    a: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0))
    b: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0))


def test_a_history_rejects_unequal_rows_and_scalars():
    with pytest.raises(ValueError, match=r"_Demo\.b has 2 rows but a has 3"):
        _Demo(a=[1.0, 2.0, 3.0], b=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"_Demo\.a must be an array"):
        _Demo(a=1.0, b=[1.0])
    h = _Demo(a=[1.0, 2.0], b=np.zeros((2, 3)))
    assert len(h) == 2 and h.keys() == ("a", "b") and h.b.shape == (2, 3)
    assert len(_Demo()) == 0 and len(History()) == 0


def test_a_history_is_a_copy_and_read_only():
    src = np.array([1.0, 2.0])
    h = _Demo(a=src, b=src)
    src[0] = 99.0
    assert h.a[0] == 1.0
    with pytest.raises(ValueError):
        h.a[0] = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        h.a = np.zeros(2)


def test_the_old_spellings_warn_and_still_read(instances):
    """history["key"], DaggerResult/SmileResult.values and MMPResult.*_bound_history: one deprecated release."""
    _, runs = instances
    res = dict(runs)
    mm = res["max_margin_irl projection"]
    with pytest.warns(DeprecationWarning, match=r'history\["gap"\] is deprecated: read history.gap'):
        old = mm.history["gap"]
    assert old is mm.history.gap
    with pytest.raises(KeyError, match="no key 'nope'"):
        mm.history["nope"]
    for label in ("dagger", "smile"):
        with pytest.warns(DeprecationWarning, match="policy_values"):
            assert res[label].values is res[label].policy_values
    cp = res["mmp cutting-plane"]
    with pytest.warns(DeprecationWarning, match="history.lower_bound"):
        assert cp.lower_bound_history is cp.history.lower_bound
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        assert res["mmp qp"].upper_bound_history is None
