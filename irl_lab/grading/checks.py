"""One import for the grader's public helpers (kept for notebooks and tests).

The framework lives in :mod:`irl_lab.grading.framework`, the exercises in
:mod:`irl_lab.grading.exercises`, the in-notebook :func:`check` in
:mod:`irl_lab.grading.notebook`. This module only re-exports them.
"""
from __future__ import annotations

from .exercises import exercise, exercises, graded_function, hidden_cases  # noqa: F401
from .framework import *  # noqa: F401,F403
from .framework import (DEFAULT_SECRET, RTOL, NoSecretError, Case, Check, Exercise, GradedFunction,  # noqa: F401
                        case_seed, public_name, visible_rng, close, diagnose, locate_mismatch, numeric, policy_cases,
                        random_mdp, random_policy, resolve_secret)
from .notebook import CheckReport, check  # noqa: F401
