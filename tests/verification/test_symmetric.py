"""MUMPS' LDL^T on the scenes whose Newton matrix is symmetric, LU on the others.

``Solver.symmetric`` is decided from the forms (no virtual work of 3D moments); these tests
hold it against the assembled matrix itself, at a state off equilibrium, both ways, and
check that the symmetric factorisation gives the LU's answers.
"""

import sys
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_planar import SCENES  # noqa: E402

import fenicsbeam  # noqa: E402
from fenicsbeam.planar import PlanarProblem  # noqa: E402
from fenicsbeam.problem import BeamProblem  # noqa: E402
from fenicsbeam.solver import Solver  # noqa: E402

MAKE = {
    "3d": BeamProblem,
    "half-angle": lambda scene: PlanarProblem(scene, rotation="half-angle"),
}

ROOT = Path(__file__).resolve().parents[2]
SCENES = {**SCENES, "lee_frame": lambda: fenicsbeam.load_scene(ROOT / "meshes" / "lee_frame.toml")}

#: (scene, formulation) -> symmetric: chains (block matrices) with and without 3D moments
CASES = {
    ("lee_frame", "3d"): True,  # a force at a joint's vertex: no moments' work there
    ("report_chain", "3d"): True,  # forces, a revolute spring
    ("end_stop", "3d"): True,  # prismatic joint, end stops
    ("hanging_chain", "3d"): True,  # distributed forces, pivots
    ("tilted_chain", "half-angle"): True,  # moments in the plane have a potential
    ("odd_joints", "half-angle"): True,
    ("tilted_chain", "3d"): False,  # dead and follower moments in 3D
    ("odd_joints", "3d"): False,
}


def _asymmetry(solver: Solver) -> float:
    """||A - A^T|| / ||A|| of the Newton matrix at a state moved off the reference one."""
    x = solver._nlp.x
    lo, hi = x.getOwnershipRange()
    with x.localForm() as local:  # (owned entries first)
        local.array[: hi - lo] += 0.03 * np.sin(np.arange(lo, hi))
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    solver.problem.set_load_factor(0.7)
    A = solver._nlp.A
    solver.snes.computeJacobian(x, A, A)
    D = A.transpose(PETSc.Mat())
    D.axpy(-1.0, A)
    ratio = D.norm(PETSc.NormType.FROBENIUS) / A.norm(PETSc.NormType.FROBENIUS)
    D.destroy()
    return ratio


@pytest.mark.mpi
@pytest.mark.parametrize(("name", "kind"), sorted(CASES))
def test_ldlt_exactly_where_the_matrix_is_symmetric(name: str, kind: str) -> None:
    solver = Solver(MAKE[kind](SCENES[name]()))
    pc = solver.snes.getKSP().getPC()
    assert solver.symmetric is CASES[(name, kind)]
    assert pc.getType() == ("cholesky" if solver.symmetric else "lu")
    assert pc.getFactorSolverType() == "mumps"
    asymmetry = _asymmetry(solver)
    print(f"{name}, {kind}: ||A - A^T|| / ||A|| = {asymmetry:.1e}")
    if solver.symmetric:
        assert asymmetry < 1e-14
    else:  # the moments' virtual work: not symmetric, far above round-off
        assert asymmetry > 1e-10  # (round-off gives 1e-17)


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["report_chain", "end_stop"])
def test_ldlt_and_lu_give_the_same_equilibrium(name: str) -> None:
    states = {}
    for pc in ("cholesky", "lu"):
        problem = BeamProblem(SCENES[name]())
        solver = Solver(problem, petsc_options={"pc_type": pc})
        assert solver.snes.getKSP().getPC().getType() == pc
        report = solver.solve()
        assert report.converged
        states[pc] = np.concatenate([f.x.array for f in problem.unknowns])
    scale = MPI.COMM_WORLD.allreduce(np.abs(states["lu"]).max(), op=MPI.MAX)
    error = MPI.COMM_WORLD.allreduce(np.abs(states["cholesky"] - states["lu"]).max(), op=MPI.MAX)
    assert error < 1e-9 * scale


def test_a_single_group_keeps_its_block_lu() -> None:
    """One group in serial: PETSc's block LU on BAIJ, not MUMPS (see test_linear_solvers)."""
    solver = Solver(BeamProblem(SCENES["elastica"](), MPI.COMM_SELF))
    assert not solver.symmetric
    assert solver.snes.getKSP().getPC().getFactorSolverType() == "petsc"
