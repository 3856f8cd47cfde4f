"""fenicsbeam's own C libraries: compiled once into a folder, loaded.

``band.c``, ``cells.c`` and the generated wrappers of :mod:`fenicsbeam.nodal`: plain C17
and POSIX threads with no Python or PETSc headers, loaded with :mod:`ctypes`; PETSc's
functions are called through petsc4py's extension module (:func:`petsc`). The threads they
may use: :func:`thread_count`.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shlex
import subprocess
import sysconfig
import tempfile
from collections.abc import Sequence
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

__all__ = ["FLAGS", "build", "build_code", "check", "petsc", "thread_count"]

#: The C compiler's flags (with the source's own ``-D`` definitions).
FLAGS = ("-O3", "-fno-math-errno", "-std=c17", "-fPIC", "-shared", "-pthread")


def build(source: Path, folder: Path, name: str, defines: Sequence[str] = ()) -> Path:
    """The shared library of ``source`` in ``folder``, compiled there first if it is not.

    Its file is ``lib{name}_{hash}.so``, the hash of the source, the compiler and its flags;
    ``defines`` are ``-D`` definitions (``name`` must tell them apart). It is compiled to a
    temporary name and renamed, so that processes compiling at once (``pytest`` workers,
    several runs) never load a half-written file.

    Raises:
        RuntimeError: the compiler failed (with its command and its message).
    """
    return _build(source.read_bytes(), source, folder, name, defines)


def build_code(code: str, folder: Path, name: str) -> Path:
    """:func:`build` of C source text (generated code), written beside its library first."""
    return _build(code.encode(), None, folder, name, ())


def _build(
    code: bytes, source: Path | None, folder: Path, name: str, defines: Sequence[str]
) -> Path:
    compiler = shlex.split(sysconfig.get_config_var("CC") or "cc")
    digest = hashlib.sha256(code + repr((compiler, FLAGS)).encode()).hexdigest()[:16]
    target = folder / f"lib{name}_{digest}.so"
    if not target.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            built = Path(tmp) / target.name
            if source is None:
                source = built.with_suffix(".c")
                source.write_bytes(code)
            flags = [f"-D{d}" for d in defines]
            command = [*compiler, *FLAGS, *flags, str(source), "-o", str(built)]
            done = subprocess.run([*command, "-lm"], capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"{shlex.join(command)} failed:\n{done.stderr}")
            os.replace(built, target)
    return target


@functools.cache
def petsc() -> ctypes.CDLL:
    """PETSc's library, through petsc4py's extension module (which links it).

    Its functions are called with ``c_void_p`` handles and ``byref`` pointers: a call costs
    far less than petsc4py's ``getArray`` and numpy's ``ctypes.data``.
    """
    return ctypes.CDLL(PETSc.__file__)


def check(error: int, name: str) -> None:
    """Raise if a PETSc function returned an error code."""
    if error:
        raise RuntimeError(f"PETSc's {name} failed (error {error})")


#: Where Linux's control groups give a CPU quota: v2's ``cpu.max`` ("max" or "quota
#: period"), v1's quota and period (a quota of -1: none).
CGROUP_FILES = (
    Path("/sys/fs/cgroup/cpu.max"),
    Path("/sys/fs/cgroup/cpu/cpu.cfs_quota_us"),
    Path("/sys/fs/cgroup/cpu/cpu.cfs_period_us"),
)


@functools.cache
def _cpu_quota() -> int | None:
    """The CPUs a control group's quota allows (rounded up), ``None`` without a quota.

    A container's ``docker run --cpus=N`` sets one; ``os.sched_getaffinity`` still counts
    every core of the host. Read once per process.
    """
    v2, quota_v1, period_v1 = CGROUP_FILES
    try:
        if v2.exists():
            quota, period = v2.read_text().split()[:2]
        elif quota_v1.exists() and period_v1.exists():
            quota, period = quota_v1.read_text().strip(), period_v1.read_text().strip()
        else:
            return None
        if quota in ("max", "-1"):
            return None
        return max(1, -(-int(quota) // int(period)))
    except (OSError, ValueError):
        return None


def thread_count() -> int:
    """How many threads the C loops may use (1: none): the cells' and the band's.

    ``$FENICSBEAM_THREADS`` (a whole number from 1), or, without it, the cores this process
    may run on (``os.sched_getaffinity``, else ``os.cpu_count()``; no more than a control
    group's CPU quota allows, as in a container run with ``--cpus``) shared among MPI's
    processes: all of them for one process, one each for ``mpiexec -n 2`` on 2 cores.
    """
    value = os.environ.get("FENICSBEAM_THREADS")
    if value is None:
        affinity = getattr(os, "sched_getaffinity", None)
        cores = len(affinity(0)) if affinity is not None else os.cpu_count() or 1
        quota = _cpu_quota()
        if quota is not None:
            cores = min(cores, quota)
        return max(1, cores // MPI.COMM_WORLD.size)
    try:
        count = int(value)
    except ValueError:
        count = 0
    if count < 1:
        raise ValueError(
            f"FENICSBEAM_THREADS must be a whole number of threads from 1, not {value!r}"
        )
    return count
