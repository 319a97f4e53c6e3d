"""Solution source -> student notebook.

An exercise is authored once, as ``solutions/NN_name.solution.md`` (a MyST
Markdown notebook, jupytext header), outside ``exercises/`` so that ``make lab``,
which serves ``exercises/``, never shows a solution. :data:`SOLUTIONS_DIR` is the
one place that says where they are. In code cells, each region between
``### BEGIN SOLUTION`` and ``### END SOLUTION`` (the markers nbgrader and otter
share) becomes ``raise NotImplementedError``, at the marker's indentation. In
Markdown cells, ``<!-- BEGIN SOLUTION -->`` / ``<!-- END SOLUTION -->`` regions
become "*Your answer here.*". Cells tagged ``solution-only`` are dropped.

The student notebook ``exercises/NN_name.ipynb`` is a pure function of its
source: no outputs, no execution counts, no timestamps, cell ids numbered in
order, keys sorted. So regenerating it gives the same bytes, and a test can
fail when the committed notebook is out of date.

Chapter links are written in the source as ``[...](../book/NN_name.md#anchor)``.
In the student notebook they point at the chapter's HTML page: under the
book's published address (``html.baseurl`` in ``book/_config.yml``) if it has
one, else at ``/irl-lab-book/NN_name.html#anchor``, where the course's
JupyterLab (``make lab``, the zip's ``install.py --lab``: see
:mod:`irl_lab.grading.lab`) serves the built book. A relative link could not
work: JupyterLab serves nothing outside its notebook folder. The book shows each
student notebook too, unexecuted, as ``book/exercises/NN_name.ipynb`` (also
generated here): there the links are the book's own cross-references.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Optional

__all__ = ["strip_solutions", "student_notebook", "book_notebook", "solution_path", "student_path",
           "book_path", "book_url", "assign", "EXERCISES_DIR", "SOLUTIONS_DIR", "BOOK_DIR",
           "KERNELSPEC", "LANGUAGE_INFO", "BOOK_ROUTE", "solution_names", "stale_notebooks"]

EXERCISES_DIR = Path(__file__).resolve().parents[2] / "exercises"
#: The solution sources: never under EXERCISES_DIR (the folder `make lab` serves).
SOLUTIONS_DIR = EXERCISES_DIR.parent / "solutions"
BOOK_DIR = EXERCISES_DIR.parent / "book"
#: Where the course's JupyterLab serves the built book (see irl_lab.grading.lab).
BOOK_ROUTE = "irl-lab-book"
#: The chapter links' base without a published address: server-absolute, on the course's JupyterLab.
LOCAL_BOOK = "/" + BOOK_ROUTE
#: The kernel metadata of every student notebook (the kernel `make lab` and install.py register).
KERNELSPEC = {"display_name": "Python 3 (irl-lab)", "language": "python", "name": "python3"}
LANGUAGE_INFO = {"name": "python"}
_CHAPTER_LINK = re.compile(r"\[([^\]]*)\]\(\.\./book/(\d\d_[A-Za-z0-9_]+)\.md(#[^)\s]*)?\)")


def book_url(book_dir: Path = BOOK_DIR) -> str:
    """Where the notebooks' chapter links point: ``html.baseurl`` of the book's config, else the local build."""
    cfg = Path(book_dir) / "_config.yml"
    base = ""
    if cfg.exists():
        import yaml

        data = yaml.safe_load(cfg.read_text(encoding="utf-8")) or {}
        base = str((data.get("html") or {}).get("baseurl") or "").strip()
    return base.rstrip("/") or LOCAL_BOOK


def _chapter_links(text: str, to: str) -> str:
    """Rewrite ``[text](../book/NN.md#a)`` links: to the HTML page under ``to``, or (to="book") a
    book cross-reference (a ``{doc}`` role, which finds the chapter as .md or, in the PDF's
    scratch book, as its executed .ipynb)."""
    def sub(m):
        label, chapter, anchor = m.group(1), m.group(2), m.group(3) or ""
        if to == "book":
            if anchor:
                return f"[{label}](../{chapter}.md{anchor})"
            return f"{{doc}}`{label.replace('*', '')} <../{chapter}>`"
        return f"[{label}]({to}/{chapter}.html{anchor})"

    return _CHAPTER_LINK.sub(sub, text)

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
MD_BEGIN, MD_END = "<!-- BEGIN SOLUTION -->", "<!-- END SOLUTION -->"


class SolutionMarkerError(ValueError):
    """Unbalanced or nested solution markers; the message names the cell and line."""


def strip_solutions(source: str, *, begin: str = BEGIN, end: str = END,
                    replacement: tuple = ("# YOUR CODE HERE", "raise NotImplementedError"),
                    where: str = "cell") -> str:
    """Replace every begin/end region of ``source`` by ``replacement`` lines at the marker's indentation."""
    out, start = [], None
    for n, line in enumerate(source.split("\n"), 1):
        s = line.strip()
        if s == begin:
            if start is not None:
                raise SolutionMarkerError(f"{where}, line {n}: {begin} inside another solution (opened at line {start})")
            start = n
            indent = line[: len(line) - len(line.lstrip())]
            out += [indent + r for r in replacement]
        elif s == end:
            if start is None:
                raise SolutionMarkerError(f"{where}, line {n}: {end} without {begin}")
            start = None
        elif start is None:
            out.append(line)
    if start is not None:
        raise SolutionMarkerError(f"{where}, line {start}: {begin} is never closed")
    return "\n".join(out)


def solution_path(name: str, root: Path = SOLUTIONS_DIR) -> Path:
    return Path(root) / f"{name}.solution.md"


def student_path(name: str, root: Path = EXERCISES_DIR) -> Path:
    return Path(root) / f"{name}.ipynb"


def student_notebook(source_text: str, name: str, *, links: Optional[str] = None) -> str:
    """The student notebook (``.ipynb`` JSON text) generated from a MyST solution source.

    ``links``: where chapter links point (default :func:`book_url`; "book" for the book's copy).
    """
    import jupytext
    import nbformat

    links = book_url() if links is None else links

    nb = jupytext.reads(source_text, fmt="md:myst")
    cells = []
    for i, cell in enumerate(nb.cells, 1):
        tags = list(cell.get("metadata", {}).get("tags", []))
        if "solution-only" in tags:
            continue
        where = f"{name}: cell {i}"
        meta = {"tags": tags} if tags else {}
        if cell.cell_type == "code":
            src = strip_solutions(cell.source, where=where)
            new = nbformat.v4.new_code_cell(src, metadata=meta)
        elif cell.cell_type == "markdown":
            src = strip_solutions(cell.source, begin=MD_BEGIN, end=MD_END,
                                  replacement=("*Your answer here.*",), where=where)
            src = _chapter_links(src, links)
            new = nbformat.v4.new_markdown_cell(src, metadata=meta)
        else:
            new = nbformat.v4.new_raw_cell(cell.source, metadata=meta)
        cells.append(new)
    for k, c in enumerate(cells, 1):
        c["id"] = f"cell-{k:02d}"  # deterministic, unlike nbformat's random ids
    kernel = (nb.metadata.get("kernelspec") or {}).get("name", "python3")
    if kernel != KERNELSPEC["name"]:
        raise ValueError(f"{name}: kernelspec {kernel!r}; the course's kernel is {KERNELSPEC['name']!r}")
    out = nbformat.v4.new_notebook(cells=cells, metadata={
        "kernelspec": dict(KERNELSPEC),
        "language_info": dict(LANGUAGE_INFO),
        "irl_lab": {
            "exercise": name,
            "generated_from": f"{name}.solution.md",
            "note": "Generated by `python -m irl_lab.grading assign`; edit the solution source instead.",
        },
    })
    if links == "book":
        # Shown, not run: the stubs raise. The download button offers the student notebook itself
        # (`make book` puts it in place of this copy's source).
        out.metadata["mystnb"] = {"execution_mode": "off"}
        intro = nbformat.v4.new_markdown_cell(
            "```{note}\n:class: irl-exercise-page\nThis is the student notebook of this exercise, shown here unexecuted. Download it "
            "with the download button at the top of the page (`.ipynb`), open it in JupyterLab "
            "(`make lab` in the repository) and work through it there.\n```")
        intro["id"] = "book-note"
        out.cells.insert(1 if out.cells and out.cells[0].cell_type == "markdown" else 0, intro)
    out.nbformat, out.nbformat_minor = 4, 5
    nbformat.validate(out)
    text = nbformat.writes(out)
    return text if text.endswith("\n") else text + "\n"


def book_path(name: str, book_dir: Path = BOOK_DIR) -> Path:
    return Path(book_dir) / "exercises" / f"{name}.ipynb"


def book_notebook(source_text: str, name: str) -> str:
    """The book's copy of the student notebook: chapter links are cross-references, execution is off."""
    return student_notebook(source_text, name, links="book")


def assign(name: str, *, root: Path = EXERCISES_DIR, check: bool = False,
           book_dir: Optional[Path] = None, solutions: Optional[Path] = None) -> bool:
    """Generate ``NN_name.ipynb`` in ``root`` (and, for the repository's exercises, the book's copy)
    from its source in ``solutions`` (default :data:`SOLUTIONS_DIR`, or ``root`` itself when
    ``root`` is another folder holding its own sources).

    Returns True if a notebook on disk was (``check=False``) or would be
    (``check=True``) changed; with ``check=True`` nothing is written.
    """
    if solutions is None:
        solutions = SOLUTIONS_DIR if Path(root).resolve() == EXERCISES_DIR else root
    src_text = solution_path(name, solutions).read_text(encoding="utf-8")
    outputs = [(student_path(name, root), student_notebook(src_text, name))]
    if book_dir is None and Path(root).resolve() == EXERCISES_DIR:
        book_dir = BOOK_DIR
    if book_dir is not None and Path(book_dir).is_dir():
        outputs.append((book_path(name, book_dir), book_notebook(src_text, name)))
    changed = False
    for dst, text in outputs:
        old: Optional[str] = dst.read_text(encoding="utf-8") if dst.exists() else None
        if old == text:
            continue
        changed = True
        if not check:
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_text(text, encoding="utf-8")
    return changed


def solution_names(root: Path = SOLUTIONS_DIR) -> list:
    """Names of every exercise with a solution source in ``root``."""
    return sorted(re.sub(r"\.solution\.md$", "", p.name) for p in Path(root).glob("*.solution.md"))


def stale_notebooks(root: Path = EXERCISES_DIR, solutions: Path = SOLUTIONS_DIR) -> list:
    """Names of the exercises whose student notebook in ``root`` is missing or differs from what
    its source in ``solutions`` generates (the book's copies are not looked at)."""
    stale = []
    for name in solution_names(solutions):
        nb = student_path(name, root)
        text = student_notebook(solution_path(name, solutions).read_text(encoding="utf-8"), name)
        if not nb.exists() or nb.read_text(encoding="utf-8") != text:
            stale.append(name)
    return stale
