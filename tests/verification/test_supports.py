"""Supports: clamp (MODEL.md eq. 8) and pivot with a rotational spring (eq. 9).

A stiff beam of length L on a pivot with a linear spring k, a dead force P at its tip normal
to both the beam and the pivot axis: the beam turns by phi with k phi = P L cos(phi). The
beam's own bending adds O(P L^3 / EI) ~ 1e-6.
"""

import math

import numpy as np
import pytest

from fenicsbeam.scene import Beam, Load, Scene, Section, SolverOptions, Support
from fenicsbeam.solver import solve

RIGID = Section(EA=1e9, GA1=1e9, GA2=1e9, GJ=1e6, EI1=1e6, EI2=1e6)


def spring_angle(P: float, k: float, L: float) -> float:
    """Root of k phi - P L cos(phi) on (0, pi/2), by bisection."""
    lo, hi = 0.0, math.pi / 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if k * mid - P * L * math.cos(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.mpi
@pytest.mark.parametrize("axis", [(0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (0.0, -0.6, 0.8)])
def test_pivot_with_spring(axis):
    a = np.array(axis) / np.linalg.norm(axis)
    e = np.cross(a, [1.0, 0.0, 0.0])  # normal to the beam and to the axis
    P, k, L = 1.5, 2.0, 1.0
    scene = Scene(
        beams=(Beam("link", 4, (0.0, 0.0, 0.0), RIGID, end=(L, 0.0, 0.0)),),
        supports=(Support("link", "start", "pivot", axis=tuple(a), stiffness=k),),
        loads=(Load("link", "end", force=tuple(P * e)),),
        solver=SolverOptions(degree=2, steps=4),
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    tip, frame = problem.end_state("link", "end")
    phi = spring_angle(P, k, L)
    exact = L * (math.cos(phi) * np.array([1.0, 0.0, 0.0]) + math.sin(phi) * e)
    assert np.allclose(tip, exact, atol=2e-6)
    start, _ = problem.end_state("link", "start")
    assert np.allclose(start, 0.0, atol=1e-12)
    # the axis stays a material line: d3 of the start frame turned about a only
    assert abs(frame[:, 2] @ a) < 1e-6


@pytest.mark.mpi
def test_clamp_holds_position_and_frame():
    scene = Scene(
        beams=(Beam("b", 4, (1.0, 2.0, 3.0), RIGID, end=(1.0, 2.0, 5.0), normal=(1.0, 0, 0)),),
        supports=(Support("b", "end", "clamp"),),
        loads=(Load("b", "start", force=(1e4, 2e4, 3e4), moment=(1e3, 0.0, 0.0)),),
        solver=SolverOptions(degree=2, steps=2),
    )
    problem, report = solve(scene)
    assert report.converged
    end, frame = problem.end_state("b", "end")
    assert np.allclose(end, [1.0, 2.0, 5.0], atol=1e-14)
    assert np.allclose(frame, np.column_stack([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), atol=1e-14)
    start, _ = problem.end_state("b", "start")
    assert np.linalg.norm(start - [1.0, 2.0, 3.0]) > 1e-3


def test_unsupported_beam_is_rejected():
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.scene import SceneError

    scene = Scene(beams=(Beam("free", 2, (0.0, 0, 0), RIGID, end=(1.0, 0, 0)),))
    with pytest.raises(SceneError, match="beam 'free' has no support"):
        BeamProblem(scene)
