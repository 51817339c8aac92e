# tripose: `make demo` and `make test` set everything up themselves (idempotent).
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.tripose-installed

.PHONY: setup demo test test-fast bench bench-gpu gpu-wheels clean gl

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

# The GPU check (bench/gpu.py), on a machine whose python3 has torch with CUDA: it uses that
# interpreter, not the CPU venv. Wheels from `make gpu-wheels` (in .whl/, made where PyPI is
# reachable) add what batch generation needs besides torch and Lightning.
bench-gpu:
	@if ls .whl/*.whl >/dev/null 2>&1; then python3 -m pip install -q --no-index --no-deps --target /tmp/tripose-site .whl/*.whl; fi
	PYTHONPATH=.:/tmp/tripose-site python3 -m bench.gpu

# Python 3.12 manylinux wheels of what batch generation needs and a CUDA image may lack (kornia,
# trimesh), pinned to this venv's versions, for bench-gpu on a machine without PyPI.
gpu-wheels: setup
	rm -rf .whl && mkdir -p .whl
	$(BIN)/python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
	  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .whl \
	  $$($(BIN)/python -m pip list --format=freeze 2>/dev/null | grep -i -E '^(kornia|kornia.rs|trimesh)==')

clean:
	rm -rf $(VENV) outputs .cache  # .cache: where caches went before ~/.cache/tripose
