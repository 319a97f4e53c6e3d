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

Before printing, the page is made into a book (``PREPARE_JS``): a title page;
a table of contents; every chapter on a new page; the solutions of each
chapter's check-your-understanding exercises collected at its end (each
exercise says on which page its solution is); the index of the HTML build
(``genindex.html``), with page numbers; code in a size that fits the page.
Links become links inside the PDF: the single page repeats ids (``id2``,
``index-0``) from chapter to chapter, so each link is resolved to its element
(the one in the link's own chapter first, then a bibliography entry) and the
repeated ids are renamed; links to files of the build that the PDF does not
hold (downloads, search) lose their target instead of pointing at the
temporary server. Chromium writes the outline (bookmarks) from the headings
(``generateDocumentOutline``, which needs ``generateTaggedPDF``).

Page numbers take two prints: the first with placeholders of the same width,
after which the page of every target is read from the PDF's named
destinations (pypdf); the numbers are filled in and the book printed again,
until the printed numbers and the destinations agree (at most ``MAX_PASSES``).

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
#: Prints until the page numbers agree with where their targets landed.
MAX_PASSES = 4
HTML_BUILD = BOOK / "_build" / "html"
#: The page-number placeholder of the first print: as wide as any real number.
PLACEHOLDER = "000"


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


def _book_meta() -> dict:
    """Title, author and year of the book, from book/_config.yml."""
    config = (BOOK / "_config.yml").read_text(encoding="utf-8")
    meta = {}
    for key in ("title", "author", "copyright"):
        m = re.search(rf'(?m)^{key}:\s*"?([^"\n]*)"?\s*$', config)
        meta[key] = m.group(1).strip() if m else ""
    return meta


def index_entries(genindex: Path = HTML_BUILD / "genindex.html") -> list[dict]:
    """The entries of the HTML build's index page.

    Returns
    -------
    list of dict
        ``{"term": str, "refs": [[doc, id], ...]}`` in the index's order; ``doc``
        is the page without ``.html`` (``"01_imitation_learning"``).
    """
    import html

    if not genindex.exists():
        raise SystemExit(f"{genindex} is missing: run `make book` first")
    text = genindex.read_text(encoding="utf-8")
    entries = []
    for li in re.findall(r"<li>(.*?)</li>", text, re.S):
        links = re.findall(r'<a href="([^"#]+)\.html#([^"]+)">(.*?)</a>', li, re.S)
        if not links:
            continue
        term = html.unescape(re.sub(r"<[^>]+>", "", links[0][2])).strip()
        entries.append({"term": term, "refs": [[doc, frag] for doc, frag, _ in links]})
    if not entries:
        raise SystemExit(f"no index entries found in {genindex}")
    return entries


#: Turns the single page into a book; returns what it could not resolve.
PREPARE_JS = r"""
const [meta, index, placeholder] = arguments;
const report = {unresolved: [], ambiguous: [], dropped: [], chapters: []};
const article = document.querySelector('article.bd-article');
const root = article.querySelector(':scope > section');
// The theme's print header repeats the page title above the book; the title page replaces it.
document.querySelectorAll('a.headerlink, #jb-print-docs-body').forEach(a => a.remove());

// The documents: the root page (intro) and one section per toctree entry.
const docs = new Map([['intro', root]]);
document.querySelectorAll('span[id^="document-"]').forEach(span => {
  const sec = span.nextElementSibling;
  if (sec && sec.tagName === 'SECTION') {
    docs.set(span.id.slice('document-'.length), sec);
    // Left between two sections, the empty marker (a link target) makes a line of its
    // own before the chapter's page break, and a blank page when it falls on a new page.
    sec.prepend(span);
  }
});
const docOf = el => {
  for (const [name, sec] of docs) if (name !== 'intro' && sec.contains(el)) return name;
  return 'intro';
};

// The root page's headings go one level down, so that every document's title
// is an h2 and the outline lists them side by side.
function retag(el, tag) {
  const n = document.createElement(tag);
  for (const a of el.attributes) n.setAttribute(a.name, a.value);
  while (el.firstChild) n.appendChild(el.firstChild);
  el.replaceWith(n);
  return n;
}
Array.from(root.querySelectorAll('h1, h2, h3, h4, h5')).filter(h => !h.closest('.toctree-wrapper'))
  .forEach(h => retag(h, 'h' + (Number(h.tagName[1]) + 1)));

// Every element of each id, to resolve links before the repeated ids are renamed.
const byId = new Map();
document.querySelectorAll('[id]').forEach(el => {
  if (!byId.has(el.id)) byId.set(el.id, []);
  byId.get(el.id).push(el);
});
function resolve(frag, fromDoc) {
  const all = byId.get(frag) || [];
  if (all.length <= 1) return all[0] || null;
  const same = all.filter(el => docOf(el) === fromDoc);
  if (same.length === 1) return same[0];
  const bib = all.filter(el => el.matches('[role="doc-biblioentry"], .citation'));
  if (bib.length === 1) return bib[0];
  report.ambiguous.push(frag + ' from ' + fromDoc);
  return (same[0] || all[0]);
}

// Internal links point at elements; links to other files of the build are dropped.
const here = location.pathname;
const linkTargets = [];
document.querySelectorAll('a[href]').forEach(a => {
  const url = new URL(a.getAttribute('href'), location.href);
  if (url.origin !== location.origin) return;          // an external link: keep it
  if (/genindex\.html$/.test(url.pathname)) { linkTargets.push([a, 'pdf-index']); return; }
  if ((url.pathname === here || /\/(index|intro)\.html$/.test(url.pathname)) && !url.hash) {
    linkTargets.push([a, root]); return;                // the book's first page
  }
  if ((url.pathname === here || /\/(index|intro)\.html$/.test(url.pathname)) && url.hash) {
    const frag = decodeURIComponent(url.hash.slice(1));
    const el = resolve(frag, docOf(a));
    if (el) { linkTargets.push([a, el]); return; }
    report.unresolved.push(frag);
  } else {
    report.dropped.push(url.pathname.split('/').pop() + url.hash);
  }
  a.removeAttribute('href');
  a.classList.add('pdf-no-target');
});

// Index entries, resolved in their own document.
const indexRefs = index.map(e => ({term: e.term, els: e.refs.map(([doc, frag]) => {
  const all = (byId.get(frag) || []).filter(el => docOf(el) === doc);
  if (!all.length) report.unresolved.push(doc + '#' + frag + ' (index: ' + e.term + ')');
  return all[0];
}).filter(Boolean)}));

// Repeated ids get a suffix (the first keeps its id), so each names one element.
for (const [id, els] of byId) els.slice(1).forEach((el, k) => { el.id = id + '--' + (k + 2); });
let fresh = 0;
const idOf = el => el.id || (el.id = 'pdf-target-' + (++fresh));
linkTargets.forEach(([a, el]) => { a.setAttribute('href', '#' + (el === 'pdf-index' ? 'pdf-index' : idOf(el))); });

const pageRef = id => `<span class="pdf-page" data-target="${id}">${placeholder}</span>`;
const text = el => el.textContent.replace(/\s+/g, ' ').trim();

// Solutions to the end of their chapter; each exercise says where its solution is.
for (const [name, sec] of docs) {
  const sols = Array.from(sec.querySelectorAll('div.solution')).filter(sol => docOf(sol) === name);
  if (!sols.length) continue;
  const box = document.createElement('section');
  box.className = 'pdf-solutions';
  box.id = 'pdf-solutions-' + name.replace(/\W/g, '-');
  box.innerHTML = '<h3>Solutions</h3>';
  sols.forEach(sol => {
    const ex = sol.querySelector('.admonition-title a[href^="#"]');
    const exercise = ex && document.getElementById(ex.getAttribute('href').slice(1));
    if (exercise) {
      const note = document.createElement('p');
      note.className = 'pdf-see-solution';
      note.innerHTML = `Solution: <a href="#${idOf(sol)}">page ${pageRef(idOf(sol))}</a>`;
      exercise.after(note);
    }
    box.appendChild(sol);
  });
  sec.appendChild(box);
}

// The index, after the last document.
const idx = document.createElement('section');
idx.id = 'pdf-index';
idx.innerHTML = '<h2>Index</h2><div class="pdf-index-cols">' + indexRefs.map(e =>
  `<p class="pdf-index-entry">${e.term.replace(/&/g, '&amp;').replace(/</g, '&lt;')}, ` +
  e.els.map(el => `<a href="#${idOf(el)}">${pageRef(idOf(el))}</a>`).join(', ') + '</p>').join('') + '</div>';
root.appendChild(idx);

// The contents: every document, and the sections of the numbered chapters.
const rows = [];
for (const [name, sec] of docs) {
  const h = sec.querySelector(':scope > h2');
  if (!h) continue;
  rows.push(['l1', idOf(sec), text(h)]);
  report.chapters.push(text(h));
  if (/^\d/.test(text(h)))
    sec.querySelectorAll(':scope > section > h3').forEach(h3 => rows.push(['l2', idOf(h3.parentElement), text(h3)]));
}
rows.push(['l1', 'pdf-index', 'Index']);
report.chapters.push('Index');
const toc = document.createElement('nav');
toc.id = 'pdf-contents';
toc.setAttribute('aria-label', 'Contents');
toc.innerHTML = '<h2 id="pdf-contents-heading">Contents</h2><ol>' + rows.map(([lvl, id, t]) =>
  `<li class="${lvl}"><a href="#${id}"><span class="pdf-toc-title">${t.replace(/&/g, '&amp;').replace(/</g, '&lt;')}</span>` +
  `<span class="pdf-toc-dots"></span>${pageRef(id)}</a></li>`).join('') + '</ol>';

const title = document.createElement('div');
title.id = 'pdf-title-page';
const sub = text(root.querySelector('h2')).replace(meta.title, '').replace(/^[,:\s]+/, '');
title.innerHTML = `<p class="pdf-title">${meta.title}</p>` + (sub ? `<p class="pdf-subtitle">${sub}</p>` : '') +
  `<p class="pdf-author">${meta.author}</p><p class="pdf-year">${meta.copyright}</p>`;
article.prepend(title, toc);

const style = document.createElement('style');
style.textContent = `
  #pdf-title-page { break-after: page; height: 9.6in; display: flex; flex-direction: column;
                    justify-content: center; text-align: center; }
  #pdf-title-page .pdf-title { font-size: 30pt; font-weight: 700; margin: 0 0 .3em; }
  #pdf-title-page .pdf-subtitle { font-size: 16pt; margin: 0 0 2.5em; }
  #pdf-title-page .pdf-author, #pdf-title-page .pdf-year { font-size: 13pt; margin: .2em; }
  #pdf-contents { break-after: page; }
  #pdf-contents ol { list-style: none; padding: 0; margin: 0; }
  #pdf-contents li { margin: 0; }
  #pdf-contents li.l1 { font-weight: 600; margin-top: .45em; }
  #pdf-contents li.l2 { padding-left: 1.6em; font-size: .9em; }
  #pdf-contents a { display: flex; align-items: baseline; color: inherit; text-decoration: none; }
  #pdf-contents .pdf-toc-dots { flex: 1 1 auto; border-bottom: 1px dotted #777; margin: 0 .35em; min-width: 1em; }
  .pdf-page { font-variant-numeric: tabular-nums; }
  #pdf-contents .pdf-toc-title { flex: 0 1 auto; }
  #pdf-contents .pdf-page { flex: none; min-width: 2em; text-align: right; white-space: nowrap; }
  .toctree-wrapper > section, #pdf-index { break-before: page; }
  .pdf-solutions > h3 { margin-top: 1.5em; }
  p.pdf-see-solution { font-size: .9em; font-style: italic; margin-top: -.4em; }
  .pdf-index-cols { column-count: 2; column-gap: 2em; font-size: .9em; }
  .pdf-index-entry { margin: 0 0 .2em; padding-left: 1em; text-indent: -1em; break-inside: avoid; }
  a.pdf-no-target { color: inherit; text-decoration: none; }
  /* Code in a size at which the longest line of the book's code (under 90
     characters) fits the printed column; printed output wraps. */
  .bd-article div.highlight pre { font-size: 7.6pt !important; line-height: 1.35; white-space: pre;
                                  overflow: visible !important; }
  .bd-article .cell_output pre { font-size: 7.6pt !important; white-space: pre-wrap; overflow-wrap: anywhere; }
`;
document.head.appendChild(style);
return report;
"""

#: Writes the pages of the targets into the placeholders; returns the ids it had no page for.
FILL_JS = r"""
const pages = arguments[0];
const missing = [];
document.querySelectorAll('.pdf-page[data-target]').forEach(s => {
  const p = pages[s.dataset.target];
  if (p === undefined) missing.push(s.dataset.target); else s.textContent = String(p);
});
return Array.from(new Set(missing));
"""


def destination_pages(pdf: bytes) -> dict[str, int]:
    """The 1-based page of every named destination of a PDF."""
    import io

    from pypdf import PdfReader

    reader = PdfReader(io.BytesIO(pdf))
    return {name.lstrip("/"): reader.get_destination_page_number(dest) + 1
            for name, dest in reader.named_destinations.items()}


def fix_outline_titles(pdf: bytes, headings: list[str]) -> bytes:
    """The PDF with each bookmark titled by its heading's text.

    Chromium builds the outline from the laid-out headings and drops the space
    at each line break of a heading that wraps ("the policyvalue"). Each title
    is matched to the heading whose text is the same up to whitespace.
    """
    import io

    from pypdf import PdfWriter
    from pypdf.generic import NameObject, TextStringObject

    proper = {re.sub(r"\s+", "", h): " ".join(h.split()) for h in headings}
    # An incremental update: the printed objects stay as Chromium wrote them.
    writer = PdfWriter(io.BytesIO(pdf), incremental=True)
    root = writer._root_object
    if "/Outlines" not in root:
        raise SystemExit("Chromium wrote no outline (bookmarks)")
    stack = [root["/Outlines"].get_object().get("/First")]
    while stack:
        node = stack.pop()
        while node is not None:
            item = node.get_object()
            title = str(item.get("/Title", ""))
            fixed = proper.get(re.sub(r"\s+", "", title))
            if fixed and fixed != title:
                item[NameObject("/Title")] = TextStringObject(fixed)
            if "/First" in item:
                stack.append(item["/First"])
            node = item.get("/Next")
    buf = io.BytesIO()
    writer.write(buf)
    return buf.getvalue()


def _print_once(drv) -> bytes:
    pdf = drv.execute_cdp_cmd(
        "Page.printToPDF",
        {"printBackground": True, "paperWidth": 8.27, "paperHeight": 11.69,  # A4, inches
         "marginTop": 0.6, "marginBottom": 0.6, "marginLeft": 0.6, "marginRight": 0.6,
         "displayHeaderFooter": True, "headerTemplate": "<span></span>",
         "footerTemplate": '<div style="font-size:8px;width:100%;text-align:center">'
                           '<span class="pageNumber"></span></div>',
         # Bookmarks from the headings; Chromium builds them from the tagged structure.
         "generateDocumentOutline": True, "generateTaggedPDF": True},
    )
    return base64.b64decode(pdf["data"])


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
    # Printing ~200 pages can take minutes on a loaded machine; the WebDriver
    # client's own read timeout (120 s by default) must not cut it short.
    drv.command_executor._client_config.timeout = PRINT_TIMEOUT
    entries = index_entries()
    try:
        drv.set_page_load_timeout(TIMEOUT)
        drv.set_script_timeout(TIMEOUT)
        start = "intro.html" if (root / "intro.html").exists() else "index.html"
        drv.get(f"http://127.0.0.1:{httpd.server_address[1]}/{start}")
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
        meta = _book_meta()
        report = drv.execute_script(PREPARE_JS, meta, entries, PLACEHOLDER)
        if report["unresolved"] or report["ambiguous"]:
            raise SystemExit(f"internal links without a single target: unresolved {report['unresolved'][:10]}, "
                             f"ambiguous {report['ambiguous'][:10]}")
        if report["dropped"]:
            print(f">> {len(report['dropped'])} links to files outside the PDF lose their target, e.g. "
                  f"{sorted(set(report['dropped']))[:5]}")
        wanted = set(drv.execute_script(
            "return Array.from(document.querySelectorAll('.pdf-page[data-target]')).map(s => s.dataset.target)"))
        pdf = _print_once(drv)
        for n_pass in range(1, MAX_PASSES + 1):
            pages = destination_pages(pdf)
            missing = drv.execute_script(FILL_JS, pages)
            if missing:
                raise SystemExit(f"no PDF destination for {len(missing)} targets, e.g. {missing[:5]}")
            pdf = _print_once(drv)
            again = destination_pages(pdf)
            moved = sorted(t for t in wanted if again.get(t) != pages.get(t))
            if not moved:
                print(f">> page numbers settled after {n_pass + 1} prints")
                break
            print(f">> {len(moved)} targets moved in print {n_pass + 1}, e.g. {moved[:3]}; printing again")
        else:
            raise SystemExit(f"page numbers did not settle in {MAX_PASSES + 1} prints")
        headings = drv.execute_script(
            "return Array.from(document.querySelectorAll('article h1, article h2, article h3, article h4, "
            "article h5, article h6')).map(h => h.textContent)")
    finally:
        drv.quit()
        httpd.shutdown()
        shutil.rmtree(profile, ignore_errors=True)
    pdf = fix_outline_titles(pdf, headings)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".pdf.part")
    tmp.write_bytes(pdf)
    os.replace(tmp, out)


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
