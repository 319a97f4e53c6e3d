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
    python benchmarks/bench_methods.py --maxent-sizes 64 128 --seeds 3 [--horizon 100] \
        [--python ../main/.venv/bin/python .venv/bin/python]    # before / after, alternately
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
        w = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(seed))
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
                  f"{res.n_iter - 1} | {res.n_evaluations} | {n_lu[0]} | {_final_gap(res):.2e} | {res.stop_reason} | "
                  f"{np.linalg.norm(res.theta):.3g} |", flush=True)
            out.append((seed, name, total, cpu))
    for name in ("soft", "optimal"):
        ts = [t for _, n, t, _ in out if n == name]
        cs = [c for _, n, _, c in out if n == name]
        if ts:
            print(f"{name}: wall median {np.median(ts):.1f} s, worst {max(ts):.1f} s; CPU median "
                  f"{np.median(cs):.1f} s, worst {max(cs):.1f} s over {len(ts)} worlds")
    return out


def _final_gap(res) -> float:
    """The final gap: a float, or the last entry of the history list of older versions (the "before" runs)."""
    return float(res.gap[-1] if isinstance(res.gap, (list, tuple, np.ndarray)) else res.gap)


def maxent_one(size: int, seed: int, horizon: int) -> dict:
    """One MaxEnt run on the peers' problem: ``abbeel_ng(size, size/8)`` (slip 0.3, 64 macrocells),
    mu_E of the soft-optimal policy of 100 theta* (exact), tol 1e-4 in normalised units; ``horizon``
    > 0: the finite-horizon variant (discount gamma), its expert the finite-horizon soft policy."""
    import resource
    import sys

    from irl_lab import planning

    w = abbeel_ng(size=size, macro=max(size // 8, 1), rng=np.random.default_rng(seed))
    mdp = w.mdp
    if horizon:
        sol = irl_lab.soft_value_iteration_finite(mdp, horizon, theta=100 * w.theta)
        mass = (1 - mdp.gamma ** horizon) / (1 - mdp.gamma)
        mu_e = sol.feature_expectations(mdp) / mass
    else:
        sol = irl_lab.soft_value_iteration(mdp, theta=100 * w.theta)
        mu_e = irl_lab.feature_expectations(mdp, sol.policy, normalize=True)
    # Count factorisations where they happen, whatever the library version.
    n_lu = [0]
    orig = planning.PolicyEvaluator._factorize

    def counted(self, *a, **k):
        n_lu[0] += 1
        return orig(self, *a, **k)

    planning.PolicyEvaluator._factorize = counted
    t0, c0 = time.perf_counter(), time.process_time()
    res = irl_lab.maxent_irl(mdp, mu_e, tol=1e-4, max_iter=500, normalize=True, horizon=horizon or None)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    gap = _final_gap(res)
    return {"size": size, "seed": seed, "horizon": horizon, "wall_s": wall, "cpu_s": cpu,
            "evaluations": res.n_evaluations, "lus": n_lu[0], "gap": float(gap), "stop": res.stop_reason,
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "python": sys.executable}


def bench_maxent_compare(sizes, seeds, horizon, pythons):
    """MaxEnt over seeds, each (size, seed) in a fresh process, the interpreters alternately."""
    import json
    import subprocess
    import sys

    pythons = pythons or [sys.executable]
    label = f"finite horizon H = {horizon}" if horizon else "discounted, gamma 0.99"
    print(f"\n## MaxEnt IRL ({label}), abbeel_ng(N, N/8), soft expert (100 theta*), tol 1e-4 normalised")
    print("| interpreter | grid | seeds | wall s: median / worst | CPU s: median / worst | dual evaluations: median | "
          "LU factorisations: median | max final gap | peak RSS MiB | load before / after |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        recs = {py: [] for py in pythons}
        lb = os.getloadavg()[0]
        for seed in seeds:
            for py in pythons:
                out = subprocess.run([py, __file__, "--child-maxent", str(n), str(seed), str(horizon)],
                                     check=True, capture_output=True, text=True).stdout
                recs[py].append(json.loads(out.strip().splitlines()[-1]))
        la = os.getloadavg()[0]
        for py in pythons:
            r = recs[py]
            wall, cpu = [x["wall_s"] for x in r], [x["cpu_s"] for x in r]
            print(f"| {py} | {n}x{n} | {len(r)} | {np.median(wall):.2f} / {max(wall):.2f} | {np.median(cpu):.2f} / {max(cpu):.2f} | "
                  f"{np.median([x['evaluations'] for x in r]):.0f} | {np.median([x['lus'] for x in r]):.0f} | "
                  f"{max(x['gap'] for x in r):.1e} | {max(x['peak_mib'] for x in r):.0f} | {lb:.1f} / {la:.1f} |", flush=True)


def bench_lpal(seeds, size=64, macro=8):
    print(f"\n## LPAL, Abbeel & Ng {size}x{size}, {(size // macro) ** 2} features, gamma 0.99 (HiGHS via scipy.optimize.linprog)")
    print("| seed | HiGHS method | variables | equalities | inequalities | nnz | solve (s) | v* | min_i (mu(pi) - mu_E)_i exact |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seed in seeds:
        w = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(seed))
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
    ap.add_argument("--maxent-sizes", type=int, nargs="+",
                    help="instead: MaxEnt on the peers' problem at these grid sides, --seeds seeds each, each run in a "
                         "fresh process (e.g. --maxent-sizes 64 128 256)")
    ap.add_argument("--horizon", type=int, default=0, help="with --maxent-sizes: the finite-horizon variant")
    ap.add_argument("--python", nargs="+", help="with --maxent-sizes: interpreters to compare, run alternately")
    ap.add_argument("--child-maxent", nargs=3, type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_maxent:
        import json

        print(json.dumps(maxent_one(*args.child_maxent)))
        return
    print(f"load average at start: {os.getloadavg()}")
    if args.maxent_sizes:
        bench_maxent_compare(args.maxent_sizes, range(args.seeds), args.horizon, args.python)
        print(f"load average at end: {os.getloadavg()}")
        return
    if not args.skip_maxent:
        bench_maxent(range(args.seeds), range(args.optimal_seeds))
    if not args.skip_lpal:
        bench_lpal(range(args.lpal_seeds))
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
