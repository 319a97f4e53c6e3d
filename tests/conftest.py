"""Shared pytest fixtures for the irl_lab suite.

Hypothesis strategies live in :mod:`tests.strategies` and dense reference
computations in :mod:`tests.reference`; import them explicitly. This file
holds fixtures and the marks of the suite's lanes (browser, sandbox); it
changes no global settings, so it cannot alter how other test modules behave.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with a fixed seed: tests using it are deterministic."""
    return np.random.default_rng(20240421)


# The suite's lanes (`make test-fast` runs `-m "not slow and not browser and not sandbox"`).
# Whole folders are marked here so that a new test file lands in the right lane without
# anyone remembering to mark it; `slow` is marked by hand on the tests it applies to.
_TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        try:
            rel = Path(str(item.fspath)).resolve().relative_to(_TESTS)
        except ValueError:
            continue
        if rel.parts[0] == "book" or rel.name == "test_lab.py":
            item.add_marker(pytest.mark.browser)
        if rel.parts[0] == "grading":
            item.add_marker(pytest.mark.sandbox)
