"""Tests of irl_lab.comparison (the bake-off): the metric, the runner's bookkeeping, and the values it reports."""
from __future__ import annotations

import numpy as np
import pytest

import irl_lab


def test_value_fraction():
    assert irl_lab.value_fraction(0.5, 1.0) == 0.5
    assert irl_lab.value_fraction(-4.0, -2.0) == 0.5      # twice the expert's cost
    assert irl_lab.value_fraction(-2.0, -2.0) == 1.0
    assert np.isnan(irl_lab.value_fraction(1.0, 0.0))


def test_bakeoff_rows_and_values_are_exact(rng):
    w = irl_lab.worlds.abbeel_ng(size=8, macro=4, rng=np.random.default_rng(0), gamma=0.9)
    tests = [irl_lab.worlds.abbeel_ng(size=8, macro=4, rng=np.random.default_rng(0), gamma=0.9)]
    res = irl_lab.bakeoff(w, [1, 3], rng, test_worlds=tests, repeats=2,
                          options={"mwal_iter": 10, "mm_max_iter": 10})
    assert len(res.rows) == len(irl_lab.METHODS) * 2 * 2
    assert set(r["method"] for r in res.rows) == set(irl_lab.METHODS)
    # The expert's value, independently: p0 . V under the true reward, normalised.
    expert = irl_lab.optimal_policy(w.mdp, theta=w.theta)
    v_e = (1 - w.mdp.gamma) * float(w.mdp.initial @ irl_lab.state_values(w.mdp, expert, theta=w.theta))
    assert np.isclose(res.expert_value, v_e)
    for r in res.rows:
        # No policy beats the optimal expert under the true reward.
        assert r["fraction"] <= 1 + 1e-9
        assert r["seconds"] >= 0
        has_theta = r["method"] not in ("BC (uniform)", "BC (nearest)", "DAgger", "SMILe")
        assert np.isfinite(r["transfer"]) == has_theta
    # The test world is the training world here: transfer by planning with theta cannot beat 1.
    assert all(r["transfer"] <= 1 + 1e-9 for r in res.rows if np.isfinite(r["transfer"]))
    table = res.table()
    assert table.count("\n") == len(irl_lab.METHODS) + 1 and "| MaxEnt |" in table
    s = res.summary()
    assert set(s) == set(irl_lab.METHODS) and all(v.shape == (2,) for v in s.values())


def test_bakeoff_bad_input(rng):
    w = irl_lab.worlds.abbeel_ng(size=8, macro=4, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown method"):
        irl_lab.bakeoff(w, [1], rng, methods=["GAIL"])
    with pytest.raises(ValueError, match="m must be"):
        irl_lab.bakeoff(w, [0], rng)
    with pytest.raises(ValueError, match="rng"):
        irl_lab.bakeoff(w, [1], 0)


def _fake_result(values: dict, ms=(1, 5)):
    """A BakeoffResult from {(method, m): [value per repeat]}."""
    rows = [{"method": meth, "m": m, "repeat": r, "fraction": v, "transfer": float("nan"), "seconds": 0.1}
            for (meth, m), vs in values.items() for r, v in enumerate(vs)]
    methods = tuple(mt for mt in irl_lab.METHODS if any(k[0] == mt for k in values))
    return irl_lab.BakeoffResult(rows, methods, tuple(ms), float("nan"))


def test_mean_interval_is_the_student_t_interval():
    from scipy import stats

    xs = np.array([0.9, 0.95, 1.0, 0.85, 0.97])
    mean, lo, hi, n = irl_lab.mean_interval(xs)
    ref = stats.t.interval(0.95, len(xs) - 1, loc=xs.mean(), scale=stats.sem(xs))
    assert n == 5 and np.isclose(mean, xs.mean()) and np.allclose((lo, hi), ref)
    assert irl_lab.mean_interval([np.nan, 2.0]) == (2.0, 2.0, 2.0, 1)
    assert irl_lab.mean_interval([])[3] == 0 and np.isnan(irl_lab.mean_interval([])[0])
    # A wider level gives a wider interval.
    assert irl_lab.mean_interval(xs, level=0.99)[1] < lo
    with pytest.raises(ValueError, match="level"):
        irl_lab.mean_interval(xs, level=1.5)


def test_paired_difference_removes_the_shared_spread():
    # Two methods that differ by exactly 0.01 on worlds whose values spread widely.
    base = [0.2, 0.9, 0.5, 0.7, 0.4]
    res = _fake_result({("BC (nearest)", 1): base, ("DAgger", 1): [b + 0.01 for b in base],
                        ("BC (nearest)", 5): base, ("DAgger", 5): base})
    d, lo, hi, n = res.paired_difference("DAgger", "BC (nearest)", 1)
    assert n == 5 and np.isclose(d, 0.01) and np.isclose(lo, 0.01) and np.isclose(hi, 0.01)
    # Their unpaired intervals overlap almost entirely.
    iv = res.interval()
    assert iv["DAgger"][1][0] < iv["BC (nearest)"][0][0]
    with pytest.raises(ValueError, match="method"):
        res.paired_difference("MWAL", "DAgger", 1)
    with pytest.raises(ValueError, match="m=7"):
        res.values("DAgger", 7)


def test_interval_table_and_rows_round_trip():
    rows = [{"family": "f", "world": w, "m": 1, "method": meth, "fraction": 0.5 + 0.1 * w,
             "transfer": float("nan"), "seconds": 1.0} for w in range(3) for meth in ("LPAL", "BC (uniform)")]
    res = irl_lab.bakeoff_results_from_rows(rows)["f"]
    assert res.methods == ("BC (uniform)", "LPAL") and res.ms == (1,)
    assert sorted(res.values("LPAL", 1)) == [0, 1, 2]
    table = irl_lab.comparison.interval_table([("m=1", res, "fraction", 1), ("tr", res, "transfer", 1)],
                                              methods=("BC (uniform)", "MWAL"))
    half = (irl_lab.mean_interval([0.5, 0.6, 0.7])[2] - irl_lab.mean_interval([0.5, 0.6, 0.7])[1]) / 2
    assert f"| BC (uniform) | 0.600 ± {half:.3f} | – |" in table
    assert "| MWAL | – | – |" in table
    with pytest.raises(ValueError, match="lacks"):
        irl_lab.bakeoff_results_from_rows([{"family": "f"}])
    with pytest.raises(ValueError, match="unknown method"):
        irl_lab.bakeoff_results_from_rows([dict(rows[0], method="GAIL")])
    with pytest.raises(ValueError, match="columns"):
        irl_lab.comparison.interval_table([])


def test_bakeoff_cell_is_reproducible_and_validated():
    a = irl_lab.comparison.bakeoff_cell("abbeel_ng", 3, 1, methods=("BC (uniform)", "BC (nearest)"))
    b = irl_lab.comparison.bakeoff_cell("abbeel_ng", 3, 1, methods=("BC (uniform)", "BC (nearest)"))
    assert [r["fraction"] for r in a] == [r["fraction"] for r in b]
    assert {r["world"] for r in a} == {3} and {r["family"] for r in a} == {"abbeel_ng"}
    c = irl_lab.comparison.bakeoff_cell("abbeel_ng", 4, 1, methods=("BC (uniform)",))
    assert c[0]["fraction"] != a[0]["fraction"]            # another world, another value
    with pytest.raises(ValueError, match="family"):
        irl_lab.comparison.bakeoff_cell("mars", 0, 1)
    with pytest.raises(ValueError, match="w"):
        irl_lab.comparison.bakeoff_world("terrain", -1)
    world, tests = irl_lab.comparison.bakeoff_world("terrain", 0, held_out=2)
    assert world.mdp.n_states == 32 * 32 and len(tests) == 2


def test_interval_table_as_html():
    rows = [{"family": "f", "world": w, "m": 1, "method": "LPAL", "fraction": 0.5 + 0.1 * w,
             "transfer": float("nan"), "seconds": 1.0} for w in range(3)]
    res = irl_lab.bakeoff_results_from_rows(rows)["f"]
    out = irl_lab.comparison.interval_table([("A&N <1>", res, "fraction", 1)], methods=("LPAL",), fmt="html")
    assert out.startswith("<table") and '<th scope="col">A&amp;N &lt;1&gt;</th>' in out
    assert '<tr><th scope="row">LPAL</th><td>0.600 ± ' in out
    with pytest.raises(ValueError, match="fmt"):
        irl_lab.comparison.interval_table([("a", res, "fraction", 1)], fmt="latex")
