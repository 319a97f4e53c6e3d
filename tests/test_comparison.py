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
    w = irl_lab.worlds.abbeel_ng(8, 4, rng=np.random.default_rng(0), gamma=0.9)
    tests = [irl_lab.worlds.abbeel_ng(8, 4, rng=np.random.default_rng(0), gamma=0.9)]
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
    w = irl_lab.worlds.abbeel_ng(8, 4, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown method"):
        irl_lab.bakeoff(w, [1], rng, methods=["GAIL"])
    with pytest.raises(ValueError, match="m must be"):
        irl_lab.bakeoff(w, [0], rng)
    with pytest.raises(ValueError, match="rng"):
        irl_lab.bakeoff(w, [1], 0)
