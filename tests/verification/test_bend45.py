"""Bathe & Bolourchi's 45-degree bend: a curved cantilever under an out-of-plane tip force.

Against Simo & Vu-Quoc (1986, 8 elements) and against this code's converged solution
(64 cubic elements: converged to ~1e-9 relative, see test_reference_is_converged).
"""

import dataclasses

import numpy as np
import pytest
from cases import bend45
from references import SIMO_VU_QUOC

from fenicsbeam.solver import set_up, solve

# Tip positions with 64 P3 elements (tests/verification/test_bend45.py reproduces them).
CONVERGED = {
    300.0: np.array([58.778896746525, 22.244679088805, 40.192393206393]),
    450.0: np.array([52.238261154226, 18.508064485872, 48.503492282411]),
    600.0: np.array([47.150095525452, 15.68468908838, 53.475478628352]),
}


def tip(P: float, **kwargs) -> np.ndarray:
    problem, report = solve(bend45(P=P, **kwargs))
    assert report.converged, report.message
    return problem.end_state("bend", "end")[0]


@pytest.mark.mpi
@pytest.mark.parametrize("P", sorted(SIMO_VU_QUOC))
def test_against_simo_vu_quoc(P):
    x, y, z = SIMO_VU_QUOC[P]
    ours = tip(P, elements=8, degree=2, steps=int(P // 50))
    # Their 8 linear elements are coarser than ours: agreement to 0.3 % of the radius.
    assert np.allclose(ours, [y, x, z], atol=0.3)


@pytest.mark.mpi
@pytest.mark.parametrize("P", sorted(CONVERGED))
def test_against_converged_solution(P):
    ours = tip(P, elements=16, degree=2)
    assert np.linalg.norm(ours - CONVERGED[P]) / np.linalg.norm(CONVERGED[P]) < 3e-6


@pytest.mark.parametrize("P", sorted(CONVERGED))
def test_reference_is_converged(P):
    fine = tip(P, elements=64, degree=3)
    assert np.allclose(fine, CONVERGED[P], rtol=1e-10, atol=0)
    coarser = tip(P, elements=32, degree=3)
    assert np.linalg.norm(coarser - fine) / np.linalg.norm(fine) < 1e-8


@pytest.mark.mpi
def test_path_independence():
    """The same answer whatever the load steps: 3, 12 and 60 (relative 1e-9)."""
    tips = [tip(600.0, elements=8, degree=2, steps=n) for n in (3, 12, 60)]
    scale = np.linalg.norm(tips[0])
    for t in tips[1:]:
        assert np.linalg.norm(t - tips[0]) / scale < 1e-9


@pytest.mark.mpi
def test_the_steps_before_the_last_are_solved_to_step_rtol():
    """Unread load steps stop at step_rtol of their increment; the last, and read ones, at rtol.

    The 45-degree bend in 12 steps: the steps before the last end with residuals above
    rtol's (so they were not solved to it) and at most 1e-2 of their increment's, the last
    within rtol (or at the round-off floor); the tip is the fully converged path's to 1e-10
    in fewer Newton iterations. With ``step_rtol = 0`` or a callback reading each step,
    every step is solved to rtol; a callback that reads only the steps' records
    (``step_states=False``) leaves them loose.
    """
    scene = bend45(P=600.0, elements=8, degree=2, steps=12)
    runs = {}
    for name, step_rtol, on_step, step_states in (
        ("loose", None, None, True),
        ("progress", None, lambda step: None, False),  # (reads the LoadStep only)
        ("tight", 0.0, None, True),
        ("read", None, lambda step: None, True),
    ):
        solver_options = scene.solver
        if step_rtol is not None:
            solver_options = dataclasses.replace(solver_options, step_rtol=step_rtol)
        solver = set_up(dataclasses.replace(scene, solver=solver_options))
        report = solver.solve(on_step, step_states=step_states)
        assert report.converged, report.message
        converged = max(scene.solver.rtol * solver.force_scale, 1e3 * solver._floor)
        tip = solver.problem.end_state("bend", "end")[0]
        runs[name] = (report, tip, converged, solver.force_scale)
    assert [s.iterations for s in runs["progress"][0].steps] == [
        s.iterations for s in runs["loose"][0].steps
    ]
    report, tip, converged, force_scale = runs["loose"]
    *before, last = report.steps
    assert last.residual <= converged
    assert max(s.residual for s in before) > 10 * converged  # (loose: well above rtol's)
    assert all(s.residual <= 1e-2 * force_scale / 12 for s in before)
    for name in ("tight", "read"):
        other, other_tip, other_converged, _ = runs[name]
        assert all(s.residual <= other_converged for s in other.steps), name
        assert np.linalg.norm(tip - other_tip) / np.linalg.norm(other_tip) < 1e-10, name
        assert report.newton_iterations < other.newton_iterations, name
