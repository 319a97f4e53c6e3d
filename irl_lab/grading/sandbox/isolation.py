"""Isolation of a sandbox process: users, slots' bookkeeping, environment, limits."""
from __future__ import annotations

import os
import pwd
import subprocess
import sys
import tempfile
import time
from pathlib import Path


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


_RESULT_FD = 3


_EXIT_SETUP = 70  # the sandbox could not be set up: the grader's fault


_EXIT_CHANNEL = 71  # the harness lost its channels after student code ran


def _is_root() -> bool:
    return os.geteuid() == 0


def _user_name(slot: int) -> str:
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


def _slot_lock_dir() -> Path:
    # /run is root's own tmpfs: a sandbox user cannot pre-create the directory there.
    base = Path("/run") if _is_root() and os.access("/run", os.W_OK) else Path(tempfile.gettempdir())
    return _private_dir(base / f"irl_lab_grading_slots_{os.geteuid()}")


def _uid_pids(uid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                if os.stat(f"/proc/{name}").st_uid == uid and _alive(int(name)):
                    out.append(int(name))
            except OSError:
                pass
    return out


def _alive(pid: int) -> bool:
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


def _uid_rss(uid: int) -> int:
    return sum(_pss(pid) for pid in _uid_pids(uid))


def _tree_rss(pid: int) -> int:
    try:
        import psutil

        p = psutil.Process(pid)
        return sum(q.memory_info().rss for q in [p] + p.children(recursive=True))
    except Exception:
        return 0


def _clean_env(workdir: str = "/") -> dict:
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


def _anchor_import_roots() -> None:  # pragma: no cover - runs in the sandbox
    """Keep lazy imports working after the privilege drop.

    The installation (a venv inside a private checkout, pyenv under /root) may
    sit below directories the sandbox user cannot traverse. Holding an
    ``O_PATH`` descriptor on each import root, opened while still root, and
    importing through ``/proc/self/fd/N`` makes lookups start at that root:
    only the root and what lies below it (world-readable as installed) need
    to be searchable, never the directories above it.
    """
    import importlib

    anchors: dict = {}
    for entry in sys.path:
        if entry and os.path.isabs(entry) and entry not in anchors and os.path.isdir(entry):
            try:
                fd = os.open(entry, os.O_PATH | os.O_DIRECTORY | os.O_CLOEXEC)
            except OSError:
                continue
            anchors[entry.rstrip("/")] = f"/proc/self/fd/{fd}"
    roots = sorted(anchors, key=len, reverse=True)

    def moved(p):
        if not isinstance(p, str):
            return p
        for r in roots:
            if p == r or p.startswith(r + "/"):
                return anchors[r] + p[len(r):]
        return p

    sys.path[:] = [moved(p) for p in sys.path]
    for mod in list(sys.modules.values()):
        path = getattr(mod, "__path__", None)
        if isinstance(path, list):
            path[:] = [moved(p) for p in path]
    sys.path_importer_cache.clear()
    importlib.invalidate_caches()
