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

# Unit tests of gcmlite; then every chapter under nbval (its assertions check its claims) and,
# side by side with it (each executes every chapter, on one core), the book build with
# warnings as errors; then a check that the book's pages show their figures.
test: setup
	$(BIN)/python -m pytest tests
	GCMLITE_SCALE=quick $(BIN)/python -m pytest --nbval-lax -p no:cacheprovider book/chapters > _nbval.log 2>&1 & \
	nbval=$$!; $(MAKE) book SCALE=quick; book=$$?; wait $$nbval; status=$$?; cat _nbval.log; rm -f _nbval.log; \
	test $$status -eq 0 && test $$book -eq 0
	$(BIN)/python tests/check_book_html.py _build/html

clean:
	rm -rf _build
