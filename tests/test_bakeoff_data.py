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
    return res.paired_difference(a, b, m, key)


def beats(res, a, b, m, key="fraction"):
    """``a`` beats ``b`` beyond the 95% interval of the paired difference."""
    return _diff(res, a, b, m, key)[1] > 0


def tie(res, a, b, m, key="fraction"):
    """The 95% interval of ``a - b`` contains zero."""
    _, lo, hi, _ = _diff(res, a, b, m, key)
    return lo <= 0 <= hi


def mean(res, meth, m, key="fraction"):
    return res.interval(key)[meth][0][res.ms.index(m)]


CLAIMS: list = []


def claim(text):
    """Register the decorated check as the test of the chapter sentence ``text``."""
    def deco(fn):
        CLAIMS.append((text, fn))
        return fn
    return deco


def _normalise(s: str) -> str:
    return re.sub(r"\s+", " ", s)


@pytest.mark.parametrize("text, check", CLAIMS, ids=[t[:60] for t, _ in CLAIMS])
def test_chapter_claim(bake, text, check):
    assert _normalise(text) in _normalise(CHAPTER.read_text()), "the sentence is no longer in chapter 8"
    assert check(bake), text


def test_every_bullet_of_the_bakeoff_reading_is_checked():
    # The bullets under "What the intervals say" are the chapter's ranking sentences:
    # each must contain at least one checked claim.
    text = CHAPTER.read_text()
    section = text.split("What the intervals say:", 1)[1].split("The last cell recomputes", 1)[0]
    bullets = [_normalise(b) for b in re.split(r"\n\* ", "\n" + section.strip()) if b.strip()]
    assert len(bullets) >= 5
    for b in bullets:
        assert any(_normalise(t) in b for t, _ in CLAIMS), f"unchecked bullet: {b[:80]}"
