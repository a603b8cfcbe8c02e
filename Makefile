# Set-up is part of every target: a fresh clone needs only `make run` or `make test`.
# torch is pinned to the CPU build in constraints.txt; a GPU user installs the torch build they
# want into .venv first and runs with CONSTRAINTS= (empty) so pip keeps it. pip prints its own
# progress (the first install downloads torch and takes minutes). Optional: TensorBoard logs in
# `cartdock train` with `.venv/bin/pip install -e ".[tensorboard]"`.
PYTHON ?= python3
VENV ?= .venv
CONSTRAINTS ?= constraints.txt
BIN := $(VENV)/bin
STAMP := $(VENV)/.cartdock-installed
CONSTRAINT_FLAG := $(if $(CONSTRAINTS),-c $(CONSTRAINTS),)
OUT ?= results/paper

.PHONY: setup run test test-slow lint bench docs mutation clean

$(STAMP): pyproject.toml constraints.txt
	@echo "Installing cartdock and its dependencies into $(VENV) (pip's output follows)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install $(CONSTRAINT_FLAG) -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/cartdock paper --out $(OUT)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest -n 2 -q

test-slow: $(STAMP)
	$(BIN)/pytest -n 2 -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy dock_env localizers controllers experiments

bench: $(STAMP)
	$(BIN)/cartdock bench --out results/bench

# one-line mutations of the core rules (success, stop frame, drive, statistics), each killed by its tests
mutation: $(STAMP)
	$(BIN)/python tests/mutation/check.py

docs: $(STAMP)
	$(BIN)/pip install $(CONSTRAINT_FLAG) -e ".[docs]"
	$(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache .mypy_cache
