# fenicsbeam on Debian's own FEniCSx stack: DOLFINx 0.11 (python3-dolfinx-real), PETSc with
# MUMPS, OpenMPI, Python 3.14. Debian sid is the release that carries DOLFINx 0.11.
#
#   docker build -t fenicsbeam .
#   docker run --rm -v "$PWD/output:/opt/fenicsbeam/output" fenicsbeam      # the main demo
#   docker run --rm fenicsbeam mpiexec -n 2 python3 demos/demo_bend45.py
#   docker run --rm fenicsbeam python3 -m pytest -q tests/test_demos.py
#
# `make docker-check` replays these steps in a debootstrap chroot (docker/check-recipe.py):
# no Docker engine is needed to test this file.
FROM debian:sid

# DOLFINx and its Python stack; gcc and python3-dev compile the forms (FFCx's JIT, through
# cffi); setuptools and pip install fenicsbeam offline.
RUN export DEBIAN_FRONTEND=noninteractive \
 && apt-get update \
 && apt-get install -y --no-install-recommends \
        python3-dolfinx-real \
        python3-matplotlib \
        python3-pytest \
        python3-setuptools \
        python3-pip \
        openmpi-bin \
        gcc \
        python3-dev \
 && rm -rf /var/lib/apt/lists/*

# OpenMPI as root in a container; `mpiexec -n N` for any N, not only up to the core count
# (OpenMPI 6's launcher, PRRTE, refuses more ranks than cores by default); no cross-memory
# attach (process_vm_readv, which container runtimes may forbid: open-mpi/ompi#4948), ranks
# share memory by copy. One thread per rank; pictures without a display; the JIT cache is
# built into the image (world-writable, for `docker run --user`).
ENV OMPI_ALLOW_RUN_AS_ROOT=1 \
    OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    PRTE_MCA_mapby=:oversubscribe \
    OMPI_MCA_smsc=^cma \
    OMP_NUM_THREADS=1 \
    MPLBACKEND=Agg \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore \
    FENICSBEAM_HOME=/opt/fenicsbeam \
    FENICSBEAM_CACHE_DIR=/var/cache/fenicsbeam

COPY . /opt/fenicsbeam
WORKDIR /opt/fenicsbeam

# Debian provides DOLFINx and numpy: --no-deps keeps pip from resolving the wheel pins of
# pyproject.toml, --no-build-isolation uses Debian's setuptools (no download). Then every
# demo runs once: it checks the install and compiles the demos' forms into the image's JIT
# cache, so that no demo (nor a scene of the same kinds) compiles in a container.
RUN pip install --no-deps --no-build-isolation --break-system-packages -e . \
 && for demo in demos/demo_*.py; do python3 "$demo" || exit 1; done \
 && rm -rf output \
 && chmod -R a+rwX "$FENICSBEAM_CACHE_DIR"

CMD ["python3", "demos/demo_report_chain.py"]
