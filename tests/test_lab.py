"""A student's first minutes, in a real browser: ``make lab`` starts JupyterLab on exercises/,
Chromium opens a student notebook, runs every cell, and the page shows each check()'s feedback.

JupyterLab runs headless on 127.0.0.1 with a random token, its own config, runtime and user
settings (autosave off, so exercises/ is never written); Chromium is confined to loopback as
in tests/book/test_browser.py.
"""
from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from irl_lab.grading import checks as C

REPO = Path(__file__).resolve().parents[1]
CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
REQUIRED = os.environ.get("IRL_LAB_BOOK_REQUIRED") == "1"  # set by `make test`
EXERCISE = "02_policy_value"
TIMEOUT = 90


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """``make lab`` itself, on exercises/, with a token, autosave off and private settings."""
    if shutil.which("make") is None or not (REPO / ".venv" / "bin" / "jupyter").exists():
        pytest.fail("`make lab` needs GNU make and the venv's JupyterLab (pinned in environment.txt): run `make venv`")
    work = tmp_path_factory.mktemp("lab")
    settings = work / "settings" / "@jupyterlab" / "docmanager-extension"
    settings.mkdir(parents=True)
    (settings / "plugin.jupyterlab-settings").write_text('{"autosave": false}')  # exercises/ stays untouched
    before = (REPO / "exercises" / f"{EXERCISE}.ipynb").read_bytes()
    checkpoints = REPO / "exercises" / ".ipynb_checkpoints"
    had_checkpoints = checkpoints.exists()
    port, token = _free_port(), secrets.token_hex(16)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("IRL_LAB_", "JUPYTER", "MAKE"))}
    env.update(JUPYTER_CONFIG_DIR=str(work / "config"), JUPYTER_RUNTIME_DIR=str(work / "runtime"), MPLBACKEND="Agg")
    args = (f"--no-browser --port-retries=0 --IdentityProvider.token={token} --LabApp.expose_app_in_browser=True "
            f"--LabApp.news_url= --LabApp.user_settings_dir={work / 'settings'} "
            f"--LabApp.workspaces_dir={work / 'workspaces'}")
    t0 = time.monotonic()
    proc = subprocess.Popen(["make", "--no-print-directory", "lab", f"LAB_PORT={port}", f"LAB_ARGS={args}"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        while True:
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2).read()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() - t0 > TIMEOUT:
                    out = proc.stdout.read().decode(errors="replace") if proc.poll() is not None else ""
                    pytest.fail(f"make lab: no JupyterLab within {TIMEOUT} s: {out[-2000:]}")
                time.sleep(0.2)
        yield {"base": base, "token": token, "started_in": time.monotonic() - t0}
    finally:
        os.killpg(proc.pid, signal.SIGTERM)  # make and the server it started, nothing else
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if not had_checkpoints:  # JupyterLab makes one when it opens a notebook
            shutil.rmtree(checkpoints, ignore_errors=True)
        after = (REPO / "exercises" / f"{EXERCISE}.ipynb").read_bytes()
        if after != before:
            (REPO / "exercises" / f"{EXERCISE}.ipynb").write_bytes(before)
            pytest.fail("JupyterLab wrote to exercises/ (autosave should be off in the test)")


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
    driver.get(f"{lab['base']}/lab/tree/{EXERCISE}.ipynb?token={lab['token']}&reset")
    _wait(driver, "const a = window.jupyterapp; return a && a.shell && a.shell.currentWidget && "
                  "a.shell.currentWidget.sessionContext && a.shell.currentWidget.sessionContext.session && "
                  "a.shell.currentWidget.sessionContext.session.kernel && "
                  "a.shell.currentWidget.sessionContext.session.kernel.status === 'idle'",
          "the notebook to open with an idle kernel")
    kernel = driver.execute_script("return window.jupyterapp.shell.currentWidget.sessionContext.session.kernel.name")
    assert kernel == "python3"
    import json

    specs = json.loads(urllib.request.urlopen(f"{lab['base']}/api/kernelspecs?token={lab['token']}").read())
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
        assert f"{gf.name}: 0/" in text, f"no check() feedback for {gf.name} on the page"
    assert "not implemented yet (it raises NotImplementedError)" in text
    assert "⚠ not implemented yet" in text
    print(f"make lab: JupyterLab answered after {lab['started_in']:.1f} s")
