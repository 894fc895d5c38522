# The README's commands. Each one creates or refreshes .venv on its own.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test bench lint

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/empc demo --out out/demo

test: $(STAMP)
	$(VENV)/bin/ruff check services tests
	$(PY) -m pytest -q -x --timeout=600 tests

bench: $(STAMP)
	$(PY) -m tests.benchmarks.run_all

lint: $(STAMP)
	$(VENV)/bin/ruff check services tests
