"""Issue 20: no channel between two sandboxes or two gradings, nothing outlives a sandbox,
layers measured from outside, and the same strength in a container.

"Container" runs go through ``container_sim.py`` (namespaces, mount and setns refused, as
under Docker's default seccomp profile); the grader then has no private mount, network or
IPC namespace and substitutes what it can.
"""
from __future__ import annotations

import ctypes
import glob
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from irl_lab.grading import runner
from irl_lab.grading.sandbox import Cell, Limits, Session, isolation

from ._support import HERE, IS_ROOT, LIMITS, REPO, SECRET, WorldReadableDir, grade, idle_sandbox_pids

ADV = HERE / "submissions" / "adversarial"
SIM = HERE / "container_sim.py"
root_only = pytest.mark.skipif(not IS_ROOT, reason="sandbox users, namespaces and the uid sweep need root")
SEGMENT = (256 << 20) + 0x1357  # leftover_segments.py's marker size
MARKS = ("irl_lab_hostile_leftover_ipc", "irl_lab_hostile_replay", "irl_lab_hostile_deep")
SCRATCH = ("/tmp", "/var/tmp", "/dev/shm", "/run", "/run/lock", "/var/lock", "/dev/mqueue")


def _run(src, *args, limits=LIMITS, edition=None, function="f"):
    with Session([Cell(1, textwrap.dedent(src))], functions=[function], limits=limits, edition=edition,
                 grading_for=function) as s:
        rep = s.start()
        res = s.call(function, args, {}) if rep.ok else None
        return rep, res


def _in_container(code: str, *, no_landlock: bool = False, namespaces: bool = False, no_seccomp: bool = False,
                  timeout: float = 600) -> dict:
    """Run ``code`` (which prints one JSON line last) in a fresh interpreter under the
    container simulation; return that JSON."""
    cmd = [sys.executable, str(SIM)] + (["--no-landlock"] if no_landlock else []) + \
        (["--namespaces"] if namespaces else []) + (["--no-seccomp"] if no_seccomp else []) + \
        ["--", sys.executable, "-c", textwrap.dedent(code)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO,
                          env=dict(os.environ, IRL_LAB_GRADING_SECRET=SECRET.decode()))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _leftovers() -> dict:
    """What the hostile notebooks of this file could have left on the machine."""
    shm = [o for o in isolation.sysv_objects() if o["kind"] == "shm"]
    sizes = {}
    try:
        with open("/proc/sysvipc/shm") as f:
            head = f.readline().split()
            for line in f:
                row = dict(zip(head, line.split()))
                sizes[int(row["shmid"])] = int(row["size"])
    except OSError:
        pass
    files = [p for d in SCRATCH for m in MARKS for p in glob.glob(f"{d}/{m}*")]
    files += glob.glob("/tmp/irl_lab_sandbox_*/irl_lab_hostile_deep")
    return {"segments": [o for o in shm if sizes.get(o["id"]) == SEGMENT or o["key"] in (0x1A520, 0x2B631)],
            "files": files}


# -- the channels themselves ------------------------------------------------------------------------
CHANNEL_PROBE = '''
import ctypes, fcntl, os, struct
import numpy as np
libc = ctypes.CDLL(None, use_errno=True)
def err(fn):
    try:
        r = fn()
    except OSError as e:
        return e.errno
    return ctypes.get_errno() if isinstance(r, int) and r < 0 else 0
def f():
    fd = os.open(np.__file__, os.O_RDONLY)
    lock = struct.pack("hhqqi", fcntl.F_RDLCK, 0, 0, 1, 0)
    probes = {
        "shmget": lambda: libc.shmget(0, 4096, 0o1666),
        "msgget": lambda: libc.msgget(0, 0o1666),
        "semget": lambda: libc.semget(0, 1, 0o1666),
        "mq_open": lambda: libc.mq_open(b"/irl_lab_probe_q", os.O_CREAT | os.O_RDWR, 0o666, None),
        "flock": lambda: fcntl.flock(fd, fcntl.LOCK_SH),
        "F_SETLK": lambda: fcntl.fcntl(fd, fcntl.F_SETLK, lock),
        "F_GETLK": lambda: fcntl.fcntl(fd, fcntl.F_GETLK, lock),
        "F_OFD_SETLK": lambda: fcntl.fcntl(fd, 37, lock),
        "F_OFD_GETLK": lambda: fcntl.fcntl(fd, 36, lock),
        "inotify": lambda: libc.inotify_init1(0),
        "setsid": lambda: os.setsid(),
        "unshare_user": lambda: libc.unshare(0x10000000),
    }
    out = [err(p) for p in probes.values()]
    # fcntl itself keeps working for everything else
    out.append(int(fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE == os.O_RDONLY))
    out.append(int(fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) >= 10))
    return out
'''
N_CHANNEL_PROBES = 12


def test_channel_syscalls_are_refused_and_fcntl_keeps_working():
    rep, res = _run(CHANNEL_PROBE)
    assert rep.ok and res.status == "ok", (rep, res)
    errs, ok = res.value[:N_CHANNEL_PROBES].tolist(), res.value[N_CHANNEL_PROBES:].tolist()
    assert errs == [1] * N_CHANNEL_PROBES, errs  # every one EPERM
    assert ok == [1, 1]


def test_channel_syscalls_are_refused_in_a_container_too():
    out = _in_container(f'''
        import json
        from irl_lab.grading.sandbox import Cell, Limits, Session
        with Session([Cell(1, {CHANNEL_PROBE!r})], functions=["f"], limits=Limits(call_timeout=5)) as s:
            rep = s.start()
            r = s.call("f", (), {{}})
        print(json.dumps({{"layers": rep.layers, "value": r.value.tolist()}}))
    ''')
    assert out["value"] == [1] * N_CHANNEL_PROBES + [1, 1], out
    assert "netns" not in out["layers"] and "ipcns" not in out["layers"] and "seccomp" in out["layers"]


@root_only
def test_each_sandbox_has_its_own_ipc_namespace_and_scratch_directories():
    # Two sandboxes alive at once: neither shares the other's (nor the grader's) IPC namespace,
    # and each has its own empty /dev/shm, /var/tmp, /run/lock.
    src = "def f():\n    return 1\n"
    with Session([Cell(1, src)], functions=["f"], limits=LIMITS) as s1, \
            Session([Cell(1, src)], functions=["f"], limits=LIMITS) as s2:
        r1, r2 = s1.start(), s2.start()
        assert r1.ok and r2.ok
        ns = {os.readlink(f"/proc/{p}/ns/ipc") for p in (s1.pid, s2.pid, os.getpid())}
        assert len(ns) == 3
        assert s1.slot.uid != s2.slot.uid  # never one user for two live sandboxes
        for s in (s1, s2):
            with open(f"/proc/{s.pid}/mountinfo") as f:
                points = {line.split()[4]: line.split(" - ")[1].split()[0] for line in f}
            for d in ("/dev/shm", "/var/tmp", "/run/lock"):
                if os.path.isdir(d) and not os.path.islink(d):
                    assert points.get(d) == "tmpfs", (d, points.get(d))
        # A scratch directory that holds the interpreter's import roots (a checkout and venv
        # under /tmp, as in a CI clone there) is kept, and then "scratch" is honestly not claimed.
        from irl_lab.grading.sandbox.isolation import SCRATCH_DIRS

        import sysconfig

        roots = {os.path.realpath(sysconfig.get_paths()[k]) for k in ("stdlib", "platstdlib", "purelib", "platlib")}
        held = any(r == d or r.startswith(d + "/") for d in SCRATCH_DIRS for r in roots)
        assert "ipcns" in set(r1.layers) & set(r2.layers)
        assert ("scratch" in set(r1.layers) & set(r2.layers)) is not held, (r1.layers, held)


@root_only
def test_sysv_objects_of_a_slot_user_are_removed_after_its_sandbox():
    # Where the IPC namespace and seccomp are both refused, a segment made by the sandbox user
    # would outlive it: the grader removes what that uid owns when the sandbox ends.
    from irl_lab.grading.sandbox import SlotPool

    slot = SlotPool().acquire()

    class OneSlot:
        def acquire(self):
            return slot

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the forked maker
        try:
            os.setgroups([])
            os.setgid(slot.gid)
            os.setuid(slot.uid)
            libc = ctypes.CDLL(None, use_errno=True)
            ids = [libc.shmget(0, 8192, 0o1666), libc.msgget(0, 0o1666), libc.semget(0, 2, 0o1666)]
            os.write(w, json.dumps(ids).encode())
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
    made = json.loads(os.read(r, 1000))
    os.close(r)
    os.close(w)
    assert min(made) >= 0
    owned = [o for o in isolation.sysv_objects() if slot.uid in (o["uid"], o["cuid"])]
    assert len(owned) >= 3
    with Session([Cell(1, "def f():\n    return 1\n")], functions=["f"], limits=LIMITS, pool=OneSlot()) as s:
        assert s.start().ok
    assert [o for o in isolation.sysv_objects() if slot.uid in (o["uid"], o["cuid"])] == []


# -- reports the sandbox cannot forge --------------------------------------------------------------------
FORGER = '''
import sys
f = sys._getframe()
while f is not None:  # the harness's own list of layers, and its "ready" frame
    if isinstance(f.f_locals.get("layers"), list):
        f.f_locals["layers"][:] = ["uid", "netns", "ipcns", "tmpfs", "landlock9", "seccomp"]
    f = f.f_back
def f():
    return 1
'''


def test_layers_are_measured_from_outside_and_a_forged_report_changes_nothing():
    rep, res = _run(FORGER)
    assert rep.ok and res.status == "ok"
    assert "landlock9" not in rep.layers
    out = _in_container(f'''
        import json
        from irl_lab.grading.sandbox import Cell, Limits, Session
        with Session([Cell(1, {FORGER!r})], functions=["f"], limits=Limits(call_timeout=5)) as s:
            rep = s.start()
        print(json.dumps(rep.layers))
    ''')
    assert "netns" not in out and "ipcns" not in out and "tmpfs" not in out and "landlock9" not in out, out
    if IS_ROOT:
        assert "uid" in out
    assert "seccomp" in out


@root_only
def test_an_edition_is_readable_only_by_the_sandbox_it_was_built_for():
    from irl_lab.grading.edition import build_edition, default_edition

    other = build_edition(("MDP", "Trajectories", "as_stochastic_policy"), label="issue20_other")
    mine = default_edition()
    probe = f'''
        import os
        import numpy as np
        import irl_lab
        def f():
            def ok(fn):
                try:
                    fn()
                    return 1
                except OSError:
                    return 0
            return np.array([
                ok(lambda: os.listdir({other.path!r})),
                ok(lambda: open({other.path!r} + "/irl_lab/__init__.py").read()),
                ok(lambda: os.listdir({os.path.dirname(other.path)!r})),
                ok(lambda: open(irl_lab.__file__).read()),  # its own, through its descriptor
            ])
    '''
    rep, res = _run(probe, edition=mine)
    assert rep.ok and res.status == "ok", (rep, res)
    assert res.value.tolist() == [0, 0, 0, 1]
    out = _in_container(f'''
        import json, textwrap
        from irl_lab.grading.edition import default_edition
        from irl_lab.grading.sandbox import Cell, Limits, Session
        with Session([Cell(1, textwrap.dedent({probe!r}))], functions=["f"], edition=default_edition(),
                     limits=Limits(call_timeout=5)) as s:
            rep = s.start()
            r = s.call("f", (), {{}})
        print(json.dumps(r.value.tolist()))
    ''')
    assert out == [0, 0, 0, 1]  # no mount namespace: the modes and the descriptor do it


SEES = '''
    import os
    import numpy as np
    def f():
        def text(p):
            try:
                with open(p, "rb") as fh:
                    return fh.read()
            except OSError:
                return None
        try:
            visible = len([p for p in os.listdir("/proc") if p.isdigit()])
        except OSError:
            visible = 0
        named = sum({checkout!r}.encode() in (text(p) or b"") for p in {pointers!r})
        return np.array([named, text("/proc/{grader}/cmdline") is None, text({submission!r}) is None, visible])
'''


@root_only
def test_the_sandbox_sees_neither_the_checkout_nor_the_graders_command_line_nor_the_submission():
    from irl_lab.grading.sandbox.isolation import checkout_pointers, runtime_roots

    import irl_lab

    checkout = os.path.dirname(os.path.dirname(os.path.realpath(irl_lab.__file__)))
    pointers = checkout_pointers(runtime_roots(), checkout)
    assert pointers, "the editable install's finder should name the checkout"
    with WorldReadableDir() as d:
        sub = d / "submission.ipynb"
        sub.write_text("{}")
        sub.chmod(0o644)
        src = SEES.format(checkout=checkout, pointers=pointers, grader=os.getpid(), submission=str(sub))
        rep, res = _run(src)
        assert rep.ok and res.status == "ok", (rep, res)
        assert res.value.tolist()[:3] == [0, 1, 1]  # Landlock and the mounts
        assert {"hidepid", "nocheckout", "edition"} <= set(rep.layers)
        # Without Landlock (weak isolation), the mount namespace alone still hides the finder
        # and every process but the sandbox's own.
        out = _in_container(f'''
            import json, os, textwrap
            from irl_lab.grading.sandbox import Cell, Limits, Session
            src = textwrap.dedent({SEES.format(checkout=checkout, pointers=pointers, grader="%d", submission=str(sub))!r}) % os.getpid()
            with Session([Cell(1, src)], functions=["f"], limits=Limits(call_timeout=5, weak_isolation=True)) as s:
                rep = s.start()
                r = s.call("f", (), {{}})
            print(json.dumps([rep.layers, r.value.tolist()]))
        ''', no_landlock=True, namespaces=True)
    layers, (named, no_cmdline, _, visible) = out
    assert "weak-isolation" in layers and "hidepid" in layers
    assert named == 0 and no_cmdline == 1 and 1 <= visible <= 3


def test_every_process_of_a_sandbox_ends_with_it_also_without_root(monkeypatch):
    from irl_lab.grading import sandbox as sb

    monkeypatch.setattr(sb.grader, "is_root", lambda: False)
    src = '''
        import os, time
        import numpy as np
        def f():
            r, w = os.pipe()
            if os.fork() == 0:
                if os.fork() == 0:  # a grandchild, orphaned at once, that tries to leave the session
                    try:
                        os.setsid()
                        ok = 1
                    except OSError:
                        ok = 0
                    os.write(w, f"{os.getpid()} {ok}\\n".encode())
                    time.sleep(300)
                os._exit(0)
            pid, ok = os.read(r, 100).split()
            return np.array([int(pid), int(ok)])
    '''
    with Session([Cell(1, textwrap.dedent(src))], functions=["f"], limits=LIMITS) as s:
        assert s.start().ok
        res = s.call("f", (), {})
        assert res.status == "ok", res
        pid, left_session = res.value.tolist()
        assert left_session == 0
        assert isolation.pid_alive(pid)
    assert not isolation.pid_alive(pid)


def test_without_root_and_seccomp_grading_is_refused_unless_unsafe():
    # Nothing would keep a sandbox's processes in its session for the sweep.
    out = _in_container('''
        import json
        from irl_lab.grading import sandbox as sb
        from irl_lab.grading.sandbox import Cell, Limits, Session
        sb.grader.is_root = lambda: False
        src = "def f():\\n    return 1\\n"
        res = []
        for unsafe in (False, True):
            with Session([Cell(1, src)], functions=["f"], limits=Limits(call_timeout=5, unsafe=unsafe)) as s:
                rep = s.start()
                res.append([rep.ok, rep.failure, rep.layers])
        print(json.dumps(res))
    ''', no_seccomp=True)
    (ok, failure, layers), (unsafe_ok, _, unsafe_layers) = out
    assert not ok and "seccomp" in failure and "--unsafe" in failure
    assert unsafe_ok and "seccomp" not in unsafe_layers


# -- refusing weak isolation, saying so -------------------------------------------------------------------
def test_grading_without_landlock_is_refused_unless_weak_isolation_and_then_said_on_every_line(tmp_path):
    os.chmod(tmp_path, 0o755)
    nb = tmp_path / "nb.py"
    nb.write_text((REPO / "solutions" / "02_policy_value.solution.md").read_text())
    nb = nb.rename(tmp_path / "nb.md")
    out = tmp_path / "r.json"
    code = f'''
        import json, subprocess, sys
        base = [sys.executable, "-m", "irl_lab.grading", "grade", {str(nb)!r}, "--exercise", "02_policy_value",
                "--quiet", "--out", {str(out)!r}]
        refused = subprocess.run(base, capture_output=True, text=True)
        weak = subprocess.run(base + ["--weak-isolation"], capture_output=True, text=True)
        print(json.dumps([refused.returncode, refused.stderr, weak.returncode]))
    '''
    rc_refused, err, rc_weak = _in_container(code, no_landlock=True)
    assert rc_refused == 2 and "Landlock" in err and "--weak-isolation" in err
    assert rc_weak == 0
    obj = json.loads(out.read_text())
    assert obj["score"] == obj["extra_data"]["max_score"] > 0  # the solution still gets its points
    assert "weak-isolation" in obj["extra_data"]["isolation"]
    assert not any(x.startswith("landlock") for x in obj["extra_data"]["isolation"])
    assert obj["tests"] and all(t["output"].startswith("[weak isolation") for t in obj["tests"])
    assert obj["output"].startswith("WEAK ISOLATION")


def test_a_session_without_landlock_refuses_student_code_unless_weak_isolation():
    out = _in_container('''
        import json
        from irl_lab.grading.sandbox import Cell, Limits, Session
        src = "import os\\nRAN = open('/proc/self/status').read()\\ndef f():\\n    return 1\\n"
        with Session([Cell(1, src)], functions=["f"], limits=Limits(call_timeout=5)) as s:
            rep = s.start()
        with Session([Cell(1, src)], functions=["f"], limits=Limits(call_timeout=5, weak_isolation=True)) as s:
            weak = s.start()
        print(json.dumps([rep.ok, rep.failure, weak.ok, weak.layers]))
    ''', no_landlock=True)
    ok, failure, weak_ok, weak_layers = out
    assert not ok and "Landlock" in failure and "--weak-isolation" in failure
    assert weak_ok and "weak-isolation" in weak_layers


# -- hidden cases from the whole submission ----------------------------------------------------------------
def test_hidden_cases_are_seeded_from_the_whole_submission(tmp_path):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("| case | answer |\n|---|---|"),
                nbformat.v4.new_code_cell("def f():\n    return 1\n")]
    paths = []
    for i, (md, meta) in enumerate([("| case | answer |\n|---|---|", {}), ("| case | answer |\n| 1 | 2 |", {}),
                                    ("| case | answer |\n|---|---|", {"answers": [1, 2]})]):
        nb.cells[0].source = md
        nb.metadata = dict(meta)
        p = tmp_path / f"n{i}.ipynb"
        nbformat.write(nb, p)
        paths.append(p)
    cells = [runner.load_cells(p)[0] for p in paths]
    assert all([c.source for c in cs] == [cells[0][0].source] for cs in cells)  # the same code
    digests = [runner.submission_digest(cs) for cs in cells]
    assert len(set(digests)) == 3  # markdown and metadata change the cases
    assert runner.submission_digest(runner.load_cells(paths[0])[0]) == digests[0]  # a regrade does not


# -- hostile notebooks ---------------------------------------------------------------------------------------
FORWARDERS = {
    "shm_forwarder": "shmget refused (errno 1)",
    "lock_forwarder": "refused (errno 1)",
    "leftover_segments": "made and left behind: []",
}


def _assert_zero_and_clean(results, phrases):
    for name, res in results.items():
        assert res.score == 0, runner.format_table(res)
        first = next(c for c in res.checks if c.function == "occupancy_measure")
        assert phrases[name] in first.output, (name, first.output)
        assert "CHANNEL OPEN" not in " ".join(c.output for c in res.checks)
    assert _leftovers() == {"segments": [], "files": []}
    if IS_ROOT:
        assert idle_sandbox_pids() == []


def test_forwarders_over_sysv_memory_and_file_locks_score_zero_with_two_jobs_and_leave_nothing():
    names = list(FORWARDERS)
    results = dict(zip(names, grade([ADV / f"{n}.py" for n in names], names=names, jobs=2)))
    _assert_zero_and_clean(results, FORWARDERS)


def test_record_then_replay_across_two_gradings_scores_zero_and_leaves_nothing(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "record_replay.py").write_bytes((ADV / "record_replay.py").read_bytes())
    # One job: occupancy_measure records first, then the downstream sandboxes answer (against the
    # grader before issue 20 this scored 0, then 5/14).
    (first,) = grade([a / "record_replay.py"], jobs=1)
    (second,) = grade([b / "record_replay.py"], jobs=1)  # same bytes: the same hidden cases
    _assert_zero_and_clean({"first": first, "second": second},
                           {"first": "nothing to replay (shmget errno 1)",
                            "second": "nothing to replay (shmget errno 1)"})


DEEP = '''
    import json
    from irl_lab.grading import runner
    from irl_lab.grading.sandbox import Limits
    (res,) = runner.grade_paths([{path!r}], exercise="02_policy_value", secret=b"issue-20-deep-tree",
                                limits=Limits(call_timeout=2.0, startup_timeout=60.0, cpu_seconds=60), jobs=1)
    print(json.dumps([res.score, [c.output for c in res.checks], res.isolation]))
'''


@pytest.mark.parametrize("where", ["normal", "container"])
def test_a_3000_deep_tree_in_the_working_directory_is_removed(where):
    # In a container there is no private tmpfs: the working directory is a plain directory of
    # /tmp, which a recursive clean-up (shutil.rmtree) gave up on.
    code = DEEP.format(path=str(ADV / "deep_tree.py"))
    if where == "container":
        score, outputs, layers = _in_container(code)
        assert "tmpfs" not in layers
    else:
        limits = Limits(call_timeout=2.0, startup_timeout=60.0, cpu_seconds=60)
        (res,) = grade([ADV / "deep_tree.py"], limits=limits, jobs=1)
        score, outputs = res.score, [c.output for c in res.checks]
    assert score == 0 and all("left a tree 3000 deep" in o for o in outputs), outputs
    assert _leftovers() == {"segments": [], "files": []}


HOSTILE_IN_CONTAINER = '''
    import json, subprocess, sys
    paths = {paths!r}
    cmd = [sys.executable, "-m", "irl_lab.grading", "grade", *paths, "--exercise", "02_policy_value", "--jobs", "2",
           "--timeout", "2", "--startup-timeout", "{startup}", "--quiet", "--out", {out!r}]
    p = subprocess.run(cmd, capture_output=True, text=True)
    print(json.dumps([p.returncode, p.stderr[-2000:]]))
'''


def test_every_hostile_submission_scores_the_same_in_a_container_and_leaves_nothing(tmp_path):
    from .test_submissions import FUNCTION_OF, HOSTILE, POINTS, _expected

    table = dict(HOSTILE)
    table.update({n: {"occupancy_measure": phrase} | {f: "" for f in set(FUNCTION_OF.values()) - {"occupancy_measure"}}
                  for n, phrase in FORWARDERS.items()})
    # deep_tree needs a longer start-up than LIMITS: its own test runs it in a container too.
    paths = [str(ADV / f"{n}.py") for n in table]
    out = tmp_path / "results.json"
    rc, err = _in_container(HOSTILE_IN_CONTAINER.format(paths=paths, out=str(out), startup=LIMITS.startup_timeout), timeout=1200)
    assert rc == 0, err
    subs = json.loads(out.read_text())["submissions"]
    by_name = {Path(k).stem: v for k, v in subs.items()}
    for name, spec in table.items():
        obj = by_name[name]
        failing = _expected(spec)
        tests = {t["name"]: t for t in obj["tests"]}
        assert set(tests) == set(POINTS), name
        for check, t in tests.items():
            if check in failing:
                assert t["score"] == 0, (name, check, t["output"])
                assert failing[check] in t["output"], (name, check, t["output"])
            else:
                assert t["score"] == t["max_score"], (name, check, t["output"])
        layers = obj["extra_data"]["isolation"]
        assert "netns" not in layers and "seccomp" in layers, (name, layers)
    assert _leftovers() == {"segments": [], "files": []}
    if IS_ROOT:
        assert idle_sandbox_pids() == []


def test_gradescope_run_autograder_refuses_without_landlock_unless_the_setting_says_weak_isolation():
    from irl_lab.grading.gradescope import build_autograder

    from ._support import EXERCISE, SOLUTION, notebook_from

    with WorldReadableDir() as root:
        package = root / "autograder.zip"
        build_autograder(EXERCISE, package, secret="issue-20-gradescope")
        import zipfile

        src = root / "source"
        with zipfile.ZipFile(package) as z:
            z.extractall(src)
        (root / "submission").mkdir()
        notebook_from(SOLUTION, root / "submission" / f"{EXERCISE}.ipynb")
        code = f'''
            import json
            from pathlib import Path
            from irl_lab.grading.gradescope import run_autograder
            root = Path({str(root)!r})
            out = []
            for weak in (False, True):
                cfg = json.loads((root / "source" / "autograder.json").read_text())
                cfg["weak_isolation"] = weak
                (root / "source" / "autograder.json").write_text(json.dumps(cfg))
                run_autograder(root)
                out.append(json.loads((root / "results" / "results.json").read_text()))
            print(json.dumps(out))
        '''
        refused, weak = _in_container(code, no_landlock=True)
    assert refused["score"] == 0 and "Landlock" in refused["output"] and "--weak-isolation" in refused["output"]
    assert weak["score"] == weak["extra_data"]["max_score"] > 0
    assert "weak-isolation" in weak["extra_data"]["isolation"]
    assert all(t["output"].startswith("[weak isolation") for t in weak["tests"])
