# Two commands (see README): `make book` builds and executes the book into HTML,
# `make test` runs every test. Both set up .venv from the pinned requirements first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SCALE ?= quick

.PHONY: book test setup clean

setup: $(VENV)/.installed

$(VENV)/.installed: requirements.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

# Ray, for the experiments' sweeps on a cluster and their tests: an optional extra, pinned apart.
$(VENV)/.installed-ray: requirements-ray.txt $(VENV)/.installed
	$(BIN)/python -m pip install --quiet -r requirements-ray.txt
	touch $@

# Executes every chapter at GCMLITE_SCALE=$(SCALE) and builds _build/html, warnings as errors.
book: setup
	GCMLITE_SCALE=$(SCALE) $(BIN)/jupyter-book build . -W --keep-going
	@echo "open _build/html/index.html"

# Unit tests of gcmlite; then every chapter under nbval (its assertions check its claims), in
# two groups side by side, one per core, of about equal run time (`pytest --durations=0`
# measures each cell): the quick start, Chapters 7, 8 and 10 and Appendices A and C in one, the
# others in the other. nbval keeps the outputs it executes (book/chapters/conftest.py), and the book is
# built from them with warnings as errors, executing nothing again; then a check that the book's
# pages show their figures, and one in headless Chromium, offline, that every page's math is
# typeset, no code or output is wider than its column and every figure loads (needs Debian's
# chromium and chromium-driver; .ci/run installs them; GCMLITE_SKIP_BROWSER=1 skips it, saying so).
# The unit tests that start a local Ray (marked ray) run as a step of their own, after the others.
CHAPTERS := $(sort $(wildcard book/chapters/*.ipynb))
GROUP_A := $(filter book/chapters/00_% book/chapters/07_% book/chapters/08_% book/chapters/10_% book/chapters/a1_% book/chapters/a3_%,$(CHAPTERS))
GROUP_B := $(filter-out $(GROUP_A),$(CHAPTERS))
NBVAL := GCMLITE_SCALE=quick $(BIN)/python -m pytest --nbval-lax -p no:cacheprovider --executed-into _build/executed

test: setup $(VENV)/.installed-ray
	$(BIN)/python -m pytest tests
	$(BIN)/python -m pytest -m ray tests/test_ray.py
	rm -rf _build/executed _build/stage && mkdir -p _build
	$(NBVAL) $(GROUP_A) > _build/nbval-a.log 2>&1 & a=$$!; \
	$(NBVAL) $(GROUP_B) > _build/nbval-b.log 2>&1; b=$$?; wait $$a; a=$$?; \
	cat _build/nbval-a.log _build/nbval-b.log; test $$a -eq 0 && test $$b -eq 0
	$(BIN)/python tests/stage_book.py _build/executed _build/stage
	$(BIN)/jupyter-book build _build/stage --path-output . -W --keep-going
	$(BIN)/python tests/check_book_html.py _build/html
	$(BIN)/python tests/check_book_browser.py _build/html

clean:
	rm -rf _build
