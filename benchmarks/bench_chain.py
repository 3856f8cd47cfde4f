"""Long chains: N beams of 10 P1 elements joined by revolute joints, a tip force.

Run: ``.venv/bin/python benchmarks/bench_chain.py`` (serial) and
``.venv/bin/mpiexec -n 2 .venv/bin/python benchmarks/bench_chain.py`` (2 ranks).
Prints set-up (mesh, spaces, compile: warm cache after the first row), solve, Newton
iterations, time per iteration, and peak memory (rank 0).
"""

import resource
import sys
import time

from mpi4py import MPI

import fenicsbeam  # noqa: F401
from fenicsbeam.scene import Beam, Joint, Load, Scene, Section, SolverOptions, Support
from fenicsbeam.solver import solve


def chain(n: int) -> Scene:
    section = Section(EA=1e6, GA1=1e6, GA2=1e6, GJ=1e3, EI1=1e3, EI2=1e3)
    beams = tuple(Beam(f"b{i}", 10, (i, 0, 0), section, end=(i + 1, 0, 0)) for i in range(n))
    joints = tuple(
        Joint(f"j{i}", "revolute", f"b{i}", f"b{i + 1}", axis=(0, 0, 1.0), stiffness=1e3)
        for i in range(n - 1)
    )
    load = Load(f"b{n - 1}", "end", force=(0, 2.0 / n**2, 0.2 / n**2))
    return Scene(beams, (Support("b0", "start", "clamp"),), (load,), joints, SolverOptions(1, 2))


def main(sizes: list[int]) -> None:
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        print(f"ranks = {comm.size}")
        print(
            f"{'beams':>6} {'unknowns':>9} {'compile s':>9} {'setup s':>8} {'solve s':>8} "
            f"{'newton':>6} {'ms/iter':>8} {'total s':>8} {'peak MB':>8}"
        )
    for n in sizes:
        t0 = time.perf_counter()
        problem, report = solve(chain(n), comm)
        total = time.perf_counter() - t0
        size = sum(
            f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
            for f in problem.unknowns
        )
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t = report.timings
        its = report.newton_iterations + report.failed_iterations
        if comm.rank == 0:
            print(
                f"{n:>6} {size:>9} {t['compile']:>9.2f} {t['setup']:>8.2f} {t['solve']:>8.2f} "
                f"{its:>6} {1e3 * t['solve'] / its:>8.1f} {total:>8.2f} {peak:>8.0f}"
            )
        assert report.converged, report.message


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [10, 100, 1000])
