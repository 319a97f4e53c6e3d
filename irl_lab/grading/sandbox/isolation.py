"""Isolation of a sandbox process: users, slots' bookkeeping, environment, limits."""
from __future__ import annotations

import os
import pwd
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional, Sequence


# Environment of the child: nothing inherited. One BLAS/OpenMP thread, so that
# a sandbox is one task against RLIMIT_NPROC and numpy's thread pools neither
# multiply RLIMIT_AS nor race with fork().
_THREAD_VARS = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "BLIS_NUM_THREADS",
    "RAYON_NUM_THREADS",
)


SANDBOX_ENV_FLAG = "IRL_LAB_GRADING_SANDBOX"


RESULT_FD = 3


EXIT_SETUP = 70  # the sandbox could not be set up: the grader's fault


EXIT_CHANNEL = 71  # the harness lost its channels after student code ran


def is_root() -> bool:
    return os.geteuid() == 0


def user_name(slot: int) -> str:
    """The sandbox user of slot ``slot``: ``irl_lab_student``, ``irl_lab_student1``, ..."""
    return "irl_lab_student" if slot == 0 else f"irl_lab_student{slot}"


def ensure_user(name: str) -> tuple[int, int]:
    """Return (uid, gid) of the sandbox user ``name``, creating it if missing (root only)."""
    err = ""
    for attempt in range(40):
        try:
            pw = pwd.getpwnam(name)
            break
        except KeyError:
            pass
        proc = subprocess.run(
            ["useradd", "--system", "--no-create-home", "--home-dir", "/nonexistent",
             "--shell", "/usr/sbin/nologin", "--user-group", name],
            capture_output=True, text=True,
        )
        err = proc.stderr.strip()
        if proc.returncode not in (0, 9):  # 9: exists (created concurrently)
            time.sleep(0.05 * (attempt + 1))  # /etc/passwd locked by a concurrent useradd
    else:
        raise RuntimeError(f"could not create the sandbox user {name!r}: {err}")
    if pw.pw_uid == 0 or pw.pw_gid == 0:
        raise RuntimeError(f"sandbox user {name!r} must not be root (uid {pw.pw_uid}, gid {pw.pw_gid})")
    return pw.pw_uid, pw.pw_gid


def _private_dir(path: Path) -> Path:
    """Create ``path`` as a directory only our uid can use, refusing anything else."""
    import stat as _stat

    try:
        path.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = os.lstat(path)
    if not _stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o077:
        raise RuntimeError(f"{path} exists but is not a private directory of uid {os.geteuid()}")
    return path


def slot_lock_dir() -> Path:
    # /run is root's own tmpfs: a sandbox user cannot pre-create the directory there.
    base = Path("/run") if is_root() and os.access("/run", os.W_OK) else Path(tempfile.gettempdir())
    return _private_dir(base / f"irl_lab_grading_slots_{os.geteuid()}")


def uid_pids(uid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                if os.stat(f"/proc/{name}").st_uid == uid and pid_alive(int(name)):
                    out.append(int(name))
            except OSError:
                pass
    return out


def session_pids(sid: int) -> list:
    """(grader side) Live processes whose session id is ``sid`` (a sandbox and all it started)."""
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[3]) == sid and fields[0] not in ("Z", "X"):  # state, ppid, pgrp, session
                    out.append(int(name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def measure_layers(pid: int, uid: Optional[int], workdir: str, confined: dict) -> list:
    """(grader side) The isolation layers of sandbox ``pid``, measured from outside.

    Called when the child said "confined", which it does before it reads the program:
    no student code has run. The uid, seccomp mode, namespaces (inodes against the
    grader's own) and mounts are read from ``/proc/<pid>``; Landlock, which has no
    ``/proc`` view, and the private editions / hidden checkout files are what the child
    reported in ``confined`` (sent before any student code). A layer that cannot be
    measured is not claimed.
    """
    layers: list = []
    try:
        with open(f"/proc/{pid}/status") as f:
            status = dict(line.rstrip("\n").split(":\t", 1) for line in f if ":\t" in line)
    except OSError:
        return layers
    uids = status.get("Uid", "").split()
    if uid is not None and uids and all(int(u) == uid for u in uids) and uid != 0:
        layers.append("uid")
    for ns, name in (("net", "netns"), ("ipc", "ipcns")):
        try:
            if os.stat(f"/proc/{pid}/ns/{ns}").st_ino != os.stat(f"/proc/self/ns/{ns}").st_ino:
                layers.append(name)
        except OSError:
            pass
    try:
        private_mnt = os.stat(f"/proc/{pid}/ns/mnt").st_ino != os.stat("/proc/self/ns/mnt").st_ino
    except OSError:
        private_mnt = False
    if private_mnt:
        mounts = {}
        try:
            with open(f"/proc/{pid}/mountinfo") as f:
                for line in f:
                    left, _, right = line.partition(" - ")
                    point = left.split()[4]
                    fstype, _, opts = (right.split() + ["", "", ""])[:3]
                    mounts[point] = (fstype, opts)  # the last mount on a point is the visible one
        except OSError:
            pass
        if mounts.get(workdir, ("",))[0] == "tmpfs":
            layers.append("tmpfs")
        if mounts.get("/proc", ("",))[0] == "proc" and "hidepid" in mounts["/proc"][1]:
            layers.append("hidepid")
        for name in ("scratch", "edition", "nocheckout"):
            if name in confined.get("mounts", []):
                layers.append(name)
    abi = confined.get("landlock", 0)
    if isinstance(abi, int) and 0 < abi < 100:
        layers.append(f"landlock{abi}")
    if status.get("Seccomp", "").strip() == "2" and status.get("NoNewPrivs", "").strip() == "1":
        # A container's own filter is inherited by everything: the sandbox's must be one more.
        try:
            with open("/proc/self/status") as f:
                mine = dict(line.rstrip("\n").split(":\t", 1) for line in f if ":\t" in line)
        except OSError:
            mine = {}
        if "Seccomp_filters" in status and "Seccomp_filters" in mine:
            if int(status["Seccomp_filters"]) > int(mine["Seccomp_filters"]):
                layers.append("seccomp")
        elif mine.get("Seccomp", "0").strip() != "2":
            layers.append("seccomp")
    return layers


def pid_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state not in ("Z", "X")
    except (OSError, IndexError):
        return False


def _pss(pid: int) -> int:
    """Proportional set size of ``pid`` in bytes: pages shared with the zygote and with
    siblings count once in total across processes, unlike RSS."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def uid_rss(uid: int) -> int:
    return sum(_pss(pid) for pid in uid_pids(uid))


def tree_rss(pid: int) -> int:
    try:
        import psutil

        p = psutil.Process(pid)
        return sum(q.memory_info().rss for q in [p] + p.children(recursive=True))
    except Exception:
        return 0


def clean_env(workdir: str = "/") -> dict:
    env = {
        "PATH": "/usr/local/bin:/usr/bin:/bin",
        "HOME": workdir,
        "TMPDIR": workdir,
        "LANG": "C.UTF-8",
        "LC_ALL": "C.UTF-8",
        "PYTHONHASHSEED": "0",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONIOENCODING": "utf-8",
        "MPLBACKEND": "Agg",
        "MPLCONFIGDIR": workdir,
        SANDBOX_ENV_FLAG: "1",
    }
    env.update({v: "1" for v in _THREAD_VARS})
    return env


#: Where the zygote keeps its import-root anchors (inherited by every sandbox).
ANCHOR_FD_BASE = 100
#: The sandbox's anchor on its own edition (opened as root before the privilege drop).
EDITION_FD = ANCHOR_FD_BASE - 1


def anchor_import_roots(entries: Sequence[str]) -> int:  # pragma: no cover - runs in the zygote
    """Keep lazy imports working after the privilege drop, from ``entries`` only.

    The installation (a venv inside a private checkout, pyenv under /root) may
    sit below directories the sandbox user cannot traverse. Holding an
    ``O_PATH`` descriptor on each import root, opened while still root, and
    importing through ``/proc/self/fd/N`` makes lookups start at that root:
    only the root and what lies below it need to be searchable. Landlock, not
    the directory modes, then decides what below the roots can be read, so a
    climb through ``..`` from an anchor reaches nothing.

    Done once, in the zygote: the descriptors sit at ``ANCHOR_FD_BASE`` and up,
    every sandbox inherits them, and ``sys.path`` and the packages' ``__path__``
    are rewritten once instead of in every fork. Import hooks of editable
    installs (which point into the checkout) are removed. Returns the number of
    anchors.
    """
    import importlib

    anchors: dict = {}
    for entry in entries:
        entry = entry.rstrip("/")
        if entry and os.path.isabs(entry) and entry not in anchors and os.path.isdir(entry):
            try:
                fd = os.open(entry, os.O_PATH | os.O_DIRECTORY | os.O_CLOEXEC)
            except OSError:
                continue
            target = ANCHOR_FD_BASE + len(anchors)
            os.dup2(fd, target, inheritable=False)
            os.close(fd)
            anchors[entry] = f"/proc/self/fd/{target}"
    roots = sorted(anchors, key=len, reverse=True)

    def moved(p):
        if not isinstance(p, str):
            return p
        for r in roots:
            if p == r or p.startswith(r + "/"):
                return anchors[r] + p[len(r):]
        return p

    keep = [p for p in sys.path if isinstance(p, str) and any(p == r or p.startswith(r + "/") for r in roots)]
    sys.path[:] = [moved(p) for p in keep]
    for mod in list(sys.modules.values()):
        path = getattr(mod, "__path__", None)
        if isinstance(path, list):
            path[:] = [moved(p) for p in path]
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in (getattr(f, "__module__", "") or "")
                        and "editable" not in type(f).__module__]
    sys.path_hooks[:] = [h for h in sys.path_hooks if "editable" not in (getattr(h, "__module__", "") or "")]
    sys.path_importer_cache.clear()
    importlib.invalidate_caches()
    return len(anchors)


# ---------------------------------------------------------------------------
# Confinement inside the child: namespaces, Landlock, seccomp (all run in the sandbox)
# ---------------------------------------------------------------------------
_CLONE_NEWNS = 0x00020000
_CLONE_NEWNET = 0x40000000
_CLONE_NEWIPC = 0x08000000
_MS_RDONLY, _MS_NOSUID, _MS_NODEV, _MS_NOEXEC = 1, 2, 4, 8
_MS_BIND, _MS_REC, _MS_PRIVATE = 0x1000, 0x4000, 1 << 18
#: Size of the private working directory (a tmpfs in the sandbox's own mount namespace).
WORKDIR_BYTES = 64 * 1024 * 1024
#: Shared scratch directories a user could write; each gets an empty private tmpfs in the sandbox.
SCRATCH_DIRS = ("/dev/shm", "/var/tmp", "/run/lock", "/tmp")


def _libc():
    import ctypes

    return ctypes.CDLL(None, use_errno=True)


def enter_namespaces(workdir: str, uid: Optional[int], gid: Optional[int], *, edition: str = "",
                     hide: Sequence[str] = (), runtime: Sequence[str] = ()) -> list:  # pragma: no cover - child
    """As root, before the privilege drop: a network namespace (no interface but a down
    loopback), an IPC namespace (no SysV object or POSIX queue of anyone else's, and none
    of ours outlives the sandbox), and a mount namespace where

    * the shared scratch directories (:data:`SCRATCH_DIRS`) are empty private tmpfs (nothing
      written there survives the sandbox or is seen by another), ``/dev/mqueue`` is this IPC
      namespace's own;
    * the working directory is a size-limited tmpfs;
    * ``/proc`` is a fresh instance with ``hidepid=invisible``: no other user's process,
      command line (the submission's path) or environment is visible;
    * the directory holding the editions shows only ``edition``;
    * each file of ``hide`` (the editable install's finder and ``.pth``, which name the
      checkout) reads as empty.

    Returns the layers obtained; where the kernel or the container refuses (no
    CAP_SYS_ADMIN), the others still hold and the grader substitutes what it can.
    """
    import ctypes

    libc = _libc()
    got = []
    if libc.unshare(_CLONE_NEWNET) == 0:
        got.append("netns")
    if libc.unshare(_CLONE_NEWIPC) == 0:
        got.append("ipcns")
    if libc.unshare(_CLONE_NEWNS) != 0:
        return got
    if libc.mount(None, b"/", None, _MS_REC | _MS_PRIVATE, None) != 0:
        return got

    def mount(src, target, fstype, flags, opts=None) -> bool:
        return libc.mount(src, target.encode(), fstype, flags,
                          ctypes.c_char_p(opts.encode()) if opts else None) == 0

    # Anchors taken before anything is mounted over them.
    keep = os.open(edition, os.O_PATH | os.O_DIRECTORY | os.O_CLOEXEC) if edition else -1
    # A scratch directory holding an import root stays (the grader's clean-up by uid covers it).
    below = [os.path.realpath(p) for p in runtime]
    dirs = [d for d in SCRATCH_DIRS if os.path.isdir(d) and not os.path.islink(d)]
    covered = [d for d in dirs if not any(r == d or r.startswith(d + "/") for r in below)]
    mounted = [mount(b"tmpfs", d, b"tmpfs", _MS_NOSUID | _MS_NODEV, "size=1m,mode=0755") for d in covered]
    scratch = len(covered) == len(dirs) and all(mounted)
    if os.path.isdir("/dev/mqueue"):
        scratch = mount(b"mqueue", "/dev/mqueue", b"mqueue", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC) and scratch
    if scratch:
        got.append("scratch")
    if keep >= 0:
        base = os.path.dirname(edition)
        mine = f"/proc/self/fd/{keep}"
        os.makedirs(base, exist_ok=True)  # below a scratch tmpfs (a grader without /run)
        if (mount(b"tmpfs", base, b"tmpfs", _MS_NOSUID | _MS_NODEV, "size=64k,mode=0755")
                and _mkdir(edition) and mount(mine.encode(), edition, None, _MS_BIND | _MS_REC)):
            got.append("edition")
        os.close(keep)
    hidden = 0
    for f in hide:
        hidden += mount(b"/dev/null", f, None, _MS_BIND)
    if hidden == len(hide):
        got.append("nocheckout")
    if any(mount(b"proc", "/proc", b"proc", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC, o)
           for o in ("hidepid=invisible", "hidepid=2")):
        got.append("hidepid")
    os.makedirs(workdir, exist_ok=True)  # the scratch tmpfs may have covered it
    opts = f"size={WORKDIR_BYTES},mode=0700"
    if uid is not None:
        opts += f",uid={uid},gid={gid}"
    if mount(b"tmpfs", workdir, b"tmpfs", _MS_NOSUID | _MS_NODEV, opts):
        got.append("tmpfs")
    return got


def _mkdir(path: str) -> bool:  # pragma: no cover - child
    try:
        os.mkdir(path, 0o755)
        return True
    except OSError:
        return False


# Landlock (Linux >= 5.13): the filesystem the sandbox may touch, by hierarchy.
_LL_EXECUTE, _LL_WRITE_FILE, _LL_READ_FILE, _LL_READ_DIR = 1, 2, 4, 8
_LL_ALL_FS_V1 = (1 << 13) - 1  # execute .. make_sym
_LL_REFER, _LL_TRUNCATE, _LL_IOCTL_DEV = 1 << 13, 1 << 14, 1 << 15
_LL_NET_BIND_TCP, _LL_NET_CONNECT_TCP = 1, 2
_LL_SCOPE_ABSTRACT_UNIX, _LL_SCOPE_SIGNAL = 1, 2
_SYS_LL_CREATE, _SYS_LL_ADD_RULE, _SYS_LL_RESTRICT = 444, 445, 446
_PR_SET_NO_NEW_PRIVS = 38


def landlock_abi() -> int:
    """The Landlock ABI version the kernel offers (0: none)."""
    try:
        r = _libc().syscall(_SYS_LL_CREATE, None, 0, 1)  # LANDLOCK_CREATE_RULESET_VERSION
    except Exception:
        return 0
    return max(0, int(r))


def prepare_landlock(read: Sequence[str], execute: Sequence[str], write: Sequence[str]) -> tuple:  # pragma: no cover
    """A Landlock ruleset allowing reading below ``read``, executing below ``execute``,
    everything below ``write``; nothing else on the filesystem, no TCP bind or connect,
    no signals or abstract sockets outside the sandbox. Built while still root (its
    paths may lie below directories the sandbox user cannot traverse); enforced by
    :func:`restrict_landlock` after the privilege drop. Returns (ruleset fd, ABI), (-1, 0)
    where Landlock is unavailable."""
    import ctypes

    abi = landlock_abi()
    if abi < 1:
        return -1, 0
    libc = _libc()
    fs = _LL_ALL_FS_V1
    if abi >= 2:
        fs |= _LL_REFER
    if abi >= 3:
        fs |= _LL_TRUNCATE
    if abi >= 5:
        fs |= _LL_IOCTL_DEV

    class Attr(ctypes.Structure):
        _fields_ = [("fs", ctypes.c_uint64), ("net", ctypes.c_uint64), ("scoped", ctypes.c_uint64)]

    class PathBeneath(ctypes.Structure):
        _pack_ = 1
        _fields_ = [("allowed", ctypes.c_uint64), ("fd", ctypes.c_int32)]

    attr = Attr(fs, (_LL_NET_BIND_TCP | _LL_NET_CONNECT_TCP) if abi >= 4 else 0,
                (_LL_SCOPE_ABSTRACT_UNIX | _LL_SCOPE_SIGNAL) if abi >= 6 else 0)
    size = 24 if abi >= 6 else (16 if abi >= 4 else 8)
    rs = libc.syscall(_SYS_LL_CREATE, ctypes.byref(attr), size, 0)
    if rs < 0:
        return -1, 0
    file_rights = _LL_EXECUTE | _LL_WRITE_FILE | _LL_READ_FILE | (_LL_TRUNCATE if abi >= 3 else 0)

    def allow(path: str, rights: int) -> None:
        try:
            fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
        except OSError:
            return
        try:
            if not os.path.isdir(path):
                rights &= file_rights
            rule = PathBeneath(rights, fd)
            libc.syscall(_SYS_LL_ADD_RULE, rs, 1, ctypes.byref(rule), 0)
        finally:
            os.close(fd)

    for p in read:
        allow(p, _LL_READ_FILE | _LL_READ_DIR)
    for p in execute:
        allow(p, _LL_READ_FILE | _LL_READ_DIR | _LL_EXECUTE)
    for p in write:
        allow(p, fs)
    return rs, abi


def restrict_landlock(ruleset: tuple) -> int:  # pragma: no cover - child
    """Enforce a ruleset from :func:`prepare_landlock` on this process and all it starts."""
    rs, abi = ruleset
    if rs < 0:
        return 0
    libc = _libc()
    libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0)
    ok = libc.syscall(_SYS_LL_RESTRICT, rs, 0) == 0
    os.close(rs)
    return abi if ok else 0


#: Refused with EPERM inside the sandbox (socket() with EACCES): nothing a graded
#: function needs, each a way out (network, other processes, the kernel's attack surface).
DENIED_SYSCALLS = (
    "ptrace", "process_vm_readv", "process_vm_writev", "bpf", "perf_event_open", "userfaultfd",
    "io_uring_setup", "io_uring_enter", "io_uring_register", "mount", "umount2", "pivot_root",
    "chroot", "unshare", "setns", "keyctl", "add_key", "request_key", "open_by_handle_at",
    "name_to_handle_at", "kexec_load", "init_module", "finit_module", "delete_module", "swapon",
    "swapoff", "reboot", "acct", "quotactl", "personality", "syslog", "pidfd_getfd",
)

#: Channels between sandboxes (and from one grading to the next), refused with EPERM:
#: SysV IPC and POSIX message queues (objects outlive their creator and are shared by key),
#: whole-file locks, and file-event watches (another sandbox's open() of a shared file is a bit).
CHANNEL_SYSCALLS = (
    "shmget", "shmat", "shmctl", "shmdt", "msgget", "msgsnd", "msgrcv", "msgctl",
    "semget", "semop", "semtimedop", "semctl", "mq_open", "mq_unlink", "mq_timedsend",
    "mq_timedreceive", "mq_notify", "mq_getsetattr", "flock", "inotify_init", "inotify_init1",
    "fanotify_init",
)

#: fcntl commands refused with EPERM (every other command keeps working): byte-range locks,
#: classic and open-file-description, read locks included (a read-only descriptor suffices
#: to set one, and any process can test for another's), leases and directory notification.
FCNTL_LOCK_COMMANDS = {
    "F_GETLK": 5, "F_SETLK": 6, "F_SETLKW": 7, "F_OFD_GETLK": 36, "F_OFD_SETLK": 37, "F_OFD_SETLKW": 38,
    "F_SETLEASE": 1024, "F_GETLEASE": 1025, "F_NOTIFY": 1026,
}

#: Refused with EPERM so that every process a sandbox starts stays in its session and process
#: group (the grader's sweep by session then reaches all of them, also without root); clone()
#: with a namespace flag (an unprivileged user namespace would undo nothing, but is surface).
SESSION_SYSCALLS = ("setsid", "setpgid")
_CLONE_NS_FLAGS = (0x00020000, 0x02000000, 0x04000000, 0x08000000, 0x10000000, 0x20000000, 0x40000000,
                   0x00000080)  # NEWNS, NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET, NEWTIME


_PROGRAM: list = []


def seccomp_program() -> Optional[bytes]:
    """The sandbox's seccomp filter as a BPF program (built once per process, ~10 ms with the
    argument filters; the zygote builds it before forking, so each sandbox only loads it).

    No socket() at all (loopback included), none of :data:`DENIED_SYSCALLS`,
    :data:`CHANNEL_SYSCALLS`, :data:`SESSION_SYSCALLS`, no fcntl lock command, no clone()
    into a new namespace, and clone3 (whose flags a filter cannot read) answers ENOSYS so
    that the C library falls back to clone(). None where libseccomp is unavailable.
    """
    if _PROGRAM:
        return _PROGRAM[0]
    import errno

    try:
        import pyseccomp as seccomp

        f = seccomp.SyscallFilter(defaction=seccomp.ALLOW)
        f.add_rule(seccomp.ERRNO(errno.EACCES), "socket")
        for name in DENIED_SYSCALLS + CHANNEL_SYSCALLS + SESSION_SYSCALLS:
            try:
                f.add_rule(seccomp.ERRNO(errno.EPERM), name)
            except Exception:  # unknown to this libseccomp or kernel
                pass
        # These must hold, or the filter is not what the reports say: no partial filter.
        for cmd in FCNTL_LOCK_COMMANDS.values():
            f.add_rule(seccomp.ERRNO(errno.EPERM), "fcntl", seccomp.Arg(1, seccomp.EQ, cmd))
        for flag in _CLONE_NS_FLAGS:
            f.add_rule(seccomp.ERRNO(errno.EPERM), "clone", seccomp.Arg(0, seccomp.MASKED_EQ, flag, flag))
        f.add_rule(seccomp.ERRNO(errno.ENOSYS), "clone3")
        r, w = os.pipe()
        try:
            with open(w, "wb", closefd=False) as fw:
                f.export_bpf(fw)
            os.close(w)
            w = -1
            chunks = []
            while True:
                c = os.read(r, 1 << 16)
                if not c:
                    break
                chunks.append(c)
        finally:
            os.close(r)
            if w >= 0:
                os.close(w)
        prog = b"".join(chunks)
    except Exception:
        return None
    if not prog or len(prog) % 8:
        return None
    _PROGRAM.append(prog)
    return prog


def apply_seccomp() -> bool:  # pragma: no cover - child
    """Load :func:`seccomp_program` on this process (and all it starts)."""
    import ctypes

    prog = seccomp_program()
    if prog is None:
        return False

    class SockFprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]

    buf = ctypes.create_string_buffer(prog, len(prog))
    fprog = SockFprog(len(prog) // 8, ctypes.cast(buf, ctypes.c_void_p))
    libc = _libc()
    libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0)
    return libc.prctl(22, 2, ctypes.byref(fprog), 0, 0) == 0  # PR_SET_SECCOMP, SECCOMP_MODE_FILTER


def runtime_roots() -> list:
    """(grader side) The interpreter's import roots: standard library and site-packages."""
    import site
    import sysconfig

    paths = sysconfig.get_paths()
    runtime = [paths.get("stdlib"), paths.get("platstdlib"), os.path.join(paths.get("stdlib") or "", "lib-dynload")]
    try:
        runtime += site.getsitepackages()
    except Exception:
        pass
    runtime += [p for p in sys.path if p and os.path.isdir(p) and "site-packages" in p]
    return list(dict.fromkeys(p.rstrip("/") for p in runtime if p and os.path.isdir(p)))


_ZYGOTE_BOOT = r"""
import importlib, json, sys, types
cfg = json.loads(sys.argv[1])
# The sandbox modules as a package of their own: importing them never imports irl_lab.
pkg = types.ModuleType("irl_lab_sandbox")
pkg.__path__ = [cfg["sandbox"]]
sys.modules["irl_lab_sandbox"] = pkg
importlib.import_module("irl_lab_sandbox.zygote")._zygote_main(cfg)
"""


def launch_zygote() -> tuple:
    """(grader side) Start the zygote process: ``(Popen, socket)``, the socket the grader's end
    of a SOCK_SEQPACKET pair (message boundaries kept, so each request arrives with exactly
    its own descriptors).

    A fresh interpreter (never a fork of the grader, whose memory and initial environment
    hold the secret) with a clean environment, in its own session, its output discarded.
    Standard library only, so that the command line can call it before irl_lab is imported
    (``irl_lab/_early.py``).
    """
    import json
    import socket

    parent_sock, child_sock = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    cfg = {"sandbox": str(Path(__file__).resolve().parent), "fd": child_sock.fileno(), "runtime": runtime_roots()}
    env = clean_env()
    # The zygote is trusted: it may use the grader's HOME (matplotlib's font cache);
    # each sandbox gets its own empty HOME.
    env["HOME"] = os.environ.get("HOME", "/")
    del env["MPLCONFIGDIR"], env["TMPDIR"]
    try:
        proc = subprocess.Popen(
            [sys.executable, "-s", "-P", "-B", "-c", _ZYGOTE_BOOT, json.dumps(cfg)],
            pass_fds=(child_sock.fileno(),), close_fds=True, env=env, cwd="/",
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    except BaseException:
        parent_sock.close()
        raise
    finally:
        child_sock.close()
    return proc, parent_sock


def confinement_roots(edition: str) -> dict:
    """(grader side) What the sandbox may read, execute and nothing more: the
    interpreter's standard library and site-packages, the edition, system libraries
    and a few device files. Refuses if the reference library would be readable."""
    runtime = runtime_roots()
    import irl_lab

    reference = os.path.realpath(os.path.dirname(irl_lab.__file__))
    for r in runtime + ["/usr", "/lib", "/lib64", "/bin"]:
        r = os.path.realpath(r)
        if reference == r or reference.startswith(r.rstrip("/") + "/"):
            raise RuntimeError(f"the reference library {reference} lies below {r}, which the sandbox must "
                               "read: install irl_lab editable (pip install -e .) or put it on PYTHONPATH")
        if os.path.exists(os.path.join(r, "irl_lab", "__init__.py")):
            raise RuntimeError(f"{r} holds a copy of irl_lab, and the sandbox must read {r}: install "
                               "irl_lab editable (pip install -e .) or put it on PYTHONPATH")
    etc = [f for f in ("/etc/ld.so.cache", "/etc/localtime", "/etc/passwd", "/etc/group", "/etc/nsswitch.conf")
           if os.path.exists(f)]
    devices = [d for d in ("/dev/zero", "/dev/urandom", "/dev/random") if os.path.exists(d)]
    sinks = [d for d in ("/dev/null", "/dev/full") if os.path.exists(d)]
    return {"runtime": runtime, "read": runtime + [edition] + etc + devices, "write": sinks,
            "execute": [p for p in ("/usr", "/bin", "/lib", "/lib64") if os.path.exists(p)],
            "hide": checkout_pointers(runtime, os.path.dirname(reference))}


def checkout_pointers(runtime: Sequence[str], checkout: str) -> list:
    """(grader side) Files below the import roots that name ``checkout``: an editable
    install's finder and ``.pth``, ``direct_url.json``, ``.egg-link``. The sandbox sees them
    empty (a bind mount of /dev/null in its mount namespace), so the path of the checkout,
    and with it the full reference, cannot be learnt from the installed library."""
    out = []
    needle = checkout.encode()
    for root in runtime:
        if "site-packages" not in root and "dist-packages" not in root:
            continue
        try:
            entries = list(os.scandir(root))
        except OSError:
            continue
        for e in entries:
            cands = []
            if e.name.endswith((".pth", ".egg-link")) or e.name.startswith("__editable__"):
                cands.append(e.path)
            elif e.name.endswith(".dist-info") and e.is_dir():
                cands.append(os.path.join(e.path, "direct_url.json"))
            for c in cands:
                try:
                    with open(c, "rb") as f:
                        data = f.read(1 << 20)
                except OSError:
                    continue
                if needle in data or os.path.basename(c).startswith("__editable__"):
                    out.append(c)
    return sorted(set(out))


#: Where a sandbox user could leave files outside its working directory (only without
#: the private mount namespace and Landlock): every world-writable place of a usual system.
SHARED_WRITABLE = ("/tmp", "/var/tmp", "/dev/shm", "/dev/mqueue", "/run/lock", "/run/shm", "/var/lock")


def remove_tree(path: str) -> None:
    """(grader side) Remove ``path`` and everything below it, however deep.

    ``shutil.rmtree`` recurses (one frame and one descriptor per level) and names
    entries by full path: a 3000-deep tree defeats it. Here each subdirectory is first
    moved up to ``path`` itself (a rename within one filesystem), so the walk never holds
    more than two descriptors and never builds a long path. Symlinks are unlinked, never
    followed.
    """
    import secrets
    import stat as _stat

    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not _stat.S_ISDIR(st.st_mode):
        os.unlink(path)
        return
    top = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        os.fchmod(top, 0o700)
        queue = ["."]
        while queue:
            name = queue.pop()
            fd = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=top)
            try:
                os.fchmod(fd, 0o700)  # a directory made unwritable by its owner
                with os.scandir(fd) as it:
                    entries = [(e.name, e.is_dir(follow_symlinks=False)) for e in it]
                for entry, is_dir in entries:
                    if is_dir:
                        flat = f".rm-{secrets.token_hex(8)}"
                        os.rename(entry, flat, src_dir_fd=fd, dst_dir_fd=top)
                        queue.append(flat)
                    else:
                        os.unlink(entry, dir_fd=fd)
            finally:
                os.close(fd)
            if name != ".":
                os.rmdir(name, dir_fd=top)  # its subdirectories were moved up, its files unlinked
    finally:
        os.close(top)
    os.rmdir(path)


def scrub_user_files(uid: int, dirs: Sequence[str] = SHARED_WRITABLE) -> int:
    """(grader side) Remove what ``uid`` left in the shared temporary directories
    (only reachable where Landlock is unavailable). Returns how many entries went."""
    n = 0
    for d in dict.fromkeys(os.path.realpath(d) for d in dirs):  # /run/shm, /var/lock: often links
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for e in entries:
            try:
                if e.stat(follow_symlinks=False).st_uid != uid:
                    continue
                remove_tree(e.path)
                n += 1
            except OSError:
                pass
    return n


_SYSV = (("shm", 0), ("msg", 0), ("sem", 0))


def sysv_objects() -> list:
    """(grader side) Every SysV IPC object of the grader's IPC namespace, as dicts
    ``{"kind": "shm"|"msg"|"sem", "id", "uid", "cuid", "cpid"}`` (``cpid`` only for shm)."""
    out = []
    for kind, _ in _SYSV:
        try:
            with open(f"/proc/sysvipc/{kind}") as f:
                head = f.readline().split()
                for line in f:
                    row = dict(zip(head, line.split()))
                    idk = {"shm": "shmid", "msg": "msqid", "sem": "semid"}[kind]
                    try:
                        out.append({"kind": kind, "id": int(row[idk]), "uid": int(row["uid"]),
                                    "cuid": int(row["cuid"]), "cpid": int(row.get("cpid", -1)),
                                    "key": int(row["key"])})
                    except (KeyError, ValueError):
                        pass
        except OSError:
            pass
    return out


def remove_sysv(objects: Sequence[dict]) -> int:
    """(grader side) ``IPC_RMID`` each of ``objects`` (from :func:`sysv_objects`).
    Returns how many went."""
    import ctypes

    libc = _libc()
    n = 0
    for o in objects:
        if o["kind"] == "shm":
            r = libc.shmctl(ctypes.c_int(o["id"]), 0, None)
        elif o["kind"] == "msg":
            r = libc.msgctl(ctypes.c_int(o["id"]), 0, None)
        else:
            r = libc.semctl(ctypes.c_int(o["id"]), 0, 0)
        n += r == 0
    return n


def remove_user_sysv(uid: int) -> int:
    """(grader side) Remove every SysV object owned or created by ``uid`` (a slot user).
    Needed where the IPC namespace or seccomp was refused: a segment outlives every process."""
    return remove_sysv([o for o in sysv_objects() if uid in (o["uid"], o["cuid"])])


def isolation_refusal(weak_isolation: bool) -> str:
    """Why grading must not start on this host ('' if it may): no Landlock without --weak-isolation."""
    if landlock_abi() >= 1 or weak_isolation:
        return ""
    return ("grading refused: this kernel or container does not provide Landlock, so the checkout, the "
            "submission file and other sandboxes' files would be kept from student code only by file modes. "
            "Pass --weak-isolation to grade anyway; every result then says so.")
