"""Grading a class, timed with the real command line, and where the time goes (issue 16, issue 19 item 4).

    nice -n 10 .venv/bin/python benchmarks/bench_grading.py [--students 30] [--jobs 2] [--repeat 5]
        [--against /work/main] [--no-hanging] [--profile]

Prints Markdown tables (median and worst of ``--repeat`` runs, wall and CPU: the CPU of the
grader, its zygote and every sandbox, all reaped by this process) of:

* ``grade`` on one notebook (the 02_policy_value solution, a fresh process: a cold start);
* ``grade`` on a class folder of N students x 2 exercises (bench_course.py's class:
  02_policy_value and 05_max_margin_irl, every third occupancy measure transposed,
  every fifth student only the first exercise) with ``--jobs``, ``--csv`` and ``--feedback``;
* the same class plus one student whose occupancy measure never returns, called by a
  top-level example cell (issue 16 item 5), with the default limits: what one hanging
  student costs the class;

and the parts of a cold start, each in a fresh process: importing the grader, starting
the sandbox's zygote, the zygote's imports for the class, building the editions, generating
the hidden cases, and comparing every pair of the class's submissions (collusion).

``--against DIR`` times DIR's checkout (its own ``.venv``, e.g. main's) the same way,
alternately with this one, run by run: a before/after table (after each switch of checkout one
untimed run rebuilds the editions the other checkout's grader pruned). ``--profile`` grades the one
notebook and the class in-process with every phase timed (where the time goes): the
grader's imports, the wait for the zygote, each sandbox's start (fork and confinement,
the notebook's top level), the graded calls, the judges, the hidden cases, the clean-up.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jupytext

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_course import CLI, ENV, PY, REPO, make_class  # noqa: E402  the course bench's class, CLI and secret


def _subreaper() -> None:
    """Adopt orphans: the zygote a grader leaves (before issue 19 it was never reaped) is then
    this process's to reap, and its CPU, with its sandboxes', counts here."""
    ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER


def _reap_all() -> None:
    while True:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


def timed(cmd, cwd=REPO) -> tuple:
    """(wall seconds until the command exits, CPU seconds of it and of everything it started)."""
    import resource

    _reap_all()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=cwd, env=ENV)
    wall = time.monotonic() - t0
    _reap_all()  # the zygote (and what it reaped) once it has seen the grader go
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)

HANGING = '''def occupancy_measure(mdp, policy):
    pi = irl_lab.as_stochastic_policy(mdp, policy)
    d = mdp.initial.copy()
    while True:  # forgot the stopping rule
        d = mdp.initial + mdp.gamma * (mdp.policy_transitions(pi).T @ d)
'''


def add_hanging_student(root: Path) -> None:
    md = (REPO / "solutions" / "02_policy_value.solution.md").read_text()
    md = re.sub(r"def occupancy_measure\(mdp, policy\):\n.*?### END SOLUTION\n", lambda m: HANGING, md, count=1, flags=re.S)
    d = root / "class" / "zz_hanging"
    d.mkdir(parents=True)
    src = root / "_src" / "hanging.md"
    src.write_text(md)
    jupytext.write(jupytext.read(src), d / "02_policy_value.ipynb", fmt="ipynb")


_PARTS = r'''
import sys, time
from pathlib import Path
t = time.perf_counter()
from irl_lab.grading import runner, similarity, intake
from irl_lab.grading import exercises as X
from irl_lab.grading.edition import edition_for
from irl_lab.grading.sandbox.grader import zygote
t_import = time.perf_counter() - t
t = time.perf_counter(); z = zygote(); t_zygote = time.perf_counter() - t
t = time.perf_counter()
exs = [X.exercise(n) for n in ("02_policy_value", "05_max_margin_irl")]
eds = []
for ex in exs:
    for gf in ex.functions:
        eds.append(edition_for(ex, gf))
t_editions = time.perf_counter() - t
klass = Path(sys.argv[1])
nbs = intake.find_submissions([klass])
t = time.perf_counter()
try:  # the zygote's imports for this class (issue 19: only what its notebooks and editions import)
    from irl_lab.grading.sandbox.grader import modules_needed
    need = set()
    for ed in eds:
        need |= set(modules_needed((), ed.path))
    for p in nbs:
        need |= set(modules_needed([c.source for c in intake.load_cells(p)[0]]))
    z.preload(sorted(need))
except ImportError:  # before issue 19 the zygote imported all of it at its start
    pass
t_preload = time.perf_counter() - t
t = time.perf_counter()
n_cases = 0
for ex in exs:
    for gf in ex.functions:
        for chk in gf.checks:
            n_cases += len(X.hidden_cases(ex.name, gf.name, chk.title, b"bench", submission="0" * 64))
t_cases = time.perf_counter() - t
ids = intake.identify([klass], nbs, list(X.exercises()))
t = time.perf_counter()
subs = []
for p, (who, key) in zip(nbs, ids):
    cells, meta = intake.load_cells(p)
    subs.append((who, key, intake.guess_exercise(p, meta), cells))
common = {ex.name: similarity.common_streams(ex) for ex in exs}
pairs = similarity.collusion(subs, common)
t_coll = time.perf_counter() - t
print(t_import, t_zygote, t_editions, t_cases, n_cases, t_coll, len(pairs), len(nbs), t_preload)
'''


_PROFILE = r"""
import collections, os, sys, threading, time
T0 = time.perf_counter()
acc = collections.defaultdict(float)
cnt = collections.Counter()
lock = threading.Lock()


def add(label, dt):
    with lock:
        acc[label] += dt
        cnt[label] += 1


def wrap(obj, name, label):
    f = getattr(obj, name, None)
    if f is None:
        return

    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            add(label, time.perf_counter() - t)
    setattr(obj, name, g)


t = time.perf_counter()
from irl_lab.grading import runner, intake
from irl_lab.grading import exercises as X
from irl_lab.grading.sandbox import grader as G
add("importing the grader (irl_lab, numpy, scipy)", time.perf_counter() - t)
ready = []
_zinit = G.Zygote.__init__


def zinit(self, *a, **k):
    _zinit(self, *a, **k)
    ready.append(time.perf_counter())
G.Zygote.__init__ = zinit
wrap(runner, "edition_for", "editions (kept on disk; the registry's closure each process)")
wrap(X, "hidden_cases", "hidden cases (generated here, per check and submission)")
wrap(G.Zygote, "spawn", "spawn requests (the zygote's fork, and its imports on demand)")
wrap(G.Session, "call", "graded calls (sandbox round trips, upstream answers)")
wrap(G.Session, "close", "closing sandboxes (exit, sweep, clean-up)")
wrap(runner, "copied_from_reference", "copy-of-the-reference check")
_start = G.Session.start


def start(self):
    self._bench_t = [time.perf_counter()]
    try:
        return _start(self)
    finally:
        add("sandbox start (all of it)", time.perf_counter() - self._bench_t[0])
G.Session.start = start
_recv = G.Session._recv


def recv(self, deadline, phase):
    h = _recv(self, deadline, phase)
    kind = h[0].get("kind")
    ts = getattr(self, "_bench_t", None)
    if ts is not None and kind in ("confined", "ready"):
        now = time.perf_counter()
        add("sandbox: to confined (spawn, fork, namespaces, Landlock, edition import)" if kind == "confined"
            else "sandbox: the notebook's top level", now - ts[-1])
        ts.append(now)
    return h
G.Session._recv = recv
_rc = runner._run_cases


def rc(session, gf, cases, cellmap):
    import dataclasses
    j0 = gf.judge

    def judge(case, value):
        t = time.perf_counter()
        try:
            return j0(case, value)
        finally:
            add("judging (references computed here)", time.perf_counter() - t)
    return _rc(session, dataclasses.replace(gf, judge=judge), cases, cellmap)
runner._run_cases = rc
paths = intake.find_submissions([sys.argv[1]])
t = time.perf_counter()
runner.grade_paths(paths, secret=b"bench-secret-0123456789abcdef", jobs=int(sys.argv[2]))
acc["grading (grade_paths)"] = time.perf_counter() - t
cnt["grading (grade_paths)"] = 1
if ready:
    acc["zygote ready, from the process's start"] = ready[0] - T0
    cnt["zygote ready, from the process's start"] = 1
acc["total"] = time.perf_counter() - T0
cnt["total"] = 1
for k in acc:
    print(f"{k}\t{acc[k]:.3f}\t{cnt[k]}")
"""


def profile(path: Path, jobs: int, py: str = PY, cwd: Path = REPO) -> dict:
    """{phase: (seconds summed over threads, count)} of one in-process grading of ``path``."""
    out = subprocess.run([py, "-c", _PROFILE, str(path), str(jobs)], check=True, capture_output=True, text=True,
                         cwd=cwd, env=ENV).stdout
    rows = {}
    for line in out.splitlines():
        k, v, n = line.split("\t")
        rows[k] = (float(v), int(n))
    return rows


def parts(klass: Path, py: str = PY, cwd: Path = REPO) -> list:
    out = subprocess.run([py, "-c", _PARTS, str(klass)], check=True, capture_output=True, text=True, cwd=cwd,
                         env=ENV).stdout.split()
    return [float(x) for x in out]


def _stats(xs) -> str:
    return f"{statistics.median(xs):.1f} s | {max(xs):.1f} s"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--students", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--against", type=Path, default=None,
                    help="another checkout with its own .venv (e.g. /work/main), timed alternately with this one")
    ap.add_argument("--no-hanging", action="store_true", help="skip the class + 1 hanging student (slow)")
    ap.add_argument("--profile", action="store_true", help="also time every phase, in-process (where the time goes)")
    args = ap.parse_args()
    _subreaper()
    load0 = os.getloadavg()[0]
    loads = [load0]
    checkouts = [("this checkout", PY, REPO)]
    if args.against is not None:
        other = args.against.resolve()
        checkouts.insert(0, (f"{other}", str(other / ".venv" / "bin" / "python"), other))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        os.chmod(root, 0o755)  # the sandbox users must reach the notebooks
        make_class(root, args.students)
        one = root / "class" / "student01" / "02_policy_value.ipynb"
        n_nb = sum(1 for _ in (root / "class").rglob("*.ipynb"))

        def cli(py):
            return [py, "-m", "irl_lab.grading", "grade"]

        def cls(py):
            return cli(py) + [str(root / "class"), "--jobs", str(args.jobs), "--csv", str(root / "gb.csv"),
                              "--feedback", str(root / "fb"), "--quiet"]
        rows = [("one notebook (02_policy_value solution), cold start", lambda py: cli(py) + [str(one)]),
                (f"class of {args.students} x 2 exercises ({n_nb} notebooks), --jobs {args.jobs}", cls)]
        results = {(what, name): [] for what, _ in rows for name, _, _ in checkouts}
        last = [None]

        def switch_to(name, py, cwd):
            # A grader keeps the editions of its own library version and prunes the others'
            # (edition.py): the first run after the other checkout's would time a rebuild of all
            # editions, which no grading after the first pays. One untimed run rebuilds them.
            if last[0] is not None and last[0] != name:
                timed(cli(py) + [str(one), "--quiet"], cwd)
            last[0] = name

        for what, make in rows:
            for i in range(args.repeat):  # alternately, the order swapped every run
                order = checkouts if i % 2 == 0 else checkouts[::-1]
                for name, py, cwd in order:
                    switch_to(name, py, cwd)
                    results[(what, name)].append(timed(make(py), cwd))
                loads.append(os.getloadavg()[0])
        p = {}
        for name, py, cwd in checkouts:
            switch_to(name, py, cwd)
            p[name] = [parts(root / "class", py, cwd) for _ in range(args.repeat)]
        prof = {}
        if args.profile:
            for name, py, cwd in checkouts:
                switch_to(name, py, cwd)
                prof[name] = (profile(one, 1, py, cwd), profile(root / "class", args.jobs, py, cwd))
        hang = {}
        if not args.no_hanging:
            add_hanging_student(root)
            for name, py, cwd in checkouts:
                switch_to(name, py, cwd)
                hang[name] = [timed(cls(py), cwd) for _ in range(args.repeat)]
    print("| what | checkout | wall median | wall worst | CPU median | CPU worst |\n|---|---|---|---|---|---|")
    for what, _ in rows:
        for name, _, _ in checkouts:
            r = results[(what, name)]
            print(f"| {what} | {name} | {_stats([w for w, _ in r])} | {_stats([c for _, c in r])} |")
    for name, r in hang.items():
        print(f"| the same class + 1 student with a hanging example call ({n_nb + 1} notebooks) | {name} | "
              f"{_stats([w for w, _ in r])} | {_stats([c for _, c in r])} |")
    names = ["importing the grader (irl_lab, numpy, scipy)", "starting the zygote (its own imports)",
             "building the 8 editions (kept in /run/irl_lab_editions_sealed)", "generating the hidden cases",
             None, "collusion: every pair of the class's submissions", None, None,
             "the zygote's imports on demand for this class (cvxpy, matplotlib, ...)"]
    for name, q in p.items():
        print(f"\n| part of a cold start (fresh process), {name} | median | worst |\n|---|---|---|")
        for k, label in enumerate(names):
            if label:
                col = [x[k] for x in q]
                extra = f" ({int(q[0][4])} cases)" if k == 3 else (f" ({int(q[0][6])} pairs over {int(q[0][7])} "
                                                                     "notebooks)" if k == 5 else "")
                print(f"| {label}{extra} | {statistics.median(col):.2f} s | {max(col):.2f} s |")
    for name, (p1, pc) in prof.items():
        print(f"\n| where the time goes, {name} (in-process, one run; seconds summed over threads) | "
              f"one notebook | class, --jobs {args.jobs} |\n|---|---|---|")
        for k in dict.fromkeys(list(p1) + list(pc)):
            a, b = p1.get(k, (0.0, 0)), pc.get(k, (0.0, 0))
            print(f"| {k} | {a[0]:.2f} s ({a[1]}) | {b[0]:.2f} s ({b[1]}) |")
    print(f"\n{args.repeat} runs each, alternately; {os.cpu_count()} CPUs, load average {load0:.1f} at the start, "
          f"{min(loads):.1f}-{max(loads):.1f} between rows, {os.getloadavg()[0]:.1f} when done. CPU: the grader's, "
          "its zygote's and every sandbox's (this process reaps them all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
