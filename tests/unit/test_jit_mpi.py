"""The JIT on every rank: rank 0 compiles, the others load; a warm cache loads at once."""

import os
from pathlib import Path

from mpi4py import MPI

import numpy as np
import pytest

import fenicsbeam.jit
from fenicsbeam.scene import parse_scene
from fenicsbeam.solver import solve


def _scene(length: float):
    """Two beams on a revolute spring, clamped, a tip force out of the hinge's plane."""
    section = {"EA": 1e3, "GA": 1e3, "GJ": 1.0, "EI": 1.0}
    return parse_scene({
        "solver": {"degree": 2, "steps": 2},
        "beam": [
            {"name": "a", "elements": 3, "start": [0, 0, 0], "end": [length, 0, 0], **section},
            {"name": "b", "elements": 4, "start": [length, 0, 0], "end": [length, length, 0],
             **section},
        ],
        "joint": [{"kind": "revolute", "parent": "a", "child": "b", "axis": [0, 0, 1],
                   "stiffness": 2.0}],
        "support": [{"beam": "a", "at": "start", "kind": "clamp"}],
        "load": [{"beam": "b", "at": "end", "force": [0.5, 0, 0.05]}],
    })  # fmt: skip


def _shared(tmp_path: Path) -> Path:
    """Rank 0's folder, for every rank (each has its own ``tmp_path``)."""
    return Path(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))


@pytest.mark.mpi
@pytest.mark.parametrize("processes", [None, "2"], ids=["in-process", "forked"])
def test_cold_then_warm_cache(tmp_path, monkeypatch, processes):
    """An empty cache: rank 0 compiles while the others wait, and every rank solves. Then
    a scene of the same kinds: every rank loads the modules itself, nobody waits for rank
    0 (``_on_rank_0_first`` is not called on 2 ranks), and every rank has the same answer.
    Under ``mpiexec`` the code is generated in rank 0's process unless forked processes are
    asked for (``$FENICSBEAM_JIT_PROCESSES``)."""
    cache = _shared(tmp_path)
    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(cache))
    if processes is None:
        monkeypatch.delenv("FENICSBEAM_JIT_PROCESSES", raising=False)
        cores = os.cpu_count() or 1
        expected = cores if MPI.COMM_WORLD.size == 1 and cores > 1 else 0
        assert fenicsbeam.jit.generators() == expected
    else:
        monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", processes)
    problem, report = solve(_scene(1.0))
    assert report.converged
    assert any(p.suffix == ".so" for p in cache.rglob("*"))
    compiled = sorted(str(p) for p in cache.rglob("*"))

    def no_waiting(*args, **kwargs):
        raise AssertionError("a warm cache made the ranks wait for rank 0")

    if MPI.COMM_WORLD.size > 1:  # (serially it is the plain look-up)
        monkeypatch.setattr(fenicsbeam.jit, "_on_rank_0_first", no_waiting)
    problem, report = solve(_scene(1.5))
    assert report.converged
    assert sorted(str(p) for p in cache.rglob("*")) == compiled
    tip = problem.end_state("b", "end")[0]
    tips = MPI.COMM_WORLD.allgather(tip)
    assert all(np.array_equal(t, tips[0]) for t in tips)
    assert np.all(np.isfinite(tip)) and np.linalg.norm(tip - [1.5, 1.5, 0.0]) > 1e-3


@pytest.mark.mpi
def test_a_failed_compile_fails_on_every_rank(tmp_path, monkeypatch):
    """A C compiler that fails on rank 0: rank 0 raises its error, the others say that rank
    0 failed, and no rank hangs."""
    import sysconfig

    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(_shared(tmp_path)))
    real = sysconfig.get_config_var

    def broken(name: str):
        return "false" if name == "CC" else real(name)  # a "compiler" that always fails

    monkeypatch.setattr(fenicsbeam.jit.sysconfig, "get_config_var", broken)
    expected = "JIT: the C compiler failed" if MPI.COMM_WORLD.rank == 0 else "failed on rank 0"
    with pytest.raises(RuntimeError, match=expected):
        solve(_scene(1.3))
