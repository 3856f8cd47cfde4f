"""The demos' scenes: warm set-up and solve, with the solver's factorisation and with LU.

Run (warm JIT cache; about 1 min on a 2-core machine)::

    .venv/bin/python benchmarks/bench_scenes.py [SCENE.toml ...] [--repeat 5] [--ranks 1]

For each scene of ``meshes/`` (or those given), in its own process (under
``.venv/bin/mpiexec -n R`` with ``--ranks R``), best of ``--repeat`` set-ups
(``discretise`` + ``Solver``; the first through UFL, the later ones from its recipe,
``fenicsbeam.recipe``) and solves: the Newton iterations (+ those of failed
attempts), the time per iteration,
the factorisation the solver chose (``Solver.symmetric``: MUMPS' LDL^T for a symmetric
Newton matrix in blocks; LU otherwise; the band's block LU for one group) and the same solve
with ``pc_type = lu`` forced, which shows what LDL^T gains where it is taken. A markdown
table goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_chain import MPIEXEC  # noqa: E402
from common import ROOT, machine, print_report, run_json  # noqa: E402


def run(path: str, lu: bool, repeat: int) -> dict[str, Any]:
    """Best of ``repeat`` set-ups and solves of the scene at ``path`` (collective)."""
    from mpi4py import MPI

    import fenicsbeam
    from fenicsbeam.solver import Solver, discretise

    comm = MPI.COMM_WORLD
    scene = fenicsbeam.load_scene(Path(path), comm=comm)
    options = {"pc_type": "lu"} if lu else None
    setup, solve = float("inf"), float("inf")
    for _ in range(repeat):
        comm.Barrier()
        t0 = time.perf_counter()
        solver = Solver(discretise(scene, comm), petsc_options=options)
        comm.Barrier()
        t1 = time.perf_counter()
        report = solver.solve()
        comm.Barrier()
        t2 = time.perf_counter()
        if not report.converged:
            raise RuntimeError(f"{path}: {report.message}")
        setup, solve = min(setup, t1 - t0), min(solve, t2 - t1)
    pc = solver.snes.getKSP().getPC()
    kind = "LDL^T" if pc.getType() == "cholesky" else "LU"
    package = "band" if pc.getType() == "python" else pc.getFactorSolverType()
    return {
        "setup": comm.allreduce(setup, op=MPI.MAX),
        "solve": comm.allreduce(solve, op=MPI.MAX),
        "iterations": report.newton_iterations,
        "failed": report.failed_iterations,
        "factorisation": f"{package} {kind}",
        "symmetric": solver.symmetric,
    }


def _its(result: dict[str, Any]) -> str:
    """Newton iterations, with those of failed attempts (cut steps) in brackets."""
    failed = result.get("failed", 0)
    return f"{result['iterations']}" + (f" (+{failed})" if failed else "")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", help="scene files (all of meshes/*.toml)")
    parser.add_argument("--repeat", type=int, default=5, help="best of this many runs (5)")
    parser.add_argument("--ranks", type=int, default=1, help="MPI ranks (1)")
    parser.add_argument("--worker", nargs=2, metavar=("SCENE", "LU"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        result = run(args.worker[0], args.worker[1] == "lu", args.repeat)
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(result))
        return
    meshes = sorted((ROOT / "meshes").glob("*.toml"))
    scenes = args.scenes or [str(p.relative_to(ROOT)) for p in meshes]
    t0 = time.perf_counter()
    rows = []
    for path in scenes:
        results = {}
        for mode in ("default", "lu"):
            cmd = [sys.executable, __file__, "--worker", path, mode, "--repeat", str(args.repeat)]
            if args.ranks > 1:
                cmd = [str(MPIEXEC), "-n", str(args.ranks), *cmd]
            results[mode] = run_json(cmd, timeout=1800)
        r, lu = results["default"], results["lu"]
        print(f"  {path}: {r['solve'] * 1e3:.1f} ms ({r['factorisation']})", file=sys.stderr)
        rows.append(
            [
                Path(path).stem, r["factorisation"], f"{1e3 * r['setup']:.0f}",
                f"{1e3 * r['solve']:.1f}", _its(r),
                f"{1e3 * r['solve'] / r['iterations']:.2f}",
                f"{1e3 * lu['solve']:.1f}", _its(lu),
            ]
        )  # fmt: skip
    command = " ".join([".venv/bin/python", "benchmarks/bench_scenes.py", *sys.argv[1:]])
    headers = [
        "scene", "factorisation", "warm set-up ms", "solve ms", "Newton its", "ms/it",
        "solve with LU ms", "Newton its with LU",
    ]  # fmt: skip
    note = (
        f"best of {args.repeat} set-ups and solves per row and mode, each in its own process; "
        f"total {time.perf_counter() - t0:.0f} s"
    )
    heading = f"The demos' scenes ({machine()}, {args.ranks} rank(s))"
    print_report(heading, command, note, headers, rows)


if __name__ == "__main__":
    main()
