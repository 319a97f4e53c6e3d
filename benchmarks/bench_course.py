"""The course end to end, timed with the real commands (issue 12).

    .venv/bin/python benchmarks/bench_course.py [--students 30] [--jobs 2] [--repeat 3]

Prints a Markdown table with the median and worst of ``--repeat`` runs of:

* ``make lab`` until JupyterLab answers on its port (``/api/status``);
* ``grade`` on one notebook (the 02_policy_value solution, a fresh process);
* ``grade`` on a class folder of N students x 2 exercises (02_policy_value and
  05_max_margin_irl; every third student submits a wrong occupancy measure,
  every fifth only the first exercise) with ``--jobs``, ``--csv`` and ``--feedback``.
"""
from __future__ import annotations

import argparse
import os
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import jupytext

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
CLI = [PY, "-m", "irl_lab.grading", "grade"]
# Grading refuses to run without a secret: a fresh one per run, as an instructor's would be.
ENV = dict(os.environ, IRL_LAB_GRADING_SECRET=secrets.token_hex(16))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def time_make_lab() -> float:
    port = _free_port()
    env = dict(os.environ, JUPYTER_CONFIG_DIR=tempfile.mkdtemp(), JUPYTER_RUNTIME_DIR=tempfile.mkdtemp())
    t0 = time.monotonic()
    proc = subprocess.Popen(["make", "--no-print-directory", "lab", f"LAB_PORT={port}",
                             "LAB_ARGS=--no-browser --IdentityProvider.token=bench"],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status?token=bench", timeout=1).read()
                return time.monotonic() - t0
            except OSError:
                if proc.poll() is not None:
                    raise RuntimeError("make lab exited before the server answered")
                if time.monotonic() - t0 > 120:
                    raise RuntimeError("make lab: no answer within 120 s")
                time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)  # the process group of this make lab only
        proc.wait(timeout=30)


def _nb(src: Path, dest: Path) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    jupytext.write(jupytext.read(src), dest, fmt="ipynb")


def make_class(root: Path, n: int) -> None:
    tmp = root / "_src"
    good2, good5 = tmp / "02.ipynb", tmp / "05.ipynb"
    wrong2 = tmp / "02w.ipynb"
    _nb(REPO / "solutions" / "02_policy_value.solution.md", good2)
    _nb(REPO / "solutions" / "05_max_margin_irl.solution.md", good5)
    _nb(REPO / "tests" / "grading" / "submissions" / "wrong" / "occ_transposed.py", wrong2)
    for i in range(n):
        d = root / "class" / f"student{i:02d}"
        d.mkdir(parents=True)
        (d / "02_policy_value.ipynb").write_bytes((wrong2 if i % 3 == 0 else good2).read_bytes())
        if i % 5 != 4:
            (d / "05_max_margin_irl.ipynb").write_bytes(good5.read_bytes())


def timed(cmd) -> float:
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO, env=ENV)
    return time.monotonic() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--students", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rows = []
    lab = [time_make_lab() for _ in range(args.repeat)]
    rows.append(("`make lab` to a running server", lab))
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        os.chmod(root, 0o755)  # the sandbox users must reach the notebooks
        make_class(root, args.students)
        one = root / "class" / "student01" / "02_policy_value.ipynb"
        rows.append(("one notebook graded (02_policy_value solution)",
                     [timed(CLI + [str(one)]) for _ in range(args.repeat)]))
        n_nb = sum(1 for _ in (root / "class").rglob("*.ipynb"))
        cls = CLI + [str(root / "class"), "--jobs", str(args.jobs), "--csv", str(root / "gb.csv"),
                     "--feedback", str(root / "fb")]
        rows.append((f"class of {args.students} students x 2 exercises ({n_nb} notebooks), --jobs {args.jobs}",
                     [timed(cls) for _ in range(args.repeat)]))
    print("| what | median | worst |\n|---|---|---|")
    for what, ts in rows:
        print(f"| {what} | {statistics.median(ts):.1f} s | {max(ts):.1f} s |")
    print(f"\n{args.repeat} runs each; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} when done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
