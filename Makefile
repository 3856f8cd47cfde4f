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

benchmarks: $(STAMP)  # tables on stdout and in output/benchmarks/*.md, plots there too
	$(PY) benchmarks/bench_work_precision.py --peers
	$(PY) benchmarks/bench_chain.py

# Peer solvers (benchmarks/peers/): Exudyn and OpenSees, pinned, each in its own venv, then
# their table on the benchmark cases (PEER_ARGS, e.g. "--cases bend45 --elements 16 64").
.PHONY: peers
peers: $(STAMP)
	@test -x .venv-exudyn/bin/python || "$$(.ci/find-python)" -m venv .venv-exudyn
	.venv-exudyn/bin/python -m pip install --quiet exudyn==1.13.6 numpy==2.5.5
	@test -x .venv-opensees/bin/python || "$$(.ci/find-python)" -m venv .venv-opensees
	.venv-opensees/bin/python -m pip install --quiet openseespy==3.8.0.0 openseespylinux==3.8.0.0
	$(PY) benchmarks/peers/run.py $(PEER_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info

# The Docker image's recipe, checked without a Docker engine (root; debootstrap): the
# Dockerfile's steps replayed in a Debian chroot, then its CMD and these checks in it.
# The apt option is this machine's (its sid mirror's Valid-Until has expired), not the image's.
.PHONY: docker-check
docker-check:
	nice python3 docker/check-recipe.py --apt-option Acquire::Check-Valid-Until=false \
	  --check "python3 -m pytest -q -p no:cacheprovider tests/test_demos.py tests/unit/test_signature.py tests/unit/test_jit_index.py tests/unit/test_band.py tests/verification/test_linear_solvers.py" \
	  --check "fenicsbeam solve meshes/report_chain.toml --json /tmp/chain.json" \
	  --check "mpiexec -n 2 fenicsbeam solve meshes/report_chain.toml --quiet" \
	  --check "cd /tmp && fenicsbeam demo bend45 && test -s output/bend45.png"
