"""What runs inside a sandbox process: confinement, then the harness around student code."""
from __future__ import annotations

import builtins
import json
import os
import sys
import tempfile
import threading
import types
from typing import Optional

from .isolation import (EXIT_CHANNEL, EXIT_SETUP, RESULT_FD, ANCHOR_FD_BASE, EDITION_FD, apply_seccomp,
                        enter_namespaces, prepare_landlock, restrict_landlock)
from .traps import short_module
from .wire import (FRAME, MAGIC, bad_output_message, encode_output, encode_frame, pack_arrays, unpack_arrays,
                   bind_classes, decode_value, encode_value)


def sandbox_child(cfg: dict, sock, fds: list) -> None:  # pragma: no cover - runs in the sandbox
    """In a fresh fork of the zygote: isolate, limit, drop privileges, confine, then run the harness.

    Order matters: namespaces and the import-root anchors need root; Landlock and
    seccomp come after the drop (they need no privilege and bind everything after);
    the edition of irl_lab is imported last, before any student code.
    """
    import fcntl
    import resource


    os.setsid()  # own session and process group: killpg() reaches all of it
    high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in fds]  # out of the way of 0..3
    sock.close()
    cmd_r, out_w, res_w = high
    os.dup2(cmd_r, 0)
    os.dup2(out_w, 1)
    os.dup2(out_w, 2)
    os.dup2(res_w, RESULT_FD)
    # Nothing of the zygote's stays open but its O_PATH anchors on the runtime's import roots.
    n_anchors = int(cfg.get("n_anchors", 0))
    os.closerange(RESULT_FD + 1, ANCHOR_FD_BASE)
    os.closerange(ANCHOR_FD_BASE + n_anchors, 1 << 16)
    for fd in range(ANCHOR_FD_BASE, ANCHOR_FD_BASE + n_anchors):
        os.set_inheritable(fd, True)  # a student's exec keeps its imports working too
    workdir = cfg["workdir"]
    uid, gid = cfg["uid"], cfg["gid"]
    layers = []
    if uid is not None:
        layers += enter_namespaces(workdir, uid, gid, edition=cfg["edition"], hide=cfg.get("hide", ()),
                                   runtime=cfg.get("runtime", ()))
    os.environ.clear()
    os.environ.update(cfg["env"])
    os.environ.update({"HOME": workdir, "TMPDIR": workdir, "MPLCONFIGDIR": workdir})
    tempfile.tempdir = None
    # The edition through a descriptor opened as root: the directory of editions need not be
    # searchable by sandbox users, so no other edition is reachable by path (also without
    # namespaces or Landlock), and ``..`` from this anchor leads nowhere.
    try:
        efd = os.open(cfg["edition"], os.O_PATH | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError:
        os._exit(EXIT_SETUP)
    os.dup2(efd, EDITION_FD, inheritable=True)
    os.close(efd)
    edition_path = f"/proc/self/fd/{EDITION_FD}"
    sys.path.insert(0, edition_path)
    ruleset = prepare_landlock(cfg["read"], cfg["execute"], [workdir] + list(cfg.get("write", [])))
    for name, soft, hard in cfg["rlimits"]:
        resource.setrlimit(getattr(resource, name), (soft, hard))
    os.chdir(workdir)
    if uid is not None:
        os.setgroups([])
        os.setgid(gid)
        os.setuid(uid)
        if os.getuid() != uid or os.geteuid() != uid or os.getegid() != gid or os.getgroups():
            os._exit(EXIT_SETUP)
        try:
            os.setuid(0)
        except PermissionError:
            pass
        else:
            os._exit(EXIT_SETUP)  # privileges were not dropped for good
        layers.append("uid")
        try:  # setuid() made us non-dumpable: /proc/self/fd (the import roots) would be root's
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(4, 1, 0, 0, 0)  # PR_SET_DUMPABLE
        except Exception:
            pass
    os.umask(0o077)
    abi = restrict_landlock(ruleset)
    if abi:
        layers.append(f"landlock{abi}")
    elif cfg.get("require_landlock"):
        os._exit(EXIT_SETUP)
    try:
        import irl_lab  # the edition: first on sys.path, nothing of the reference in memory
    except BaseException:
        os._exit(EXIT_SETUP)
    if not str(getattr(irl_lab, "__file__", "")).startswith(edition_path + "/"):
        os._exit(EXIT_SETUP)
    bind_classes(**{c: getattr(irl_lab, c) for c in ("MDP", "Trajectories", "Demonstration") if hasattr(irl_lab, c)})
    if apply_seccomp():
        layers.append("seccomp")
    elif cfg.get("require_seccomp"):
        os._exit(EXIT_SETUP)
    # Before the program is read, so before any student code: what the grader cannot see in
    # /proc (Landlock, which mounts held). Everything else it measures itself, from outside.
    try:
        data = memoryview(encode_frame({"kind": "confined", "landlock": abi,
                                  "mounts": [x for x in layers if x in ("scratch", "edition", "nocheckout")]}))
        while data:
            data = data[os.write(RESULT_FD, data):]
    except OSError:
        os._exit(EXIT_SETUP)
    try:
        _child_main(dict(cfg, result_fd=RESULT_FD), irl_lab, layers)
    except BaseException:
        # Student code has run by now: a harness failure means it broke the channel.
        os._exit(EXIT_CHANNEL)
    os._exit(0)


def student_location(tb_or_frame) -> Optional[dict]:  # pragma: no cover - runs in the sandbox
    """Where in the student's cells ``tb_or_frame`` (a traceback, or a frame) is: cell, line, function."""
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

def describe(exc: BaseException) -> dict:  # pragma: no cover - runs in the sandbox
    """An exception as data for the grader: type, message, where in the student's cells, where raised."""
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
            raised_in = short_module(fn)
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
    }


def run_top_level(cells: list, ns: dict, send, harness_pid: int, getpid,
                  exit_) -> list:  # pragma: no cover - runs in the sandbox
    """Run the notebook's cells in ``ns``, each after a "cell" frame (so a timeout names it);
    a cell that fails to compile or raises is a note, and the next one runs."""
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
            if getpid() != harness_pid:
                exit_(0)
            notes.append({"cell": index, "error": describe(exc)})
        if getpid() != harness_pid:
            exit_(0)
    return notes


def serve_calls(ns: dict, recv, send, state: dict, max_message: int, harness_pid: int, getpid,
                exit_) -> None:  # pragma: no cover - runs in the sandbox
    """Serve the grader's graded calls on the notebook's namespace ``ns`` until told to stop.

    ``recv``/``send`` speak the frame protocol; ``getpid``/``exit_`` are the harness's own
    copies (captured before student code ran); ``state["call"]`` names the call in progress.
    """
    while True:
        head, payload = recv()
        if head.get("kind") != "call":
            exit_(0)
        cid = head["id"]
        try:
            arrays = unpack_arrays(payload)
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
            if getpid() != harness_pid:
                exit_(0)
            send({"kind": "error", "id": cid, "error": describe(exc)})
            continue
        state["call"] = None
        if getpid() != harness_pid:
            exit_(0)
        try:
            rtype = type(ret).__name__
        except BaseException:
            rtype = "object"
        try:
            tree, out = encode_output(ret, head.get("output", "array"), max_message)
            payload = pack_arrays(out)
        except BaseException as exc:
            send({"kind": "bad_output", "id": cid, "returned_type": str(rtype), "message": bad_output_message(exc)})
            continue
        send({"kind": "result", "id": cid, "returned_type": str(rtype), "value": tree}, payload)


def _child_main(cfg: dict, edition, layers: list) -> None:  # pragma: no cover - runs in the sandbox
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
        data = memoryview(encode_frame(header, payload))
        with lock:
            while data:
                n = _write(res_fd, data)
                data = data[n:]

    buf = bytearray()

    def recv() -> tuple[dict, bytes]:
        while True:
            if len(buf) >= FRAME.size:
                magic, hl, pl = FRAME.unpack_from(buf)
                if magic != MAGIC:
                    _exit(EXIT_CHANNEL)
                total = FRAME.size + hl + pl
                if len(buf) >= total:
                    head = json.loads(bytes(buf[FRAME.size:FRAME.size + hl]))
                    payload = bytes(buf[FRAME.size + hl:total])
                    del buf[:total]
                    return head, payload
            chunk = _read(0, 1 << 20)
            if not chunk:
                _exit(0)
            buf.extend(chunk)

    program, _ = recv()
    cells = [(int(i), str(src)) for i, src in program["cells"]]
    upstream = [str(n) for n in program.get("upstream", [])]
    upstream_lock = threading.Lock()

    def upstream_call(name: str, args: tuple, kwargs: dict):
        """The edition's stub for an upstream graded function: the grader computes irl_lab's
        version in its own process, for the hidden case being graded, and replies with data.
        The grader enforces every rule; the checks here only give a clear message early."""
        if _getpid() != harness_pid:
            raise RuntimeError(f"irl_lab.{name} cannot be called from a forked process while grading")
        if state["call"] is None:
            raise RuntimeError(f"irl_lab.{name} is computed by the grader, and only while "
                               f"{', '.join(program.get('functions', [])) or 'a graded function'} runs on a "
                               "hidden case, not at the top level of the notebook")
        try:
            tree, arrays = encode_value({"args": tuple(args), "kwargs": dict(kwargs)})
        except TypeError as exc:
            raise TypeError(f"irl_lab.{name} is computed by the grader here, so its arguments must be "
                            f"data (numbers, arrays, MDPs, Trajectories): {exc}") from None
        with upstream_lock:
            cid = state["call"]
            send({"kind": "upstream", "id": cid, "function": name, "tree": tree}, pack_arrays(arrays))
            head, payload = recv()
        if head.get("kind") != "upstream_result" or head.get("id") != cid:
            _exit(EXIT_CHANNEL)
        err = head.get("error")
        if err is not None:
            exc_type = ValueError if err.get("type") == "ValueError" else RuntimeError
            raise exc_type(str(err.get("message", "")))
        return decode_value(head.get("value"), unpack_arrays(payload))

    if upstream:
        edition._upstream_call = upstream_call  # the stubs in the edition look it up at call time

    # -- the notebook's top level ----------------------------------------------
    main = types.ModuleType("__main__")
    main.__dict__["__builtins__"] = builtins
    main.__dict__["display"] = lambda *a, **k: None
    sys.modules["__main__"] = main
    ns = main.__dict__
    notes = run_top_level(cells, ns, send, harness_pid, _getpid, _exit)
    defined = {}
    for name in program.get("functions", []):
        obj = ns.get(name, None)
        defined[name] = "missing" if name not in ns else ("function" if callable(obj) else type(obj).__name__)
    # Upstream graded functions are graded elsewhere: here the grader's reference stands in for
    # them (through the edition's stubs), so one mistake costs once. Bound after the top level.
    replaced = []
    for name in upstream:
        ref = getattr(edition, name, None)
        if callable(ref):
            if name in ns:
                replaced.append(name)
            ns[name] = ref
    send({"kind": "ready", "notes": notes, "defined": defined, "replaced": replaced, "layers": layers})

    serve_calls(ns, recv, send, state, max_message, harness_pid, _getpid, _exit)
