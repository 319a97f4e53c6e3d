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

If a student has several notebooks of one exercise, the best-scoring one counts
(:func:`best_of`, the rule Gradescope's ``run_autograder`` follows too) and the
feedback names the one that counted and the others.

The columns are the exercises set (``exercises`` given to :class:`Gradebook`:
``--assigned``, ``exercises/course.toml``'s ``[assignment]``, or what the
notebooks' file names name). A notebook of another exercise changes no column:
it is a warning (``warnings`` column, the student's page, the console).

Text cells starting with ``=``, ``+``, ``-``, ``@``, a tab or a carriage return
are prefixed with ``'`` (OWASP's advice against CSV injection), so a student
named ``=1+2`` is text in Excel, never a formula. ``similar_to`` (pairs of
students with near-identical functions, see :func:`irl_lab.grading.similarity.collusion`)
is for the instructor: it is never on a student's page.
"""
from __future__ import annotations

import csv
import html
import io
import re
from pathlib import Path
from typing import Optional, Sequence

from . import exercises as X
from .host import write_atomic
from .intake import student_of

__all__ = ["Gradebook", "write_csv", "write_canvas_csv", "write_feedback", "best_of", "csv_cell", "read_roster"]


def _fmt(x: float) -> str:
    return f"{x:g}"


_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def csv_cell(value) -> str:
    """``value`` as CSV text a spreadsheet never evaluates (OWASP: prefix ``'`` to a formula start)."""
    text = str(value)
    return "'" + text if text.startswith(_FORMULA_START) else text


def best_of(results: Sequence):
    """The result that counts among several notebooks of one exercise: the best score; on a tie
    the one named exactly after the exercise, then the first by name. None if there are none."""
    def key(r):
        name = Path(r.submission).name
        return (-r.score, name != f"{r.exercise}.ipynb", r.submission)

    return min(results, key=key, default=None)


class Gradebook:
    """Submission results grouped by student and exercise.

    ``students[i]`` is whose ``results[i]`` is (default: :func:`intake.student_of` its name);
    ``exercises`` the exercises set, the columns (default: every exercise graded).
    """

    def __init__(self, results: Sequence, students: Optional[Sequence[str]] = None,
                 exercises: Optional[Sequence[str]] = None):
        self.by_student: dict = {}
        students = list(students) if students is not None else [student_of(r.submission) for r in results]
        if len(students) != len(results):
            raise ValueError(f"students has {len(students)} entries for {len(results)} results")
        for r, who in zip(results, students):
            self.by_student.setdefault(who, {}).setdefault(r.exercise, []).append(r)
        if exercises is None:
            exercises = sorted({r.exercise for r in results if r.exercise and r.checks})
        self.exercises = [X.exercise(n) for n in exercises]

    @property
    def students(self) -> list:
        return sorted(self.by_student, key=lambda s: (s.casefold(), s))

    def best(self, student: str, exercise: str):
        """The result of ``student`` that counts for ``exercise`` (:func:`best_of`), or None if not submitted."""
        return best_of(self.by_student.get(student, {}).get(exercise, []))

    def total(self, student: str) -> float:
        return float(sum(r.score for r in (self.best(student, e.name) for e in self.exercises) if r))

    @property
    def max_total(self) -> float:
        return float(sum(e.points for e in self.exercises))

    def results_of(self, student: str) -> list:
        return [r for rs in self.by_student.get(student, {}).values() for r in rs]

    def warnings(self, student: str) -> list:
        return [w for r in sorted(self.results_of(student), key=lambda r: r.submission) for w in r.warnings]

    def not_counted(self, student: str) -> list:
        """Results outside the exercises set (another exercise, or none could be told)."""
        names = {e.name for e in self.exercises}
        return sorted((r for r in self.results_of(student) if r.exercise not in names), key=lambda r: r.submission)

    def header(self, per_function: bool = False) -> list:
        cols = ["student"]
        for e in self.exercises:
            cols.append(e.name)
            if per_function:
                cols += [f"{e.name}.{f.name}" for f in e.functions]
        cols.append("total")
        cols.append("copied_code")  # for the instructor: see irl_lab/grading/similarity.py
        cols.append("similar_to")
        cols.append("warnings")
        bad = [c for c in cols if not c.isascii()]
        if bad:  # exercise and function names are Python identifiers: this is a registry bug
            raise ValueError(f"gradebook headers must be ASCII: {bad}")
        return cols

    def rows(self, per_function: bool = False) -> list:
        out = []
        for s in self.students:
            row = [csv_cell(s)]
            for e in self.exercises:
                r = self.best(s, e.name)
                row.append(_fmt(r.score) if r else "")
                if per_function:
                    for f in e.functions:
                        row.append(_fmt(sum(c.score for c in r.checks if c.function == f.name)) if r else "")
            row.append(_fmt(self.total(s)))
            mine = sorted(self.results_of(s), key=lambda r: r.submission)
            row.append(csv_cell(" | ".join(c for r in mine for c in r.copied)))
            row.append(csv_cell(" | ".join(c for r in mine for c in r.similar)))
            row.append(csv_cell(" | ".join(self.warnings(s))))
            out.append(row)
        return out


def write_csv(results: Sequence, path: Path, *, per_function: bool = False,
              gb: Optional[Gradebook] = None) -> Gradebook:
    """One row per student (see the module docstring); returns the gradebook."""
    gb = gb or Gradebook(results)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")  # RFC 4180, as spreadsheets write it
    w.writerow(gb.header(per_function))
    w.writerows(gb.rows(per_function))
    write_atomic(Path(path), "\ufeff" + buf.getvalue())  # the BOM tells Excel it is UTF-8
    return gb


#: Canvas's gradebook columns before the assignments (its export's layout, which its import reads).
CANVAS_COLUMNS = ("Student", "ID", "SIS User ID", "SIS Login ID", "Section")


def read_roster(path: Path, key: str = "SIS Login ID") -> dict:
    """Canvas's roster (its gradebook export, or any CSV with those columns): ``{folder name: row}``.

    ``key`` is the column whose value is each student's folder name in the class folder.
    Raises ValueError naming the file if a column is missing or a key repeats.
    """
    path = Path(path)
    with open(path, encoding="utf-8-sig", newline="") as f:
        rows = list(csv.DictReader(f))
    cols = set(rows[0]) if rows else set()
    need = {"Student", "ID", key}
    if not need <= cols:
        raise ValueError(f"roster {path} lacks the column(s) {', '.join(sorted(need - cols))} "
                         f"(it has: {', '.join(sorted(cols)) or 'nothing'})")
    out: dict = {}
    for r in rows:
        name = (r.get(key) or "").strip()
        if not name or (r.get("Student") or "").strip() == "Points Possible":
            continue
        if name in out:
            raise ValueError(f"roster {path}: {key} {name!r} is on two rows")
        out[name] = r
    return out


def write_canvas_csv(gb: Gradebook, path: Path, roster: dict) -> None:
    """Canvas's gradebook-import layout: Student, ID, SIS User ID, SIS Login ID, Section, then one
    column per exercise; a ``Points Possible`` row; one row per roster student with a submission.

    An exercise not submitted is a blank cell (Canvas leaves that grade unchanged). Every graded
    student must be on the roster (:func:`read_roster`): else ValueError naming them, nothing written.
    """
    missing = [s for s in gb.students if s not in roster]
    if missing:
        raise ValueError(f"not on the roster: {', '.join(missing)}")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow([*CANVAS_COLUMNS, *(e.name for e in gb.exercises)])
    w.writerow(["Points Possible", "", "", "", "", *(_fmt(e.points) for e in gb.exercises)])
    for s in sorted(gb.students, key=lambda s: (roster[s].get("Student", ""), s)):
        info = roster[s]
        row = [csv_cell(info.get(c, "") or "") for c in CANVAS_COLUMNS]
        for e in gb.exercises:
            r = gb.best(s, e.name)
            row.append(_fmt(r.score) if r else "")
        w.writerow(row)
    write_atomic(Path(path), buf.getvalue())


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
        if len(rs) > 1:
            others = [r.submission for r in rs if r is not best]
            parts.append(f"<p>You submitted {len(rs)} notebooks of this exercise. <code>{e(best.submission)}</code> "
                         f"counts (the best score); not counted: "
                         + ", ".join(f"<code>{e(o)}</code>" for o in others) + ".</p>")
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
    warnings = gb.warnings(student)
    if warnings:
        parts.insert(3, "<h2>Warnings</h2><ul>" + "".join(f"<li>{e(w)}</li>" for w in warnings) + "</ul>")
    ungraded = gb.not_counted(student)
    if ungraded:
        parts.append("<h2>Notebooks not counted</h2><ul>")
        parts += [f"<li><code>{e(r.submission)}</code>: {e('; '.join(r.warnings + r.notes) or 'no reason given')}</li>"
                  for r in ungraded]
        parts.append("</ul>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_feedback(results: Sequence, folder: Path, gb: Optional[Gradebook] = None) -> list:
    """Write ``folder/<student>.html`` for every student; returns the paths written."""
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
