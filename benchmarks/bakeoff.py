"""The full bake-off: every method of the course on the Abbeel & Ng world and on terrain maps.

``irl_lab.bakeoff`` runs each method on m expert trajectories and scores it
by its value under the true reward as a fraction of the expert's (exact
evaluation), plus its value on held-out terrain maps when it learns a
reward, plus wall time. The book's chapter "After max-margin" runs a small
version at build time; this is the full one.

* Abbeel & Ng world: ``--size`` x ``--size`` (default 32, 16 features of 8 x 8
  macrocells), slip 0.3, gamma 0.99, uniform p0.
* Terrain: a ``--terrain`` x ``--terrain`` training map (default 32), slip 0.2,
  gamma 0.99, and ``--held-out`` held-out maps (default 4) for transfer.
* m in ``--ms`` (default 1 2 5 10 20 50), ``--repeats`` draws each (default 3),
  a fresh random world per repeat for Abbeel & Ng.

Usage::

    python benchmarks/bakeoff.py --out benchmarks/figures
    python benchmarks/bakeoff.py --ms 1 5 --repeats 1 --size 16 --terrain 16   # quick

Outputs in ``--out`` (default ``benchmarks/out``): ``bakeoff_abbeel_ng.png``,
``bakeoff_terrain.png``, ``bakeoff_table.md``, ``bakeoff_results.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import irl_lab
from irl_lab.worlds import abbeel_ng, terrain


def figures(results: dict, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name, res in results.items():
        keys = ("fraction", "transfer", "seconds") if name == "terrain" else ("fraction", "seconds")
        fig, axes = plt.subplots(1, len(keys), figsize=(5.2 * len(keys), 3.8), constrained_layout=True)
        for ax, key in zip(axes, keys):
            irl_lab.plot.plot_bakeoff(res, key, ax=ax, title=f"{name}: {key}")
            if ax is not axes[-1]:
                ax.get_legend().remove()
        fig.savefig(out / f"bakeoff_{name}.png", dpi=110)
        plt.close(fig)


def replot(out: Path) -> None:
    """Redraw the figures from ``bakeoff_results.json`` without rerunning anything."""
    raw = json.loads((out / "bakeoff_results.json").read_text())
    results = {name: irl_lab.BakeoffResult(d["rows"], tuple(irl_lab.METHODS), tuple(d["ms"]), float("nan"), name)
               for name, d in raw.items()}
    figures(results, out)


def run(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        return replot(out)
    rng = np.random.default_rng(args.seed)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    results = {}
    # Abbeel & Ng: one fresh world per repeat (the world's theta is random).
    rows = []
    for rep in range(args.repeats):
        w = abbeel_ng(args.size, args.macro, rng=np.random.default_rng(1000 + rep))
        r = irl_lab.bakeoff(w, args.ms, rng, repeats=1)
        for row in r.rows:
            row["repeat"] = rep
        rows += r.rows
        print(f"abbeel_ng repeat {rep} done at {time.perf_counter() - t0:.0f} s", flush=True)
    results["abbeel_ng"] = irl_lab.BakeoffResult(rows, r.methods, r.ms, float("nan"), w.name)
    maps = [terrain(args.terrain, args.terrain, rng=np.random.default_rng(i), slip=0.2) for i in range(args.held_out + 1)]
    results["terrain"] = irl_lab.bakeoff(maps[0], args.ms, rng, test_worlds=maps[1:], repeats=args.repeats)
    print(f"terrain done at {time.perf_counter() - t0:.0f} s", flush=True)
    total = time.perf_counter() - t0

    figures(results, out)
    lines = [f"Bake-off: Abbeel & Ng {args.size}x{args.size} ({(args.size // args.macro) ** 2} features, "
             f"{args.repeats} worlds) and terrain {args.terrain}x{args.terrain} ({args.held_out} held-out maps, "
             f"{args.repeats} draws); median over repeats; total {total:.0f} s; "
             f"load average {load0[0]:.1f} at start, {os.getloadavg()[0]:.1f} at end.", ""]
    for name, res in results.items():
        lines += [f"### {name}", "", res.table(), ""]
    (out / "bakeoff_table.md").write_text("\n".join(lines))
    (out / "bakeoff_results.json").write_text(json.dumps(
        {name: {"ms": list(res.ms), "rows": res.rows} for name, res in results.items()}, indent=1))
    print("\n".join(lines))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--macro", type=int, default=8)
    ap.add_argument("--terrain", type=int, default=32)
    ap.add_argument("--held-out", type=int, default=4)
    ap.add_argument("--ms", type=int, nargs="+", default=[1, 2, 5, 10, 20, 50])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--replot", action="store_true", help="only redraw the figures from --out's JSON")
    run(ap.parse_args())


if __name__ == "__main__":
    main()
