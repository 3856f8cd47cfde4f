"""The SNES callbacks of a small problem, call by call: Python around DOLFINx's C++.

Run (warm JIT cache; about 10 s)::

    .venv/bin/python benchmarks/bench_callbacks.py [--repeat 2000]

For the work-precision benchmark's elastica (planar "half-angle", P2 x 4), its 45-degree
bend (3D, P2 x 8) and the report's two-beam chain (3D, blocks), the solver is set up and
solved once, and then at the converged state, per call (the best of five means of
``--repeat`` calls): the residual callback (``SNES.computeFunction``), the Newton-matrix
callback (``SNES.computeJacobian``), and for one form what DOLFINx's C++ does in them,
the packing of the data and the assembly (``dolfinx.cpp.fem``), into a vector and into the
Newton matrix. What a callback takes beyond that is its Python: the assignment of the
iterate, the Dirichlet rows, the half-angle map and the "mip" predictor.

Only the solver's public objects are used, so an older checkout runs it too (``git
worktree add /tmp/base REV``, then ``PYTHONPATH=/tmp/base .venv/bin/python
benchmarks/bench_callbacks.py``): the "before" columns of ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import machine, print_report  # noqa: E402


def per_call(f: Callable[[], Any], repeat: int) -> float:
    """The best of five means of ``repeat`` calls of ``f``, in microseconds."""
    f()
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            f()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return 1e6 * best


def measure(name: str, scene: Any, repeat: int) -> list[Any]:
    """One row: the callbacks' and the C++ calls' times at the converged state."""
    from mpi4py import MPI

    import numpy as np
    from dolfinx import cpp as _cpp

    from fenicsbeam.solver import Solver, discretise

    Solver(discretise(scene, MPI.COMM_SELF)).solve()  # (the recipe, the first uses)
    solver = Solver(discretise(scene, MPI.COMM_SELF))
    report = solver.solve()
    assert report.converged, report.message
    snes, x, b, A = solver.snes, solver._nlp.x, solver._nlp.b, solver._nlp.A
    residual = per_call(lambda: snes.computeFunction(x, b), repeat)
    matrix = per_call(lambda: snes.computeJacobian(x, A, A), repeat)
    F, J = solver.F, solver.J
    blocked = isinstance(F, list)  # (a chain: its first group's forms and block)
    f = (F[0] if blocked else F)._cpp_object
    a = (J[0][0] if blocked else J)._cpp_object
    V = (F[0] if blocked else F).function_spaces[0]
    imap = V.dofmap.index_map
    values = np.zeros((imap.size_local + imap.num_ghosts) * V.dofmap.index_map_bs)
    bcs = [bc._cpp_object for bc in solver.problem.bcs]

    def vector() -> None:
        packed = _cpp.fem.pack_constants(f), _cpp.fem.pack_coefficients(f)
        values[:] = 0.0
        _cpp.fem.assemble_vector(values, f, *packed)

    def newton_matrix() -> None:
        packed = _cpp.fem.pack_constants(a), _cpp.fem.pack_coefficients(a)
        A.zeroEntries()
        if blocked:
            rows, cols = solver._callbacks._is0[0], solver._callbacks._is1[0]
            block = A.getLocalSubMatrix(rows, cols)
            _cpp.fem.petsc.assemble_matrix(block, a, *packed, bcs, True)
            A.restoreLocalSubMatrix(rows, cols, block)
        else:
            _cpp.fem.petsc.assemble_matrix(A, a, *packed, bcs)
        A.assemble()

    cxx_vector = per_call(vector, repeat)
    cxx_matrix = per_call(newton_matrix, repeat)
    snes.computeJacobian(x, A, A)  # (the matrix as the solver leaves it)
    unknowns = b.getSize()
    return [
        name, unknowns, f"{residual:.0f}", f"{cxx_vector:.0f}", f"{matrix:.0f}",
        f"{cxx_matrix:.0f}", f"{residual + matrix:.0f}",
    ]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000, help="calls per mean (2000)")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE.parent / "tests" / "verification"))
    from bench_work_precision import scene

    cases = {
        "elastica, planar half-angle, P2 x 4": scene("elastica", 2, 4),
        "45° bend, 3D, P2 x 8": scene("bend45", 2, 8),
        "report chain, 3D blocks, P2 x 4": scene("chain", 2, 4),
    }
    rows = [measure(name, s, args.repeat) for name, s in cases.items()]
    headers = [
        "scene", "unknowns", "residual callback µs", "its C++ (pack + assemble) µs",
        "Newton-matrix callback µs", "its C++ µs", "both callbacks µs",
    ]  # fmt: skip
    note = (
        f"{machine()}; best of five means of {args.repeat} calls at the converged state "
        "(a chain's C++ columns: its first group's block only)"
    )
    print_report("SNES callbacks", "benchmarks/bench_callbacks.py", note, headers, rows)


if __name__ == "__main__":
    main()
