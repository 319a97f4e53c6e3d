"""What arrives to be graded: whose notebook it is, and whether it is the right exercise.

Parsing only: nothing here executes student code.
"""
from __future__ import annotations

import ast
from pathlib import Path
from typing import Optional, Sequence

__all__ = ["WrongExerciseError", "wrong_exercise_message", "student_of", "student_for"]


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
