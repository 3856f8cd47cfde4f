"""Cost of one Newton iteration on a single beam of N P1 elements, split by phase.

Run: ``.venv/bin/python benchmarks/bench_newton.py [N ...] [--degree P]`` (default 1000
10000, P1). Residual and Jacobian assembly, LU factorisation (numeric, the symbolic one
reused) and the triangular solves (FGMRES on the LU-preconditioned system for the block
LUs), for the band's block LU (``fenicsbeam/band.py``) with the "mip" and the exact tangent,
PETSc's block LU (both on BAIJ) and MUMPS (best of 9 repetitions, warm JIT cache).
"""

import argparse
import math
import time

from mpi4py import MPI

import numpy as np

import fenicsbeam  # noqa: F401
from fenicsbeam.problem import BeamProblem
from fenicsbeam.scene import Beam, Load, Scene, Section, SolverOptions, Support
from fenicsbeam.solver import Solver


def beam(n: int, linear_solver: str, tangent: str = "mip", degree: int = 1) -> Scene:
    section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=1.0, EI1=1.0, EI2=1.0)
    return Scene(
        beams=(Beam("b", n, (0.0, 0, 0), section, end=(1.0, 0, 0)),),
        supports=(Support("b", "start", "clamp"),),
        loads=(Load("b", "end", force=(0, 2.0, 0.3)),),
        solver=SolverOptions(degree=degree, steps=1, linear_solver=linear_solver, tangent=tangent),  # type: ignore[arg-type]
    )


def timed(f, repeat: int = 9) -> float:
    """Best wall time of ``repeat`` calls, in ms (the least disturbed by other processes)."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def main(sizes: list[int], degree: int = 1) -> None:
    print(
        f"{'degree':>6} {'elements':>8} {'unknowns':>8} {'LU':>6} {'tangent':>7} "
        f"{'residual ms':>11} {'jacobian ms':>11} {'factor ms':>9} {'solve ms':>8} {'total ms':>8}"
    )
    for n in sizes:
        for lu, tangent in (("band", "mip"), ("band", "exact"), ("petsc", "mip"), ("mumps", "mip")):
            problem = BeamProblem(beam(n, lu, tangent, degree), MPI.COMM_SELF)
            solver = Solver(problem)
            problem.set_load_factor(1.0)
            nlp, snes = solver._nlp, solver.snes
            x, b, A = nlp.x, nlp.b, nlp.A
            ksp = snes.getKSP()
            ksp.setOperators(A)
            snes.computeJacobian(x, A)
            ksp.setUp()  # symbolic factorisation, once
            y = x.duplicate()
            t_res = timed(lambda: snes.computeFunction(x, b))  # noqa: B023
            t_jac = timed(lambda: snes.computeJacobian(x, A))  # noqa: B023

            def factor() -> None:
                A.assemble()  # noqa: B023  (operator changed: numeric factorisation only)
                ksp.setOperators(A)  # noqa: B023
                ksp.setUp()  # noqa: B023

            t_fac = timed(factor)
            t_sol = timed(lambda: ksp.solve(b, y))  # noqa: B023
            size = x.getSize()
            print(
                f"{degree:>6} {n:>8} {size:>8} {lu:>6} {tangent:>7} {t_res:>11.2f} {t_jac:>11.2f} "
                f"{t_fac:>9.2f} {t_sol:>8.2f} {t_res + t_jac + t_fac + t_sol:>8.2f}"
            )
            assert np.isfinite(y.norm())


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("elements", nargs="*", type=int, default=[1000, 10000])
    parser.add_argument("--degree", type=int, default=1, choices=(1, 2, 3))
    args = parser.parse_args()
    main(args.elements, args.degree)
