"""The PDF edition (``make pdf``): pages are drawn, math is typeset, figures are in.

``make test`` builds the PDF when it is missing or older than the HTML build.
The checks read the PDF with poppler's command-line tools: ``pdftoppm`` renders
a few pages to PNG (at a low resolution, to stay fast), ``pdftotext`` gives the
text layer and ``pdfimages`` lists the embedded pictures.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.book._support import BUILD, REQUIRED

PDF = Path(BUILD).parent / "pdf" / "irl-lab.pdf"
TOOLS = ("pdftoppm", "pdftotext", "pdfimages", "pdfinfo")

#: TeX source that would show if MathJax had not run before printing.
RAW_TEX = re.compile(r"\$\$|\\begin\{|\\end\{|\\(?:frac|theta|mu|lVert|mathbb|sum|pi|eta|lambda|tag)\b")
#: TeX in printed code is fine: matplotlib labels are raw strings (r"$\theta$").
CODE_STRING = re.compile(r"""\b(?:r|rf|fr)["']""")


def _need_pdf() -> None:
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        reason = f"poppler-utils missing: {missing} (`make test` installs Debian's poppler-utils)"
        if REQUIRED:
            pytest.fail(reason)
        pytest.skip(reason)
    if not PDF.exists():
        reason = f"{PDF} is missing: run `make pdf` (make test builds it)"
        if REQUIRED:
            pytest.fail(reason)
        pytest.skip(reason)


@pytest.fixture(scope="module")
def text_pages() -> list[str]:
    _need_pdf()
    out = subprocess.run(["pdftotext", "-layout", str(PDF), "-"], check=True,
                         capture_output=True, text=True).stdout
    pages = out.split("\f")
    if pages and not pages[-1].strip():
        pages.pop()  # pdftotext ends the last page with a form feed too
    return pages


def _n_pages() -> int:
    info = subprocess.run(["pdfinfo", str(PDF)], check=True, capture_output=True, text=True).stdout
    return int(re.search(r"^Pages:\s+(\d+)", info, re.M).group(1))


def _ink(page: int, tmp_path: Path) -> float:
    """Fraction of the pixels of a page (rendered at 30 dpi) that are not white."""
    from PIL import Image

    stem = tmp_path / f"p{page}"
    subprocess.run(["pdftoppm", "-r", "30", "-png", "-singlefile", "-f", str(page), "-l", str(page),
                    str(PDF), str(stem)], check=True)
    img = Image.open(f"{stem}.png").convert("L")
    hist = img.histogram()
    return 1 - sum(hist[245:]) / (img.width * img.height)


def test_pdf_has_every_chapter(text_pages):
    text = "\n".join(text_pages)
    assert len(text_pages) > 50, f"only {len(text_pages)} pages"
    for title in ("Imitation learning", "Objectives for IRL and the policy value", "The max-margin objective",
                  "The SVM analogy", "Max-margin IRL", "Conclusion and further reading", "Bibliography"):
        assert title in text, f"chapter {title!r} is not in the PDF"


def test_pdf_pages_are_not_blank(text_pages, tmp_path):
    """The first pages, one page per tenth of the book and the last one all carry ink."""
    n = _n_pages()
    pages = sorted({1, 2, n} | {max(1, n * k // 10) for k in range(1, 10)})
    # A page with a line of text is not blank, however little ink it takes (the index's last page
    # may hold one entry); a page with nothing but its number is.
    words = {p: [w for w in text_pages[p - 1].split() if w != str(p)] for p in pages}
    blank = {p: ink for p in pages if (ink := _ink(p, tmp_path)) < 0.01 and not words[p]}
    assert not blank, f"pages with (almost) no ink and no text: {blank}"


def test_pdf_math_is_typeset(text_pages, tmp_path):
    """No TeX source in the text layer, and MathJax's glyphs are there instead."""
    raw = [(i + 1, m.group(0)) for i, page in enumerate(text_pages)
           for line in page.splitlines() if not CODE_STRING.search(line)
           for m in RAW_TEX.finditer(line)]
    assert not raw, f"raw TeX in the PDF (page, text): {raw[:10]}"
    text = "\n".join(text_pages)
    # theta, mu and pi are typeset by MathJax as single glyphs; a book about
    # theta . mu(pi) uses each hundreds of times.
    for glyph in ("θ", "μ", "π"):
        assert text.count(glyph) > 100, f"typeset {glyph!r} appears only {text.count(glyph)} times"
    # A page dense with equations renders with ink, not as an empty box.
    page = max(range(len(text_pages)), key=lambda i: text_pages[i].count("θ")) + 1
    assert _ink(page, tmp_path) > 0.02


def test_pdf_has_the_figures():
    """Every figure of the HTML book is embedded in the PDF."""
    _need_pdf()
    listing = subprocess.run(["pdfimages", "-list", str(PDF)], check=True, capture_output=True,
                             text=True).stdout.splitlines()[2:]
    n_images = sum(1 for line in listing if line.split()[2] == "image")
    html_figures = sum(len(re.findall(r"<img\b", p.read_text(encoding="utf-8", errors="replace")))
                       for p in Path(BUILD).glob("0*.html")) + sum(
        len(re.findall(r"<img\b", p.read_text(encoding="utf-8", errors="replace")))
        for p in Path(BUILD).glob("intro.html"))
    assert html_figures > 20
    assert n_images >= html_figures, f"{n_images} images in the PDF, {html_figures} figures in the HTML book"


def test_missing_poppler_fails_when_required(monkeypatch):
    """With IRL_LAB_BOOK_REQUIRED=1 (make test, .ci/run) a missing tool is a failure, never a skip."""
    import tests.book.test_pdf as mod

    monkeypatch.setattr(mod.shutil, "which", lambda name: None)
    monkeypatch.setattr(mod, "REQUIRED", True)
    with pytest.raises(pytest.fail.Exception, match="poppler-utils missing"):
        mod._need_pdf()
    monkeypatch.setattr(mod, "REQUIRED", False)
    with pytest.raises(pytest.skip.Exception, match="poppler-utils missing"):
        mod._need_pdf()


# ------------------------------------------------------------------ the book's apparatus
#: Margins of the printed page (tools/build_pdf.py prints A4 with 0.6 in on every side), in points.
MARGIN_PT = 0.6 * 72
#: The documents of the book, in the order of book/_toc.yml.
TOC_FILES = re.findall(r"(?m)^\s*(?:root|- file):\s*(\S+)", (Path(__file__).resolve().parents[2] / "book" / "_toc.yml")
                       .read_text(encoding="utf-8"))


def _flat(text: str) -> str:
    """Text with its line breaks (and the hyphen breaks of long headings) undone."""
    return re.sub(r"(?<=\w)- (?=\w)", "-", " ".join(text.split()))


def _doc_titles() -> list[str]:
    """The title of every document of the book, from the HTML build (its first heading)."""
    import html

    titles = []
    for doc in TOC_FILES:
        page = (Path(BUILD) / f"{doc}.html").read_text(encoding="utf-8")
        m = re.search(r"<h1[^>]*>(.*?)</h1>", page, re.S)
        titles.append(re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", "", m.group(1)))).strip().rstrip("#").strip())
    return titles


@pytest.fixture(scope="module")
def reader():
    _need_pdf()
    from pypdf import PdfReader

    return PdfReader(str(PDF))


@pytest.fixture(scope="module")
def dests(reader) -> dict[str, int]:
    return {name.lstrip("/"): reader.get_destination_page_number(d) + 1 for name, d in reader.named_destinations.items()}


def _words(page: int) -> list[tuple[float, float, float, float, str]]:
    """The words of a page with their boxes (x0, y0, x1, y1, top-left origin, points)."""
    out = subprocess.run(["pdftotext", "-bbox", "-f", str(page), "-l", str(page), str(PDF), "-"],
                         check=True, capture_output=True, text=True).stdout
    return [(float(a), float(b), float(c), float(d), w) for a, b, c, d, w in
            re.findall(r'<word xMin="([\d.]+)" yMin="([\d.]+)" xMax="([\d.]+)" yMax="([\d.]+)">([^<]*)</word>', out)]


def _numbered_links(reader, dests, page: int) -> list[tuple[str, int, int]]:
    """``(text, printed number, page of the destination)`` for each internal link on a page
    whose text ends in a number (the words inside the link's rectangle, in reading order)."""
    pg = reader.pages[page - 1]
    height = float(pg.mediabox.height)
    words = _words(page)
    found = []
    for annot in pg.get("/Annots") or []:
        a = annot.get_object()
        if a.get("/Subtype") != "/Link" or "/Dest" not in a:
            continue
        x0, y0, x1, y1 = (float(v) for v in a["/Rect"])
        inside = [w for w in words if w[0] >= x0 - 1 and w[2] <= x1 + 1
                  and height - y1 - 1 <= w[1] and w[3] <= height - y0 + 1]
        if not inside:
            continue
        number = max(inside, key=lambda w: w[2])  # the page number is flush right, even under a wrapped title
        if number[4].isdigit():
            title = " ".join(w[4] for w in inside if w is not number)
            found.append((_flat(title), int(number[4]), dests[str(a["/Dest"]).lstrip("/")]))
    return found


def test_pdf_title_page(text_pages):
    first = text_pages[0]
    meta = (Path(__file__).resolve().parents[2] / "book" / "_config.yml").read_text(encoding="utf-8")
    title = re.search(r'(?m)^title:\s*"([^"]+)"', meta).group(1)
    author = re.search(r'(?m)^author:\s*"([^"]+)"', meta).group(1)
    flat = " ".join(first.split())
    assert title in flat and author in flat, flat[:200]
    assert "Contents" not in flat and len(flat.split()) < 30, f"the title page holds more than a title: {flat[:200]}"


def test_pdf_contents_lists_every_chapter_with_its_page(text_pages, reader, dests):
    """The contents (right after the title page) name every document of the book and the
    index, each with a page number; each number is the page its link leads to, and the
    document's title is printed on that page."""
    assert text_pages[1].split()[0] == "Contents", text_pages[1][:100]
    entries = []
    for i in range(1, 6):
        if i > 1 and not text_pages[i].split()[0].isdigit() and not _numbered_links(reader, dests, i + 1):
            break
        entries += _numbered_links(reader, dests, i + 1)
    listed = {title: (n, d) for title, n, d in entries}
    for title in _doc_titles() + ["Index"]:
        hit = [t for t in listed if t == _flat(title) or re.fullmatch(r"\d+\. " + re.escape(_flat(title)), t)]
        assert hit, f"the contents do not list {title!r} with a page number; they list {list(listed)[:12]}"
        printed, actual = listed[hit[0]]
        assert printed == actual, f"contents: {title!r} printed as page {printed}, its link leads to page {actual}"
        assert _flat(" ".join(title.split()[:4])) in _flat(text_pages[printed - 1]), \
            f"contents: {title!r} on page {printed}, but that page does not show it"
    wrong = [(t, n, d) for t, n, d in entries if n != d]
    assert not wrong, f"contents numbers that are not the page their link leads to: {wrong[:10]}"


def test_pdf_has_an_outline(reader):
    """Bookmarks: every document of the book is a top-level entry of the PDF outline."""
    def titles(items):
        for it in items:
            if isinstance(it, list):
                yield from titles(it)
            else:
                yield " ".join(it.title.split())
    top = [" ".join(o.title.split()) for o in reader.outline if not isinstance(o, list)]
    everything = set(titles(reader.outline))
    for title in _doc_titles():
        assert any(t == title or re.fullmatch(r"\d+\. " + re.escape(title), t) for t in top), \
            f"{title!r} is not a top-level bookmark; top level: {top[:30]}"
    assert "Index" in top and "Contents" in top
    assert len(everything) > 3 * len(top), "the outline has no sections under its chapters"


def test_pdf_links_stay_inside_the_pdf(reader, dests, text_pages):
    """No link, and no text, points at the temporary server the PDF was printed from; every
    internal link has its destination in the PDF, and there are many of them."""
    assert not [i + 1 for i, p in enumerate(text_pages) if "127.0.0.1" in p or "localhost:" in p]
    internal, loopback, dangling = 0, [], []
    for page in reader.pages:
        for annot in page.get("/Annots") or []:
            a = annot.get_object()
            if a.get("/Subtype") != "/Link":
                continue
            uri = a.get("/A", {}).get("/URI") if "/A" in a else None
            if uri is not None:
                if re.search(r"127\.0\.0\.1|localhost|^file:", str(uri)):
                    loopback.append(str(uri))
            elif "/Dest" in a:
                internal += 1
                if str(a["/Dest"]).lstrip("/") not in dests:
                    dangling.append(str(a["/Dest"]))
    assert not loopback, f"links to the print server or local files: {loopback[:5]}"
    assert not dangling, f"internal links without a destination: {dangling[:5]}"
    assert internal > 500, f"only {internal} internal links"


def test_pdf_index_with_page_numbers(text_pages, reader, dests):
    """The index of the HTML book is printed at the end, every term with its pages, and
    each page number is the page its link leads to."""
    from tools.build_pdf import index_entries

    start = max(i for i, p in enumerate(text_pages) if re.match(r"\s*Index\s*$", p.strip().splitlines()[0] if p.strip() else ""))
    text = " ".join(" ".join(p.split()) for p in text_pages[start:])
    for e in index_entries(Path(BUILD) / "genindex.html"):
        assert re.search(re.escape(" ".join(e["term"].split())) + r", \d+", text), f"index term {e['term']!r} missing"
    links = [pair for i in range(start, len(text_pages)) for pair in _numbered_links(reader, dests, i + 1)]
    assert len(links) >= len(index_entries(Path(BUILD) / "genindex.html"))
    wrong = [(t, n, d) for t, n, d in links if n != d]
    assert not wrong, f"index numbers that are not the page their link leads to: {wrong[:10]}"


def test_pdf_solutions_at_the_end_of_each_chapter(text_pages):
    """Each chapter's solutions follow its summary, not its exercises; each exercise says,
    correctly, on which page its solution is."""
    body = text_pages[4:]
    text = "\n".join(body)
    chapters = sorted({int(k) for k in re.findall(r"Solution to Exercise (\d+)\.\d+", text)})
    assert len(chapters) >= 6, chapters
    for k in chapters:
        sols = [m.start() for m in re.finditer(rf"Solution to Exercise {k}\.\d+", text)]
        summary = [m.start() for m in re.finditer(rf"\b{k}\.\d+\. Summary\b", text)]
        assert summary, f"chapter {k} has no summary section"
        assert min(sols) > summary[-1], f"a solution of chapter {k} comes before its summary"
        nxt = re.search(rf"\n\s*{k + 1}\. \S", text[summary[-1]:])
        if nxt:
            assert max(sols) < summary[-1] + nxt.start(), f"a solution of chapter {k} comes after chapter {k + 1} starts"
    notes = [(i, int(m.group(1))) for i, p in enumerate(text_pages) for m in re.finditer(r"Solution: page (\d+)", p)]
    assert len(notes) >= 20
    for i, n in notes:
        assert "Solution to Exercise" in text_pages[n - 1], f"page {i + 1} points at page {n} for a solution"


def test_pdf_code_fits_the_page(text_pages):
    """Nothing runs past the printed margins: every word of every page lies inside them."""
    n = _n_pages()
    out = subprocess.run(["pdftotext", "-bbox", str(PDF), "-"], check=True, capture_output=True, text=True).stdout
    width = float(re.search(r'<page width="([\d.]+)"', out).group(1))
    over = []
    for i, page in enumerate(out.split("<page ")[1:], start=1):
        for x0, x1, w in re.findall(r'<word xMin="([\d.]+)" yMin="[\d.]+" xMax="([\d.]+)" yMax="[\d.]+">([^<]*)</word>', page):
            if float(x0) < MARGIN_PT - 2 or float(x1) > width - MARGIN_PT + 2:
                over.append((i, w))
    assert i == n
    assert not over, f"{len(over)} words outside the margins (page, word): {over[:10]}"


def test_pdf_no_blank_pages(text_pages, tmp_path):
    """No page holds only its page number (a stray break before a chapter prints one)."""
    bare = [i + 1 for i, p in enumerate(text_pages) if len(p.split()) <= 1]
    blank = [p for p in bare if _ink(p, tmp_path) < 0.01]
    assert not blank, f"blank pages: {blank}"
