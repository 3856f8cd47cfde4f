# fenicsbeam: `make demo` sets up .venv and runs the main demo; `make test` runs the checks.
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
MPIEXEC := $(VENV)/bin/mpiexec
export FENICSBEAM_CACHE_DIR ?= $(HOME)/.cache/fenicsbeam
export OMP_NUM_THREADS ?= 1

.PHONY: setup demo test lint unit mpi benchmarks clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || "$$(.ci/find-python)" -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=25.1"
	$(PY) -m pip install --quiet -e . --group dev
	@touch $@

demo: $(STAMP)
	$(PY) demos/demo_report_chain.py

lint: $(STAMP)
	$(VENV)/bin/ruff check fenicsbeam tests demos benchmarks meshes
	$(VENV)/bin/mypy

unit: $(STAMP)
	$(PY) -m pytest -q tests

mpi: $(STAMP)
	$(MPIEXEC) -n 2 $(PY) -m mpi4py -m pytest -q -m mpi tests

test: lint unit mpi

benchmarks: $(STAMP)
	$(PY) benchmarks/bench_bend45.py

clean:
	rm -rf $(VENV) build *.egg-info
