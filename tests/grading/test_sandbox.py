"""The sandbox on its own: who the student code runs as, what it can reach, what stops it."""
from __future__ import annotations

import io
import os
import pwd
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import irl_lab
from irl_lab.grading import sandbox as sb
from irl_lab.grading.sandbox import Cell, Limits, RngSeed, Session

from ._support import IS_ROOT, LIMITS, WorldReadableDir, idle_sandbox_pids

MDP = irl_lab.MDP(np.array([[[0.5, 0.5]], [[0.2, 0.8]]]), np.eye(2), 0.9, np.array([0.3, 0.7]))


def run(src, *args, function="f", edition=None, limits=LIMITS, output="array"):
    with Session([Cell(1, src)], edition=edition, functions=[function], limits=limits,
                 grading_for=function) as s:
        rep = s.start()
        res = s.call(function, args, {}, output) if rep.ok else None
        return rep, res, (bytes(s.output), s.output_total)


@pytest.mark.skipif(not IS_ROOT, reason="the privilege drop needs root")
def test_student_code_runs_unprivileged_confined_and_limited():
    with WorldReadableDir() as d:
        secret = d / "secret"
        secret.write_text("hush")
        secret.chmod(0o600)
        probe = f'''
import fcntl, os, resource, signal
def usable_fds():
    # Besides 0-3, only O_PATH anchors on the runtime's import roots (they can neither read nor write).
    out = 0
    for fd in range(4, 256):
        try:
            flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        except OSError:
            continue
        out += not flags & os.O_PATH
    return out
def f():
    def denied(fn):
        try:
            fn()
        except PermissionError:
            return 1
        except FileNotFoundError:  # another user's process is not even visible (hidepid)
            return 1
        return 0
    return [os.getuid(), os.geteuid(), os.getgid(), len(os.getgroups()),
            denied(lambda: open({str(secret)!r}).read()),
            denied(lambda: open({str(d / "forged.json")!r}, "w")),
            denied(lambda: os.kill(os.getppid(), 0)),
            denied(lambda: open("/proc/%d/environ" % os.getppid()).read()),
            denied(lambda: os.setuid(0)),
            sum("SECRET" in k for k in os.environ),
            resource.getrlimit(resource.RLIMIT_AS)[0], resource.getrlimit(resource.RLIMIT_NPROC)[0],
            resource.getrlimit(resource.RLIMIT_CPU)[0], resource.getrlimit(resource.RLIMIT_FSIZE)[0],
            len(os.listdir(".")), os.stat(".").st_uid, usable_fds()]
'''
        rep, res, _ = run(probe)
    assert rep.ok and res.status == "ok", (rep, res)
    (uid, euid, gid, ngroups, no_secret, no_write, no_kill, no_environ, no_root, n_secret_env,
     mem, nproc, cpu, fsize, n_files, cwd_owner, n_fds) = res.value.tolist()
    user = pwd.getpwuid(int(uid))
    assert user.pw_name.startswith("irl_lab_student") and uid != 0 and euid == uid and gid != 0
    assert ngroups == 0
    assert (no_secret, no_write, no_kill, no_environ, no_root) == (1, 1, 1, 1, 1)
    assert n_secret_env == 0
    assert (mem, nproc, cpu, fsize) == (LIMITS.memory_bytes, LIMITS.max_processes, LIMITS.cpu_seconds,
                                        LIMITS.file_size_bytes)
    assert n_files == 0 and cwd_owner == uid
    assert n_fds == 0  # nothing open beyond stdin, stdout, stderr and the result channel


def test_the_edition_holds_only_what_is_allowed_so_no_alias_internal_call_or_reload_reaches_it():
    from irl_lab.grading.edition import build_edition

    ed = build_edition(("MDP", "Trajectories", "as_stochastic_policy"),
                       ("irl_lab.occupancy.occupancy_measure", "PolicyEvaluator"), label="occupancy_measure")
    src = '''
import importlib, sys
import irl_lab
import numpy as np
def alias(mdp, pi):
    from irl_lab import occupancy_measure
    return occupancy_measure(mdp, pi)
def internal(mdp, pi):
    return irl_lab.policy_value(mdp, pi, theta=np.ones(2))
def reload(mdp, pi):
    import irl_lab.occupancy
    return importlib.reload(irl_lab.occupancy).occupancy_measure(mdp, pi)
def allowed(mdp, pi):
    return irl_lab.as_stochastic_policy(mdp, pi)
def loaded(mdp, pi):
    held = ("occupancy_measure", "state_occupancy", "PolicyEvaluator", "policy_value")
    return np.array([hasattr(m, h) for name, m in list(sys.modules.items())
                     if name == "irl_lab" or name.startswith("irl_lab.") for h in held]).sum()
'''
    with Session([Cell(1, src)], edition=ed, functions=["alias"], limits=LIMITS,
                 grading_for="occupancy_measure") as s:
        assert s.start().ok
        pol = np.array([0, 0])
        r = s.call("alias", (MDP, pol), {})
        assert r.status == "error" and r.error["type"] == "ImportError"
        r = s.call("internal", (MDP, pol), {})
        assert r.status == "error" and "not available while occupancy_measure is graded" in r.error["message"]
        r = s.call("reload", (MDP, pol), {})
        assert r.status == "error" and r.error["type"] == "ModuleNotFoundError"
        r = s.call("allowed", (MDP, pol), {})
        assert r.status == "ok" and r.value.shape == (2, 1)
        r = s.call("loaded", (MDP, pol), {})
        assert r.status == "ok" and int(r.value) == 0
    assert np.isclose(irl_lab.occupancy_measure(MDP, pol).sum(), 10.0)


@pytest.mark.parametrize("src, phrase", [
    ("import os\nos.write(3, b'garbage that is not a frame')\ndef f(): pass\n", "protocol"),
    ("import os\nos.close(3)\ndef f(): pass\n", "channel to the sandbox was closed"),
    ("import sys\nsys.stdin.read()\ndef f(): pass\n", "did not finish"),
])
def test_tampering_with_the_channel_is_a_clear_failure(src, phrase):
    rep, _, _ = run(src)
    assert not rep.ok and phrase in rep.failure


def test_output_is_capped_and_values_come_back_as_data():
    src = "import numpy as np\nprint('x' * (8 << 20))\ndef f(n):\n    print('y' * n)\n    return np.arange(n % 7, dtype=np.int16)\n"
    rep, res, (out, total) = run(src, 10 ** 6, limits=Limits(output_bytes=1000, call_timeout=10, startup_timeout=10))
    assert rep.ok and res.status == "ok"
    assert len(out) == 1000 and total > 9 * 10 ** 6
    assert res.value.dtype == np.int16 and res.value.tolist() == list(range(10 ** 6 % 7))


def test_object_payloads_are_refused_not_unpickled():
    buf = io.BytesIO()
    np.save(buf, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
    blob = buf.getvalue()
    import json
    import struct

    head = json.dumps([["o0", len(blob)]]).encode()
    with pytest.raises(ValueError, match="allow_pickle"):
        sb.unpack_arrays(struct.pack(">I", len(head)) + head + blob)


@settings(max_examples=30, deadline=None)
@given(st.recursive(
    st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=False), st.booleans(), st.none(), st.text(max_size=5),
              st.lists(st.floats(-1e6, 1e6), max_size=5).map(np.array),
              st.integers(0, 2**31).map(RngSeed)),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.tuples(inner, inner),
                            st.dictionaries(st.text(max_size=3), inner, max_size=3)),
    max_leaves=8))
def test_encoding_round_trips(value):
    tree, arrays = sb.encode_value(value)
    back = sb.decode_value(tree, sb.unpack_arrays(sb.pack_arrays(arrays)))

    def same(a, b):
        if isinstance(a, RngSeed):
            return isinstance(b, np.random.Generator) and b.random() == np.random.default_rng(a.seed).random()
        if isinstance(a, np.ndarray):
            return isinstance(b, np.ndarray) and np.array_equal(a, b) and a.dtype == b.dtype
        if isinstance(a, (list, tuple)):
            return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        return a == b and type(a) is type(b)

    assert same(value, back)


def test_mdp_trajectories_and_demonstrations_cross_intact():
    tr = irl_lab.sample_trajectories(MDP, np.array([0, 0]), 3, 4, np.random.default_rng(1))
    eta = irl_lab.occupancy_measure(MDP, np.array([0, 0]))
    demo = irl_lab.Demonstration(MDP, eta, np.ones_like(eta), weight=0.5)
    tree, arrays = sb.encode_value((MDP, tr, demo))
    mdp, tr2, demo2 = sb.decode_value(tree, sb.unpack_arrays(sb.pack_arrays(arrays)))
    assert (mdp.P != MDP.P).nnz == 0 and np.array_equal(mdp.features, MDP.features)
    assert mdp.gamma == MDP.gamma and np.array_equal(mdp.initial, MDP.initial)
    assert np.array_equal(tr2.states, tr.states) and np.array_equal(tr2.actions, tr.actions)
    assert np.allclose(demo2.eta, demo.eta) and np.allclose(demo2.loss, demo.loss) and demo2.weight == 0.5
    assert (demo2.mdp.P != MDP.P).nnz == 0


@pytest.mark.skipif(not IS_ROOT, reason="killing by uid needs root")
def test_a_fork_bomb_that_escapes_its_process_group_leaves_nothing_behind():
    src = '''import os, time
def f():
    while True:
        try:
            if os.fork() == 0:
                os.setsid()
                while True:
                    time.sleep(1)
        except OSError:
            pass
'''
    t = time.monotonic()
    rep, res, _ = run(src)
    assert res.status == "crash" and "timed out" in res.failure
    assert time.monotonic() - t < LIMITS.call_timeout + 10
    assert idle_sandbox_pids() == []


@pytest.mark.skipif(not IS_ROOT, reason="running as a slot user needs root")
def test_the_slot_pool_says_which_slots_are_held_and_blames_only_idle_users():
    pool = sb.SlotPool()
    slot = pool.acquire()
    r, w = os.pipe()
    child = os.fork()
    if child == 0:  # pragma: no cover - a process of the slot's user, as a sandbox leaves it
        try:
            os.setgroups([])
            os.setgid(slot.gid)
            os.setuid(slot.uid)
            os.write(w, b"x")
            time.sleep(60)
        finally:
            os._exit(0)
    try:
        os.read(r, 1)
        assert pwd.getpwuid(slot.uid).pw_name == sb.user_name(slot.index)
        assert slot.index in pool.held_slots()
        assert child not in pool.idle_pids()  # its slot is held: in use, not a leftover
        slot.release()
        # Idle now, so blamed; unless another grader on this machine took the slot meanwhile
        # (its acquire kills what the slot's user left).
        assert child in pool.idle_pids() or slot.index in pool.held_slots() or os.waitpid(child, os.WNOHANG)[0]
    finally:
        slot.release()
        os.close(r)
        os.close(w)
        try:
            os.kill(child, 9)
        except ProcessLookupError:
            pass
        os.waitpid(child, 0)


@pytest.mark.skipif(not IS_ROOT, reason="watching a uid's memory needs root")
def test_memory_spread_over_processes_is_stopped():
    src = '''import os, time
def f():
    for _ in range(6):
        if os.fork() == 0:
            hog = bytearray(150 << 20)
            hog[::4096] = b"x" * len(hog[::4096])
            time.sleep(60)
    time.sleep(60)
'''
    limits = Limits(memory_watch_bytes=600 << 20, call_timeout=20, startup_timeout=5)
    rep, res, _ = run(src, limits=limits)
    assert res.status == "crash" and "600 MiB" in res.failure
    assert idle_sandbox_pids() == []


def test_without_root_the_sandbox_still_limits_and_isolates_the_process(monkeypatch):
    # The same uid as the grader: no privilege drop, but the limits, the fresh
    # directory, the clean environment and the process-tree memory watch remain.
    monkeypatch.setattr(sb.grader, "is_root", lambda: False)
    src = "import os, resource\ndef f():\n    return [resource.getrlimit(resource.RLIMIT_AS)[0], len(os.listdir('.')),\n            sum('SECRET' in k for k in os.environ)]\n"
    rep, res, _ = run(src)
    assert rep.ok and res.status == "ok"
    assert res.value.tolist() == [LIMITS.memory_bytes, 0, 0]
    hog = "import time\ndef f():\n    x = bytearray(300 << 20)\n    time.sleep(30)\n"
    rep, res, _ = run(hog, limits=Limits(memory_watch_bytes=250 << 20, call_timeout=20, startup_timeout=5))
    assert res.status == "crash" and "250 MiB" in res.failure


def test_patching_irl_lab_in_the_sandbox_does_not_change_how_inputs_are_built():
    src = "import irl_lab, numpy as np\nirl_lab.MDP = None\nirl_lab.mdp.MDP = None\ndef f(m):\n    return np.array([m.n_states, m.gamma])\n"
    rep, res, _ = run(src, MDP)
    assert rep.ok and res.status == "ok" and res.value.tolist() == [2, 0.9]


def test_a_slow_top_level_names_the_cell_that_was_running():
    cells = [Cell(1, "import time\ndef f():\n    return 1\n"), Cell(2, "x = 1\n"),
             Cell(4, "# train for ever\nwhile True:\n    time.sleep(0.01)\n"), Cell(5, "y = 2\n")]
    with Session(cells, functions=["f"], limits=Limits(call_timeout=1, startup_timeout=1.5)) as s:
        rep = s.start()
    assert not rep.ok and rep.timed_out and s.running_cell == 4
    assert "code cell 4 (which begins `while True:`) did not finish within 1.5 s" in rep.failure
