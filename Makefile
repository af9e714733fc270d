PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv install test test-slow lint demo results bench api-docs clean clean-cache

venv: $(BIN)/python

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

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
demo: $(STAMP)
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
