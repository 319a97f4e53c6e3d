"""Maximum Margin Planning on random terrain maps: speed, convergence, generalisation.

Usage::

    .venv/bin/python benchmarks/bench_mmp.py            # full table (a few minutes)
    .venv/bin/python benchmarks/bench_mmp.py --quick    # small sizes only

For each map size N x N: learn theta from D = 3 training maps (expert = the
optimal route under the true terrain costs, :func:`irl_lab.worlds.terrain`,
gamma = 0.99), with the exact QP (Clarabel) and with the subgradient method
(default schedule 1/(lam t), Pegasos ball), and report

* seconds per loss-augmented plan (warm-started policy iteration + eta),
* seconds for the QP, and the subgradient method's relative objective gap
  (c_sub - c_qp) / c_qp of the best iterate after 100, 300 and 1000 steps
  (no QP at 128 x 128: there the gaps are measured against the cutting plane's
  certified lower bound) and its milliseconds per step,
* the relative route-cost gap on 3 held-out maps of the same size
  (cost of the route planned with learned theta vs the optimal route), and
  that of shortest-path routing (uniform step cost) as a baseline.

Prints a Markdown table (paste into benchmarks/README.md).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from irl_lab import Demonstration, loss_augmented_planning, mmp, mmp_objective, optimal_policy, policy_value
from irl_lab.worlds import terrain


def route_gap(world, theta) -> float:
    """(V_opt - V_theta) / |V_opt| under the true reward: relative extra route cost."""
    best = policy_value(world.mdp, optimal_policy(world.mdp, theta=world.theta), theta=world.theta)
    got = policy_value(world.mdp, optimal_policy(world.mdp, theta=theta), theta=world.theta)
    return (best - got) / abs(best)


def run(n: int, lam: float, rng: np.random.Generator, qp: bool, iters=(100, 300, 1000)) -> dict:
    iters = tuple(T for T in (100, 300, 1000) if T <= max(iters))
    t0 = time.perf_counter()
    train = [terrain(n, n, rng=rng) for _ in range(3)]
    test = [terrain(n, n, rng=rng) for _ in range(3)]
    demos = [Demonstration.from_policy(w.mdp, optimal_policy(w.mdp, theta=w.theta)) for w in train]
    build = time.perf_counter() - t0

    # One loss-augmented plan, cold and warm (the warm start is what the subgradient loop uses).
    theta = np.array([0.5, -0.5, -2.0, -8.0, -1.0])
    # CPU seconds (process_time), median of 3: wall clock is unreliable on a shared 2-core machine.
    d = demos[0]
    t_cold, t_warm = [], []
    for _ in range(3):
        c0 = time.process_time()
        cold = loss_augmented_planning(d.mdp, d.loss, theta=theta)
        t_cold.append(time.process_time() - c0)
        c0 = time.process_time()
        loss_augmented_planning(d.mdp, d.loss, theta=theta * 1.01, initial_policy=cold.policy, initial_values=cold.values)
        t_warm.append(time.process_time() - c0)
    t_cold, t_warm = float(np.median(t_cold)), float(np.median(t_warm))

    out = {"n": n, "S": train[0].n_states, "lam": lam, "build": build, "plan_cold": t_cold, "plan_warm": t_warm}
    c_ref = None
    if qp:
        t0, c0 = time.perf_counter(), time.process_time()
        res_qp = mmp(demos, lam=lam, method="qp")
        out["qp_s"] = time.perf_counter() - t0
        out["qp_cpu"] = time.process_time() - c0
        out["qp_obj"] = res_qp.objective
        out["qp_gen"] = max(route_gap(w, res_qp.theta) for w in test)
        c_ref = res_qp.objective
    # The 1-slack cutting-plane method: certified gap 1e-4 (1% at 128x128, where the QP fails).
    cp_gap = 1e-2 if n >= 128 else 1e-4
    t0, c0 = time.perf_counter(), time.process_time()
    res_cp = mmp(demos, lam=lam, method="cutting-plane", gap=cp_gap, n_iter=2000, time_limit=600)
    out["cp_s"], out["cp_cpu"] = time.perf_counter() - t0, time.process_time() - c0
    out["cp_iter"], out["cp_gap"], out["cp_status"] = res_cp.n_iter, res_cp.gap, res_cp.status
    out["cp_obj"], out["cp_lb"] = res_cp.objective, res_cp.lower_bound
    out["cp_gen"] = max(route_gap(w, res_cp.theta) for w in test)
    if c_ref is not None:
        out["cp_vs_qp"] = (res_cp.objective - c_ref) / c_ref
    else:
        # No QP: measure the other methods against the certified lower bound (so their gaps are upper bounds).
        c_ref = res_cp.lower_bound
        out["gap_ref"] = "cutting-plane lower bound"
    t0, c0 = time.perf_counter(), time.process_time()
    res = mmp(demos, lam=lam, n_iter=max(iters))
    out["sg_s"] = time.perf_counter() - t0
    out["sg_per_iter_ms"] = 1e3 * out["sg_s"] / (max(iters) + 1)
    out["sg_cpu_per_iter_ms"] = 1e3 * (time.process_time() - c0) / (max(iters) + 1)
    h = res.history
    for T in iters:
        best = float(np.min(h.objective[: T + 1]))
        out[f"sg_obj_{T}"] = best
        if c_ref is not None:
            out[f"sg_gap_{T}"] = (best - c_ref) / c_ref
        # Averaged iterates (Lacoste-Julien, Schmidt & Bach 2012): theta_bar_T = sum t theta_t / sum t,
        # O(1/T) for strongly convex objectives where the last/best iterate of 1/(lam t) has O(log T / T).
        ths = h.theta[1: T + 1]
        wts = np.arange(1, ths.shape[0] + 1, dtype=float)
        th_bar = (wts[:, None] * ths).sum(axis=0) / wts.sum()
        c_bar = mmp_objective(th_bar, demos, lam=lam)
        out[f"avg_obj_{T}"] = c_bar
        if c_ref is not None:
            out[f"avg_gap_{T}"] = (c_bar - c_ref) / c_ref
    out["sg_gen"] = max(route_gap(w, res.theta) for w in test)
    uniform = np.zeros(train[0].mdp.n_features)
    uniform[-1] = -1.0
    out["short_gen"] = max(route_gap(w, uniform) for w in test)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="sizes 16 and 32 only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sizes", type=int, nargs="+", help="only these of 16 32 64 128")
    ap.add_argument("--steps-128", type=int, default=1000, choices=(100, 300, 1000),
                    help="subgradient steps at 128x128 (default 1000: about 5 CPU min per lam)")
    args = ap.parse_args(argv)
    # (size, run the QP, subgradient steps): fewer steps on the big maps to bound the run time.
    sizes = [(16, True, 1000), (32, True, 1000)]
    if not args.quick:
        sizes += [(64, True, 1000), (128, False, args.steps_128)]
    if args.sizes:
        sizes = [s for s in sizes if s[0] in args.sizes]
    rows = []
    for n, qp, n_iter in sizes:
        for lam in (0.1, 0.01):
            r = run(n, lam, np.random.default_rng([args.seed, n]), qp, iters=(n_iter,))
            rows.append(r)
            print(r, file=sys.stderr, flush=True)

    def f(x, fmt):
        return "n/a" if x is None else format(x, fmt)

    print("| map | S | lam | one plan cold / warm (CPU ms) | QP (wall / CPU s) | cutting plane: wall / CPU s, iterations, certified gap "
          "| subgrad ms/iter (wall / CPU) | gap@100 | gap@300 | gap@1000 | averaged iterates gap@100 / @300 / @1000 "
          "| held-out route gap QP (or cutting plane) / subgrad / shortest |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        star = "*" if r.get("gap_ref") else ""
        print(
            f"| {r['n']}x{r['n']} | {r['S']} | {r['lam']:g} | {1e3 * r['plan_cold']:.1f} / {1e3 * r['plan_warm']:.1f} "
            + (f"| {r['qp_s']:.2f} / {r['qp_cpu']:.2f} " if "qp_s" in r else "| not run: Clarabel stops at `optimal_inaccurate` ")
            + f"| {r['cp_s']:.1f} / {r['cp_cpu']:.1f}, {r['cp_iter']}, {r['cp_gap']:.1e} ({r['cp_status']}) "
            f"| {r['sg_per_iter_ms']:.1f} / {r['sg_cpu_per_iter_ms']:.1f} "
            f"| {f(r.get('sg_gap_100'), '.2%')}{star} | {f(r.get('sg_gap_300'), '.2%')}{star} | {f(r.get('sg_gap_1000'), '.2%')}{star} "
            f"| {f(r.get('avg_gap_100'), '.2%')} / {f(r.get('avg_gap_300'), '.2%')} / {f(r.get('avg_gap_1000'), '.2%')}{star} "
            f"| {(r.get('qp_gen') if r.get('qp_gen') is not None else r['cp_gen']):.1%}{'' if r.get('qp_gen') is not None else ' (cp)'} "
            f"/ {r['sg_gen']:.1%} / {r['short_gen']:.1%} |"
        )
    print("\n* measured against the cutting plane's certified lower bound (no QP at this size): upper bounds of the true gap.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
