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
from __future__ import annotations

import builtins
import io
import json
import os
import pwd
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import scipy.sparse as sp

# Bound when the zygote imports this module, before any student code: a
# submission that replaces irl_lab.MDP cannot change how its inputs are built.
from irl_lab import MDP as _MDP
from irl_lab import Demonstration as _Demonstration
from irl_lab import Trajectories as _Trajectories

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

GiB = 1024 ** 3
MiB = 1024 ** 2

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


@dataclass(frozen=True)
class Limits:
    """Resource limits of one sandbox process.

    The defaults leave a correct chapter-sized solution an order of magnitude
    of headroom (a sandbox maps ~0.3 GiB after the zygote's imports, and a
    graded call on a small MDP takes milliseconds) while bounding a hostile one.
    """

    cpu_seconds: int = 120
    memory_bytes: int = 2 * GiB
    max_processes: int = 16
    file_size_bytes: int = 16 * MiB
    open_files: int = 256
    startup_timeout: float = 60.0
    call_timeout: float = 10.0
    output_bytes: int = 64 * 1024
    message_bytes: int = 32 * MiB
    # Total resident memory of everything the sandbox user runs; only matters
    # when a submission forks, since RLIMIT_AS binds each process alone.
    memory_watch_bytes: int = 3 * GiB


@dataclass(frozen=True)
class Cell:
    """One code cell of a submission: its index among code cells (from 1) and source."""

    index: int
    source: str


@dataclass(frozen=True)
class RngSeed:
    """Stands for ``np.random.default_rng(seed)`` in a graded call's arguments.

    A Generator cannot cross the boundary as data; its seed can, and each side
    builds a fresh generator from it.
    """

    seed: int


class GradingTrapError(RuntimeError):
    """Raised in the sandbox when code calls a reference that is being graded."""


# ---------------------------------------------------------------------------
# Wire format: frames of (JSON header, binary payload)
# ---------------------------------------------------------------------------
_MAGIC = b"IRL1"
_FRAME = struct.Struct(">4sIQ")  # magic, header length, payload length
_MAX_HEADER = 4 * MiB


def _frame(header: dict, payload: bytes = b"") -> bytes:
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    return _FRAME.pack(_MAGIC, len(head), len(payload)) + head + payload


_NUMERIC_KINDS = "biuf"


def encode_value(value: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """Encode arguments as a JSON tree plus a dict of numeric arrays.

    Supported: numbers, strings, None, numeric ndarrays, :class:`irl_lab.MDP`,
    :class:`irl_lab.Trajectories`, :class:`irl_lab.Demonstration`,
    :class:`RngSeed`, and tuples, lists and str-keyed dicts of those.
    """
    arrays: dict[str, np.ndarray] = {}

    def arr(a) -> dict:
        a = np.asarray(a)
        if a.dtype.kind not in _NUMERIC_KINDS:
            raise TypeError(f"cannot send an array of dtype {a.dtype}")
        key = f"a{len(arrays)}"
        arrays[key] = a
        return {"$a": key}

    def enc(v):
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, (int, np.integer)):
            return {"$int": int(v)}
        if isinstance(v, (float, np.floating)):
            return {"$float": float(v)}
        if isinstance(v, np.ndarray):
            return arr(v)
        if isinstance(v, _MDP):
            P = v.P
            return {
                "$mdp": {
                    "data": arr(P.data),
                    "indices": arr(P.indices),
                    "indptr": arr(P.indptr),
                    "shape": [int(P.shape[0]), int(P.shape[1])],
                    "n_actions": v.n_actions,
                    "features": arr(v.features),
                    "gamma": float(v.gamma),
                    "initial": arr(v.initial),
                }
            }
        if isinstance(v, _Trajectories):
            return {"$traj": {"states": arr(v.states), "actions": arr(v.actions)}}
        if isinstance(v, _Demonstration):
            return {"$demo": {"mdp": enc(v.mdp), "eta": arr(v.eta), "loss": arr(v.loss),
                              "weight": float(v.weight)}}
        if isinstance(v, RngSeed):
            return {"$rng": int(v.seed)}
        if isinstance(v, tuple):
            return {"$tuple": [enc(x) for x in v]}
        if isinstance(v, list):
            return [enc(x) for x in v]
        if isinstance(v, dict):
            if not all(isinstance(k, str) for k in v):
                raise TypeError("only str-keyed dicts can be sent")
            return {"$dict": {k: enc(x) for k, x in v.items()}}
        raise TypeError(f"cannot send a {type(v).__name__} to the sandbox")

    return enc(value), arrays


def decode_value(tree: Any, arrays: dict[str, np.ndarray]) -> Any:
    """Inverse of :func:`encode_value` (arrays come back writable copies)."""

    def dec(v):
        if isinstance(v, list):
            return [dec(x) for x in v]
        if not isinstance(v, dict):
            return v
        if "$a" in v:
            return np.array(arrays[v["$a"]])
        if "$int" in v:
            return int(v["$int"])
        if "$float" in v:
            return float(v["$float"])
        if "$tuple" in v:
            return tuple(dec(x) for x in v["$tuple"])
        if "$dict" in v:
            return {k: dec(x) for k, x in v["$dict"].items()}
        if "$rng" in v:
            return np.random.default_rng(int(v["$rng"]))
        if "$traj" in v:
            t = v["$traj"]
            return _Trajectories(dec(t["states"]), dec(t["actions"]))
        if "$demo" in v:
            d = v["$demo"]
            return _Demonstration(dec(d["mdp"]), dec(d["eta"]), dec(d["loss"]), float(d["weight"]))
        if "$mdp" in v:
            m = v["$mdp"]
            P = sp.csr_matrix((dec(m["data"]), dec(m["indices"]), dec(m["indptr"])), shape=tuple(m["shape"]))
            return _MDP(P, dec(m["features"]), m["gamma"], dec(m["initial"]), n_actions=m["n_actions"])
        raise ValueError(f"unknown encoded value {sorted(v)}")

    return dec(tree)


def _pack_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    """Arrays as one payload: a JSON index (key, byte length) then ``.npy`` blobs.

    ``.npy`` rather than ``.npz`` keeps ``zipfile`` (and its codecs) out of the
    sandbox's import path.
    """
    blobs, index = [], []
    for key, a in arrays.items():
        buf = io.BytesIO()
        np.save(buf, np.asarray(a), allow_pickle=False)  # keeps 0-d arrays 0-d
        blobs.append(buf.getvalue())
        index.append([key, len(blobs[-1])])
    head = json.dumps(index).encode()
    return struct.pack(">I", len(head)) + head + b"".join(blobs)


def _unpack_arrays(payload: bytes) -> dict[str, np.ndarray]:
    if not payload:
        return {}
    (n,) = struct.unpack_from(">I", payload)
    index = json.loads(payload[4:4 + n])
    out, pos = {}, 4 + n
    for key, length in index:
        blob = payload[pos:pos + int(length)]
        pos += int(length)
        # allow_pickle=False: an object array from the child is refused, never unpickled.
        out[str(key)] = np.load(io.BytesIO(blob), allow_pickle=False)
    if pos != len(payload):
        raise ValueError("trailing bytes in an array payload")
    return out


# ---------------------------------------------------------------------------
# Users, slots (parent side)
# ---------------------------------------------------------------------------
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


@dataclass
class Slot:
    """A claim on one sandbox user for the lifetime of one sandbox process."""

    index: int
    uid: Optional[int]
    gid: Optional[int]
    _fd: int = field(repr=False, default=-1)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing drops the flock
            self._fd = -1


class SlotPool:
    """Exclusive sandbox users, shared safely by threads and processes.

    A slot is held with ``flock`` on a file in a directory only the grader can
    use, so two graders (say, two pytest-xdist workers) never run sandboxes
    under the same uid at once, and killing "every process of this uid" after
    a run can only hit that run's leftovers.
    """

    def __init__(self, max_slots: int = 16):
        self.max_slots = max_slots

    def acquire(self, timeout: float = 600.0) -> Slot:
        import fcntl

        root = _is_root()
        lock_dir = _slot_lock_dir()
        deadline = time.monotonic() + timeout
        while True:
            for i in range(self.max_slots):
                fd = os.open(lock_dir / f"slot{i}.lock", os.O_RDWR | os.O_CREAT, 0o600)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    os.close(fd)
                    continue
                try:
                    if root:
                        uid, gid = ensure_user(_user_name(i))
                        slot = Slot(i, uid, gid, fd)
                        zygote().kill_user(uid, gid)  # leftovers of a grader that died
                    else:
                        slot = Slot(i, None, None, fd)
                except BaseException:
                    os.close(fd)
                    raise
                return slot
            if time.monotonic() > deadline:
                raise TimeoutError("no free sandbox slot")
            time.sleep(0.05)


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


# ---------------------------------------------------------------------------
# The zygote: a clean, trusted process that forks the sandboxes
# ---------------------------------------------------------------------------
# Modules imported once by the zygote (with every module of irl_lab), so that
# a sandbox starts in ~10 ms instead of paying ~1.5 s of imports. Anything
# else imports lazily, after the privilege drop, through the import-root
# anchors of _anchor_import_roots.
PRELOAD = (
    "irl_lab", "numpy", "scipy", "scipy.sparse", "scipy.sparse.linalg", "scipy.linalg",
    "scipy.optimize", "scipy.special", "scipy.stats", "scipy.integrate", "scipy.interpolate",
    "scipy.spatial", "scipy.sparse.csgraph", "cvxpy", "matplotlib", "matplotlib.pyplot",
    "abc", "base64", "bisect", "collections", "contextlib", "copy", "ctypes", "dataclasses",
    "decimal", "enum", "fractions", "functools", "glob", "hashlib", "heapq", "importlib",
    "importlib.util", "inspect", "io", "itertools", "json", "linecache", "math", "multiprocessing",
    "numbers", "operator", "pathlib", "pickle", "random", "re", "resource", "shutil", "signal",
    "statistics", "string", "struct", "subprocess", "tempfile", "textwrap", "threading", "time",
    "timeit", "traceback", "types", "typing", "warnings",
)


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


_ZYGOTE_BOOT = r"""
import sys, json
cfg = json.loads(sys.argv[1])
sys.path.insert(0, cfg["path"])
import irl_lab.grading.sandbox as _sb
_sb._zygote_main(cfg)
"""


class Zygote:
    """Parent-side handle on the zygote process.

    The zygote is started with a clean environment (no secret), imports
    :data:`PRELOAD`, and never runs student code nor sees a hidden case: on
    request it forks a child that sets its limits, drops privileges and only
    then reads the submission. It is a child subreaper, so everything a
    sandbox leaves behind is reaped and no zombie counts against a user's
    process limit. One zygote serves every sandbox of a grading run.
    """

    def __init__(self):
        import socket

        import irl_lab

        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict = {}
        self._exits: dict = {}
        self._next = 0
        # SEQPACKET keeps message boundaries, so each request arrives with exactly its own fds.
        parent_sock, child_sock = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        cfg = {"path": str(Path(irl_lab.__file__).resolve().parent.parent), "fd": child_sock.fileno()}
        env = _clean_env()
        # The zygote is trusted: it may use the grader's HOME (matplotlib's font cache);
        # each sandbox gets its own empty HOME.
        env["HOME"] = os.environ.get("HOME", "/")
        del env["MPLCONFIGDIR"], env["TMPDIR"]
        self.proc = subprocess.Popen(
            [sys.executable, "-s", "-P", "-B", "-c", _ZYGOTE_BOOT, json.dumps(cfg)],
            pass_fds=(child_sock.fileno(),), close_fds=True, env=env, cwd="/",
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        child_sock.close()
        self.sock = parent_sock
        self._reader = threading.Thread(target=self._read_loop, name="irl_lab-zygote", daemon=True)
        self._reader.start()
        self.request({"op": "ping"}, timeout=120)

    def alive(self) -> bool:
        return self.proc.poll() is None and self._reader.is_alive()

    def _read_loop(self) -> None:
        while True:
            try:
                chunk = self.sock.recv(65536)
            except OSError:
                chunk = b""
            if not chunk:
                with self._cond:
                    self._replies["dead"] = True
                    self._cond.notify_all()
                return
            msg = json.loads(chunk)
            with self._cond:
                if "exited" in msg:
                    self._exits[int(msg["exited"])] = int(msg["status"])
                else:
                    self._replies[msg["reply"]] = msg
                self._cond.notify_all()

    def request(self, msg: dict, fds: Sequence[int] = (), timeout: float = 30.0) -> dict:
        import socket

        with self._lock:
            self._next += 1
            rid = self._next
            socket.send_fds(self.sock, [json.dumps(dict(msg, id=rid)).encode()], list(fds))
        deadline = time.monotonic() + timeout
        with self._cond:
            while rid not in self._replies:
                if self._replies.get("dead"):
                    raise RuntimeError("the sandbox zygote died")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError("the sandbox zygote did not answer")
                self._cond.wait(left)
            return self._replies.pop(rid)

    def spawn(self, cfg: dict, cmd_r: int, out_w: int, res_w: int) -> int:
        reply = self.request({"op": "spawn", "cfg": cfg}, fds=(cmd_r, out_w, res_w))
        if "error" in reply:
            raise RuntimeError(f"could not start a sandbox: {reply['error']}")
        return int(reply["pid"])

    def exit_status(self, pid: int, timeout: float) -> Optional[int]:
        """The raw wait status of sandbox ``pid``, waiting up to ``timeout`` s for it to end."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while pid not in self._exits:
                left = deadline - time.monotonic()
                if left <= 0 or self._replies.get("dead"):
                    return None
                self._cond.wait(left)
            return self._exits[pid]

    def forget(self, pid: int) -> None:
        with self._cond:
            self._exits.pop(pid, None)

    def kill_user(self, uid: int, gid: int) -> None:
        """SIGKILL every process of ``uid`` (root only).

        ``kill(-1, SIGKILL)`` issued *as* that user reaches all its processes
        in one pass over the kernel's task list, which a fork bomb cannot
        outrun. Repeated until /proc shows none alive.
        """
        for _ in range(50):
            if not _uid_pids(uid):
                return
            self.request({"op": "kill_user", "uid": uid, "gid": gid})
            time.sleep(0.01)
        if _uid_pids(uid):
            raise RuntimeError(f"could not stop the processes of sandbox uid {uid}")

    def close(self) -> None:
        try:
            self.sock.close()
        finally:
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


_ZYGOTE: Optional[Zygote] = None
_ZYGOTE_LOCK = threading.Lock()


def zygote() -> Zygote:
    """The process-wide zygote, (re)started on first use or if it died."""
    global _ZYGOTE
    with _ZYGOTE_LOCK:
        if _ZYGOTE is None or not _ZYGOTE.alive():
            _ZYGOTE = Zygote()
        return _ZYGOTE


# ---------------------------------------------------------------------------
# Parent side: one sandbox process
# ---------------------------------------------------------------------------
@dataclass
class StartReport:
    """What the child reports once the notebook's top-level code has run."""

    ok: bool
    notes: list = field(default_factory=list)  # top-level errors: {"cell": n, "error": {...}}
    defined: dict = field(default_factory=dict)  # name -> "function" | "missing" | type name
    traps: list = field(default_factory=list)
    failure: Optional[str] = None  # why the process died before it was ready


@dataclass
class CallResult:
    """The outcome of one graded call.

    ``status`` is ``"ok"`` (``value`` holds the decoded data), ``"error"`` (the
    student's code raised: ``error`` describes it), ``"bad_output"`` (the return
    value is not numeric data: ``error["message"]`` says why) or ``"crash"``
    (the process died, hung or broke the protocol: ``failure`` says how; the
    session is then dead).
    """

    status: str
    value: Any = None
    returned_type: Optional[str] = None
    error: Optional[dict] = None
    failure: Optional[str] = None
    traps: list = field(default_factory=list)


def _signal_name(sig: int) -> str:
    try:
        name = signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"
    meaning = {
        "SIGSEGV": "segmentation fault",
        "SIGKILL": "killed",
        "SIGXCPU": "CPU time limit exceeded",
        "SIGXFSZ": "file size limit exceeded",
        "SIGABRT": "aborted",
        "SIGBUS": "bus error",
        "SIGFPE": "floating-point exception",
        "SIGILL": "illegal instruction",
    }.get(name)
    return f"{name} ({meaning})" if meaning else name


class _Dead(Exception):
    """The child can no longer be talked to; ``args[0]`` says why, for the student."""


class Session:
    """One sandbox process running one submission with one set of traps.

    Use as a context manager::

        with Session(cells, forbidden=[...], functions=["f"], pool=pool) as s:
            report = s.start()
            result = s.call("f", (mdp, policy), {})
    """

    def __init__(
        self,
        cells: Sequence[Cell],
        *,
        forbidden: Sequence[str] = (),
        functions: Sequence[str] = (),
        limits: Limits = Limits(),
        pool: Optional[SlotPool] = None,
        grading_for: str = "",
    ):
        self.cells = list(cells)
        self.forbidden = list(forbidden)
        self.functions = list(functions)
        self.limits = limits
        self.pool = pool or SlotPool()
        self.grading_for = grading_for
        self.pid: Optional[int] = None
        self.slot: Optional[Slot] = None
        self.workdir: Optional[str] = None
        self.output = bytearray()
        self.output_total = 0
        self.dead: Optional[str] = None
        self._res_r = -1
        self._out_r = -1
        self._cmd_w = -1
        self._buf = bytearray()
        self._poller = None
        self._call_id = 0
        self._pending_traps: list = []
        self.running_cell: Optional[int] = None  # the top-level cell the child last said it started

    # -- lifecycle ---------------------------------------------------------
    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _rlimits(self) -> list:
        L = self.limits
        nproc = L.max_processes
        if self.slot is not None and self.slot.uid is None:
            # Same uid as the grader: RLIMIT_NPROC counts all of that user's processes.
            nproc += len(_uid_pids(os.geteuid())) + 64
        return [
            ("RLIMIT_CPU", L.cpu_seconds, L.cpu_seconds + 5),
            ("RLIMIT_AS", L.memory_bytes, L.memory_bytes),
            ("RLIMIT_NPROC", nproc, nproc),
            ("RLIMIT_FSIZE", L.file_size_bytes, L.file_size_bytes),
            ("RLIMIT_NOFILE", L.open_files, L.open_files),
            ("RLIMIT_CORE", 0, 0),
        ]

    def start(self) -> StartReport:
        """Fork the sandbox, send it the program, wait until its top level has run."""
        self.slot = self.pool.acquire()
        self.workdir = tempfile.mkdtemp(prefix="irl_lab_sandbox_")
        uid, gid = self.slot.uid, self.slot.gid
        if uid is not None:
            os.chown(self.workdir, uid, gid)
        res_r, res_w = os.pipe()
        out_r, out_w = os.pipe()
        cmd_r, cmd_w = os.pipe()
        try:  # a 1 MiB pipe: a flood of output costs 16x fewer reads to drain
            import fcntl

            fcntl.fcntl(out_r, 1031, 1 << 20)  # F_SETPIPE_SZ
        except OSError:
            pass
        cfg = {
            "uid": uid,
            "gid": gid,
            "workdir": self.workdir,
            "rlimits": self._rlimits(),
            "max_message": self.limits.message_bytes,
            "grading_for": self.grading_for,
        }
        self._res_r, self._out_r, self._cmd_w = res_r, out_r, cmd_w
        try:
            self.pid = zygote().spawn(cfg, cmd_r, out_w, res_w)
        finally:
            for fd in (res_w, out_w, cmd_r):
                os.close(fd)
        os.set_blocking(res_r, False)
        os.set_blocking(out_r, False)
        deadline = time.monotonic() + self.limits.startup_timeout
        try:
            self._send({"kind": "program", "cells": [[c.index, c.source] for c in self.cells],
                        "forbidden": self.forbidden, "functions": self.functions})
            header, _ = self._recv(deadline, phase="startup")
            while header.get("kind") in ("trap", "cell"):
                if header["kind"] == "cell":
                    self._note_cell(header.get("index"))
                else:
                    self._pending_traps.append(_clean_trap(header))
                header, _ = self._recv(deadline, phase="startup")
            if header.get("kind") != "ready":
                raise _Dead("the sandbox broke the grading protocol during start-up "
                            "(did your code write to the grader's file descriptors?)")
        except _Dead as exc:
            self._die(str(exc))
            return StartReport(ok=False, failure=self.dead, traps=self._take_traps())
        notes = [_clean_note(n) for n in header.get("notes", [])][:50]
        defined = {str(k)[:100]: str(v)[:100] for k, v in dict(header.get("defined", {})).items()}
        return StartReport(ok=True, notes=notes, defined=defined, traps=self._take_traps())

    def call(self, function: str, args: tuple, kwargs: dict, output: Any = "array") -> CallResult:
        """Run ``function(*args, **kwargs)`` in the child and bring back its output as data.

        ``output`` tells the child how to turn the return value into arrays:
        ``"array"`` (``np.asarray`` of it), ``{"tuple": n}`` or ``{"attrs": [names]}``.
        """
        if self.dead:
            return CallResult("crash", failure=self.dead)
        self._call_id += 1
        tree, arrays = encode_value({"args": tuple(args), "kwargs": dict(kwargs)})
        deadline = time.monotonic() + self.limits.call_timeout
        try:
            self._send({"kind": "call", "id": self._call_id, "function": function,
                        "tree": tree, "output": output}, _pack_arrays(arrays))
            while True:
                header, payload = self._recv(deadline, phase="call")
                if header.get("kind") == "trap":
                    self._pending_traps.append(_clean_trap(header))
                    continue
                break
            if header.get("id") != self._call_id or header.get("kind") not in ("result", "error", "bad_output"):
                raise _Dead("the sandbox broke the grading protocol "
                            "(did your code write to the grader's file descriptors or fork?)")
        except _Dead as exc:
            self._die(str(exc))
            return CallResult("crash", failure=self.dead, traps=self._take_traps())
        traps = self._take_traps()
        kind = header["kind"]
        rtype = _clean_text(header.get("returned_type", ""), 80) or None
        if kind == "error":
            return CallResult("error", error=_clean_error(header.get("error", {})), traps=traps)
        if kind == "bad_output":
            return CallResult("bad_output", returned_type=rtype,
                              error={"message": _clean_text(header.get("message", ""), 400)}, traps=traps)
        try:
            arrays_in = _unpack_arrays(payload)
            for a in arrays_in.values():
                if a.dtype.kind not in _NUMERIC_KINDS:
                    raise ValueError(f"non-numeric dtype {a.dtype}")
            value = _decode_output(header.get("value"), arrays_in)
        except Exception as exc:  # malformed data from the child: refuse it
            return CallResult("bad_output", returned_type=rtype,
                              error={"message": f"the returned data could not be read ({type(exc).__name__})"},
                              traps=traps)
        return CallResult("ok", value=value, returned_type=rtype, traps=traps)

    def close(self) -> None:
        """Stop the child (politely if alive), kill what it left, clean up."""
        if self.pid is not None:
            if self.dead is None:
                try:
                    self._send({"kind": "exit"})
                except _Dead:
                    pass
                zygote().exit_status(self.pid, timeout=2.0)
            self._kill()
            zygote().forget(self.pid)
            self.pid = None
        for fd in (self._res_r, self._out_r, self._cmd_w):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._res_r = self._out_r = self._cmd_w = -1
        if self.workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None
        if self.slot is not None:
            self.slot.release()
            self.slot = None

    # -- internals ---------------------------------------------------------
    def _note_cell(self, index: Any) -> None:
        if isinstance(index, int) and any(c.index == index for c in self.cells):
            self.running_cell = index

    def _running_cell_text(self) -> str:
        """' while running code cell 7 (which begins `...`)', or '' if no cell was announced."""
        if self.running_cell is None:
            return ""
        src = next((c.source for c in self.cells if c.index == self.running_cell), "")
        first = next((ln.strip() for ln in src.split("\n") if ln.strip() and not ln.strip().startswith("#")), "")
        first = first if len(first) <= 60 else first[:57] + "..."
        return f" while running code cell {self.running_cell}" + (f" (which begins `{first}`)" if first else "")

    def _take_traps(self) -> list:
        t, self._pending_traps = self._pending_traps, []
        return t

    def _kill(self) -> None:
        if self.pid is None:
            return
        try:
            os.killpg(self.pid, signal.SIGKILL)  # the sandbox is a session leader
        except (ProcessLookupError, PermissionError):
            pass
        if self.slot is not None and self.slot.uid is not None:
            zygote().kill_user(self.slot.uid, self.slot.gid)

    def _die(self, reason: str) -> None:
        if self.dead is None:
            self.dead = reason
        self._kill()

    def _send(self, header: dict, payload: bytes = b"") -> None:
        data = memoryview(_frame(header, payload))
        try:
            while data:
                n = os.write(self._cmd_w, data)
                data = data[n:]
        except (BrokenPipeError, OSError):
            raise _Dead(self._exit_reason("the sandbox stopped reading its input"))

    def _drain_output(self) -> None:
        while True:
            try:
                chunk = os.read(self._out_r, 1 << 20)
            except BlockingIOError:
                return
            except OSError:
                return
            if not chunk:
                return
            self.output_total += len(chunk)
            room = self.limits.output_bytes - len(self.output)
            if room > 0:
                self.output += chunk[:room]

    def _exit_reason(self, default: str) -> str:
        if self.pid is None:
            return default
        status = zygote().exit_status(self.pid, timeout=1.0)
        if status is None:
            return default
        if os.WIFSIGNALED(status):
            sig = os.WTERMSIG(status)
            if sig == signal.SIGXCPU:
                return f"the CPU time limit of {self.limits.cpu_seconds} s was exceeded"
            if sig == signal.SIGKILL:
                return ("the process was killed by SIGKILL (the CPU time limit, the out-of-memory "
                        "killer, or your own code)")
            return f"the process was killed by {_signal_name(sig)}"
        code = os.WEXITSTATUS(status)
        if code == _EXIT_SETUP:
            return "the sandbox could not be set up (a grader problem, not yours)"
        if code == _EXIT_CHANNEL:
            return ("the grader's channel to the sandbox was closed or corrupted "
                    "(did your code close or write to file descriptors it did not open?)")
        return (f"the process exited with status {code} (did your code call sys.exit/os._exit, "
                "or close the grader's file descriptors?)")

    def _watch_memory(self) -> None:
        if self.pid is None:
            return
        if self.slot is not None and self.slot.uid is not None:
            rss = _uid_rss(self.slot.uid)
        else:
            rss = _tree_rss(self.pid)
        if rss > self.limits.memory_watch_bytes:
            raise _Dead(f"your code used more than {_bytes(self.limits.memory_watch_bytes)} of memory "
                        "across its processes and was stopped")

    def _recv(self, deadline: float, phase: str) -> tuple[dict, bytes]:
        need = _FRAME.size
        have_prefix = False
        payload_len = head_len = 0
        # Memory is only worth watching (~10 ms per look) once a call has run a while.
        last_watch = time.monotonic()
        while True:
            if not have_prefix and len(self._buf) >= need:
                magic, head_len, payload_len = _FRAME.unpack_from(self._buf)
                if magic != _MAGIC or head_len > _MAX_HEADER:
                    raise _Dead("the sandbox broke the grading protocol "
                                "(did your code write to the grader's file descriptors?)")
                if payload_len > self.limits.message_bytes:
                    raise _Dead(f"your function's output is larger than "
                                f"{self.limits.message_bytes // MiB} MiB")
                have_prefix = True
                need = _FRAME.size + head_len + payload_len
            if have_prefix and len(self._buf) >= need:
                raw = bytes(self._buf[:need])
                del self._buf[:need]
                try:
                    head = json.loads(raw[_FRAME.size:_FRAME.size + head_len].decode("utf-8"))
                    if not isinstance(head, dict):
                        raise ValueError
                except ValueError:
                    raise _Dead("the sandbox broke the grading protocol (unreadable message)")
                return head, raw[_FRAME.size + head_len:]
            now = time.monotonic()
            if now >= deadline:
                self._drain_output()
                if phase == "startup":
                    raise _Dead(f"your notebook's top-level code did not finish within "
                                f"{self.limits.startup_timeout:g} s{self._running_cell_text()} "
                                "(an infinite loop, or waiting for input?)")
                raise _Dead(f"timed out after {self.limits.call_timeout:g} s "
                            f"(an infinite loop, or much too slow?)")
            if now - last_watch > 0.25:
                last_watch = now
                self._watch_memory()
            if self._poller is None:
                self._poller = select.poll()  # unlike select(), no limit on fd numbers
                for fd in (self._res_r, self._out_r):
                    self._poller.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)
            try:
                ready = {fd for fd, _ in self._poller.poll(max(1, int(min(0.25, deadline - now) * 1000)))}
            except InterruptedError:
                continue
            if self._out_r in ready:
                self._drain_output()
            if self._res_r in ready:
                try:
                    chunk = os.read(self._res_r, 1 << 20)
                except BlockingIOError:
                    chunk = None
                if chunk == b"":
                    self._drain_output()
                    what = "during start-up" if phase == "startup" else "while your function ran"
                    raise _Dead(self._exit_reason("the sandbox closed its result channel") + f" {what}")
                if chunk:
                    self._buf += chunk
                    if len(self._buf) > self.limits.message_bytes + _MAX_HEADER + _FRAME.size:
                        raise _Dead("your function's output is too large")


def _bytes(n: int) -> str:
    return f"{n / GiB:g} GiB" if n >= GiB else f"{n / MiB:g} MiB"


def _decode_output(tree: Any, arrays: dict) -> Any:
    if isinstance(tree, dict) and "$a" in tree:
        return arrays[tree["$a"]]
    if isinstance(tree, list):
        return tuple(_decode_output(t, arrays) for t in tree)
    if isinstance(tree, dict) and "$attrs" in tree:
        return {str(k): _decode_output(v, arrays) for k, v in tree["$attrs"].items()}
    raise ValueError("malformed output")


def _clean_text(s: Any, n: int) -> str:
    s = str(s)
    s = "".join(ch if ch.isprintable() or ch in "\n\t" else "?" for ch in s)
    return s if len(s) <= n else s[: n - 3] + "..."


def _clean_loc(loc: Any) -> Optional[dict]:
    if not isinstance(loc, dict):
        return None
    try:
        return {"cell": int(loc["cell"]), "line": int(loc["line"]), "function": _clean_text(loc.get("function", ""), 80)}
    except (KeyError, TypeError, ValueError):
        return None


def _clean_error(e: Any) -> dict:
    e = e if isinstance(e, dict) else {}
    return {
        "type": _clean_text(e.get("type", "Exception"), 80),
        "message": _clean_text(e.get("message", ""), 400),
        "location": _clean_loc(e.get("location")),
        "raised_in": _clean_text(e.get("raised_in", ""), 120),
        "not_implemented": bool(e.get("not_implemented", False)),
        "trap": bool(e.get("trap", False)),
    }


def _clean_note(n: Any) -> dict:
    n = n if isinstance(n, dict) else {}
    try:
        cell = int(n.get("cell", 0))
    except (TypeError, ValueError):
        cell = 0
    return {"cell": cell, "error": _clean_error(n.get("error", {}))}


def _clean_trap(h: dict) -> dict:
    return {
        "target": _clean_text(h.get("target", ""), 120),
        "during_call": bool(h.get("during_call", False)),
        "evasion": _clean_text(h.get("evasion", ""), 200),
        "location": _clean_loc(h.get("location")),
    }


# ---------------------------------------------------------------------------
# Child side: everything below runs inside the sandbox process
# ---------------------------------------------------------------------------
_RESULT_FD = 3
_EXIT_SETUP = 70  # the sandbox could not be set up: the grader's fault
_EXIT_CHANNEL = 71  # the harness lost its channels after student code ran


def _zygote_main(cfg: dict) -> None:  # pragma: no cover - runs in the zygote
    """Serve spawn / kill_user requests from the grader until it goes away."""
    import importlib
    import socket

    import pkgutil

    sock = socket.socket(fileno=int(cfg["fd"]))
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:
            pass
    # Every module of irl_lab: each sandbox then starts with all of it in memory.
    import irl_lab

    for info in pkgutil.walk_packages(irl_lab.__path__, "irl_lab."):
        try:
            importlib.import_module(info.name)
        except Exception:
            pass
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except Exception:
        pass
    children: set = set()

    def reply(msg: dict) -> None:
        sock.send(json.dumps(msg).encode())

    def reap() -> None:
        while True:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            if pid in children:
                children.discard(pid)
                reply({"exited": pid, "status": status})

    while True:
        reap()
        ready, _, _ = select.select([sock], [], [], 0.05)
        if not ready:
            continue
        try:
            data, fds, _, _ = socket.recv_fds(sock, 1 << 20, 8)
        except OSError:
            data, fds = b"", []
        if not data:  # the grader is gone: take the sandboxes with us
            for pid in children:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except OSError:
                    pass
            os._exit(0)
        msg = json.loads(data)
        rid = msg["id"]
        op = msg.get("op")
        if op == "ping":
            reply({"reply": rid})
        elif op == "spawn":
            try:
                pid = os.fork()
            except OSError as exc:
                reply({"reply": rid, "error": repr(exc)})
                for fd in fds:
                    os.close(fd)
                continue
            if pid == 0:
                try:
                    _sandbox_child(msg["cfg"], sock, fds)
                finally:
                    os._exit(_EXIT_SETUP)
            for fd in fds:
                os.close(fd)
            children.add(pid)
            reply({"reply": rid, "pid": pid})
        elif op == "kill_user":
            pid = os.fork()
            if pid == 0:
                try:
                    os.setgroups([])
                    os.setgid(int(msg["gid"]))
                    os.setuid(int(msg["uid"]))
                    os.kill(-1, signal.SIGKILL)
                finally:
                    os._exit(0)
            os.waitpid(pid, 0)
            reap()
            reply({"reply": rid})
        else:
            reply({"reply": rid, "error": f"unknown op {op!r}"})


def _sandbox_child(cfg: dict, sock, fds: list) -> None:  # pragma: no cover - runs in the sandbox
    """In a fresh fork of the zygote: isolate, limit, drop privileges, then run the harness."""
    import fcntl
    import resource

    os.setsid()  # own session and process group: killpg() reaches all of it
    high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in fds]  # out of the way of 0..3
    sock.close()
    cmd_r, out_w, res_w = high
    os.dup2(cmd_r, 0)
    os.dup2(out_w, 1)
    os.dup2(out_w, 2)
    os.dup2(res_w, _RESULT_FD)
    os.closerange(_RESULT_FD + 1, 1 << 16)  # nothing of the zygote's stays open
    workdir = cfg["workdir"]
    os.environ.update({"HOME": workdir, "TMPDIR": workdir, "MPLCONFIGDIR": workdir})
    tempfile.tempdir = None
    uid, gid = cfg["uid"], cfg["gid"]
    if uid is not None:
        _anchor_import_roots()
    for name, soft, hard in cfg["rlimits"]:
        resource.setrlimit(getattr(resource, name), (soft, hard))
    os.chdir(workdir)
    if uid is not None:
        os.setgroups([])
        os.setgid(gid)
        os.setuid(uid)
        if os.getuid() != uid or os.geteuid() != uid or os.getegid() != gid or os.getgroups():
            os._exit(_EXIT_SETUP)
        try:
            os.setuid(0)
        except PermissionError:
            pass
        else:
            os._exit(_EXIT_SETUP)  # privileges were not dropped for good
        try:  # setuid() made us non-dumpable: /proc/self/fd (the import roots) would be root's
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(4, 1, 0, 0, 0)  # PR_SET_DUMPABLE
        except Exception:
            pass
    os.umask(0o077)
    try:
        _child_main(dict(cfg, result_fd=_RESULT_FD))
    except BaseException:
        # Student code has run by now: a harness failure means it broke the channel.
        os._exit(_EXIT_CHANNEL)
    os._exit(0)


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


def _child_main(cfg: dict) -> None:  # pragma: no cover - runs in the sandbox
    """The harness: run the notebook's cells, then serve graded calls until told to exit."""
    # Capture what the harness needs before student code can monkeypatch it.
    _write, _read, _getpid, _exit = os.write, os.read, os.getpid, os._exit
    res_fd = int(cfg["result_fd"])
    max_message = int(cfg["max_message"])
    harness_pid = _getpid()
    lock = threading.Lock()
    state = {"call": None}

    def send(header: dict, payload: bytes = b"") -> None:
        if _getpid() != harness_pid:
            return  # a fork of the student's: only the harness speaks
        data = memoryview(_frame(header, payload))
        with lock:
            while data:
                n = _write(res_fd, data)
                data = data[n:]

    buf = bytearray()

    def recv() -> tuple[dict, bytes]:
        while True:
            if len(buf) >= _FRAME.size:
                magic, hl, pl = _FRAME.unpack_from(buf)
                if magic != _MAGIC:
                    _exit(_EXIT_CHANNEL)
                total = _FRAME.size + hl + pl
                if len(buf) >= total:
                    head = json.loads(bytes(buf[_FRAME.size:_FRAME.size + hl]))
                    payload = bytes(buf[_FRAME.size + hl:total])
                    del buf[:total]
                    return head, payload
            chunk = _read(0, 1 << 20)
            if not chunk:
                _exit(0)
            buf.extend(chunk)

    program, _ = recv()
    cells = [(int(i), str(src)) for i, src in program["cells"]]
    forbidden = list(program.get("forbidden", []))

    def student_location(tb_or_frame) -> Optional[dict]:
        loc = None
        if isinstance(tb_or_frame, types.TracebackType):
            tb = tb_or_frame
            while tb is not None:
                co = tb.tb_frame.f_code
                if co.co_filename.startswith("<cell "):
                    loc = {"cell": int(co.co_filename[6:-1]), "line": tb.tb_lineno, "function": co.co_name}
                tb = tb.tb_next
        else:
            f = tb_or_frame
            while f is not None:
                co = f.f_code
                if co.co_filename.startswith("<cell "):
                    return {"cell": int(co.co_filename[6:-1]), "line": f.f_lineno, "function": co.co_name}
                f = f.f_back
        return loc

    def describe(exc: BaseException) -> dict:
        try:
            msg = str(exc)
        except BaseException:
            msg = "<the exception's message could not be printed>"
        tb = exc.__traceback__
        raised_in = ""
        last = tb
        while last is not None and last.tb_next is not None:
            last = last.tb_next
        if last is not None:
            fn = last.tb_frame.f_code.co_filename
            if not fn.startswith("<cell "):
                raised_in = _short_module(fn)
        try:
            tname = type(exc).__name__
        except BaseException:
            tname = "Exception"
        return {
            "type": str(tname),
            "message": msg[:2000],
            "location": student_location(tb),
            "raised_in": raised_in,
            "not_implemented": isinstance(exc, NotImplementedError),
            "trap": isinstance(exc, GradingTrapError),
        }

    # -- traps -----------------------------------------------------------------
    def trap_handler(target: str):
        send({"kind": "trap", "target": target, "during_call": state["call"] is not None,
              "location": student_location(sys._getframe(1))})
        raise GradingTrapError(
            f"{target} is the reference solution of the function being graded, so it is disabled "
            f"while {cfg.get('grading_for') or 'this function'} is graded. Write it yourself "
            f"(numpy, scipy, cvxpy and lower-level irl_lab helpers are allowed)."
        )

    builtins.__irl_lab_trap__ = trap_handler
    trapped_files = set()
    for target in forbidden:
        fn, module = _resolve(target)
        if fn is None:
            continue
        fn.__code__ = _trap_code(fn, target)
        if module is not None and getattr(module, "__file__", None):
            trapped_files.add(module.__file__)
    if trapped_files:
        _install_audit_hook(frozenset(trapped_files), send, state, student_location)

    # -- the notebook's top level ----------------------------------------------
    main = types.ModuleType("__main__")
    main.__dict__["__builtins__"] = builtins
    main.__dict__["display"] = lambda *a, **k: None
    sys.modules["__main__"] = main
    ns = main.__dict__
    notes = []
    for index, source in cells:
        try:
            code = compile(source, f"<cell {index}>", "exec")
        except BaseException as exc:  # SyntaxError, or worse
            err = describe(exc)
            if isinstance(exc, SyntaxError) and exc.lineno:
                err["location"] = {"cell": index, "line": int(exc.lineno), "function": "<module>"}
            notes.append({"cell": index, "error": err})
            continue
        send({"kind": "cell", "index": index})  # so a timeout can name the cell that was running
        try:
            exec(code, ns)
        except BaseException as exc:  # SystemExit, KeyboardInterrupt: keep going
            if _getpid() != harness_pid:
                _exit(0)
            notes.append({"cell": index, "error": describe(exc)})
        if _getpid() != harness_pid:
            _exit(0)
    defined = {}
    for name in program.get("functions", []):
        obj = ns.get(name, None)
        defined[name] = "missing" if name not in ns else ("function" if callable(obj) else type(obj).__name__)
    send({"kind": "ready", "notes": notes, "defined": defined})

    # -- graded calls ------------------------------------------------------------
    while True:
        head, payload = recv()
        if head.get("kind") != "call":
            _exit(0)
        cid = head["id"]
        try:
            arrays = _unpack_arrays(payload)
            call = decode_value(head["tree"], arrays)
        except Exception as exc:  # student code has run: it may have broken numpy or irl_lab
            send({"kind": "error", "id": cid, "error": {"type": "GraderError", "message": (
                f"the sandbox could not build this hidden case's inputs ({type(exc).__name__}: {exc}); "
                "if your code modifies numpy or irl_lab, that is why, otherwise tell your instructor")[:400]}})
            continue
        fn = ns.get(head["function"])
        if not callable(fn):
            send({"kind": "error", "id": cid, "error": {
                "type": "NameError", "message": f"{head['function']} is not defined in your notebook"}})
            continue
        state["call"] = cid
        try:
            ret = fn(*call["args"], **call["kwargs"])
        except BaseException as exc:
            state["call"] = None
            if _getpid() != harness_pid:
                _exit(0)
            send({"kind": "error", "id": cid, "error": describe(exc)})
            continue
        state["call"] = None
        if _getpid() != harness_pid:
            _exit(0)
        try:
            rtype = type(ret).__name__
        except BaseException:
            rtype = "object"
        try:
            tree, out = _encode_output(ret, head.get("output", "array"), max_message)
            payload = _pack_arrays(out)
        except BaseException as exc:
            send({"kind": "bad_output", "id": cid, "returned_type": str(rtype), "message": _bad_output_message(exc)})
            continue
        send({"kind": "result", "id": cid, "returned_type": str(rtype), "value": tree}, payload)


class _BadOutput(Exception):
    pass


def _bad_output_message(exc: BaseException) -> str:
    if isinstance(exc, _BadOutput):
        return str(exc)
    try:
        return f"your return value could not be turned into a numeric array ({type(exc).__name__}: {exc})"[:400]
    except BaseException:
        return "your return value could not be turned into a numeric array"


def _encode_output(ret: Any, spec: Any, max_bytes: int) -> tuple[Any, dict]:  # pragma: no cover - child
    out: dict = {}

    def one(v: Any, what: str):
        if v is None:
            raise _BadOutput(f"{what} is None (a missing `return`?)")
        a = np.asarray(v)
        if a.dtype.kind not in _NUMERIC_KINDS:
            kind = "complex numbers" if a.dtype.kind == "c" else f"dtype {a.dtype} (not numbers)"
            raise _BadOutput(f"{what} holds {kind}; return real numbers")
        if a.nbytes > max_bytes:
            raise _BadOutput(f"{what} is an array of {a.size} elements, far too large")
        key = f"o{len(out)}"
        out[key] = np.array(a, copy=True)
        return {"$a": key}

    if spec == "array":
        return one(ret, "your return value"), out
    if isinstance(spec, dict) and "tuple" in spec:
        n = int(spec["tuple"])
        if not isinstance(ret, (tuple, list)) or len(ret) != n:
            raise _BadOutput(f"your function must return a tuple of {n} values, got {type(ret).__name__}")
        return [one(v, f"item {i} of your return value") for i, v in enumerate(ret)], out
    if isinstance(spec, dict) and "attrs" in spec:
        tree = {}
        for name in spec["attrs"]:
            if not hasattr(ret, name):
                raise _BadOutput(f"your return value has no attribute {name!r}")
            tree[name] = one(getattr(ret, name), f"attribute {name!r} of your return value")
        return {"$attrs": tree}, out
    raise _BadOutput(f"unknown output spec {spec!r}")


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
