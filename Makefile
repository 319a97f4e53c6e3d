# irl-lab: the two commands are `make book` and `make test`.
#
#   make venv    create .venv (python3.11) and install environment.txt + irl_lab (editable)
#   make book    build the book from a clean state into book/_build/html (fails on any
#                cell error or Sphinx warning) and print the build time
#   make test    run the whole test suite with pytest, including the headless-browser
#                check of every page; builds the book first if it is missing or stale,
#                and installs Debian's chromium + chromium-driver if they are missing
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
                  \( -name '*.md' -o -name '*.ipynb' -o -name '*.yml' -o -name '*.bib' \
                     -o -name '*.py' -o -path 'book/_static/*' \) -print 2>/dev/null) \
                $(shell find irl_lab -name '*.py' 2>/dev/null) \
                $(shell find exercises -type f \( -name '*.ipynb' -o -name '*.md' \) 2>/dev/null)

CHROMIUM := /usr/bin/chromium
CHROMEDRIVER := /usr/bin/chromedriver

.PHONY: help venv book book-if-stale pdf pdf-if-stale test bench clean distclean browser

help:
	@sed -n '2,13p' Makefile | sed 's/^# \{0,1\}//'

# --------------------------------------------------------------------- venv
venv: $(VENV_STAMP)

# Reinstalls whenever environment.txt or pyproject.toml changes.
$(VENV_STAMP): environment.txt pyproject.toml
	@if [ ! -x $(PY) ]; then \
	  echo ">> creating $(VENV) with $(PYTHON)"; \
	  $(PYTHON) -m venv $(VENV); \
	fi
	$(PY) -m pip install --disable-pip-version-check -q -r environment.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps -e .
	@touch $@

# --------------------------------------------------------------------- book
# Always a clean build, so the book reflects the current sources and irl_lab.
book: venv
	@rm -rf book/_build
	@start=$$(date +%s); \
	status=0; jupyter-book build book $(JB_FLAGS) || status=$$?; \
	secs=$$(( $$(date +%s) - start )); \
	if [ $$status -ne 0 ]; then \
	  echo ">> book build FAILED after $${secs} s (cell error or Sphinx warning above)"; exit $$status; \
	fi; \
	touch $(BOOK_STAMP); \
	echo ">> book built in $${secs} s: $(BOOK_HTML)/index.html"

# Rebuild only when a source, irl_lab or the venv is newer than the last build.
$(BOOK_STAMP): $(BOOK_SOURCES) $(VENV_STAMP)
	@$(MAKE) --no-print-directory book

book-if-stale: $(BOOK_STAMP)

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

# pytest's own exit code is returned unchanged (1 failures, 5 no tests collected, ...).
# Extra pytest options: make test PYTEST_ARGS="-n 2 -x"
PYTEST_ARGS ?=
test: venv book-if-stale browser pdf-if-stale
	IRL_LAB_BOOK_REQUIRED=1 $(PY) -m pytest -q $(PYTEST_ARGS) tests/

# --------------------------------------------------------------------- bench
# The timing scripts (benchmarks/bench_*.py); each prints a table. Others, e.g. the
# longer reproduction of Abbeel & Ng's figures, run with
#   make bench BENCH_SCRIPTS=benchmarks/reproduce_abbeel_ng.py
BENCH_SCRIPTS ?= $(sort $(wildcard benchmarks/bench_*.py))
bench: venv
	@if [ -z "$(strip $(BENCH_SCRIPTS))" ]; then echo ">> no benchmark scripts in benchmarks/"; exit 1; fi
	@for f in $(BENCH_SCRIPTS); do \
	  echo ">> $(PY) $$f"; \
	  $(PY) $$f; \
	done

# --------------------------------------------------------------------- clean
clean:
	rm -rf book/_build .pytest_cache .hypothesis benchmarks/out
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
