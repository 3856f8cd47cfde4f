"""The SNES callbacks (fenicsbeam.assembly) against DOLFINx's, bit for bit."""

import sys
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem.petsc
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_planar import SCENES  # noqa: E402

from fenicsbeam.planar import PlanarProblem  # noqa: E402
from fenicsbeam.problem import BeamProblem  # noqa: E402
from fenicsbeam.solver import Solver  # noqa: E402

PROBLEMS = {
    "3d": BeamProblem,
    "half-angle": lambda scene: PlanarProblem(scene, rotation="half-angle"),
}


def _u(solver: Solver):
    """Newton's unknowns as the NonlinearProblem holds them (a list for blocks)."""
    blocks = solver._nlp.b.getAttr("_blocks")
    return solver.problem.unknowns if blocks is not None else solver.problem.unknowns[0]


def _matrix(solver: Solver) -> PETSc.Mat:
    """A new matrix of the Newton matrix's layout and type."""
    blocked = solver._nlp.b.getAttr("_blocks") is not None
    return dolfinx.fem.petsc.create_matrix(solver.J, kind="mpi" if blocked else "baij")


def _perturbed(solver: Solver) -> PETSc.Vec:
    """Newton's unknowns moved off the reference state, the same on any number of ranks
    (and the half-angle forms' y synchronised with them)."""
    x = solver._nlp.x.duplicate()
    dolfinx.fem.petsc.assign(_u(solver), x)
    lo, hi = x.getOwnershipRange()
    with x.localForm() as local:  # (owned entries first)
        local.array[: hi - lo] += 0.03 * np.sin(np.arange(lo, hi))
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    dolfinx.fem.petsc.assign(x, _u(solver))
    solver.problem.sync()
    return x


def _dolfinx_residual(solver: Solver, x: PETSc.Vec) -> PETSc.Vec:
    nlp, problem = solver._nlp, solver.problem
    b = nlp.b.duplicate()
    blocks = nlp.b.getAttr("_blocks")
    dolfinx.fem.petsc.assemble_residual(
        None, x, b, _u(solver), solver.F, solver.J, problem.bcs, blocks
    )
    return b


def _dolfinx_matrix(solver: Solver, x: PETSc.Vec) -> PETSc.Mat:
    problem = solver.problem
    A = _matrix(solver)
    dolfinx.fem.petsc.assemble_jacobian(None, x, A, None, _u(solver), solver.J, None, problem.bcs)
    return A


def _ours(solver: Solver, x: PETSc.Vec) -> tuple[PETSc.Vec, PETSc.Mat]:
    """The installed callbacks (for the half-angle problem: the chain-rule forms' part)."""
    callbacks = solver._callbacks
    b = solver._nlp.b.duplicate()
    A = _matrix(solver)
    callbacks.residual(solver.snes, x, b)
    callbacks.jacobian(solver.snes, x, A, A)
    return b, A


def _same(b0: PETSc.Vec, b1: PETSc.Vec, A0: PETSc.Mat, A1: PETSc.Mat) -> None:
    assert np.array_equal(b0.array_r, b1.array_r)
    for part0, part1 in zip(A0.getValuesCSR(), A1.getValuesCSR(), strict=True):
        assert np.array_equal(part0, part1)


@pytest.mark.mpi
@pytest.mark.parametrize("kind", sorted(PROBLEMS))
@pytest.mark.parametrize("name", ["elastica", "report_chain"])
def test_callbacks_are_dolfinx_s(name, kind):
    """One form (elastica) and blocks (the chain): the same residual and matrix as DOLFINx's
    callbacks, at a state that violates the Dirichlet conditions (lifted) and at one that
    satisfies them (not lifted)."""
    problem = PROBLEMS[kind](SCENES[name]())
    solver = Solver(problem)
    problem.set_load_factor(0.7)
    x = _perturbed(solver)
    ours = _ours(solver, x)
    assert solver._callbacks._violated(x, ours[0])  # the perturbation moved constrained dofs
    reference = _dolfinx_residual(solver, x), _dolfinx_matrix(solver, x)
    _same(ours[0], reference[0], ours[1], reference[1])
    assert ours[0].norm() > 0
    # on the conditions: then the lifting is zero and is skipped
    blocks = solver._nlp.b.getAttr("_blocks")
    bcs = (
        dolfinx.fem.petsc._bcs_by_block(
            dolfinx.fem.petsc._extract_function_spaces(solver.F), problem.bcs
        )
        if blocks is not None
        else problem.bcs
    )
    if blocks is not None:
        x.setAttr("_blocks", blocks)
    dolfinx.fem.petsc.set_bc(x, bcs)
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    ours = _ours(solver, x)
    assert not solver._callbacks._violated(x, ours[0])
    reference = _dolfinx_residual(solver, x), _dolfinx_matrix(solver, x)
    _same(ours[0], reference[0], ours[1], reference[1])


@pytest.mark.mpi
def test_callbacks_follow_a_changed_list_of_conditions():
    """An end stop replaces a condition in the list the SNES holds: the callbacks take the new
    one (a stale list would leave the stop's multiplier row free or fixed wrongly)."""
    problem = BeamProblem(SCENES["end_stop"]())
    solver = Solver(problem)
    problem.set_load_factor(1.0)
    x = _perturbed(solver)
    _ours(solver, x)  # the callbacks' layout made for the first list
    problem.set_stop(0, 0.1)
    reference = _dolfinx_residual(solver, x), _dolfinx_matrix(solver, x)
    ours = _ours(solver, x)
    _same(ours[0], reference[0], ours[1], reference[1])
    problem.set_stop(0, None)
    reference = _dolfinx_residual(solver, x), _dolfinx_matrix(solver, x)
    ours = _ours(solver, x)
    _same(ours[0], reference[0], ours[1], reference[1])
    assert MPI.COMM_WORLD.allreduce(len(problem.bcs)) > 0
