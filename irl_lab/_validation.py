"""Argument validation shared by every module: one place, one wording.

Each helper either returns the argument in canonical form or raises a
``ValueError`` that names the argument and the offending value or index
(the developers' guide: bad input never becomes a silent NaN or a hang).
This module imports nothing else from the package.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = [
    "as_float_array",
    "check_finite",
    "check_int",
    "check_number",
    "check_bool",
    "check_rng",
    "check_vector",
    "check_rows",
    "check_choice",
]


def as_float_array(x, name: str) -> np.ndarray:
    """``x`` as a float ndarray; a ValueError naming ``name`` if it is not numeric."""
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(x).__name__}: {exc}") from None


def check_finite(arr: np.ndarray, name: str) -> None:
    """Raise naming the first non-finite entry of ``arr`` and its index."""
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} has a non-finite entry {float(arr[idx])!r} at index {idx}")


def check_int(x, name: str, minimum: int, maximum: Optional[int] = None) -> int:
    """An integer argument (not a bool) in ``[minimum, maximum]``, as a Python int."""
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {x!r}")
    if x < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {x}")
    if maximum is not None and x > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {x}")
    return int(x)


def check_number(x, name: str, *, minimum: Optional[float] = None, strict: bool = False) -> float:
    """A finite real number, optionally ``>= minimum`` (``> minimum`` with ``strict``)."""
    positive = strict and minimum == 0
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a {'positive ' if positive else ''}number, got {x!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be {'positive and ' if positive else ''}finite, got {x!r}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        bound = "positive" if positive else f"{'>' if strict else '>='} {minimum:g}"
        raise ValueError(f"{name} must be {bound}, got {x!r}")
    return v


def check_bool(x, name: str) -> bool:
    if not isinstance(x, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {x!r}")
    return bool(x)


def check_rng(rng, name: str = "rng", *, optional: bool = False) -> Optional[np.random.Generator]:
    """A ``numpy.random.Generator`` (or None if ``optional``): the only source of randomness."""
    if rng is None and optional:
        return None
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"{name} must be a numpy.random.Generator (e.g. np.random.default_rng(0)), got {type(rng).__name__}"
        )
    return rng


def check_vector(x, name: str, k: int) -> np.ndarray:
    """A finite float vector of shape (k,)."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape ({k},), got {type(x).__name__}") from None
    if arr.shape != (k,):
        raise ValueError(f"{name} must have shape ({k},), got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def check_rows(x, name: str) -> np.ndarray:
    """A finite float matrix of shape (n, k) with n, k >= 1."""
    try:
        M = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape (n, k)") from None
    if M.ndim != 2 or M.shape[0] < 1 or M.shape[1] < 1:
        raise ValueError(f"{name} must have shape (n, k) with n >= 1, got shape {M.shape}")
    check_finite(M, name)
    return M


def check_choice(x, name: str, choices) -> str:
    if not isinstance(x, str) or x not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {x!r}")
    return x
