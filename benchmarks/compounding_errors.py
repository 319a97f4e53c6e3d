"""Compounding errors at a fixed per-step error: behaviour cloning against DAgger.

The fuller run behind Fig. 1.6 of the book (chapter 1 runs ten seeds and six
horizons at epsilon = 0.02). On the lane of chapter 1, for each per-step error
epsilon and horizon T, it prints the loss J_T(learner) - J_T(expert) of both
learners (mean and worst over the seeds; behaviour cloning's training is
deterministic, so its spread is zero) beside the bounds T^2 eps and u T eps.

    python benchmarks/compounding_errors.py [--seeds 50] [--eps 0.01,0.02,0.05]

A 30-seed run is recorded in benchmarks/figures/compounding_errors.md.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from irl_lab import worlds
from irl_lab.compounding import compounding_errors


def lane(cols: int):
    surface = np.full((3, cols), "field")
    surface[0, :] = "road"
    phi = np.stack([surface == "road", surface == "field"], axis=-1).astype(float)
    start = np.zeros((3, cols))
    start[0, 0] = 1.0
    world = worlds.gridworld(3, cols, features=phi, slip=0.0, initial=start, feature_names=("road", "field"),
                             cell_labels=surface, name="lane")
    return world.mdp, np.where(world.state_cell[:, 0] == 0, 1, 0), world.mdp.features[:, 1]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--eps", type=lambda s: [float(x) for x in s.split(",")], default=[0.01, 0.02, 0.05])
    p.add_argument("--horizons", type=lambda s: [int(x) for x in s.split(",")],
                   default=[5, 10, 20, 40, 80, 160, 320])
    args = p.parse_args(argv)
    mdp, expert, cost = lane(max(args.horizons) + 1)
    print("| eps | T | BC loss | T^2 eps | DAgger mean | DAgger worst | u T eps |")
    print("|---|---|---|---|---|---|---|")
    for eps in args.eps:
        t0 = time.perf_counter()
        res = compounding_errors(mdp, expert, cost, args.horizons, epsilon=eps, n_seeds=args.seeds,
                                 rng=np.random.default_rng(0), n_rounds=5, n_rollouts=10)
        for i, T in enumerate(res.horizons):
            print(f"| {eps:g} | {T} | {res.bc[i].mean():.3f} | {T * T * eps:.1f} | "
                  f"{res.dagger[i].mean():.3f} | {res.dagger[i].max():.3f} | {res.u * T * eps:.2f} |")
        print(f"<!-- eps = {eps:g}: {time.perf_counter() - t0:.1f} s for {args.seeds} seeds -->")


if __name__ == "__main__":
    main()
