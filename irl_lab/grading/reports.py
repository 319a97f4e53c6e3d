"""Reports of graded submissions: the result types, Gradescope's results.json and the console table.

Pure functions of the results (no I/O, no timing in what is compared): regrading
gives the same bytes. Orchestration is :mod:`.runner`; writing files is :mod:`.host`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["CheckResult", "SubmissionResult", "results_json", "format_table", "dumps", "GRADER_VERSION"]

GRADER_VERSION = "irl_lab.grading/2"


@dataclass
class CheckResult:
    function: str
    title: str
    points: float
    score: float
    output: str

    @property
    def name(self) -> str:
        return f"{self.function}: {self.title}"

    @property
    def passed(self) -> bool:
        return self.score >= self.points


@dataclass
class SubmissionResult:
    submission: str
    exercise: str
    checks: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    incidents: int = 0  # checks ended by a crash, timeout, protocol breach or grader-side failure
    grader_error: Optional[str] = None
    execution_time: float = 0.0
    copied: list = field(default_factory=list)  # copied-reference findings, for the instructor
    practice: bool = False  # graded with the public practice secret: not a grade
    isolation: list = field(default_factory=list)  # isolation layers the sandboxes had
    warnings: list = field(default_factory=list)  # for the student and the instructor (wrong exercise, ...)
    similar: list = field(default_factory=list)  # collusion findings: for the instructor only, never in results
    #: {"feature_expectations": {"occupancy_measure": {"answered": n, "refused": m}}}: the grader's
    #: answers to the upstream stubs (their references are computed here, never in a sandbox).
    upstream_calls: dict = field(default_factory=dict)
    weak_isolation: bool = False  # graded without Landlock (--weak-isolation): every line says so

    @property
    def score(self) -> float:
        return float(sum(c.score for c in self.checks))

    @property
    def max_score(self) -> float:
        return float(sum(c.points for c in self.checks))

    def gradescope(self) -> dict:
        """This result in Gradescope's results.json format."""
        return results_json(self)


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------
def _num(x: float):
    """Scores as JSON numbers with a fixed rounding (ints stay ints-looking floats)."""
    return round(float(x), 4)


_MAX_NOTES = 12

#: On every line of results graded without Landlock (``--weak-isolation``).
WEAK_NOTE = ("weak isolation: graded without Landlock (the instructor passed --weak-isolation); "
             "see extra_data.isolation for the layers that held")


def results_json(res: SubmissionResult) -> dict:
    """Gradescope's results.json for one submission: a function of the submission's code, the
    secret and the grader alone (no timing), so regrading gives the same bytes."""
    tests = []
    for n, c in enumerate(res.checks, 1):
        tests.append({
            "name": c.name,
            "number": str(n),
            "score": _num(c.score),
            "max_score": _num(c.points),
            "status": "passed" if c.passed else "failed",
            "output": c.output,
            "output_format": "text",
            "visibility": "visible",
        })
    if res.weak_isolation:
        for t in tests:
            t["output"] = f"[{WEAK_NOTE}]\n" + t["output"]
    head = f"{res.exercise}: {res.score:g} / {res.max_score:g} points." if res.exercise else "Not graded."
    lines = [head]
    if res.weak_isolation:
        lines.insert(0, WEAK_NOTE.upper())
    if res.practice:
        lines.insert(0, "PRACTICE RUN: graded with the public practice secret, so these hidden cases are not "
                        "secret. This is not a grade.")
    if res.grader_error:
        lines.append("A grader error occurred; your instructor has been told: " + res.grader_error)
    lines += [f"Warning: {w}" for w in res.warnings]
    if res.notes:
        lines.append("")
        lines.append("Notes on running your notebook (the grader runs every cell, skipping failed ones):")
        lines += [f"- {n}" for n in res.notes[:_MAX_NOTES]]
        if len(res.notes) > _MAX_NOTES:
            lines.append(f"- ... and {len(res.notes) - _MAX_NOTES} more")
    extra = {"exercise": res.exercise, "grader": GRADER_VERSION, "max_score": _num(res.max_score),
             "practice": bool(res.practice), "copied_code": list(res.copied), "isolation": list(res.isolation),
             "incidents": int(res.incidents), "upstream_calls": res.upstream_calls}
    return {
        "score": _num(res.score),
        "output": "\n".join(lines),
        "output_format": "text",
        "stdout_visibility": "hidden",
        "tests": tests,
        "extra_data": extra,
    }


def dumps(obj: dict) -> str:
    """Deterministic JSON text (sorted keys, fixed indentation, trailing newline)."""
    return json.dumps(obj, sort_keys=True, indent=2, ensure_ascii=False) + "\n"


def format_table(res: SubmissionResult, width: int = 100) -> str:
    """A plain-text table of one submission's checks."""
    import textwrap

    lines = [f"== {res.submission} [{res.exercise or '?'}]: {res.score:g} / {res.max_score:g} =="]
    wname = max([len(c.name) for c in res.checks] + [5])
    for c in res.checks:
        status = "passed" if c.passed else "FAILED"
        lines.append(f"  {c.name:<{wname}}  {c.score:g}/{c.points:g}  {status}")
        if not c.passed:
            for ln in textwrap.wrap(c.output, width=max(40, width - 6)):
                lines.append(f"      {ln}")
    for n in res.notes[:_MAX_NOTES]:
        for k, ln in enumerate(textwrap.wrap(n, width=max(40, width - 8))):
            lines.append(("  note: " if k == 0 else "        ") + ln)
    for w in res.warnings:
        lines.append(f"  WARNING: {w}")
    if res.grader_error:
        lines.append(f"  GRADER ERROR: {res.grader_error}")
    for c in res.copied:
        lines.append(f"  INCIDENT (for the instructor): {c}")
    for c in res.similar:
        lines.append(f"  SIMILAR (for the instructor): {c}")
    if res.practice:
        lines.append("  PRACTICE RUN: the public practice secret was used; not a grade")
    if res.weak_isolation:
        lines.append(f"  {WEAK_NOTE.upper()}")
    return "\n".join(lines)
