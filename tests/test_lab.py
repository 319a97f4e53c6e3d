"""A student's first minutes, in a real browser: ``make lab`` starts JupyterLab on exercises/,
Chromium opens a student notebook, runs every cell, and the page shows each check()'s feedback.
And, through the server's contents API: the solution sources are not served, every chapter link
of every notebook opens its chapter, and saving a notebook that was only opened keeps its bytes.

JupyterLab runs headless on 127.0.0.1 with a random token, its own config, runtime and user
settings (autosave off); Chromium is confined to loopback as in tests/book/test_browser.py.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading.assign import BOOK_ROUTE, SOLUTIONS_DIR, solution_names

from ._jupyter import TIMEOUT, follow, free_port, markdown_links, new_token, serve, server_args

REPO = Path(__file__).resolve().parents[1]
CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
REQUIRED = os.environ.get("IRL_LAB_BOOK_REQUIRED") == "1"  # set by `make test`
EXERCISE = "02_policy_value"
NOTEBOOKS = sorted((REPO / "exercises").glob("*.ipynb"))


def _snapshot() -> dict:
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (REPO / "exercises").glob("*.ipynb")}


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """``make lab`` itself, on exercises/, with a token, autosave off and private settings."""
    if shutil.which("make") is None or not (REPO / ".venv" / "bin" / "jupyter").exists():
        pytest.fail("`make lab` needs GNU make and the venv's JupyterLab (pinned in environment.txt): run `make venv`")
    if not (REPO / "book" / "_build" / "html" / "index.html").exists():
        pytest.fail("no built book (book/_build/html): `make test` builds it first; or run `make book`")
    work = tmp_path_factory.mktemp("lab")
    settings = work / "settings" / "@jupyterlab" / "docmanager-extension"
    settings.mkdir(parents=True)
    (settings / "plugin.jupyterlab-settings").write_text('{"autosave": false}')  # saves are the tests' own
    before = _snapshot()
    checkpoints = REPO / "exercises" / ".ipynb_checkpoints"
    had_checkpoints = checkpoints.exists()
    port, token = free_port(), new_token()
    args = " ".join(server_args(None, token, work))  # the port is LAB_PORT
    argv = ["make", "--no-print-directory", "lab", f"LAB_PORT={port}", f"LAB_ARGS={args}"]
    try:
        with serve(argv, REPO, work, port, token) as server:
            yield server
    finally:
        if not had_checkpoints:  # JupyterLab makes one when it opens a notebook
            shutil.rmtree(checkpoints, ignore_errors=True)
        changed = [p.name for p, (data, _) in before.items() if p.read_bytes() != data]
        for p, (data, mtime) in before.items():  # as they were, mtime too (the book's make rule reads it)
            if p.read_bytes() != data:
                p.write_bytes(data)
            os.utime(p, ns=(mtime, mtime))
        if changed:
            pytest.fail(f"JupyterLab changed {', '.join(changed)} in exercises/")


def test_make_lab_serves_no_solution_source(lab):
    """The solution sources are outside the served folder: not listed, not opened by any URL."""
    names = solution_names()
    assert names and all((SOLUTIONS_DIR / f"{n}.solution.md").exists() for n in names)
    secret_lines = [ln for ln in (SOLUTIONS_DIR / f"{EXERCISE}.solution.md").read_text().splitlines()
                    if ln.strip() and "SOLUTION" not in ln and ln.startswith("    ") and "=" in ln]
    assert secret_lines, "the source should have solution code to look for"
    listed, todo = [], [""]
    while todo:  # every folder the server lists, recursively
        d = todo.pop()
        for item in lab.json(f"/api/contents/{urllib.parse.quote(d)}")["content"]:
            listed.append(item["path"])
            if item["type"] == "directory":
                todo.append(item["path"])
    assert not [p for p in listed if "solution" in p.lower()], listed
    assert {f"{n}.ipynb" for n in names} <= set(listed)
    for n in names:
        for path in (f"/api/contents/{n}.solution.md", f"/files/{n}.solution.md",
                     f"/api/contents/solutions/{n}.solution.md", f"/files/solutions/{n}.solution.md",
                     f"/api/contents/..%2Fsolutions%2F{n}.solution.md", f"/files/..%2Fsolutions%2F{n}.solution.md",
                     f"/api/contents/%2E%2E/solutions/{n}.solution.md",
                     f"/{BOOK_ROUTE}/..%2F..%2F..%2Fsolutions%2F{n}.solution.md",
                     f"/{BOOK_ROUTE}/%2E%2E/%2E%2E/%2E%2E/solutions/{n}.solution.md"):
            status, body = lab.request(path)
            assert status in (400, 403, 404), f"{path}: HTTP {status}"
            assert not any(ln.encode() in body for ln in secret_lines), path


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_chapter_link_opens_its_chapter_under_make_lab(lab, nb):
    links = markdown_links(nb.read_text(encoding="utf-8"))
    chapters = [h for h in links if "/book/" in h or BOOK_ROUTE in h or h.endswith((".html", ".md"))]
    assert chapters, f"{nb.name} links no chapter"
    problems = [p for p in (follow(lab, h) for h in links) if p]
    assert not problems, problems
    status, body = lab.request(f"/{BOOK_ROUTE}/")
    assert status == 200 and body == (REPO / "book" / "_build" / "html" / "index.html").read_bytes()


def test_book_is_served_only_to_a_logged_in_user(lab):
    assert lab.request(f"/{BOOK_ROUTE}/index.html")[0] == 200
    status, _ = lab.request(f"/{BOOK_ROUTE}/index.html", token=None)
    assert status in (302, 401, 403), status


def _kernel_metadata(model: dict) -> dict:
    """The notebook as JupyterLab saves it after a kernel started: its language_info filled in."""
    nb = model["content"]
    nb["metadata"]["kernelspec"] = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}
    nb["metadata"]["language_info"] = {
        "codemirror_mode": {"name": "ipython", "version": 3}, "file_extension": ".py", "mimetype": "text/x-python",
        "name": "python", "nbconvert_exporter": "python", "pygments_lexer": "ipython3",
        "version": sys.version.split()[0]}
    return {"type": "notebook", "format": "json", "content": nb}


def test_saving_a_notebook_that_was_only_opened_keeps_its_bytes(lab):
    path = REPO / "exercises" / f"{EXERCISE}.ipynb"
    before = path.read_bytes()
    model = lab.json(f"/api/contents/{EXERCISE}.ipynb")
    t0 = model["last_modified"]
    saved = lab.json(f"/api/contents/{EXERCISE}.ipynb", "PUT", _kernel_metadata(model))
    assert saved["last_modified"] != t0 or path.read_bytes() == before, "the save happened"
    assert path.read_bytes() == before
    check = subprocess.run([str(REPO / ".venv" / "bin" / "python"), "-m", "irl_lab.grading", "assign", "--check"],
                           cwd=REPO, capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    # A student's own work is saved as it is: only the kernel's metadata goes.
    edited = _kernel_metadata(lab.json(f"/api/contents/{EXERCISE}.ipynb"))
    edited["content"]["cells"][-1]["source"] = "# my answer"
    try:
        lab.json(f"/api/contents/{EXERCISE}.ipynb", "PUT", edited)
        nb = json.loads(path.read_text())
        assert "".join(nb["cells"][-1]["source"]) == "# my answer"
        assert nb["metadata"]["language_info"] == {"name": "python"}
    finally:
        path.write_bytes(before)


@pytest.fixture(scope="module")
def driver():
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        msg = f"{CHROMIUM} or {CHROMEDRIVER} is missing; `make test` installs chromium and chromium-driver"
        pytest.fail(msg) if REQUIRED else pytest.skip(msg)
    profile = tempfile.mkdtemp(prefix="irl-lab-chromium-")
    opts = Options()
    opts.binary_location = str(CHROMIUM)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-background-networking", "--disable-component-update", "--disable-extensions",
                 "--disable-sync", "--no-first-run", "--no-default-browser-check", f"--user-data-dir={profile}",
                 "--window-size=1280,1000", "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
                 "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=127.0.0.1"):
        opts.add_argument(flag)
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    drv.set_page_load_timeout(TIMEOUT)
    drv.set_script_timeout(TIMEOUT)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _wait(driver, script: str, what: str, timeout: float = TIMEOUT):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.25)
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}")


def test_jupyterlab_runs_a_student_notebook_and_shows_the_check_feedback(lab, driver):
    driver.get(f"{lab.base}/lab/tree/{EXERCISE}.ipynb?token={lab.token}&reset")
    _wait(driver, "const a = window.jupyterapp; return a && a.shell && a.shell.currentWidget && "
                  "a.shell.currentWidget.sessionContext && a.shell.currentWidget.sessionContext.session && "
                  "a.shell.currentWidget.sessionContext.session.kernel && "
                  "a.shell.currentWidget.sessionContext.session.kernel.status === 'idle'",
          "the notebook to open with an idle kernel")
    kernel = driver.execute_script("return window.jupyterapp.shell.currentWidget.sessionContext.session.kernel.name")
    assert kernel == "python3"
    # The chapter link as JupyterLab renders it (a server-absolute link it leaves alone).
    hrefs = _wait(driver, "const h = [...document.querySelectorAll('.jp-RenderedMarkdown a')].map(a => a.href)"
                          f".filter(h => h.includes('/{BOOK_ROUTE}/')); return h.length ? h : null",
                  "the rendered chapter link")
    # Saved as JupyterLab saves it once the kernel has filled in its metadata: the same bytes.
    path = REPO / "exercises" / f"{EXERCISE}.ipynb"
    before, t0 = path.read_bytes(), path.stat().st_mtime_ns
    driver.execute_script("window.jupyterapp.commands.execute('docmanager:save')")
    deadline = time.monotonic() + TIMEOUT
    while path.stat().st_mtime_ns == t0 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert path.stat().st_mtime_ns != t0, "JupyterLab did not save the notebook"
    assert path.read_bytes() == before, "opening and saving a notebook changed it"
    specs = lab.json("/api/kernelspecs")
    argv0 = specs["kernelspecs"]["python3"]["spec"]["argv"][0]
    assert Path(argv0).resolve() == (REPO / ".venv" / "bin" / "python").resolve(), f"the course's kernel, not {argv0}"
    driver.execute_script("window.jupyterapp.commands.execute('notebook:run-all-cells')")
    n_code = driver.execute_script("return document.querySelectorAll('.jp-Notebook .jp-CodeCell').length")
    assert n_code > 5
    # Every code cell has run (its prompt holds a number, none is queued) ...
    _wait(driver, "const p = [...document.querySelectorAll('.jp-Notebook .jp-CodeCell .jp-InputPrompt')]"
                  ".map(e => e.textContent.trim()); return p.length > 0 && p.every(t => /^\\[\\d+\\]:$/.test(t))",
          "every cell to run")
    # textContent, not innerText: JupyterLab skips rendering cells outside the viewport.
    text = driver.execute_script("return [...document.querySelectorAll('.jp-OutputArea-output')]"
                                 ".map(e => e.textContent).join('\\n')")
    # ... no cell stopped the run with a traceback, and every check() printed its feedback.
    assert "Traceback" not in text
    for gf in C.exercise(EXERCISE).functions:
        n = len(re.findall(rf"(?<!\w){gf.name}: 0/", text))  # not empirical_feature_expectations for feature_...
        assert n == 1, f"check({gf.name})'s feedback is on the page {n} times (once, not printed and displayed)"
    assert "not implemented yet (it raises NotImplementedError)" in text
    assert "⚠ not implemented yet" in text
    for href in hrefs:  # clicked, it opens in a new tab of the same browser (same login)
        assert href.startswith(f"{lab.base}/{BOOK_ROUTE}/"), href
        driver.get(href)
        _wait(driver, "return document.readyState === 'complete' && document.querySelector('main h1') "
                      "&& document.querySelector('main h1').textContent.trim()", f"the chapter page {href}")
    print(f"make lab: JupyterLab answered after {lab.started_in:.1f} s")


def test_check_reports_once_in_a_kernel():
    """In IPython, ``check(f)`` as a cell's last line prints its report and shows nothing more
    (before: the returned report was displayed again as Out[n]); a quiet report shows once."""
    import nbclient
    import nbformat

    cells = ["from irl_lab.grading import check\n"
             "def policy_value(*args, **kwargs):\n    raise NotImplementedError",
             "check(policy_value)",
             "r = check(policy_value, quiet=True)\nr",
             "r"]
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells])
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_")}
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT, kernel_name="python3", resources={"metadata": {"path": str(REPO)}})
    old = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)  # the kernel inherits this process's environment: no sandbox flag
    try:
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(old)

    def shown(cell) -> str:
        parts = []
        for o in cell.outputs:
            assert o.output_type == "stream", f"{cell.source!r}: a {o.output_type} output (Out[n]) besides the print"
            parts.append(o.text)
        return "".join(parts)

    for cell in nb.cells[1:3]:
        assert shown(cell).count("policy_value: 0/") == 1, shown(cell)
        assert "not implemented yet" in shown(cell)
    assert shown(nb.cells[3]) == "", "a report is shown once"


def test_make_lab_and_install_py_start_the_course_server_the_same_way():
    from irl_lab.grading.bundle import INSTALL_PY
    from irl_lab.grading.lab import SERVER_ARGS

    makefile = (REPO / "Makefile").read_text()
    recipe = makefile[makefile.index("\nlab:"):makefile.index("# ----", makefile.index("\nlab:"))]
    for arg in SERVER_ARGS + ("--IrlLab.book_dir=",):
        assert arg in recipe, f"make lab lacks {arg}"
        assert arg.split("=", 1)[0] in INSTALL_PY and arg in INSTALL_PY.replace('f"', '"'), f"install.py lacks {arg}"
    assert "--allow-root" in recipe and "--allow-root" in INSTALL_PY


def test_the_pre_save_hook_touches_only_the_kernel_metadata_of_course_notebooks():
    from irl_lab.grading.assign import KERNELSPEC, LANGUAGE_INFO
    from irl_lab.grading.lab import clean_notebook_metadata

    li = {"name": "python", "version": "3.11.7", "mimetype": "text/x-python"}
    other = {"type": "notebook", "content": {"metadata": {"language_info": dict(li)}, "cells": []}}
    clean_notebook_metadata(model=other, path="mine.ipynb", contents_manager=None)
    assert other["content"]["metadata"]["language_info"] == li, "not a course notebook: left alone"
    course = {"type": "notebook", "content": {"cells": [{"source": "x = 1"}], "metadata": {
        "irl_lab": {"exercise": "02_policy_value"}, "language_info": dict(li),
        "kernelspec": {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}}}}
    clean_notebook_metadata(model=course, path="02_policy_value.ipynb", contents_manager=None)
    meta = course["content"]["metadata"]
    assert meta["language_info"] == LANGUAGE_INFO and meta["kernelspec"] == KERNELSPEC
    assert course["content"]["cells"] == [{"source": "x = 1"}] and meta["irl_lab"] == {"exercise": "02_policy_value"}
    text = {"type": "file", "content": "hello"}
    clean_notebook_metadata(model=text, path="a.txt", contents_manager=None)
    assert text == {"type": "file", "content": "hello"}
