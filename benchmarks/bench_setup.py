"""Where a warm set-up goes: the phases of ``discretise`` + ``Solver`` on small problems.

Run (warm JIT cache; about 10 s)::

    .venv/bin/python benchmarks/bench_setup.py [--repeat 20] [--chain N ...]

On small problems the warm set-up, not the solve, is most of the time to an answer (see
``bench_work_precision.py``). This times each phase of it, exclusive of the phases it calls
(a phase's own time), as the mean over ``--repeat`` set-ups in one process after two
warm-ups, for the cases of the work-precision benchmark at the sizes where the peers are
fastest: the planar elastica (P3 x 8, the "half-angle" problem) and the 3D 45-degree bend
(P3 x 8), both with the ``"mip"`` tangent, and two 3D chains of the demos: the report's
(two groups and a revolute joint, ``"mip"``) and Lee's frame (two groups, two rigid joints,
arc length: the exact tangent). Phases:

* planar check: whether the scene is planar (``discretise``'s ``is_planar``) and its plane;
* mesh: the parent mesh, groups, submeshes, joint sites (``create_beam_mesh``), chords;
* reference fields: the interpolated reference geometry (``ReferenceFields.create``);
* spaces and kinematics: spaces, unknowns and the UFL kinematics of each group (made when
  the forms first read them);
* checks, data, supports: the scene's checks, load and stiffness fields, joint data,
  Dirichlet conditions;
* forms (UFL): the energies, the residual, the Newton matrix and the "mip" residual as UFL
  forms;
* signatures, keys (UFL): the forms' structure keys, or for a chain's groups their labels
  (``fenicsbeam.canonical``; the JIT cache's index), their signatures where the index has
  no entry;
* cache look-up: finding and loading the compiled modules;
* DOLFINx forms: ``dolfinx.fem.Form`` objects (and the half-angle chain rule's);
* SNES: the ``NonlinearProblem`` (matrix, vectors, KSP) and the solver's own callbacks;
* block matrix: the Newton matrix of a chain (``assembly.create_matrix``, its pattern);
* other: what is left (scales, tolerances, Python).

Each case is set up twice over: through UFL (``FENICSBEAM_RECIPES=off``: what the first
problem of a structure in a process pays), and from the recipe that the warm-ups recorded
(``fenicsbeam.recipe``: a problem of a structure set up before, with other numbers or the
same; no UFL form, kinematics or key is made). A table per way.

A last table gives DOLFINx's own floor: the warm set-up of a bare ``NonlinearProblem`` of
the planar elastica's size (an interval of 8 cells, a P3 space of 3 components, one small
nonlinear form, a Dirichlet condition, SNES with LU) and the time of its Newton iteration,
what any solver built on DOLFINx's forms and PETSc's SNES pays before its model's forms.

With ``--world`` under ``.venv/bin/mpiexec -n 2`` the scenes are set up on both ranks
together (``COMM_WORLD``), each phase timed on the slowest rank; without it every rank
sets up its own serial copy. Markdown tables go to stdout (rank 0).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import load_average, machine, markdown_table  # noqa: E402

PHASES = (
    "planar check",
    "mesh",
    "reference fields",
    "spaces and kinematics",
    "checks, data, supports",
    "forms (UFL)",
    "signatures, keys (UFL)",
    "cache look-up",
    "DOLFINx forms",
    "SNES",
    "block matrix",
    "other",
)


class PhaseTimer:
    """Exclusive wall time per phase: a wrapped call's time minus that of wrapped calls in it."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self._stack: list[list[float]] = []  # per open call: [children's time]

    def wrap(self, owner: Any, name: str, phase: str) -> None:
        """Time ``owner.name`` (a function or method) as ``phase``."""
        original = getattr(owner, name)
        timer = self

        @functools.wraps(original)
        def timed(*args: Any, **kwargs: Any) -> Any:
            timer._stack.append([0.0])
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t0
                children = timer._stack.pop()[0]
                timer.totals[phase] += elapsed - children
                if timer._stack:
                    timer._stack[-1][0] += elapsed

        setattr(owner, name, timed)


def instrument(timer: PhaseTimer) -> None:
    """Wrap the set-up's functions (the innermost wrapped call claims the time)."""
    import dolfinx.fem.petsc
    import ufl.form

    import fenicsbeam.geometry as geometry
    import fenicsbeam.jit as jit
    import fenicsbeam.nodal as nodal
    import fenicsbeam.planar as planar
    import fenicsbeam.problem as problem
    import fenicsbeam.recipe as recipe
    import fenicsbeam.solver as solver

    timer.wrap(planar, "_find_plane", "planar check")  # (discretise's, and a planar problem's)
    for module in (problem, planar):  # (imported by name there)
        timer.wrap(module, "create_beam_mesh", "mesh")
        timer.wrap(module, "chord_fields", "mesh")
    timer.wrap(geometry.ReferenceFields, "create", "reference fields")
    for cls in (problem.BeamProblem, planar.PlanarProblem):
        timer.wrap(cls, "__init__", "checks, data, supports")  # what its phases leave
        timer.wrap(cls, "_define_group", "spaces and kinematics")
        timer.wrap(cls, "_define_forms", "forms (UFL)")
        timer.wrap(cls, "_group_kinematics", "spaces and kinematics")  # (made when read)
    for name in ("residual", "jacobian", "mip_residual"):
        timer.wrap(problem.ChainProblem, name, "forms (UFL)")
    timer.wrap(ufl.form.Form, "_compute_signature", "signatures, keys (UFL)")
    timer.wrap(jit, "sign", "signatures, keys (UFL)")  # (fenicsbeam.signature: UFL's, faster)
    timer.wrap(jit, "structure_key", "signatures, keys (UFL)")  # (the index's)
    timer.wrap(jit, "labels", "signatures, keys (UFL)")  # (the index's, for a chain's groups)
    timer.wrap(jit, "compiled_forms", "cache look-up")
    timer.wrap(jit, "forms", "DOLFINx forms")
    timer.wrap(recipe.Recipe, "forms", "DOLFINx forms")
    timer.wrap(nodal, "chain_rule_forms", "DOLFINx forms")
    timer.wrap(dolfinx.fem.petsc.NonlinearProblem, "__init__", "SNES")
    timer.wrap(solver, "create_matrix", "block matrix")  # (imported by name there)
    timer.wrap(solver.Solver, "__init__", "other")


def scenes(chains: list[int]) -> dict[str, Any]:
    """The two cases as the work-precision benchmark makes them, two 3D chains of the demos,
    and ``bench_chain.py``'s chains of ``chains`` beams."""
    from bench_chain import chain
    from bench_work_precision import scene

    import fenicsbeam

    meshes = HERE.parent / "meshes"
    return {
        "elastica, planar half-angle, P3 x 8": scene("elastica", 3, 8),
        "45° bend, 3D, P3 x 8": scene("bend45", 3, 8),
        "report chain, 3D": fenicsbeam.load_scene(meshes / "report_chain.toml"),
        "Lee's frame, 3D": fenicsbeam.load_scene(meshes / "lee_frame.toml"),
        **{f"chain of {n} beams": chain(n) for n in chains},
    }


def measure(
    s: Any, timer: PhaseTimer, repeat: int, comm: Any = None
) -> tuple[dict[str, float], float, int]:
    """Mean exclusive time per phase (ms), mean total (ms), unknowns.

    On ``comm`` (default ``COMM_SELF``; collective): each phase and the total are those of
    the slowest rank.
    """
    from mpi4py import MPI

    from fenicsbeam.solver import Solver, discretise

    comm = MPI.COMM_SELF if comm is None else comm
    for _ in range(2):  # warm-ups: caches, first-use imports
        Solver(discretise(s, comm))
    timer.totals.clear()
    total = 0.0
    for _ in range(repeat):
        comm.Barrier()
        t0 = time.perf_counter()
        problem = discretise(s, comm)
        Solver(problem)
        comm.Barrier()
        total += time.perf_counter() - t0
    unknowns = sum(
        f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
        for f in problem.unknowns
    )
    phases = {p: comm.allreduce(1e3 * timer.totals[p] / repeat, op=MPI.MAX) for p in PHASES}
    return phases, 1e3 * total / repeat, unknowns


def dolfinx_floor(repeat: int) -> tuple[float, float]:
    """(warm set-up, Newton iteration) in ms of a bare DOLFINx ``NonlinearProblem``."""
    from mpi4py import MPI

    import dolfinx.fem.petsc
    import numpy as np
    import ufl

    def build(k: int) -> Any:
        msh = dolfinx.mesh.create_interval(MPI.COMM_SELF, 8, [0.0, 1.0])
        V = dolfinx.fem.functionspace(msh, ("Lagrange", 3, (3,)))
        u, v = dolfinx.fem.Function(V), ufl.TestFunction(V)
        F = (ufl.inner(ufl.grad(u), ufl.grad(v)) + ufl.inner(u, u) * v[0] - v[1]) * ufl.dx
        dofs = dolfinx.fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[0], 0.0))
        bc = dolfinx.fem.dirichletbc(np.zeros(3), dofs, V)
        options = {
            "snes_type": "newtonls", "snes_linesearch_type": "basic", "ksp_type": "preonly",
            "pc_type": "lu", "snes_max_it": 10, "snes_convergence_test": "skip",
        }  # fmt: skip
        return dolfinx.fem.petsc.NonlinearProblem(
            F, u, bcs=[bc], petsc_options_prefix=f"floor{k}_", petsc_options=options
        )

    for k in range(2):  # warm-ups (and the JIT)
        build(k).solve()
    t0 = time.perf_counter()
    problems = [build(2 + k) for k in range(repeat)]
    setup = (time.perf_counter() - t0) / repeat
    iteration = float("inf")
    for problem in problems:
        t0 = time.perf_counter()
        problem.solve()  # (10 iterations)
        iteration = min(iteration, (time.perf_counter() - t0) / 10)
    return 1e3 * setup, 1e3 * iteration


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20, help="set-ups per case (20)")
    parser.add_argument(
        "--chain", type=int, action="append", default=[], metavar="N",
        help="also bench_chain.py's chain of N beams (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--world", action="store_true",
        help="set up on COMM_WORLD (under mpiexec: the parallel set-up, slowest rank)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    from mpi4py import MPI

    import fenicsbeam  # noqa: F401  (dolfinx_solver before dolfinx)

    comm = MPI.COMM_WORLD if args.world else MPI.COMM_SELF
    timer = PhaseTimer()
    instrument(timer)
    ways = {"off": "through UFL", "on": "from a recipe"}
    results: dict[str, dict[str, Any]] = {way: {} for way in ways}
    for way in ways:
        os.environ["FENICSBEAM_RECIPES"] = way
        for title, s in scenes(args.chain).items():
            s = dataclasses.replace(s, solver=dataclasses.replace(s.solver, steps=2))
            results[way][title] = measure(s, timer, args.repeat, comm)
    if MPI.COMM_WORLD.rank > 0:
        return
    command = " ".join([".venv/bin/python", "benchmarks/bench_setup.py", *sys.argv[1:]])
    print(f"## Warm set-up by phase ({machine()})\n")
    print(f"`{command}`: mean of {args.repeat} set-ups after 2 warm-ups; {load_average()}.\n")
    for way, name in ways.items():
        found = results[way]
        headers = ["phase", *(f"{t} ({found[t][2]} unknowns), ms" for t in found)]
        rows = [[p, *(f"{found[t][0][p]:.2f}" for t in found)] for p in PHASES]
        rows.append(["**total** (wall)", *(f"**{found[t][1]:.1f}**" for t in found)])
        print(f"{name[0].upper()}{name[1:]} (`FENICSBEAM_RECIPES={way}`):\n")
        print(markdown_table(headers, rows))
        print()
    setup, iteration = dolfinx_floor(args.repeat)
    print("DOLFINx's floor (a bare `NonlinearProblem`, 75 unknowns; see the docstring):\n")
    print(
        markdown_table(
            ["warm set-up, ms (mean)", "Newton iteration, ms (best)"],
            [[f"{setup:.1f}", f"{iteration:.2f}"]],
        )
    )


if __name__ == "__main__":
    main()
