"""irl_lab.grading: exercise notebooks, their checks and the sandboxed autograder.

* In a notebook, :func:`check` runs a graded function on the visible example
  cases, in-process, and prints feedback (a convenience, not the grade).
* ``python -m irl_lab.grading grade PATH...`` grades notebooks on hidden cases
  in a sandbox; ``gradescope`` builds a Gradescope autograder; ``assign``
  turns solution sources into student notebooks. See ``exercises/README.md``.

Nothing outside this package imports it, and it imports nothing that runs
student code except :mod:`irl_lab.grading.sandbox`.
"""
from .notebook import check, keep_going

__all__ = ["check", "keep_going"]
