"""A class's gradebook and feedback: one row and one feedback file per student.

``python -m irl_lab.grading grade CLASS/ --csv gradebook.csv --feedback feedback/``
where ``CLASS/`` holds one folder per student (``alice/02_policy_value.ipynb``,
``alice/05_max_margin_irl.ipynb``, ``bob/02_policy_value.ipynb``; a notebook
directly in ``CLASS/``, ``carol.ipynb``, is carol's).

* The CSV has a ``student`` column, one column per exercise (its name, e.g.
  ``02_policy_value``), with ``--per-function`` one more per graded function
  (``02_policy_value.occupancy_measure``), and ``total``. An exercise a student
  did not submit is an empty cell (counted as 0 in ``total``). It is UTF-8 with
  a byte-order mark and ASCII headers, so Excel and Google Sheets open it
  cleanly, whatever the students' names.
* The feedback folder gets one self-contained HTML page per student with every
  check of every exercise, its points and message, and the notes on running
  the notebook, like nbgrader's ``generate_feedback``.

If a student has several notebooks of one exercise, the gradebook keeps the
best score and the feedback shows every one of them.
"""
from __future__ import annotations

import csv
import html
import io
import re
from pathlib import Path
from typing import Optional, Sequence

from . import checks as C
from .intake import student_of

__all__ = ["Gradebook", "write_csv", "write_feedback"]


def _fmt(x: float) -> str:
    return f"{x:g}"


class Gradebook:
    """Submission results grouped by student and exercise."""

    def __init__(self, results: Sequence, students: Optional[Sequence[str]] = None):
        """``students[i]`` is whose ``results[i]`` is (default: :func:`intake.student_of` its name)."""
        self.by_student: dict = {}
        students = list(students) if students is not None else [student_of(r.submission) for r in results]
        for r, who in zip(results, students):
            self.by_student.setdefault(who, {}).setdefault(r.exercise, []).append(r)
        names = {r.exercise for r in results if r.exercise}
        self.exercises = [C.exercise(n) for n in sorted(names)]

    @property
    def students(self) -> list:
        return sorted(self.by_student, key=lambda s: (s.casefold(), s))

    def best(self, student: str, exercise: str):
        """The best-scoring result of ``student`` for ``exercise``, or None if not submitted."""
        rs = self.by_student.get(student, {}).get(exercise, [])
        return max(rs, key=lambda r: (r.score, r.submission), default=None)

    def total(self, student: str) -> float:
        return float(sum(r.score for r in (self.best(student, e.name) for e in self.exercises) if r))

    @property
    def max_total(self) -> float:
        return float(sum(e.points for e in self.exercises))

    def header(self, per_function: bool = False) -> list:
        cols = ["student"]
        for e in self.exercises:
            cols.append(e.name)
            if per_function:
                cols += [f"{e.name}.{f.name}" for f in e.functions]
        cols.append("total")
        cols.append("copied_code")  # for the instructor: see irl_lab/grading/similarity.py
        bad = [c for c in cols if not c.isascii()]
        if bad:  # exercise and function names are Python identifiers: this is a registry bug
            raise ValueError(f"gradebook headers must be ASCII: {bad}")
        return cols

    def rows(self, per_function: bool = False) -> list:
        out = []
        for s in self.students:
            row = [s]
            for e in self.exercises:
                r = self.best(s, e.name)
                row.append(_fmt(r.score) if r else "")
                if per_function:
                    for f in e.functions:
                        row.append(_fmt(sum(c.score for c in r.checks if c.function == f.name)) if r else "")
            row.append(_fmt(self.total(s)))
            row.append(" | ".join(c for e in self.exercises for r in self.by_student.get(s, {}).get(e.name, [])
                                  for c in getattr(r, "copied", [])))
            out.append(row)
        return out


def write_csv(results: Sequence, path: Path, *, per_function: bool = False,
              gb: Optional[Gradebook] = None) -> Gradebook:
    """One row per student (see the module docstring); returns the gradebook."""
    from .runner import write_atomic

    gb = gb or Gradebook(results)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")  # RFC 4180, as spreadsheets write it
    w.writerow(gb.header(per_function))
    w.writerows(gb.rows(per_function))
    write_atomic(Path(path), "\ufeff" + buf.getvalue())  # the BOM tells Excel it is UTF-8
    return gb


# ---------------------------------------------------------------------------
# Feedback pages
# ---------------------------------------------------------------------------
_CSS = """body{font:15px/1.45 system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;color:#222}
table{border-collapse:collapse;width:100%;margin:.5rem 0 1.5rem}th,td{border:1px solid #ccc;padding:.3rem .5rem;
text-align:left;vertical-align:top}th{background:#f3f3f3}.passed{color:#176b2c}.failed{color:#a1161b}
td.pts{white-space:nowrap;text-align:right}code{background:#f6f6f6;padding:0 .2rem}"""


def _safe_filename(student: str) -> str:
    name = re.sub(r"[^\w.-]+", "_", student, flags=re.UNICODE).strip("._") or "student"
    return name[:100]


def feedback_html(gb: Gradebook, student: str) -> str:
    """A self-contained HTML page with every check and message of ``student``'s submissions."""
    e = html.escape
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>Feedback for {e(student)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Feedback for {e(student)}</h1>",
             f"<p><strong>Total: {_fmt(gb.total(student))} / {_fmt(gb.max_total)} points</strong></p>"]
    for ex in gb.exercises:
        rs = sorted(gb.by_student.get(student, {}).get(ex.name, []), key=lambda r: r.submission)
        parts.append(f"<h2>{e(ex.name)}: {e(ex.title)}</h2>")
        if not rs:
            parts.append(f"<p>Not submitted (0 / {_fmt(ex.points)} points).</p>")
            continue
        best = gb.best(student, ex.name)
        for r in rs:
            kept = " (this one counts: the best of your notebooks)" if len(rs) > 1 and r is best else ""
            parts.append(f"<h3><code>{e(r.submission)}</code>: {_fmt(r.score)} / {_fmt(r.max_score)} points{kept}</h3>")
            parts.append("<table><tr><th>function</th><th>check</th><th>points</th><th>result</th></tr>")
            for c in r.checks:
                status = "passed" if c.passed else "failed"
                parts.append(f"<tr><td><code>{e(c.function)}</code></td><td>{e(c.title)}</td>"
                             f"<td class=\"pts\">{_fmt(c.score)} / {_fmt(c.points)}</td>"
                             f"<td class=\"{status}\">{status}: {e(c.output)}</td></tr>")
            parts.append("</table>")
            if r.notes:
                parts.append("<p>Notes on running your notebook (the grader runs every cell, "
                             "skipping failed ones):</p><ul>")
                parts += [f"<li>{e(n)}</li>" for n in r.notes]
                parts.append("</ul>")
            if r.grader_error:
                parts.append(f"<p class=\"failed\">A grader error occurred (not your fault; your instructor "
                             f"knows): {e(r.grader_error)}</p>")
    ungraded = sorted(gb.by_student.get(student, {}).get("", []), key=lambda r: r.submission)
    if ungraded:
        parts.append("<h2>Notebooks that could not be graded</h2><ul>")
        parts += [f"<li><code>{e(r.submission)}</code>: {e('; '.join(r.notes) or 'no reason given')}</li>"
                  for r in ungraded]
        parts.append("</ul>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_feedback(results: Sequence, folder: Path, gb: Optional[Gradebook] = None) -> list:
    """Write ``folder/<student>.html`` for every student; returns the paths written."""
    from .runner import write_atomic

    gb = gb or Gradebook(results)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written, used = [], set()
    for s in gb.students:
        base = _safe_filename(s)
        name, k = base, 1
        while name.casefold() in used:  # two names that sanitise alike keep apart
            k += 1
            name = f"{base}-{k}"
        used.add(name.casefold())
        path = folder / f"{name}.html"
        write_atomic(path, feedback_html(gb, s))
        written.append(path)
    return written
