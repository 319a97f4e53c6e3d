"""Planning plus exact feature expectations on Abbeel-Ng worlds of growing size, over many seeds.

For every grid size and seed: build ``abbeel_ng(size, macro, rng=default_rng(seed))``, then
time ``policy_iteration(mdp, theta=theta)`` followed by the exact
``feature_expectations(..., evaluator=result.evaluator)``. Each (size, seed) runs in a fresh
subprocess, so that its peak resident memory is its own. Prints, per size, the median and the
worst over the seeds of the wall-clock and the process CPU time (CPU time is less sensitive to
other jobs on a shared machine), the exact policy-evaluation count, the certificates
(Bellman residual of the returned policy, the bound on ``||mu - mu_exact||_1``) and the
peak RSS, with the ``uptime`` load average before and after; then the growth exponent of the
worst time from the smallest to the largest size.

    python benchmarks/bench_planning.py [--sizes 64 128 256 512] [--seeds 10] [--seeds-large 3]
    python benchmarks/bench_planning.py --sizes 512 --seed-list 1 2     # the issue's bad seeds
    python benchmarks/bench_planning.py --sizes 1024 --seeds-large 3    # a million states
    python benchmarks/bench_planning.py --sizes 64 128 --python ../main/.venv/bin/python .venv/bin/python
        # before / after: the interpreters (each importing its own checkout's irl_lab) alternate per seed
    python benchmarks/bench_planning.py --projection --sizes 64 --iterations 20
        # one iteration inside max_margin_irl(method="projection"), exact RL step: RL step + exact mu

The worlds keep the paper's 64 macrocells at every size (``macro = size / 8``) unless
``--macro`` is given (e.g. ``--macro 16``: 1,024 sparse macrocell features at 512^2);
gamma = 0.99, slip = 0.3. ``--json FILE`` appends every per-seed record to FILE.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time


def run_one(size: int, seed: int, macro: int, tol_rel: float) -> dict:
    import numpy as np

    import irl_lab
    from irl_lab.worlds import abbeel_ng

    t0 = time.perf_counter()
    world = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(seed))
    build = time.perf_counter() - t0
    mdp, theta = world.mdp, world.theta
    t0, c0 = time.perf_counter(), time.process_time()
    # tol_rel > 0: the stated tolerance tol = tol_rel max|r| / (1 - gamma) (else the default 1e-9 max|Q|).
    tol = tol_rel * float(np.max(np.abs(mdp.features @ theta))) / (1 - mdp.gamma) if tol_rel > 0 else None
    res = irl_lab.policy_iteration(mdp, theta=theta, tol=tol)
    t_plan, c_plan = time.perf_counter() - t0, time.process_time() - c0
    lu_before = res.evaluator.n_factorizations
    mu = irl_lab.feature_expectations(mdp, res.policy, evaluator=res.evaluator)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # Independent checks, outside the timed region: the Bellman residual of the returned values
    # (one backup) and the Bellman identity theta . mu = p0 . V*.
    R = np.broadcast_to((mdp.features @ theta)[:, None], (mdp.n_states, mdp.n_actions))
    Q = R + mdp.gamma * (mdp.P @ res.values).reshape(mdp.n_states, mdp.n_actions)
    bellman = float(np.max(np.abs(Q.max(axis=1) - res.values)))
    identity = abs(float(theta @ mu) - float(mdp.initial @ res.values))
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    ev = res.evaluator
    return {
        "size": size, "seed": seed, "macro": macro, "states": mdp.n_states, "features": mdp.n_features,
        "build_s": build, "plan_s": t_plan, "plan_cpu_s": c_plan, "wall_s": wall, "cpu_s": cpu,
        "exact_steps": res.n_iter, "evaluations": res.n_factorizations + ev.n_factorizations - lu_before,
        "base_solves": res.n_base_solves + ev.n_base_solves,
        "bellman_residual": bellman, "max_abs_V": float(np.max(np.abs(res.values))),
        "mu_tol": float(ev.occupancy_error_bound) * float(abs(mdp.features).max()),
        "value_error_bound": res.value_error_bound, "tol_rel": tol_rel, "identity_gap": identity, "peak_mib": peak_mib,
    }


def run_projection(size: int, seed: int, macro: int, n_iter: int) -> dict:
    """One IRL iteration inside ``max_margin_irl(method="projection")``, exact RL step: the RL step
    (warm-started from the previous policy and values) plus the exact mu, per iteration."""
    import numpy as np

    import irl_lab
    from irl_lab.worlds import abbeel_ng

    world = abbeel_ng(size=size, macro=macro, rng=np.random.default_rng(seed))
    mdp = world.mdp
    mu_e = irl_lab.feature_expectations(mdp, irl_lab.optimal_policy(mdp, theta=world.theta), normalize=True)
    res = irl_lab.max_margin_irl(mdp, mu_e, method="projection", epsilon=1e-9, max_iter=n_iter, normalize=True)
    h = res.history
    ok = np.isfinite(h.plan_seconds)
    wall = (h.plan_seconds + h.mu_seconds)[ok]
    # CPU between two reward steps: the RL step and mu (the projection arithmetic is microseconds).
    cpu = np.diff(h.t_cpu)
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"size": size, "seed": seed, "states": mdp.n_states, "features": mdp.n_features,
            "iterations": int(ok.sum()), "iter_wall_median_s": float(np.median(wall)),
            "iter_wall_worst_s": float(np.max(wall)), "iter_cpu_median_s": float(np.median(cpu)),
            "iter_cpu_worst_s": float(np.max(cpu)), "peak_mib": peak_mib}


def _load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def _projection_main(args) -> None:
    import numpy as np

    pythons = args.python or [sys.executable]
    print("\n| interpreter | grid | seeds | per iteration, wall ms: median of medians / worst | CPU ms: median of medians / worst | iterations | load before / after |")
    print("|---|---|---|---|---|---|---|")
    for n in args.sizes:
        macro = args.macro or max(n // 8, 1)
        seeds = args.seed_list or list(range(args.seeds))
        recs = {py: [] for py in pythons}
        lb = _load()
        for seed in seeds:
            for py in pythons:  # alternately, so that load drifts hit every interpreter alike
                out = subprocess.run([py, __file__, "--child-projection", str(n), str(seed), str(macro), str(args.iterations)],
                                     check=True, capture_output=True, text=True).stdout
                recs[py].append(json.loads(out.strip().splitlines()[-1]))
        la = _load()
        for py in pythons:
            r = recs[py]
            print(f"| {py} | {n}x{n} | {len(seeds)} | {1e3 * np.median([x['iter_wall_median_s'] for x in r]):.1f} / "
                  f"{1e3 * max(x['iter_wall_worst_s'] for x in r):.1f} | {1e3 * np.median([x['iter_cpu_median_s'] for x in r]):.1f} / "
                  f"{1e3 * max(x['iter_cpu_worst_s'] for x in r):.1f} | {sum(x['iterations'] for x in r)} | {lb.split(' / ')[0]} / {la.split(' / ')[0]} |",
                  flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256, 512])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per size below 1024 (default 10)")
    ap.add_argument("--seeds-large", type=int, default=3, help="seeds per size >= 1024 (default 3)")
    ap.add_argument("--seed-list", type=int, nargs="+", help="explicit seeds (overrides --seeds)")
    ap.add_argument("--macro", type=int, default=None, help="macrocell side (default size / 8)")
    ap.add_argument("--tol-rel", type=float, default=0.0,
                    help="policy_iteration(tol=TOL_REL max|r|/(1-gamma)); default 0: its default 1e-9 max|Q|")
    ap.add_argument("--json", help="append per-seed records (JSON lines) to this file")
    ap.add_argument("--python", nargs="+", help="interpreters to compare, run alternately per seed (e.g. main's "
                    ".venv/bin/python and this branch's): 'before' and 'after' in one session")
    ap.add_argument("--projection", action="store_true",
                    help="time one iteration inside max_margin_irl(method='projection') instead (exact RL step)")
    ap.add_argument("--iterations", type=int, default=20, help="projection iterations per seed (default 20)")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--child-projection", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        n, seed, macro, tol_rel = args.child
        print(json.dumps(run_one(int(n), int(seed), int(macro), float(tol_rel))))
        return
    if args.child_projection:
        n, seed, macro, iters = args.child_projection
        print(json.dumps(run_projection(int(n), int(seed), int(macro), int(iters))))
        return
    if args.projection:
        _projection_main(args)
        return
    import numpy as np

    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    pythons = args.python or [sys.executable]
    summaries = {py: [] for py in pythons}
    for n in args.sizes:
        macro = args.macro or max(n // 8, 1)
        seeds = args.seed_list or list(range(args.seeds_large if n >= 1024 else args.seeds))
        load_before = _load()
        recs = {py: [] for py in pythons}
        for seed in seeds:
            for py in pythons:  # alternately, so that load drifts hit every interpreter alike
                out = subprocess.run([py, __file__, "--child", str(n), str(seed), str(macro), str(args.tol_rel)],
                                     check=True, capture_output=True, text=True).stdout
                rec = json.loads(out.strip().splitlines()[-1])
                rec["load"] = _load()
                rec["python"] = py
                recs[py].append(rec)
                print(f"  {py}: {n}x{n} seed {seed}: wall {rec['wall_s']:.3f} s, cpu {rec['cpu_s']:.3f} s, "
                      f"LUs {rec['evaluations']}, LU-update solves {rec['base_solves']}, exact steps {rec['exact_steps']}, peak {rec['peak_mib']:.0f} MiB, load {rec['load']}",
                      flush=True)
                if args.json:
                    with open(args.json, "a") as fh:
                        fh.write(json.dumps(rec) + "\n")
        for py in pythons:
            summaries[py].append((n, macro, seeds, recs[py], load_before, _load()))
    for py in pythons:
        if len(pythons) > 1:
            print(f"\n### {py}")
        _plan_table(summaries[py])


def _plan_table(summary) -> None:
    import numpy as np

    print("\n| grid | states | k | seeds | plan + exact mu, wall s: median / worst (seed) | CPU s: median / worst "
          "| LU factorisations: median / max | LU-update solves: max | max Bellman residual / max abs V | max mu error bound | "
          "peak RSS MiB (worst) | load before / after |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, macro, seeds, recs, lb, la in summary:
        wall = [r["wall_s"] for r in recs]
        cpu = [r["cpu_s"] for r in recs]
        worst = recs[int(np.argmax(wall))]["seed"]
        ev = [r["evaluations"] or r["exact_steps"] for r in recs]
        rel = max(r["bellman_residual"] / max(r["max_abs_V"], 1e-300) for r in recs)
        mutol = [r["mu_tol"] for r in recs if r["mu_tol"] is not None]
        print(f"| {n}x{n} | {recs[0]['states']:,} | {recs[0]['features']} | {len(seeds)} | "
              f"{np.median(wall):.3f} / {max(wall):.3f} ({worst}) | {np.median(cpu):.3f} / {max(cpu):.3f} | "
              f"{np.median(ev):.0f} / {max(ev)} | {max(r.get('base_solves', 0) for r in recs)} | {rel:.1e} | "
              f"{(max(mutol) if mutol else float('nan')):.1e} | {max(r['peak_mib'] for r in recs):.0f} | "
              f"{lb.split(' / ')[0]} / {la.split(' / ')[0]} |")
    if len(summary) >= 2:
        s = np.log([recs[0]["states"] for _, _, _, recs, _, _ in summary])

        def exponent(key: str, stat) -> float:
            t = np.log([stat([r[key] for r in recs]) for _, _, _, recs, _, _ in summary])
            return (t[-1] - t[0]) / (s[-1] - s[0])

        print(f"\ngrowth from {summary[0][0]}^2 to {summary[-1][0]}^2 (time ~ |S|^e): CPU median "
              f"{exponent('cpu_s', np.median):.2f}, worst {exponent('cpu_s', max):.2f}; wall median "
              f"{exponent('wall_s', np.median):.2f}, worst {exponent('wall_s', max):.2f}")


if __name__ == "__main__":
    main()
