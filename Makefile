# Commands on a fresh machine with only python3:
#   make demo       - venv, install, run `dynamo verify` (table + reports/verify/)
#   make test       - venv, install with test extras, the suite CI runs (not `slow`), ruff, docs build
#   make test-all   - the whole suite, `slow` tests included, at XLA's default optimization
#   make docs       - the documentation site, into site/ (warnings are errors)
#   make notebooks  - regenerate notebooks/*.ipynb from their jupytext scripts and execute them in place
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
PYTEST := $(BIN)/python -m pytest -q -n 2 --dist loadgroup --no-loadscope-reorder --durations=25

.PHONY: demo test test-all docs notebooks install install-test clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"

demo: install
	$(BIN)/dynamo verify

test: install-test
	$(PYTEST) -m "not slow"

test-all: install-test
	DYNAMO_TEST_XLA_OPTIMIZE=1 $(PYTEST) -m ""

docs: install-test
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

notebooks: install-test
	$(BIN)/python tools/execute_notebooks.py

clean:
	rm -rf $(VENV) reports runs site .pytest_cache *.egg-info
