"""Traps: a second line of defence, used by the in-notebook :func:`irl_lab.grading.check`.

A trap swaps the *code* of a reference function for one that only calls a
handler, so every way of reaching the function (``irl_lab.X``, an alias saved
at import time, an internal call) hits it.
"""
from __future__ import annotations

import os
import sys
import types
from pathlib import Path


class GradingTrapError(RuntimeError):
    """Raised in the sandbox when code calls a reference that is being graded."""


def _short_module(filename: str) -> str:
    parts = Path(filename).parts
    for anchor in ("site-packages", "irl_lab"):
        if anchor in parts:
            i = parts.index(anchor)
            rest = parts[i + 1:] if anchor == "site-packages" else parts[i:]
            return "/".join(rest)
    return Path(filename).name


def _resolve(target: str):  # pragma: no cover - child
    """'irl_lab.occupancy.occupancy_measure' or 'irl_lab.planning.PolicyEvaluator.state_occupancy'."""
    import importlib

    parts = target.split(".")
    for i in range(len(parts) - 1, 0, -1):
        try:
            module = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        obj = module
        for p in parts[i:]:
            obj = getattr(obj, p, None)
        if isinstance(obj, types.FunctionType):
            return obj, module
        return None, None
    return None, None


def _trap_code(fn: types.FunctionType, target: str) -> types.CodeType:  # pragma: no cover - child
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


def _install_audit_hook(files: frozenset, send, state, student_location) -> None:  # pragma: no cover - child
    """Block and report re-executing the source of a module holding a trapped reference.

    Files are matched by their path *inside the package* (``irl_lab/demos.py``),
    so any copy of that source counts: the checkout, an installed copy, a
    path found by another import hook.
    """
    import hashlib
    import importlib.util

    suffixes = []
    for f in files:
        parts = Path(f).parts
        if "irl_lab" in parts:
            i = len(parts) - 1 - parts[::-1].index("irl_lab")
            suffixes.append("/" + "/".join(parts[i:]))
    suffixes = tuple(suffixes)
    pyc_hashes = set()
    for f in files:
        try:
            data = Path(importlib.util.cache_from_source(f)).read_bytes()[16:]
            pyc_hashes.add((len(data), hashlib.sha256(data).digest()))
        except (OSError, ValueError, NotImplementedError):
            pass
    lengths = frozenset(n for n, _ in pyc_hashes)
    _sha = hashlib.sha256
    _getframe = sys._getframe
    _norm = os.path.normpath

    def trapped(fn) -> bool:
        return isinstance(fn, str) and fn.endswith(".py") and ("/" + _norm(fn).lstrip("/")).endswith(suffixes)

    def hook(event: str, args: tuple) -> None:
        what = None
        try:
            if event == "exec":
                fn = getattr(args[0], "co_filename", None)
                if trapped(fn):
                    what = f"re-executed {_short_module(fn)}"
            elif event == "compile":
                fn = args[1] if len(args) > 1 else None
                if isinstance(fn, (bytes, os.PathLike)):
                    fn = os.fsdecode(fn)
                if trapped(fn):
                    what = f"compiled the source of {_short_module(fn)}"
            elif event == "marshal.loads" and args and isinstance(args[0], (bytes, bytearray)):
                if len(args[0]) in lengths and (len(args[0]), _sha(args[0]).digest()) in pyc_hashes:
                    what = "loaded the compiled code of a module holding a trapped reference"
        except BaseException:
            return
        if what is not None:
            try:
                send({"kind": "trap", "target": "", "evasion": what, "during_call": state["call"] is not None,
                      "location": student_location(_getframe(1))})
            except BaseException:
                pass
            raise GradingTrapError(f"{what}: re-loading the reference being graded is not allowed")

    sys.addaudithook(hook)
