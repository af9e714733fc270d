PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_STAMP := $(VENV)/.installed-demo
# no byte-compiling of every installed module (12 s of a fresh install, measured): Python
# compiles what it imports, on first import
PIP_INSTALL := $(BIN)/python -m pip install --quiet --no-compile

.PHONY: venv install test test-slow lint demo results bench api-docs clean clean-cache

venv: $(BIN)/python

# the pip a Python >= 3.11 venv ships (>= 22.3) installs the package editable (PEP 660)
$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# everything the tests, the linter and the docs use
$(STAMP): $(BIN)/python pyproject.toml
	$(PIP_INSTALL) -e '.[dev]'
	touch $(STAMP)

# what the demo uses: the package and matplotlib (its figures)
$(DEMO_STAMP): $(BIN)/python pyproject.toml
	$(PIP_INSTALL) -e '.[plot]'
	touch $(DEMO_STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest

# the linter (ruff) and the type checker (mypy), configured in pyproject.toml
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks docs
	$(BIN)/mypy

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

# the main job on embedded defaults: the quick Table 2 / Figures 2-3 reproduction
demo: $(DEMO_STAMP)
	$(BIN)/python -m ktdfb.frontends.demo --out results/demo

# docs/results' tables, figures and docs/reproduction.md's blocks from the committed records
results: $(STAMP)
	$(BIN)/python docs/build_results.py

bench: $(STAMP)
	$(BIN)/python benchmarks/tmvn.py

# the API reference from the docstrings (pdoc), in build/api/
api-docs: $(STAMP)
	$(BIN)/python docs/build_api.py build/api

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info

# numba caches compiled kernels beside the sources and does not notice edits to a
# function in another module that a cached kernel inlines: clear after such edits
clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
