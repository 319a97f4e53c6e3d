"""The grader's side of the sandbox: slots, the zygote handle, one sandbox session."""
from __future__ import annotations

import functools
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

from .isolation import (EXIT_CHANNEL, EXIT_SETUP, clean_env, is_root, launch_zygote, slot_lock_dir, tree_rss, uid_pids,
                        uid_rss, user_name, confinement_roots, ensure_user, measure_layers, remove_sysv,
                        remove_tree, remove_user_sysv, scrub_user_files, session_pids, sysv_objects)
from .wire import (FRAME, MAGIC, MAX_HEADER, NUMERIC_KINDS, GiB, MiB, Cell, decode_output, encode_frame,
                   pack_arrays, unpack_arrays, encode_value)
from .upstream import Upstream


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
    # Refuse to run student code where the kernel lacks the layer (else it is reported, not required).
    # All graded functions of one submission together, top levels and calls included.
    submission_seconds: float = 300.0
    require_landlock: bool = False
    require_seccomp: bool = False
    # Landlock is what keeps the checkout, the submission file and other sandboxes' editions
    # out of reach whatever their modes: without it, grading is refused unless the instructor
    # accepts weaker isolation explicitly (``--weak-isolation``); results then say so.
    weak_isolation: bool = False
    # A grader without root (one uid for everything) relies on seccomp to keep every process
    # of a sandbox in its session, so that the sweep by session reaches all of them; without
    # seccomp too, grading is refused unless ``unsafe``.
    unsafe: bool = False


#: The marker in a sandbox's layers (and results.json's ``isolation``) of grading without Landlock.
WEAK_ISOLATION = "weak-isolation"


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

    The public protocol: :meth:`acquire` claims a free slot (its user is
    :func:`~.isolation.user_name`), :meth:`held_slots` lists the slots someone holds now and
    :meth:`idle_pids` the live processes of users whose slot nobody holds (a
    finished run's leftovers: a clean run leaves none).
    """

    def __init__(self, max_slots: int = 16):
        self.max_slots = max_slots

    @staticmethod
    def _claim(lock_dir: Path, i: int) -> Optional[int]:
        """An fd holding slot ``i``'s flock, or None when another holder has it (never blocks)."""
        import fcntl

        fd = os.open(lock_dir / f"slot{i}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        return fd

    def acquire(self, timeout: float = 600.0) -> Slot:
        root = is_root()
        lock_dir = slot_lock_dir()
        deadline = time.monotonic() + timeout
        while True:
            for i in range(self.max_slots):
                fd = self._claim(lock_dir, i)
                if fd is None:
                    continue
                try:
                    if root:
                        uid, gid = ensure_user(user_name(i))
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

    def held_slots(self) -> list[int]:
        """Indices of the slots held right now, by any grader (this process's sessions included)."""
        lock_dir = slot_lock_dir()
        held = []
        for i in range(self.max_slots):
            fd = self._claim(lock_dir, i)
            if fd is None:
                held.append(i)
            else:
                os.close(fd)
        return held

    def idle_pids(self) -> list[int]:
        """Live processes of slot users whose slot nobody holds (each slot held while it is looked at).

        A slot another grader is using (another pytest-xdist worker) is skipped, not blamed;
        a slot whose user was never created has no processes.
        """
        import pwd

        lock_dir = slot_lock_dir()
        out: list[int] = []
        for i in range(self.max_slots):
            fd = self._claim(lock_dir, i)
            if fd is None:
                continue
            try:
                try:
                    uid = pwd.getpwnam(user_name(i)).pw_uid
                except KeyError:
                    continue
                out += uid_pids(uid)
            finally:
                os.close(fd)
        return out




_ROOTS: dict = {}


def _roots(edition: str) -> dict:
    r = _ROOTS.get(edition)
    if r is None:
        r = _ROOTS[edition] = confinement_roots(edition)
    return r


class Zygote:
    """Parent-side handle on the zygote process.

    The zygote is started with a clean environment (no secret), imports
    :data:`.zygote.BASE` (and, when a sandbox is about to need them, the modules of
    :data:`.zygote.ON_DEMAND` it names), and never runs student code nor sees a hidden case: on
    request it forks a child that sets its limits, drops privileges and only
    then reads the submission. It is a child subreaper, so everything a
    sandbox leaves behind is reaped and no zombie counts against a user's
    process limit. One zygote serves every sandbox of a grading run.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict = {}
        self._exits: dict = {}
        self._next = 0
        self._importing = 0  # requests in flight during which the zygote imports (see exit_status)
        # Started before irl_lab's imports by the command line (irl_lab/_early.py), else now.
        from ..._early import take_zygote

        self.proc, self.sock = take_zygote() or launch_zygote()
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
        cap = deadline + 120.0  # the zygote answers in order: behind an import, allow for it
        with self._cond:
            while rid not in self._replies:
                if self._replies.get("dead"):
                    raise RuntimeError("the sandbox zygote died")
                left = (cap if self._importing else deadline) - time.monotonic()
                if left <= 0:
                    raise RuntimeError("the sandbox zygote did not answer")
                self._cond.wait(min(left, 0.25) if self._importing else left)
            return self._replies.pop(rid)

    def _importing_request(self, msg: dict, fds: Sequence[int] = (), timeout: float = 120.0) -> dict:
        """A request during which the zygote may import modules (seconds, answering nothing):
        :meth:`exit_status` keeps waiting for the sandboxes' exits meanwhile."""
        with self._cond:
            self._importing += 1
        try:
            return self.request(msg, fds=fds, timeout=timeout)
        finally:
            with self._cond:
                self._importing -= 1
                self._cond.notify_all()

    def spawn(self, cfg: dict, cmd_r: int, out_w: int, res_w: int, preload: Sequence[str] = ()) -> int:
        """Fork a sandbox; the zygote first imports what of ``preload`` it lacks (see :func:`modules_needed`)."""
        msg = {"op": "spawn", "cfg": cfg, "preload": list(preload)}
        fds = (cmd_r, out_w, res_w)
        reply = self._importing_request(msg, fds) if preload else self.request(msg, fds=fds)
        if "error" in reply:
            raise RuntimeError(f"could not start a sandbox: {reply['error']}")
        return int(reply["pid"])

    def preload(self, modules: Sequence[str], timeout: float = 300.0) -> list:
        """Have the zygote import ``modules`` now (those of :data:`.zygote.ON_DEMAND` it lacks),
        so that the sandboxes forked after it share them; the names it imported."""
        return list(self._importing_request({"op": "preload", "modules": list(modules)},
                                            timeout=timeout).get("imported", []))

    def exit_status(self, pid: int, timeout: float) -> Optional[int]:
        """The raw wait status of sandbox ``pid``, waiting up to ``timeout`` s for it to end
        (and as long as the zygote is busy importing, when it reports no exit: then up to 120 s)."""
        deadline = time.monotonic() + timeout
        cap = deadline + 120.0
        with self._cond:
            while pid not in self._exits:
                now = time.monotonic()
                left = (cap if self._importing else deadline) - now
                if left <= 0 or self._replies.get("dead"):
                    return None
                self._cond.wait(min(left, 0.25) if self._importing else left)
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
            if not uid_pids(uid):
                return
            self.request({"op": "kill_user", "uid": uid, "gid": gid})
            time.sleep(0.01)
        if uid_pids(uid):
            raise RuntimeError(f"could not stop the processes of sandbox uid {uid}")

    def close(self) -> None:
        """End the zygote (it kills its sandboxes when its socket closes) and reap it."""
        import socket

        try:
            try:  # wakes the reader thread, and the zygote sees the end at once
                self.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self.sock.close()
        finally:
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


_ZYGOTE: Optional[Zygote] = None


@functools.lru_cache(maxsize=4096)
def imported_modules(source: str) -> frozenset:
    """Every module ``source`` (Python code) imports, anywhere in it (a function body too):
    ``{"numpy", "scipy.optimize", "scipy.optimize.linprog", ...}`` (a ``from m import x`` gives
    ``m`` and ``m.x``, since ``x`` may be a submodule). Code that does not parse gives nothing."""
    import ast

    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return frozenset()
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names if a.name != "*")
    return frozenset(out)


def modules_needed(sources: Sequence[str] = (), edition: Optional[str] = None) -> tuple:
    """The heavy modules (:data:`.zygote.ON_DEMAND`, in its order) that code importing what
    ``sources`` import, with the edition at path ``edition``, will load: what the zygote should
    hold before it forks such a sandbox, so that the sandbox (or a graded call) never pays the import.

    ``import scipy.optimize._linprog`` needs ``scipy.optimize``: each name counts by its longest
    prefix in the list, and ``matplotlib.pyplot`` brings ``matplotlib``.
    """
    from .zygote import ON_DEMAND

    names: set = set()
    for src in sources:
        names |= imported_modules(src)
    if edition:
        names |= _edition_imports(str(edition))
    want = set()
    for n in names:
        parts = n.split(".")
        for i in range(len(parts), 0, -1):
            p = ".".join(parts[:i])
            if p in ON_DEMAND:
                want.add(p)
                break
    want |= {".".join(w.split(".")[:i]) for w in want for i in range(1, w.count(".") + 1)} & set(ON_DEMAND)
    return tuple(m for m in ON_DEMAND if m in want)


_EDITION_IMPORTS: dict = {}


def _edition_imports(path: str) -> frozenset:
    """What the edition at ``path`` imports: the list written with it (``edition.IMPORTS_FILE``),
    else its modules' sources parsed; once per path."""
    from ..edition import IMPORTS_FILE

    got = _EDITION_IMPORTS.get(path)
    if got is None:
        names: set = set()
        try:
            names = set(json.loads((Path(path) / IMPORTS_FILE).read_text(encoding="utf-8")))
        except (OSError, ValueError, TypeError):
            for f in sorted(Path(path).rglob("*.py")):
                try:
                    names |= imported_modules(f.read_text(encoding="utf-8"))
                except OSError:
                    continue
        got = _EDITION_IMPORTS[path] = frozenset(names)
    return got


_ZYGOTE_LOCK = threading.Lock()


def zygote() -> Zygote:
    """The process-wide zygote, (re)started on first use or if it died."""
    global _ZYGOTE
    with _ZYGOTE_LOCK:
        if _ZYGOTE is None or not _ZYGOTE.alive():
            if _ZYGOTE is None:
                import atexit

                atexit.register(_close_zygote)
            _ZYGOTE = Zygote()
        return _ZYGOTE


def _close_zygote() -> None:
    """At exit: end the zygote and reap it, so that its time and its sandboxes' count in this
    process's children (what ``time`` reports) and nothing outlives the grader."""
    z = _ZYGOTE
    if z is not None:
        try:
            z.close()
        except Exception:  # pragma: no cover - exiting anyway
            pass


@dataclass
class StartReport:
    """What the child reports once the notebook's top-level code has run."""

    ok: bool
    notes: list = field(default_factory=list)  # top-level errors: {"cell": n, "error": {...}}
    defined: dict = field(default_factory=dict)  # name -> "function" | "missing" | type name
    failure: Optional[str] = None  # why the process died before it was ready
    replaced: list = field(default_factory=list)  # upstream functions the reference stood in for
    layers: list = field(default_factory=list)  # isolation layers in force ("uid", "netns", "landlock6", ...)
    timed_out: bool = False  # the top level did not finish in time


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
    """One sandbox process running one submission.

    Use as a context manager::

        with Session(cells, edition=edition, functions=["f"], pool=pool) as s:
            report = s.start()
            result = s.call("f", (mdp, policy), {})

    ``upstream`` lists the graded functions the ``functions`` build on: a mapping of name to
    irl_lab's function (or just names, looked up in irl_lab). The sandbox calls them through
    stubs and this process computes them (:class:`~.upstream.Upstream`); what it answered and
    refused is in :attr:`upstream_log`.
    """

    def __init__(
        self,
        cells: Sequence[Cell],
        *,
        edition=None,
        upstream: Sequence[str] = (),
        functions: Sequence[str] = (),
        limits: Limits = Limits(),
        pool: Optional[SlotPool] = None,
        grading_for: str = "",
    ):
        self.cells = list(cells)
        self.edition = edition
        if not isinstance(upstream, Mapping):
            if upstream:
                import irl_lab

                upstream = {str(n): getattr(irl_lab, str(n)) for n in upstream}
            else:
                upstream = {}
        self.upstream = list(upstream)
        self._upstream = Upstream(upstream, functions)
        self.layers: list = []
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
        self._startup_timed_out = False
        self.running_cell: Optional[int] = None  # the top-level cell the child last said it started
        self._sysv_before: Optional[set] = None

    #: (cell index, seconds): cells after that index get this shorter limit instead of
    #: ``startup_timeout``. The runner sets it once a cell of the submission has hung, since
    #: the later example cells that call the same function hang too: each then costs seconds,
    #: not the full limit again (cells before it keep theirs, so their reruns cannot time out).
    after_hang: Optional[tuple] = None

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
            nproc += len(uid_pids(os.geteuid())) + 64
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
        if self.edition is None:
            from ..edition import default_edition

            self.edition = default_edition()
        roots = _roots(self.edition.path)
        cfg = {
            "uid": uid,
            "gid": gid,
            "workdir": self.workdir,
            "env": clean_env(self.workdir),
            "edition": self.edition.path,
            "runtime": roots["runtime"],
            "read": roots["read"],
            "execute": roots["execute"],
            "write": roots["write"],
            "hide": roots.get("hide", []),
            "require_landlock": self.limits.require_landlock,
            "require_seccomp": self.limits.require_seccomp,
            "rlimits": self._rlimits(),
            "max_message": self.limits.message_bytes,
            "grading_for": self.grading_for,
        }
        self._res_r, self._out_r, self._cmd_w = res_r, out_r, cmd_w
        if uid is None:  # one uid for grader and sandboxes: what is new after this one is its own
            self._sysv_before = {(o["kind"], o["id"]) for o in sysv_objects()}
        preload = modules_needed([c.source for c in self.cells], self.edition.path)
        try:
            self.pid = zygote().spawn(cfg, cmd_r, out_w, res_w, preload)
        finally:
            for fd in (res_w, out_w, cmd_r):
                os.close(fd)
        os.set_blocking(res_r, False)
        os.set_blocking(out_r, False)
        # Each top-level cell gets its own startup_timeout (a cell that hangs is named, and the
        # runner can skip it); the whole top level stays within submission_seconds.
        now = time.monotonic()
        overall = self._overall_deadline = now + max(self.limits.submission_seconds, 0.5)
        deadline = min(overall, now + self.limits.startup_timeout)
        try:
            # The child says "confined" before it reads the program, so before any student code:
            # the layers are measured now, from outside, and never taken from a later frame.
            header, _ = self._recv(deadline, phase="startup")
            if header.get("kind") != "confined":
                raise _Dead("the sandbox could not be set up (a grader problem, not yours)")
            self.layers = measure_layers(self.pid, uid, self.workdir, header)
            refusal = self._refusal()
            if refusal:
                raise _Dead(refusal)
            if not any(x.startswith("landlock") for x in self.layers):
                self.layers.append(WEAK_ISOLATION)  # accepted by the instructor; results say so
            self._send({"kind": "program", "cells": [[c.index, c.source] for c in self.cells],
                        "upstream": self.upstream, "functions": self.functions})
            header, payload = self._recv(deadline, phase="startup")
            while header.get("kind") in ("cell", "upstream"):
                if header["kind"] == "cell":
                    self._note_cell(header.get("index"))
                    if self.running_cell is not None:
                        deadline = min(overall, time.monotonic() + self._cell_limit(self.running_cell))
                else:  # only a forged frame gets here (the stub refuses by itself): refused
                    self._send(*self._upstream.answer(header, payload))
                header, payload = self._recv(deadline, phase="startup")
            if header.get("kind") != "ready":
                raise _Dead("the sandbox broke the grading protocol during start-up "
                            "(did your code write to the grader's file descriptors?)")
        except _Dead as exc:
            self._die(str(exc))
            return StartReport(ok=False, failure=self.dead, timed_out=self._startup_timed_out,
                               layers=list(self.layers))
        notes = [_clean_note(n) for n in header.get("notes", [])][:50]
        defined = {str(k)[:100]: str(v)[:100] for k, v in dict(header.get("defined", {})).items()}
        replaced = [str(n)[:100] for n in list(header.get("replaced", []))[:20] if str(n) in self.upstream]
        return StartReport(ok=True, notes=notes, defined=defined, replaced=replaced, layers=list(self.layers))

    def _refusal(self) -> Optional[str]:
        """Why this sandbox must not run student code, given the layers measured (None: it may)."""
        L = self.limits
        if not any(x.startswith("landlock") for x in self.layers) and not L.weak_isolation:
            return ("grading refused: this kernel or container does not provide Landlock, so the checkout, "
                    "the submission file and other sandboxes' files are kept out only by file modes; the "
                    "instructor may accept that with --weak-isolation (a grader problem, not yours)")
        if "seccomp" not in self.layers and (L.require_seccomp or (self.slot.uid is None and not L.unsafe)):
            return ("grading refused: seccomp is unavailable and the grader has no root, so nothing keeps a "
                    "sandbox's processes in its session for the sweep that ends them; --unsafe accepts that "
                    "(a grader problem, not yours)")
        return None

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
        self._upstream.begin(function, self._call_id, tuple(args), dict(kwargs))
        try:
            self._send({"kind": "call", "id": self._call_id, "function": function,
                        "tree": tree, "output": output}, pack_arrays(arrays))
            while True:
                header, payload = self._recv(deadline, phase="call")
                if header.get("kind") != "upstream":
                    break
                self._send(*self._upstream.answer(header, payload))
            if header.get("id") != self._call_id or header.get("kind") not in ("result", "error", "bad_output"):
                raise _Dead("the sandbox broke the grading protocol "
                            "(did your code write to the grader's file descriptors or fork?)")
        except _Dead as exc:
            self._die(str(exc))
            return CallResult("crash", failure=self.dead)
        finally:
            self._upstream.end()
        kind = header["kind"]
        rtype = _clean_text(header.get("returned_type", ""), 80) or None
        if kind == "error":
            return CallResult("error", error=_clean_error(header.get("error", {})))
        if kind == "bad_output":
            return CallResult("bad_output", returned_type=rtype,
                              error={"message": _clean_text(header.get("message", ""), 400)})
        try:
            arrays_in = unpack_arrays(payload)
            for a in arrays_in.values():
                if a.dtype.kind not in NUMERIC_KINDS:
                    raise ValueError(f"non-numeric dtype {a.dtype}")
            value = decode_output(header.get("value"), arrays_in)
        except Exception as exc:  # malformed data from the child: refuse it
            return CallResult("bad_output", returned_type=rtype,
                              error={"message": f"the returned data could not be read ({type(exc).__name__})"})
        return CallResult("ok", value=value, returned_type=rtype)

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
            try:
                remove_tree(self.workdir)  # however deep (the tmpfs is gone with the namespace; this is not)
            except OSError:
                shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None
        if self.slot is not None and self.slot.uid is not None:
            # Only reachable without the private namespaces, Landlock or seccomp; cheap either way.
            scrub_user_files(self.slot.uid)
            remove_user_sysv(self.slot.uid)
        elif self._sysv_before is not None:
            remove_sysv([o for o in sysv_objects() if (o["kind"], o["id"]) not in self._sysv_before
                         and o["cuid"] == os.geteuid() and not _alive_pid(o["cpid"])])
        if self.slot is not None:
            self.slot.release()
            self.slot = None

    @property
    def upstream_log(self) -> dict:
        """``{"occupancy_measure": {"answered": n, "refused": m}}``: the upstream call-backs so far."""
        return {k: dict(v) for k, v in self._upstream.log.items()}

    # -- internals ---------------------------------------------------------
    def _note_cell(self, index: Any) -> None:
        if isinstance(index, int) and any(c.index == index for c in self.cells):
            self.running_cell = index

    def _cell_limit(self, index: int) -> float:
        """Seconds top-level cell ``index`` may run (see :attr:`after_hang`)."""
        if self.after_hang is not None and index > self.after_hang[0]:
            return min(self.limits.startup_timeout, float(self.after_hang[1]))
        return self.limits.startup_timeout

    def _running_cell_text(self, named: bool = True) -> str:
        """' while running code cell 7 (which begins `...`)' (without ``named``: ' (which begins
        `...`)'), or '' if no cell was announced."""
        if self.running_cell is None:
            return ""
        src = next((c.source for c in self.cells if c.index == self.running_cell), "")
        first = next((ln.strip() for ln in src.split("\n") if ln.strip() and not ln.strip().startswith("#")), "")
        first = first if len(first) <= 60 else first[:57] + "..."
        head = f" while running code cell {self.running_cell}" if named else ""
        return head + (f" (which begins `{first}`)" if first else "")

    def _kill(self) -> None:
        if self.pid is None:
            return
        # The sandbox leads its own session, and seccomp refuses setsid/setpgid: every process it
        # started is in that session, so the sweep reaches all of them, with or without root
        # (as root, the sweep of the slot user below reaches them whatever their session).
        root = self.slot is not None and self.slot.uid is not None
        for _ in range(1 if root else 100):
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            left = [] if root else [p for p in session_pids(self.pid) if p != os.getpid()]
            if not left:
                break
            for p in left:
                try:
                    os.kill(p, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            time.sleep(0.005)
        if self.slot is not None and self.slot.uid is not None:
            zygote().kill_user(self.slot.uid, self.slot.gid)

    def _die(self, reason: str) -> None:
        if self.dead is None:
            self.dead = reason
        self._kill()

    def _send(self, header: dict, payload: bytes = b"") -> None:
        data = memoryview(encode_frame(header, payload))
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
        if code == EXIT_SETUP:
            return "the sandbox could not be set up (a grader problem, not yours)"
        if code == EXIT_CHANNEL:
            return ("the grader's channel to the sandbox was closed or corrupted "
                    "(did your code close or write to file descriptors it did not open?)")
        return (f"the process exited with status {code} (did your code call sys.exit/os._exit, "
                "or close the grader's file descriptors?)")

    def _watch_memory(self) -> None:
        if self.pid is None:
            return
        if self.slot is not None and self.slot.uid is not None:
            rss = uid_rss(self.slot.uid)
        else:
            rss = tree_rss(self.pid)
        if rss > self.limits.memory_watch_bytes:
            raise _Dead(f"your code used more than {_bytes(self.limits.memory_watch_bytes)} of memory "
                        "across its processes and was stopped")

    def _recv(self, deadline: float, phase: str) -> tuple[dict, bytes]:
        need = FRAME.size
        have_prefix = False
        payload_len = head_len = 0
        # Memory is only worth watching (~10 ms per look) once a call has run a while.
        last_watch = time.monotonic()
        while True:
            if not have_prefix and len(self._buf) >= need:
                magic, head_len, payload_len = FRAME.unpack_from(self._buf)
                if magic != MAGIC or head_len > MAX_HEADER:
                    raise _Dead("the sandbox broke the grading protocol "
                                "(did your code write to the grader's file descriptors?)")
                if payload_len > self.limits.message_bytes:
                    raise _Dead(f"your function's output is larger than "
                                f"{self.limits.message_bytes // MiB} MiB")
                have_prefix = True
                need = FRAME.size + head_len + payload_len
            if have_prefix and len(self._buf) >= need:
                raw = bytes(self._buf[:need])
                del self._buf[:need]
                try:
                    head = json.loads(raw[FRAME.size:FRAME.size + head_len].decode("utf-8"))
                    if not isinstance(head, dict):
                        raise ValueError
                except ValueError:
                    raise _Dead("the sandbox broke the grading protocol (unreadable message)")
                return head, raw[FRAME.size + head_len:]
            now = time.monotonic()
            if now >= deadline:
                self._drain_output()
                if phase == "startup":
                    self._startup_timed_out = True
                    if now >= getattr(self, "_overall_deadline", float("inf")):
                        raise _Dead(f"your notebook's top-level code used up the time left of this submission's "
                                    f"budget ({self.limits.submission_seconds:g} s){self._running_cell_text()}")
                    if self.running_cell is not None:
                        raise _Dead(f"code cell {self.running_cell}{self._running_cell_text(named=False)} did not "
                                    f"finish within {self._cell_limit(self.running_cell):g} s (an infinite loop, or "
                                    "waiting for input?)")
                    raise _Dead(f"your notebook's top-level code did not finish within "
                                f"{self.limits.startup_timeout:g} s (an infinite loop, or waiting for input?)")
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
                    if len(self._buf) > self.limits.message_bytes + MAX_HEADER + FRAME.size:
                        raise _Dead("your function's output is too large")


def _alive_pid(pid: int) -> bool:
    from .isolation import pid_alive

    return pid > 0 and pid_alive(pid)


def _bytes(n: int) -> str:
    return f"{n / GiB:g} GiB" if n >= GiB else f"{n / MiB:g} MiB"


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
    }


def _clean_note(n: Any) -> dict:
    n = n if isinstance(n, dict) else {}
    try:
        cell = int(n.get("cell", 0))
    except (TypeError, ValueError):
        cell = 0
    return {"cell": cell, "error": _clean_error(n.get("error", {}))}
