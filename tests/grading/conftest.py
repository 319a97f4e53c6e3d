"""Fixtures for the grading tests.

The grader's command line caps its own address space (``RLIMIT_AS``, see
``irl_lab.grading.host.bound_memory``). Tests call ``main()`` in the pytest
process, so without this fixture the cap outlived them and later tests that start
Chromium (whose V8 reserves far more address space) crashed at start-up.
"""
from __future__ import annotations

import resource

import pytest


@pytest.fixture(autouse=True)
def _restore_address_space_limit():
    before = resource.getrlimit(resource.RLIMIT_AS)
    yield
    if resource.getrlimit(resource.RLIMIT_AS) != before:
        resource.setrlimit(resource.RLIMIT_AS, before)
