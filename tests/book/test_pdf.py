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
    return out.split("\f")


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
    blank = {p: ink for p in pages if (ink := _ink(p, tmp_path)) < 0.01}
    assert not blank, f"pages with (almost) no ink: {blank}"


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
