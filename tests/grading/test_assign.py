"""Solution sources -> student notebooks: up to date, deterministic, nothing of the solution left."""
from __future__ import annotations

import json
import re

import nbformat
import pytest

from irl_lab.grading import checks as C
from pathlib import Path

from irl_lab.grading.assign import (
    BOOK_DIR,
    LOCAL_BOOK,
    SolutionMarkerError,
    assign,
    book_path,
    book_url,
    solution_names,
    solution_path,
    strip_solutions,
    student_notebook,
    student_path,
)

from ._support import EXERCISES, SOLUTIONS

NAMES = solution_names()


def test_every_registered_exercise_has_a_solution_source():
    assert set(C.exercises()) <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_committed_student_notebook_is_up_to_date(name):
    regenerated = student_notebook(solution_path(name).read_text(encoding="utf-8"), name)
    committed = student_path(name).read_text(encoding="utf-8")
    assert committed == regenerated, f"run: python -m irl_lab.grading assign {name}"
    assert assign(name, check=True) is False


@pytest.mark.parametrize("name", NAMES)
def test_generation_is_deterministic_and_clean(name):
    src = solution_path(name).read_text(encoding="utf-8")
    a, b = student_notebook(src, name), student_notebook(src, name)
    assert a == b
    nb = nbformat.reads(a, as_version=4)
    nbformat.validate(nb)
    assert [c["id"] for c in nb.cells] == [f"cell-{i:02d}" for i in range(1, len(nb.cells) + 1)]
    for c in nb.cells:
        if c.cell_type == "code":
            assert c.outputs == [] and c.execution_count is None
    assert nb.metadata["irl_lab"]["exercise"] == name
    assert "jupytext" not in nb.metadata
    assert "SOLUTION" not in a


@pytest.mark.parametrize("name", NAMES)
def test_no_solution_line_survives(name):
    src = solution_path(name).read_text(encoding="utf-8")
    hidden = []
    for region in re.findall(r"### BEGIN SOLUTION\n(.*?)### END SOLUTION", src, flags=re.S):
        hidden += [ln.strip() for ln in region.splitlines() if ln.strip()]
    assert hidden, "the source should have solution regions"
    code = "\n".join(c.source for c in nbformat.reads(student_path(name).read_text(), 4).cells
                     if c.cell_type == "code")
    for line in hidden:
        assert line not in code, f"solution line leaked into the student notebook: {line!r}"


@pytest.mark.parametrize("name", sorted(C.exercises()))
def test_exercise_defines_every_graded_function_links_its_chapter_and_checks(name):
    ex = C.exercise(name)
    nb = nbformat.reads(student_path(name).read_text(), 4)
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for f in ex.functions:
        assert re.search(rf"^def {f.name}\(", code, flags=re.M), f.name
        assert f"check({f.name})" in code, f"no visible check cell for {f.name}"
    chapter = Path(ex.chapter).stem
    assert (EXERCISES / ex.chapter).exists()
    assert f"]({book_url()}/{chapter}.html)" in text, "the chapter's HTML page, not its Markdown source"
    assert "../book/" not in text.replace(LOCAL_BOOK, "")


@pytest.mark.parametrize("name", NAMES)
def test_the_books_copy_is_the_student_notebook_unexecuted_with_cross_references(name):
    student = nbformat.reads(student_path(name).read_text(encoding="utf-8"), 4)
    book = nbformat.reads(book_path(name).read_text(encoding="utf-8"), 4)
    assert book.metadata["mystnb"] == {"execution_mode": "off"}, "its stubs raise: never executed"
    code = [c.source for c in student.cells if c.cell_type == "code"]
    assert [c.source for c in book.cells if c.cell_type == "code"] == code
    text = "\n".join(c.source for c in book.cells if c.cell_type == "markdown")
    chapter = Path(C.exercise(name).chapter).stem if name in C.exercises() else name
    assert f" <../{chapter}>`" in text and "download button" in text
    assert (BOOK_DIR / f"{chapter}.md").exists()
    toc = (BOOK_DIR / "_toc.yml").read_text()
    assert f"file: exercises/{name}\n" in toc, "the Exercises part of the book lists it"
    assert f"{{doc}}`exercises/{name}`" in (BOOK_DIR / f"{chapter}.md").read_text(), "its chapter links to it"


def test_chapter_links_follow_the_books_published_address(tmp_path):
    assert book_url(tmp_path) == LOCAL_BOOK
    (tmp_path / "_config.yml").write_text('html:\n  baseurl: "https://course.example.org/irl/"\n')
    assert book_url(tmp_path) == "https://course.example.org/irl"
    src = solution_path("02_policy_value").read_text(encoding="utf-8")
    nb = student_notebook(src, "02_policy_value", links=book_url(tmp_path))
    assert "](https://course.example.org/irl/02_policy_value.html)" in nb


def test_strip_solutions_keeps_indentation_and_code_around():
    src = "def f(x):\n    y = 1\n    ### BEGIN SOLUTION\n    return x + y\n    ### END SOLUTION\nz = 2"
    assert strip_solutions(src) == (
        "def f(x):\n    y = 1\n    # YOUR CODE HERE\n    raise NotImplementedError\nz = 2")


@pytest.mark.parametrize("src, where", [
    ("### BEGIN SOLUTION\nx\n### BEGIN SOLUTION\n### END SOLUTION", "line 3"),
    ("x\n### END SOLUTION", "line 2"),
    ("a\n### BEGIN SOLUTION\nx", "line 2"),
])
def test_unbalanced_markers_are_errors_naming_the_line(src, where):
    with pytest.raises(SolutionMarkerError, match=where):
        strip_solutions(src, where="cell 7")


def test_markdown_answers_and_solution_only_cells(tmp_path):
    src = (
        "---\njupytext:\n  text_representation:\n    extension: .md\n    format_name: myst\n---\n\n"
        "Explain:\n<!-- BEGIN SOLUTION -->\nBecause.\n<!-- END SOLUTION -->\n\n"
        "```{code-cell} ipython3\n:tags: [solution-only]\nsecret_check = 1\n```\n\n"
        "```{code-cell} ipython3\nx = 1\n```\n"
    )
    nb = json.loads(student_notebook(src, "99_demo"))
    sources = ["".join(c["source"]) for c in nb["cells"]]
    assert any("*Your answer here.*" in s for s in sources)
    assert not any("Because." in s or "secret_check" in s for s in sources)
    assert "x = 1" in sources


def test_solution_sources_live_outside_the_folder_make_lab_serves():
    from irl_lab.grading.assign import EXERCISES_DIR, SOLUTIONS_DIR, stale_notebooks

    assert SOLUTIONS_DIR == SOLUTIONS and EXERCISES_DIR == EXERCISES
    assert EXERCISES_DIR.resolve() not in SOLUTIONS_DIR.resolve().parents and SOLUTIONS_DIR != EXERCISES_DIR
    assert not list(EXERCISES_DIR.rglob("*.solution.md")), "a solution source under exercises/ is served by make lab"
    assert len(NAMES) == len(list(EXERCISES_DIR.glob("*.ipynb")))
    assert stale_notebooks() == []


def test_stale_notebooks_names_an_opened_and_autosaved_notebook(tmp_path):
    from irl_lab.grading.assign import stale_notebooks

    (tmp_path / "sol").mkdir()
    (tmp_path / "ex").mkdir()
    for n in ("02_policy_value", "04_svm_analogy"):
        (tmp_path / "sol" / f"{n}.solution.md").write_bytes(solution_path(n).read_bytes())
    assert assign("02_policy_value", root=tmp_path / "ex", solutions=tmp_path / "sol", book_dir=tmp_path / "none")
    assert stale_notebooks(tmp_path / "ex", tmp_path / "sol") == ["04_svm_analogy"], "missing"
    assign("04_svm_analogy", root=tmp_path / "ex", solutions=tmp_path / "sol", book_dir=tmp_path / "none")
    assert stale_notebooks(tmp_path / "ex", tmp_path / "sol") == []
    nb = tmp_path / "ex" / "04_svm_analogy.ipynb"
    nb.write_text(nb.read_text().replace('"name": "python"\n', '"name": "python",\n   "version": "3.11.7"\n'))
    assert stale_notebooks(tmp_path / "ex", tmp_path / "sol") == ["04_svm_analogy"]


def test_without_a_published_address_links_open_on_the_course_server():
    from irl_lab.grading.assign import BOOK_ROUTE

    assert LOCAL_BOOK == f"/{BOOK_ROUTE}", "server-absolute: JupyterLab opens it on its own server"
    src = solution_path("02_policy_value").read_text(encoding="utf-8")
    nb = student_notebook(src, "02_policy_value", links=LOCAL_BOOK)
    assert f"](/{BOOK_ROUTE}/02_policy_value.html)" in nb and "../book" not in nb
