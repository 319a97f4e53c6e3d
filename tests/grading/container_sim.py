"""Run a command as Gradescope's Docker would: namespaces, mount and setns refused.

    python tests/grading/container_sim.py [--no-landlock] [--no-seccomp] [--namespaces] -- COMMAND [ARG...]

Installs a seccomp filter (inherited by every process the command starts, the grader's
zygote and sandboxes included) under which ``unshare``, ``clone`` with any namespace flag,
``mount``, ``umount2`` and ``setns`` fail with EPERM and ``clone3`` with ENOSYS (so the C
library falls back to ``clone``), as under Docker's default seccomp profile without
CAP_SYS_ADMIN. ``--no-landlock`` also makes the Landlock system calls fail with ENOSYS (a
kernel without Landlock); ``--no-seccomp`` makes every later seccomp filter fail to load (a kernel without seccomp
filters, for the sandboxes); ``--namespaces`` leaves namespaces and mounts allowed (with
``--no-landlock``: a kernel without Landlock, outside any container). Then execs the command.
"""
from __future__ import annotations

import errno
import os
import sys

_NS_FLAGS = (0x00020000, 0x02000000, 0x04000000, 0x08000000, 0x10000000, 0x20000000, 0x40000000, 0x00000080)


def install(no_landlock: bool = False, namespaces: bool = False, no_seccomp: bool = False) -> None:
    import ctypes

    import pyseccomp as seccomp

    f = seccomp.SyscallFilter(defaction=seccomp.ALLOW)
    for name in () if namespaces else ("unshare", "setns", "mount", "umount2", "pivot_root", "fsopen", "fsmount", "open_tree",
                 "move_mount"):
        try:
            f.add_rule(seccomp.ERRNO(errno.EPERM), name)
        except Exception:  # unknown to this libseccomp
            pass
    if not namespaces:
        for flag in _NS_FLAGS:
            f.add_rule(seccomp.ERRNO(errno.EPERM), "clone", seccomp.Arg(0, seccomp.MASKED_EQ, flag, flag))
        f.add_rule(seccomp.ERRNO(errno.ENOSYS), "clone3")
    if no_landlock:
        for nr in (444, 445, 446):  # landlock_create_ruleset, _add_rule, _restrict_self
            f.add_rule(seccomp.ERRNO(errno.ENOSYS), nr)
    if no_seccomp:
        f.add_rule(seccomp.ERRNO(errno.EINVAL), "seccomp")
        f.add_rule(seccomp.ERRNO(errno.EINVAL), "prctl", seccomp.Arg(0, seccomp.EQ, 22))  # PR_SET_SECCOMP
    ctypes.CDLL(None).prctl(38, 1, 0, 0, 0)  # PR_SET_NO_NEW_PRIVS: a filter needs it without CAP_SYS_ADMIN
    f.load()


def main(argv: list) -> int:
    opts = argv[: argv.index("--")] if "--" in argv else []
    cmd = argv[argv.index("--") + 1:] if "--" in argv else argv
    if not cmd:
        print(__doc__, file=sys.stderr)
        return 2
    install("--no-landlock" in opts, "--namespaces" in opts, "--no-seccomp" in opts)
    os.execvp(cmd[0], cmd)
    return 127


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
