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

# Executes every chapter at GCMLITE_SCALE=$(SCALE) and builds _build/html, warnings as errors.
book: setup
	GCMLITE_SCALE=$(SCALE) $(BIN)/jupyter-book build . -W --keep-going
	@echo "open _build/html/index.html"

# Unit tests of gcmlite; then every chapter under nbval (its assertions check its claims), in
# two groups side by side, one per core: Chapter 9 (the longest) alone, every other chapter in
# the other. nbval keeps the outputs it executes (book/chapters/conftest.py), and the book is
# built from them with warnings as errors, executing nothing again; then a check that the
# book's pages show their figures.
LONG_CHAPTERS := book/chapters/09_navigation.ipynb
OTHER_CHAPTERS := $(filter-out $(LONG_CHAPTERS),$(sort $(wildcard book/chapters/*.ipynb)))
NBVAL := GCMLITE_SCALE=quick $(BIN)/python -m pytest --nbval-lax -p no:cacheprovider --executed-into _build/executed

test: setup
	$(BIN)/python -m pytest tests
	rm -rf _build/executed _build/stage && mkdir -p _build
	$(NBVAL) $(LONG_CHAPTERS) > _build/nbval-long.log 2>&1 & long=$$!; \
	$(NBVAL) $(OTHER_CHAPTERS) > _build/nbval-other.log 2>&1; other=$$?; wait $$long; long=$$?; \
	cat _build/nbval-other.log _build/nbval-long.log; test $$long -eq 0 && test $$other -eq 0
	$(BIN)/python tests/stage_book.py _build/executed _build/stage
	$(BIN)/jupyter-book build _build/stage --path-output . -W --keep-going
	$(BIN)/python tests/check_book_html.py _build/html

clean:
	rm -rf _build
