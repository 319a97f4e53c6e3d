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
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

from . import exercises as X
from . import framework as F
from .edition import edition_for
# Re-exported: these names were runner's before it was split (loading, reports, files).
from .host import write_atomic  # noqa: F401
from .intake import (MAX_CELLS, MAX_NOTEBOOK_BYTES, NotebookError, WrongExerciseError,  # noqa: F401
                     find_submissions, guess_exercise, load_cells, wrong_exercise_message)
from .reports import (GRADER_VERSION, CheckResult, SubmissionResult, dumps, format_table,  # noqa: F401
                      results_json)
from .sandbox import Cell, Limits, Session, SlotPool
from .sandbox.grader import WEAK_ISOLATION, modules_needed
from .similarity import copied_from_reference, warm_references

__all__ = [
    "CheckResult",
    "SubmissionResult",
    "NotebookError",
    "load_cells",
    "grade_notebook",
    "grade_paths",
    "find_submissions",
    "results_json",
    "format_table",
    "dumps",
    "write_atomic",
    "submission_digest",
    "failed_result",
    "group_digest",
]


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
    the top-level cells found to hang (skipped in every later run), and whether its top
    level timed out outside any cell (then it is not run again)."""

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
    skipped: dict = field(default_factory=dict)  # cell index -> why it was skipped

    def remaining(self) -> float:
        return self.deadline - time.monotonic()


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


def group_digest(digests: Sequence[str]) -> str:
    """The digest seeding the hidden cases of one student's notebooks of one exercise: a
    notebook's own if it is alone, else one over all of them (in any order)."""
    import hashlib

    if len(digests) == 1:
        return digests[0]
    return hashlib.sha256(("several\0" + "\0".join(sorted(digests))).encode()).hexdigest()


def _grade_function(cells: list, ex: F.Exercise, gf: F.GradedFunction, secret: bytes,
                    limits: Limits, pool: SlotPool, sub: Optional[_Submission] = None) -> tuple:
    """(check results, notes, incidents, top level ran) for one graded function.

    One sandbox serves the checks in turn; after a crash (or before the first
    check) a fresh one is started, so a catastrophe costs only its own check.
    The sandbox imports the edition of irl_lab made for ``gf``.
    """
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
                session, rep = _start_session(cells, gf, edition, limits, pool, sub, upstream)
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
                    if rep.timed_out and sub.remaining() <= 0:
                        blocked = (f"not run: this submission used up its total time budget of "
                                   f"{limits.submission_seconds:g} s while running its top-level code")
                    elif rep.timed_out:
                        with sub.lock:
                            if sub.top_level_timeout is None:
                                sub.top_level_timeout = (blocked + " (not run again for the other functions "
                                                         "of this notebook)")
                elif kind == "missing":
                    blocked = f"{gf.name} is not defined in your notebook (did you rename it, or does its cell fail?)"
                    with sub.lock:
                        hung = [i for i in sorted(sub.skipped) if _defines(cellmap.get(i, ""), gf.name)]
                    if hung:
                        blocked += (f"; code cell {hung[0]}, which defines it, did not finish in time "
                                    "and was skipped")
                    elif run_notes:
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


def _start_session(cells: list, gf: F.GradedFunction, edition, limits: Limits, pool: SlotPool,
                   sub: _Submission, upstream: dict) -> tuple:
    """(session, start report) for ``gf``: the top level run without the cells found to hang.

    Each top-level cell runs under its own ``limits.startup_timeout``. A cell that
    times out is recorded in ``sub.skipped`` and the top level is run again without
    it, so one hanging example call costs its own cell (and the time limit once),
    never the functions defined around it. Cells after the first that hung get
    ``limits.call_timeout`` (the example cells that call the same function hang
    too); cells before it keep the full limit. The submission's budget bounds it all.
    """
    import dataclasses

    while True:
        left = sub.remaining()
        with sub.lock:
            skip = dict(sub.skipped)
        lim = dataclasses.replace(limits, startup_timeout=max(0.5, min(limits.startup_timeout, left)),
                                  call_timeout=max(0.5, min(limits.call_timeout, left)),
                                  submission_seconds=max(0.5, left))
        session = Session([c for c in cells if c.index not in skip], edition=edition, upstream=upstream,
                          functions=[gf.name], limits=lim, pool=pool, grading_for=gf.name)
        if skip:  # the later cells calling the hanging function hang too: a graded call's time each
            session.after_hang = (min(skip), limits.call_timeout)
        rep = session.start()
        hung = session.running_cell
        if rep.ok or not rep.timed_out or hung is None or hung in skip or sub.remaining() <= 0:
            return session, rep
        session.close()
        if upstream:
            sub.log_upstream(gf.name, session.upstream_log)
        with sub.lock:
            sub.skipped.setdefault(hung, f"{rep.failure}; the grader skipped it and ran the rest of your "
                                         "notebook without it")


def _defines(source: str, name: str) -> bool:
    """Whether ``source`` has a top-level ``def name`` (parsing only)."""
    import ast

    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError):
        return False
    return any(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == name for n in tree.body)


def _result(gf: F.GradedFunction, chk: F.Check, score: float, output: str) -> CheckResult:
    return CheckResult(gf.name, chk.title, float(chk.points), score, output)


def _load(path: Path, exercise: Optional[str], assigned: Sequence[str] = ()):
    cells, meta_name = load_cells(path)
    name = exercise or guess_exercise(path, meta_name, assigned)
    if name is None:
        raise NotebookError("cannot tell which exercise it is: name the exercise "
                            f"(one of {', '.join(sorted(X.exercises()))})")
    ex = X.exercise(name)
    wrong = wrong_exercise_message([c.source for c in cells], meta_name, ex)
    if wrong:
        raise WrongExerciseError(wrong)
    return cells, ex


def _exercise_of_unreadable(path: Path, exercise: Optional[str], assigned: Sequence[str]) -> Optional[F.Exercise]:
    """The exercise an unreadable notebook was meant to be: given, named by its file, or the only one set."""
    name = exercise or guess_exercise(path, None, assigned)
    if name is None and len(assigned) == 1:
        name = assigned[0]
    return X.exercises().get(name) if name else None


def failed_result(display: str, ex: Optional[F.Exercise], message: str) -> SubmissionResult:
    """A result of 0 on every check of ``ex`` (if known), each saying ``message``."""
    res = SubmissionResult(display, ex.name if ex else "")
    if ex is not None:
        for gf in ex.functions:
            for chk in gf.checks:
                res.checks.append(_result(gf, chk, 0.0, message))
    res.notes.append(message)
    res.incidents = 1
    return res



def not_assigned_result(display: str, name: str, assigned: Sequence[str]) -> SubmissionResult:
    """The result of a notebook of an exercise outside the assignment: not graded, a warning."""
    res = SubmissionResult(display, name)
    res.warnings.append(f"{display} is a notebook of exercise {name}, which is not among the exercises set "
                        f"({', '.join(assigned)}): it was not graded and counts for nothing")
    return res


def _load_all(paths: list, names: list, exercise: Optional[str], assigned: list, is_practice: bool,
              students: Optional[Sequence[str]]) -> tuple:
    """Read every submission: ``(results, pending, tasks)``: a result already for each that cannot
    be graded, the state of each that can (its hidden cases' digest shared within a student's
    notebooks of one exercise), and one (submission, graded function) task per function."""
    results: list = [None] * len(paths)
    pending: dict = {}
    tasks = []
    for i, (p, display) in enumerate(zip(paths, names)):
        try:
            cells, ex = _load(p, exercise, assigned)
        except (NotebookError, KeyError, WrongExerciseError) as exc:
            ex = _exercise_of_unreadable(p, exercise, assigned)
            msg = str(exc) if isinstance(exc, WrongExerciseError) else f"could not read the submission {p.name}: {exc}"
            results[i] = failed_result(display, ex, msg)
            if isinstance(exc, WrongExerciseError):
                results[i].warnings.append(f"{display}: {msg}")
            results[i].practice = is_practice
            continue
        if assigned and ex.name not in assigned:
            results[i] = not_assigned_result(display, ex.name, assigned)
            results[i].practice = is_practice
            continue
        pending[i] = {"ex": ex, "parts": [None] * len(ex.functions), "left": len(ex.functions),
                      "t0": None, "display": display, "sub": None, "cells": cells}
        for j, gf in enumerate(ex.functions):
            tasks.append((i, j, cells, ex, gf))
    if students is not None:
        if len(students) != len(paths):
            raise ValueError(f"students has {len(students)} entries for {len(paths)} paths")
        groups: dict = {}
        for i, st in pending.items():
            groups.setdefault((students[i], st["ex"].name), []).append(i)
        for members in groups.values():
            digest = group_digest([submission_digest(pending[i]["cells"]) for i in members])
            for i in members:
                pending[i]["digest"] = digest
    return results, pending, tasks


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
    assigned: Sequence[str] = (),
    students: Optional[Sequence[str]] = None,
) -> list:
    """Grade each notebook in ``paths``; one result per path, in order.

    Work is split into (submission, graded function) tasks on ``jobs``
    threads, each running its own sandbox. ``on_done(result, done, total)`` is
    called as each submission completes. A broken submission yields a result
    saying why; it never raises or stops the others.

    ``students[i]`` is whose ``paths[i]`` is: one student's notebooks of one exercise (of which
    the best counts) share their hidden cases (:func:`group_digest`), so several copies of a
    submission are several tries at the same cases, never several draws of cases.

    ``assigned`` names the exercises set (see :func:`~irl_lab.grading.intake.guess_exercise`):
    a notebook of another exercise is not graded; its result has no checks and a warning.

    Without a ``secret`` (and none configured, see :func:`~irl_lab.grading.framework.resolve_secret`)
    grading is refused unless ``practice`` is set; practice results (also those graded with the
    public :data:`~irl_lab.grading.framework.DEFAULT_SECRET`) say so in their output and results.json.
    """
    secret = F.resolve_secret(practice=practice) if secret is None else secret
    is_practice = secret == F.DEFAULT_SECRET.encode()
    assigned = list(assigned)
    unknown = [a for a in assigned if a not in X.exercises()]
    if unknown:
        raise ValueError(f"assigned names unknown exercises: {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(X.exercises()))})")
    if exercise is not None and assigned and exercise not in assigned:
        raise ValueError(f"exercise={exercise!r} is not among assigned={assigned!r}")
    # The zygote's imports (seconds on a cold start) run in their own process: start it now,
    # and build the editions and parse the reference here meanwhile.
    from .sandbox.grader import zygote

    threading.Thread(target=zygote, name="irl_lab-zygote-start", daemon=True).start()
    paths = [Path(p) for p in paths]
    names = list(names) if names is not None else [str(p) for p in paths]
    if len(names) != len(paths):
        raise ValueError(f"names has {len(names)} entries for {len(paths)} paths")
    pool = SlotPool(max_slots=max(16, jobs))
    results, pending, tasks = _load_all(paths, names, exercise, assigned, is_practice, students)
    # What the sandboxes will import (cvxpy, matplotlib, ...: seconds): the zygote imports it now,
    # while this process builds the editions and the first hidden cases, not at the first spawn.
    wanted: set = set()
    for st in pending.values():
        wanted |= set(modules_needed([c.source for c in st["cells"]]))
    _preload(sorted(wanted))
    graded = [(ex, gf) for ex in {id(st["ex"]): st["ex"] for st in pending.values()}.values() for gf in ex.functions]
    for ex, gf in graded:
        _preload(modules_needed((), edition_for(ex, gf).path), wanted)
    warm_references([gf for _, gf in graded])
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
                st["sub"] = _Submission(st.get("digest") or submission_digest(cells),
                                        st["t0"] + limits.submission_seconds)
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


def _preload(modules, asked: Optional[set] = None) -> None:
    """Have the zygote import ``modules`` (those not in ``asked`` yet, which then holds them too),
    in the background, ahead of the sandboxes that need them. A speed-up only: each spawn names
    what its sandbox needs anyway, so a failure here costs nothing."""
    from .sandbox.grader import zygote

    asked = set() if asked is None else asked
    todo = [m for m in modules if m not in asked]
    asked.update(todo)
    if not todo:
        return

    def run() -> None:
        try:
            zygote().preload(todo)
        except Exception:  # pragma: no cover - the zygote died: the next spawn restarts it
            pass
    threading.Thread(target=run, name="irl_lab-zygote-preload", daemon=True).start()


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
    res.weak_isolation = WEAK_ISOLATION in res.isolation
    if sub is not None:  # in the registry's order, whatever order the jobs finished in
        res.upstream_calls = {gf.name: sub.upstream_calls[gf.name] for gf in ex.functions
                              if gf.name in sub.upstream_calls}
    if sub is not None and sub.skipped:
        res.incidents += 1
        res.notes[:0] = [sub.skipped[k] for k in sorted(sub.skipped)]
    res.execution_time = time.monotonic() - st["t0"] if st["t0"] else 0.0
    return res


def grade_notebook(path, **kwargs) -> SubmissionResult:
    """Grade one notebook (see :func:`grade_paths` for the keyword arguments)."""
    return grade_paths([path], **kwargs)[0]


