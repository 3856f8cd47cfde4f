"""PETSc's own LU (banded, zero diagonals swapped away) and MUMPS give the same answers."""

import dataclasses

from mpi4py import MPI

import numpy as np
import pytest
from cases import bend45

from fenicsbeam.problem import BeamProblem
from fenicsbeam.solver import Solver, solve

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="PETSc's LU is serial")


def with_solver(scene, name):
    return dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, linear_solver=name))


def test_petsc_and_mumps_agree():
    tips = {}
    for name in ("petsc", "mumps"):
        problem, report = solve(with_solver(bend45(P=600.0, elements=16), name))
        assert report.converged
        tips[name] = problem.end_state("bend", "end")[0]
    assert np.linalg.norm(tips["petsc"] - tips["mumps"]) < 1e-9


def test_auto_picks_petsc_for_one_beam_and_can_switch():
    problem = BeamProblem(bend45(P=600.0, elements=8))
    solver = Solver(problem)
    assert solver.linear_solver == "petsc"
    solver.use_mumps()
    assert solver.snes.getKSP().getPC().getFactorSolverType() == "mumps"
    report = solver.solve()
    assert report.converged
