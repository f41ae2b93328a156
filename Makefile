# Two commands set everything up on a fresh machine with Python >= 3.11 and make:
#   make demo   -- create .venv if missing, install the project, run the simulated demo
#   make test   -- create .venv if missing, install with the test extra, run the suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Stamp files record which extras are installed; they are rebuilt when pyproject.toml changes.
# The main job (gonio demo) writes OpenEXR textures and a report with figures.
$(VENV)/.installed-core: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[exr,report]'
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed-core

demo: $(VENV)/.installed-core
	$(BIN)/gonio demo

# One BLAS thread per process: the suite's matrices are small, and BLAS threads fighting
# over two cores cost more than they save. ruff (lint, import order) and mypy must be clean
# first (configured in pyproject.toml). Two xdist workers, each taking whole files
# (--dist loadfile: a module's expensive fixtures are built once); the ten slowest tests are
# listed at the end, so the next person sees where the time goes.
TEST_WORKERS ?= 2
test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/mypy
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=10

bench: $(VENV)/.installed-core
	$(BIN)/python benchmarks/bench_models.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
