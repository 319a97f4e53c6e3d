"""Start the grader's sandbox zygote before the rest of irl_lab is imported.

``python -m irl_lab.grading grade ...`` imports this package (numpy, scipy: over a second on
a cold start) before the grader's first line runs, and the zygote, a fresh interpreter, then
imports numpy and scipy again in its own process. Started here, first thing, the two sets of
imports overlap on two cores instead of following each other. Only for the command lines that
grade, and with the standard library only: the launcher is
:func:`irl_lab.grading.sandbox.isolation.launch_zygote`, loaded from its file so that nothing
of irl_lab is imported yet; the grader adopts the process (:func:`take_zygote`) as if it had
started it itself.
"""
from __future__ import annotations

import os
import sys

#: The subcommands of ``python -m irl_lab.grading`` that start a zygote.
GRADING_COMMANDS = ("grade", "run-autograder")

_LAUNCHED: list = []


def grading_command_line(argv) -> bool:
    """Whether ``argv`` (an interpreter's original command line) is ``python [options] -m
    irl_lab.grading grade|run-autograder ...``."""
    argv = list(argv)
    skip: list = []
    for i, a in enumerate(argv[1:], 1):
        if i in skip:
            continue
        if a == "-m":
            return argv[i + 1:i + 2] == ["irl_lab.grading"] and argv[i + 2:i + 3] != [] and \
                argv[i + 2] in GRADING_COMMANDS
        if a == "-c" or not a.startswith("-"):
            return False  # a script or -c: what follows is theirs
        if a in ("-X", "-W") and i + 1 < len(argv):
            skip.append(i + 1)
    return False


def start() -> None:
    """Launch the zygote now if this interpreter is a grading command line (else nothing).

    Never raises: on any failure the grader starts the zygote itself when it needs one.
    """
    if _LAUNCHED or not grading_command_line(getattr(sys, "orig_argv", ())):
        return
    try:
        import importlib.util

        path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "grading", "sandbox", "isolation.py")
        spec = importlib.util.spec_from_file_location("_irl_lab_early_isolation", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        _LAUNCHED.append(mod.launch_zygote())
    except Exception:  # pragma: no cover - the grader starts one itself
        pass


def take_zygote():
    """The ``(Popen, socket)`` of the zygote :func:`start` launched, once, if it is still
    running (else None: the caller launches one)."""
    while _LAUNCHED:
        proc, sock = _LAUNCHED.pop()
        if proc.poll() is None:
            return proc, sock
        sock.close()
    return None
