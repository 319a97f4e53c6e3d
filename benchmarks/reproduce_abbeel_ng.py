"""Reproduce the gridworld experiment of Abbeel & Ng (2004), Sec. 5.1, at the paper's size.

World: ``irl_lab.worlds.abbeel_ng``, 128 x 128 cells, 64 macrocells of 16 x 16
(one indicator feature each), 4 compass actions with slip 0.3, gamma = 0.99,
uniform p0, a sparse random true theta (each weight non-zero w.p. 0.1, U(0,1),
normalised to sum 1). The expert is the optimal policy for theta_true.

What it measures (all feature expectations in (1 - gamma)-normalised units, as
in the paper's figures):

0. timing targets: projection to t <= 0.01 on 128 x 128 end to end (world
   build, expert, exact mu_E, IRL, final mixture), and the cost of one IRL
   iteration (plan + mu) at 64 x 64;
1. Fig. 3: ||mu_E - mu_bar||_2 against iteration for max-margin and
   projection, with exact mu_E, averaged over ``--runs`` random worlds, for
   both RL steps of ``irl_lab.max_margin_irl`` ("optimal": the paper's exact
   RL step; "satisficing": stop policy iteration at the first policy beating
   the expert under the current reward); plus the iterations and seconds to
   reach 0.05, 0.02 and 0.01;
2. Fig. 4: performance under the true reward (fraction of the expert's value)
   of the projection method's mixture against the number m of expert
   trajectories that estimate mu_E, with behaviour cloning as the baseline.

Usage::

    python benchmarks/reproduce_abbeel_ng.py                       # full size
    python benchmarks/reproduce_abbeel_ng.py --size 32 --runs 2    # quick
    python benchmarks/reproduce_abbeel_ng.py --out benchmarks/figures
    python benchmarks/reproduce_abbeel_ng.py --replot benchmarks/figures/abbeel_ng_results.json \
        --out book/figures                                         # redraw Fig. 3 only

Outputs in ``--out`` (default ``benchmarks/out``, git-ignored):
``abbeel_ng_fig3.png``, ``abbeel_ng_fig4.png``, ``abbeel_ng_table.md`` and
``abbeel_ng_results.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

import irl_lab as il
from irl_lab.worlds import abbeel_ng

THRESHOLDS = (0.05, 0.02, 0.01)
METHODS = ("max-margin", "projection")
RL_STEPS = ("optimal", "satisficing")


class Clock:
    """Wall and CPU seconds since construction."""

    def __init__(self):
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def read(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall0, time.process_time() - self.cpu0


def make_world(args, seed: int, size: int | None = None):
    """World, expert policy and exact normalised mu_E; returns timings too."""
    size = args.size if size is None else size
    clock = Clock()
    world = abbeel_ng(size=size, macro=size // 8 if args.macro is None else args.macro, slip=args.slip,
                      gamma=args.gamma, rng=np.random.default_rng(seed))
    t_build = clock.read()
    plan = il.policy_iteration(world.mdp, theta=world.theta)
    mu_E = il.feature_expectations(world.mdp, plan.policy, normalize=True, evaluator=plan.evaluator)
    return world, plan.policy, mu_E, {"build": t_build, "expert": clock.read()}


def first_reach(res, thr: float):
    """(RL steps, wall s, CPU s) when t first drops to <= thr, or None."""
    hit = np.flatnonzero(res.margins <= thr)
    if hit.size == 0:
        return None
    i = int(hit[0])
    return i, float(res.history.t_elapsed[i]), float(res.history.t_cpu[i])


# ------------------------------------------------------------ 0. targets
def timing_targets(args) -> dict:
    out = {}
    for rl_step in RL_STEPS:
        clock = Clock()
        world, expert, mu_E, tw = make_world(args, args.seed)
        res = il.max_margin_irl(world.mdp, mu_E, method="projection", epsilon=0.01, max_iter=args.max_iter,
                                rl_step=rl_step, rng=np.random.default_rng(args.seed + 1), normalize=True)
        wall, cpu = clock.read()
        out[f"end_to_end_{rl_step}"] = {
            "size": args.size, "converged": bool(res.converged), "rl_steps": int(res.n_iter - 1),
            "wall": wall, "cpu": cpu, "build_wall": tw["build"][0], "expert_wall": tw["expert"][0],
            "pi_factorisations": int(res.history.pi_steps.sum()),
            "final_t": float(res.margins[-1]),
        }
        print(f"[targets] projection to 0.01, {args.size}x{args.size}, rl_step={rl_step}: "
              f"{wall:.2f} s wall, {cpu:.2f} s CPU, {res.n_iter - 1} RL steps, converged={res.converged}")
    size = args.iter_size
    world, expert, mu_E, _ = make_world(args, args.seed, size=size)
    for rl_step in RL_STEPS:
        res = il.max_margin_irl(world.mdp, mu_E, method="projection", epsilon=0.01, max_iter=args.max_iter,
                                rl_step=rl_step, rng=np.random.default_rng(args.seed + 1), normalize=True)
        ran = ~np.isnan(res.history.plan_seconds)
        per = (res.history.plan_seconds + res.history.mu_seconds)[ran]
        # CPU per iteration: differences of the CPU clock at successive t_i.
        cpu_per = np.diff(res.history.t_cpu)
        out[f"iteration_{size}_{rl_step}"] = {
            "size": size, "iterations": int(ran.sum()),
            "median_wall": float(np.median(per)), "mean_wall": float(np.mean(per)),
            "median_wall_after_first": float(np.median(per[1:])) if per.size > 1 else float("nan"),
            "median_cpu": float(np.median(cpu_per)) if cpu_per.size else float("nan"),
            "mean_factorisations": float(res.history.pi_steps[ran].mean()),
        }
        print(f"[targets] one iteration (plan + mu) at {size}x{size}, rl_step={rl_step}: median "
              f"{1e3 * np.median(per):.1f} ms wall, {1e3 * out[f'iteration_{size}_{rl_step}']['median_cpu']:.1f} ms CPU, "
              f"{out[f'iteration_{size}_{rl_step}']['mean_factorisations']:.1f} LU per iteration")
    return out


# --------------------------------------------------------------- 1. Fig. 3
def convergence(args) -> dict:
    runs = {}
    for r in range(args.runs):
        world, expert, mu_E, _ = make_world(args, args.seed + 100 + r)
        for method in METHODS:
            for rl_step in RL_STEPS:
                res = il.max_margin_irl(world.mdp, mu_E, method=method, epsilon=args.fig3_epsilon,
                                        max_iter=args.fig3_iters, rl_step=rl_step,
                                        rng=np.random.default_rng(args.seed + 200 + r), normalize=True)
                # Distance from mu_E to the hull of the policies found so far.
                hull = [il.mix_policies(mu_E, res.mus[: i + 1]).distance for i in range(res.n_iter)]
                runs.setdefault((method, rl_step), []).append({
                    "distance": res.history.distance.tolist(), "hull": hull,
                    "t_elapsed": res.history.t_elapsed.tolist(), "t_cpu": res.history.t_cpu.tolist(),
                    "reach": {thr: first_reach(res, thr) for thr in THRESHOLDS},
                    "factorisations": int(res.history.pi_steps.sum()),
                })
                print(f"[fig3] run {r} {method:10s} {rl_step:11s}: {res.n_iter} iterations, "
                      f"final distance {res.history.distance[-1]:.4f}, "
                      f"{res.history.t_elapsed[-1]:.1f} s")
    return runs


def padded(curves, n):
    """Stack curves of unequal length (a run that reaches 0 stops early) with NaN padding."""
    out = np.full((len(curves), n), np.nan)
    for i, c in enumerate(curves):
        out[i, : min(n, len(c))] = c[:n]
    return out


def plot_fig3(runs, args, path):
    """Fig. 3 at the book's column width: fonts stay readable when the PNG is
    shown about 7 inches wide; colour-blind-safe colours, and markers and line
    styles that tell the four variants apart without colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9.5, "legend.fontsize": 8.5})
    fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.5), layout="constrained")
    colors = {"max-margin": "#0072b2", "projection": "#d55e00"}  # Okabe-Ito blue, vermilion
    styles = {"optimal": "-", "satisficing": "--"}
    for (method, rl_step), rs in runs.items():
        d = padded([r["distance"] for r in rs], args.fig3_iters)
        it = np.arange(1, d.shape[1] + 1) - 1  # RL steps done before t_i
        mean = np.nanmean(d, axis=0)
        se = np.nanstd(d, axis=0) / np.sqrt(np.sum(~np.isnan(d), axis=0))
        label = f"{method}, {rl_step} RL step"
        axes[0].errorbar(it, mean, yerr=se, color=colors[method], ls=styles[rl_step], capsize=1.5,
                         marker="o" if method == "max-margin" else "s", ms=2.5, lw=1.1,
                         mfc="white" if rl_step == "satisficing" else colors[method], label=label)
        for k, r in enumerate(rs):
            axes[1].plot(r["t_elapsed"], r["distance"], color=colors[method], ls=styles[rl_step],
                         lw=1.0, alpha=0.8)
    for ax in axes:
        for thr in THRESHOLDS:
            ax.axhline(thr, color="grey", lw=0.7, ls=":")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel(r"$\|\mu_E - \bar\mu\|_2$ (normalised units)")
    axes[0].set_xlabel("RL steps so far")
    axes[0].set_title(f"mean $\\pm$ 1 s.e., {args.runs} worlds")
    axes[1].set_xlabel("seconds in max_margin_irl")
    axes[1].set_title("each run against time")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=2, frameon=False)
    fig.savefig(path, dpi=200)
    plt.close(fig)


def replot_fig3(results_json: Path, path: Path) -> None:
    """Redraw Fig. 3 from a saved ``abbeel_ng_results.json``, without rerunning."""
    saved = json.loads(results_json.read_text())
    args = argparse.Namespace(**saved["args"])
    runs = {tuple(key.split("|")): rs for key, rs in saved["fig3"].items()}
    plot_fig3(runs, args, path)


# --------------------------------------------------------------- 2. Fig. 4
def sample_complexity(args) -> dict:
    world, expert, mu_E, _ = make_world(args, args.seed)
    mdp, theta = world.mdp, world.theta
    v_expert = float(theta @ mu_E)
    v_random = float(theta @ il.feature_expectations(mdp, np.full((mdp.n_states, mdp.n_actions),
                                                                   1 / mdp.n_actions), normalize=True))
    # gamma^H <= 1e-3: the truncated tail biases the normalised mu by at most 1e-3 in L1.
    horizon = int(math.ceil(math.log(1e-3) / math.log(args.gamma)))
    rows = []
    for m in args.m_list:
        for rep in range(args.reps):
            rng = np.random.default_rng([args.seed, m, rep])
            trajs = il.sample_trajectories(mdp, expert, m, horizon, rng)
            mu_hat = il.empirical_feature_expectations(mdp, trajs, normalize=True)
            clock = Clock()
            res = il.max_margin_irl(mdp, mu_hat, method="projection", epsilon=args.fig4_epsilon,
                                    max_iter=args.fig4_iters, rl_step=args.fig4_rl_step,
                                    rng=np.random.default_rng([args.seed, 7, rep]), normalize=True)
            wall, _ = clock.read()
            v_irl = float(theta @ res.mixture.mu)
            bc = il.behavior_cloning(mdp, trajs)
            bc_near = il.behavior_cloning(mdp, trajs, fallback="nearest", nearest_by=world.state_cell)
            v_bc = float(theta @ il.feature_expectations(mdp, bc.policy, normalize=True))
            v_bcn = float(theta @ il.feature_expectations(mdp, bc_near.policy, normalize=True))
            rows.append({
                "m": m, "rep": rep, "irl": v_irl / v_expert, "bc": v_bc / v_expert, "bc_nearest": v_bcn / v_expert,
                "mu_error": float(np.linalg.norm(mu_hat - mu_E)), "irl_iterations": int(res.n_iter),
                "irl_stop": res.stop_reason, "irl_distance_to_mu_hat": float(res.mixture.distance),
                "irl_distance_to_mu_E": float(np.linalg.norm(res.mixture.mu - mu_E)),
                "visited_fraction": float(bc.visited.mean()), "irl_wall": wall,
            })
            print(f"[fig4] m={m:6d} rep {rep}: IRL {v_irl / v_expert:.3f}, BC {v_bc / v_expert:.3f}, "
                  f"BC-nearest {v_bcn / v_expert:.3f} of the expert's value; ||mu_hat - mu_E|| = "
                  f"{rows[-1]['mu_error']:.4f}; IRL {res.n_iter} iterations ({res.stop_reason}), {wall:.1f} s")
    return {"rows": rows, "v_expert": v_expert, "v_random": v_random, "horizon": horizon}


def plot_fig4(fig4, args, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = fig4["rows"]
    ms = np.array(sorted({r["m"] for r in rows}))
    fig, ax = plt.subplots(figsize=(7, 4.6))
    labels = {"irl": "IRL (projection, mixture of policies)",
              "bc_nearest": "behaviour cloning, unseen states copy nearest seen cell",
              "bc": "behaviour cloning, unseen states uniform random"}
    colors = {"irl": "tab:red", "bc": "tab:green", "bc_nearest": "tab:olive"}
    for key in ("irl", "bc_nearest", "bc"):
        vals = [np.array([r[key] for r in rows if r["m"] == m]) for m in ms]
        mean = np.array([v.mean() for v in vals])
        se = np.array([v.std() / np.sqrt(len(v)) for v in vals])
        ax.errorbar(ms, mean, yerr=se, marker="o", ms=4, capsize=2, color=colors[key], label=labels[key])
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="expert")
    ax.axhline(fig4["v_random"] / fig4["v_expert"], color="grey", lw=0.8, ls=":", label="uniform random policy")
    ax.set_xscale("log")
    ax.set_xlabel("number m of sampled expert trajectories (horizon %d)" % fig4["horizon"])
    ax.set_ylabel("value under the true reward / expert's value")
    ax.set_title(f"Fig. 4 style: {args.size}x{args.size} gridworld, mean $\\pm$ 1 s.e. over {args.reps} samples")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ table
def fmt_reach(values):
    total = len(values)
    values = [v for v in values if v is not None]
    if not values:
        return f"not reached in 0/{total} runs", "-", "-"
    note = f" (reached in {len(values)}/{total} runs)" if len(values) < total else ""
    it = [v[0] for v in values]
    wall = [v[1] for v in values]
    cpu = [v[2] for v in values]
    return (f"{np.mean(it):.1f} [{min(it)}-{max(it)}]{note}", f"{np.mean(wall):.2f}", f"{np.mean(cpu):.2f}")


def write_table(targets, runs, fig4, args, path, load=None):
    lines = [f"# Abbeel & Ng (2004) reproduction, {args.size}x{args.size}",
             "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores; python {platform.python_version()}; "
             "CPU s = CPU time of this process "
             "(robust to other jobs on the machine); wall s = elapsed time.",
             ""]
    if targets is not None:
        lines += table_targets(targets, args)
    if runs is not None:
        lines += table_fig3(runs, args, load)
    if fig4 is not None:
        lines += table_fig4(fig4, args)
    path.write_text("\n".join(lines) + "\n")
    return "\n".join(lines)


def table_targets(targets, args):
    lines = [f"## Timing targets (load average {targets.get('load', float('nan')):.1f} when done)",
             "",
             "| measurement | RL step | wall s | CPU s | RL steps | LU factorisations | converged |",
             "|---|---|---|---|---|---|---|"]
    for rl in RL_STEPS:
        e = targets[f"end_to_end_{rl}"]
        lines.append(f"| projection to 0.01, {e['size']}x{e['size']}, end to end (build {e['build_wall']:.2f} s, "
                     f"expert {e['expert_wall'] - e['build_wall']:.2f} s) | {rl} | {e['wall']:.2f} | {e['cpu']:.2f} | "
                     f"{e['rl_steps']} | {e['pi_factorisations']} | {e['converged']} |")
    for rl in RL_STEPS:
        e = targets[f"iteration_{args.iter_size}_{rl}"]
        lines.append(f"| one iteration (plan + mu), {e['size']}x{e['size']}, median over {e['iterations']} "
                     f"(after the first: {1e3 * e['median_wall_after_first']:.1f} ms) | {rl} | "
                     f"{1e3 * e['median_wall']:.1f} ms | {1e3 * e['median_cpu']:.1f} ms | - | "
                     f"{e['mean_factorisations']:.1f} per iteration | - |")
    return lines + [""]


def table_fig3(runs, args, load):
    lines = [f"## Iterations and seconds to reach a distance (exact mu_E, {args.runs} random worlds; "
             f"load average {'n/a' if load is None else f'{load:.1f}'} when done)",
              "",
              "RL steps = policies planned before t first dropped to the threshold (mean [min-max]); "
              "seconds = time inside `max_margin_irl` (mean), world build and expert excluded.",
              "",
              "| method | RL step | " + " | ".join(f"<= {t}: RL steps / wall s / CPU s" for t in THRESHOLDS) + " |",
              "|---|---|" + "---|" * len(THRESHOLDS)]
    for (method, rl), rs in runs.items():
        cells = []
        for thr in THRESHOLDS:
            it, wall, cpu = fmt_reach([r["reach"][thr] for r in rs])
            cells.append(f"{it} / {wall} / {cpu}")
        lines.append(f"| {method} | {rl} | " + " | ".join(cells) + " |")
    return lines + [""]


def table_fig4(fig4, args):
    lines = [f"## Performance against the number of expert trajectories (horizon {fig4['horizon']}, "
              f"{args.reps} samples each, projection to epsilon = {args.fig4_epsilon} or "
              f"{args.fig4_iters} iterations, RL step {args.fig4_rl_step}; load average "
              f"{fig4.get('load', float('nan')):.1f} when done)",
              "",
              f"Values as a fraction of the expert's value {fig4['v_expert']:.4f} (uniform random policy: "
              f"{fig4['v_random'] / fig4['v_expert']:.3f}).",
              "",
              "| m | IRL (projection) | BC, uniform on unseen | BC, nearest seen cell | states visited | "
              "||mu_hat - mu_E|| | IRL iterations (stop) |",
              "|---|---|---|---|---|---|---|"]
    for m in sorted({r["m"] for r in fig4["rows"]}):
        rs = [r for r in fig4["rows"] if r["m"] == m]
        mean = lambda k: np.mean([r[k] for r in rs])  # noqa: E731
        stops = ",".join(sorted({r["irl_stop"] for r in rs}))
        lines.append(f"| {m} | {mean('irl'):.3f} | {mean('bc'):.3f} | {mean('bc_nearest'):.3f} | "
                     f"{mean('visited_fraction'):.3f} | {mean('mu_error'):.4f} | "
                     f"{mean('irl_iterations'):.1f} ({stops}) |")
    return lines


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", type=int, default=128, help="grid side (default 128, the paper's)")
    p.add_argument("--macro", type=int, default=None, help="macrocell side (default size/8: 64 macrocells)")
    p.add_argument("--slip", type=float, default=0.3)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", type=int, default=5, help="random worlds averaged in Fig. 3")
    p.add_argument("--fig3-iters", type=int, default=30)
    p.add_argument("--fig3-epsilon", type=float, default=1e-3)
    p.add_argument("--max-iter", type=int, default=200)
    p.add_argument("--iter-size", type=int, default=64, help="grid side for the per-iteration timing")
    p.add_argument("--m-list", type=lambda s: [int(x) for x in s.split(",")],
                   default=[1, 3, 10, 30, 100, 300, 1000, 3000, 10000])
    p.add_argument("--reps", type=int, default=3, help="trajectory samples per m in Fig. 4")
    p.add_argument("--fig4-iters", type=int, default=40)
    p.add_argument("--fig4-epsilon", type=float, default=2e-3,
                   help="stopping t for Fig. 4; the value ceiling it implies is epsilon ||theta_true|| / V_E")
    p.add_argument("--fig4-rl-step", choices=RL_STEPS, default="satisficing")
    p.add_argument("--skip", default="", help="comma list of parts to skip: targets,fig3,fig4")
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out")
    p.add_argument("--replot", type=Path, default=None, metavar="RESULTS_JSON",
                   help="only redraw Fig. 3 into --out from a saved abbeel_ng_results.json")
    args = p.parse_args(argv)
    if args.replot is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        replot_fig3(args.replot, args.out / "abbeel_ng_fig3.png")
        print(f"wrote {args.out / 'abbeel_ng_fig3.png'}")
        return
    skip = set(filter(None, args.skip.split(",")))
    args.out.mkdir(parents=True, exist_ok=True)

    results = {"args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}}
    table, raw = args.out / "abbeel_ng_table.md", args.out / "abbeel_ng_results.json"
    targets = runs = fig4 = None

    def save():
        # After every part, so that a long run interrupted late keeps what it measured.
        write_table(targets, runs, fig4, args, table, results.get("fig3_load"))
        raw.write_text(json.dumps(results, indent=1, default=str))

    # A skipped part is taken from an earlier run's results in --out, if any,
    # so that one part can be redone without losing the others' table rows.
    previous = json.loads(raw.read_text()) if raw.exists() else {}
    if "targets" not in skip:
        targets = results["targets"] = timing_targets(args)
        targets["load"] = os.getloadavg()[0]
        save()
    elif previous.get("targets"):
        targets = results["targets"] = previous["targets"]
    if "fig3" not in skip:
        runs = convergence(args)
        plot_fig3(runs, args, args.out / "abbeel_ng_fig3.png")
        results["fig3"] = {f"{m}|{rl}": rs for (m, rl), rs in runs.items()}
        results["fig3_load"] = os.getloadavg()[0]
        save()
    elif previous.get("fig3"):
        results["fig3"] = previous["fig3"]
        results["fig3_load"] = previous.get("fig3_load")
        runs = {tuple(key.split("|")): [dict(r, reach={float(t): v for t, v in r["reach"].items()}) for r in rs]
                for key, rs in previous["fig3"].items()}
    if "fig4" not in skip:
        fig4 = results["fig4"] = sample_complexity(args)
        fig4["load"] = os.getloadavg()[0]
        plot_fig4(fig4, args, args.out / "abbeel_ng_fig4.png")
        save()
    elif previous.get("fig4"):
        fig4 = results["fig4"] = previous["fig4"]
    save()
    print(table.read_text())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
