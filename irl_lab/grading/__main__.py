"""Command line: ``python -m irl_lab.grading {grade,gradescope,assign,list,clean,bench,run-autograder}``.

grade PATH... [--exercise NAME] [--out results.json] [--csv gradebook.csv [--per-function]]
      [--feedback DIR] [--jobs N] [--quiet]
    Grade notebooks (a folder means every .ipynb below it; a class folder holds
    one folder per student, alice/02_policy_value.ipynb). Prints a table per
    submission, and progress on stderr: a progress line on a terminal, one line
    per finished submission otherwise (piped, or $CI set); --quiet drops it.
    ``--out`` writes Gradescope's results.json when the only PATH is one notebook
    file, else (a folder, even of one notebook, or several paths)
    {"submissions": {name: results}}. ``--csv`` writes one row per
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


#: The grader's own address-space bound (it parses notebooks, builds hidden cases, judges).
GRADER_MEMORY_BYTES = 8 * 1024 ** 3


def _bound_memory(limit: int = GRADER_MEMORY_BYTES) -> None:
    """Cap this process's address space (never raising a lower existing cap)."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = limit if hard == resource.RLIM_INFINITY else min(limit, hard)
    if soft == resource.RLIM_INFINITY or soft > want:
        resource.setrlimit(resource.RLIMIT_AS, (want, hard))


def _isolation_refusal(weak_isolation: bool) -> str:
    """Why grading must not start here ('' if it may): no Landlock without --weak-isolation."""
    from .sandbox.isolation import landlock_abi

    if landlock_abi() >= 1 or weak_isolation:
        return ""
    return ("grading refused: this kernel or container does not provide Landlock, so the checkout, the "
            "submission file and other sandboxes' files would be kept from student code only by file modes. "
            "Pass --weak-isolation to grade anyway; every result then says so.")


def _cmd_grade(args) -> int:
    from . import runner
    from .framework import NoSecretError, resolve_secret
    from .sandbox import Limits

    try:
        secret = resolve_secret(practice=args.practice)
    except NoSecretError as exc:
        print(exc, file=sys.stderr)
        return 2
    _bound_memory()

    paths = runner.find_submissions(args.paths)
    missing = [p for p in paths if not p.exists()]
    if missing:
        print(f"no such file or folder: {', '.join(map(str, missing))}", file=sys.stderr)
        return 2
    if not paths:
        print("no notebooks found", file=sys.stderr)
        return 2
    refusal = _isolation_refusal(args.weak_isolation)
    if refusal:
        print(refusal, file=sys.stderr)
        return 2
    limits = Limits(call_timeout=args.timeout, startup_timeout=max(args.timeout, args.startup_timeout),
                    submission_seconds=args.budget, weak_isolation=args.weak_isolation, unsafe=args.unsafe)
    show = _progress_mode(args.quiet)
    t0 = time.monotonic()
    state = {"below": 0, "incidents": 0}

    def on_done(res, done, total):
        if res.score < res.max_score or not res.checks:
            state["below"] += 1
        if res.incidents or res.grader_error:
            state["incidents"] += 1
        if show == "line":
            sys.stderr.write(f"\r\x1b[K[{done}/{total}] graded, {state['below']} below full marks, "
                             f"{state['incidents']} with crashes/timeouts/errors, {time.monotonic() - t0:.0f} s")
            sys.stderr.flush()
        elif show == "log":
            flag = " (crash/timeout/error)" if res.incidents or res.grader_error else ""
            sys.stderr.write(f"[{done}/{total}] {res.submission} [{res.exercise or '?'}]: {res.score:g}/"
                             f"{res.max_score:g}{flag}, {time.monotonic() - t0:.0f} s\n")
            sys.stderr.flush()

    base = [Path(p) for p in args.paths]
    names = []
    for p in paths:
        name = str(p)
        for b in base:
            if b.is_dir() and b in p.parents:
                name = str(p.relative_to(b))
                break
        names.append(name)
    results = runner.grade_paths(paths, exercise=args.exercise, limits=limits, jobs=args.jobs,
                                 names=names, on_done=on_done, secret=secret, practice=args.practice)
    if show == "line":
        sys.stderr.write("\n")
    for res in results:
        print(runner.format_table(res))
        print()
    if args.out:
        if len(results) == 1 and not Path(args.paths[0]).is_dir():
            obj = runner.results_json(results[0])
        else:
            obj = {"submissions": {r.submission: runner.results_json(r) for r in results}}
        try:
            runner.write_atomic(Path(args.out), runner.dumps(obj))
        except OSError as exc:
            print(f"results not written: {exc}", file=sys.stderr)
            return 1
    if args.csv or args.feedback:
        from . import gradebook

        from .exercises import exercises
        from .intake import student_for

        students = [student_for(p, base, list(exercises())) for p in paths]
        book = gradebook.Gradebook(results, students)
        if args.csv:
            try:
                gradebook.write_csv(results, Path(args.csv), per_function=args.per_function, gb=book)
            except OSError as exc:
                print(f"gradebook not written: {exc}", file=sys.stderr)
                return 1
        if args.feedback:
            pages = gradebook.write_feedback(results, Path(args.feedback), book)
            print(f"wrote {len(pages)} feedback page(s) to {args.feedback}")
    total = sum(r.score for r in results)
    print(f"{len(results)} submission(s), mean {total / len(results):.3g}, "
          f"{time.monotonic() - t0:.1f} s with --jobs {args.jobs}")
    return 1 if any(r.grader_error for r in results) else 0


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
    from .edition import _version

    base = editions_dir()
    removed, freed, busy = prune_editions(base, keep=() if args.all else (_version(source_graph()),), legacy=True)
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
    g.add_argument("--feedback", metavar="DIR", help="write one HTML feedback page per student into DIR")
    g.add_argument("--quiet", action="store_true", help="no progress on stderr")
    g.add_argument("--jobs", type=int, default=1, help="sandboxes run in parallel (default 1)")
    g.add_argument("--timeout", type=float, default=10.0, help="seconds per graded call (default 10)")
    g.add_argument("--startup-timeout", type=float, default=60.0,
                   help="seconds for a notebook's top-level code (default 60)")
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
