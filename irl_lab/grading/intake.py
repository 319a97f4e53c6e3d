"""What arrives to be graded: whose notebook it is, and whether it is the right exercise.

Parsing only: nothing here executes student code.
"""
from __future__ import annotations

import ast
import hashlib
import json
import os
import re
from pathlib import Path
from typing import Optional, Sequence

from .sandbox.wire import Cell

__all__ = ["WrongExerciseError", "wrong_exercise_message", "student_of", "student_for", "NotebookError",
           "load_cells", "find_submissions", "guess_exercise", "exercise_named_by", "MAX_NOTEBOOK_BYTES",
           "MAX_CELLS", "EMPTY_MESSAGE", "identify", "IdentityError"]

_MAX_SOURCE = 4 * 1024 * 1024  # characters of code accepted from one notebook
#: A notebook file larger than this is refused unread (outputs count: clear them).
MAX_NOTEBOOK_BYTES = 8 * 1024 * 1024
#: Code cells accepted from one notebook.
MAX_CELLS = 2000


class WrongExerciseError(ValueError):
    """The notebook's metadata names another exercise than the one being graded, and it
    defines none of this exercise's graded functions."""


def _defined_names(sources: Sequence[str]) -> set:
    """Top-level ``def``/assignment names of the cells that parse (IPython magics already removed)."""
    names = set()
    for src in sources:
        try:
            tree = ast.parse(src)
        except (SyntaxError, ValueError):
            continue
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Assign):
                names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def wrong_exercise_message(sources: Sequence[str], meta_name: Optional[str], ex) -> Optional[str]:
    """The message for a notebook of another exercise, or None if it may well be this one.

    ``meta_name`` is the exercise the notebook's metadata names; ``ex`` the
    exercise being graded. A notebook is refused only if its metadata names a
    different exercise *and* none of ``ex``'s graded functions is defined in
    it, so a student who copied their code into another notebook is still graded.
    """
    if not meta_name or meta_name == ex.name:
        return None
    if _defined_names(sources) & {f.name for f in ex.functions}:
        return None
    return (f"this notebook is exercise {meta_name} (its metadata says so), but this assignment grades "
            f"{ex.name} ({ex.title}), and the notebook defines none of its functions "
            f"({', '.join(f.name for f in ex.functions)}). Did you upload the wrong notebook? "
            f"Submit your {ex.name}.ipynb.")


def student_for(path: Path, folders: Sequence[Path], exercises: Sequence[str] = ()) -> str:
    """The student a notebook belongs to, given the folders named on the command line.

    Below a named folder: the first folder under it (``class/alice/...`` is
    alice's), or the file's stem if it lies directly in it (``class/bob.ipynb``).
    A notebook named on its own: its stem, unless the stem is an exercise's name
    (``alice/02_policy_value.ipynb``), then the folder it is in.
    """
    path = Path(path)
    for base in folders:
        base = Path(base)
        if base.is_dir() and base in path.parents:
            return student_of(path.relative_to(base).as_posix())
    if any(e in path.stem for e in exercises) and path.parent.name:
        return path.parent.name
    return path.stem


def student_of(name: str) -> str:
    """The student a submission belongs to, from its path relative to the class folder.

    ``alice/02_policy_value.ipynb`` (one folder per student, any depth below it)
    belongs to ``alice``; a notebook directly in the class folder,
    ``bob.ipynb``, to ``bob``.
    """
    p = Path(name)
    return p.parts[0] if len(p.parts) > 1 else p.stem


class NotebookError(ValueError):
    """The submission cannot be read as a notebook."""



MAGIC = re.compile(r"^(\s*)[%!]")
_PY_CELL_MAGICS = {"%%time", "%%timeit", "%%capture", "%%prun"}


def _strip_magics(source: str) -> Optional[str]:
    """Remove IPython magics / shell escapes, keeping line numbers; None for a non-Python cell."""
    lines = source.split("\n")
    if lines and lines[0].startswith("%%"):
        if lines[0].split()[0] not in _PY_CELL_MAGICS:
            return None
        lines[0] = ""
    return "\n".join(MAGIC.sub(r"\1pass  # magic removed: ", ln) if MAGIC.match(ln) else ln for ln in lines)


class SubmissionCells(list):
    """The code cells of a submission, with ``whole_digest``: the sha256 of the whole file."""

    whole_digest: str = ""


def load_cells(path: Path) -> tuple:
    """(cells, exercise name from the notebook's metadata or None).

    Reads ``.ipynb`` as JSON and ``.md`` / ``.py`` through jupytext (MyST or
    percent format); raises :class:`NotebookError` if that fails.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise NotebookError(f"the file could not be read ({_os_reason(exc)})") from None
    if size == 0:
        raise NotebookError(EMPTY_MESSAGE)
    if size > MAX_NOTEBOOK_BYTES:
        raise NotebookError(f"the file is {size / 2**20:.1f} MB, larger than the {MAX_NOTEBOOK_BYTES // 2**20} MB "
                            "a notebook may be: clear its outputs (Kernel → Restart & Clear Output), save, "
                            "and submit again")
    try:
        if path.suffix == ".ipynb":
            with open(path, "rb") as f:
                raw = f.read(MAX_NOTEBOOK_BYTES + 1)
            whole = hashlib.sha256(raw).hexdigest()
            if not raw.strip():
                raise NotebookError(EMPTY_MESSAGE)
            try:
                text = raw.decode("utf-8-sig")
            except UnicodeDecodeError:
                raise NotebookError(f"it is not a notebook: not UTF-8 text{_looks_like(raw)}") from None
            try:
                nb = json.loads(text)
            except json.JSONDecodeError as exc:
                raise NotebookError(f"it is not a notebook: not valid JSON ({exc.msg} at line {exc.lineno}, "
                                    f"column {exc.colno}){_looks_like(raw)}") from None
            if not isinstance(nb, dict) or not isinstance(nb.get("cells"), list):
                raise NotebookError("it has no list of cells")
            raw_cells = nb["cells"]
            meta = nb.get("metadata") if isinstance(nb.get("metadata"), dict) else {}
        elif path.suffix in (".md", ".py"):
            import jupytext

            whole = hashlib.sha256(path.read_bytes()).hexdigest()
            nb = jupytext.read(path)
            raw_cells = [dict(c) for c in nb.cells]
            meta = dict(nb.metadata)
        else:
            raise NotebookError(f"{path.suffix or 'no extension'} is not a notebook format (.ipynb)")
    except NotebookError:
        raise
    except OSError as exc:
        raise NotebookError(f"the file could not be read ({_os_reason(exc)})") from None
    except Exception as exc:  # jupytext's parse errors have no common type
        raise NotebookError(f"it is not a notebook: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}") from None
    # The whole file seeds the hidden cases: markdown cells, metadata and outputs included,
    # so a table of answers kept anywhere in the notebook changes the cases it would answer.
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


def exercise_named_by(filename: str, known: Sequence[str]) -> Optional[str]:
    """The exercise whose name appears in ``filename`` (the longest if several), or None."""
    for name in sorted(known, key=len, reverse=True):
        if name in filename:
            return name
    return None


def guess_exercise(path: Path, from_meta: Optional[str], assigned: Sequence[str] = ()) -> Optional[str]:
    """Which exercise a notebook is: its metadata's, else the one its file name names.

    With ``assigned`` (the exercises of the assignment), an exercise among them
    wins: a notebook whose metadata names exercise 1 but which was uploaded as
    exercise 2's file is graded as exercise 2 (and told if it is the wrong notebook).
    """
    from . import exercises as X

    known = list(X.exercises())
    by_name = exercise_named_by(Path(path).name, known)
    for cand in (from_meta, by_name) if assigned else ():
        if cand in assigned:
            return cand
    if from_meta in known:
        return from_meta
    return by_name


def find_submissions(paths: Sequence) -> list:
    """Expand notebooks and folders (every ``*.ipynb`` below, checkpoints excluded), sorted.

    A file named twice (``class/`` and ``class/bob``) is listed once.
    """
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out += [q for q in sorted(p.rglob("*.ipynb")) if ".ipynb_checkpoints" not in q.parts]
        else:
            out.append(p)
    seen, unique = set(), []
    for p in out:
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique




#: What an empty (or whitespace-only) notebook file gets, locally and on Gradescope alike.
EMPTY_MESSAGE = ("the file is empty (0 bytes of notebook): save it in Jupyter (File > Save Notebook), check that "
                 "it opens, and submit it again")


def _os_reason(exc: OSError) -> str:
    return f"{type(exc).__name__}: {exc.strerror or exc}"


def _looks_like(raw: bytes) -> str:
    """A hint when a notebook file is really another kind of file."""
    for magic, what in ((b"%PDF", "a PDF"), (b"PK\x03\x04", "a zip archive"), (b"<", "an HTML page")):
        if raw.lstrip().startswith(magic):
            return f"; it looks like {what} renamed .ipynb: submit the .ipynb file itself"
    return ""


class IdentityError(ValueError):
    """Two different notebooks would be recorded under the same student and name."""


def _direct_exercise_notebooks(folder: Path, known: Sequence[str]) -> bool:
    try:
        return any(q.suffix == ".ipynb" and q.is_file() and exercise_named_by(q.name, known)
                   for q in folder.iterdir())
    except OSError:
        return False


def _is_student_folder(folder: Path, known: Sequence[str]) -> bool:
    """A folder holding exercise notebooks itself (``bob/02_policy_value.ipynb``), none of whose
    subfolders does: one student's. Otherwise a folder is a class folder."""
    if not _direct_exercise_notebooks(folder, known):
        return False
    try:
        subs = [q for q in folder.iterdir() if q.is_dir() and q.name != ".ipynb_checkpoints"]
    except OSError:
        return True
    return not any(_direct_exercise_notebooks(q, known) for q in subs)


def identify(given: Sequence, notebooks: Sequence, known: Sequence[str]) -> list:
    """(student, key) of each notebook, the same whatever path names it.

    ``given`` are the paths named on the command line, ``notebooks`` what they
    expand to (:func:`find_submissions`), ``known`` the exercise names. The
    student is the folder that holds the submission: below a class folder, the
    first folder under it (``class/bob/week2/try.ipynb`` is bob's); a student
    folder named itself (``class/bob``, which holds ``02_policy_value.ipynb``) is
    that student; a notebook named alone whose file name names an exercise is its
    folder's. A loose notebook in a class folder (``class/carol.ipynb``) is the
    student named by its file. The key, ``student/notebook`` (``carol.ipynb`` for
    a loose one), names the submission in results and tables.

    Raises :class:`IdentityError` naming both notebooks if two land on one key.
    """
    given_r = [(Path(g), Path(os.path.realpath(g))) for g in given]
    out, seen = [], {}
    for nb in notebooks:
        nb = Path(nb)
        real = Path(os.path.realpath(nb))
        dirs = [(g, r) for g, r in given_r if r.is_dir() and r in real.parents]
        if dirs and real not in [r for _, r in given_r]:
            _, base = max(dirs, key=lambda gr: len(gr[1].parts))  # the innermost folder named
            if _is_student_folder(base, known):
                student, key = base.name, f"{base.name}/{real.relative_to(base).as_posix()}"
            else:
                rel = real.relative_to(base)
                student = rel.parts[0] if len(rel.parts) > 1 else rel.stem
                key = rel.as_posix()
        else:
            parent = real.parent
            if exercise_named_by(real.name, known) or _is_student_folder(parent, known):
                student, key = parent.name, f"{parent.name}/{real.name}"
            else:
                student, key = real.stem, real.name
        if key in seen and seen[key] != real:
            raise IdentityError(f"two submissions would both be recorded as {key!r}: {seen[key]} and {real} "
                                "(grade them separately, or rename one)")
        seen[key] = real
        out.append((student, key))
    return out
