"""End moments in 3D: dead (fixed spatial axis) and follower (carried by the end frame).

With no force the spatial moment is uniform; a nearly inextensible, unshearable rod then
follows Euler's free-top equations (references.rod_under_end_moment, RK4). With
EI1 != EI2 != GJ the two kinds of moment give different equilibria, which a planar test cannot
tell apart.
"""

import numpy as np
import pytest
from cases import cantilever
from references import rod_under_end_moment

from fenicsbeam.scene import Section
from fenicsbeam.solver import solve

STIFFNESS = np.array([1.0, 2.0, 0.5])  # EI1 (about d1 = y), EI2 (about d2 = z), GJ
SECTION = Section(EA=1e8, GA1=1e8, GA2=1e8, EI1=1.0, EI2=2.0, GJ=0.5)
MOMENT = (0.6, 1.5, 2.5)


@pytest.mark.mpi
@pytest.mark.parametrize("moment_type", ["dead", "follower"])
def test_end_moment_in_3d(moment_type):
    scene = cantilever(
        elements=16, degree=3, section=SECTION, moment=MOMENT, moment_type=moment_type, steps=10
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    tip, _ = problem.end_state("beam", "end")
    exact = rod_under_end_moment(
        np.array(MOMENT), STIFFNESS, 1.0, follower=moment_type == "follower"
    )
    assert np.allclose(tip, exact, atol=1e-6)


def test_dead_and_follower_moments_differ():
    dead = rod_under_end_moment(np.array(MOMENT), STIFFNESS, 1.0, follower=False)
    follower = rod_under_end_moment(np.array(MOMENT), STIFFNESS, 1.0, follower=True)
    assert np.linalg.norm(dead - follower) > 0.05
