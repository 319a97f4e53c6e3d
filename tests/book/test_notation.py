"""One notation: the symbols of book/glossary.md's notation table mean one thing each.

The checks read the sources (every chapter, the glossary, the exercise solution
sources); they need no build.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SOURCES = sorted(REPO.glob("book/0[0-9]_*.md")) + [REPO / "book" / "glossary.md", REPO / "book" / "intro.md"] \
    + sorted(REPO.glob("solutions/*.solution.md"))


def _math_hits(pattern: str) -> list[str]:
    rx = re.compile(pattern)
    return [f"{p.relative_to(REPO)}:{i}: {line.strip()[:90]}" for p in SOURCES
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1) if rx.search(line)]


def test_sources_exist():
    assert len(list(REPO.glob("solutions/*.solution.md"))) == 7
    assert len(SOURCES) >= 19


def test_theta_star_is_only_the_true_weights():
    """The starred theta is the true weights, written \\theta^\\star; what an algorithm
    returns is \\hat\\theta. The asterisk form (the lecture's) and \\theta^\\star / t^\\star
    (the margin problem's solution scaled) must not come back."""
    assert not _math_hits(r"\\theta\^\*|\\theta\^\{\*\}"), _math_hits(r"\\theta\^\*|\\theta\^\{\*\}")
    bad = _math_hits(r"\\theta\^\\star\s*/\s*t\^\\star|\(\\theta\^\\star,")
    assert not bad, bad


def test_lambda_is_only_a_regulariser():
    """Mixture weights are omega; lambda with an index or a star would be a mixture weight."""
    bad = _math_hits(r"\\lambda_[ijn]\b|\\lambda_\{?[ijn]\}?|\\lambda\^\\star|\\pi_\\lambda|\\lambda \\in \\Delta")
    assert not bad, bad


def test_alpha_is_only_dual_multipliers():
    """Step sizes are kappa, the projection step nu; alpha is left to Lagrange multipliers."""
    bad = _math_hits(r"\\alpha_t|\\alpha\s*g\b|\\bar\\mu_\{i-1\} \+ \\alpha")
    assert not bad, bad


def test_no_eq_39_40_placement():
    """The lecture's eq. 39 puts 1/2 on the regulariser and lambda on the hinge sum; the
    book's placement is eq. 40's, and says so."""
    bad = _math_hits(r"39[–-]40")
    assert not bad, bad


@pytest.mark.parametrize("symbol", [r"\theta^\star", r"\hat\theta", r"\lambda", r"\omega", r"\alpha_i",
                                    r"\kappa", r"\nu_i", r"\beta_d", r"\rho", r"\tau"])
def test_glossary_notation_table(symbol):
    text = (REPO / "book" / "glossary.md").read_text(encoding="utf-8")
    table = text.split("## Notation", 1)[1].split("## Terms", 1)[0]
    rows = [r for r in table.splitlines() if r.startswith("| $")]
    assert any(symbol in r.split("|")[1] for r in rows), f"{symbol} has no row in the notation table"
