"""The zygote: a clean, trusted process that forks the sandboxes (runs in its own process)."""
from __future__ import annotations

import json
import os
import select
import signal
import sys

from .child import sandbox_child
from .isolation import EXIT_SETUP, ANCHOR_FD_BASE, anchor_import_roots, seccomp_program


# Modules imported once by the zygote, so that a sandbox starts in ~10 ms
# instead of paying ~1.5 s of imports. Never irl_lab: each sandbox imports the
# edition made for its graded function. Anything else imports lazily, after
# the privilege drop, through the import-root anchors (isolation.anchor_import_roots).
PRELOAD = (
    "numpy", "scipy", "scipy.sparse", "scipy.sparse.linalg", "scipy.linalg",
    "scipy.optimize", "scipy.special", "scipy.stats", "scipy.integrate", "scipy.interpolate",
    "scipy.spatial", "scipy.sparse.csgraph", "cvxpy", "matplotlib", "matplotlib.pyplot",
    "abc", "base64", "bisect", "collections", "contextlib", "copy", "ctypes", "dataclasses",
    "decimal", "enum", "fractions", "functools", "glob", "hashlib", "heapq", "importlib",
    "importlib.util", "inspect", "io", "itertools", "json", "linecache", "math", "multiprocessing",
    "numbers", "operator", "pathlib", "pickle", "random", "re", "resource", "shutil", "signal",
    "statistics", "string", "struct", "subprocess", "tempfile", "textwrap", "threading", "time",
    "timeit", "traceback", "types", "typing", "warnings", "pyseccomp", "py_compile", "importlib.machinery",
)


def _zygote_main(cfg: dict) -> None:  # pragma: no cover - runs in the zygote
    """Serve spawn / kill_user requests from the grader until it goes away."""
    import importlib
    import socket

    sock = socket.socket(fileno=int(cfg["fd"]))
    if sock.fileno() >= ANCHOR_FD_BASE:  # pragma: no cover - keep the anchors' numbers free
        sock = socket.socket(fileno=os.dup(sock.detach()))
    n_anchors = anchor_import_roots(cfg.get("runtime", []))
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:
            pass
    if any(m == "irl_lab" or m.startswith("irl_lab.") for m in sys.modules):
        os._exit(EXIT_SETUP)  # the zygote must never hold the reference
    seccomp_program()  # built once here, loaded by each sandbox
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
                    sandbox_child(dict(msg["cfg"], n_anchors=n_anchors), sock, fds)
                finally:
                    os._exit(EXIT_SETUP)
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
