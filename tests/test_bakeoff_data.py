"""The committed bake-off data (book/data/bakeoff.json) and the sentences chapter 8 prints about it.

* The data are what the library computes: a few cells are recomputed with
  ``irl_lab.comparison.bakeoff_cell`` and compared row by row (the cheap
  methods in several cells, every method in one cell).
* Every cell has at least twenty worlds, as the chapter says.
* Every ranking sentence of chapter 8's bake-off section is listed in
  ``CLAIMS`` with a check against the committed table: the sentence must be in
  the chapter word for word (so that editing it without re-checking it fails
  here), and its check must hold (for example, that the method called best
  is best beyond its interval: the paired difference's 95% interval excludes 0).

When ``irl_lab`` changes a result, rerun ``benchmarks/bakeoff.py --out book/data``
(about an hour on two shared cores) and re-read the sentences.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import irl_lab
from irl_lab.comparison import bakeoff_cell, bakeoff_results_from_rows

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "book" / "data" / "bakeoff.json"
CHAPTER = REPO / "book" / "08_after_max_margin.md"
CONCLUSION = REPO / "book" / "09_conclusion.md"
FEATURE_MATCHING = ("max-margin", "projection", "MaxEnt", "MWAL", "LPAL")
REWARD_LEARNERS = ("LP-IRL", "max-margin", "projection", "MMP", "MaxEnt", "MWAL", "LPAL")


@pytest.fixture(scope="module")
def raw():
    return json.loads(DATA.read_text())


@pytest.fixture(scope="module")
def bake(raw):
    return bakeoff_results_from_rows(raw["rows"])


def _committed(raw, family, w, m):
    return {r["method"]: r for r in raw["rows"] if r["family"] == family and r["world"] == w and r["m"] == m}


def _check_rows(raw, family, w, m, methods, rtol):
    stored = _committed(raw, family, w, m)
    fresh = bakeoff_cell(family, w, m, seed=raw["settings"]["seed"], held_out=raw["settings"]["held_out"],
                         methods=methods)
    assert [r["method"] for r in fresh] == list(methods)
    for r in fresh:
        s = stored[r["method"]]
        for key in ("fraction", "transfer"):
            if np.isnan(s[key]):
                assert np.isnan(r[key]), (family, w, m, r["method"], key)
            else:
                assert r[key] == pytest.approx(s[key], rel=rtol, abs=rtol), (family, w, m, r["method"], key)


CHEAP = ("BC (uniform)", "BC (nearest)", "DAgger")


@pytest.mark.parametrize("family, w, m", [("abbeel_ng", 0, 1), ("abbeel_ng", 7, 50), ("terrain", 3, 5),
                                           ("abbeel_ng_64", 1, 5)])
def test_committed_cells_are_what_the_library_computes(raw, family, w, m):
    _check_rows(raw, family, w, m, CHEAP, 1e-9)


def test_one_committed_cell_with_every_method(raw):
    # Every method, transfer included, on one terrain cell (the solvers are deterministic;
    # the tolerance allows for their reduced-accuracy stops).
    _check_rows(raw, "terrain", 11, 5, irl_lab.METHODS, 1e-4)


def test_every_cell_has_twenty_worlds(raw, bake):
    s = raw["settings"]
    assert s["worlds"] >= 20
    assert set(bake) == set(irl_lab.comparison.BAKEOFF_FAMILIES)
    for family, res in bake.items():
        assert res.ms == tuple(s["ms"][family])
        want = irl_lab.comparison.SCALING_METHODS if family == "abbeel_ng_64" else irl_lab.METHODS
        assert res.methods == tuple(want)
        for meth in res.methods:
            for m in res.ms:
                worlds = res.values(meth, m)
                assert sorted(worlds) == list(range(s["worlds"])), (family, meth, m)


# ------------------------------------------------------------------ the claims
def _diff(res, a, b, m, key="fraction"):
    return res.paired_difference(a, b, m, key=key)


def beats(res, a, b, m, key="fraction"):
    """``a`` beats ``b`` beyond the 95% interval of the paired difference."""
    return _diff(res, a, b, m, key)[1] > 0


def tie(res, a, b, m, key="fraction"):
    """The 95% interval of ``a - b`` contains zero."""
    _, lo, hi, _ = _diff(res, a, b, m, key)
    return lo <= 0 <= hi


def mean(res, meth, m, key="fraction"):
    return res.interval(key=key)[meth][0][res.ms.index(m)]


CLAIMS: list = []


def claim(text, chapter=CHAPTER):
    """Register the decorated check as the test of the sentence ``text`` of ``chapter`` (default: chapter 8)."""
    def deco(fn):
        CLAIMS.append((text, fn, chapter))
        return fn
    return deco


def _normalise(s: str) -> str:
    return re.sub(r"\s+", " ", s)


@pytest.mark.parametrize("text, check, chapter", CLAIMS, ids=[t[:60] for t, _, _ in CLAIMS])
def test_chapter_claim(bake, text, check, chapter):
    assert _normalise(text) in _normalise(chapter.read_text()), f"the sentence is no longer in {chapter.name}"
    assert check(bake), text


def test_every_bullet_of_the_bakeoff_reading_is_checked():
    # The bullets under "What the intervals say" are the chapter's ranking sentences:
    # each must contain at least one checked claim.
    text = CHAPTER.read_text()
    section = text.split("What the intervals say:", 1)[1].split("The last cell recomputes", 1)[0]
    bullets = [_normalise(b) for b in re.split(r"\n\* ", "\n" + section.strip()) if b.strip()]
    assert len(bullets) >= 5
    for b in bullets:
        assert any(_normalise(t) in b for t, _, _ in CLAIMS), f"unchecked bullet: {b[:80]}"


FAMS = ("abbeel_ng", "terrain")


@claim("At $m = 1$ three of the four intervals of DAgger $-$ BC (nearest) and SMILe $-$ BC (nearest) contain zero "
       "(printed above); the fourth, SMILe on the Abbeel & Ng worlds, misses it by less than 0.001")
def _control(b):
    ties = {(f, meth): tie(b[f], meth, "BC (nearest)", 1) for f in FAMS for meth in ("DAgger", "SMILe")}
    lo = _diff(b["abbeel_ng"], "SMILe", "BC (nearest)", 1)[1]
    return sum(ties.values()) == 3 and not ties["abbeel_ng", "SMILe"] and 0 < lo < 0.001


@claim("Their half-widths, a few hundredths on the Abbeel & Ng worlds and up to a tenth on terrain")
def _control_noise(b):
    half = {f: [(_diff(b[f], meth, "BC (nearest)", 1)[2] - _diff(b[f], meth, "BC (nearest)", 1)[1]) / 2
                for meth in ("DAgger", "SMILe")] for f in FAMS}
    return all(0.005 < h < 0.05 for h in half["abbeel_ng"]) and 0.05 < max(half["terrain"]) <= 0.1


@claim("behaviour cloning is below every other method beyond the interval at $m = 1$ and $m = 5$, on both families "
       "and at $64\\times64$")
def _bc_uniform_last(b):
    cells = [(b[f], m) for f in FAMS for m in (1, 5)] + [(b["abbeel_ng_64"], 5)]
    return all(beats(res, o, "BC (uniform)", m) for res, m in cells for o in res.methods if o != "BC (uniform)")


@claim("With the nearest-cell fallback, no method beats it beyond the interval at $m = 50$ on either family")
def _bc_nearest_unbeaten(b):
    return not any(beats(b[f], o, "BC (nearest)", 50) for f in FAMS for o in b[f].methods if o != "BC (nearest)")


@claim("DAgger is not better than BC (nearest) beyond the interval at any $m$ on either family")
def _dagger_not_better(b):
    return not any(beats(b[f], "DAgger", "BC (nearest)", m) for f in FAMS for m in b[f].ms)


@claim("SMILe, which trains each round's learner on that round's data alone, is below BC (nearest) beyond the "
       "interval at $m = 50$ on both families")
def _smile_behind(b):
    return all(beats(b[f], "BC (nearest)", "SMILe", 50) for f in FAMS)


@claim("On the Abbeel & Ng worlds, BC (nearest) beats each of the five feature-matching methods (max-margin, "
       "projection, MaxEnt, MWAL, LPAL) beyond the interval at every $m$")
def _bc_beats_feature_matching(b):
    res = b["abbeel_ng"]
    return all(beats(res, "BC (nearest)", o, m) for o in FEATURE_MATCHING for m in res.ms)


@claim("Max-margin, projection and LPAL, which aim at the same estimate without a regulariser, are within each "
       "other's intervals at every $m$")
def _feature_matching_tie(b):
    res = b["abbeel_ng"]
    trio = ("max-margin", "projection", "LPAL")
    return all(tie(res, x, y, m) for i, x in enumerate(trio) for y in trio[i + 1:] for m in res.ms)


@claim("it is below LPAL beyond the interval at $m = 5$ and $m = 50$ on the terrain training maps")
def _maxent_behind_lpal(b):
    return all(beats(b["terrain"], "LPAL", "MaxEnt", m) for m in (5, 50))


@claim("On the terrain training maps, MMP is the best method at $m = 1$ and $m = 5$, beyond the interval against "
       "every other method")
def _mmp_terrain(b):
    res = b["terrain"]
    return all(beats(res, "MMP", o, m) for o in res.methods if o != "MMP" for m in (1, 5))


@claim("On the Abbeel & Ng worlds at $m = 1$ it fails outright on some worlds (a fraction below 0.5)")
def _mmp_fails(b):
    return min(b["abbeel_ng"].values("MMP", 1).values()) < 0.5


@claim("Only the seven methods that return $\\theta$ can be scored on the held-out maps. MMP transfers best at "
       "$m = 1$ and $m = 5$, beyond the interval against every other reward learner; at $m = 50$ LPAL has the highest "
       "mean, but MMP, projection and max-margin are within its interval")
def _transfer(b):
    res = b["terrain"]
    learners = [mt for mt in res.methods if res.values(mt, res.ms[0], key="transfer")]
    if sorted(learners) != sorted(REWARD_LEARNERS):
        return False
    small = all(beats(res, "MMP", o, m, "transfer") for o in learners if o != "MMP" for m in (1, 5))
    top = max(learners, key=lambda mt: mean(res, mt, 50, "transfer")) == "LPAL"
    within = {o for o in learners if o != "LPAL" and tie(res, "LPAL", o, 50, "transfer")}
    return small and top and within == {"MMP", "projection", "max-margin"}


@claim("its mean on the training maps moves by less than 0.01 between $m = 1$ and $m = 50$")
def _mwal_flat(b):
    res = b["terrain"]
    means = [mean(res, "MWAL", m) for m in res.ms]
    return max(means) - min(means) < 0.01


@claim("it is below LPAL, which solves the same game exactly, beyond the interval at every $m$")
def _mwal_behind_lpal(b):
    res = b["terrain"]
    return all(beats(res, "LPAL", "MWAL", m) for m in res.ms)


@claim("Among the six methods that scale, BC (uniform) is far behind, BC (nearest) and DAgger are within each "
       "other's intervals at $m = 5$, and both are ahead of SMILe and projection beyond the interval")
def _scale(b):
    res = b["abbeel_ng_64"]
    far = all(mean(res, o, 5) - mean(res, "BC (uniform)", 5) > 0.5 for o in res.methods if o != "BC (uniform)")
    ahead = all(beats(res, x, y, 5) for x in ("BC (nearest)", "DAgger") for y in ("SMILe", "projection"))
    return far and tie(res, "BC (nearest)", "DAgger", 5) and ahead


@claim("MWAL, which pays one planner call per round, is the slowest method on the Abbeel & Ng worlds, beyond the "
       "interval against every other")
def _mwal_slowest(b):
    res = b["abbeel_ng"]
    return all(beats(res, "MWAL", o, m, "seconds") for o in res.methods if o != "MWAL" for m in res.ms)


@claim("cloning with the nearest-cell fallback is among the best on the training worlds, the feature-matching "
       "methods are limited by their estimate of $\\mu_E$, and only the reward learners transfer, MMP best at small $m$")
def _summary(b):
    return _bc_nearest_unbeaten(b) and _bc_beats_feature_matching(b) and _transfer(b)


@claim("cloning with the nearest-cell fallback is among the best on the training worlds, that the feature-matching "
       "methods are limited by their estimate of $\\mu_E$, and that only the reward learners transfer, MMP best at "
       "small $m$", CONCLUSION)
def _conclusion_recap(b):
    return _summary(b)


@claim("on the terrain maps, MMP is the best method at $m = 1$ and $m = 5$, on the training maps and on held-out ones",
       CONCLUSION)
def _conclusion_mmp(b):
    res = b["terrain"]
    return _mmp_terrain(b) and all(beats(res, "MMP", o, m, "transfer") for o in REWARD_LEARNERS if o != "MMP"
                                   for m in (1, 5))
