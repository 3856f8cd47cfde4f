"""Planar formulation against the 3D one: cold compile, one Newton iteration, the whole solve.

Run: ``.venv/bin/python benchmarks/bench_planar.py [elements]`` (default 1000).

Cases: the elastica PL^2/EI = 10 on ``elements`` P2 elements (10 load steps), and the
report's two-beam chain (``meshes/report_chain.toml``) with its tip force in the hinge's
plane. Formulations: ``BeamProblem`` (3D, 8 unknowns per node), ``PlanarProblem`` with
``rotation="half-angle"`` (3, the default: the 3D discretisation), ``"quaternion"`` (5, the
same) and ``"angle"`` (3, the angle interpolated). Each is run twice in a fresh process
on a fresh ``FENICSBEAM_CACHE_DIR``: the first run's compile time is the cold one, the
second run (warm cache) gives the rest. One Newton iteration = residual + Jacobian +
numeric LU + triangular solves at the converged state (mean of 5).
"""

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORMULATIONS = ("3d", "half-angle", "quaternion", "angle")


def scene(case: str, elements: int):
    from fenicsbeam.scene import Beam, Load, Scene, Section, SolverOptions, Support, load_scene

    if case == "elastica":
        section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=1.0, EI1=1.0, EI2=1.0)
        return Scene(
            beams=(Beam("beam", elements, (0.0, 0, 0), section, end=(1.0, 0, 0)),),
            supports=(Support("beam", "start", "clamp"),),
            loads=(Load("beam", "end", force=(0, 10.0, 0)),),
            solver=SolverOptions(degree=2, steps=10),
        )
    chain = load_scene(ROOT / "meshes" / "report_chain.toml")
    loads = tuple(dataclasses.replace(ld, force=(*ld.force[:2], 0.0)) for ld in chain.loads)
    return dataclasses.replace(chain, loads=loads)


def timed(f, repeat: int = 5) -> float:
    t0 = time.perf_counter()
    for _ in range(repeat):
        f()
    return 1e3 * (time.perf_counter() - t0) / repeat


def child(case: str, formulation: str, elements: int) -> None:
    """One run in this process; prints a JSON line."""
    from mpi4py import MPI

    import fenicsbeam  # noqa: F401
    from fenicsbeam.planar import PlanarProblem
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.solver import Solver

    t0 = time.perf_counter()
    s = scene(case, elements)
    if formulation == "3d":
        problem = BeamProblem(s, MPI.COMM_SELF)
    else:
        problem = PlanarProblem(s, MPI.COMM_SELF, rotation=formulation)
    solver = Solver(problem)
    report = solver.solve()
    total = time.perf_counter() - t0
    assert report.converged, report.message
    nlp, snes = solver._nlp, solver.snes
    x, b, A = nlp.x, nlp.b, nlp.A
    ksp = snes.getKSP()

    def iteration() -> None:
        snes.computeFunction(x, b)
        snes.computeJacobian(x, A)
        ksp.setOperators(A)
        ksp.setUp()
        ksp.solve(b, x.duplicate())

    iteration()
    tip, _ = problem.end_state(s.beams[-1].name, "end")
    unknowns = sum(
        f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
        for f in problem.unknowns
    )
    print(
        json.dumps(
            {
                "compile": report.timings["compile"],
                "solve": report.timings["solve"],
                "total": total,
                "iterations": report.newton_iterations,
                "iteration_ms": timed(iteration),
                "unknowns": unknowns,
                "tip": tip.tolist(),
            }
        )
    )


def run(case: str, formulation: str, elements: int, cache: str) -> dict:
    env = dict(os.environ, FENICSBEAM_CACHE_DIR=cache)
    out = subprocess.run(
        [sys.executable, __file__, "--child", case, formulation, str(elements)],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(elements: int) -> None:
    print(
        "| case | formulation | unknowns | cold compile s | Newton its | one iteration ms "
        "| solve s | total s (warm) | tip |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for case in ("elastica", "report_chain"):
        for formulation in FORMULATIONS:
            with tempfile.TemporaryDirectory() as cache:
                cold = run(case, formulation, elements, cache)
                warm = run(case, formulation, elements, cache)
            name = f"elastica, {elements} P2" if case == "elastica" else "report chain, 2 x 12 P2"
            tip = ", ".join(f"{v:.9f}" for v in warm["tip"][:2])
            print(
                f"| {name} | {formulation} | {warm['unknowns']} | {cold['compile']:.1f} "
                f"| {warm['iterations']} | {warm['iteration_ms']:.2f} | {warm['solve']:.3f} "
                f"| {warm['total']:.3f} | {tip} |"
            )


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        child(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
