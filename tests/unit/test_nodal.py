"""The half-angle wrappers' slots (fenicsbeam.nodal): many problems alive at once."""

import gc
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_planar import SCENES  # noqa: E402

from fenicsbeam import nodal  # noqa: E402
from fenicsbeam.planar import PlanarProblem  # noqa: E402
from fenicsbeam.solver import Solver  # noqa: E402


def test_more_wrappers_than_one_library_holds():
    """Problems alive together need more than ``SLOTS`` wrappers: another copy of the library
    is loaded, the first and the last problem solve to the same answer, and the slots come
    back when the problems go."""
    alive = []
    free_before = len(nodal._LIBRARIES.free)
    loaded_before = len(nodal._LIBRARIES.loaded)
    while len(nodal._LIBRARIES.loaded) - loaded_before < 1 or len(alive) < 2:
        problem = PlanarProblem(SCENES["tilted_chain"](), rotation="half-angle")
        alive.append((problem, Solver(problem)))
        assert len(alive) < 100
    tips = []
    for problem, solver in (alive[0], alive[-1]):
        report = solver.solve()
        assert report.converged, report.message
        tips.append(problem.end_state(problem.scene.beams[-1].name, "end")[0])
    assert np.allclose(tips[0], tips[1], rtol=0, atol=1e-14)
    del alive, problem, solver
    gc.collect()
    assert len(nodal._LIBRARIES.free) >= max(free_before, nodal.SLOTS)
