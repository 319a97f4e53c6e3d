"""Helpers for the student notebooks, beside :func:`irl_lab.grading.check`.

``keep_going()`` wraps a notebook's example call, so that a function that
crashes there (a stub that still raises, a bug) does not stop *Run All* before
the ``check(...)`` cell that explains what is wrong::

    with keep_going():
        eta = occupancy_measure(example, go_right)
        print(np.round(eta, 3))
    check(occupancy_measure)

Inside the grader's sandbox it changes nothing: the grader runs every cell,
skips failed ones and reports them itself.
"""
from __future__ import annotations

import os
import sys
import traceback

__all__ = ["keep_going"]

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
