"""The one type of every result's ``history``: per-iteration arrays of equal length.

The field vocabulary of ``irl_lab``'s results (the package docstring repeats it)
-------------------------------------------------------------------------------
``values``
    ``V(s)``, float ndarray of shape (S,), always. A finite-horizon result, whose
    values depend on the step, names them ``values_by_step`` (H + 1, S) instead.
``q_values``
    ``Q(s, a)``, shape (S, A) (``q_values_by_step`` (H, S, A) for a finite horizon).
``value``
    A scalar: ``p0 . V`` or the method's optimal value (its docstring says which).
``objective``
    The final objective value of the method, a Python ``float``, always.
``history``
    A :class:`History`, always: a small frozen dataclass of per-iteration numpy
    arrays (one row per recorded iteration, the same number of rows in every
    array), read as ``result.history.<key>``. Each result documents its keys.
    ``objective`` is the objective at that iteration and ``theta`` the iterate,
    wherever they appear; ``residual`` is the Bellman residual ``||T(V) - V||_inf``.
    A scalar field and a key of the same name (``MaxEntResult.objective`` and
    ``history.objective``) are the value at the returned solution and its
    per-iteration record. A record with rows of another kind is a History too,
    under its own name (``MMPResult.steps``, one row per subgradient step). A
    single convex solve (``lp_irl``, ``soft_svm``, ``lpal``) has no ``history``;
    what its solver reports is ``solver_stats``, a dict.
``policy_values``
    ``p0 . V(pi_i)`` of the policies a method visits, one per round (DAgger, SMILe).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["History", "ResidualHistory", "empty_rows"]


def empty_rows(dtype=float):
    """A dataclass field defaulting to an empty 1-D array (no iteration recorded)."""
    return field(default_factory=lambda: np.empty(0, dtype=dtype))


@dataclass(frozen=True, eq=False)
class History:
    """Per-iteration record of an iterative method; subclasses declare the keys.

    Every field is a read-only numpy array whose first axis has one entry per
    recorded iteration, the same length for every field (``len(history)``).
    A field with trailing axes (``theta`` of shape (n, k)) keeps them.

    Raises
    ------
    ValueError
        If a field is a scalar or the fields disagree on the number of rows.
    """

    def __post_init__(self) -> None:
        n = None
        for f in fields(self):
            # A copy: the history must not change under the caller, nor the caller's array under it.
            arr = np.array(getattr(self, f.name))
            if arr.ndim == 0:
                raise ValueError(f"{type(self).__name__}.{f.name} must be an array with one row per "
                                 f"iteration, got a scalar {arr.item()!r}")
            if n is None:
                n, first = arr.shape[0], f.name
            elif arr.shape[0] != n:
                raise ValueError(f"{type(self).__name__}.{f.name} has {arr.shape[0]} rows but {first} has {n}: "
                                 "every array of a history has one row per iteration")
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)

    def __len__(self) -> int:
        """The number of recorded iterations (rows)."""
        names = self.keys()
        return 0 if not names else int(getattr(self, names[0]).shape[0])

    def keys(self) -> tuple:
        """The field names, in declaration order."""
        return tuple(f.name for f in fields(self))

    def as_dict(self) -> dict:
        """``{key: array}``, the arrays themselves (read-only)."""
        return {k: getattr(self, k) for k in self.keys()}

    def __getitem__(self, key: str) -> np.ndarray:
        """Deprecated: ``history["key"]`` (the dict of earlier releases); use ``history.key``."""
        if not isinstance(key, str) or key not in self.keys():
            raise KeyError(f"{type(self).__name__} has no key {key!r}; its keys are {self.keys()}")
        warnings.warn(f'history["{key}"] is deprecated: read history.{key} '
                      f"({type(self).__name__} is a dataclass, not a dict)", DeprecationWarning, stacklevel=2)
        return getattr(self, key)


@dataclass(frozen=True, eq=False)
class ResidualHistory(History):
    """History of a Bellman fixed-point solver (value iteration, soft value iteration).

    Attributes
    ----------
    residual : float ndarray (n_iter,)
        The Bellman residual ``||T(V) - V||_inf`` of each sweep or Newton step.
    """

    residual: np.ndarray = empty_rows()
