"""Long chains: N beams of 10 P1 elements joined by revolute joints with springs, a tip force.

Run (about 3 min on a 2-core machine; ``--quick``: 10 and 100 beams, best of 1)::

    .venv/bin/python benchmarks/bench_chain.py [N ...] [--ranks 1,2] [--repeat 3] [--quick]
        [--load 1] [--option KEY=VALUE ...]

``--load`` scales the tip force (1: the tip turns by 2e-3 rad; 500: by 45 degrees),
``--option`` sets a PETSc option of the solver (``mat_mumps_icntl_7=0``: AMD's ordering on 2
ranks too). ``--worker N`` runs one chain in this process and prints its JSON (with
``--option snes_monitor=``, the residual at every Newton iteration).

Each (N, ranks) runs in its own process, serially or under ``.venv/bin/mpiexec -n 2``, best of
``--repeat`` set-ups and solves: set-up (``discretise``, as ``solve`` does: the planar check,
mesh, spaces, forms from the warm JIT cache, SNES; the first run's through UFL, the later
runs' from its recipe, ``fenicsbeam.recipe``), solve, Newton iterations, time per
iteration and inside it (PETSc events, slowest rank) residual and Jacobian assembly, LU
factorisation and triangular solves, the Newton matrix's stored entries and MUMPS'
factorisation flops (RINFOG(1)), and the peak memory of each rank.
The growth exponents are the log-log slopes against N; the raw numbers, each run's tip
position included, go to ``output/benchmarks/chain.json``. Tables (markdown) go to stdout, the
plot to ``output/benchmarks/chain.png``.

Launched under ``mpiexec`` itself (``mpiexec -n 2 .venv/bin/python benchmarks/bench_chain.py
10 100``), it runs the sizes in that one process and prints the same table for that rank
count (there the memory columns of a row include the rows before it: peaks only grow).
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
from common import (  # noqa: E402
    OUTPUT,
    ROOT,
    event_delta,
    event_snapshot,
    fit_exponent,
    load_average,
    machine,
    markdown_table,
    peak_rss_mb,
    run_json,
    start_petsc_log,
)

MPIEXEC = ROOT / ".venv" / "bin" / "mpiexec"


def chain(n: int, load: float = 1.0) -> Any:
    """N unit beams along x, 10 P1 elements each, revolute joints about z with springs.

    Clamped at the first beam's start; the force ``load`` (0, 2, 0.2) / N^2 at the last
    beam's end bends the chain in and out of the hinges' plane by similar angles whatever N:
    2e-3 rad at the tip for ``load`` = 1 (a tip deflection of 1.33 at 1000 beams), 45 degrees
    for ``load`` = 500.
    """
    from fenicsbeam.scene import Beam, Joint, Load, Scene, Section, SolverOptions, Support

    section = Section(EA=1e6, GA1=1e6, GA2=1e6, GJ=1e3, EI1=1e3, EI2=1e3)
    beams = tuple(Beam(f"b{i}", 10, (i, 0, 0), section, end=(i + 1, 0, 0)) for i in range(n))
    joints = tuple(
        Joint(f"j{i}", "revolute", f"b{i}", f"b{i + 1}", axis=(0, 0, 1.0), stiffness=1e3)
        for i in range(n - 1)
    )
    force = (0, 2.0 * load / n**2, 0.2 * load / n**2)
    tip = Load(f"b{n - 1}", "end", force=force)
    return Scene(beams, (Support("b0", "start", "clamp"),), (tip,), joints, SolverOptions(1, 2))


def run(
    n: int, repeat: int, load: float = 1.0, options: dict[str, str] | None = None
) -> dict[str, Any]:
    """Best of ``repeat`` set-ups and solves of the N-beam chain on COMM_WORLD (collective).

    ``load`` scales the tip force (:func:`chain`); ``options`` override PETSc's.
    """
    import gc

    from mpi4py import MPI

    import fenicsbeam  # noqa: F401
    from fenicsbeam.solver import Solver, discretise

    comm = MPI.COMM_WORLD
    start_petsc_log()
    scene = chain(n, load)
    rss_start = peak_rss_mb()
    runs = []
    for _ in range(repeat):
        comm.Barrier()
        t0 = time.perf_counter()
        problem = discretise(scene, comm)  # (as solve() does: the planar check included)
        solver = Solver(problem, petsc_options=options)
        comm.Barrier()
        t1 = time.perf_counter()
        before = event_snapshot()
        report = solver.solve()
        comm.Barrier()
        t2 = time.perf_counter()
        events = event_delta(before, event_snapshot())
        if not report.converged:
            raise RuntimeError(f"{n} beams: {report.message}")
        stored = solver._nlp.A.getInfo()["nz_used"]  # (collective: summed over the ranks)
        mflop = float("nan")
        if solver.linear_solver == "mumps":
            factor: Any = solver.snes.getKSP().getPC().getFactorMatrix()
            mflop = factor.getMumpsRinfog(1) / 1e6
            del factor  # (or it outlives the solver, and the next run's peak counts it)
        tip = problem.end_state(f"b{n - 1}", "end")[0]  # (collective)
        unknowns = sum(
            f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
            for f in problem.unknowns
        )
        runs.append(
            {
                "setup": comm.allreduce(t1 - t0, op=MPI.MAX),
                "compile": comm.allreduce(solver.timings["compile"], op=MPI.MAX),
                "solve": comm.allreduce(t2 - t1, op=MPI.MAX),
                # slowest rank per event
                "events": {k: comm.allreduce(v["time"], op=MPI.MAX) for k, v in events.items()},
                "jacobians": events["SNESJacobianEval"]["count"],
                "iterations": report.newton_iterations,
                "failed": report.failed_iterations,
                "steps": len(report.steps),
                "linear_solver": solver.linear_solver,
                "unknowns": unknowns,
                "stored": stored,
                "mflop": mflop,
                "tip": tip.tolist(),
            }
        )
        del problem, solver
        gc.collect()
    best = min(runs, key=lambda r: r["solve"])
    return {
        "beams": n,
        "ranks": comm.size,
        **best,
        "setup": min(r["setup"] for r in runs),
        "solve_runs": [r["solve"] for r in runs],
        "rss_start": comm.gather(rss_start),
        "rss_peak": comm.gather(peak_rss_mb()),
    }


def row(r: dict[str, Any]) -> list[Any]:
    """One table row of a result of :func:`run`."""
    its = max(r["jacobians"], 1)
    per = {k: 1e3 * t / its for k, t in r["events"].items()}
    return [
        r["beams"], r["ranks"], r["unknowns"], f"{r['stored'] / 1e6:.2f}",
        r["linear_solver"], f"{r['mflop']:.0f}",
        f"{r['setup']:.2f}", f"{r['solve']:.2f}", f"{r['setup'] + r['solve']:.2f}",
        f"{r['iterations']}" + (f" (+{r['failed']})" if r["failed"] else ""),
        f"{1e3 * r['solve'] / its:.1f}",
        f"{per['SNESFunctionEval']:.1f}", f"{per['SNESJacobianEval']:.1f}",
        f"{per['PCSetUp']:.1f}", f"{per['KSPSolve']:.1f}",
        " / ".join(f"{m:.0f}" for m in r["rss_peak"]),
        " / ".join(f"{p - s:.0f}" for p, s in zip(r["rss_peak"], r["rss_start"], strict=True)),
    ]  # fmt: skip


HEADERS = [
    "beams", "ranks", "unknowns", "stored entries (millions)", "LU", "LU MFlop", "set-up s",
    "solve s", "total s", "Newton its",
    "ms/it", "residual ms/it", "Jacobian ms/it", "LU factor ms/it", "LU solve ms/it",
    "peak MB per rank", "+MB per rank",
]  # fmt: skip


def growth(results: list[dict[str, Any]]) -> str:
    """Log-log slopes against the number of beams, per rank count."""
    table = []
    for ranks in sorted({r["ranks"] for r in results}):
        rs = sorted((r for r in results if r["ranks"] == ranks), key=lambda r: r["beams"])
        beams = [r["beams"] for r in rs]
        its = [max(r["jacobians"], 1) for r in rs]
        quantities = {
            "set-up": [r["setup"] for r in rs],
            "solve": [r["solve"] for r in rs],
            "time per iteration": [r["solve"] / i for r, i in zip(rs, its, strict=True)],
            "Jacobian per iteration": [
                r["events"]["SNESJacobianEval"] / i for r, i in zip(rs, its, strict=True)
            ],
            "LU factor per iteration": [
                r["events"]["PCSetUp"] / i for r, i in zip(rs, its, strict=True)
            ],
            "memory increase (rank 0)": [r["rss_peak"][0] - r["rss_start"][0] for r in rs],
        }
        for name, values in quantities.items():
            steps = [
                f"{fit_exponent(beams[i : i + 2], values[i : i + 2]):.2f}"
                for i in range(len(rs) - 1)
            ]
            table.append([ranks, name, f"{fit_exponent(beams, values):.2f}", ", ".join(steps)])
    sizes = sorted({r["beams"] for r in results})
    pairs = ", ".join(f"{a}→{b}" for a, b in zip(sizes, sizes[1:], strict=False))
    return markdown_table(["ranks", "quantity", "exponent (fit)", f"per step ({pairs})"], table)


def plot(results: list[dict[str, Any]]) -> Path:
    """Time per Newton iteration against the number of beams, serial and parallel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    for color, ranks in enumerate(sorted({r["ranks"] for r in results})):
        rs = sorted((r for r in results if r["ranks"] == ranks), key=lambda r: r["beams"])
        n = [r["beams"] for r in rs]
        per = [1e3 / max(r["jacobians"], 1) for r in rs]
        lines = {
            "per iteration": ([r["solve"] for r in rs], "o-"),
            "Jacobian assembly": ([r["events"]["SNESJacobianEval"] for r in rs], "s:"),
            "LU factorisation": ([r["events"]["PCSetUp"] for r in rs], "^:"),
        }
        for label, (seconds, style) in lines.items():
            ms = [t * k for t, k in zip(seconds, per, strict=True)]
            ax.loglog(n, ms, style, color=f"C{color}", label=f"{label}, {ranks} rank(s)")
    n = sorted({r["beams"] for r in results})
    first = min(results, key=lambda r: r["beams"])
    t0 = 1e3 * first["solve"] / max(first["jacobians"], 1)
    ax.loglog(n, [t0 * k / n[0] for k in n], "k--", lw=0.8, label="∝ N")
    ax.set_xlabel("beams (10 P1 elements each)")
    ax.set_ylabel("ms per Newton iteration")
    ax.set_title("Revolute chains")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    OUTPUT.mkdir(parents=True, exist_ok=True)
    path = OUTPUT / "chain.png"
    fig.savefig(path, dpi=120)
    return path


def inline(sizes: list[int], repeat: int, load: float, options: dict[str, str]) -> None:
    """Launched under mpiexec: run every size in this process, rank 0 prints."""
    from mpi4py import MPI

    results = [run(n, repeat, load, options) for n in sizes]
    if MPI.COMM_WORLD.rank == 0:
        print(markdown_table(HEADERS, [row(r) for r in results]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sizes", nargs="*", type=int, help="numbers of beams (10 100 1000)")
    parser.add_argument("--ranks", default="1,2", help="comma-separated rank counts (1,2)")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs (3)")
    parser.add_argument("--quick", action="store_true", help="10 and 100 beams, best of 1")
    parser.add_argument("--load", type=float, default=1.0, help="tip force scale (1)")
    parser.add_argument(
        "--option", action="append", default=[], metavar="KEY=VALUE",
        help="a PETSc option of the solver, without prefix (repeatable)",
    )  # fmt: skip
    parser.add_argument("--worker", type=int, metavar="N", help="one N-beam chain here, JSON out")
    args = parser.parse_args(argv)
    options = dict(o.split("=", 1) for o in args.option)
    if args.worker:
        result = run(args.worker, args.repeat, args.load, options)
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(result))
        return
    sizes = args.sizes or ([10, 100] if args.quick else [10, 100, 1000])
    repeat = 1 if args.quick else args.repeat
    if int(os.environ.get("PMI_SIZE", "1")) > 1:  # under mpiexec: no subprocesses
        inline(sizes, repeat, args.load, options)
        return
    t0 = time.perf_counter()
    results = []
    for ranks in [int(r) for r in args.ranks.split(",")]:
        for n in sizes:
            cmd = [sys.executable, __file__, "--worker", str(n), "--repeat", str(repeat)]
            cmd += ["--load", str(args.load), *(f"--option={o}" for o in args.option)]
            if ranks > 1:
                cmd = [str(MPIEXEC), "-n", str(ranks), *cmd]
            t1 = time.perf_counter()
            results.append(run_json(cmd, timeout=3600))
            print(f"  {n} beams on {ranks} rank(s): solve {results[-1]['solve']:.2f} s "
                  f"({time.perf_counter() - t1:.0f} s wall)", file=sys.stderr)  # fmt: skip
    path = plot(results)
    OUTPUT.mkdir(parents=True, exist_ok=True)
    (OUTPUT / "chain.json").write_text(json.dumps(results, indent=1) + "\n")
    command = " ".join([".venv/bin/python", "benchmarks/bench_chain.py", *sys.argv[1:]])
    text = [
        f"## Long chains ({machine()})\n",
        f"`{command}`: best of {repeat} runs per row, each row in its own process; times and "
        f"per-iteration splits are those of the slowest rank; total "
        f"{time.perf_counter() - t0:.0f} s; {load_average()}.\n",
        markdown_table(HEADERS, [row(r) for r in results]),
    ]
    if len({r["beams"] for r in results}) > 1:  # (a slope needs two chain lengths)
        slope = "\nGrowth with the number of beams N (log-log slope; 1 = linear):\n"
        text += [slope, growth(results)]
    text += [
        f"\nPlot: {path.relative_to(ROOT)}; raw numbers: output/benchmarks/chain.json",
    ]
    (OUTPUT / "chain.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
