"""The documents agree with what ships: the number of notebooks every document states, the install
commands of the README and the preface (the Makefile targets, interpreters, files and tools they
name), and the defaults of `make lab`'s options."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading.assign import EXERCISES_DIR, solution_names
from irl_lab.grading.bundle import build_bundle, student_readme

REPO = Path(__file__).resolve().parents[1]
MAKEFILE = (REPO / "Makefile").read_text()
_WORDS = {w: i for i, w in enumerate(
    "zero one two three four five six seven eight nine ten eleven twelve".split())}
_COUNT = re.compile(r"\b(" + "|".join(_WORDS) + r"|\d+)\s+(?:student\s+|exercise\s+)?notebooks\b", re.I)
# Where the number of notebooks is stated (book/09 is the book's own, and checked there).
DOCUMENTS = ["README.md", "exercises/README.md", "Makefile", "book/00_preface.md", "book/intro.md",
             "irl_lab/grading/__main__.py", "irl_lab/grading/bundle.py", "irl_lab/grading/assign.py",
             "irl_lab/grading/__init__.py", "irl_lab/grading/README.md"]
INSTALL_DOCS = ["README.md", "book/00_preface.md", "exercises/README.md"]


def _shipped() -> int:
    nbs = sorted(p.stem for p in EXERCISES_DIR.glob("*.ipynb"))
    assert nbs == solution_names() == sorted(C.exercises()), "a notebook per solution source per exercise"
    return len(nbs)


def _stated(text: str) -> list:
    return [(m.group(0), _WORDS.get(m.group(1).lower(), None) if not m.group(1).isdigit() else int(m.group(1)))
            for m in _COUNT.finditer(text)]


def test_the_count_pattern_finds_a_stated_number():
    assert _stated("opens the six student notebooks") == [("six student notebooks", 6)]
    assert _stated("holds the wheel, the 7 notebooks") == [("7 notebooks", 7)]


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_document_states_the_number_of_notebooks_that_ship(doc):
    n = _shipped()
    text = (REPO / doc).read_text(encoding="utf-8")
    wrong = [s for s, k in _stated(text) if k != n]
    assert not wrong, f"{doc} says {wrong}; {n} notebooks ship"


def test_the_zip_ships_every_notebook_and_its_readme_says_how_many(tmp_path):
    n = _shipped()
    book = tmp_path / "html"
    book.mkdir()
    (book / "index.html").write_text("<html></html>")
    wheel = tmp_path / "irl_lab-0.0.0-py3-none-any.whl"
    wheel.write_bytes(b"not used")
    names = build_bundle(tmp_path / "c.zip", wheel, book_html=book)
    assert len([x for x in names if x.startswith("irl-lab-course/notebooks/") and x.endswith(".ipynb")]) == n
    with zipfile.ZipFile(tmp_path / "c.zip") as z:
        readme = z.read("irl-lab-course/README.md").decode()
    assert [k for _, k in _stated(readme)] == [n], readme[:200]
    assert readme == student_readme(n)


# ------------------------------------------------------------------ install commands

def _targets() -> set:
    return set(re.findall(r"^([A-Za-z][\w-]*)\s*:(?!=)", MAKEFILE, flags=re.M))


def _commands(doc: str) -> list:
    """The shell lines of the document's ```bash blocks (continuations joined)."""
    text = (REPO / doc).read_text(encoding="utf-8")
    lines = []
    for block in re.findall(r"```(?:bash|sh|console)\n(.*?)```", text, flags=re.S):
        block = re.sub(r"\\\n\s*", " ", block)
        for ln in block.splitlines():
            ln = ln.split(" #", 1)[0].strip()
            if ln and not ln.startswith("#"):
                lines.append(ln)
    return lines


def _subcommands() -> set:
    return set(re.findall(r"add_parser\(\s*\"([\w-]+)\"", (REPO / "irl_lab/grading/__main__.py").read_text()))


def test_the_command_parser_sees_the_readmes_commands():
    assert "make book" in _commands("README.md") and "make test" in _commands("README.md")
    assert {"book", "test", "venv", "lab", "dist"} <= _targets()
    assert {"grade", "assign", "bundle"} <= _subcommands()


@pytest.mark.parametrize("doc", INSTALL_DOCS)
def test_the_install_commands_name_what_ships(doc):
    python = re.search(r"^PYTHON \?= (\S+)", MAKEFILE, flags=re.M).group(1)
    venv_reqs = re.findall(r"pip install [^\n]*-r (\S+)", MAKEFILE)
    assert venv_reqs == ["environment.lock"], venv_reqs
    problems = []
    for cmd in _commands(doc):
        words = cmd.split()
        for i, w in enumerate(words):
            if w == "make" and i + 1 < len(words) and not words[i + 1].startswith("-") and "=" not in words[i + 1]:
                if words[i + 1] not in _targets():
                    problems.append(f"{cmd}: no Makefile target {words[i + 1]}")
            if re.fullmatch(r"python3(\.\d+)?", w) and w != python:
                problems.append(f"{cmd}: {w}, while the Makefile makes the venv with {python}")
            if w == "-r" and i + 1 < len(words) and words[i + 1] != "environment.lock":
                problems.append(f"{cmd}: installs {words[i + 1]}, while `make venv` installs environment.lock")
            if w.startswith(".venv/bin/"):
                if not (REPO / w).exists():
                    problems.append(f"{cmd}: {w} is not in the venv")
            if w == "irl_lab.grading" and i >= 1 and words[i - 1] == "-m" and i + 1 < len(words):
                if words[i + 1] not in _subcommands():
                    problems.append(f"{cmd}: no subcommand {words[i + 1]}")
            path = w.split("=", 1)[-1]  # VAR=path too
            if path.endswith(".py") and "/" in path and not path.startswith("irl-lab-course/"):
                if not (REPO / path).exists():
                    problems.append(f"{cmd}: no file {path}")
        if "irl-lab-course/install.py" in cmd:
            from irl_lab.grading.bundle import INSTALL_PY

            assert "--lab" in INSTALL_PY and python in INSTALL_PY
    assert not problems, problems


def test_readme_and_preface_install_the_same_way():
    readme, preface = _commands("README.md"), _commands("book/00_preface.md")
    assert "make venv" in preface or {"make book", "make test"} <= set(preface)
    assert not [c for c in readme + preface if "pip install" in c], "installs go through make venv (the lock)"


def test_make_labs_option_defaults_are_the_readmes():
    defaults = dict(re.findall(r"^(LAB_\w+) \?=[ \t]*(.*)$", MAKEFILE, flags=re.M))
    assert set(defaults) == {"LAB_PORT", "LAB_ARGS"}
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    said = {}
    for var, value, empty in re.findall(r"`(LAB_\w+)`[^`(|]*\(default (?:`([^`]*)`|(empty))", readme):
        said[var] = "" if empty else value
    assert said == {k: v.strip() for k, v in defaults.items()}, (said, defaults)
    # A `VAR=value` stated as a setting (not an example `make lab VAR=...`) is the default.
    for var, value in re.findall(r"(?<!make lab )`(LAB_\w+)=([^`]*)`", readme):
        assert value == defaults[var].strip(), f"README: `{var}={value}`, the Makefile's default is {defaults[var]!r}"
