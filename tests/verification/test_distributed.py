"""Distributed dead force per length (gravity)."""

import numpy as np
import pytest

from fenicsbeam.scene import Beam, Scene, Section, SolverOptions, Support
from fenicsbeam.solver import solve


def hanging(section, f, *, start=(0.0, 0.0, 0.0), end=(0.0, 0.0, -1.0), elements=8, degree=2):
    scene = Scene(
        beams=(Beam("b", elements, start, section, end=end, force_per_length=f),),
        supports=(Support("b", "start", "clamp"),),
        solver=SolverOptions(degree=degree, steps=2),
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    return problem


@pytest.mark.mpi
def test_hanging_bar_stretches_exactly():
    """Clamped at the top, its own weight f along it: v3 - 1 = u' is exact, so
    EA u'' = -f, u(L) = f L^2 / (2 EA), with no discretisation error for P2."""
    EA, f = 50.0, 8.0
    section = Section(EA=EA, GA1=EA, GA2=EA, GJ=1.0, EI1=1.0, EI2=1.0)
    problem = hanging(section, (0.0, 0.0, -f))
    tip, _ = problem.end_state("b", "end")
    assert np.allclose(tip, [0.0, 0.0, -1.0 - f / (2 * EA)], atol=1e-12)


@pytest.mark.mpi
def test_cantilever_under_small_uniform_load_matches_timoshenko():
    """Small load (tip deflection 1e-4 L): linear Timoshenko theory,
    w = q L^4 / (8 EI) + q L^2 / (2 GA), to the geometric nonlinearity O((w/L)^2)."""
    EI, GA, q = 1.0, 200.0, 8e-4
    section = Section(EA=1e6, GA1=GA, GA2=GA, GJ=1.0, EI1=EI, EI2=EI)
    problem = hanging(section, (0.0, -q, 0.0), end=(1.0, 0.0, 0.0), elements=16, degree=3)
    tip, _ = problem.end_state("b", "end")
    exact = q / (8 * EI) + q / (2 * GA)
    assert abs(-tip[1] - exact) / exact < 1e-6
    assert abs(q / (2 * GA)) / exact > 1e-2  # shear is really in the answer
