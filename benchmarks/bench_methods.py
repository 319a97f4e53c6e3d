"""Timing of the methods beyond the lecture: MaxEnt IRL at 128 x 128, LPAL at 64 x 64.

1. MaxEnt (``irl_lab.maxent_irl``) on the Abbeel & Ng world, 128 x 128, 64
   features, gamma = 0.99, to ||mu(pi_theta) - mu_E||_2 <= 1e-4 (normalised
   units), over several random worlds. Two experts:
   * "soft": mu_E of the soft-optimal policy of 100 theta* (temperature 1),
     a point inside the achievable set, where the dual has a maximiser;
   * "optimal": mu_E of the optimal deterministic policy, on the boundary of
     the achievable set, where the dual's supremum is approached only as
     ||theta|| -> infinity (the soft policy must become deterministic).
   Soft planning is timed separately: one cold Newton solve, and the total
   planning time inside MaxEnt.
2. LPAL (``irl_lab.lpal``) at 64 x 64 (64 features): LP size, HiGHS time for
   the interior point and dual simplex, v*, and the exact evaluation of the
   returned policy.

Usage::

    python benchmarks/bench_methods.py [--seeds 3] [--skip-lpal] [--skip-maxent]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

import irl_lab
from irl_lab.planning import PolicyEvaluator
from irl_lab.worlds import abbeel_ng


def bench_maxent(seeds, optimal_seeds, size=128, macro=16, max_iter=150):
    print(f"## MaxEnt IRL, Abbeel & Ng {size}x{size}, {(size // macro) ** 2} features, gamma 0.99, tol 1e-4")
    print("| seed | expert | cold soft VI (s) | Newton steps | MaxEnt wall (s) | MaxEnt CPU (s) | of which planning (s) "
          "| L-BFGS iters | evaluations | LUs | final gap | stop | ||theta|| |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    out = []
    for seed in seeds:
        w = abbeel_ng(size, macro, rng=np.random.default_rng(seed))
        mdp = w.mdp
        t0 = time.perf_counter()
        sol = irl_lab.soft_value_iteration(mdp, theta=100 * w.theta)
        t_sv = time.perf_counter() - t0
        experts = {
            "soft": irl_lab.feature_expectations(mdp, sol.policy, normalize=True),
            "optimal": irl_lab.feature_expectations(mdp, irl_lab.optimal_policy(mdp, theta=w.theta), normalize=True),
        }
        for name, mu_e in experts.items():
            if name == "optimal" and seed not in optimal_seeds:
                continue
            n_lu = [0]
            orig = PolicyEvaluator.__init__

            def counted(self, *a, **k):
                n_lu[0] += 1
                orig(self, *a, **k)

            PolicyEvaluator.__init__ = counted
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                res = irl_lab.maxent_irl(mdp, mu_e, tol=1e-4, max_iter=max_iter, normalize=True)
            finally:
                PolicyEvaluator.__init__ = orig
            total, cpu = time.perf_counter() - t0, time.process_time() - c0
            print(f"| {seed} | {name} | {t_sv:.2f} | {sol.n_iter} | {total:.1f} | {cpu:.1f} | {res.planning_time:.1f} | "
                  f"{res.n_iter - 1} | {res.n_evaluations} | {n_lu[0]} | {res.gap[-1]:.2e} | {res.stop_reason} | "
                  f"{np.linalg.norm(res.theta):.3g} |", flush=True)
            out.append((seed, name, total, cpu))
    for name in ("soft", "optimal"):
        ts = [t for _, n, t, _ in out if n == name]
        cs = [c for _, n, _, c in out if n == name]
        if ts:
            print(f"{name}: wall median {np.median(ts):.1f} s, worst {max(ts):.1f} s; CPU median "
                  f"{np.median(cs):.1f} s, worst {max(cs):.1f} s over {len(ts)} worlds")
    return out


def bench_lpal(seeds, size=64, macro=8):
    print(f"\n## LPAL, Abbeel & Ng {size}x{size}, {(size // macro) ** 2} features, gamma 0.99 (HiGHS via scipy.optimize.linprog)")
    print("| seed | HiGHS method | variables | equalities | inequalities | nnz | solve (s) | v* | min_i (mu(pi) - mu_E)_i exact |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seed in seeds:
        w = abbeel_ng(size, macro, rng=np.random.default_rng(seed))
        mdp = w.mdp
        mu_e = irl_lab.feature_expectations(mdp, irl_lab.optimal_policy(mdp, theta=w.theta), normalize=True)
        for meth in ("highs-ipm", "highs-ds"):
            r = irl_lab.lpal(mdp, mu_e, highs_method=meth, normalize=True)
            z = r.lp_size
            print(f"| {seed} | {meth} | {z['n_variables']} | {z['n_equalities']} | {z['n_inequalities']} | {z['nnz']} | "
                  f"{r.solve_time:.1f} | {r.value:.2e} | {np.min(r.mu - mu_e):.2e} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--optimal-seeds", type=int, default=1, help="worlds for the (slow, ill-posed) optimal expert")
    ap.add_argument("--lpal-seeds", type=int, default=2)
    ap.add_argument("--skip-maxent", action="store_true")
    ap.add_argument("--skip-lpal", action="store_true")
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()}")
    if not args.skip_maxent:
        bench_maxent(range(args.seeds), range(args.optimal_seeds))
    if not args.skip_lpal:
        bench_lpal(range(args.lpal_seeds))
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
