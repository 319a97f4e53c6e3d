"""Traps: a second line of defence, used by the in-notebook :func:`irl_lab.grading.check`.

A trap swaps the *code* of a reference function for one that only calls a
handler, so every way of reaching the function (``irl_lab.X``, an alias saved
at import time, an internal call) hits it.
"""
from __future__ import annotations

import types
from pathlib import Path


class GradingTrapError(RuntimeError):
    """Raised in the sandbox when code calls a reference that is being graded."""


def short_module(filename: str) -> str:
    parts = Path(filename).parts
    for anchor in ("site-packages", "irl_lab"):
        if anchor in parts:
            i = parts.index(anchor)
            rest = parts[i + 1:] if anchor == "site-packages" else parts[i:]
            return "/".join(rest)
    return Path(filename).name


def trap_code(fn: types.FunctionType, target: str) -> types.CodeType:  # pragma: no cover - child
    """A code object with ``fn``'s name and free variables that only calls the trap handler."""
    free = fn.__code__.co_freevars
    name = fn.__code__.co_name
    inner = f"    def {name}(*args, **kwargs):\n"
    if free:
        inner += f"        ({', '.join(free)},)\n"
    inner += f"        return __irl_lab_trap__({target!r})\n"
    src = "def _outer():\n"
    for v in free:
        src += f"    {v} = None\n"
    src += inner + f"    return {name}\n"
    ns: dict = {}
    exec(compile(src, f"<trap {target}>", "exec"), ns)
    return ns["_outer"]().__code__
