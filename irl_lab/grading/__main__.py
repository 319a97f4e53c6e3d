"""Command line: ``python -m irl_lab.grading {grade,gradescope,assign,list,clean,bench,run-autograder}``.

grade PATH... [--exercise NAME] [--out results.json] [--csv gradebook.csv [--per-function]]
      [--feedback DIR] [--jobs N] [--quiet]
    Grade notebooks (a folder means every .ipynb below it; a class folder holds
    one folder per student, alice/02_policy_value.ipynb). Prints a table per
    submission, and progress on stderr: a progress line on a terminal, one line
    per finished submission otherwise (piped, or $CI set); --quiet drops it.
    A submission's student is the folder holding it (a loose notebook in a
    class folder: its file's name), whatever path names it; two submissions that
    would land on one name are an error (exit 2). The exercises set
    (--assigned, else course.toml's [assignment] exercises, else --exercise,
    else what the file names name) makes the columns and totals; a notebook of
    another exercise is a warning. Every file is written before anything is
    printed (``| head`` costs nothing). ``--out`` writes Gradescope's
    results.json when the only PATH is one notebook file, else (a folder, even
    of one notebook, or several paths) {"submissions": {name: results}}.
    ``--csv-format canvas --roster export.csv`` writes Canvas's import
    layout; beside --csv, collusion.csv lists pairs of students whose
    functions match up to renaming (for the instructor only). ``--csv`` writes one row per
    student (a column per exercise, optionally per function, and the total);
    ``--feedback`` one HTML feedback page per student (see gradebook.py).
    Needs a secret ($IRL_LAB_GRADING_SECRET or $IRL_LAB_GRADING_SECRET_FILE);
    ``--practice`` grades without one and marks the results as practice.
    ``--budget`` bounds each submission's total time (default 300 s).
gradescope EXERCISE -o autograder.zip [--secret S] [--config exercises/course.toml]
    Build a Gradescope autograder (setup.sh, run_autograder, the library, the
    lock, a secret, each check's visibility from the instructor's settings).
assign [EXERCISE...] [--check]
    Generate student notebooks from solution sources; --check only reports
    (exit 1) which are out of date.
list [--editions]
    The exercises, their graded functions and checks; with --editions, each
    function's edition too: the upstream stubs, the derived forbidden set and
    why each name is in it (which reference reaches it), what is shared.
clean
    Remove the editions (in /run/irl_lab_editions_sealed, or the temporary directory
    when not root) of every library version no running grader uses.
bundle --wheel dist/irl_lab-*.whl [-o dist/irl-lab-course.zip]
    The course zip for students outside the repository: the wheel, every student
    notebook, the built book, install.py (the one-command install) and the pinned runtime.
bench [--exercise NAME] [--copies 50] [--jobs 2]
    Time the command line on one solution notebook and on a batch of copies.

Exit status: 0 on success (whatever the scores), 1 if a grader error or an
out-of-date notebook was found, 2 on bad usage.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def _progress_mode(quiet: bool) -> str:
    """'line' (one rewritten line, on a terminal), 'log' (a line per submission) or 'off'."""
    if quiet:
        return "off"
    return "line" if sys.stderr.isatty() and not os.environ.get("CI") else "log"


def _secret_or_exit(practice: bool):
    """The grading secret, or (None, message) for exit status 2 (no secret, an unreadable or empty file)."""
    from .framework import NoSecretError, resolve_secret

    try:
        return resolve_secret(practice=practice), None
    except NoSecretError as exc:
        return None, str(exc)
    except OSError as exc:
        path = os.environ.get("IRL_LAB_GRADING_SECRET_FILE", "")
        return None, (f"cannot read the grading secret file IRL_LAB_GRADING_SECRET_FILE={path}: "
                      f"{exc.strerror or exc}")
    except ValueError as exc:
        return None, str(exc)


def _assigned(args, notebooks) -> list:
    """The exercises set: --assigned, else course.toml's [assignment] exercises, else --exercise,
    else the exercises the notebooks' file names name."""
    from .exercises import exercises
    from .intake import exercise_named_by

    known = list(exercises())
    if args.assigned:
        names = [n.strip() for n in args.assigned.split(",") if n.strip()]
    else:
        names = _config_assigned(Path(args.config) if args.config else None)
        if names is None:
            if args.exercise:
                names = [args.exercise]
            else:
                names = sorted({n for n in (exercise_named_by(p.name, known) for p in notebooks) if n})
    unknown = [n for n in names if n not in known]
    if unknown:
        raise KeyError(f"unknown exercise(s) in the exercises set: {', '.join(unknown)} (known: {', '.join(known)})")
    return names


def _config_assigned(path):
    """course.toml's ``[assignment] exercises``, or None if it sets none."""
    import tomllib

    from .visibility import CONFIG

    p = path or CONFIG
    if not p.exists():
        if path is not None:
            raise KeyError(f"no such settings file: {p}")
        return None
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise KeyError(f"{p} is not valid TOML: {exc}")
    names = data.get("assignment", {}).get("exercises")
    if names is None:
        return None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise KeyError(f"{p}: [assignment] exercises must be a list of exercise names")
    return list(names)


class _Out:
    """Printing that a closed pipe (``| head``) ends quietly: the files are written by then."""

    def __init__(self):
        self.closed = False

    def __call__(self, *a, file=None, **k) -> None:
        if self.closed:
            return
        try:
            print(*a, file=file or sys.stdout, **k)
        except BrokenPipeError:
            self.closed = True
            try:  # the interpreter's final flush must not raise on the closed pipe either
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, (file or sys.stdout).fileno())
                os.close(devnull)
            except (OSError, ValueError, AttributeError):
                pass


def _write_outputs(args, results: list, students: list, assigned: list, pairs: list, roster) -> tuple:
    """Write results.json (``--out``), the gradebook and collusion.csv (``--csv``) and the feedback
    pages (``--feedback``), each atomically: ``(failures, pages)``, failures as messages."""
    from . import gradebook, runner
    from .host import write_atomic

    failures = []
    if args.out:
        if len(results) == 1 and not Path(args.paths[0]).is_dir():
            obj = runner.results_json(results[0])
        else:
            obj = {"submissions": {r.submission: runner.results_json(r) for r in results}}
        try:
            write_atomic(Path(args.out), runner.dumps(obj))
        except OSError as exc:
            failures.append(f"results not written: {exc}")
    book = gradebook.Gradebook(results, students, exercises=assigned or None)
    if args.csv:
        try:
            if roster is not None:
                gradebook.write_canvas_csv(book, Path(args.csv), roster)
            else:
                gradebook.write_csv(results, Path(args.csv), per_function=args.per_function, gb=book)
            _write_collusion(Path(args.csv).parent / "collusion.csv", pairs, write_atomic, gradebook.csv_cell)
        except (OSError, ValueError) as exc:
            failures.append(f"gradebook not written: {exc}")
    pages = []
    if args.feedback:
        try:
            pages = gradebook.write_feedback(results, Path(args.feedback), book)
        except OSError as exc:
            failures.append(f"feedback not written: {exc}")
    return failures, pages


def _cmd_grade(args) -> int:
    from . import gradebook, intake, runner, similarity
    from .exercises import exercise as get_exercise
    from .exercises import exercises
    from .host import bound_memory
    from .sandbox.isolation import isolation_refusal
    from .sandbox import Limits

    secret, why = _secret_or_exit(args.practice)
    if why:
        print(why, file=sys.stderr)
        return 2
    bound_memory()

    missing = [p for p in args.paths if not Path(p).exists()]
    if missing:
        print(f"no such file or folder: {', '.join(map(str, missing))}", file=sys.stderr)
        return 2
    paths = runner.find_submissions(args.paths)
    if not paths:
        print("no notebooks found", file=sys.stderr)
        return 2
    refusal = isolation_refusal(args.weak_isolation)
    if refusal:
        print(refusal, file=sys.stderr)
        return 2
    assigned = _assigned(args, paths)
    if args.exercise and assigned and args.exercise not in assigned:
        print(f"--exercise {args.exercise} is not in the exercises set ({', '.join(assigned)})", file=sys.stderr)
        return 2
    try:
        ids = intake.identify(args.paths, paths, list(exercises()))
    except intake.IdentityError as exc:
        print(exc, file=sys.stderr)
        return 2
    students, names = [s for s, _ in ids], [k for _, k in ids]
    roster = None
    if args.csv_format == "canvas":
        if not (args.csv and args.roster):
            print("--csv-format canvas needs --csv and --roster (Canvas's gradebook export)", file=sys.stderr)
            return 2
        try:
            roster = gradebook.read_roster(Path(args.roster), args.roster_key)
        except (OSError, ValueError) as exc:
            print(f"roster not read: {exc}", file=sys.stderr)
            return 2
        absent = sorted({s for s in students if s not in roster})
        if absent:
            print(f"not on the roster {args.roster} (by {args.roster_key}): {', '.join(absent)}", file=sys.stderr)
            return 2
    limits = Limits(call_timeout=args.timeout, startup_timeout=max(args.timeout, args.startup_timeout),
                    submission_seconds=args.budget, weak_isolation=args.weak_isolation, unsafe=args.unsafe)
    show = _progress_mode(args.quiet)
    err = _Out()
    t0 = time.monotonic()
    state = {"below": 0, "incidents": 0}

    def on_done(res, done, total):
        if res.score < res.max_score or not res.checks:
            state["below"] += 1
        if res.incidents or res.grader_error:
            state["incidents"] += 1
        if show == "line":
            err(f"\r\x1b[K[{done}/{total}] graded, {state['below']} below full marks, "
                f"{state['incidents']} with crashes/timeouts/errors, {time.monotonic() - t0:.0f} s",
                file=sys.stderr, end="", flush=True)
        elif show == "log":
            flag = " (crash/timeout/error)" if res.incidents or res.grader_error else ""
            err(f"[{done}/{total}] {res.submission} [{res.exercise or '?'}]: {res.score:g}/"
                f"{res.max_score:g}{flag}, {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)

    results = runner.grade_paths(paths, exercise=args.exercise, limits=limits, jobs=args.jobs,
                                 names=names, on_done=on_done, secret=secret, practice=args.practice,
                                 assigned=assigned, students=students)
    if show == "line":
        err(file=sys.stderr)
    # Students' code compared with each other's: for the instructor only, never in a score.
    pairs = _collusion(results, paths, students, assigned, get_exercise, similarity)
    # Every file first; only then the console (a closed pipe must cost nothing).
    failures, pages = _write_outputs(args, results, students, assigned, pairs, roster)
    out = _Out()
    for res in results:
        out(runner.format_table(res))
        out()
    for pr in pairs:
        out(f"SIMILAR (for the instructor): {pr.student_a}'s {pr.function_a} ({pr.submission_a}, code cell "
            f"{pr.cell_a}) and {pr.student_b}'s {pr.function_b} ({pr.submission_b}, code cell {pr.cell_b}): "
            f"{pr.similarity:.0%} of their normalised tokens")
    if args.feedback and pages:
        out(f"wrote {len(pages)} feedback page(s) to {args.feedback}")
    total = sum(r.score for r in results)
    out(f"{len(results)} submission(s), mean {total / len(results):.3g}, "
        f"{time.monotonic() - t0:.1f} s with --jobs {args.jobs}")
    for f in failures:
        err(f, file=sys.stderr)
    if failures:
        return 1
    return 1 if any(r.grader_error for r in results) else 0


def _collusion(results, paths, students, assigned, get_exercise, similarity) -> list:
    """Collusion pairs among the graded submissions; each result's ``similar`` names its pairs."""
    from .intake import NotebookError, load_cells

    subs = []
    for res, p, who in zip(results, paths, students):
        if not res.checks or not res.exercise:
            continue
        try:
            cells, _ = load_cells(p)
        except NotebookError:
            continue
        subs.append((who, res.submission, res.exercise, cells))
    # Collusion takes two students: an exercise that fewer handed in costs nothing (a cold
    # start grading one notebook would otherwise parse the starter notebook for no pair).
    by_ex: dict = {}
    for who, _, name, _ in subs:
        by_ex.setdefault(name, set()).add(who)
    subs = [s for s in subs if len(by_ex[s[2]]) >= 2]
    common = {name: similarity.common_streams(get_exercise(name)) for name in {s[2] for s in subs}}
    pairs = similarity.collusion(subs, common)
    by_sub = {r.submission: r for r in results}
    for pr in pairs:
        by_sub[pr.submission_a].similar.append(pr.describe(pr.student_a))
        by_sub[pr.submission_b].similar.append(pr.describe(pr.student_b))
    return pairs


def _write_collusion(path: Path, pairs, write_atomic, csv_cell) -> None:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(["exercise", "student_a", "submission_a", "function_a", "cell_a", "student_b", "submission_b",
                "function_b", "cell_b", "similarity"])
    for p in pairs:
        w.writerow([p.exercise, csv_cell(p.student_a), csv_cell(p.submission_a), p.function_a, p.cell_a,
                    csv_cell(p.student_b), csv_cell(p.submission_b), p.function_b, p.cell_b, f"{p.similarity:.4f}"])
    write_atomic(path, "\ufeff" + buf.getvalue())


def _cmd_gradescope(args) -> int:
    from .gradescope import build_autograder

    try:
        origin = build_autograder(args.exercise, Path(args.output), secret=args.secret,
                                  config=Path(args.config) if args.config else None)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"wrote {args.output} for {args.exercise}; secret: {origin}")
    return 0


def _cmd_assign(args) -> int:
    from .assign import assign, solution_names

    names = args.exercises or solution_names()
    stale = []
    for name in names:
        if assign(name, check=args.check):
            stale.append(name)
    if args.check:
        for name in stale:
            print(f"exercises/{name}.ipynb is out of date: run python -m irl_lab.grading assign {name}")
        return 1 if stale else 0
    for name in names:
        print(f"exercises/{name}.ipynb " + ("written" if name in stale else "up to date"))
    return 0


def _cmd_list(args) -> int:
    from .edition import edition_for
    from .exercises import exercises

    for name, ex in sorted(exercises().items()):
        print(f"{name}: {ex.title} ({ex.points:g} points)")
        for f in ex.functions:
            ed = edition_for(ex, f)
            print(f"  {f.name}  ({f.points:g} points; its irl_lab holds: {', '.join(ed.public)})")
            for c in f.checks:
                print(f"    - {c.title} ({c.points:g})")
            if getattr(args, "editions", False):
                _print_edition(ex, f, ed)
    return 0


# -- editions: list --editions and clean (issue 20 item 3, issue 18 item 5) ---------------------
def _print_edition(ex, f, ed) -> None:
    print(f"    edition {ed.path}")
    if ed.upstream:
        print(f"      upstream stubs (computed by the grader): {', '.join(ed.upstream)}")
    shared = tuple(ex.shared) + tuple(f.shared)
    print(f"      shared: {', '.join(shared) if shared else '(none)'}")
    if ed.dropped:
        print(f"      context left out: {', '.join(ed.dropped)}")
    print(f"      forbidden ({len(ed.forbidden)}):")
    for dotted, why in ed.forbidden:
        print(f"        {dotted}: {why}")


def _cmd_clean(args) -> int:
    from .edition import editions_dir, prune_editions, source_graph
    from .edition import library_version

    base = editions_dir()
    removed, freed, busy = prune_editions(base, keep=() if args.all else (library_version(source_graph()),), legacy=True)
    print(f"{base}: removed {len(removed)} editions ({freed / 1e6:.1f} MB)"
          + (f"; kept {len(busy)} library versions in use by a running grader" if busy else ""))
    return 0


def _cmd_bench(args) -> int:
    """Wall-clock times of the real command line: one notebook, then a batch."""
    import subprocess
    import tempfile

    import jupytext

    from .assign import solution_path

    import secrets

    env = dict(os.environ, IRL_LAB_GRADING_SECRET=secrets.token_hex(16))

    def timed(cmd) -> float:
        t = time.monotonic()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        return time.monotonic() - t

    cli = [sys.executable, "-m", "irl_lab.grading", "grade", "--exercise", args.exercise]
    with tempfile.TemporaryDirectory() as d:
        one = Path(d) / "solution.ipynb"
        jupytext.write(jupytext.read(solution_path(args.exercise)), one, fmt="ipynb")
        batch = Path(d) / "batch"
        batch.mkdir()
        for i in range(args.copies):
            (batch / f"student{i:03d}.ipynb").write_bytes(one.read_bytes())
        t_one = timed(cli + [str(one)])
        t_batch = timed(cli + [str(batch), "--jobs", str(args.jobs)])
    load = os.getloadavg()[0]
    print(f"| what | wall time | budget |\n|---|---|---|\n"
          f"| one notebook ({args.exercise} solution, cold start) | {t_one:.1f} s | 20 s |\n"
          f"| {args.copies} notebooks, --jobs {args.jobs} | {t_batch:.1f} s "
          f"({t_batch / args.copies:.2f} s each) | 600 s |\n\n"
          f"{os.cpu_count()} CPUs, load average {load:.1f} when done")
    return 0


def _cmd_bundle(args) -> int:
    from .bundle import build_bundle

    try:
        names = build_bundle(Path(args.output), Path(args.wheel))
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    n_nb = sum("/notebooks/" in n and n.endswith(".ipynb") for n in names)
    print(f"wrote {args.output}: {len(names)} files ({n_nb} notebooks)")
    return 0


def _cmd_run_autograder(args) -> int:
    from .gradescope import run_autograder

    return run_autograder(Path(args.root), weak_isolation=args.weak_isolation)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m irl_lab.grading", description="irl-lab autograder")
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("grade", help="grade notebooks in a sandbox")
    g.add_argument("paths", nargs="+", metavar="PATH")
    g.add_argument("--exercise", help="exercise name (default: from the notebook's metadata or file name)")
    g.add_argument("--out", help="write results JSON here: Gradescope's results.json if the only PATH is one "
                                 "notebook file, else {\"submissions\": {name: results}}")
    g.add_argument("--csv", help="write the gradebook here: one row per student, a column per exercise, total")
    g.add_argument("--per-function", action="store_true", help="also a gradebook column per graded function")
    g.add_argument("--csv-format", choices=("plain", "canvas"), default="plain",
                   help="canvas: Canvas's gradebook-import layout (needs --roster)")
    g.add_argument("--roster", help="Canvas's gradebook export (Student, ID, SIS User ID, SIS Login ID, Section)")
    g.add_argument("--roster-key", default="SIS Login ID",
                   help="the roster column holding each student's folder name (default: SIS Login ID)")
    g.add_argument("--assigned", help="the exercises set, comma-separated (default: exercises/course.toml's "
                   "[assignment] exercises, else --exercise, else what the notebooks' file names name)")
    g.add_argument("--config", help="the instructor's settings (default exercises/course.toml)")
    g.add_argument("--feedback", metavar="DIR", help="write one HTML feedback page per student into DIR")
    g.add_argument("--quiet", action="store_true", help="no progress on stderr")
    g.add_argument("--jobs", type=int, default=1, help="sandboxes run in parallel (default 1)")
    g.add_argument("--timeout", type=float, default=10.0, help="seconds per graded call (default 10)")
    g.add_argument("--startup-timeout", type=float, default=60.0,
                   help="seconds per top-level cell (default 60); a cell that runs out is skipped, "
                        "and --budget bounds the whole submission")
    g.add_argument("--budget", type=float, default=300.0,
                   help="seconds for everything of one submission (default 300)")
    g.add_argument("--practice", action="store_true",
                   help="grade without a secret; results are marked as practice, not a grade")
    g.add_argument("--weak-isolation", action="store_true",
                   help="grade even where Landlock is unavailable (results say so on every line)")
    g.add_argument("--unsafe", action="store_true",
                   help="grade even where, without root and seccomp, a sandbox's processes cannot all be ended")
    g.set_defaults(func=_cmd_grade)
    s = sub.add_parser("gradescope", help="build a Gradescope autograder zip")
    s.add_argument("exercise")
    s.add_argument("-o", "--output", default="autograder.zip")
    s.add_argument("--secret", help="seed secret for the hidden cases (default: $IRL_LAB_GRADING_SECRET or random)")
    s.add_argument("--config", help="the instructor's settings (default exercises/course.toml): "
                   "per-check visibility")
    s.set_defaults(func=_cmd_gradescope)
    a = sub.add_parser("assign", help="generate student notebooks from solution sources")
    a.add_argument("exercises", nargs="*")
    a.add_argument("--check", action="store_true", help="only report out-of-date notebooks")
    a.set_defaults(func=_cmd_assign)
    li = sub.add_parser("list", help="list exercises and checks")
    li.add_argument("--editions", action="store_true", help="and each edition's derived forbidden set")
    li.set_defaults(func=_cmd_list)
    cl = sub.add_parser("clean", help="remove editions of library versions no running grader uses")
    cl.add_argument("--all", action="store_true", help="this library version's too (rebuilt on next use)")
    cl.set_defaults(func=_cmd_clean)
    b = sub.add_parser("bench", help="time grading one notebook and a batch")
    b.add_argument("--exercise", default="02_policy_value")
    b.add_argument("--copies", type=int, default=50)
    b.add_argument("--jobs", type=int, default=2)
    b.set_defaults(func=_cmd_bench)
    d = sub.add_parser("bundle", help="the course zip for students outside the repository (make dist)")
    d.add_argument("-o", "--output", default="dist/irl-lab-course.zip")
    d.add_argument("--wheel", required=True, help="the irl_lab wheel to put in it")
    d.set_defaults(func=_cmd_bundle)
    r = sub.add_parser("run-autograder", help=argparse.SUPPRESS)
    r.add_argument("--root", default="/autograder")
    r.add_argument("--weak-isolation", action="store_true", default=None,
                   help="grade even where Landlock is unavailable (else autograder.json's weak_isolation)")
    r.set_defaults(func=_cmd_run_autograder)
    args = ap.parse_args(argv)
    if getattr(args, "jobs", 1) < 1:
        ap.error("--jobs must be >= 1")
    try:
        return args.func(args)
    except KeyError as exc:
        print(exc.args[0] if exc.args else exc, file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
