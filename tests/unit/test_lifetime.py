"""Solved problems are freed (PETSc objects and MPI communicators do not leak)."""

import gc
import weakref

from fenicsbeam.scene import Beam, Load, Scene, Section, SolverOptions, Support
from fenicsbeam.solver import solve


def test_problem_and_solver_are_collected():
    section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=1.0, EI1=1.0, EI2=1.0)
    scene = Scene(
        beams=(Beam("b", 2, (0.0, 0, 0), section, end=(1.0, 0, 0)),),
        supports=(Support("b", "start", "clamp"),),
        loads=(Load("b", "end", force=(0.0, 0.1, 0.0)),),
        solver=SolverOptions(degree=1, steps=1),
    )
    problem, report = solve(scene)
    assert report.converged
    ref = weakref.ref(problem)
    del problem
    gc.collect()
    assert ref() is None
