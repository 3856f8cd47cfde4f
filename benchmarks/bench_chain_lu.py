"""Linear solvers on the long chain: MUMPS' options, SuperLU_DIST, PETSc's own LU.

Run (about 2 min on a 2-core machine)::

    .venv/bin/python benchmarks/bench_chain_lu.py [N] [--ranks 1,2]

The chain of ``bench_chain.py`` (N = 1000 beams of 10 P1 elements by default) is solved once
per linear solver, each (solver, ranks) in its own process, serially or under
``.venv/bin/mpiexec -n 2``: the Newton iterations it needs, the solve's time, and per Newton
iteration (slowest rank) the factorisation, the triangular solves and the Jacobian. MUMPS'
rows also give its factorisation's flops (RINFOG(1)) and the entries of its factors
(INFOG(29)). PETSc's own LU is serial only. The solvers leave Newton's steps exact or not
(PETSc's LU does not pivot across rows, so it loses digits), which shows in the iteration
counts: the time to the answer is the solve column. The solver factorises this chain's
Newton matrix as LDL^T, for it is symmetric (dead forces, no 3D moments: ``Solver.symmetric``;
the table prints how far from symmetric it is at the answer), with AMD's ordering serially
and METIS' in parallel; each row gives its factorisation, ordering and scaling, and the
residual after the first Newton step from the straight chain (from 1e-6: how many digits
that nearly singular solve kept). A markdown table goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_chain import MPIEXEC, chain  # noqa: E402
from common import (  # noqa: E402
    event_delta,
    event_snapshot,
    load_average,
    machine,
    markdown_table,
    run_json,
    start_petsc_log,
)

_PETSC_LU = {
    "pc_factor_mat_solver_type": "petsc",
    "pc_factor_mat_ordering_type": "rcm",
    "pc_factor_nonzeros_along_diagonal": 1e-14,
}

_LU: dict[str, Any] = {"pc_type": "lu"}
_LDLT: dict[str, Any] = {"pc_type": "cholesky"}

SOLVERS: dict[str, tuple[dict[str, Any], bool]] = {
    # name: (PETSc options over the solver's, runs in parallel)
    "MUMPS LDL^T, AMD (the default serially)": ({**_LDLT, "mat_mumps_icntl_7": 0}, True),
    "MUMPS LDL^T, METIS (the default in parallel)": ({**_LDLT, "mat_mumps_icntl_7": 5}, True),
    "MUMPS LDL^T, PORD": ({**_LDLT, "mat_mumps_icntl_7": 4}, True),
    "MUMPS LU, AMD": ({**_LU, "mat_mumps_icntl_7": 0}, True),
    "MUMPS LU, METIS": ({**_LU, "mat_mumps_icntl_7": 5}, True),
    "MUMPS LU, PORD": ({**_LU, "mat_mumps_icntl_7": 4}, True),
    "MUMPS LU, AMD, no scaling": ({**_LU, "mat_mumps_icntl_7": 0, "mat_mumps_icntl_8": 0}, True),
    # (diagonal scaling: a tenth of the default's cost, but Lee's frame's arc length then
    # fails a factorisation on 2 ranks: demos/demo_lee_frame.py)
    "MUMPS LU, AMD, diagonal scaling": (
        {**_LU, "mat_mumps_icntl_7": 0, "mat_mumps_icntl_8": 1},
        True,
    ),
    "MUMPS LU, AMD, ICNTL(13) = 1": (
        {**_LU, "mat_mumps_icntl_7": 0, "mat_mumps_icntl_13": 1},
        True,
    ),
    "SuperLU_DIST": ({**_LU, "pc_factor_mat_solver_type": "superlu_dist"}, True),
    "PETSc LU, RCM": ({**_LU, **_PETSC_LU}, False),
    "PETSc LU, RCM, in FGMRES": (
        {
            **_LU, **_PETSC_LU,
            "ksp_type": "fgmres", "ksp_rtol": 1e-6, "ksp_atol": 0.0, "ksp_max_it": 10,
        },
        False,
    ),  # fmt: skip
}


def run(n: int, name: str) -> dict[str, Any]:
    """Solve the N-beam chain with the linear solver ``name`` on COMM_WORLD (collective)."""
    from mpi4py import MPI

    import fenicsbeam  # noqa: F401
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.solver import Solver

    comm = MPI.COMM_WORLD
    start_petsc_log()
    options, _ = SOLVERS[name]
    solver = Solver(BeamProblem(chain(n), comm), petsc_options=options)
    comm.Barrier()
    solver.snes.setConvergenceHistory(length=10_000, reset=False)  # (every Newton solve)
    before = event_snapshot()
    t0 = time.perf_counter()
    report = solver.solve()
    comm.Barrier()
    seconds = time.perf_counter() - t0
    events = event_delta(before, event_snapshot())
    history, _ = solver.snes.getConvergenceHistory()
    factors = {"mflop": float("nan"), "entries": float("nan")}
    if options.get("pc_factor_mat_solver_type", "mumps") == "mumps":
        factor: Any = solver.snes.getKSP().getPC().getFactorMatrix()
        factors = {"mflop": factor.getMumpsRinfog(1) / 1e6, "entries": factor.getMumpsInfog(29)}
        del factor
    asymmetry = float("nan")
    if name == next(iter(SOLVERS)):  # the Newton matrix at the answer: how far from symmetric
        from petsc4py import PETSc

        A = solver._nlp.A
        solver.snes.computeJacobian(solver._nlp.x, A, A)
        D = A.transpose(PETSc.Mat())
        D.axpy(-1.0, A)
        asymmetry = D.norm(PETSc.NormType.FROBENIUS) / A.norm(PETSc.NormType.FROBENIUS)
        D.destroy()
    its = max(events["SNESJacobianEval"]["count"], 1)
    per = {k: comm.allreduce(v["time"], op=MPI.MAX) * 1e3 / its for k, v in events.items()}
    return {
        "solver": name,
        "ranks": comm.size,
        "converged": report.converged,
        "iterations": report.newton_iterations,
        "solve": comm.allreduce(seconds, op=MPI.MAX),
        "factor": per["PCSetUp"],
        "triangular": per["KSPSolve"],
        "jacobian": per["SNESJacobianEval"],
        "asymmetry": asymmetry,
        # the residual after the first Newton step from the straight chain (from 1e-6)
        "first": float(history[1]) if len(history) > 1 else float("nan"),
        **factors,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("beams", nargs="?", type=int, default=1000, help="beams (1000)")
    parser.add_argument("--ranks", default="1,2", help="comma-separated rank counts (1,2)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        result = run(args.beams, args.worker)
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(result))
        return
    if int(os.environ.get("PMI_SIZE", "1")) > 1:
        raise SystemExit("run it serially: it launches mpiexec itself")
    t0 = time.perf_counter()
    rows = []
    asymmetry = float("nan")
    for ranks in [int(r) for r in args.ranks.split(",")]:
        for name, (_, parallel) in SOLVERS.items():
            if ranks > 1 and not parallel:
                continue
            cmd = [sys.executable, __file__, str(args.beams), "--worker", name]
            if ranks > 1:
                cmd = [str(MPIEXEC), "-n", str(ranks), *cmd]
            r = run_json(cmd, timeout=3600)
            if ranks == 1 and name == next(iter(SOLVERS)):
                asymmetry = r["asymmetry"]
            print(f"  {name} on {ranks} rank(s): {r['solve']:.2f} s", file=sys.stderr)
            rows.append(
                [
                    ranks, name, r["iterations"] if r["converged"] else "failed",
                    f"{r['solve']:.2f}", f"{r['factor']:.1f}", f"{r['triangular']:.1f}",
                    f"{r['jacobian']:.1f}", f"{r['mflop']:.0f}", f"{r['entries'] / 1e6:.2f}",
                    f"{r['first']:.1e}",
                ]
            )  # fmt: skip
    command = " ".join([".venv/bin/python", "benchmarks/bench_chain_lu.py", *sys.argv[1:]])
    headers = [
        "ranks", "linear solver", "Newton its", "solve s", "factorisation ms/it",
        "triangular solves ms/it", "Jacobian ms/it", "MFlop", "factor entries (millions)",
        "residual after the first step",
    ]  # fmt: skip
    print(
        f"## Linear solvers on the {args.beams}-beam chain ({machine()})\n\n`{command}`: one "
        f"run per row, each in its own process; per-iteration times of the slowest rank; total "
        f"{time.perf_counter() - t0:.0f} s; {load_average()}.\n"
    )
    print(markdown_table(headers, rows))
    print(f"\n|A - A^T| / |A| of the Newton matrix at the answer (Frobenius): {asymmetry:.1e}")


if __name__ == "__main__":
    main()
