"""Open every page of the built book in headless Chromium and check what a reader sees.

One test per page of ``book/_build/html``. The pages are served on 127.0.0.1 and
the browser can reach nothing else: a proxy that goes nowhere and a host resolver
that maps every name to NOTFOUND except loopback. On each page we assert that

* the math is typeset: every ``.math`` element holds MathJax output
  (``mjx-container``), MathJax reports no TeX error, and no raw ``$$``,
  ``\\begin`` or other TeX command shows in the visible prose;
* every ``<img>`` has loaded (``naturalWidth > 0``) and has an alt text that
  says what it shows (see ``alt_text_problem``: not missing, not a file name,
  not a placeholder, at least a short sentence);
* the browser console has no errors (SEVERE entries), which also catches any
  blocked attempt to reach the network;
* every resource the page loaded came from loopback;
* every internal link resolves: the target file answers HTTP 200 and its
  ``#fragment`` is an id of the target page;
* nothing is cut off at a 1280 px wide window: the page does not scroll
  sideways, and no display equation, table or line of code is wider than the
  text column (cell output wraps, see book/_static/irl-lab.css).
* axe-core (pinned in tests/book/axe/package-lock.json, installed by
  ``make axe``) finds no serious or critical accessibility violation.

A full-page screenshot of each page is saved in ``book/_build/screenshots/``.

Run through ``make test``, which builds the book if it is missing or stale and
installs Debian's chromium and chromium-driver if they are missing.
"""
from __future__ import annotations

import re
import shutil
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from tests.book._support import (
    BUILD,
    REQUIRED,
    SCREENSHOTS,
    BookServer,
    html_pages,
    missing_build_reason,
    page_ids,
)

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
#: axe-core, installed from tests/book/axe/package-lock.json by `make axe` (part of `make test`).
AXE_JS = Path(__file__).resolve().parent / "axe" / "node_modules" / "axe-core" / "axe.min.js"
#: The impacts that fail a page (axe's scale: minor, moderate, serious, critical).
AXE_FAILING = ("serious", "critical")
WIDTH = 1280
PAGES = html_pages()

#: How long a page may take to load, typeset its math and load its images (s).
PAGE_TIMEOUT = 30
#: The in-page waits give up (and say why) before WebDriver's script timeout.
WAIT_LIMIT = PAGE_TIMEOUT - 5


def _fail_or_skip(reason: str):
    if REQUIRED:
        pytest.fail(reason)
    pytest.skip(reason)


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def server():
    with BookServer(BUILD) as srv:
        yield srv


@pytest.fixture(scope="module")
def driver():
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        _fail_or_skip(
            f"{CHROMIUM} or {CHROMEDRIVER} is missing; `make test` installs Debian's "
            "chromium and chromium-driver with apt-get"
        )
    profile = tempfile.mkdtemp(prefix="irl-lab-chromium-")
    opts = Options()
    opts.binary_location = str(CHROMIUM)
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-default-apps",
        "--disable-extensions",
        "--disable-sync",
        "--disable-quic",
        "--no-first-run",
        "--no-default-browser-check",
        "--metrics-recording-only",
        f"--user-data-dir={profile}",
        f"--window-size={WIDTH},900",
        "--hide-scrollbars",
        "--force-device-scale-factor=1",
        # No network beyond loopback: names do not resolve, and any request that
        # still tries to leave goes to a proxy that is not there.
        "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
        "--proxy-server=http://127.0.0.1:9",
        "--proxy-bypass-list=127.0.0.1",
    ):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    drv.set_page_load_timeout(PAGE_TIMEOUT)
    drv.set_script_timeout(PAGE_TIMEOUT)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def screenshots():
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS


@pytest.fixture(scope="module")
def axe_source() -> str:
    if not AXE_JS.exists():
        _fail_or_skip(f"{AXE_JS} is missing; `make axe` (part of `make test`) installs axe-core with npm ci")
    return AXE_JS.read_text(encoding="utf-8")


#: Runs axe-core on the page; resolves to its violations, or to an error string.
RUN_AXE = """
const done = arguments[arguments.length - 1];
if (!window.axe) { done('axe-core did not load'); return; }
window.axe.run(document, {resultTypes: ['violations']})
  .then(r => done(r.violations.map(v => ({
      id: v.id, impact: v.impact, help: v.help,
      nodes: v.nodes.slice(0, 3).map(n => n.target.join(' ') + ': ' + (n.failureSummary || '').split('\\n').slice(1, 2).join(''))
  }))))
  .catch(e => done('axe-core failed: ' + e));
"""


def axe_violations(driver, source: str) -> list[dict]:
    """The serious and critical axe-core violations of the page open in ``driver``."""
    driver.execute_script(source)
    found = driver.execute_async_script(RUN_AXE)
    if isinstance(found, str):
        raise AssertionError(found)
    return [v for v in found if v["impact"] in AXE_FAILING]


# ------------------------------------------------------------ in-page JavaScript
WAIT_READY = """
const done = arguments[arguments.length - 1];
const t0 = Date.now(), limit = arguments[0] * 1000;
(function poll() {
  if (document.readyState === 'complete') { done(true); return; }
  if (Date.now() - t0 > limit) { done(false); return; }
  setTimeout(poll, 50);
})();
"""

#: Resolves when MathJax has typeset the page (or says why it could not).
WAIT_MATHJAX = """
const done = arguments[arguments.length - 1];
const t0 = Date.now(), limit = arguments[0] * 1000;
(function poll() {
  const mj = window.MathJax;
  if (mj && mj.startup && mj.startup.promise) {
    mj.startup.promise.then(() => done('ok')).catch(e => done('MathJax failed: ' + e));
    return;
  }
  if (Date.now() - t0 > limit) { done('MathJax never started'); return; }
  setTimeout(poll, 50);
})();
"""

#: Scrolls through the page (so lazy images load), then waits for every image.
WAIT_IMAGES = """
const done = arguments[arguments.length - 1];
const limit = arguments[0] * 1000;
const h = document.documentElement.scrollHeight;
for (let y = 0; y < h; y += 800) window.scrollTo(0, y);
window.scrollTo(0, 0);
const imgs = Array.from(document.images);
const pending = imgs.filter(i => !i.complete).map(i => new Promise(r => {
  i.addEventListener('load', r, {once: true});
  i.addEventListener('error', r, {once: true});
}));
const timer = new Promise(r => setTimeout(r, limit));
Promise.race([Promise.all(pending), timer]).then(() => done(true));
"""

#: Everything the page assertions need, gathered in one pass over the DOM.
INSPECT = r"""
const skip = 'pre, code, script, style, textarea, mjx-container, .highlight, .MathJax';
const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT, {
  acceptNode(node) {
    const el = node.parentElement;
    if (!el || el.closest(skip)) return NodeFilter.FILTER_REJECT;
    return NodeFilter.FILTER_ACCEPT;
  }
});
const prose = [];
for (let n = walker.nextNode(); n; n = walker.nextNode()) prose.push(n.nodeValue);

const mathEls = Array.from(document.querySelectorAll('.math'));
const untypeset = mathEls.filter(e => !e.querySelector('mjx-container'))
  .map(e => e.textContent.trim().slice(0, 80));
const texErrors = Array.from(document.querySelectorAll('mjx-merror, [data-mjx-error]'))
  .map(e => (e.getAttribute('data-mjx-error') || e.textContent).slice(0, 120));

function texOf(el) {  // the TeX source of a typeset equation, to name it in a failure
  try {
    const items = window.MathJax.startup.document.getMathItemsWithin(el);
    if (items.length) return items[0].math.trim();
  } catch (e) {}
  return el.textContent;
}
const col = document.querySelector('article.bd-article') || document.querySelector('main') || document.body;
const colWidth = col.getBoundingClientRect().width;
const wideEquations = Array.from(document.querySelectorAll('mjx-container[display="true"]'))
  .filter(e => e.getBoundingClientRect().width > colWidth + 1 || e.scrollWidth > e.clientWidth + 1
               || (e.parentElement && e.parentElement.scrollWidth > e.parentElement.clientWidth + 1))
  .map(e => {
    const m = e.closest('.math');
    const tex = texOf(e).replace(/\s+/g, ' ').slice(0, 90);
    const wide = Math.max(e.scrollWidth, m ? m.scrollWidth : 0);
    const room = Math.min(e.clientWidth, m ? m.clientWidth : e.clientWidth, colWidth);
    return (m && m.id ? m.id + ': ' : '') + tex + ` (${wide} px wide, room for ${Math.round(room)})`;
  });
const wideTables = Array.from(document.querySelectorAll('table'))
  .filter(t => t.getBoundingClientRect().width > colWidth + 1
               || (t.parentElement && t.parentElement.scrollWidth > t.parentElement.clientWidth + 1))
  .map(t => (t.id || (t.querySelector('caption') || {}).textContent || t.textContent).trim().slice(0, 60));

// Code blocks whose lines run past the column (hidden behind a scrollbar).
const wideCode = Array.from(document.querySelectorAll('.bd-article div.highlight pre'))
  .filter(p => p.scrollWidth > p.clientWidth + 1)
  .map(p => {
    const lines = p.textContent.split('\n');
    const longest = lines.reduce((a, b) => (b.length > a.length ? b : a), '');
    const probe = document.createElement('span');
    probe.textContent = 'x'.repeat(100);
    p.appendChild(probe);
    const charW = probe.getBoundingClientRect().width / 100;
    probe.remove();
    const cs = getComputedStyle(p);
    const room = p.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight);
    return `${longest.length} chars (room for ${Math.floor(room / charW)}): ${longest.trim().slice(0, 70)}`;
  });
const images = Array.from(document.images).map(i => ({
  src: i.currentSrc || i.src, complete: i.complete, naturalWidth: i.naturalWidth,
  alt: i.getAttribute('alt')
}));
const links = Array.from(document.querySelectorAll('a[href]')).map(a => a.href);
const resources = performance.getEntriesByType('resource').map(r => r.name)
  .concat(Array.from(document.querySelectorAll('script[src]')).map(s => s.src))
  .concat(Array.from(document.querySelectorAll('link[href]'))
    .filter(l => /stylesheet|icon|preload|modulepreload|prefetch|manifest/.test(l.rel))
    .map(l => l.href))
  .concat(Array.from(document.querySelectorAll('iframe[src], source[src], video[src], audio[src]')).map(e => e.src));
const ids = Array.from(document.querySelectorAll('[id]')).map(e => e.id);
return {
  prose: prose.join(' '),
  nMath: mathEls.length,
  nTypeset: document.querySelectorAll('mjx-container').length,
  hasMathJax: !!document.querySelector('script[src*="mathjax"]'),
  untypeset, texErrors, wideEquations, wideTables, wideCode, images, links, resources, ids,
  pageOverflow: document.documentElement.scrollWidth - document.documentElement.clientWidth,
  height: Math.max(document.documentElement.scrollHeight, document.body.scrollHeight),
  url: location.href,
};
"""

#: A <meta http-equiv="refresh"> redirect page.
REFRESH = re.compile(r"<meta[^>]+http-equiv=[\"']?refresh", re.I)

#: TeX that should have been typeset but shows as source in the prose.
RAW_TEX = re.compile(r"\$\$|\\begin\{|\\end\{|\\\(|\\\)|\\\[|\\\]|\\[A-Za-z]{2,}")


# ------------------------------------------------------------------- alt text
#: Alt texts that say nothing about the picture.
PLACEHOLDER_ALT = re.compile(r"^(image|img|figure|fig|plot|graph|chart|picture|png|output|untitled)\b[\s\d.:_-]*$", re.I)
#: Fewer words than this cannot say what a figure shows.
MIN_ALT_WORDS = 6


def alt_text_problem(alt: str | None) -> str | None:
    """Why an image's alt text is not meaningful, or None if it is.

    Sphinx and MyST-NB fill a missing alt with the image's URI, and a bare
    placeholder ("image", "figure 3") tells a screen-reader user nothing, so
    both count as missing. A meaningful alt text is a short description:
    at least a few words, not a file name.
    """
    text = (alt or "").strip()
    if not text:
        return "no alt text"
    if re.search(r"\.(png|jpe?g|svg|gif|webp)\b", text, re.I) or "/" in text and " " not in text:
        return f"alt text is a file name: {text[:60]!r}"
    if PLACEHOLDER_ALT.match(text):
        return f"alt text is a placeholder: {text!r}"
    if len(text.split()) < MIN_ALT_WORDS:
        return f"alt text too short to say what the image shows: {text!r}"
    return None


def test_alt_text_rule():
    """The rule itself: it must reject what MyST-NB emits without an alt option."""
    assert alt_text_problem(None) == "no alt text"
    assert alt_text_problem("  ") == "no alt text"
    assert "file name" in alt_text_problem("../_images/3a60e3be96ef2b84.png")
    assert "placeholder" in alt_text_problem("Figure 2")
    assert "too short" in alt_text_problem("a plot of results")
    assert alt_text_problem("Two grid maps: the road along the top row and the expert's arrows") is None


# ----------------------------------------------------------------- link checking
_STATUS: dict[str, int] = {}


def _http_status(url: str) -> int:
    if url not in _STATUS:
        try:
            with urllib.request.urlopen(url, timeout=10) as resp:
                _STATUS[url] = resp.status
        except urllib.error.HTTPError as exc:
            _STATUS[url] = exc.code
    return _STATUS[url]


def _broken_links(links: list[str], server: BookServer, current: str, live_ids: set[str]) -> list[str]:
    """Internal links whose file does not answer 200 or whose #fragment is no id there."""
    broken = []
    current_path = urllib.parse.urlsplit(current).path
    for href in sorted(set(links)):
        parts = urllib.parse.urlsplit(href)
        if f"{parts.scheme}://{parts.netloc}" != server.origin:
            continue  # external links are text for the reader, not resources to load
        target = f"{server.origin}{parts.path}"
        status = _http_status(target)
        if status != 200:
            broken.append(f"{href} -> HTTP {status}")
            continue
        frag = urllib.parse.unquote(parts.fragment)
        if not frag:
            continue
        rel = urllib.parse.unquote(parts.path).lstrip("/")
        if rel == "" or rel.endswith("/"):
            rel += "index.html"
        if not rel.endswith(".html"):
            continue  # a fragment into a non-HTML file (e.g. a notebook) is not checkable
        ids = set(page_ids(rel))
        if parts.path == current_path:
            ids |= live_ids
        if frag not in ids:
            broken.append(f"{href} -> no element with id {frag!r} in {rel}")
    return broken


# ---------------------------------------------------------------------- the test
def _screenshot(driver, path: Path, height: int) -> None:
    """A full-page PNG at the reading width.

    The viewport is made as tall as the page (so sticky headers and sidebars sit
    where a reader sees them), captured through the DevTools protocol, and reset.
    """
    import base64

    height = max(int(height), 600)
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": WIDTH, "height": height, "deviceScaleFactor": 1, "mobile": False},
    )
    try:
        time.sleep(0.1)  # relayout at the new height
        shot = driver.execute_cdp_cmd(
            "Page.captureScreenshot", {"format": "png", "captureBeyondViewport": False, "optimizeForSpeed": True}
        )
    finally:
        driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})
    path.write_bytes(base64.b64decode(shot["data"]))


if not PAGES:
    def test_book_is_built():
        """Stands in for the per-page tests when there is nothing to open."""
        _fail_or_skip(missing_build_reason())

else:
    @pytest.mark.parametrize("page", PAGES)
    def test_page_in_browser(page: str, server: BookServer, driver, screenshots: Path, axe_source: str):
        driver.get_log("browser")  # drop what earlier pages logged
        driver.get(server.url(page))
        if REFRESH.search((BUILD / page).read_text(encoding="utf-8", errors="replace")):
            # A redirect page (index.html -> intro.html): check where it lands.
            deadline = time.monotonic() + 10
            while driver.current_url == server.url(page) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert driver.current_url != server.url(page), f"{page}: the redirect never happened"
        assert driver.execute_async_script(WAIT_READY, WAIT_LIMIT), f"{page}: never finished loading"

        problems: list[str] = []
        info = driver.execute_script(INSPECT)
        if info["hasMathJax"]:
            status = driver.execute_async_script(WAIT_MATHJAX, WAIT_LIMIT)
            if status != "ok":
                problems.append(f"math: {status}")
        driver.execute_async_script(WAIT_IMAGES, WAIT_LIMIT)
        time.sleep(0.2)  # let the last layout settle before measuring
        info = driver.execute_script(INSPECT)

        # The math is typeset, without errors, and no TeX source shows.
        if info["nMath"] and not info["hasMathJax"]:
            problems.append(f"math: {info['nMath']} math elements but no MathJax script on the page")
        if info["untypeset"]:
            problems.append(f"math: {len(info['untypeset'])} math elements not typeset, e.g. {info['untypeset'][:3]}")
        if info["texErrors"]:
            problems.append(f"math: MathJax TeX errors {info['texErrors'][:5]}")
        raw = sorted({m.group(0) for m in RAW_TEX.finditer(info["prose"])})
        if raw:
            where = [info["prose"][max(0, m.start() - 40): m.end() + 40] for m in RAW_TEX.finditer(info["prose"])][:3]
            problems.append(f"math: raw TeX visible in the text: {raw} in {where}")

        # Every image loaded.
        bad_imgs = [i["src"] for i in info["images"] if not i["complete"] or i["naturalWidth"] == 0]
        if bad_imgs:
            problems.append(f"images not loaded: {bad_imgs}")
        no_alt = [f"{i['src'].rsplit('/', 1)[-1]}: {why}" for i in info["images"]
                  if (why := alt_text_problem(i.get("alt")))]
        if no_alt:
            problems.append(f"{len(no_alt)} images without a meaningful alt text: {no_alt[:5]}")

        # No console errors.
        errors = [e["message"] for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
        if errors:
            problems.append(f"console errors: {errors[:10]}")

        # Nothing came from beyond loopback.
        foreign = sorted(
            {
                r
                for r in info["resources"]
                if r and not r.startswith((server.origin + "/", "data:", "blob:", "about:"))
            }
        )
        if foreign:
            problems.append(f"resources from outside the book: {foreign}")

        # Every internal link resolves.
        broken = _broken_links(info["links"], server, info["url"], set(info["ids"]))
        if broken:
            problems.append(f"{len(broken)} broken internal links: {broken[:10]}")

        # Nothing is cut off at the reading width.
        if info["pageOverflow"] > 1:
            problems.append(f"layout: the page scrolls sideways by {info['pageOverflow']} px at {WIDTH} px")
        if info["wideEquations"]:
            problems.append(f"layout: display equations wider than the text column: {info['wideEquations'][:5]}")
        if info["wideTables"]:
            problems.append(f"layout: tables wider than the text column: {info['wideTables'][:5]}")
        if info["wideCode"]:
            problems.append(f"layout: code lines cut off at the column edge: {info['wideCode'][:5]}")

        # Accessible by measurement: no serious or critical axe-core violation.
        for v in axe_violations(driver, axe_source):
            problems.append(f"accessibility ({v['impact']}): {v['id']}: {v['help']}; e.g. {v['nodes']}")

        _screenshot(driver, screenshots / (page.replace("/", "__").removesuffix(".html") + ".png"), info["height"])
        assert not problems, f"{page}:\n  " + "\n  ".join(problems)


if "search.html" in PAGES:
    def test_search_works_offline(server: BookServer, driver):
        """The full-text search runs in the browser from searchindex.js and finds chapters."""
        from selenium.webdriver.support.ui import WebDriverWait

        driver.get(server.url("search.html?q=policy"))
        WebDriverWait(driver, WAIT_LIMIT).until(
            lambda d: d.execute_script(
                "const r = document.querySelector('#search-results');"
                "return r && (r.querySelectorAll('li').length > 0 || /did not match/.test(r.textContent));"
            )
        )
        hits = driver.execute_script(
            "return Array.from(document.querySelectorAll('#search-results li a')).map(a => a.href)"
        )
        assert hits, "searching the book for 'policy' found no page"
        assert all(h.startswith(server.origin + "/") for h in hits), hits
        errors = [e["message"] for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
        assert not errors, errors


def test_axe_finds_a_known_violation(driver, axe_source: str):
    """The accessibility check can fail: axe-core flags an image without alt text
    (critical) and a button without a name (critical) on a page built to have them."""
    import base64

    page = ("<!doctype html><html lang='en'><head><title>bad</title></head><body><main>"
            "<h1>A page with two faults</h1><img src='data:image/gif;base64,R0lGODlhAQABAAAAACw='>"
            "<button></button></main></body></html>")
    driver.get("data:text/html;base64," + base64.b64encode(page.encode()).decode())
    ids = {v["id"] for v in axe_violations(driver, axe_source)}
    assert {"image-alt", "button-name"} <= ids, ids
