"""The zygote: a clean, trusted process that forks the sandboxes (runs in its own process)."""
from __future__ import annotations

import json
import os
import select
import signal
import sys

from .child import sandbox_child
from .isolation import EXIT_SETUP, ANCHOR_FD_BASE, anchor_import_roots, seccomp_program


# Modules imported once by the zygote at its start, so that a sandbox starts in ~10 ms
# instead of paying their imports: what every sandbox needs (numpy for the wire format,
# scipy.sparse for every edition's MDP) and the small standard-library modules students
# use. Never irl_lab: each sandbox imports the edition made for its graded function.
BASE = (
    "numpy", "scipy", "scipy.sparse",
    "abc", "base64", "bisect", "collections", "contextlib", "copy", "ctypes", "dataclasses",
    "decimal", "enum", "fractions", "functools", "glob", "hashlib", "heapq", "importlib",
    "importlib.util", "inspect", "io", "itertools", "json", "linecache", "math", "multiprocessing",
    "numbers", "operator", "pathlib", "pickle", "random", "re", "resource", "shutil", "signal",
    "statistics", "string", "struct", "subprocess", "tempfile", "textwrap", "threading", "time",
    "timeit", "traceback", "types", "typing", "warnings", "pyseccomp", "py_compile", "importlib.machinery",
)

# The heavy rest of the scientific stack (cvxpy alone costs more than all of BASE): imported
# by the zygote only when a sandbox is about to need it, named in its spawn request (or in a
# "preload" request for a whole batch) from the imports of the submission and of its
# edition; a later fork inherits it. Only names of this list are ever imported that way, so
# a submission chooses at most *when* the zygote imports one of them, never *what*. Anything
# else a sandbox imports lazily, after the privilege drop, through the import-root anchors
# (isolation.anchor_import_roots).
ON_DEMAND = (
    "scipy.sparse.linalg", "scipy.linalg", "scipy.optimize", "scipy.special", "scipy.stats",
    "scipy.integrate", "scipy.interpolate", "scipy.spatial", "scipy.sparse.csgraph", "scipy.ndimage",
    "cvxpy", "matplotlib", "matplotlib.pyplot",
)

#: Everything the zygote may hold.
PRELOAD = BASE + ON_DEMAND


def preload(names, allowed=ON_DEMAND) -> list:
    """Import each of ``names`` that is in ``allowed`` (others are ignored); the names imported now.

    Ends the zygote (status EXIT_SETUP) if irl_lab got in: the zygote must never hold the reference.
    """
    import importlib

    done = []
    for name in names:  # the caller's requests wait meanwhile; the grader knows (Zygote.exit_status)
        if name not in allowed or name in sys.modules:
            continue
        try:
            importlib.import_module(name)
            done.append(name)
        except Exception:
            pass
    if any(m == "irl_lab" or m.startswith("irl_lab.") for m in sys.modules):
        os._exit(EXIT_SETUP)
    return done


def _zygote_main(cfg: dict) -> None:  # pragma: no cover - runs in the zygote
    """Serve spawn / kill_user requests from the grader until it goes away."""
    import socket

    sock = socket.socket(fileno=int(cfg["fd"]))
    if sock.fileno() >= ANCHOR_FD_BASE:  # pragma: no cover - keep the anchors' numbers free
        sock = socket.socket(fileno=os.dup(sock.detach()))
    n_anchors = anchor_import_roots(cfg.get("runtime", []))
    preload(BASE, allowed=BASE)
    seccomp_program()  # built once here, loaded by each sandbox
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except Exception:
        pass
    children: set = set()
    # A pidfd per sandbox becomes readable when it exits: its exit is reported at once, not at
    # the next tick of the loop (a grader closing a sandbox waits for that report).
    pidfds: dict = {}  # pid -> pidfd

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
            fd = pidfds.pop(pid, None)
            if fd is not None:
                os.close(fd)
            if pid in children:
                children.discard(pid)
                reply({"exited": pid, "status": status})

    while True:
        reap()
        ready, _, _ = select.select([sock, *pidfds.values()], [], [], 0.05)
        if sock not in ready:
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
        elif op == "preload":
            reply({"reply": rid, "imported": preload(msg.get("modules", ()))})
        elif op == "spawn":
            preload(msg.get("preload", ()))  # before the fork: every later sandbox shares it
            try:
                pid = os.fork()
            except OSError as exc:
                reply({"reply": rid, "error": repr(exc)})
                for fd in fds:
                    os.close(fd)
                continue
            if pid == 0:
                try:
                    sandbox_child(dict(msg["cfg"], n_anchors=n_anchors), sock, fds)
                finally:
                    os._exit(EXIT_SETUP)
            for fd in fds:
                os.close(fd)
            children.add(pid)
            try:
                pidfds[pid] = os.pidfd_open(pid)
            except (AttributeError, OSError):  # an old kernel: the loop's tick reports it
                pass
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
