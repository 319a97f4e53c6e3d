"""Helpers for the student notebooks: :func:`check` and :func:`keep_going`.

``check(occupancy_measure)`` runs a graded function on its visible cases, in the
notebook's own process, against the grader's judge (a convenience, not the grade).

``keep_going()`` wraps a notebook's example call, so that a function that
crashes there (a stub that still raises, a bug) does not stop *Run All* before
the ``check(...)`` cell that explains what is wrong::

    with keep_going():
        eta = occupancy_measure(example, go_right)
        print(np.round(eta, 3))
    check(occupancy_measure)

Inside the grader's sandbox neither is this module: the sandbox's ``irl_lab.grading``
is a stub (see :mod:`irl_lab.grading.edition`) whose ``check`` does nothing and whose
``keep_going`` swallows nothing.
"""
from __future__ import annotations

import os
import sys
import traceback
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

from .exercises import graded_function
from .framework import public_name
from .sandbox.isolation import SANDBOX_ENV_FLAG
from .sandbox.traps import GradingTrapError

__all__ = ["check", "CheckReport", "keep_going"]


@dataclass
class CheckReport:
    """What :func:`check` found; truthy when every visible case passed."""

    name: str
    passed: int
    total: int
    lines: list
    skipped: bool = False
    #: Whether :func:`check` has printed it already (then IPython does not display it again).
    printed: bool = False

    def __bool__(self) -> bool:
        return not self.skipped and self.passed == self.total

    def __str__(self) -> str:
        return "\n".join(self.lines)

    def _repr_pretty_(self, p, cycle) -> None:  # IPython's pretty printer: the report, not the dataclass
        p.text(str(self))

    def _ipython_display_(self) -> None:
        """``check(f)`` as a cell's last line: the report was printed, so show nothing more
        (no second copy, no ``Out[n]``); a ``check(f, quiet=True)`` report is shown once."""
        if not self.printed:
            print(self)
            self.printed = True


def _function_of(entry: str):
    """The library function a registry entry names (None for a class or a missing name),
    found through the source graph so renamed modules still resolve."""
    import importlib
    import types

    from .edition import EditionError, source_graph

    try:
        key = source_graph().lookup(entry)
    except EditionError:
        return None
    if key[0] == "def":
        obj = getattr(importlib.import_module(key[1]), key[2], None)
    elif key[0] == "method":
        obj = getattr(getattr(importlib.import_module(key[1]), key[2], None), key[3], None)
    else:
        return None
    return obj if isinstance(obj, types.FunctionType) else None


def _upstream_references(f, gf):
    """Context manager: while ``f`` runs, the graded functions ``gf`` uses are the reference
    ones in ``f``'s globals, as in grading (one mistake costs once)."""
    import contextlib

    import irl_lab

    @contextlib.contextmanager
    def cm():
        g = getattr(f, "__globals__", None)
        saved = {}
        if isinstance(g, dict):
            for name in gf.uses:
                if name in g and hasattr(irl_lab, name):
                    saved[name] = g[name]
                    g[name] = getattr(irl_lab, name)
        try:
            yield sorted(saved)
        finally:
            for name, v in saved.items():
                g[name] = v

    return cm()


def _trap_forbidden(targets: Sequence[str]):
    """Context manager: swap the code of ``targets`` for a trap in this process, then restore it."""
    import builtins
    import contextlib

    from .sandbox.traps import trap_code

    @contextlib.contextmanager
    def cm():
        hits: list = []
        saved = []

        def handler(target):
            hits.append(target)
            raise GradingTrapError(f"{public_name(target)} is the reference of the function being graded")

        old = getattr(builtins, "__irl_lab_trap__", None)
        builtins.__irl_lab_trap__ = handler
        try:
            done = set()
            for t in targets:
                fn = _function_of(t)
                if fn is not None and id(fn) not in done:
                    done.add(id(fn))
                    saved.append((fn, fn.__code__))
                    fn.__code__ = trap_code(fn, t)
            yield hits
        finally:
            for fn, code in saved:
                fn.__code__ = code
            if old is None:
                del builtins.__irl_lab_trap__
            else:
                builtins.__irl_lab_trap__ = old

    return cm()


def check(function, fn: Optional[Callable] = None, *, quiet: bool = False) -> CheckReport:
    """Run a graded function on its visible example cases and print feedback (once: the
    returned report is not displayed again by IPython).

    ``check(occupancy_measure)`` or ``check("occupancy_measure", my_fn)``. The
    function runs in this process (fast; this is your own notebook), against
    the same judge the grader uses on the hidden cases, with the graded
    reference trapped as it is in grading. Passing here does not guarantee
    full marks: the hidden cases are other, random MDPs.
    """
    from .sandbox.wire import BadOutput

    if isinstance(function, str):
        name, f = function, fn
    else:
        f = function
        name = getattr(function, "__name__", "")
    gf = graded_function(name)
    if os.environ.get(SANDBOX_ENV_FLAG):
        return CheckReport(name, 0, 0, [f"check({name}) is skipped while grading"], skipped=True)
    if not callable(f):
        raise TypeError(f"check needs the function to test, got {type(f).__name__}")
    cases = gf.visible()
    lines, passed = [], 0
    for i, case in enumerate(cases, 1):
        gf.expected(case)  # computed (and cached) before the reference is trapped
        args, kwargs = case.materialised()
        problem = None
        targets = tuple(dict.fromkeys((gf.reference_name,) + tuple(gf.forbidden)))
        with _trap_forbidden(targets) as hits, _upstream_references(f, gf):
            try:
                ret = f(*args, **kwargs)
            except NotImplementedError:
                problem = "not implemented yet (it raises NotImplementedError)"
            except GradingTrapError:
                problem = None
            except Exception as exc:  # the student's own bug: report it briefly
                problem = f"raised {type(exc).__name__}: {exc}"
        if hits:
            problem = (f"calls {public_name(hits[0])}, the reference of the function being graded: "
                       f"in grading this scores 0. Allowed: {gf.allowed}")
        if problem is None:
            try:
                problem = gf.judge(case, gf.to_data(ret))
            except BadOutput as exc:
                problem = str(exc)
        if problem is None:
            passed += 1
            lines.append(f"  ✓ case {i} ({case.label})")
        else:
            lines.append(f"  ✗ case {i} ({case.label}): {problem}")
    head = f"{name}: {passed}/{len(cases)} visible cases passed"
    if passed == len(cases):
        head += " — now the hidden cases decide"
    report = CheckReport(name, passed, len(cases), [head] + lines)
    if not quiet:
        print(report)
        report.printed = True
    return report


# The variable the sandbox sets for student code (= sandbox.SANDBOX_ENV_FLAG,
# spelt out so this module imports nothing that runs student code).
_SANDBOX_ENV = "IRL_LAB_GRADING_SANDBOX"


class keep_going:
    """Context manager: report an exception of the example inside it briefly, and carry on.

    ``NotImplementedError`` (a function not written yet) prints one line; any
    other ``Exception`` prints its traceback, as Jupyter would, then a line
    saying the notebook goes on. ``KeyboardInterrupt`` and ``SystemExit`` are
    never swallowed, and nothing is swallowed while grading.
    """

    def __init__(self, file=None):
        self.file = file

    def __enter__(self) -> "keep_going":
        return self

    def __exit__(self, etype, exc, tb) -> bool:
        if exc is None or not isinstance(exc, Exception) or os.environ.get(_SANDBOX_ENV):
            return False
        out = self.file or sys.stdout
        if isinstance(exc, NotImplementedError):
            print("⚠ not implemented yet (it raises NotImplementedError): this example is skipped; "
                  "the notebook goes on to check().", file=out)
            return True
        err = self.file or sys.stderr
        err.write("".join(traceback.format_exception(etype, exc, tb)))
        err.flush()
        print(f"⚠ this example stopped with {etype.__name__} (traceback above); the notebook goes on, "
              "and check() below runs your function on the visible cases.", file=out)
        return True
