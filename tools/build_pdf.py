"""Render the book as one PDF, offline, with this machine's Chromium.

``make pdf`` runs this after ``make book``. It does not execute the chapters a
second time: the HTML build leaves every executed notebook, outputs and figures
included, in ``book/_build/jupyter_execute``. Those notebooks replace the MyST
sources in a scratch copy of the book, which Jupyter Book then builds with
execution off and the ``singlehtml`` builder (one page holding every chapter).
The page is served on 127.0.0.1, opened in headless Chromium through
chromedriver, and printed with the DevTools command ``Page.printToPDF`` once
MathJax (served from the build, see ``sphinx-mathjax-offline``) has typeset
every equation and every image has loaded.

    python -m tools.build_pdf [--out book/_build/pdf/irl-lab.pdf]
"""
from __future__ import annotations

import argparse
import base64
import functools
import http.server
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BOOK = REPO / "book"
EXECUTED = BOOK / "_build" / "jupyter_execute"
SCRATCH = BOOK / "_build" / "pdf_src"
SINGLE = SCRATCH / "_build" / "singlehtml"
DEFAULT_OUT = BOOK / "_build" / "pdf" / "irl-lab.pdf"
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
#: Seconds to wait for MathJax and the images of the single page.
TIMEOUT = 120
#: Seconds the print command may take.
PRINT_TIMEOUT = 900


def _for_print(notebook: str) -> str:
    """On paper a folded cell cannot be unfolded: drop the code of the cells the
    HTML book folds away (``hide-input`` becomes ``remove-input``), keep their
    figures, and print folded outputs and solutions' cells as they are."""
    nb = json.loads(notebook)
    for cell in nb["cells"]:
        tags = cell.get("metadata", {}).get("tags", [])
        if "hide-input" in tags:
            cell["metadata"]["tags"] = ["remove-input" if t == "hide-input" else t for t in tags]
    return json.dumps(nb)


def _scratch_book() -> Path:
    """A copy of book/ in which each chapter is its executed notebook, execution off."""
    if not EXECUTED.is_dir():
        raise SystemExit(f"{EXECUTED} is missing: run `make book` first")
    if SCRATCH.exists():
        shutil.rmtree(SCRATCH)
    shutil.copytree(BOOK, SCRATCH, ignore=shutil.ignore_patterns("_build", ".ipynb_checkpoints"))
    for nb in EXECUTED.glob("*.ipynb"):
        src = SCRATCH / f"{nb.stem}.md"
        if src.exists():
            src.unlink()
            (SCRATCH / nb.name).write_text(_for_print(nb.read_text(encoding="utf-8")), encoding="utf-8")
    # Links written to a chapter's source ("../01_imitation_learning.md", from
    # the exercise pages) must now name its notebook.
    replaced = [nb.stem for nb in EXECUTED.glob("*.ipynb") if (SCRATCH / nb.name).exists()]
    for page in list(SCRATCH.rglob("*.md")) + list(SCRATCH.rglob("*.ipynb")):
        text = page.read_text(encoding="utf-8")
        new = text
        for stem in replaced:
            new = new.replace(f"{stem}.md", f"{stem}.ipynb")
        if new != text:
            page.write_text(new, encoding="utf-8")
    for png in EXECUTED.glob("*.png"):  # figures the notebooks refer to by file
        shutil.copy2(png, SCRATCH / png.name)
    config = (SCRATCH / "_config.yml").read_text(encoding="utf-8")
    config, n = re.subn(r"(?m)^(\s*execute_notebooks:).*$", r"\1 'off'", config)
    if n != 1:
        raise SystemExit("could not switch execution off in the scratch _config.yml")
    config, n = re.subn(r"(?m)^(\s*)- sphinx_proof$", r"\g<0>\n\1- _pdf_handlers", config)
    if n != 1:
        raise SystemExit("could not add _pdf_handlers to the scratch _config.yml")
    (SCRATCH / "_config.yml").write_text(config, encoding="utf-8")
    (SCRATCH / "_pdf_handlers.py").write_text(_HANDLERS, encoding="utf-8")
    return SCRATCH


#: A Sphinx extension for the scratch build. Some extensions (sphinx-proof,
#: MyST-NB's folded cells) register their HTML visitors for the "html" builder
#: only; Sphinx then finds none for "singlehtml", whose own handler table
#: exists. This lends the "html" visitors to "singlehtml" where it has none.
_HANDLERS = """
def _lend(app):
    table = app.registry.translation_handlers
    single = table.setdefault("singlehtml", {})
    for node, handlers in table.get("html", {}).items():
        single.setdefault(node, handlers)


def setup(app):
    app.connect("builder-inited", _lend)
    return {"parallel_read_safe": True}
"""


def _build_single_page(src: Path) -> Path:
    cmd = [str(Path(sys.executable).with_name("jupyter-book")), "build", str(src),
           "--builder", "singlehtml", "-W", "-n", "--keep-going", "-q"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(src), os.environ.get("PYTHONPATH")])))
    subprocess.run(cmd, check=True, env=env)
    page = SINGLE / "index.html"
    if not page.exists():
        raise SystemExit(f"the single-page build did not write {page}")
    return page


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - signature of the base class
        pass


class _Server(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address):
        pass  # the browser drops connections it no longer needs


def _print(root: Path, out: Path) -> None:
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    httpd = _Server(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(root)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    profile = tempfile.mkdtemp(prefix="irl-lab-pdf-")
    opts = Options()
    opts.binary_location = str(CHROMIUM)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-background-networking", "--disable-component-update", "--no-first-run",
                 "--disable-extensions", "--disable-sync", f"--user-data-dir={profile}",
                 "--window-size=1100,1400",
                 # Nothing beyond loopback, as in the browser check of the HTML book.
                 "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
                 "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=127.0.0.1"):
        opts.add_argument(flag)
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    # Printing ~180 pages can take minutes on a loaded machine; the WebDriver
    # client's own read timeout (120 s by default) must not cut it short.
    drv.command_executor._client_config.timeout = PRINT_TIMEOUT
    try:
        drv.set_page_load_timeout(TIMEOUT)
        drv.set_script_timeout(TIMEOUT)
        drv.get(f"http://127.0.0.1:{httpd.server_address[1]}/index.html")
        status = drv.execute_async_script(
            """
            const done = arguments[arguments.length - 1];
            const t0 = Date.now();
            (function poll() {
              const mj = window.MathJax;
              if (mj && mj.startup && mj.startup.promise) {
                mj.startup.promise.then(() => done('ok')).catch(e => done('MathJax failed: ' + e));
                return;
              }
              if (Date.now() - t0 > 60000) { done('MathJax never started'); return; }
              setTimeout(poll, 100);
            })();
            """
        )
        if status != "ok":
            raise SystemExit(f"math not typeset: {status}")
        # Lazy images load only near the viewport: make every image eager, then wait.
        drv.execute_async_script(
            """
            const done = arguments[arguments.length - 1];
            const imgs = Array.from(document.images);
            imgs.forEach(i => { i.loading = 'eager'; });
            Promise.all(imgs.filter(i => !i.complete).map(i => new Promise(r => {
              i.addEventListener('load', r, {once: true}); i.addEventListener('error', r, {once: true});
            }))).then(() => done(true));
            """
        )
        broken = drv.execute_script("return Array.from(document.images).filter(i => !i.naturalWidth).map(i => i.src)")
        if broken:
            raise SystemExit(f"images that did not load: {broken[:5]}")
        pdf = drv.execute_cdp_cmd(
            "Page.printToPDF",
            {"printBackground": True, "paperWidth": 8.27, "paperHeight": 11.69,  # A4, inches
             "marginTop": 0.6, "marginBottom": 0.6, "marginLeft": 0.6, "marginRight": 0.6,
             "displayHeaderFooter": True, "headerTemplate": "<span></span>",
             "footerTemplate": '<div style="font-size:8px;width:100%;text-align:center">'
                               '<span class="pageNumber"></span></div>'},
        )
    finally:
        drv.quit()
        httpd.shutdown()
        shutil.rmtree(profile, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(base64.b64decode(pdf["data"]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    t0 = time.monotonic()
    page = _build_single_page(_scratch_book())
    _print(page.parent, args.out)
    print(f">> PDF written in {time.monotonic() - t0:.0f} s: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
