"""What each graded function is tested on, and how its answers are judged.

A *graded function* is a student's version of an ``irl_lab`` function, with
the same name and signature. Its :class:`GradedFunction` entry says

* ``reference``: the ``irl_lab`` function whose answers are the truth;
* ``checks``: named groups of hidden cases, each worth some points, scored
  all-or-nothing (partial credit is check by check);
* ``visible``: the example cases :func:`check` runs in the student's notebook;
* ``judge(case, output)``: ``None`` if the output is right, else feedback that
  says what is wrong without revealing the expected answer;
* ``forbidden``: the references trapped while this function is graded.

Hidden cases are drawn from a generator seeded with
``sha256(secret, exercise, function, check title)``, so they differ from the
visible ones and cannot be regenerated from this public source without the
secret (see :func:`resolve_secret`). Judging always happens in the grader's
own process, on data that came back from the sandbox.

Adding an exercise (for chapters 1, 3-6)
----------------------------------------
1. Write ``exercises/NN_name.solution.md`` (copy ``02_policy_value.solution.md``):
   explain the task, link the chapter, wrap each solution in
   ``### BEGIN SOLUTION`` / ``### END SOLUTION``, show visible examples and a
   ``check(my_function)`` cell.
2. In a module of its own, ``irl_lab/grading/checks_<topic>.py`` imported at
   the bottom of this one (chapter 2, below, is the worked example), per
   graded function: a case generator ``def _cases(rng) -> list[Case]``
   per check (random small MDPs, worlds or data sets from ``rng`` only), a
   ``visible`` function (fixed public seed), and a judge. Start the judge with
   :func:`numeric` (type, shape, NaN), accept with :func:`close` (tolerances
   below), then try :func:`diagnose` against *mutated references*, the
   answers of plausible mistakes computed here (undiscounted, no loss
   augmentation, wrong margin sign, ...), and fall back to
   :func:`locate_mismatch`. Forbid the reference itself and anything that
   computes it as a by-product; say what stays allowed in ``allowed``.
3. ``register(Exercise(...))`` at the bottom of that module.
4. ``python -m irl_lab.grading assign NN_name``; commit the solution source and
   the generated notebook; add wrong submissions under
   ``tests/grading/submissions/wrong/`` with their expected scores.

Functions returning several values use ``output={"tuple": n}`` or
``output={"attrs": ["theta", ...]}``; the judge then receives a tuple or a
dict of arrays. Arguments may be numbers, arrays, :class:`irl_lab.MDP`,
:class:`irl_lab.Trajectories`, :class:`RngSeed` (a fresh generator on each
side), and lists, tuples and dicts of those.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable, Optional, Sequence

import numpy as np

import irl_lab
from irl_lab import MDP, Trajectories

from .sandbox import SANDBOX_ENV_FLAG, GradingTrapError, RngSeed

__all__ = [
    "Case",
    "Check",
    "GradedFunction",
    "Exercise",
    "register",
    "exercise",
    "exercises",
    "graded_function",
    "hidden_cases",
    "resolve_secret",
    "DEFAULT_SECRET",
    "check",
    "CheckReport",
    "numeric",
    "close",
    "diagnose",
    "locate_mismatch",
]

#: Secret used when none is configured: fine for practice, useless for real
#: grading (anyone can regenerate the "hidden" cases from it). Instructors set
#: ``IRL_LAB_GRADING_SECRET`` (or ``IRL_LAB_GRADING_SECRET_FILE``); the
#: Gradescope package carries its own secret.
DEFAULT_SECRET = "irl-lab-local-practice"


def resolve_secret(explicit: Optional[str] = None) -> bytes:
    """The grading secret: ``explicit``, else ``$IRL_LAB_GRADING_SECRET``,
    else the contents of ``$IRL_LAB_GRADING_SECRET_FILE``, else :data:`DEFAULT_SECRET`."""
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
    return DEFAULT_SECRET.encode()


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

    @property
    def points(self) -> float:
        return float(sum(c.points for c in self.checks))

    def to_data(self, ret: Any) -> Any:
        """A return value as the judge receives it from the sandbox (arrays, tuples or dicts of arrays).

        Raises the sandbox's ``_BadOutput`` (with the message a student sees) when it is not numeric data.
        """
        from .sandbox import _decode_output, _encode_output

        tree, arrays = _encode_output(ret, self.output, 1 << 30)
        return _decode_output(tree, arrays)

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

    @property
    def points(self) -> float:
        return float(sum(f.points for f in self.functions))

    def function(self, name: str) -> GradedFunction:
        for f in self.functions:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no graded function {name!r}")


_REGISTRY: dict = {}


def register(ex: Exercise) -> Exercise:
    """Add an exercise; graded-function names must be unique across exercises."""
    if ex.name in _REGISTRY:
        raise ValueError(f"exercise {ex.name!r} is registered twice")
    taken = {f.name for e in _REGISTRY.values() for f in e.functions}
    for f in ex.functions:
        if f.name in taken:
            raise ValueError(f"graded function {f.name!r} already belongs to another exercise")
        titles = [c.title for c in f.checks]
        if len(set(titles)) != len(titles):
            raise ValueError(f"{f.name}: check titles must be unique")
    _REGISTRY[ex.name] = ex
    return ex


def exercises() -> dict:
    return dict(_REGISTRY)


def exercise(name: str) -> Exercise:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown exercise {name!r}; known: {', '.join(sorted(_REGISTRY))}") from None


def graded_function(name: str) -> GradedFunction:
    for ex in _REGISTRY.values():
        for f in ex.functions:
            if f.name == name:
                return f
    raise KeyError(f"{name!r} is not a graded function")


def _seed(secret: bytes, *parts: str) -> int:
    h = hashlib.sha256(secret)
    for p in parts:
        h.update(b"\x00" + p.encode())
    return int.from_bytes(h.digest()[:16], "big")


@lru_cache(maxsize=256)
def _hidden(secret: bytes, exercise_name: str, function: str, title: str) -> tuple:
    f = exercise(exercise_name).function(function)
    chk = next(c for c in f.checks if c.title == title)
    rng = np.random.default_rng(_seed(secret, "hidden", exercise_name, function, title))
    return tuple(chk.cases(rng))


def hidden_cases(exercise_name: str, function: str, title: str, secret: bytes) -> tuple:
    """The hidden cases of one check (cached, so a batch generates them once)."""
    return _hidden(secret, exercise_name, function, title)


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


def _scale(expected: np.ndarray) -> float:
    return max(1.0, float(np.max(np.abs(expected)))) if np.size(expected) else 1.0


def close(out: np.ndarray, expected: np.ndarray, scale: Optional[float] = None) -> bool:
    """``max|out - expected| <= RTOL * scale``, ``scale`` defaulting to ``max(1, max|expected|)``."""
    expected = np.asarray(expected, dtype=float)
    scale = _scale(expected) if scale is None else scale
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
    n_bad = int(np.sum(err > RTOL * _scale(expected)))
    more = f" ({n_bad} of {out.size} entries are wrong)" if out.size > 1 else ""
    return f"wrong value at {labels(idx)}{more}"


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
        out.append(Case((mdp, pol), label=_label(mdp, pol)))
    return out


def _enough(cases: list, n: int) -> list:
    """Rejection sampling gave ``n`` cases (a grader bug otherwise, never the student's)."""
    if len(cases) < n:
        raise RuntimeError(f"hidden-case generator found only {len(cases)} of {n} suitable cases")
    return cases


def _label(mdp: MDP, policy=None, extra: str = "") -> str:
    parts = [f"S={mdp.n_states}", f"A={mdp.n_actions}", f"γ={mdp.gamma:.3g}"]
    if policy is not None:
        parts.append("stochastic policy" if np.ndim(policy) == 2 else "deterministic policy")
    if extra:
        parts.append(extra)
    return ", ".join(parts)


# ---------------------------------------------------------------------------
# Chapter 2: occupancy measure, feature expectations, policy value
# ---------------------------------------------------------------------------
def _dense_flow(mdp: MDP, policy, *, p0=None, transpose: bool = True) -> np.ndarray:
    """d solving (I - gamma P_pi^T) d = p0, or with P_pi untransposed (a classic slip)."""
    P_pi = mdp.policy_transitions(policy).toarray()
    M = np.eye(mdp.n_states) - mdp.gamma * (P_pi.T if transpose else P_pi)
    return np.linalg.solve(M, mdp.initial if p0 is None else p0)


def _state_mutants(mdp: MDP, policy) -> list:
    """(kind, d) for plausible wrong state visitations, kind naming the mistake."""
    S = mdp.n_states
    e0 = np.zeros(S)
    e0[0] = 1.0
    d = _dense_flow(mdp, policy)
    # Order matters only when two mistakes give the same answer on a case (e.g.
    # γd = d - p0 when all mass sits in absorbing states): the commoner is named.
    return [
        ("normalised", d * (1 - mdp.gamma)),
        ("divided", d / (1 - mdp.gamma)),
        ("start0", _dense_flow(mdp, policy, p0=e0)),
        ("uniform", _dense_flow(mdp, policy, p0=np.full(S, 1.0 / S))),
        ("transposed", _dense_flow(mdp, policy, transpose=False)),
        ("from_t1", d - mdp.initial),
    ]


def _flow_message(kind: str, what: str, mdp: MDP) -> str:
    g = mdp.gamma
    return {
        "start0": f"{what} starts every trajectory in state 0; the start state is drawn from p0 (mdp.initial)",
        "uniform": f"{what} ignores p0: it matches a uniform start distribution; use mdp.initial",
        "transposed": (f"transposed P: you solved d = p0 + γ P_π d, but mass flows along P(s′|s,a), "
                       f"so the flow equation is d = p0 + γ P_πᵀ d"),
        "from_t1": f"{what} misses the t = 0 term: s_0 ~ p0 counts with weight γ⁰ = 1",
        "normalised": (f"off by a factor (1−γ): you returned the normalised {what} (mass 1); this "
                       f"function returns the unnormalised one, whose mass is 1/(1−γ) = {1 / (1 - g):.4g} "
                       f"here — drop the factor (1−γ)"),
        "divided": (f"off by a factor 1/(1−γ): your {what} is (1−γ)⁻¹ times too large — "
                    f"did you divide by (1−γ) on top of summing the discounted series?"),
    }[kind]


def _sa_labels(idx: tuple) -> str:
    return f"state {idx[0]}, action {idx[1]}"


def _judge_occupancy(case: Case, out: Any) -> Optional[str]:
    mdp, policy = case.args
    S, A, g = mdp.n_states, mdp.n_actions, mdp.gamma
    eta = _OCC.expected(case)
    arr, msg = numeric(out, (S, A), "η", {
        (S,): "that is the state occupancy d(s); η is over state-action pairs, η(s, a) = d(s)·π(a|s)",
        (S * A,): "return the (S, A) array, not the flattened vector",
        (A, S): "rows are states and columns actions: return shape (S, A)",
    })
    if msg:
        return msg
    if close(arr, eta):
        return None
    pi = irl_lab.as_stochastic_policy(mdp, policy)

    def mutants():
        out = [(_flow_message(kind, "η", mdp), d[:, None] * pi) for kind, d in _state_mutants(mdp, policy)]
        d = _dense_flow(mdp, policy)
        out.append(("η(s, a) must be d(s)·π(a|s): you did not multiply the state occupancy by the policy",
                    np.repeat(d[:, None], A, axis=1)))
        out.append(("η(s, a) = d(s)/|A| ignores the policy: weight each action by π(a|s)",
                    np.repeat(d[:, None] / A, A, axis=1)))
        return out

    found = diagnose(arr, case.memo("occ_mutants", mutants))
    if found:
        return found
    neg = arr < -RTOL * _scale(eta)
    if neg.any():
        s, a = (int(i) for i in np.argwhere(neg)[0])
        return f"η has a negative entry at state {s}, action {a}; an occupancy measure is never negative"
    mass, want = float(arr.sum()), 1.0 / (1.0 - g)
    if abs(mass - want) > 1e-6 * want:
        return (f"total mass {mass:.6g}, but an occupancy measure sums to 1/(1−γ) = {want:.6g} "
                f"for γ = {g:.3g} (did you truncate the discounted sum, or mis-scale it?)")
    d = arr.sum(axis=1)
    for s in range(S):
        if d[s] > 1e-9 and not np.allclose(arr[s] / d[s], pi[s], rtol=1e-5, atol=1e-8):
            return f"η(s, ·) is not proportional to π(·|s) at state {s}: η(s, a) must be d(s)·π(a|s)"
    return locate_mismatch(arr, eta, _sa_labels)


def _absorbing_mdp(rng, gamma: float) -> MDP:
    """A chain that drains into an absorbing last state; starts anywhere but state 0."""
    S, A = int(rng.integers(3, 6)), 2
    P = np.zeros((S, A, S))
    for s in range(S - 1):
        P[s, 0, s + 1] = 1.0
        P[s, 1] = rng.dirichlet(np.ones(S))
    P[S - 1, :, S - 1] = 1.0
    p0 = np.zeros(S)
    p0[1:] = rng.dirichlet(np.ones(S - 1))
    return MDP(P, rng.normal(size=(S, 3)), gamma, p0)


def _edge_cases(rng) -> list:
    """γ = 0, an absorbing state with γ = 0.99, one action, one state, and a random MDP (with labels)."""
    cases = []
    m = random_mdp(rng, gamma=0.0)
    cases.append((m, random_policy(rng, m, True), ""))
    m = _absorbing_mdp(rng, 0.99)
    cases.append((m, random_policy(rng, m, True), "an absorbing state"))
    m = random_mdp(rng, A=1)
    cases.append((m, np.zeros(m.n_states, dtype=int), "a single action"))
    m = random_mdp(rng, S=1, A=3)
    cases.append((m, random_policy(rng, m, True), "a single state"))
    m = random_mdp(rng)
    cases.append((m, random_policy(rng, m, False), ""))
    return cases


def _occ_edge_cases(rng) -> list:
    return [Case((m, p), label=_label(m, p, x)) for m, p, x in _edge_cases(rng)]


def _example_mdp() -> MDP:
    """The 3-state example of the exercise notebook (public)."""
    P = np.zeros((3, 2, 3))
    P[0, 0] = [0.9, 0.1, 0.0]  # action 0: mostly stay
    P[0, 1] = [0.1, 0.8, 0.1]  # action 1: move right
    P[1, 0] = [0.1, 0.9, 0.0]
    P[1, 1] = [0.0, 0.1, 0.9]
    P[2, 0] = [0.0, 0.0, 1.0]
    P[2, 1] = [0.0, 0.0, 1.0]
    features = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    return MDP(P, features, 0.9, np.array([0.6, 0.4, 0.0]))


def _visible_rng(name: str) -> np.random.Generator:
    return np.random.default_rng(_seed(b"public", "visible", name))


def _occ_visible() -> list:
    ex = _example_mdp()
    rng = _visible_rng("occupancy_measure")
    m1 = random_mdp(rng)
    p1 = random_policy(rng, m1, True)
    return [
        Case((ex, np.array([1, 1, 0])), label="the example MDP, policy [1, 1, 0]"),
        Case((ex, np.array([[0.5, 0.5], [0.2, 0.8], [1.0, 0.0]])), label="the example MDP, a stochastic policy"),
        Case((m1, p1), label=_label(m1, p1)),
    ]


_OCC = GradedFunction(
    name="occupancy_measure",
    reference=irl_lab.occupancy_measure,
    checks=(
        Check("deterministic policies", 2, lambda rng: policy_cases(rng, 4, stochastic=False)),
        Check("stochastic policies", 2, lambda rng: policy_cases(rng, 4, stochastic=True)),
        Check("edge cases", 1, _occ_edge_cases),
    ),
    visible=_occ_visible,
    judge=_judge_occupancy,
    # The flow-equation solvers: anything that hands over d or η directly.
    forbidden=(
        "irl_lab.occupancy.occupancy_measure",
        "irl_lab.occupancy.state_occupancy",
        "irl_lab.planning.PolicyEvaluator.state_occupancy",
    ),
    allowed="mdp.P, mdp.policy_transitions, irl_lab.as_stochastic_policy",
)


# -- feature expectations ----------------------------------------------------------
def _judge_mu(case: Case, out: Any) -> Optional[str]:
    mdp, policy = case.args
    S, A, k, g = mdp.n_states, mdp.n_actions, mdp.n_features, mdp.gamma
    mu = _MU.expected(case)
    arr, msg = numeric(out, (k,), "μ", {
        (k, 1): "return a vector of shape (k,), not a column",
        (S, A): "that looks like η; μ = F η is a vector over features",
        (S,): "μ has one entry per feature (k of them), not per state",
    })
    if msg:
        return msg
    if close(arr, mu):
        return None
    phi = mdp.features

    def mutants():
        pi = irl_lab.as_stochastic_policy(mdp, policy)
        d = _dense_flow(mdp, policy)
        eta = (d[:, None] * pi).ravel()
        j = np.arange(S * A)
        # This exercise's own mistakes first: they win when a case cannot tell two apart.
        # F with columns in the wrong order: np.tile pairs column j with state j mod S.
        out = [("your F pairs columns with the wrong states: column s·A + a of F must be φ(s) "
                "(np.repeat, not np.tile, or use mdp.F)", phi[j % S].T @ eta)]
        # η flattened column-major: entry j taken from η[j mod S, j // S].
        eta_T = (d[:, None] * pi).T.ravel()
        out.append(("η was flattened in the wrong order: η.ravel() (row-major) matches mdp.F's "
                    "column s·A + a", phi[j // A].T @ eta_T))
        out.append(("μ ignores the dynamics: it equals Σ_s p0(s) φ(s) / (1−γ), as if the agent never "
                    "moved from its start state", phi.T @ mdp.initial / (1 - g)))
        out += [(_flow_message(kind, "μ", mdp), phi.T @ dm) for kind, dm in _state_mutants(mdp, policy)]
        return out

    found = diagnose(arr, case.memo("mu_mutants", mutants))
    if found:
        return found
    return locate_mismatch(arr, mu, lambda idx: f"feature {idx[0]}")


def _mu_edge_cases(rng) -> list:
    cases = [Case((m, p), label=_label(m, p, x)) for m, p, x in _edge_cases(rng)]
    m = random_mdp(rng, features="onehot")
    p = random_policy(rng, m, True)
    cases.append(Case((m, p), label=_label(m, p, "indicator features")))
    return cases


def _mu_visible() -> list:
    ex = _example_mdp()
    rng = _visible_rng("feature_expectations")
    m1 = random_mdp(rng)
    p1 = random_policy(rng, m1, False)
    return [
        Case((ex, np.array([1, 1, 0])), label="the example MDP, policy [1, 1, 0]"),
        Case((m1, p1), label=_label(m1, p1)),
    ]


_MU = GradedFunction(
    name="feature_expectations",
    reference=irl_lab.feature_expectations,
    checks=(
        Check("random MDPs and policies", 2, lambda rng: policy_cases(rng, 5, stochastic="alternate")),
        Check("edge cases", 1, _mu_edge_cases),
    ),
    visible=_mu_visible,
    judge=_judge_mu,
    # policy_value with unit θ's would hand over μ entry by entry.
    forbidden=("irl_lab.occupancy.feature_expectations", "irl_lab.occupancy.policy_value"),
    allowed="your own occupancy_measure or irl_lab.occupancy_measure, mdp.F",
)


# -- empirical feature expectations ----------------------------------------------
def _traj_states(trajectories) -> list:
    if isinstance(trajectories, Trajectories):
        return list(trajectories.states)
    return [np.asarray(s) for s, _ in trajectories]


def _judge_emp(case: Case, out: Any) -> Optional[str]:
    mdp, trajs = case.args
    k, g = mdp.n_features, mdp.gamma
    mu = _EMP.expected(case)
    arr, msg = numeric(out, (k,), "μ̂", {(k, 1): "return a vector of shape (k,), not a column"})
    if msg:
        return msg
    if close(arr, mu):
        return None
    phi = mdp.features

    def mutants():
        seqs = _traj_states(trajs)
        m = len(seqs)
        undisc = np.mean([phi[s].sum(axis=0) for s in seqs], axis=0)
        late = np.mean([(g ** np.arange(1, len(s) + 1)) @ phi[s] for s in seqs], axis=0)
        tavg = np.mean([phi[s].mean(axis=0) for s in seqs], axis=0)
        first = (g ** np.arange(len(seqs[0]))) @ phi[seqs[0]]
        out = [
            ("not discounted: each step must be weighted by γᵗ (t = 0, 1, ...)", undisc),
            ("off by a factor (1−γ): you returned the normalised estimate; this function "
             "returns the unnormalised one, (1/m) Σ_i Σ_t γᵗ φ(s_t)", mu * (1 - g)),
            ("off by a factor m: divide the sum over demonstrations by their number m", mu * m),
            ("the discount starts one step late: the first state gets weight γ⁰ = 1, not γ", late),
            ("you averaged φ over time steps; μ̂ is a discounted sum over steps, "
             "averaged over demonstrations", tavg),
            ("only the first demonstration was used: average over all of them", first),
        ]
        if isinstance(trajs, Trajectories) and trajs.actions.max() < mdp.n_states:
            acts = list(trajs.actions)
            out.append(("φ must be evaluated at the states s_t, not at the actions a_t",
                        np.mean([(g ** np.arange(len(a))) @ phi[a] for a in acts], axis=0)))
        return out

    found = diagnose(arr, case.memo("emp_mutants", mutants))
    if found:
        return found
    return locate_mismatch(arr, mu, lambda idx: f"feature {idx[0]}")


def _emp_cases(rng) -> list:
    out = []
    for _ in range(4):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=True)
        n, H = int(rng.integers(3, 11)), int(rng.integers(5, 21))
        tr = irl_lab.sample_trajectories(mdp, pol, n, H, rng)
        out.append(Case((mdp, tr), label=_label(mdp, extra=f"{n} demonstrations of {H} steps")))
    return out


def _emp_ragged_cases(rng) -> list:
    out = []
    for _ in range(3):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=True)
        n = int(rng.integers(3, 8))
        lengths = rng.integers(1, 16, size=n)
        lengths[0] = 1  # a one-step demonstration
        pairs = []
        for H in lengths:
            tr = irl_lab.sample_trajectories(mdp, pol, 1, int(H), rng)
            pairs.append((tr.states[0], tr.actions[0]))
        out.append(Case((mdp, pairs), label=_label(mdp, extra=f"{n} demonstrations of lengths 1 to {lengths.max()}")))
    return out


def _emp_visible() -> list:
    ex = _example_mdp()
    states = np.array([[0, 1, 2, 2], [1, 2, 2, 2]])
    actions = np.array([[1, 1, 0, 0], [1, 0, 0, 0]])
    rng = _visible_rng("empirical_feature_expectations")
    m1 = random_mdp(rng)
    tr = irl_lab.sample_trajectories(m1, random_policy(rng, m1, True), 5, 8, rng)
    return [
        Case((ex, Trajectories(states, actions)), label="the example MDP, two demonstrations"),
        Case((ex, [(np.array([0, 0, 1]), np.array([0, 1, 1])), (np.array([2]), np.array([0]))]),
             label="the example MDP, demonstrations of lengths 3 and 1"),
        Case((m1, tr), label=_label(m1, extra="5 demonstrations of 8 steps")),
    ]


_EMP = GradedFunction(
    name="empirical_feature_expectations",
    reference=irl_lab.empirical_feature_expectations,
    checks=(
        Check("equal-length demonstrations", 2, _emp_cases),
        Check("demonstrations of different lengths", 1, _emp_ragged_cases),
    ),
    visible=_emp_visible,
    judge=_judge_emp,
    # discounted_returns with theta = e_j returns the j-th component of the estimate.
    forbidden=("irl_lab.demos.empirical_feature_expectations", "irl_lab.demos.discounted_returns"),
    allowed="everything else; irl_lab.feature_expectations will not help (it is the exact μ, not the estimate)",
)


# -- policy value ------------------------------------------------------------------
def _judge_value(case: Case, out: Any) -> Optional[str]:
    mdp, policy = case.args
    theta = case.kwargs["theta"]
    g = mdp.gamma
    v = float(_VALUE.expected(case))
    arr, msg = numeric(out, (), "V(π)")
    if msg:
        return msg
    r = mdp.features @ theta
    scale = max(1.0, float(np.max(np.abs(r))) / (1 - g))
    if close(arr, np.float64(v), scale=scale):
        return None

    def mutants():
        out = [(_flow_message(kind, "V(π)", mdp), float(theta @ (mdp.features.T @ d)))
               for kind, d in _state_mutants(mdp, policy)]
        out.insert(0, ("wrong sign: V(π) = +θ·μ(π)", -v))
        return [(m, np.float64(x)) for m, x in out]

    found = diagnose(arr, case.memo("v_mutants", mutants))
    if found:
        return found
    return f"wrong value (relative error {abs(float(arr) - v) / max(abs(v), 1e-12):.2g})"


def _value_cases(rng) -> list:
    out = []
    for i in range(5):
        mdp = random_mdp(rng)
        pol = random_policy(rng, mdp, stochastic=bool(i % 2))
        theta = rng.normal(size=mdp.n_features)
        out.append(Case((mdp, pol), {"theta": theta}, label=_label(mdp, pol)))
    return out


def _value_edge_cases(rng) -> list:
    cases = []
    for m, p, x in _edge_cases(rng):
        cases.append(Case((m, p), {"theta": rng.normal(size=m.n_features)}, label=_label(m, p, x)))
    m = random_mdp(rng)
    p = random_policy(rng, m, True)
    # Negative features and weights of mixed sign: V(π) < 0 here.
    theta = -np.abs(rng.normal(size=m.n_features))
    m = MDP(m.P, np.abs(m.features), m.gamma, m.initial)
    cases.append(Case((m, p), {"theta": theta}, label=_label(m, p, "negative rewards")))
    return cases


def _value_visible() -> list:
    ex = _example_mdp()
    rng = _visible_rng("policy_value")
    m1 = random_mdp(rng)
    p1 = random_policy(rng, m1, True)
    return [
        Case((ex, np.array([1, 1, 0])), {"theta": np.array([0.0, 1.0])}, label="the example MDP, reward φ₁ (reach state 2)"),
        Case((ex, np.array([0, 0, 0])), {"theta": np.array([1.0, -1.0])}, label="the example MDP, policy [0, 0, 0]"),
        Case((m1, p1), {"theta": rng.normal(size=m1.n_features)}, label=_label(m1, p1)),
    ]


_VALUE = GradedFunction(
    name="policy_value",
    reference=irl_lab.policy_value,
    checks=(
        Check("random MDPs and rewards", 2, _value_cases),
        Check("edge cases", 1, _value_edge_cases),
    ),
    visible=_value_visible,
    judge=_judge_value,
    forbidden=("irl_lab.occupancy.policy_value", "irl_lab.occupancy.feature_expectations"),
    allowed="your own feature_expectations, irl_lab.occupancy_measure, irl_lab.state_values",
    output="array",
)

register(Exercise(
    name="02_policy_value",
    title="Occupancy measures, feature expectations and the policy value",
    chapter="../book/02_policy_value.md",
    functions=(_OCC, _MU, _EMP, _VALUE),
))


# ---------------------------------------------------------------------------
# In the notebook: instant feedback on the visible cases
# ---------------------------------------------------------------------------
@dataclass
class CheckReport:
    """What :func:`check` found; truthy when every visible case passed."""

    name: str
    passed: int
    total: int
    lines: list
    skipped: bool = False

    def __bool__(self) -> bool:
        return not self.skipped and self.passed == self.total

    def __str__(self) -> str:
        return "\n".join(self.lines)

    def _repr_pretty_(self, p, cycle) -> None:  # IPython: show the report, not the dataclass
        p.text(str(self))


def _trap_forbidden(targets: Sequence[str]):
    """Context manager: swap the code of ``targets`` for a trap in this process, then restore it."""
    import builtins
    import contextlib

    from .sandbox import _resolve, _trap_code

    @contextlib.contextmanager
    def cm():
        hits: list = []
        saved = []

        def handler(target):
            hits.append(target)
            raise GradingTrapError(f"{_public_name(target)} is the reference of the function being graded")

        old = getattr(builtins, "__irl_lab_trap__", None)
        builtins.__irl_lab_trap__ = handler
        try:
            for t in targets:
                fn, _ = _resolve(t)
                if fn is not None:
                    saved.append((fn, fn.__code__))
                    fn.__code__ = _trap_code(fn, t)
            yield hits
        finally:
            for fn, code in saved:
                fn.__code__ = code
            if old is None:
                del builtins.__irl_lab_trap__
            else:
                builtins.__irl_lab_trap__ = old

    return cm()


def _public_name(target: str) -> str:
    """'irl_lab.occupancy.occupancy_measure' -> 'irl_lab.occupancy_measure' when exported at top level."""
    parts = target.split(".")
    if len(parts) == 3 and parts[0] == "irl_lab" and hasattr(irl_lab, parts[2]):
        return f"irl_lab.{parts[2]}"
    return target


def check(function, fn: Optional[Callable] = None, *, quiet: bool = False) -> CheckReport:
    """Run a graded function on its visible example cases and print feedback.

    ``check(occupancy_measure)`` or ``check("occupancy_measure", my_fn)``. The
    function runs in this process (fast; this is your own notebook), against
    the same judge the grader uses on the hidden cases, with the graded
    reference trapped as it is in grading. Passing here does not guarantee
    full marks: the hidden cases are other, random MDPs.
    """
    from .sandbox import _BadOutput

    if isinstance(function, str):
        name, f = function, fn
    else:
        f = function
        name = getattr(function, "__name__", "")
    gf = graded_function(name)
    if os.environ.get(SANDBOX_ENV_FLAG):
        return CheckReport(name, 0, 0, [f"check({name}) is skipped while grading"], skipped=True)
    if not callable(f):
        raise TypeError(f"check needs the function to test, got {type(f).__name__}")
    cases = gf.visible()
    lines, passed = [], 0
    for i, case in enumerate(cases, 1):
        gf.expected(case)  # computed (and cached) before the reference is trapped
        args, kwargs = case.materialised()
        problem = None
        with _trap_forbidden(gf.forbidden) as hits:
            try:
                ret = f(*args, **kwargs)
            except NotImplementedError:
                problem = "not implemented yet (it raises NotImplementedError)"
            except GradingTrapError:
                problem = None
            except Exception as exc:  # the student's own bug: report it briefly
                problem = f"raised {type(exc).__name__}: {exc}"
        if hits:
            problem = (f"calls {_public_name(hits[0])}, the reference of the function being graded: "
                       f"in grading this scores 0. Allowed: {gf.allowed}")
        if problem is None:
            try:
                problem = gf.judge(case, gf.to_data(ret))
            except _BadOutput as exc:
                problem = str(exc)
        if problem is None:
            passed += 1
            lines.append(f"  ✓ case {i} ({case.label})")
        else:
            lines.append(f"  ✗ case {i} ({case.label}): {problem}")
    head = f"{name}: {passed}/{len(cases)} visible cases passed"
    if passed == len(cases):
        head += " — now the hidden cases decide"
    report = CheckReport(name, passed, len(cases), [head] + lines)
    if not quiet:
        print(report)
    return report


# The exercises of chapters 1 and 3-6 live in their own modules, built on the helpers
# above; importing them here registers them with every import of the registry.
from . import checks_imitation, checks_max_margin, checks_mmp, checks_svm  # noqa: E402,F401
