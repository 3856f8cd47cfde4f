"""Reference centrelines read from files in meshes/ behave like the exact curves."""

from pathlib import Path

import numpy as np
import pytest
from cases import BEND_SECTION

from fenicsbeam.scene import Arc, Beam, Load, Scene, SolverOptions, Support
from fenicsbeam.solver import solve

MESHES = Path(__file__).resolve().parents[2] / "meshes"


def quarter_bend(**geometry) -> np.ndarray:
    scene = Scene(
        beams=(Beam("b", 16, (0.0, 0.0, 0.0), BEND_SECTION, **geometry),),
        supports=(Support("b", "start", "clamp"),),
        loads=(Load("b", "end", force=(0.0, 0.0, 300.0)),),
        solver=SolverOptions(degree=2, steps=8),
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    return problem.end_state("b", "end")[0]


@pytest.mark.mpi
def test_quarter_circle_from_xdmf_matches_the_arc():
    from_file = quarter_bend(mesh=MESHES / "quarter_circle.xdmf")
    exact = quarter_bend(arc=Arc(100.0, 90.0, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
    # 32 spline segments through the file's nodes: the curve is exact to ~1e-6 of the radius.
    assert np.linalg.norm(from_file - exact) / np.linalg.norm(exact) < 1e-5
    assert abs(exact[2]) > 10.0


def test_helix_from_msh_converges():
    def helix_tip(n):
        scene = Scene(
            beams=(Beam("h", n, (1.0, 0.0, 0.0), BEND_SECTION, mesh=MESHES / "helix.msh"),),
            supports=(Support("h", "start", "clamp"),),
            loads=(Load("h", "end", force=(0.0, 0.0, -2e3)),),
            solver=SolverOptions(degree=2, steps=4),
        )
        problem, report = solve(scene)
        assert report.converged, report.message
        return problem.end_state("h", "end")[0]

    tips = [helix_tip(n) for n in (24, 48, 96)]
    d1, d2 = np.linalg.norm(tips[1] - tips[0]), np.linalg.norm(tips[2] - tips[1])
    assert d2 < d1 / 8
