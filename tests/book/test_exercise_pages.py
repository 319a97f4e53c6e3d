"""The Exercises part of the built book: each student notebook is a page, shown unexecuted, whose
download button offers the student notebook itself, linked from its chapter and linking back."""
from __future__ import annotations

import re

import pytest

from irl_lab.grading import checks as C
from tests.book._support import BUILD, REPO, REQUIRED, missing_build_reason

NAMES = sorted(C.exercises())


@pytest.fixture(autouse=True)
def _built():
    if not (BUILD / "index.html").exists():
        pytest.fail(missing_build_reason()) if REQUIRED else pytest.skip(missing_build_reason())


@pytest.mark.parametrize("name", NAMES)
def test_each_student_notebook_is_an_unexecuted_page_with_its_download(name):
    page = (BUILD / "exercises" / f"{name}.html").read_text(encoding="utf-8")
    assert 'class="cell_output' not in page, "the stubs raise: the page must not be executed"
    assert "NotImplementedError" in page and "irl-exercise-page" in page
    assert f'href="../_sources/exercises/{name}.ipynb"' in page, "the download button"
    assert (BUILD / "_sources" / "exercises" / f"{name}.ipynb").read_bytes() == \
        (REPO / "exercises" / f"{name}.ipynb").read_bytes(), "the download is the student notebook itself"
    chapter = C.exercise(name).chapter.split("/")[-1][:-3]
    assert f'href="../{chapter}.html"' in page, "links to its chapter's page"
    chapter_page = (BUILD / f"{chapter}.html").read_text(encoding="utf-8")
    assert re.search(rf'href="exercises/{name}\.html"', chapter_page), "its chapter links to it"
    index = (BUILD / "intro.html").read_text(encoding="utf-8")  # index.html redirects there
    assert f"exercises/{name}.html" in index, "in the table of contents"
