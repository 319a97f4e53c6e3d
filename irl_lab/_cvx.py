"""The one door to cvxpy: lazy import, solver-name check, ``solve`` and ``solver_stats``.

cvxpy takes about a second to import; most uses of irl_lab (planning,
occupancy, the book's first chapters, every sandboxed grading process) never
solve a convex program, so ``cp`` is a proxy that imports it on first use.
Every convex program of the library goes through :func:`solve`, which raises
:class:`SolverError` (one exception type) when the solver fails or ends with a
status other than ``optimal``.
"""
from __future__ import annotations

import importlib
from types import ModuleType
from typing import Callable, Optional

__all__ = ["cp", "SolverError", "check_solver", "solve", "solver_stats"]


class _LazyModule:
    """Stand-in for ``import name``; the import happens on first attribute access."""

    def __init__(self, name: str):
        self._name = name
        self._module: Optional[ModuleType] = None

    def __getattr__(self, attr: str):
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attr)


cp = _LazyModule("cvxpy")


class SolverError(RuntimeError):
    """A convex solver failed or did not report ``optimal``; the message names solver, problem, status."""


def check_solver(solver) -> str:
    """The upper-case name of an installed cvxpy solver, or a ValueError listing the installed ones."""
    if not isinstance(solver, str) or solver.upper() not in cp.installed_solvers():
        raise ValueError(f"solver must be one of the installed cvxpy solvers {cp.installed_solvers()}, got {solver!r}")
    return solver.upper()


_HIGHS_QUIET = False


def _silence_highs_banner() -> None:
    """Create the process's first ``highspy.Highs`` with the output file descriptor pointed at
    /dev/null.

    HiGHS prints its banner ("Running HiGHS ... Copyright ...") from C++ when the first ``Highs``
    object of a process is made, before any option (``output_flag``) can be passed: cvxpy's
    interface makes one (``hp.Highs().inf``) on every solve. Later objects print nothing.
    """
    global _HIGHS_QUIET
    if _HIGHS_QUIET:
        return
    _HIGHS_QUIET = True
    try:
        import highspy
    except ImportError:  # pragma: no cover - HiGHS ships with cvxpy's default solvers
        return
    import ctypes
    import os
    import sys

    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no usable fd 1: nothing to protect
        highspy.Highs()
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            highspy.Highs()
            # The banner may still sit in the C stdio buffer (a pipe or file is block-buffered).
            try:
                ctypes.CDLL(None).fflush(None)
            except (OSError, AttributeError):  # pragma: no cover - no C library to flush
                pass
        finally:
            os.dup2(saved, 1)
            os.close(devnull)
    finally:
        os.close(saved)


def solve(problem, solver: str, what: str, *, options: Optional[dict] = None,
          why: Optional[Callable[[str], str]] = None, accept_inaccurate: bool = False) -> None:
    """``problem.solve(solver=solver, **options)``; raise :class:`SolverError` unless it ends ``optimal``.

    ``what`` names the problem in the message (e.g. ``"lp_irl's 'payoff' LP"``);
    ``why(status)`` may add the likely reason for a non-optimal status. HiGHS's banner is
    silenced (:func:`_silence_highs_banner`); its log stays off unless ``verbose=True``.
    ``accept_inaccurate=True`` also accepts ``optimal_inaccurate``: only for a caller
    that repairs the solution itself and certifies what it uses (the cutting plane
    projects its duals onto the simplex, so its lower bound holds at any accuracy).
    """
    if solver == "HIGHS":
        _silence_highs_banner()
    try:
        problem.solve(solver=solver, **(options or {}))
    except cp.error.SolverError as exc:
        raise SolverError(f"{what}: solver {solver} failed: {exc}") from exc
    accepted = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) if accept_inaccurate else (cp.OPTIMAL,)
    if problem.status not in accepted:
        reason = why(problem.status) if why is not None else (
            "the problem is always feasible and bounded in exact arithmetic, so this is a numerical failure"
        )
        raise SolverError(f"{what}: solver {solver} returned status {problem.status!r} (expected 'optimal'); {reason}")


def solver_stats(problem, solver: str) -> dict:
    """Solve time, iteration count and solver name as the solver reports them."""
    stats = problem.solver_stats
    return {
        "solve_time": getattr(stats, "solve_time", None),
        "num_iters": getattr(stats, "num_iters", None),
        "solver_name": getattr(stats, "solver_name", solver),
    }
