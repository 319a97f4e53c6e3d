"""Copied reference code is detected, not prevented.

The reference is public, so a student can paste it into a notebook; the
sandbox cannot tell pasted code from written code. The grader therefore
compares each function of the notebook with the reference of the graded
function and the library functions it calls, as *normalised token streams*:
the AST walked in order, docstrings and annotations dropped, local names
renamed by first appearance, constants reduced to their type. Renaming
variables, reflowing lines or editing comments does not change the stream.

A match is an *incident* for the instructor (a column of the gradebook and
``extra_data`` of results.json), never a silent change of score.

:func:`collusion` compares the students' submissions of one exercise with each
other the same way: every pair of students, every pair of their functions. A
function that matches the reference or the starter notebook is left out (that
is :func:`copied_from_reference`'s, or everyone's), so what remains is code two
students share and nobody gave them. Its findings go to the instructor only
(the ``similar_to`` column, ``collusion.csv``, the console): never into a
score, never onto a student's page.
"""
from __future__ import annotations

import ast
import difflib
import threading
from dataclasses import dataclass
from typing import Optional, Sequence

__all__ = ["tokens", "copied_from_reference", "reference_tokens", "warm_references", "collusion", "Pair",
           "THRESHOLD", "MIN_TOKENS"]

#: SequenceMatcher ratio from which two functions count as the same code.
THRESHOLD = 0.9
#: Shorter functions (a one-line formula) are too alike by nature to compare.
MIN_TOKENS = 40


def _locals(fn: ast.AST) -> set:
    names = set()
    for n in ast.walk(fn):
        if isinstance(n, ast.arg):
            names.add(n.arg)
        elif isinstance(n, ast.Name) and isinstance(n.ctx, (ast.Store, ast.Del)):
            names.add(n.id)
    return names


def tokens(fn: ast.AST) -> list:
    """The normalised token stream of a function definition."""
    local = _locals(fn)
    rename: dict = {}
    out: list = []

    def name(n: str) -> str:
        if n not in local:
            return n
        if n not in rename:
            rename[n] = f"v{len(rename)}"
        return rename[n]

    def visit(n: ast.AST, top: bool = False) -> None:
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = n.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                body = body[1:]  # the docstring
            out.append(type(n).__name__)
            if not top:
                out.append(name(n.name))
            if not isinstance(n, ast.ClassDef):
                for a in n.args.posonlyargs + n.args.args + n.args.kwonlyargs:
                    out.append(name(a.arg))
                for d in n.args.defaults + [d for d in n.args.kw_defaults if d is not None]:
                    visit(d)
            for b in body:
                visit(b)
            return
        if isinstance(n, ast.arg):
            return
        out.append(type(n).__name__)
        if isinstance(n, ast.Name):
            out.append(name(n.id))
        elif isinstance(n, ast.Attribute):
            out.append(n.attr)
        elif isinstance(n, ast.Constant):
            out.append(type(n.value).__name__)
        elif isinstance(n, ast.keyword) and n.arg:
            out.append(n.arg)
        for field, value in ast.iter_fields(n):
            if field in ("annotation", "returns", "type_comment", "ctx"):
                continue
            if isinstance(value, list):
                for v in value:
                    if isinstance(v, ast.AST):
                        visit(v)
            elif isinstance(value, ast.AST):
                visit(value)

    visit(fn, top=True)
    return out


def _ratio(a: list, b: list) -> float:
    return difflib.SequenceMatcher(None, a, b, autojunk=False).ratio()


def _student_defs(cells: Sequence) -> list:
    out = []
    for c in cells:
        try:
            tree = ast.parse(c.source)
        except (SyntaxError, ValueError):
            continue
        for n in tree.body:
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append((c.index, n))
    return out


def _reference_defs(gf) -> list:
    """(dotted name, FunctionDef) of the reference and the library functions it reaches."""
    from .edition import source_graph

    g = source_graph()
    key = g.lookup(gf.reference_name)
    included, _, _ = g.closure([key], [])
    out = []
    for k in sorted(included):
        node = g.modules[k[1]].defs[k[2]]
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.append((f"{k[1]}.{k[2]}", node, k == key))
    return out


_REF_CACHE: dict = {}
_REF_LOCK = threading.Lock()


def reference_tokens(gf) -> list:
    """(dotted name, token stream, is the reference itself) of every library function the
    reference of ``gf`` reaches; computed once per process (the library's parse is the cost)."""
    with _REF_LOCK:
        refs = _REF_CACHE.get(gf.name)
        if refs is None:
            refs = _REF_CACHE[gf.name] = [(n, tokens(d), main) for n, d, main in _reference_defs(gf)]
        return refs


def warm_references(functions: Sequence) -> threading.Thread:
    """Compute :func:`reference_tokens` of ``functions`` in a daemon thread, started and
    returned: a cold start parses the library (about 0.2 s) while it waits for its first
    sandboxes, not after them. :func:`copied_from_reference` waits for it where it must."""
    def work():
        for gf in functions:
            try:
                reference_tokens(gf)
            except Exception:  # pragma: no cover - copied_from_reference raises it again
                pass

    t = threading.Thread(target=work, name="irl_lab-reference-tokens", daemon=True)
    t.start()
    return t


def copied_from_reference(cells: Sequence, gf) -> Optional[str]:
    """A sentence for the instructor if the notebook holds the reference of ``gf`` (or the
    library code it calls) up to renaming, else None."""
    refs = reference_tokens(gf)
    hits = []
    for cell, d in _student_defs(cells):
        t = tokens(d)
        if len(t) < MIN_TOKENS:
            continue
        for ref_name, rt, main in refs:
            if len(rt) < MIN_TOKENS or not (d.name == gf.name or not main):
                continue
            if abs(len(t) - len(rt)) > (1 - THRESHOLD) * max(len(t), len(rt)) * 2:
                continue
            r = _ratio(t, rt)
            if r >= THRESHOLD:
                hits.append(f"{d.name} (code cell {cell}) matches {ref_name} ({r:.0%} of its normalised tokens)")
                break
    if not hits:
        return None
    return f"{gf.name}: code copied from the reference: " + "; ".join(hits[:3])


@dataclass(frozen=True)
class Pair:
    """Two students' functions whose normalised token streams are at least :data:`THRESHOLD` alike."""

    exercise: str
    student_a: str
    submission_a: str
    function_a: str
    cell_a: int
    student_b: str
    submission_b: str
    function_b: str
    cell_b: int
    similarity: float

    def describe(self, student: str) -> str:
        """One line for ``student``'s row: whom and what they share."""
        if student == self.student_a:
            mine, theirs, other = self.function_a, self.function_b, self.student_b
        else:
            mine, theirs, other = self.function_b, self.function_a, self.student_a
        same = mine if mine == theirs else f"{mine} ~ {theirs}"
        return f"{other} ({self.exercise}: {same}, {self.similarity:.0%})"


def _alike(a: list, b: list) -> float:
    """The ratio of two token streams, 0 when a cheap bound already rules it out."""
    if min(len(a), len(b)) < MIN_TOKENS:
        return 0.0
    if abs(len(a) - len(b)) > (1 - THRESHOLD) * max(len(a), len(b)) * 2:
        return 0.0
    m = difflib.SequenceMatcher(None, a, b, autojunk=False)
    if m.real_quick_ratio() < THRESHOLD or m.quick_ratio() < THRESHOLD:
        return 0.0
    return m.ratio()


def collusion(submissions: Sequence, common: Optional[dict] = None) -> list:
    """Pairs of students whose submissions of one exercise share a function, up to renaming.

    Parameters
    ----------
    submissions : sequence of (student, submission name, exercise name, cells)
        ``cells`` as :func:`irl_lab.grading.intake.load_cells` returns them.
    common : dict, optional
        ``{exercise: [token streams]}`` everyone may share (the reference, the starter
        notebook): a function matching one of them is not compared.

    Returns
    -------
    list of Pair
        Sorted by exercise, students and function; each pair of functions once.
    """
    common = common or {}
    by_ex: dict = {}
    for student, name, exercise, cells in submissions:
        if not exercise:
            continue
        shared = common.get(exercise, [])
        defs = []
        for cell, d in _student_defs(cells):
            t = tokens(d)
            if len(t) < MIN_TOKENS or any(_alike(t, c) >= THRESHOLD for c in shared):
                continue
            defs.append((d.name, cell, t))
        by_ex.setdefault(exercise, []).append((student, name, defs))
    pairs = []
    for exercise, subs in sorted(by_ex.items()):
        subs.sort(key=lambda x: (x[0], x[1]))
        for i, (sa, na, da) in enumerate(subs):
            for sb, nb, db in subs[i + 1:]:
                if sa == sb:
                    continue  # two notebooks of one student
                for fa, ca, ta in da:
                    for fb, cb, tb in db:
                        r = _alike(ta, tb)
                        if r >= THRESHOLD:
                            pairs.append(Pair(exercise, sa, na, fa, ca, sb, nb, fb, cb, round(r, 4)))
    return pairs


def common_streams(exercise) -> list:
    """Token streams everyone may share for ``exercise``: its graded functions' references and the
    library code they reach, and the functions of the starter notebook (``exercises/NAME.ipynb``)."""
    from pathlib import Path

    out = []
    for gf in exercise.functions:
        out += [t for _, t, _ in reference_tokens(gf)]
    starter = Path(__file__).resolve().parents[2] / "exercises" / f"{exercise.name}.ipynb"
    if starter.exists():
        from .intake import load_cells

        try:
            cells, _ = load_cells(starter)
        except ValueError:
            cells = []
        out += [tokens(d) for _, d in _student_defs(cells)]
    return out
