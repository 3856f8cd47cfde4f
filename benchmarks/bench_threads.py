"""Threads in the C loops of a long beam: the cells' loop and the band's LU, by size.

Run (warm JIT cache; about 1 min)::

    .venv/bin/python benchmarks/bench_threads.py [N ...] [--repeat 50]

For a clamped 3D beam of N P1 elements (the beam of ``bench_newton.py``, "mip" tangent),
at its Newton matrix of the full load, best of ``--repeat`` calls each:

* the cells' loop (``fenicsbeam/cells.py``): the residual (``CellAssembly.vector``) and the
  Newton matrix (``CellAssembly.matrix``) on 1 and 2 threads, every integral shared
  between them (``THREAD_CELLS`` set to 1 here, so the table shows where a thread pays);
* the band's LU (``fenicsbeam/band.c`` called as ``BandLU`` calls it): the factorisation
  and one pair of triangular solves of the same matrix, one-ended on one thread, then
  both ends at once (the split ``BandLU`` takes) on one thread and on two.

The defaults ``THREAD_CELLS`` and ``THREAD_ROWS`` come from this table. The loops' vectors
and matrices are checked to be equal on both thread counts (to the bit); the table gives
each LU's solution's relative residual |b - A x| / |b| (max norms; the solutions differ by
what the matrix's condition makes of round-off, up to 1e-6 of their size at 10 000
elements). A markdown table goes to stdout.
"""

from __future__ import annotations

import argparse
import ctypes

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
from bench_newton import beam, timed

import fenicsbeam  # noqa: F401
from fenicsbeam import band, cells, clib
from fenicsbeam.problem import BeamProblem
from fenicsbeam.solver import Solver, cache_dir


def loops(solver: Solver, repeat: int) -> list[float]:
    """The residual's and the matrix's loop on 1 and 2 threads: [v1, v2, m1, m2] ms."""
    problem, x, A = solver.problem, solver._nlp.x, solver._nlp.A
    cells.THREAD_CELLS = {1: 1, 2: 1}
    times, results = [], []
    for form, is_matrix in ((solver.F, False), (solver.J, True)):
        for threads in (1, 2):
            loop = cells.CellAssembly.of(form, min_cells=1, threads=threads)
            assert loop is not None
            if is_matrix:
                times.append(timed(lambda: loop.matrix(A, problem.bcs), repeat))  # noqa: B023
                results.append(A.getValuesCSR()[2].copy())
            else:
                b = x.duplicate()
                times.append(timed(lambda: loop.vector(b), repeat))  # noqa: B023
                results.append(b.array.copy())
    assert np.array_equal(results[0], results[1]) and np.array_equal(results[2], results[3])
    return times


def lus(A: PETSc.Mat, repeat: int) -> list[float]:
    """The band's factorisation and solves: one end, both ends on 1 and on 2 threads (ms)."""
    ia, ja = (np.ascontiguousarray(v, dtype=np.int32) for v in A.getRowIJ(compressed=True))
    n, bs, w = len(ia) - 1, A.getBlockSize(), band.bandwidth(ia, ja)
    lib = band.library(cache_dir(), bs)
    F = np.empty(n * (2 * w + 1) * bs * bs)
    pivots = np.empty(n * bs, np.int32)
    nonzero = np.ones(n * (2 * w + 1), np.uint8)
    rhs = np.random.default_rng(0).uniform(-1, 1, n * bs)
    x = np.empty_like(rhs)
    values = ctypes.c_void_p()
    petsc, mat = clib.petsc(), ctypes.c_void_p(A.handle)
    clib.check(petsc.MatSeqBAIJGetArray(mat, ctypes.byref(values)), "MatSeqBAIJGetArray")
    times, solutions = [], []
    try:
        for split, threads in ((n, 1), ((n - w) // 2, 1), ((n - w) // 2, 2)):
            shape = (n, w, split, threads)

            def factor() -> None:
                code = lib.band_factor(*shape, None, None, ia.ctypes.data, ja.ctypes.data,  # noqa: B023
                                       values, F.ctypes.data, pivots.ctypes.data,
                                       nonzero.ctypes.data)  # fmt: skip
                assert code == 0

            def solve() -> None:
                lib.band_solve(*shape, None, F.ctypes.data, pivots.ctypes.data,  # noqa: B023
                               nonzero.ctypes.data, rhs.ctypes.data, x.ctypes.data,
                               None)  # fmt: skip

            times += [timed(factor, repeat), timed(solve, repeat)]
            solutions.append(x.copy())
    finally:
        restore = petsc.MatSeqBAIJRestoreArray(mat, ctypes.byref(values))
        clib.check(restore, "MatSeqBAIJRestoreArray")
    return times + [residual(A, rhs, s) for s in solutions]


def residual(A: PETSc.Mat, rhs: np.ndarray, x: np.ndarray) -> float:
    """The relative residual |rhs - A x| / |rhs| (max norms) of a solution."""
    y = A.createVecLeft()
    A.mult(PETSc.Vec().createWithArray(x), y)
    return float(np.abs(rhs - y.array).max() / np.abs(rhs).max())


def main(sizes: list[int], repeat: int) -> None:
    """One row per size (see the module)."""
    header = (
        "| elements | block rows | residual, 1 / 2 threads | matrix, 1 / 2 threads | LU one end | "
        "LU both ends, 1 / 2 threads | solves one end | solves both ends, 1 / 2 threads | "
        "relative residuals: one end / both ends, 1 / 2 threads |"
    )
    print(f"`benchmarks/bench_threads.py`, ms, best of {repeat}:\n")
    print(header)
    print("| --- " * header.count("|", 1) + "|")
    for n in sizes:
        solver = Solver(BeamProblem(beam(n, "band"), MPI.COMM_SELF))
        solver.problem.set_load_factor(1.0)
        x, A = solver._nlp.x, solver._nlp.A
        solver.snes.computeJacobian(x, A)
        v1, v2, m1, m2 = loops(solver, repeat)
        f1, s1, f2, s2, f3, s3, *residuals = lus(A, repeat)
        print(
            f"| {n} | {A.getSize()[0] // A.getBlockSize()} | {v1:.3f} / {v2:.3f} | "
            f"{m1:.3f} / {m2:.3f} | {f1:.3f} | {f2:.3f} / {f3:.3f} | {s1:.3f} | "
            f"{s2:.3f} / {s3:.3f} | {' / '.join(f'{r:.1e}' for r in residuals)} |"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("elements", nargs="*", type=int,
                        default=[100, 300, 600, 1000, 2000, 3000, 5000, 10000])  # fmt: skip
    parser.add_argument("--repeat", type=int, default=50)
    args = parser.parse_args()
    main(args.elements, args.repeat)
