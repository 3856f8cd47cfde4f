"""Roll-up of a cantilever under an end moment: MODEL.md eqs. (5)-(7) with n = 0.

A moment M about z bends the beam into a circle of radius EI/M (exact in the Simo-Reissner
model: no force, so no stretch or shear). M = 2 pi EI / L closes one circle, 4 pi EI / L two.
"""

import math

import numpy as np
import pytest
from cases import cantilever, isotropic

from fenicsbeam.solver import solve


@pytest.mark.mpi
@pytest.mark.parametrize("turns", [1, 2])
def test_planar_rollup_closes(turns):
    scene = cantilever(
        elements=16 * turns,
        degree=3,
        section=isotropic(),
        moment=(0.0, 0.0, 2 * math.pi * turns),
        steps=4 * turns,
    )
    problem, report = solve(scene)
    assert report.converged
    tip, frame = problem.end_state("beam", "end")
    # 16 cubic elements per turn close the circle to 1e-7 of the length (error O(h^6)).
    assert np.linalg.norm(tip) < 1e-7
    assert np.allclose(frame, np.eye(3)[:, [1, 2, 0]], atol=1e-7)


@pytest.mark.mpi
def test_rollup_midpoint_is_on_the_circle():
    """Half the moment: a half circle, tip at (0, 2 EI / M, 0) = (0, 2 / pi, 0)."""
    scene = cantilever(elements=16, degree=3, section=isotropic(), moment=(0.0, 0.0, math.pi))
    problem, report = solve(scene)
    tip, _ = problem.end_state("beam", "end")
    assert np.allclose(tip, [0.0, 2 / math.pi, 0.0], atol=1e-8)


@pytest.mark.mpi
def test_helical_rollup_converges_under_refinement():
    """M = 4 pi EI / L about z and a small force along z: a 3D helix (rotations past 2 pi).

    The tip must converge as the mesh is refined: successive differences fall by at least
    2^4 for P2 (O(h^4)).
    """
    tips = []
    for n in (16, 32, 64):
        scene = cantilever(
            elements=n,
            degree=2,
            section=isotropic(),
            moment=(0.0, 0.0, 4 * math.pi),
            force=(0.0, 0.0, 2.0),
            steps=20,
        )
        problem, report = solve(scene)
        assert report.converged, report.message
        tips.append(problem.end_state("beam", "end")[0])
    d1 = np.linalg.norm(tips[1] - tips[0])
    d2 = np.linalg.norm(tips[2] - tips[1])
    assert abs(tips[2][2]) > 1e-2  # really out of plane
    assert d2 < d1 / 2**3.5
    assert d2 < 2e-5
