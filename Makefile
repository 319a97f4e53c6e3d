# irl-lab: the two commands are `make book` and `make test`.
#
#   make venv    create .venv (python3.11) and install environment.lock + irl_lab (editable)
#   make lab     start JupyterLab on exercises/ with the course's kernel (the venv's python),
#                serving the built book for the notebooks' chapter links (built first if missing)
#   make dist    a wheel of irl_lab and the course zip for students (notebooks, book, install.py);
#                refuses notebooks that are out of date with their solution sources
#   make lock    re-resolve environment.lock (every transitive pin) from environment.txt
#   make book    build the book from a clean state into book/_build/html (fails on any
#                cell error or Sphinx warning) and print the build time
#   make test    run the whole test suite with pytest, including the headless-browser
#                check of every page; builds the book first if it is missing or stale,
#                and installs Debian's chromium + chromium-driver and poppler-utils if missing
#   make test-fast  the library's tests only: no book, browser, sandbox or slow test
#   make pdf     render the built book as one PDF (book/_build/pdf/irl-lab.pdf) offline
#                with headless Chromium: math typeset by the local MathJax, figures included
#   make bench   run the benchmark scripts benchmarks/bench_*.py (each prints a table)
#   make clean   remove build outputs and caches (keeps .venv); `make distclean` also .venv

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
# Run every tool from the venv (jupyter-book, the notebook kernel, pytest).
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
export PYTHONDONTWRITEBYTECODE := 1

VENV_STAMP := $(VENV)/.irl-lab-installed
BOOK_HTML := book/_build/html
BOOK_STAMP := book/_build/.built
JB_FLAGS := -W -n --keep-going --builder html

# What the built book depends on: its sources, the library it executes, the venv.
BOOK_SOURCES := $(shell find book -path book/_build -prune -o -type f \
                  \( -name '*.md' -o -name '*.ipynb' -o -name '*.yml' -o -name '*.bib' -o -name '*.json' \
                     -o -name '*.py' -o -path 'book/_static/*' \) -print 2>/dev/null) \
                $(shell find irl_lab -name '*.py' 2>/dev/null) \
                $(shell find exercises -type f \( -name '*.ipynb' -o -name '*.md' \) 2>/dev/null) \
                $(shell find solutions -type f -name '*.md' 2>/dev/null)

CHROMIUM := /usr/bin/chromium
CHROMEDRIVER := /usr/bin/chromedriver

.PHONY: help venv lock lab dist book book-if-stale book-if-missing pdf pdf-if-stale test test-fast bench clean distclean \
        browser poppler axe

help:
	@sed -n '2,/^$$/p' Makefile | sed 's/^# \{0,1\}//'

# --------------------------------------------------------------------- venv
venv: $(VENV_STAMP)

# Reinstalls whenever the lock or pyproject.toml changes. environment.txt names the
# packages the course uses (pinned); environment.lock pins every transitive
# dependency too, so students, CI and Gradescope resolve the same versions.
# tests/test_environment.py fails when the two are out of step: run `make lock`.
$(VENV_STAMP): environment.lock pyproject.toml
	@if [ ! -x $(PY) ]; then \
	  echo ">> creating $(VENV) with $(PYTHON)"; \
	  $(PYTHON) -m venv $(VENV); \
	fi
	$(PY) -m pip install --disable-pip-version-check -q -r environment.lock
	$(PY) -m pip install --disable-pip-version-check -q --no-deps -e .
	@touch $@

# The editable install leaves irl_lab uncompiled, and where PYTHONDONTWRITEBYTECODE is set (CI
# images often set it) every process would compile the whole package again: about 0.4 s of each
# grader's cold start and of each of the test suite's subprocesses. Stale files are harmless
# (Python checks each source's timestamp), so this runs before every test and bench.
PYC = $(PY) -m compileall -q irl_lab > /dev/null

# Needs uv (pinned in environment.txt, so in the venv) and PyPI.
lock:
	@if [ -x $(VENV)/bin/uv ]; then UV=$(VENV)/bin/uv; else UV=uv; fi; \
	$$UV pip compile --universal --python-version 3.11 environment.txt -o environment.lock

# --------------------------------------------------------------------- lab
# JupyterLab on exercises/, on loopback, with the course's kernel: the venv's
# python registered (inside the venv) as the kernel "python3" the notebooks name.
# The solution sources live in solutions/, outside the served folder. The server
# extension irl_lab.grading.lab serves book/_build/html at /irl-lab-book/ (where the
# notebooks' chapter links point) and strips the kernel's metadata from a course
# notebook on save, so opening one leaves it byte-identical (`assign --check` clean).
LAB_PORT ?= 8888
LAB_ARGS ?=
lab: venv book-if-missing
	@$(PY) -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (irl-lab)" >/dev/null
	@echo ">> JupyterLab on exercises/ (kernel: $(PY)); Ctrl-C twice stops it"
	JUPYTER_PREFER_ENV_PATH=1 $(VENV)/bin/jupyter lab --notebook-dir=exercises --ip=127.0.0.1 --port=$(LAB_PORT) \
	  --ServerApp.jpserver_extensions=irl_lab.grading.lab=True \
	  --ContentsManager.pre_save_hook=irl_lab.grading.lab.clean_notebook_metadata \
	  --IrlLab.book_dir=$(CURDIR)/$(BOOK_HTML) \
	  $$([ "$$(id -u)" -eq 0 ] && echo --allow-root) $(LAB_ARGS)

# --------------------------------------------------------------------- dist
# dist/irl_lab-VERSION-py3-none-any.whl and dist/irl-lab-course.zip (the wheel, every
# student notebook of exercises/, the built book, install.py); see "Working outside the
# repository" in README.md. Stops first if a notebook is out of date with its source.
dist: venv book-if-stale
	$(PY) -m irl_lab.grading assign --check
	@rm -rf dist build
	$(PY) -m pip wheel --disable-pip-version-check -q --no-deps --no-build-isolation -w dist .
	@rm -rf build
	$(PY) -m irl_lab.grading bundle -o dist/irl-lab-course.zip --wheel $$(ls dist/irl_lab-*.whl)
	@ls -l dist

# --------------------------------------------------------------------- book
# Always a clean build, so the book reflects the current sources and irl_lab.
# The Exercises pages render book/exercises/*.ipynb (generated by `assign`, links as
# cross-references); their download button then offers the student notebook itself.
book: venv
	@rm -rf book/_build
	@start=$$(date +%s); \
	status=0; jupyter-book build book $(JB_FLAGS) || status=$$?; \
	secs=$$(( $$(date +%s) - start )); \
	if [ $$status -ne 0 ]; then \
	  echo ">> book build FAILED after $${secs} s (cell error or Sphinx warning above)"; exit $$status; \
	fi; \
	if [ -d $(BOOK_HTML)/_sources/exercises ]; then \
	  cp exercises/[0-9]*.ipynb $(BOOK_HTML)/_sources/exercises/; \
	fi; \
	touch $(BOOK_STAMP); \
	echo ">> book built in $${secs} s: $(BOOK_HTML)/index.html"

# Rebuild only when a source, irl_lab or the venv is newer than the last build.
$(BOOK_STAMP): $(BOOK_SOURCES) $(VENV_STAMP)
	@$(MAKE) --no-print-directory book

book-if-stale: $(BOOK_STAMP)

# Build only when there is no book at all (make lab: a stale book still answers its links).
book-if-missing: venv
	@[ -f $(BOOK_STAMP) ] || $(MAKE) --no-print-directory book

# --------------------------------------------------------------------- pdf
# Reuses the executed notebooks of the HTML build (no second execution): a
# single-page build with execution off, printed by headless Chromium.
BOOK_PDF := book/_build/pdf/irl-lab.pdf
pdf: venv book-if-stale browser
	$(PY) -m tools.build_pdf --out $(BOOK_PDF)

$(BOOK_PDF): $(BOOK_STAMP) tools/build_pdf.py
	@$(MAKE) --no-print-directory pdf

pdf-if-stale: $(BOOK_PDF)

# --------------------------------------------------------------------- test
browser:
	@if [ ! -x $(CHROMIUM) ] || [ ! -x $(CHROMEDRIVER) ]; then \
	  echo ">> installing Debian chromium and chromium-driver"; \
	  SUDO=; [ "$$(id -u)" -eq 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -q; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends chromium chromium-driver; \
	fi

# tests/book/test_pdf.py reads the PDF with poppler's pdftotext, pdfinfo, pdftoppm, pdfimages.
poppler:
	@if ! command -v pdftotext >/dev/null || ! command -v pdfinfo >/dev/null \
	    || ! command -v pdftoppm >/dev/null || ! command -v pdfimages >/dev/null; then \
	  echo ">> installing Debian poppler-utils"; \
	  SUDO=; [ "$$(id -u)" -eq 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -q; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends poppler-utils; \
	fi

# axe-core (pinned in tests/book/axe/package-lock.json) for tests/book/test_accessibility.py;
# Debian's npm when there is none.
AXE_DIR := tests/book/axe
AXE_JS := $(AXE_DIR)/node_modules/axe-core/axe.min.js
axe: $(AXE_JS)
$(AXE_JS): $(AXE_DIR)/package-lock.json
	@if ! command -v npm >/dev/null; then \
	  echo ">> installing Debian npm"; \
	  SUDO=; [ "$$(id -u)" -eq 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -q; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends npm; \
	fi
	npm ci --prefix $(AXE_DIR) --no-audit --no-fund --loglevel=error
	@touch $@

# pytest's own exit code is returned unchanged (1 failures, 5 no tests collected, ...).
# Two pytest-xdist workers (the CI machine has two cores), whole files per worker so
# that each browser, JupyterLab and sandbox fixture starts once. Serial: PYTEST_JOBS=0.
# Extra pytest options: make test PYTEST_ARGS="-x"
PYTEST_JOBS ?= 2
PYTEST_ARGS ?=
test: venv book-if-stale browser poppler axe pdf-if-stale
	$(PYC)
	IRL_LAB_BOOK_REQUIRED=1 $(PY) -m pytest -q -n $(PYTEST_JOBS) --dist loadfile $(PYTEST_ARGS) tests/

# The quick lane while editing irl_lab: no build, no browser, no sandbox, nothing marked
# slow (markers in pyproject.toml; tests/conftest.py marks the book and grading folders).
FAST_MARKERS := not slow and not browser and not sandbox
test-fast: venv
	$(PYC)
	$(PY) -m pytest -q -n $(PYTEST_JOBS) -m "$(FAST_MARKERS)" $(PYTEST_ARGS) tests/

# --------------------------------------------------------------------- bench
# The timing scripts (benchmarks/bench_*.py); each prints a table. Others, e.g. the
# longer reproduction of Abbeel & Ng's figures, run with
#   make bench BENCH_SCRIPTS=benchmarks/reproduce_abbeel_ng.py
BENCH_SCRIPTS ?= $(sort $(wildcard benchmarks/bench_*.py))
bench: venv
	$(PYC)
	@if [ -z "$(strip $(BENCH_SCRIPTS))" ]; then echo ">> no benchmark scripts in benchmarks/"; exit 1; fi
	@for f in $(BENCH_SCRIPTS); do \
	  echo ">> $(PY) $$f"; \
	  $(PY) $$f; \
	done

# --------------------------------------------------------------------- clean
clean:
	rm -rf book/_build .pytest_cache .hypothesis benchmarks/out dist build *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
