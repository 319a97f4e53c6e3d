"""The only code in the grader that executes student code, split by process role.

* :mod:`.wire`: the frame format and values as data (both sides);
* :mod:`.grader`: slots, the zygote handle, :class:`Session` (the grader's side);
* :mod:`.upstream`: the grader's answers to the upstream stubs (references computed here);
* :mod:`.zygote`: the clean process that forks sandboxes (never holds irl_lab);
* :mod:`.child`: confinement and the harness inside a sandbox;
* :mod:`.isolation`: users, limits, namespaces, Landlock, seccomp, clean-up;
* :mod:`.traps`: traps for the in-notebook ``check()`` only.

A sandbox imports the edition of irl_lab made for the graded function
(:mod:`irl_lab.grading.edition`). The threat model and the attack classes with
their tests are in ``irl_lab/grading/README.md``.

Slots, for graders and tests alike: :class:`SlotPool` claims a sandbox user per
sandbox (``acquire``), says which slots are held now (``held_slots``) and which
processes of slot users outlive their run (``idle_pids``: none after a clean
run); :func:`user_name` names a slot's user.
"""
from .grader import CallResult, Limits, Session, SlotPool, StartReport, zygote  # noqa: F401
from .isolation import SANDBOX_ENV_FLAG, user_name  # noqa: F401
from .traps import GradingTrapError  # noqa: F401
from .wire import Cell, RngSeed, pack_arrays, unpack_arrays, decode_value, encode_value  # noqa: F401

__all__ = [
    "Limits",
    "Cell",
    "RngSeed",
    "Session",
    "StartReport",
    "CallResult",
    "GradingTrapError",
    "SlotPool",
    "user_name",
    "SANDBOX_ENV_FLAG",
    "encode_value",
    "decode_value",
    "pack_arrays",
    "unpack_arrays",
]
