"""The full bake-off: every method of the course over many random worlds, with confidence intervals.

``irl_lab.bakeoff`` runs each method on m expert trajectories and scores it
by its value under the true reward as a fraction of the expert's (exact
evaluation), plus its value on held-out terrain maps when it learns a
reward, plus wall time. The book's chapter "After max-margin" reads the
committed output of this script (``book/data/bakeoff.json``) and plots it;
``tests/test_bakeoff_data.py`` recomputes a few of its cells with the
library and checks the chapter's ranking sentences against it.

Every cell (world family, world index ``w``, m) is reproducible on its own
(``irl_lab.comparison.bakeoff_cell``, ``bakeoff_world``):

* ``abbeel_ng``: ``abbeel_ng(32, 8, rng=default_rng([1, w]))`` (16 macrocell
  features), slip 0.3, gamma 0.99, uniform p0, m = 1, 5, 50;
* ``terrain``: ``terrain(32, 32, rng=default_rng([2, w]), slip=0.2)``, with
  ``--held-out`` (3) held-out maps ``terrain(32, 32, rng=default_rng([3, w, j]), slip=0.2)``, m = 1, 5, 50;
* ``abbeel_ng_64``: ``abbeel_ng(64, 16, rng=default_rng([4, w]))`` (16
  features, 4096 states) for the methods in ``SCALING_METHODS``, m = 5;
* the demonstrations and interactive rollouts draw from
  ``default_rng([seed, family id, w, m])``.

One random world per repeat, so the interval of a cell covers the spread over
worlds as well as over demonstrations. Cells run in ``--jobs`` worker
processes (one BLAS thread each) and are appended to ``<out>/bakeoff_cells.jsonl``
as they finish, so an interrupted run resumes where it stopped.

Usage::

    nice -n 10 python benchmarks/bakeoff.py --out book/data            # the book's data (~1 h, 2 cores)
    python benchmarks/bakeoff.py --worlds 2 --ms 1 5 --families abbeel_ng --out /tmp/b  # quick
    python benchmarks/bakeoff.py --out book/data --collect             # only rebuild the JSON/CSV

Outputs in ``--out``: ``bakeoff.json`` (every row, plus the settings),
``bakeoff_summary.csv`` (mean and 95% t-interval per family, method, m, key),
``bakeoff_cells.jsonl`` (the raw cells, for resuming).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

# One BLAS/OpenMP thread per worker: the machine has two cores and ``--jobs`` workers.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


import irl_lab  # noqa: E402

from irl_lab.comparison import BAKEOFF_FAMILIES as FAMILIES, SCALING_METHODS, bakeoff_cell  # noqa: E402


def _job(args):
    family, w, m, seed, held_out = args
    t0 = time.perf_counter()
    rows = bakeoff_cell(family, w, m, seed=seed, held_out=held_out)
    return {"family": family, "world": w, "m": m, "rows": rows, "cell_seconds": time.perf_counter() - t0,
            "load": os.getloadavg()[0]}


def _read_cells(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def collect(out: Path, settings: dict) -> None:
    """Write ``bakeoff.json`` and ``bakeoff_summary.csv`` from the cells run so far."""
    cells = _read_cells(out / "bakeoff_cells.jsonl")
    rows = [r for c in cells for r in c["rows"]]
    rows.sort(key=lambda r: (list(FAMILIES).index(r["family"]), r["m"], r["world"], irl_lab.METHODS.index(r["method"])))
    data = {"settings": settings, "rows": rows}
    (out / "bakeoff.json").write_text(json.dumps(data, indent=0, allow_nan=True) + "\n")
    results = irl_lab.comparison.bakeoff_results_from_rows(rows)
    with open(out / "bakeoff_summary.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["family", "method", "m", "key", "n", "mean", "lo95", "hi95"])
        for family, res in results.items():
            for key in ("fraction", "transfer", "seconds"):
                iv = res.interval(key=key)
                for meth in res.methods:
                    for i, m in enumerate(res.ms):
                        mean, lo, hi, n = (iv[meth][j][i] for j in range(4))
                        if n:
                            wr.writerow([family, meth, m, key, int(n), f"{mean:.6g}", f"{lo:.6g}", f"{hi:.6g}"])
    for family, res in results.items():
        print(f"### {family}\n\n{res.table()}\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--worlds", type=int, default=20, help="random worlds per cell")
    ap.add_argument("--ms", type=int, nargs="+", default=None, help="override every family's ms")
    ap.add_argument("--held-out", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--collect", action="store_true", help="only rebuild bakeoff.json/csv from the cells")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"worlds": args.worlds, "held_out": args.held_out, "seed": args.seed,
                "ms": {f: list(args.ms or FAMILIES[f][1]) for f in args.families},
                "scaling_methods": list(SCALING_METHODS)}
    if not args.collect:
        done = {(c["family"], c["world"], c["m"]) for c in _read_cells(out / "bakeoff_cells.jsonl")}
        # World-major order: a run stopped early still has whole worlds.
        todo = [(f, w, m, args.seed, args.held_out) for w in range(args.worlds) for f in args.families
                for m in (args.ms or FAMILIES[f][1]) if (f, w, m) not in done]
        print(f"{len(todo)} cells to run ({len(done)} done) with {args.jobs} workers", flush=True)
        t0 = time.perf_counter()
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(args.jobs) as pool, open(out / "bakeoff_cells.jsonl", "a") as fh:
            for k, cell in enumerate(pool.imap_unordered(_job, todo), 1):
                fh.write(json.dumps(cell, allow_nan=True) + "\n")
                fh.flush()
                print(f"[{k}/{len(todo)}] {cell['family']} w={cell['world']} m={cell['m']}: "
                      f"{cell['cell_seconds']:.0f} s (load {cell['load']:.1f}), total "
                      f"{time.perf_counter() - t0:.0f} s", flush=True)
    collect(out, settings)


if __name__ == "__main__":
    main()
