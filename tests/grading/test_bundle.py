"""The course zip for students outside the repository (make dist): what is in it, that it refuses
out-of-date notebooks, that its install.py's JupyterLab starts as root and opens every chapter link
of its notebooks (and of the notebooks downloaded from the book), and that its wheel's irl_lab
runs a student notebook's check() with no repository around."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading.assign import solution_names
from irl_lab.grading.bundle import BOOK_HTML, STUDENT_PACKAGES, build_bundle

from .._jupyter import follow, free_port, markdown_links, new_token, serve, server_args
from ._support import REPO, SOLUTIONS

NB_DIR = "irl-lab-course/notebooks/"


def _fake_book(d: Path) -> Path:
    (d / "_static").mkdir(parents=True)
    (d / "index.html").write_text("<html><body>book</body></html>")
    (d / "_static" / "a.css").write_text("body {}")
    return d


def _install_module(course: Path):
    """The zip's install.py, imported (not run: its main() would install from PyPI)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("irl_lab_course_install", course / "install.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    leftovers = [p for p in (REPO / "build", REPO / "irl_lab.egg-info") if not p.exists()]
    try:
        subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "--disable-pip-version-check", "-w", str(out), str(REPO)], check=True, cwd=out,
                       capture_output=True, timeout=300)
    finally:  # setuptools builds in the source tree: leave it as it was
        for p in leftovers:
            shutil.rmtree(p, ignore_errors=True)
    (w,) = out.glob("irl_lab-*.whl")
    return w


def test_the_bundle_holds_the_notebooks_the_book_the_wheel_the_pins_and_the_installer(wheel, tmp_path):
    out = tmp_path / "course.zip"
    book = _fake_book(tmp_path / "html")
    names = build_bundle(out, wheel, book_html=book)
    again = tmp_path / "again.zip"
    build_bundle(again, wheel, book_html=book)
    assert again.read_bytes() == out.read_bytes(), "reproducible"
    with zipfile.ZipFile(out) as z:
        assert sorted(z.namelist()) == sorted(names)
        nbs = sorted(n for n in names if n.startswith(NB_DIR))
        assert [Path(n).stem for n in nbs] == sorted(C.exercises()) == solution_names()
        for n in nbs:
            assert z.read(n) == (REPO / "exercises" / Path(n).name).read_bytes()
        assert not [n for n in names if "solution" in n.lower()], "no solution source in the zip"
        assert z.read("irl-lab-course/book/index.html") == (book / "index.html").read_bytes()
        assert "irl-lab-course/book/_static/a.css" in names
        reqs = z.read("irl-lab-course/requirements.txt").decode().split()
        assert [r.split("==")[0] for r in reqs] == list(STUDENT_PACKAGES) and all("==" in r for r in reqs)
        assert z.read("irl-lab-course/constraints.txt") == (REPO / "environment.lock").read_bytes()
        assert f"irl-lab-course/{wheel.name}" in names
        compile(z.read("irl-lab-course/install.py"), "install.py", "exec")
        assert "python3.11 irl-lab-course/install.py" in z.read("irl-lab-course/README.md").decode()
    with pytest.raises(ValueError, match="not an irl_lab wheel"):
        build_bundle(out, tmp_path / "other.zip", book_html=book)
    with pytest.raises(ValueError, match="no built book"):
        build_bundle(out, wheel, book_html=tmp_path / "nothing")


def test_the_bundle_refuses_a_notebook_out_of_date_with_its_source(wheel, tmp_path):
    book = _fake_book(tmp_path / "html")
    root = tmp_path / "exercises"
    root.mkdir()
    for name in solution_names():
        shutil.copy(REPO / "exercises" / f"{name}.ipynb", root)
    build_bundle(tmp_path / "ok.zip", wheel, root, book_html=book)
    nb = root / "02_policy_value.ipynb"
    opened = json.loads(nb.read_text())
    opened["metadata"]["language_info"]["version"] = "3.11.9"  # what an autosave after opening leaves
    nb.write_text(json.dumps(opened, indent=1))
    with pytest.raises(ValueError, match="02_policy_value.ipynb.*assign"):
        build_bundle(tmp_path / "stale.zip", wheel, root, book_html=book)
    assert not (tmp_path / "stale.zip").exists()
    nb.unlink()
    with pytest.raises(ValueError, match="02_policy_value.ipynb"):
        build_bundle(tmp_path / "missing.zip", wheel, root, book_html=book)


def test_make_dist_checks_the_notebooks_before_it_builds_anything():
    recipe = subprocess.run(["make", "-n", "--no-print-directory", "dist"], cwd=REPO, capture_output=True,
                            text=True, timeout=120, env={k: v for k, v in os.environ.items() if not k.startswith("MAKE")})
    assert recipe.returncode == 0, recipe.stderr
    lines = recipe.stdout.splitlines()
    check = next(i for i, ln in enumerate(lines) if "irl_lab.grading assign --check" in ln)
    wheel = next(i for i, ln in enumerate(lines) if "pip wheel" in ln)
    bundle = next(i for i, ln in enumerate(lines) if "irl_lab.grading bundle" in ln)
    assert check < wheel < bundle


def test_install_py_starts_jupyterlab_as_root_with_allow_root(wheel, tmp_path, monkeypatch):
    book = _fake_book(tmp_path / "html")
    build_bundle(tmp_path / "c.zip", wheel, book_html=book)
    with zipfile.ZipFile(tmp_path / "c.zip") as z:
        z.extractall(tmp_path)
    mod = _install_module(tmp_path / "irl-lab-course")
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    assert "--allow-root" in mod.lab_command("/v/bin")
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert "--allow-root" not in mod.lab_command("/v/bin")


def test_the_zips_jupyterlab_opens_every_chapter_link_of_its_and_the_books_notebooks(wheel, tmp_path):
    """The unpacked zip, served by install.py's own command (as this user: root in CI), with the
    repository venv's JupyterLab standing in for the one install.py would install from PyPI."""
    if not (BOOK_HTML / "index.html").exists():
        pytest.fail("no built book (book/_build/html): `make test` builds it first; or run `make book`")
    build_bundle(tmp_path / "c.zip", wheel)
    with zipfile.ZipFile(tmp_path / "c.zip") as z:
        z.extractall(tmp_path)
    course = tmp_path / "irl-lab-course"
    # The notebook a reader downloads from the book's Exercises page is the student notebook itself.
    downloads = sorted((course / "book" / "_sources" / "exercises").glob("*.ipynb"))
    assert [p.name for p in downloads] == [f"{n}.ipynb" for n in solution_names()]
    for p in downloads:
        assert p.read_bytes() == (course / "notebooks" / p.name).read_bytes(), f"{p.name}: the download differs"
        page = (course / "book" / "exercises" / f"{p.stem}.html").read_text(encoding="utf-8")
        assert f"_sources/exercises/{p.name}" in page, f"{p.stem}.html offers no download of {p.name}"
    mod = _install_module(course)
    work = tmp_path / "work"
    port, token = free_port(), new_token()
    argv = mod.lab_command(REPO / ".venv" / "bin", course) + server_args(port, token, work)
    if os.geteuid() == 0:
        assert "--allow-root" in argv
    with serve(argv, course, work, port, token) as server:
        listed = [i["name"] for i in server.json("/api/contents/")["content"]]
        assert sorted(n for n in listed if n.endswith(".ipynb")) == [p.name for p in downloads]
        problems = []
        for nb in sorted((course / "notebooks").glob("*.ipynb")) + downloads:
            links = markdown_links(nb.read_text(encoding="utf-8"))
            assert links, nb
            problems += [f"{nb.name}: {p}" for p in (follow(server, h) for h in links) if p]
        assert not problems, problems


def test_the_wheel_alone_runs_check_outside_the_repository(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--disable-pip-version-check",
                    "--target", str(site), str(wheel)], check=True, capture_output=True, timeout=300)
    nb = json.loads((REPO / "exercises" / "04_svm_analogy.ipynb").read_text())
    code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    script = tmp_path / "run.py"
    script.write_text(code.replace("plt.show()", "pass") + "\nimport irl_lab\nprint('FROM', irl_lab.__file__)\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_")}
    env.update(PYTHONPATH=str(site), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"FROM {site}" in proc.stdout, "the wheel's irl_lab, not the repository's"
    assert "soft_svm: 0/" in proc.stdout and "not implemented yet" in proc.stdout
