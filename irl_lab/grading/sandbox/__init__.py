"""The only code in the grader that executes student code.

Trust boundary
--------------
Student code runs in a child process, never in the grader. Each such
*sandbox* is forked from a *zygote*: a process started once per grader run
with a clean environment (no secret), which imports numpy, scipy, cvxpy,
matplotlib and every module of irl_lab and then only forks on request. The
fresh fork starts a new session, keeps only file descriptors 0-3 (its
command pipe, its output pipe for stdout and stderr, its result pipe), sets its resource limits
(``RLIMIT_CPU``, ``RLIMIT_AS``, ``RLIMIT_NPROC``, ``RLIMIT_FSIZE``,
``RLIMIT_NOFILE``, ``RLIMIT_CORE``), moves into a fresh empty working
directory and -- when the grader runs as root, as in CI and on Gradescope --
drops to a dedicated unprivileged user with no supplementary groups
(``setgroups([])``, ``setgid``, ``setuid``, checked to be irreversible). Only
then does it read the submission. Forking costs ~10 ms where starting an
interpreter and importing the stack costs ~1.5 s. Imports after the drop go
through ``O_PATH`` descriptors on the import roots opened while still root,
so they work even where the sandbox user cannot traverse the directories
above the installation (a venv in a private checkout, pyenv under /root).

One sandbox user exists per concurrent *slot* (``irl_lab_student``,
``irl_lab_student1``, ..., created with ``useradd --system`` on demand), so
the per-user process limit of one sandbox never starves another, and after
each run *every* process of that user can be killed (``kill(-1)`` issued as
the user) without touching a neighbour. The zygote is a child subreaper, so
nothing is left as a zombie. The parent enforces wall-clock deadlines, caps
what it reads from the sandbox's stdout/stderr and from its messages, and
watches the memory (PSS) of all the user's processes, since ``RLIMIT_AS``
binds each process alone.

Data, never objects, cross the boundary. The parent sends cells (text) and
then, one at a time and only after the student's top-level code has run, the
inputs of one graded call: a JSON tree plus numeric arrays as ``.npy``
blobs. The sandbox answers with JSON plus arrays that the parent loads with
``allow_pickle=False`` and checks for a numeric dtype. The sandbox never sees
a verdict, a hidden case not yet sent, the secret or the results file: the
grader alone computes scores and writes results.

Traps
-----
Before any student code runs, the sandbox replaces the *code* of each
forbidden reference function (for example :func:`irl_lab.occupancy_measure`
while ``occupancy_measure`` is graded) with a trap. Swapping ``__code__``
rather than a module attribute catches every way of reaching the function:
``irl_lab.X``, ``irl_lab.module.X``, an alias saved at import time and any
``irl_lab`` function that calls it internally. The trap holds no copy of the
reference, so tampering with it can only hide a report, never recover the
answer. An audit hook (which cannot be removed) blocks and reports
re-executing the source of a module that defines a trapped function
(``importlib.reload``, ``exec`` of its code, ``compile`` of its file, any
copy of it). The trap reports each hit to the parent at once, before raising
:class:`GradingTrapError`.

Known limits: without root there is no separate user, so the sandbox can read
what the grader's user can read (use root, a container or Gradescope for
untrusted code); network access is not blocked; copying the reference's
public source text into a notebook cannot be told apart from writing it.
"""
from .grader import CallResult, Limits, Session, SlotPool, StartReport, zygote  # noqa: F401
from .isolation import SANDBOX_ENV_FLAG, _slot_lock_dir, _uid_pids, _user_name  # noqa: F401
from .traps import GradingTrapError  # noqa: F401
from .wire import Cell, RngSeed, _pack_arrays, _unpack_arrays, decode_value, encode_value  # noqa: F401

__all__ = [
    "Limits",
    "Cell",
    "RngSeed",
    "Session",
    "StartReport",
    "CallResult",
    "GradingTrapError",
    "SlotPool",
    "encode_value",
    "decode_value",
]
