"""Shared by the per-chapter exercise tests (test_exercises_NN.py): grading a table of wrong
submissions and asserting that each gets exactly the partial score and the reasons intended."""
from __future__ import annotations

import hashlib

import numpy as np

from irl_lab.grading import checks as C
from irl_lab.grading.sandbox import encode_value

from ._support import SECRET, SUBMISSIONS, by_check, grade


def grade_wrong(exercise: str, table: dict) -> dict:
    """Grade ``submissions/wrong/<name>.py`` for every name of ``table``: {name: result}."""
    names = sorted(table)
    results = grade([SUBMISSIONS / "wrong" / f"{n}.py" for n in names], exercise=exercise, names=names)
    return dict(zip(names, results))


def expected_failures(ex: C.Exercise, spec: dict) -> dict:
    """{check name: phrase} from a spec keyed by check name ("fn: title") or by function name."""
    out = {}
    for f in ex.functions:
        for c in f.checks:
            name = f"{f.name}: {c.title}"
            for key, phrase in spec.items():
                if key in (name, f.name):
                    out[name] = phrase
    unknown = [k for k in spec if k not in {f.name for f in ex.functions}
               and k not in {f"{f.name}: {c.title}" for f in ex.functions for c in f.checks}]
    assert not unknown, f"the spec names no check of {ex.name}: {unknown}"
    return out


def assert_graded_as(res, ex: C.Exercise, spec: dict) -> None:
    """Every check named by ``spec`` scores 0 with its phrase in the feedback; every other passes.

    A phrase may be a tuple of alternatives, or None for a check that the mistake may or may
    not show on (hidden cases vary per submission, and some mistakes are invisible on some).
    """
    failing = expected_failures(ex, spec)
    checks = by_check(res)
    assert set(checks) == {f"{f.name}: {c.title}" for f in ex.functions for c in f.checks}
    lost = 0.0
    for name, chk in checks.items():
        phrase = failing.get(name, "")
        if name in failing and phrase is None:
            lost += chk.points - chk.score
        elif name in failing:
            assert chk.score == 0, f"{name} should fail: {chk.output}"
            alternatives = phrase if isinstance(phrase, tuple) else (phrase,)
            assert any(a in chk.output for a in alternatives), f"{name}: {chk.output!r}"
            lost += chk.points
        else:
            assert chk.passed, f"{name} should pass: {chk.output}"
    assert res.score == ex.points - lost
    assert res.grader_error is None and res.incidents == 0


def fingerprint(case: C.Case) -> str:
    """A hash of everything a case sends to the sandbox."""
    tree, arrays = encode_value({"args": case.args, "kwargs": case.kwargs})
    h = hashlib.sha256(repr(tree).encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def assert_hidden_cases_are_secret(ex: C.Exercise) -> None:
    """Hidden cases are a function of the secret, differ between secrets and from the visible cases."""
    def prints(secret):
        return [fingerprint(case) for f in ex.functions for c in f.checks
                for case in C.hidden_cases(ex.name, f.name, c.title, secret, submission="a notebook")]

    a, b, other = prints(SECRET), prints(SECRET), prints(b"another secret")
    assert a == b
    assert not set(a) & set(other)
    visible = {fingerprint(case) for f in ex.functions for case in f.visible()}
    assert not set(a) & visible
    assert len(set(a)) == len(a), "two hidden cases are identical"
