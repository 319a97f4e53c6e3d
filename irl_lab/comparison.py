"""One bake-off of every method of the course on one world, under one metric.

For a world with a true reward ``theta* . phi`` and its optimal (deterministic)
expert, each method gets ``m`` expert trajectories (the interactive ones,
DAgger and SMILe, get the same budget of ``m`` expert-labelled rollouts spread
over their rounds) and returns a policy, a mixture, or reward weights. The
metric is the value under the true reward as a fraction of the expert's,

``fraction = V(pi) / V(pi_E)``  when ``V(pi_E) > 0`` (Abbeel & Ng's rewards), and
``fraction = V(pi_E) / V(pi)``  when ``V(pi_E) < 0`` (the terrain maps' costs:
the expert's cost over the learner's),

so 1 is the expert and less is worse in both cases. Values are exact
(``theta* . mu(pi)`` from the occupancy solver; a mixture's ``mu`` is the
weighted mean of its policies'). Methods that learn ``theta`` are also scored
on held-out worlds (``test_worlds``) by planning there with it: transfer,
the reason to learn a reward at all. Wall time is measured per call.

The feature-matching methods (max-margin, projection, MaxEnt, MWAL, LPAL)
all receive the same estimate ``mu_hat_E`` (eq. 8); MMP gets the empirical
occupancy, on an MDP whose ``p0`` is the empirical start distribution. The
default horizon makes the truncation negligible (``gamma^H <= 1e-3``): a
truncated ``mu_hat_E`` lacks mass that no policy lacks, and every
feature-matching method then chases that difference (MMP's hinge, for one,
rewards a constant negative ``theta`` for it).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from ._cvx import SolverError
from ._validation import check_int as _check_int, check_rng
from .demos import empirical_feature_expectations, sample_trajectories
from .imitation import behavior_cloning, dagger, smile
from .linear_irl import lp_irl
from .apprenticeship_game import lpal, mwal
from .max_margin import max_margin_irl
from .max_margin_planning import Demonstration, mmp
from .maxent import maxent_irl, soft_value_iteration
from .mdp import MDP
from .occupancy import feature_expectations
from .planning import optimal_policy

__all__ = ["METHODS", "BakeoffResult", "bakeoff", "BAKEOFF_FAMILIES", "SCALING_METHODS", "bakeoff_cell", "bakeoff_results_from_rows",
           "bakeoff_world", "interval_table", "mean_interval", "value_fraction"]

#: Every method of the course, in the order of the chapters.
METHODS: tuple[str, ...] = (
    "BC (uniform)",
    "BC (nearest)",
    "DAgger",
    "SMILe",
    "LP-IRL",
    "max-margin",
    "projection",
    "MMP",
    "MaxEnt",
    "MWAL",
    "LPAL",
)


def value_fraction(value: float, expert_value: float) -> float:
    """The bake-off metric (module docstring): 1 for the expert, smaller for worse."""
    if expert_value > 0:
        return float(value / expert_value)
    if expert_value < 0:
        return float(expert_value / value) if value < 0 else float("nan")
    return float("nan")


def mean_interval(xs, *, level: float = 0.95) -> tuple[float, float, float, int]:
    """Mean of the finite values of ``xs`` and its two-sided Student-t confidence interval.

    Returns ``(mean, lo, hi, n)``; ``lo = hi = mean`` when ``n = 1`` and all
    three are NaN when ``n = 0``. The interval is ``mean +- t_{n-1} s / sqrt(n)``
    with ``s`` the sample standard deviation: the bake-off's repeats are
    independent random worlds, so this is the interval of the mean over worlds.
    """
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    xs = np.asarray(xs, dtype=float).ravel()
    xs = xs[np.isfinite(xs)]
    n = int(xs.size)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    mean = float(xs.mean())
    if n == 1:
        return mean, mean, mean, 1
    from scipy.stats import t as _student_t

    half = float(_student_t.ppf(0.5 + level / 2, n - 1) * xs.std(ddof=1) / np.sqrt(n))
    return mean, mean - half, mean + half, n


@dataclass
class _Context:
    world: object
    expert: np.ndarray
    theta_true: np.ndarray
    horizon: int
    signs: np.ndarray
    rounds: int
    options: dict


def _value(ctx: _Context, mdp, policy=None, mu=None) -> float:
    if mu is None:
        mu = feature_expectations(mdp, policy, normalize=True)
    return float(ctx.theta_true @ mu)


def _bc(fallback):
    def run(ctx, traj, m, rng, mu_hat):
        mdp = ctx.world.mdp
        kw = {"nearest_by": ctx.world.state_cell} if fallback == "nearest" else {}
        res = behavior_cloning(mdp, traj, fallback=fallback, **kw)
        return {"policy": res.policy}
    return run


def _interactive(which):
    def run(ctx, traj, m, rng, mu_hat):
        mdp = ctx.world.mdp
        n_iter = min(ctx.rounds, m)
        per = max(1, m // n_iter)
        kw = {"fallback": "nearest", "nearest_by": ctx.world.state_cell}
        if which == "dagger":
            res = dagger(mdp, ctx.expert, n_iter=n_iter, n_trajectories=per, horizon=ctx.horizon, rng=rng, beta=0.5, **kw)
        else:
            res = smile(mdp, ctx.expert, n_iter=n_iter, n_trajectories=per, horizon=ctx.horizon, rng=rng, alpha=ctx.options.get("smile_alpha", 0.3), **kw)
        return {"policy": res.policy}
    return run


def _lp_irl(ctx, traj, m, rng, mu_hat):
    mdp = ctx.world.mdp
    # LP-IRL needs the expert's whole policy: give it the behaviour-cloned one.
    bc = behavior_cloning(mdp, traj, fallback="nearest", nearest_by=ctx.world.state_cell)
    res = lp_irl(mdp, bc.actions, basis="features", soft_penalty=2.0, lam=ctx.options.get("lp_lam", 0.0),
                 solver=ctx.options.get("lp_solver", "CLARABEL"))
    return {"theta": res.alpha}


def _max_margin(method):
    def run(ctx, traj, m, rng, mu_hat):
        mdp = ctx.world.mdp
        res = max_margin_irl(mdp, mu_hat, method=method, epsilon=ctx.options.get("mm_epsilon", 1e-3),
                             max_iter=ctx.options.get("mm_max_iter", 30), normalize=True)
        return {"mixture": res, "theta": res.theta}
    return run


def _mmp(ctx, traj, m, rng, mu_hat):
    mdp = ctx.world.mdp
    lam = ctx.options.get("mmp_lam", 0.1)
    # MMP compares the demonstrated occupancy with the flows from the *same* starts
    # (Ratliff et al.: each example has its own start), so its MDP's p0 is the
    # empirical start distribution; with the world's p0 a few trajectories are no
    # occupancy of it and the hinge is dominated by the start-state mismatch.
    starts = np.bincount(traj.states[:, 0], minlength=mdp.n_states) / len(traj)
    mdp_d = MDP(mdp.P, mdp.features, mdp.gamma, starts)
    demo = Demonstration.from_trajectories(mdp_d, traj)
    try:
        res = mmp(demo, lam=lam, method="qp")
    except SolverError:
        # The QP can stop at reduced accuracy on large maps at gamma = 0.99 (see irl_lab.mmp).
        res = mmp(demo, lam=lam, n_iter=ctx.options.get("mmp_iter", 100))
    return {"theta": res.theta}


def _maxent(ctx, traj, m, rng, mu_hat):
    mdp = ctx.world.mdp
    # L-BFGS, pinned: book/data/bakeoff.json was computed with it, and Newton (maxent_irl's
    # default since) stops at another point inside the same tolerance (fractions ~2e-4 apart).
    res = maxent_irl(mdp, mu_hat, l2=ctx.options.get("maxent_l2", 1e-3), max_iter=ctx.options.get("maxent_iter", 100),
                     normalize=True, method=ctx.options.get("maxent_method", "lbfgs"))
    return {"policy": res.policy, "theta": res.theta, "soft": True}


def _mwal(ctx, traj, m, rng, mu_hat):
    res = mwal(ctx.world.mdp, mu_hat, n_iter=ctx.options.get("mwal_iter", 100), signs=ctx.signs, normalize=True)
    return {"mu": res.mu, "theta": res.theta}


def _lpal(ctx, traj, m, rng, mu_hat):
    res = lpal(ctx.world.mdp, mu_hat, signs=ctx.signs, normalize=True)
    return {"policy": res.policy, "theta": res.theta}


_RUNNERS: dict[str, Callable] = {
    "BC (uniform)": _bc("uniform"),
    "BC (nearest)": _bc("nearest"),
    "DAgger": _interactive("dagger"),
    "SMILe": _interactive("smile"),
    "LP-IRL": _lp_irl,
    "max-margin": _max_margin("max-margin"),
    "projection": _max_margin("projection"),
    "MMP": _mmp,
    "MaxEnt": _maxent,
    "MWAL": _mwal,
    "LPAL": _lpal,
}


@dataclass
class BakeoffResult:
    """What :func:`bakeoff` returns.

    Attributes
    ----------
    rows : list of dict
        One per (method, m, repeat): ``method``, ``m``, ``repeat``,
        ``fraction`` (in-sample, module docstring), ``transfer`` (mean fraction
        over the held-out worlds; NaN for methods without ``theta`` or without
        test worlds), ``seconds`` (wall time of the method's call).
    methods : tuple of str
    ms : tuple of int
    expert_value : float
        ``V(pi_E)`` on the training world (``theta* . mu``, normalised).
    """

    rows: list
    methods: tuple
    ms: tuple
    expert_value: float
    world_name: str = ""

    def summary(self, *, key: str = "fraction", how: Callable = np.median) -> dict:
        """``{method: array over ms}`` of ``how`` (default: median) of ``key`` over repeats."""
        out = {}
        for meth in self.methods:
            vals = []
            for m in self.ms:
                xs = [r[key] for r in self.rows if r["method"] == meth and r["m"] == m]
                xs = [x for x in xs if np.isfinite(x)]
                vals.append(float(how(xs)) if xs else float("nan"))
            out[meth] = np.array(vals)
        return out

    def values(self, method: str, m: int, *, key: str = "fraction") -> dict:
        """``{repeat: value}`` of ``key`` for one method at one m (finite values only)."""
        if method not in self.methods:
            raise ValueError(f"method {method!r} is not in this result; it has {self.methods}")
        if m not in self.ms:
            raise ValueError(f"m={m!r} is not in this result; it has {self.ms}")
        return {r["repeat"]: float(r[key]) for r in self.rows
                if r["method"] == method and r["m"] == m and np.isfinite(r[key])}

    def interval(self, *, key: str = "fraction", level: float = 0.95) -> dict:
        """``{method: (mean, lo, hi, n)}``, each an array over ``ms``: :func:`mean_interval` over repeats."""
        out = {}
        for meth in self.methods:
            cols = [mean_interval(list(self.values(meth, m, key=key).values()), level=level) for m in self.ms]
            out[meth] = tuple(np.array(c, dtype=float) for c in zip(*cols))
        return out

    def paired_difference(self, a: str, b: str, m: int, *, key: str = "fraction",
                          level: float = 0.95) -> tuple[float, float, float, int]:
        """Mean of ``a - b`` over the repeats both have, with its t-interval (:func:`mean_interval`).

        Every method of a repeat sees the same world and the same
        demonstrations, so the paired difference removes the spread the two
        share; ``lo > 0`` says that ``a`` beats ``b`` at this level.
        """
        va, vb = self.values(a, m, key=key), self.values(b, m, key=key)
        common = sorted(set(va) & set(vb))
        return mean_interval([va[r] - vb[r] for r in common], level=level)

    def table(self) -> str:
        """A Markdown table: median fraction at each m, transfer at the largest m, median seconds."""
        frac = self.summary(key="fraction")
        tr = self.summary(key="transfer")
        sec = self.summary(key="seconds")
        head = "| method | " + " | ".join(f"m={m}" for m in self.ms) + f" | transfer (m={self.ms[-1]}) | seconds |"
        lines = [head, "|" + "---|" * (len(self.ms) + 3)]
        for meth in self.methods:
            cells = [f"{x:.3f}" for x in frac[meth]]
            t = tr[meth][-1]
            lines.append(f"| {meth} | " + " | ".join(cells) + f" | {'-' if not np.isfinite(t) else f'{t:.3f}'} | "
                         f"{np.nanmedian(sec[meth]):.2f} |")
        return "\n".join(lines)


def bakeoff(
    world,
    ms: Sequence[int],
    rng: np.random.Generator,
    *,
    methods: Optional[Sequence[str]] = None,
    horizon: Optional[int] = None,
    test_worlds: Sequence = (),
    repeats: int = 1,
    signs=None,
    rounds: int = 5,
    options: Optional[dict] = None,
) -> BakeoffResult:
    """Run every method on ``world`` for each number ``m`` of expert trajectories.

    Parameters
    ----------
    world : GridWorld
        With a true ``theta``; the expert is its optimal policy.
    ms : sequence of int
        Numbers of expert trajectories.
    rng : numpy.random.Generator
        The only randomness (demonstrations, interactive rollouts).
    methods : sequence of str, optional
        A subset of :data:`METHODS` (default all).
    horizon : int, optional
        Trajectory length; default ``ceil(log(1e-3) / log(gamma))`` (688 at
        ``gamma = 0.99``), where the discounted sum is 99.9% complete.
    test_worlds : sequence of GridWorld
        Held-out worlds with the same features for transfer.
    repeats : int
        Independent draws of the demonstrations per ``m``.
    signs : ndarray (k,), optional
        Known signs of the true weights for MWAL and LPAL (default: the signs of
        ``world.theta``, +1 where it is 0).
    rounds : int
        Rounds of DAgger and SMILe; the ``m`` rollouts are spread over them.
    options : dict, optional
        Per-method settings (``maxent_l2``, ``maxent_method`` (``"lbfgs"`` here), ``mwal_iter``,
        ``mmp_lam``, ...).
    """
    check_rng(rng)
    methods = tuple(METHODS if methods is None else methods)
    for meth in methods:
        if meth not in _RUNNERS:
            raise ValueError(f"unknown method {meth!r}; choose from {METHODS}")
    ms = tuple(_check_int(m, "m", 1) for m in ms)
    if not ms:
        raise ValueError("ms must name at least one number of trajectories")
    repeats = _check_int(repeats, "repeats", 1)
    if world.theta is None:
        raise ValueError("world must have a true theta")
    mdp = world.mdp
    theta_true = np.asarray(world.theta, dtype=float)
    if horizon is None:
        horizon = int(np.ceil(np.log(1e-3) / np.log(mdp.gamma))) if mdp.gamma > 0 else 1
    horizon = _check_int(horizon, "horizon", 1)
    sg = np.where(theta_true < 0, -1.0, 1.0) if signs is None else np.asarray(signs, dtype=float)
    expert = optimal_policy(mdp, theta=theta_true)
    ctx = _Context(world, expert, theta_true, horizon, sg, _check_int(rounds, "rounds", 1), dict(options or {}))
    v_e = _value(ctx, mdp, expert)
    tests = []
    for tw in test_worlds:
        te = optimal_policy(tw.mdp, theta=theta_true)
        tests.append((tw, float(theta_true @ feature_expectations(tw.mdp, te, normalize=True))))
    rows = []
    for m in ms:
        for rep in range(repeats):
            traj = sample_trajectories(mdp, expert, m, horizon, rng)
            mu_hat = empirical_feature_expectations(mdp, traj, normalize=True)
            for meth in methods:
                t0 = time.perf_counter()
                out = _RUNNERS[meth](ctx, traj, m, rng, mu_hat)
                secs = time.perf_counter() - t0
                if "mixture" in out:
                    mm = out["mixture"]
                    v = float(theta_true @ (mm.mixture.weights @ mm.mus))
                elif out.get("mu") is not None:
                    v = float(theta_true @ out["mu"])
                elif out.get("policy") is not None:
                    v = _value(ctx, mdp, out["policy"])
                else:
                    v = _value(ctx, mdp, _plan(mdp, out["theta"], False))
                transfer = float("nan")
                if tests and out.get("theta") is not None:
                    fr = []
                    for tw, tv in tests:
                        pol = _plan(tw.mdp, out["theta"], out.get("soft", False))
                        fr.append(value_fraction(float(theta_true @ feature_expectations(tw.mdp, pol, normalize=True)), tv))
                    transfer = float(np.mean(fr))
                rows.append({"method": meth, "m": m, "repeat": rep, "fraction": value_fraction(v, v_e),
                             "transfer": transfer, "seconds": secs})
    return BakeoffResult(rows, methods, ms, v_e, getattr(world, "name", ""))


def bakeoff_results_from_rows(rows: Sequence[dict]) -> dict:
    """``{family: BakeoffResult}`` from the flat rows that ``benchmarks/bakeoff.py`` writes.

    Each row has ``family``, ``world``, ``m``, ``method``, ``fraction``,
    ``transfer`` and ``seconds``; the world index becomes the result's
    ``repeat``, and methods keep the order of :data:`METHODS`.
    """
    out = {}
    need = ("family", "world", "m", "method", "fraction", "transfer", "seconds")
    fams: dict = {}
    for i, r in enumerate(rows):
        missing = [k for k in need if k not in r]
        if missing:
            raise ValueError(f"rows[{i}] lacks {missing}")
        if r["method"] not in METHODS:
            raise ValueError(f"rows[{i}] has unknown method {r['method']!r}")
        fams.setdefault(r["family"], []).append(
            {"method": r["method"], "m": int(r["m"]), "repeat": int(r["world"]),
             "fraction": float(r["fraction"]), "transfer": float(r["transfer"]), "seconds": float(r["seconds"])})
    for fam, rs in fams.items():
        methods = tuple(mt for mt in METHODS if any(r["method"] == mt for r in rs))
        ms = tuple(sorted({r["m"] for r in rs}))
        out[fam] = BakeoffResult(rs, methods, ms, float("nan"), fam)
    return out


def interval_table(columns: Sequence[tuple], methods: Sequence[str] = METHODS, *, level: float = 0.95,
                   digits: int = 3, fmt: str = "markdown") -> str:
    """A Markdown table of means with the half-widths of their t-intervals, ``0.953 ± 0.012``.

    Parameters
    ----------
    columns : sequence of (header, BakeoffResult, key, m)
        One column each: ``key`` (``"fraction"``, ``"transfer"``, ``"seconds"``)
        of the result at ``m``. A method missing from a result, or without a
        finite value there, gets "–".
    methods : sequence of str
        The rows, in order.
    fmt : {"markdown", "html"}
        A Markdown table, or an HTML ``<table>`` with header cells (for
        notebook output, where Markdown tables are not rendered).
    """
    digits = _check_int(digits, "digits", 0)
    if fmt not in ("markdown", "html"):
        raise ValueError(f"fmt must be 'markdown' or 'html', got {fmt!r}")
    if not columns:
        raise ValueError("columns must name at least one column")
    cells = {}
    for j, (header, res, key, m) in enumerate(columns):
        iv = res.interval(key=key, level=level)
        for meth in methods:
            if meth not in iv:
                cells[meth, j] = "–"
                continue
            mean, lo, hi, n = (a[res.ms.index(m)] for a in iv[meth])
            cells[meth, j] = "–" if n == 0 else f"{mean:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"
    if fmt == "html":
        import html

        head = "".join(f'<th scope="col">{html.escape(c[0])}</th>' for c in columns)
        body = "".join(f'<tr><th scope="row">{html.escape(meth)}</th>'
                       + "".join(f"<td>{cells[meth, j]}</td>" for j in range(len(columns))) + "</tr>"
                       for meth in methods)
        return (f'<table class="table"><thead><tr><th scope="col">method</th>{head}</tr></thead>'
                f"<tbody>{body}</tbody></table>")
    lines = ["| method | " + " | ".join(c[0] for c in columns) + " |", "|---|" + "---|" * len(columns)]
    for meth in methods:
        lines.append(f"| {meth} | " + " | ".join(cells[meth, j] for j in range(len(columns))) + " |")
    return "\n".join(lines)


#: The bake-off's world families (``benchmarks/bakeoff.py``, chapter 8): family -> (id in the seeds, ms).
BAKEOFF_FAMILIES: dict = {
    "abbeel_ng": (1, (1, 5, 50)),
    "terrain": (2, (1, 5, 50)),
    "abbeel_ng_64": (4, (5,)),
}

#: The methods run on the 64 x 64 world: the cheapest per call there in a trial run (0.2-4 s;
#: LP-IRL, MaxEnt and MWAL took 9-13 s and LPAL longer on a shared machine; max-margin
#: returns what projection returns, at 1.6 times the cost).
SCALING_METHODS: tuple = ("BC (uniform)", "BC (nearest)", "DAgger", "SMILe", "projection", "MMP")


def bakeoff_world(family: str, w: int, held_out: int = 3):
    """The training world and held-out worlds of the bake-off's world ``w`` of ``family``.

    * ``"abbeel_ng"``: ``abbeel_ng(32, 8, rng=default_rng([1, w]))`` (16
      macrocell features, slip 0.3, gamma 0.99), no held-out worlds;
    * ``"terrain"``: ``terrain(32, 32, rng=default_rng([2, w]), slip=0.2)`` and
      ``held_out`` maps ``terrain(32, 32, rng=default_rng([3, w, j]), slip=0.2)``;
    * ``"abbeel_ng_64"``: ``abbeel_ng(64, 16, rng=default_rng([4, w]))`` (16
      features, 4096 states), no held-out worlds.

    Returns ``(world, list of held-out worlds)``.
    """
    from .worlds import abbeel_ng, terrain

    w = _check_int(w, "w", 0)
    held_out = _check_int(held_out, "held_out", 0)
    if family == "abbeel_ng":
        return abbeel_ng(size=32, macro=8, rng=np.random.default_rng([1, w])), []
    if family == "terrain":
        train = terrain(32, 32, rng=np.random.default_rng([2, w]), slip=0.2)
        return train, [terrain(32, 32, rng=np.random.default_rng([3, w, j]), slip=0.2) for j in range(held_out)]
    if family == "abbeel_ng_64":
        return abbeel_ng(size=64, macro=16, rng=np.random.default_rng([4, w])), []
    raise ValueError(f"unknown family {family!r}; choose from {tuple(BAKEOFF_FAMILIES)}")


def bakeoff_cell(family: str, w: int, m: int, *, seed: int = 0, held_out: int = 3,
                 methods: Optional[Sequence[str]] = None) -> list:
    """The rows of one bake-off cell: world ``w`` of ``family`` (:func:`bakeoff_world`) and ``m`` trajectories.

    The demonstrations and interactive rollouts draw from
    ``default_rng([seed, family id, w, m])``, so each cell is reproducible on
    its own. ``methods`` defaults to all of :data:`METHODS` (to
    :data:`SCALING_METHODS` for ``"abbeel_ng_64"``); a subset reproduces the
    full run's rows only if it keeps every method that draws from the
    generator before the ones wanted (DAgger, then SMILe). Each row is a dict
    with ``family``, ``world``, ``m``, ``method``, ``fraction``, ``transfer``
    and ``seconds``.
    """
    if family not in BAKEOFF_FAMILIES:
        raise ValueError(f"unknown family {family!r}; choose from {tuple(BAKEOFF_FAMILIES)}")
    if methods is None:
        methods = SCALING_METHODS if family == "abbeel_ng_64" else METHODS
    world, tests = bakeoff_world(family, w, held_out)
    m = _check_int(m, "m", 1)
    rng = np.random.default_rng([_check_int(seed, "seed", 0), BAKEOFF_FAMILIES[family][0], int(w), m])
    res = bakeoff(world, [m], rng, methods=methods, test_worlds=tests)
    return [{"family": family, "world": int(w), "m": m, "method": r["method"], "fraction": r["fraction"],
             "transfer": r["transfer"], "seconds": r["seconds"]} for r in res.rows]


def _plan(mdp, theta, soft: bool):
    theta = np.asarray(theta, dtype=float)
    if soft:
        return soft_value_iteration(mdp, theta=theta).policy
    return optimal_policy(mdp, theta=theta)
