"""Who sees which check's result on Gradescope, and when: the instructor's visibility setting.

The setting lives in ``exercises/course.toml`` (or the file given to
``python -m irl_lab.grading gradescope --config``)::

    [visibility]
    default = "after_due_date"                             # every check, unless named below
    "02_policy_value" = "visible"                          # a whole exercise
    "02_policy_value.policy_value" = "visible"             # one graded function
    "02_policy_value.occupancy_measure: edge cases" = "hidden"   # one check

Values are Gradescope's: ``visible`` (shown at once), ``after_due_date``,
``after_published`` and ``hidden`` (never shown to students). The most
specific key wins. Every check is judged on hidden cases, and by default its
result is shown after the due date; until then a student has the instant
``check()`` feedback on the visible cases in the notebook, the notes on running
the notebook, and a line saying how many results come after the due date.
The setting is resolved when the zip is built and travels in its
``autograder.json``.
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Optional

from . import checks as C

__all__ = ["VALUES", "DEFAULT", "CONFIG", "load", "resolve", "apply"]

VALUES = ("visible", "after_due_date", "after_published", "hidden")
DEFAULT = "after_due_date"
CONFIG = Path(__file__).resolve().parents[2] / "exercises" / "course.toml"


def load(path: Optional[Path] = None) -> dict:
    """The ``[visibility]`` table of the configuration (``{}`` if the default file is absent)."""
    p = Path(path) if path else CONFIG
    if not p.exists():
        if path:
            raise ValueError(f"--config {path}: no such file")
        return {}
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: not valid TOML ({exc})") from None
    table = data.get("visibility", {})
    if not isinstance(table, dict):
        raise ValueError(f"{p}: [visibility] must be a table")
    return table


def resolve(exercise: str, table: dict) -> dict:
    """``{check name ("function: title"): visibility}`` for every check of ``exercise``.

    Raises ValueError naming the key of a value that is not one of
    :data:`VALUES`, or of a key that names no exercise, function or check.
    """
    known = {}
    for ex in C.exercises().values():
        known[ex.name] = None
        for f in ex.functions:
            known[f"{ex.name}.{f.name}"] = None
            for c in f.checks:
                known[f"{ex.name}.{f.name}: {c.title}"] = None
    for key, value in table.items():
        if value not in VALUES:
            raise ValueError(f"visibility of {key!r} is {value!r}; use one of {', '.join(VALUES)}")
        if key != "default" and key not in known:
            raise ValueError(f"visibility key {key!r} names no exercise, graded function or check "
                             "(write 'EXERCISE', 'EXERCISE.function' or 'EXERCISE.function: check title'; "
                             "`python -m irl_lab.grading list` shows them)")
    ex = C.exercise(exercise)
    default = table.get("default", DEFAULT)
    out = {}
    for f in ex.functions:
        for c in f.checks:
            out[f"{f.name}: {c.title}"] = table.get(
                f"{ex.name}.{f.name}: {c.title}", table.get(f"{ex.name}.{f.name}", table.get(ex.name, default)))
    return out


def apply(results: dict, visibility: dict) -> dict:
    """Set each test's visibility in a results.json object, and say what comes later.

    Until the due date a student sees only the visible tests; the top-level
    output then gives no score (it would reveal the hidden results) but says
    how many results are shown later.
    """
    later = 0
    for t in results.get("tests", []):
        v = visibility.get(t["name"], DEFAULT)
        t["visibility"] = v
        later += v != "visible"
    if later:
        lines = results["output"].split("\n")
        n = len(results.get("tests", []))
        pending = {visibility.get(t["name"], DEFAULT) for t in results["tests"]} - {"visible"}
        when = "after the due date" if pending == {"after_due_date"} else "later, as your instructor set"
        ex = results.get("extra_data", {}).get("exercise", "")
        lines[0] = ((f"{ex}: " if ex else "") + f"the results of {later} of {n} checks on the hidden cases, "
                    f"and your score, are shown {when}. Until then, check() in your notebook gives feedback "
                    "on the visible examples.")
        results["output"] = "\n".join(lines)
    return results
