# tripose: `make demo` and `make test` set everything up themselves (idempotent).
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.tripose-installed

.PHONY: setup demo test test-fast bench clean gl

setup: gl $(STAMP)

gl:
	@bash scripts/ensure-gl.sh

# The venv is rebuilt only when the project's dependency files change; the constraints file pins
# torch to the CPU build so pip never pulls a multi-GB CUDA wheel.
$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

demo: setup
	rm -rf outputs/demo
	$(BIN)/python -m tripose.train +experiment=demo

test: setup
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow"

bench: setup
	$(BIN)/python -m bench.run

clean:
	rm -rf $(VENV) outputs .cache
