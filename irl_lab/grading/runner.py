"""Grade notebooks: extract the code, run it in the sandbox, judge the answers here.

One sandbox process per graded function (a fresh fork of the zygote, ~10 ms)
runs the notebook's top level with that function's references trapped, then
answers the hidden cases of its checks one call at a time. If the process
dies, hangs or breaks the protocol, the check it was working on fails with a
message saying what happened, and a fresh process takes the next check, so a
catastrophe costs one check, never the honest passes of the others. Results
are assembled in a fixed order, so the same submission always gives the same
results (apart from ``execution_time``).
"""
from __future__ import annotations

import concurrent.futures as cf
import json
import os
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

from . import exercises as X
from . import framework as F
from .edition import edition_for
from .intake import WrongExerciseError, wrong_exercise_message
from .sandbox import Cell, Limits, Session, SlotPool
from .sandbox.grader import WEAK_ISOLATION
from .similarity import copied_from_reference

__all__ = [
    "CheckResult",
    "SubmissionResult",
    "load_cells",
    "grade_notebook",
    "grade_paths",
    "find_submissions",
    "results_json",
]

GRADER_VERSION = "irl_lab.grading/2"
_MAX_SOURCE = 4 * 1024 * 1024  # characters of code accepted from one notebook
#: A notebook file larger than this is refused unread (outputs count: clear them).
MAX_NOTEBOOK_BYTES = 8 * 1024 * 1024
#: Code cells accepted from one notebook.
MAX_CELLS = 2000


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
    #: {"feature_expectations": {"occupancy_measure": {"answered": n, "refused": m}}}: the grader's
    #: answers to the upstream stubs (their references are computed here, never in a sandbox).
    upstream_calls: dict = field(default_factory=dict)

    @property
    def score(self) -> float:
        return float(sum(c.score for c in self.checks))

    @property
    def max_score(self) -> float:
        return float(sum(c.points for c in self.checks))

    def gradescope(self) -> dict:
        """This result in Gradescope's results.json format."""
        return results_json(self)


class NotebookError(ValueError):
    """The submission cannot be read as a notebook."""


# ---------------------------------------------------------------------------
# Reading submissions (parsing only: nothing here executes student code)
# ---------------------------------------------------------------------------
_MAGIC = re.compile(r"^(\s*)[%!]")
_PY_CELL_MAGICS = {"%%time", "%%timeit", "%%capture", "%%prun"}


def _strip_magics(source: str) -> Optional[str]:
    """Remove IPython magics / shell escapes, keeping line numbers; None for a non-Python cell."""
    lines = source.split("\n")
    if lines and lines[0].startswith("%%"):
        if lines[0].split()[0] not in _PY_CELL_MAGICS:
            return None
        lines[0] = ""
    return "\n".join(_MAGIC.sub(r"\1pass  # magic removed: ", ln) if _MAGIC.match(ln) else ln for ln in lines)


def load_cells(path: Path) -> tuple:
    """(cells, exercise name from the notebook's metadata or None).

    Reads ``.ipynb`` as JSON and ``.md`` / ``.py`` through jupytext (MyST or
    percent format); raises :class:`NotebookError` if that fails.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise NotebookError(f"{type(exc).__name__}: {exc}") from None
    if size > MAX_NOTEBOOK_BYTES:
        raise NotebookError(f"the file is {size / 2**20:.1f} MB, larger than the {MAX_NOTEBOOK_BYTES // 2**20} MB "
                            "a notebook may be: clear its outputs (Kernel → Restart & Clear Output), save, "
                            "and submit again")
    try:
        import hashlib

        raw = path.read_bytes()
        # The whole file seeds the hidden cases: markdown cells, metadata and outputs included,
        # so a table of answers kept anywhere in the notebook changes the cases it would answer.
        whole = hashlib.sha256(raw).hexdigest()
        if path.suffix == ".ipynb":
            nb = json.loads(raw.decode("utf-8"))
            if not isinstance(nb, dict) or not isinstance(nb.get("cells"), list):
                raise NotebookError("it has no list of cells")
            raw_cells = nb["cells"]
            meta = nb.get("metadata") if isinstance(nb.get("metadata"), dict) else {}
        elif path.suffix in (".md", ".py"):
            import jupytext

            nb = jupytext.read(path)
            raw_cells = [dict(c) for c in nb.cells]
            meta = dict(nb.metadata)
        else:
            raise NotebookError(f"{path.suffix or 'no extension'} is not a notebook format (.ipynb)")
    except NotebookError:
        raise
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, Exception) as exc:
        raise NotebookError(f"{type(exc).__name__}: {exc}") from None
    cells, total, n = SubmissionCells(), 0, 0
    cells.whole_digest = whole
    for c in raw_cells:
        if not isinstance(c, dict) or c.get("cell_type") != "code":
            continue
        n += 1
        if n > MAX_CELLS:
            raise NotebookError(f"it has more than {MAX_CELLS} code cells")
        src = c.get("source", "")
        if isinstance(src, list):
            src = "".join(s for s in src if isinstance(s, str))
        if not isinstance(src, str):
            continue
        total += len(src)
        if total > _MAX_SOURCE:
            raise NotebookError(f"its code is larger than {_MAX_SOURCE // 1024 // 1024} MB")
        stripped = _strip_magics(src)
        if stripped is not None:
            cells.append(Cell(n, stripped))
    irl = meta.get("irl_lab") if isinstance(meta.get("irl_lab"), dict) else {}
    name = irl.get("exercise") if isinstance(irl.get("exercise"), str) else None
    return cells, name


def _guess_exercise(path: Path, from_meta: Optional[str]) -> Optional[str]:
    known = X.exercises()
    if from_meta in known:
        return from_meta
    for name in sorted(known, key=len, reverse=True):
        if name in path.name:
            return name
    return None


def find_submissions(paths: Sequence) -> list:
    """Expand notebooks and folders (every ``*.ipynb`` below, checkpoints excluded), sorted."""
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out += [q for q in sorted(p.rglob("*.ipynb")) if ".ipynb_checkpoints" not in q.parts]
        else:
            out.append(p)
    return out


# ---------------------------------------------------------------------------
# Grading
# ---------------------------------------------------------------------------
def _quote_line(cells: dict, loc: Optional[dict]) -> str:
    if not loc:
        return ""
    where = f"code cell {loc['cell']}, line {loc['line']}"
    src = cells.get(loc["cell"])
    if src is not None:
        lines = src.split("\n")
        if 1 <= loc["line"] <= len(lines):
            text = lines[loc["line"] - 1].strip()
            if text:
                text = text if len(text) <= 100 else text[:97] + "..."
                where += f": `{text}`"
    return where


def _describe_error(err: dict, cells: dict) -> str:
    if err.get("not_implemented"):
        return "not implemented yet (it raises NotImplementedError)"
    t, msg = err.get("type", "Exception"), err.get("message", "")
    where = _quote_line(cells, err.get("location"))
    if t == "SystemExit":
        head = "your function called sys.exit()"
    elif t == "KeyboardInterrupt":
        head = "your function raised KeyboardInterrupt"
    else:
        head = f"your function raised {t}" + (f": {msg}" if msg else "")
    if err.get("raised_in") and where:
        return f"{head} (inside {err['raised_in']}, called from your {where})"
    if where:
        return f"{head} (in your {where})"
    return head


def _note_text(note: dict, cells: dict) -> str:
    err = note["error"]
    t, msg = err.get("type", "Exception"), err.get("message", "")
    loc = err.get("location")
    if err.get("not_implemented"):
        what = "raised NotImplementedError (a function not written yet)"
    elif t == "SystemExit":
        what = "called sys.exit(); the rest of that cell was skipped"
    elif t == "SyntaxError":
        what = f"has a syntax error ({msg}); the cell was skipped"
    else:
        what = f"raised {t}" + (f": {msg}" if msg else "")
    text = f"code cell {note['cell']} {what}"
    if loc and t != "SyntaxError":
        text += f" ({'at' if loc['cell'] == note['cell'] else 'in'} {_quote_line(cells, loc)})"
    elif loc:
        text += f" (line {loc['line']})"
    return text


def _run_cases(session: Session, gf: F.GradedFunction, cases: tuple, cellmap: dict) -> tuple:
    """Call ``gf`` on each case: (failures [(case, message)], crash message, incidents)."""
    failures, crash, incidents = [], None, 0
    for i, case in enumerate(cases, 1):
        r = session.call(gf.name, case.args, case.kwargs, gf.output)
        if r.status == "crash":
            crash = f"stopped at hidden case {i} of {len(cases)} ({case.label}): {r.failure}"
            break
        if r.status == "error":
            if r.error.get("type") == "GraderError":
                incidents += 1
                failures.append((case, r.error.get("message", "")))
            else:
                failures.append((case, _describe_error(r.error, cellmap)))
        elif r.status == "bad_output":
            failures.append((case, r.error["message"]))
        else:
            msg = gf.judge(case, r.value)
            if msg:
                failures.append((case, msg))
    return failures, crash, incidents


def _verdict(chk: F.Check, cases: tuple, failures: list) -> tuple:
    """(score, feedback) of one check from its failures."""
    if not failures:
        return float(chk.points), f"passed all {len(cases)} hidden cases"
    case, msg = failures[0]
    k, n = len(failures), len(cases)
    more = "" if k == 1 else (f" (all {n} hidden cases failed)" if k == n else f" ({k} of {n} hidden cases failed)")
    return 0.0, f"on a hidden case with {case.label}: {msg}{more}"


@dataclass
class _Submission:
    """What the graded functions of one submission share: its digest, its time budget,
    and whether its top level already timed out (then it is not run again)."""

    digest: str
    deadline: float
    lock: threading.Lock = field(default_factory=threading.Lock)
    top_level_timeout: Optional[str] = None
    layers: list = field(default_factory=list)
    upstream_calls: dict = field(default_factory=dict)

    def log_upstream(self, function: str, log: dict) -> None:
        """Add one session's upstream call-back counts to ``function``'s."""
        with self.lock:
            mine = self.upstream_calls.setdefault(function, {})
            for name, counts in log.items():
                tot = mine.setdefault(name, {"answered": 0, "refused": 0})
                for k in tot:
                    tot[k] += int(counts.get(k, 0))

    def remaining(self) -> float:
        return self.deadline - time.monotonic()


class SubmissionCells(list):
    """The code cells of a submission, with ``whole_digest``: the sha256 of the whole file."""

    whole_digest: str = ""


def submission_digest(cells: Sequence[Cell]) -> str:
    """sha256 of the whole submission (its file's digest, when the cells came from
    :func:`load_cells`) and of the code the grader runs: it seeds the hidden cases."""
    import hashlib

    h = hashlib.sha256()
    h.update(f"{getattr(cells, 'whole_digest', '')}\0".encode())
    for c in cells:
        h.update(f"{c.index}\0{len(c.source)}\0".encode())
        h.update(c.source.encode("utf-8", "surrogatepass"))
    return h.hexdigest()


def _grade_function(cells: list, ex: F.Exercise, gf: F.GradedFunction, secret: bytes,
                    limits: Limits, pool: SlotPool, sub: Optional[_Submission] = None) -> tuple:
    """(check results, notes, incidents, top level ran) for one graded function.

    One sandbox serves the checks in turn; after a crash (or before the first
    check) a fresh one is started, so a catastrophe costs only its own check.
    The sandbox imports the edition of irl_lab made for ``gf``.
    """
    import dataclasses

    if sub is None:
        sub = _Submission(submission_digest(cells), time.monotonic() + limits.submission_seconds)
    cellmap = {c.index: c.source for c in cells}
    results, notes = [], []
    incidents = 0
    ran = False
    replaced: list = []
    session: Optional[Session] = None
    blocked: Optional[str] = None  # a reason every remaining check fails
    edition = edition_for(ex, gf)
    upstream = {name: ex.function(name).reference for name in gf.uses}

    def close(s: Session) -> None:
        s.close()
        if upstream:
            sub.log_upstream(gf.name, s.upstream_log)

    try:
        for chk in gf.checks:
            if not blocked and sub.top_level_timeout:
                blocked = sub.top_level_timeout
            if not blocked and sub.remaining() <= 0:
                incidents += 1
                blocked = (f"not run: this submission used up its total time budget of "
                           f"{limits.submission_seconds:g} s")
            if blocked:
                results.append(_result(gf, chk, 0.0, blocked))
                continue
            if session is None:
                left = sub.remaining()
                lim = dataclasses.replace(limits, startup_timeout=max(0.5, min(limits.startup_timeout, left)),
                                          call_timeout=max(0.5, min(limits.call_timeout, left)))
                session = Session(cells, edition=edition, upstream=upstream, functions=[gf.name], limits=lim,
                                  pool=pool, grading_for=gf.name)
                rep = session.start()
                with sub.lock:
                    for layer in rep.layers:
                        if layer not in sub.layers:
                            sub.layers.append(layer)
                replaced = rep.replaced or replaced
                run_notes = [_note_text(n, cellmap) for n in rep.notes]
                if rep.ok and not ran:
                    ran = True
                    notes += run_notes
                kind = rep.defined.get(gf.name, "missing")
                if not rep.ok:
                    incidents += 1
                    blocked = f"your notebook could not be run: {rep.failure}"
                    if rep.timed_out:
                        with sub.lock:
                            if sub.top_level_timeout is None:
                                sub.top_level_timeout = (blocked + " (not run again for the other functions "
                                                         "of this notebook)")
                elif kind == "missing":
                    blocked = f"{gf.name} is not defined in your notebook (did you rename it, or does its cell fail?)"
                    if run_notes:
                        blocked += f"; in this run, {run_notes[0]}"
                elif kind != "function":
                    blocked = f"{gf.name} is a {kind}, not a function"
                if blocked:
                    results.append(_result(gf, chk, 0.0, blocked))
                    continue
            cases = X.hidden_cases(ex.name, gf.name, chk.title, secret, submission=sub.digest)
            failures, crash, n_inc = _run_cases(session, gf, cases, cellmap)
            incidents += n_inc
            if crash:
                incidents += 1
                close(session)
                session = None
                results.append(_result(gf, chk, 0.0, crash))
            else:
                results.append(_result(gf, chk, *_verdict(chk, cases, failures)))
    finally:
        if session is not None:
            close(session)
    if replaced:
        mine = ", ".join(replaced)
        suffix = (f" (graded with irl_lab's {mine} in place of yours, so a mistake there "
                  f"is counted once, where it is graded)")
        results = [CheckResult(r.function, r.title, r.points, r.score, r.output + suffix) for r in results]
    return results, notes, incidents, ran


def _result(gf: F.GradedFunction, chk: F.Check, score: float, output: str) -> CheckResult:
    return CheckResult(gf.name, chk.title, float(chk.points), score, output)


def _load(path: Path, exercise: Optional[str]):
    cells, meta_name = load_cells(path)
    name = exercise or _guess_exercise(path, meta_name)
    if name is None:
        raise NotebookError("cannot tell which exercise it is: name the exercise "
                            f"(one of {', '.join(sorted(X.exercises()))})")
    ex = X.exercise(name)
    wrong = wrong_exercise_message([c.source for c in cells], meta_name, ex)
    if wrong:
        raise WrongExerciseError(wrong)
    return cells, ex


def _failed_result(display: str, ex: Optional[F.Exercise], message: str) -> SubmissionResult:
    res = SubmissionResult(display, ex.name if ex else "")
    if ex is not None:
        for gf in ex.functions:
            for chk in gf.checks:
                res.checks.append(_result(gf, chk, 0.0, message))
    res.notes.append(message)
    res.incidents = 1
    return res


def grade_paths(
    paths: Sequence,
    *,
    exercise: Optional[str] = None,
    secret: Optional[bytes] = None,
    practice: bool = False,
    limits: Limits = Limits(),
    jobs: int = 1,
    names: Optional[Sequence[str]] = None,
    on_done: Optional[Callable[[SubmissionResult, int, int], None]] = None,
) -> list:
    """Grade each notebook in ``paths``; one result per path, in order.

    Work is split into (submission, graded function) tasks on ``jobs``
    threads, each running its own sandbox. ``on_done(result, done, total)`` is
    called as each submission completes. A broken submission yields a result
    saying why; it never raises or stops the others.

    Without a ``secret`` (and none configured, see :func:`~irl_lab.grading.framework.resolve_secret`)
    grading is refused unless ``practice`` is set; practice results (also those graded with the
    public :data:`~irl_lab.grading.framework.DEFAULT_SECRET`) say so in their output and results.json.
    """
    secret = F.resolve_secret(practice=practice) if secret is None else secret
    is_practice = secret == F.DEFAULT_SECRET.encode()
    # The zygote's imports (seconds on a cold start) run in their own process: start it now,
    # and build the editions and parse the reference here meanwhile.
    from .sandbox.grader import zygote

    threading.Thread(target=zygote, name="irl_lab-zygote-start", daemon=True).start()
    paths = [Path(p) for p in paths]
    names = list(names) if names is not None else [str(p) for p in paths]
    pool = SlotPool(max_slots=max(16, jobs))
    results: list = [None] * len(paths)
    pending: dict = {}
    tasks = []
    for i, (p, display) in enumerate(zip(paths, names)):
        try:
            cells, ex = _load(p, exercise)
        except (NotebookError, KeyError, WrongExerciseError) as exc:
            ex = X.exercises().get(exercise) if exercise else None
            msg = str(exc) if isinstance(exc, WrongExerciseError) else f"could not read the submission {p.name}: {exc}"
            results[i] = _failed_result(display, ex, msg)
            results[i].practice = is_practice
            continue
        pending[i] = {"ex": ex, "parts": [None] * len(ex.functions), "left": len(ex.functions),
                      "t0": None, "display": display, "sub": None, "cells": cells}
        for j, gf in enumerate(ex.functions):
            tasks.append((i, j, cells, ex, gf))
    for ex in {id(st["ex"]): st["ex"] for st in pending.values()}.values():
        for gf in ex.functions:
            edition_for(ex, gf)
    total = len(paths)
    done_count = [sum(r is not None for r in results)]
    lock = threading.Lock()
    if on_done:
        for r in results:
            if r is not None:
                on_done(r, done_count[0], total)

    def run(task):
        i, j, cells, ex, gf = task
        with lock:
            st = pending[i]
            if st["t0"] is None:
                st["t0"] = time.monotonic()
                st["sub"] = _Submission(submission_digest(cells), st["t0"] + limits.submission_seconds)
            sub = st["sub"]
        try:
            part = _grade_function(cells, ex, gf, secret, limits, pool, sub)
            err = None
        except Exception as exc:  # a grader bug or a broken host: this submission only
            msg = f"grader error while grading {gf.name}: {type(exc).__name__}: {exc} (not your fault)"
            part = ([_result(gf, chk, 0.0, msg) for chk in gf.checks], [], 0, False)
            err = msg
        try:
            copied = copied_from_reference(cells, gf)
        except Exception:  # pragma: no cover - a comparison never decides a grade
            copied = None
        with lock:
            st = pending[i]
            st["parts"][j] = (part, err, copied)
            st["left"] -= 1
            if st["left"] == 0:
                res = _assemble(st)
                res.practice = is_practice
                results[i] = res
                done_count[0] += 1
                if on_done:
                    on_done(res, done_count[0], total)

    if jobs <= 1:
        for t in tasks:
            run(t)
    else:
        with cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="irl_lab-grade") as tp:
            for fut in [tp.submit(run, t) for t in tasks]:
                fut.result()
    return results


def _assemble(st: dict) -> SubmissionResult:
    """One submission's result from its functions' parts.

    A top-level note is kept only if every function's run of the top level gave it:
    a cell that fails only where some edition lacks a name it calls (an allowed call
    elsewhere) is not the student's mistake and gets no warning.
    """
    ex = st["ex"]
    res = SubmissionResult(st["display"], ex.name)
    ran_notes = []
    for (checks, notes, incidents, ran), err, copied in st["parts"]:
        res.checks += checks
        res.incidents += incidents
        if err and not res.grader_error:
            res.grader_error = err
        if ran:
            ran_notes.append(notes)
        if copied:
            res.copied.append(copied)
    if ran_notes:
        common = set(ran_notes[0]).intersection(*map(set, ran_notes[1:]))
        seen = set()
        for n in ran_notes[0]:
            if n in common and n not in seen:
                seen.add(n)
                res.notes.append(n)
    sub = st.get("sub")
    res.isolation = list(sub.layers) if sub is not None else []
    if sub is not None:  # in the registry's order, whatever order the jobs finished in
        res.upstream_calls = {gf.name: sub.upstream_calls[gf.name] for gf in ex.functions
                              if gf.name in sub.upstream_calls}
    res.execution_time = time.monotonic() - st["t0"] if st["t0"] else 0.0
    return res


def grade_notebook(path, **kwargs) -> SubmissionResult:
    """Grade one notebook (see :func:`grade_paths` for the keyword arguments)."""
    return grade_paths([path], **kwargs)[0]


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------
def _num(x: float):
    """Scores as JSON numbers with a fixed rounding (ints stay ints-looking floats)."""
    return round(float(x), 4)


_MAX_NOTES = 12


#: On every line of results graded without Landlock (``--weak-isolation``).
_WEAK_NOTE = ("weak isolation: graded without Landlock (the instructor passed --weak-isolation); "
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
    if WEAK_ISOLATION in res.isolation:
        for t in tests:
            t["output"] = f"[{_WEAK_NOTE}]\n" + t["output"]
    head = f"{res.exercise}: {res.score:g} / {res.max_score:g} points." if res.exercise else "Not graded."
    lines = [head]
    if WEAK_ISOLATION in res.isolation:
        lines.insert(0, _WEAK_NOTE.upper())
    if res.practice:
        lines.insert(0, "PRACTICE RUN: graded with the public practice secret, so these hidden cases are not "
                        "secret. This is not a grade.")
    if res.grader_error:
        lines.append("A grader error occurred; your instructor has been told: " + res.grader_error)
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


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers never see half a file and nothing else
    can be hit: a fresh temporary file with an unpredictable name (``O_EXCL``, never
    through a symlink) in ``path``'s directory, then a rename onto ``path``, which
    replaces a symlink there rather than writing through it. Refuses a directory any
    other user can write to, and a ``path`` that is a directory.
    """
    import stat

    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    dfd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        st = os.fstat(dfd)
        if st.st_mode & stat.S_IWOTH or (st.st_uid != os.geteuid() and st.st_mode & stat.S_IWGRP):
            raise PermissionError(f"refusing to write {path}: other users can write to {parent} "
                                  "(choose a directory only you can write to)")
        try:
            cur = os.stat(path.name, dir_fd=dfd, follow_symlinks=False)
            if stat.S_ISDIR(cur.st_mode):
                raise IsADirectoryError(f"refusing to write {path}: it is a directory")
        except FileNotFoundError:
            pass
        import secrets

        data = text.encode("utf-8")
        for _ in range(100):
            tmp = f".{path.name}.{secrets.token_hex(8)}.tmp"
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644,
                             dir_fd=dfd)
                break
            except FileExistsError:
                continue
        else:  # pragma: no cover
            raise FileExistsError(f"could not create a temporary file in {parent}")
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
        except BaseException:
            os.unlink(tmp, dir_fd=dfd)
            raise
    finally:
        os.close(dfd)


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
    if res.grader_error:
        lines.append(f"  GRADER ERROR: {res.grader_error}")
    for c in res.copied:
        lines.append(f"  INCIDENT (for the instructor): {c}")
    if res.practice:
        lines.append("  PRACTICE RUN: the public practice secret was used; not a grade")
    if WEAK_ISOLATION in res.isolation:
        lines.append(f"  {_WEAK_NOTE.upper()}")
    return "\n".join(lines)


def gradebook_csv(results: Sequence, path: Path) -> None:
    """One row per submission: total, maximum, then one column per check."""
    import csv
    import io

    cols: list = []
    for r in results:
        for c in r.checks:
            if c.name not in cols:
                cols.append(c.name)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["submission", "exercise", "score", "max_score"] + cols
               + ["incidents", "copied_code", "practice", "grader_error"])
    for r in sorted(results, key=lambda r: r.submission):
        by = {c.name: c.score for c in r.checks}
        w.writerow([r.submission, r.exercise, f"{r.score:g}", f"{r.max_score:g}"]
                   + [f"{by[c]:g}" if c in by else "" for c in cols]
                   + [r.incidents, " | ".join(r.copied), "yes" if r.practice else "", r.grader_error or ""])
    write_atomic(path, buf.getvalue())
