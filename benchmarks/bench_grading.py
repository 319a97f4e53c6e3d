"""Grading a class, timed with the real command line, and where the time goes (issue 16, issue 19 item 4).

    nice -n 10 .venv/bin/python benchmarks/bench_grading.py [--students 30] [--jobs 2] [--repeat 3]

Prints Markdown tables (median and worst of ``--repeat`` runs) of:

* ``grade`` on one notebook (the 02_policy_value solution, a fresh process: a cold start);
* ``grade`` on a class folder of N students x 2 exercises (bench_course.py's class:
  02_policy_value and 05_max_margin_irl, every third occupancy measure transposed,
  every fifth student only the first exercise) with ``--jobs``, ``--csv`` and ``--feedback``;
* the same class plus one student whose occupancy measure never returns, called by a
  top-level example cell (issue 16 item 5), with the default limits: what one hanging
  student costs the class;

and the parts of a cold start, each in a fresh process: importing the grader, starting
the sandbox's zygote, building the editions, generating the hidden cases, and comparing
every pair of the class's submissions (collusion).
"""
from __future__ import annotations

import argparse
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
from bench_course import CLI, ENV, PY, REPO, make_class, timed  # noqa: E402,F401  the course bench's class and clock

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
t = time.perf_counter(); zygote(); t_zygote = time.perf_counter() - t
t = time.perf_counter()
exs = [X.exercise(n) for n in ("02_policy_value", "05_max_margin_irl")]
for ex in exs:
    for gf in ex.functions:
        edition_for(ex, gf)
t_editions = time.perf_counter() - t
t = time.perf_counter()
n_cases = 0
for ex in exs:
    for gf in ex.functions:
        for chk in gf.checks:
            n_cases += len(X.hidden_cases(ex.name, gf.name, chk.title, b"bench", submission="0" * 64))
t_cases = time.perf_counter() - t
klass = Path(sys.argv[1])
nbs = intake.find_submissions([klass])
ids = intake.identify([klass], nbs, list(X.exercises()))
t = time.perf_counter()
subs = []
for p, (who, key) in zip(nbs, ids):
    cells, meta = intake.load_cells(p)
    subs.append((who, key, intake.guess_exercise(p, meta), cells))
common = {ex.name: similarity.common_streams(ex) for ex in exs}
pairs = similarity.collusion(subs, common)
t_coll = time.perf_counter() - t
print(t_import, t_zygote, t_editions, t_cases, n_cases, t_coll, len(pairs), len(nbs))
'''


def parts(klass: Path) -> list:
    out = subprocess.run([PY, "-c", _PARTS, str(klass)], check=True, capture_output=True, text=True, cwd=REPO,
                         env=ENV).stdout.split()
    return [float(x) for x in out]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--students", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        os.chmod(root, 0o755)  # the sandbox users must reach the notebooks
        make_class(root, args.students)
        one = root / "class" / "student01" / "02_policy_value.ipynb"
        rows.append(("one notebook (02_policy_value solution), cold start",
                     [timed(CLI + [str(one)]) for _ in range(args.repeat)]))
        n_nb = sum(1 for _ in (root / "class").rglob("*.ipynb"))
        cls = CLI + [str(root / "class"), "--jobs", str(args.jobs), "--csv", str(root / "gb.csv"),
                     "--feedback", str(root / "fb"), "--quiet"]
        rows.append((f"class of {args.students} x 2 exercises ({n_nb} notebooks), --jobs {args.jobs}",
                     [timed(cls) for _ in range(args.repeat)]))
        p = [parts(root / "class") for _ in range(args.repeat)]
        add_hanging_student(root)
        rows.append((f"the same class + 1 student with a hanging example call ({n_nb + 1} notebooks)",
                     [timed(cls) for _ in range(args.repeat)]))
    print("| what | median | worst |\n|---|---|---|")
    for what, ts in rows:
        print(f"| {what} | {statistics.median(ts):.1f} s | {max(ts):.1f} s |")
    cost = [b - a for a, b in zip(rows[1][1], rows[2][1])]
    print(f"| what one hanging student costs (difference, run by run) | {statistics.median(cost):.1f} s | "
          f"{max(cost):.1f} s |")
    names = ["importing the grader (irl_lab, numpy, scipy, cvxpy)", "starting the zygote (its own imports)",
             "building the 8 editions (cached in /run/irl_lab_editions_sealed)", "generating the hidden cases",
             None, "collusion: every pair of the class's submissions", None, None]
    print("\n| part of a cold start (fresh process) | median | worst |\n|---|---|---|")
    for k, name in enumerate(names):
        if name:
            col = [x[k] for x in p]
            extra = f" ({int(p[0][4])} cases)" if k == 3 else (f" ({int(p[0][6])} pairs over {int(p[0][7])} "
                                                                 "notebooks)" if k == 5 else "")
            print(f"| {name}{extra} | {statistics.median(col):.2f} s | {max(col):.2f} s |")
    print(f"\n{args.repeat} runs each; {os.cpu_count()} CPUs, load average {load0:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} when done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
