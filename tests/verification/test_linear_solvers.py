"""The band's block LU, PETSc's own LU (RCM ordering) and MUMPS give the same answers."""

import dataclasses

from mpi4py import MPI

import numpy as np
import pytest
from cases import bend45

from fenicsbeam.band import BandLU
from fenicsbeam.problem import BeamProblem
from fenicsbeam.solver import Solver, solve

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the block LUs are serial")


def with_solver(scene, name):
    return dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, linear_solver=name))


def test_band_petsc_and_mumps_agree():
    tips, iterations = {}, {}
    for name in ("band", "petsc", "mumps"):
        problem, report = solve(with_solver(bend45(P=600.0, elements=16), name))
        assert report.converged
        tips[name] = problem.end_state("bend", "end")[0]
        iterations[name] = report.newton_iterations
    assert np.linalg.norm(tips["band"] - tips["mumps"]) < 1e-9
    assert np.linalg.norm(tips["petsc"] - tips["mumps"]) < 1e-9
    assert iterations["band"] == iterations["petsc"]  # the same LU, to round-off


def test_auto_picks_the_band_for_one_beam_and_can_switch():
    problem = BeamProblem(bend45(P=600.0, elements=8))
    solver = Solver(problem)
    assert solver.linear_solver == "band"
    pc = solver.snes.getKSP().getPC()
    assert pc.getType() == "python" and isinstance(pc.getPythonContext(), BandLU)
    solver.use_mumps()
    assert solver.snes.getKSP().getPC().getFactorSolverType() == "mumps"
    report = solver.solve()
    assert report.converged
