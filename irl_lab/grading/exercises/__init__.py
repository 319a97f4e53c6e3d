"""The exercises, one module each, and the registry that lists them.

Each module defines ``EXERCISE``, an :class:`irl_lab.grading.framework.Exercise`
with its graded functions, their hidden-case generators, judges and feedback.
The registry below is explicit: a module counts once it is named in
``_MODULES``; importing a module has no side effect.

Adding an exercise
------------------
1. Write ``solutions/NN_name.solution.md`` (copy ``02_policy_value.solution.md``):
   explain the task, link the chapter, wrap each solution in
   ``### BEGIN SOLUTION`` / ``### END SOLUTION``, show visible examples and a
   ``check(my_function)`` cell.
2. Write ``irl_lab/grading/exercises/<topic>.py`` (``policy_value.py`` is the
   worked example): per graded function, a case generator per check (random
   small MDPs, worlds or data sets from ``rng`` only), a ``visible`` function
   (fixed public seed) and a judge that configures
   :func:`irl_lab.grading.framework.judge_numeric`. Say what the student may use in ``allow``
   (the sandbox's irl_lab holds exactly that) and what must never be reachable
   in ``forbidden``.
3. Add the module to ``_MODULES`` below.
4. ``python -m irl_lab.grading assign NN_name``; commit the solution source and
   the generated notebook; add wrong submissions under
   ``tests/grading/submissions/wrong/`` with their expected scores.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..framework import Exercise, GradedFunction, case_seed
from . import (after_max_margin, imitation_learning, max_margin_irl, max_margin_objective, maximum_margin_planning,
               policy_value, svm_analogy)

__all__ = ["exercise", "exercises", "graded_function", "hidden_cases"]

_MODULES = (imitation_learning, policy_value, max_margin_objective, svm_analogy, max_margin_irl,
            maximum_margin_planning, after_max_margin)


def _build(modules) -> dict:
    """name -> Exercise; graded-function names unique across exercises, check titles within one."""
    registry: dict = {}
    taken: set = set()
    for m in modules:
        ex = m.EXERCISE
        if ex.name in registry:
            raise ValueError(f"exercise {ex.name!r} is registered twice")
        for f in ex.functions:
            if f.name in taken:
                raise ValueError(f"graded function {f.name!r} already belongs to another exercise")
            taken.add(f.name)
            titles = [c.title for c in f.checks]
            if len(set(titles)) != len(titles):
                raise ValueError(f"{f.name}: check titles must be unique")
        registry[ex.name] = ex
    return registry


_REGISTRY: dict = _build(_MODULES)


def exercises() -> dict:
    return dict(_REGISTRY)


def exercise(name: str) -> Exercise:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown exercise {name!r}; known: {', '.join(sorted(_REGISTRY))}") from None


def graded_function(name: str) -> GradedFunction:
    for ex in _REGISTRY.values():
        for f in ex.functions:
            if f.name == name:
                return f
    raise KeyError(f"{name!r} is not a graded function")


@lru_cache(maxsize=512)
def _hidden(secret: bytes, exercise_name: str, function: str, title: str, submission: str) -> tuple:
    f = exercise(exercise_name).function(function)
    chk = next(c for c in f.checks if c.title == title)
    rng = np.random.default_rng(case_seed(secret, "hidden", exercise_name, function, title, submission))
    return tuple(chk.cases(rng))


def hidden_cases(exercise_name: str, function: str, title: str, secret: bytes, *, submission: str = "") -> tuple:
    """The hidden cases of one check for one submission.

    Seeded from the secret, the exercise, the function, the check and the
    submission's digest (:func:`irl_lab.grading.runner.submission_digest`): the same
    file always gets the same cases, another file other ones, so cases leaked by one
    submission answer nothing in the next. Cached, so identical copies in a batch
    generate them once.
    """
    return _hidden(secret, exercise_name, function, title, submission)
