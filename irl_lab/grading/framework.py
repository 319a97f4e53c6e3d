"""The grading framework: cases, checks, graded functions, exercises, judging helpers.

No exercise lives here (they are in :mod:`irl_lab.grading.exercises`, one module
each), and nothing here runs student code.

A *graded function* is a student's version of an ``irl_lab`` function, with
the same name and signature. Its :class:`GradedFunction` entry says

* ``reference``: the ``irl_lab`` function whose answers are the truth;
* ``checks``: named groups of hidden cases, each worth some points, scored
  all-or-nothing (partial credit is check by check);
* ``visible``: the example cases :func:`irl_lab.grading.check` runs in the student's notebook;
* ``judge(case, output)``: ``None`` if the output is right, else feedback that
  says what is wrong without revealing the expected answer;
* ``forbidden``: what must never be reachable while this function is graded.

Judging always happens in the grader's own process, on data that came back
from the sandbox.

Judging: every judge is :func:`judge_numeric`, configured: :func:`numeric`
(type, shape, NaN), then acceptance (:func:`close` at the answer's scale), then
*mutated references* (the answers of plausible mistakes, first match wins, as
:func:`diagnose`), then :func:`locate_mismatch` (or the judge's own last word).
Functions returning several values use ``output={"tuple": n}`` or
``output={"attrs": ["theta", ...]}``; the judge then receives a tuple or a
dict of arrays, parses them with :func:`numeric_parts` and judges them part by
part (``judge_numeric(a, ...) or judge_numeric(b, ...)``: the first wrong part
is the feedback). Arguments may be numbers, arrays, :class:`irl_lab.MDP`,
:class:`irl_lab.Trajectories`, :class:`RngSeed` (a fresh generator on each
side), and lists, tuples and dicts of those.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np

import irl_lab
from irl_lab import MDP, Trajectories

from .sandbox.wire import RngSeed

__all__ = [
    "DEFAULT_SECRET", "NoSecretError", "resolve_secret",
    "Case", "Check", "GradedFunction", "Exercise",
    "RTOL", "DIAG_RTOL", "answer_scale", "close", "numeric", "numeric_parts", "diagnose", "locate_mismatch",
    "judge_numeric", "near", "relative_error",
    "random_mdp", "random_policy", "policy_cases", "enough_cases", "case_label",
    "case_seed", "visible_rng", "public_name", "RngSeed",
]

#: Secret used when none is configured: fine for practice, useless for real
#: grading (anyone can regenerate the "hidden" cases from it). Instructors set
#: ``IRL_LAB_GRADING_SECRET`` (or ``IRL_LAB_GRADING_SECRET_FILE``); the
#: Gradescope package carries its own secret.
DEFAULT_SECRET = "irl-lab-local-practice"


class NoSecretError(RuntimeError):
    """Grading for the record was asked for without a secret."""


def resolve_secret(explicit: Optional[str] = None, *, practice: bool = False) -> bytes:
    """The grading secret: ``explicit``, else ``$IRL_LAB_GRADING_SECRET``, else the
    contents of ``$IRL_LAB_GRADING_SECRET_FILE``.

    With none of them, :data:`DEFAULT_SECRET` for ``practice`` (results then say
    so), else :class:`NoSecretError`: the public default would make the hidden
    cases anyone's to regenerate.
    """
    if explicit:
        return explicit.encode()
    env = os.environ.get("IRL_LAB_GRADING_SECRET")
    if env:
        return env.encode()
    path = os.environ.get("IRL_LAB_GRADING_SECRET_FILE")
    if path:
        with open(path, "rb") as f:
            data = f.read().strip()
        if not data:
            raise ValueError(f"IRL_LAB_GRADING_SECRET_FILE={path} is empty")
        return data
    if practice:
        return DEFAULT_SECRET.encode()
    raise NoSecretError("no grading secret: set IRL_LAB_GRADING_SECRET (or IRL_LAB_GRADING_SECRET_FILE), "
                        "or grade with --practice, whose results say they are not a grade")


# ---------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------
@dataclass
class Case:
    """One call of a graded function: its arguments and a short public label."""

    args: tuple
    kwargs: dict = field(default_factory=dict)
    label: str = ""
    _memo: dict = field(default_factory=dict, repr=False, compare=False)

    def materialised(self) -> tuple[tuple, dict]:
        """Arguments with :class:`RngSeed` replaced by fresh generators (for in-process calls)."""

        def m(v):
            if isinstance(v, RngSeed):
                return np.random.default_rng(v.seed)
            if isinstance(v, np.ndarray):
                return v.copy()
            if isinstance(v, (list, tuple)):
                return type(v)(m(x) for x in v)
            if isinstance(v, dict):
                return {k: m(x) for k, x in v.items()}
            return v

        return m(self.args), m(self.kwargs)

    def memo(self, key: str, compute: Callable[[], Any]) -> Any:
        """Cache a parent-side computation (the expected answer, a mutant) on the case."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]


@dataclass(frozen=True)
class Check:
    """A named group of hidden cases worth ``points``, passed only if every case passes."""

    title: str
    points: float
    cases: Callable[[np.random.Generator], list]


@dataclass(frozen=True)
class GradedFunction:
    name: str
    reference: Callable
    checks: tuple
    visible: Callable[[], list]
    judge: Callable[[Case, Any], Optional[str]]
    forbidden: tuple = ()
    allowed: str = ""
    output: Any = "array"
    #: irl_lab names the sandbox's edition must hold for this function (besides MDP and
    #: Trajectories and the exercise's context): public names, dotted paths or classes.
    allow: tuple = ()
    #: Graded functions of the same exercise this one builds on: while it is graded, the
    #: grader computes their references for it in its own process (the sandbox holds stubs
    #: that send the arguments over the wire), so one mistake costs once.
    uses: tuple = ()
    #: irl_lab names this function's edition may hold although a graded function's reference
    #: reaches them (what they reach is shared too); see :func:`irl_lab.grading.edition.derived_forbidden`.
    shared: tuple = ()

    @property
    def reference_name(self) -> str:
        """Where the reference is defined, ``irl_lab.occupancy.occupancy_measure``."""
        return f"{self.reference.__module__}.{self.reference.__qualname__}"

    def uses_references(self, ex: "Exercise") -> tuple:
        """Where the references of the functions this one uses are defined (computed by the grader)."""
        return tuple(ex.function(n).reference_name for n in self.uses)

    @property
    def points(self) -> float:
        return float(sum(c.points for c in self.checks))

    def to_data(self, ret: Any) -> Any:
        """A return value as the judge receives it from the sandbox (arrays, tuples or dicts of arrays).

        Raises the sandbox's ``BadOutput`` (with the message a student sees) when it is not numeric data.
        """
        from .sandbox.wire import decode_output, encode_output

        tree, arrays = encode_output(ret, self.output, 1 << 30)
        return decode_output(tree, arrays)

    def expected(self, case: Case) -> Any:
        """The reference's answer for ``case`` (computed once per case)."""

        def run():
            args, kwargs = case.materialised()
            return self.reference(*args, **kwargs)

        return case.memo("expected", run)


@dataclass(frozen=True)
class Exercise:
    name: str
    title: str
    chapter: str
    functions: tuple
    #: irl_lab names the notebook uses outside its graded functions (worlds, planners): in
    #: every function's edition unless they reach what that function must not see.
    context: tuple = ()
    #: irl_lab names every edition of this exercise may hold although a graded function's
    #: reference reaches them (validators, worlds, planners the exercise builds on).
    shared: tuple = ()

    @property
    def points(self) -> float:
        return float(sum(f.points for f in self.functions))

    def function(self, name: str) -> GradedFunction:
        for f in self.functions:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no graded function {name!r}")


# ---------------------------------------------------------------------------
# Judging helpers
# ---------------------------------------------------------------------------
# Tolerances. Every reference here is an exact computation (a sparse LU
# solve or a finite sum), accurate to ~1e-12 relative. Outputs are compared
# normwise: max|out - expected| <= RTOL * max(1, max|expected|). A correct
# answer by any direct method (np.linalg.solve, a dense inverse) agrees to
# ~1e-12; an iterative one stopped when its update falls below 1e-8 is off by
# at most ~1e-8/(1-gamma) in total mass, which is below RTOL * max|eta| for
# every case here (max|eta| >= 1/(S A (1-gamma)) with S A <= 28). The
# mistakes diagnosed below change the answer by far more than 1e-6 of its
# largest entry; even a truncated horizon does (gamma^H is still 4e-5 at
# H = 1000 for gamma = 0.99). Entrywise relative tolerances would instead
# fail sound iterative answers on tiny entries.
RTOL = 1e-6
# A mutant only has to explain a wrong answer, not grade it: looser.
DIAG_RTOL = 1e-4


def answer_scale(expected: np.ndarray) -> float:
    """``max(1, max|expected|)``: the unit outputs are compared in (1 for an empty array)."""
    return max(1.0, float(np.max(np.abs(expected)))) if np.size(expected) else 1.0


def close(out: np.ndarray, expected: np.ndarray, scale: Optional[float] = None) -> bool:
    """``max|out - expected| <= RTOL * scale``, ``scale`` defaulting to ``max(1, max|expected|)``."""
    expected = np.asarray(expected, dtype=float)
    scale = answer_scale(expected) if scale is None else scale
    return bool(np.all(np.abs(out - expected) <= RTOL * scale))


def _loosely(out: np.ndarray, m: np.ndarray) -> bool:
    m = np.asarray(m, dtype=float)
    if m.shape != out.shape or not np.all(np.isfinite(m)):
        return False
    # Relative to the mutant's own size (floored at 1e-2, so an all-zero mutant still
    # matches an all-zero answer): a floor of 1 would let small values, say V = 0.02,
    # match unrelated mistakes within 0.5%.
    size = float(np.max(np.abs(m))) if m.size else 0.0
    return bool(np.all(np.abs(out - m) <= DIAG_RTOL * max(size, 1e-2)))


def numeric(out: Any, shape: tuple, what: str, hints: Optional[dict] = None) -> tuple[Optional[np.ndarray], Optional[str]]:
    """Check an output is a finite real array of ``shape``: (array, None) or (None, message).

    ``hints`` maps a wrong shape to an explanation of the usual reason for it.
    """
    if not isinstance(out, np.ndarray):
        return None, f"{what} should be a numeric array, got {type(out).__name__}"
    if out.dtype.kind not in "biuf":
        return None, f"{what} should hold real numbers, got dtype {out.dtype}"
    if out.shape != shape:
        if shape == ():
            return None, (f"{what} should be a single number, got an array of shape {out.shape}"
                          " (return float(...))")
        hint = (hints or {}).get(out.shape)
        msg = f"{what} should have shape {shape}, got shape {out.shape}"
        return None, msg + (f": {hint}" if hint else "")
    arr = out.astype(float)
    bad = ~np.isfinite(arr)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        val = arr[where] if where else arr
        at = f" at index {where}" if where else ""
        return None, f"{what} contains {float(val)}{at} (NaN or inf): check for 0/0, or a diverging sum"
    return arr, None


def diagnose(out: np.ndarray, mutants: Sequence) -> Optional[str]:
    """The message of the first mutated reference ``(message, array)`` that ``out`` matches."""
    for message, m in mutants:
        if _loosely(out, m):
            return message
    return None


def locate_mismatch(out: np.ndarray, expected: np.ndarray, labels: Callable[[tuple], str]) -> str:
    """'wrong value at <labels(index)>' for the worst entry, without revealing any value."""
    err = np.abs(out - expected)
    idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(err)), err.shape)) if err.ndim else ()
    n_bad = int(np.sum(err > RTOL * answer_scale(expected)))
    more = f" ({n_bad} of {out.size} entries are wrong)" if out.size > 1 else ""
    return f"wrong value at {labels(idx)}{more}"


def relative_error(out: np.ndarray, expected: float) -> str:
    """'wrong value (relative error 0.12)' for a single number (the error's size, not the answer)."""
    return f"wrong value (relative error {abs(float(out) - expected) / max(abs(expected), 1e-12):.2g})"


def numeric_parts(out: Any, *parts: tuple) -> tuple[Optional[list], Optional[str]]:
    """:func:`numeric` on parts of a tuple or attrs output, in order: (arrays, None) or (None, first complaint).

    Each part is ``(key, shape, what)`` or ``(key, shape, what, hints)``: ``out[key]`` is checked
    (an item index for ``output={"tuple": n}``, an attribute name for ``output={"attrs": [...]}``);
    or ``(key, parse)`` with a parser of the same contract as :func:`numeric` (``value -> (array,
    message)``), for an integer vector say.
    """
    arrays = []
    for key, *spec in parts:
        if callable(spec[0]):
            arr, msg = spec[0](out[key])
        else:
            arr, msg = numeric(out[key], *spec)
        if msg:
            return None, msg
        arrays.append(arr)
    return arrays, None


def near(atol: float, *, unless: Any = None) -> Callable[[np.ndarray, Any], bool]:
    """A mutant matcher for :func:`judge_numeric`: ``np.allclose(out, mutant, atol=atol)``.

    With ``unless`` (the expected answer), a mutant that is itself ``np.allclose`` to it is never
    named: a mistake that changes nothing on this case explains nothing.
    """
    def match(out: np.ndarray, m: Any) -> bool:
        return bool(np.allclose(out, m, atol=atol) and (unless is None or not np.allclose(m, unless, atol=atol)))

    return match


#: A check of a parsed output: a message saying what is wrong with it, or None.
Finding = Callable[[np.ndarray], Optional[str]]
Mutants = Union[Sequence[tuple], Callable[[], Sequence[tuple]]]


def judge_numeric(out: Any, expected: Any = None, *, shape: Optional[tuple] = None, what: str = "",
                  hints: Optional[dict] = None, scale: Optional[float] = None,
                  accept: Optional[Callable[[np.ndarray], bool]] = None, require: Sequence[Finding] = (),
                  before: Sequence[Finding] = (), mutants: Mutants = (),
                  match: Optional[Callable[[np.ndarray, Any], bool]] = None, after: Sequence[Finding] = (),
                  labels: Optional[Callable[[tuple], str]] = None,
                  locate: Optional[Callable[[np.ndarray], str]] = None) -> Optional[str]:
    """The judge skeleton: None if ``out`` is right, else the feedback on it. Steps, in order:

    1. with ``shape``: :func:`numeric` (``what`` names the output, ``hints`` explain wrong shapes);
       without, ``out`` is a part :func:`numeric_parts` (or another parser) already checked;
    2. ``require``: validity checks whose complaint stands even when the values are close;
    3. acceptance: ``accept(out)``, by default :func:`close` to ``expected`` at ``scale``
       (``max(1, max|expected|)`` unless given) -> None;
    4. ``before``: checks of a wrong answer tried before the mutants;
    5. ``mutants``: ``(message, answer)`` pairs of plausible mistakes, or a callable making them
       (called only for a wrong answer; wrap it in :meth:`Case.memo` to compute them once per
       case); the first that ``match(out, answer)`` (by default :func:`diagnose`'s, within
       ``DIAG_RTOL`` of the mutant's own size) names the mistake;
    6. ``after``: checks tried once no mutant matched;
    7. the last word: ``locate(out)``, or :func:`locate_mismatch` with ``labels``.
    """
    if accept is None and expected is None:
        raise TypeError("judge_numeric needs expected= or accept= to tell a right answer")
    if shape is not None:
        out, msg = numeric(out, shape, what, hints)
        if msg:
            return msg
    for check in require:
        msg = check(out)
        if msg:
            return msg
    if accept(out) if accept is not None else close(out, expected, scale):
        return None
    for check in before:
        msg = check(out)
        if msg:
            return msg
    candidates = mutants() if callable(mutants) else mutants
    if match is None:
        found = diagnose(out, candidates)
    else:
        found = next((message for message, m in candidates if match(out, m)), None)
    if found:
        return found
    for check in after:
        msg = check(out)
        if msg:
            return msg
    if locate is not None:
        return locate(out)
    if labels is None:
        raise TypeError("judge_numeric needs labels= or locate= for its last word")
    return locate_mismatch(out, expected, labels)


# ---------------------------------------------------------------------------
# Random small worlds (parent side; rng is the only source of randomness)
# ---------------------------------------------------------------------------
def random_mdp(rng: np.random.Generator, *, S: Optional[int] = None, A: Optional[int] = None,
               k: Optional[int] = None, gamma: Optional[float] = None, density: float = 0.6,
               features: str = "normal") -> MDP:
    """A random MDP with sparse transition rows and a diffuse (never one-hot) p0."""
    S = int(rng.integers(3, 8)) if S is None else S
    A = int(rng.integers(2, 5)) if A is None else A
    k = int(rng.integers(2, 5)) if k is None else k
    gamma = float(rng.uniform(0.5, 0.95)) if gamma is None else gamma
    raw = rng.dirichlet(np.ones(S), size=(S, A))
    keep = rng.random((S, A, S)) < density
    keep[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(0, S, size=(S, A))] = True
    P = raw * keep
    P /= P.sum(axis=2, keepdims=True)
    if features == "onehot":
        phi = np.eye(S)
    else:
        phi = rng.normal(size=(S, k))
    p0 = rng.dirichlet(np.ones(S))
    return MDP(P, phi, gamma, p0)


def random_policy(rng: np.random.Generator, mdp: MDP, stochastic: bool) -> np.ndarray:
    if stochastic:
        return rng.dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)
    return rng.integers(0, mdp.n_actions, size=mdp.n_states)


def policy_cases(rng: np.random.Generator, n: int, *, stochastic) -> list:
    """``n`` cases ``(mdp, policy)``, each a fresh random MDP and then a random policy on it.

    ``stochastic`` is a bool, or ``"alternate"`` for deterministic, stochastic, ... in turn.
    Draws from ``rng`` in that order, case by case: the hidden cases depend on it.
    """
    out = []
    for i in range(n):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=bool(i % 2) if stochastic == "alternate" else stochastic)
        out.append(Case((mdp, pol), label=case_label(mdp, pol)))
    return out


def enough_cases(cases: list, n: int) -> list:
    """Rejection sampling gave ``n`` cases (a grader bug otherwise, never the student's)."""
    if len(cases) < n:
        raise RuntimeError(f"hidden-case generator found only {len(cases)} of {n} suitable cases")
    return cases


def case_label(mdp: MDP, policy=None, extra: str = "") -> str:
    """A case's public label: ``"S=4, A=2, γ=0.9, stochastic policy, <extra>"`` (sizes, never values)."""
    parts = [f"S={mdp.n_states}", f"A={mdp.n_actions}", f"γ={mdp.gamma:.3g}"]
    if policy is not None:
        parts.append("stochastic policy" if np.ndim(policy) == 2 else "deterministic policy")
    if extra:
        parts.append(extra)
    return ", ".join(parts)


def case_seed(secret: bytes, *parts: str) -> int:
    """A 128-bit seed from ``secret`` and ``parts`` (exercise, function, check, submission digest)."""
    h = hashlib.sha256(secret)
    for p in parts:
        h.update(b"\x00" + p.encode())
    return int.from_bytes(h.digest()[:16], "big")


def visible_rng(name: str) -> np.random.Generator:
    """The generator of ``name``'s visible examples: public, the same everywhere."""
    return np.random.default_rng(case_seed(b"public", "visible", name))


def public_name(target: str) -> str:
    """'irl_lab.occupancy.occupancy_measure' -> 'irl_lab.occupancy_measure' when exported at top level."""
    parts = target.split(".")
    if len(parts) == 3 and parts[0] == "irl_lab" and hasattr(irl_lab, parts[2]):
        return f"irl_lab.{parts[2]}"
    return target


