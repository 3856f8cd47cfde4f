"""The ``"mip"`` Newton matrix (mixed-integration-point tangent) against the exact one.

The two tangents share the residual, so they must give the same equilibria to solver
tolerance, on single beams, chains with joints and planar scenes; at a
converged state, linearised about itself, the ``"mip"`` matrix *is* the exact tangent, but for
the gauge multiplier's curvature, which it leaves out; and on
slender beams (EA/EI = 1e7 here) it needs far fewer Newton iterations, which is what it is for.
"""

import dataclasses
from pathlib import Path

from petsc4py import PETSc

import dolfinx.fem.petsc
import numpy as np
import pytest
from cases import bend45, cantilever, isotropic, straight_chain

from fenicsbeam.planar import PlanarProblem
from fenicsbeam.problem import BeamProblem
from fenicsbeam.scene import Scene, load_scene
from fenicsbeam.solver import Solver

ROOT = Path(__file__).resolve().parents[2]


def with_options(scene: Scene, **options) -> Scene:
    return dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, **options))


def elastica(steps: int = 10) -> Scene:
    """PL^2/EI = 10 on a beam with EA = GA = 1e7 EI/L^2 (P3 x 8)."""
    section = isotropic(EI=1.0, EA=1e7)
    return cantilever(elements=8, degree=3, section=section, force=(0.0, 10.0, 0.0), steps=steps)


def solve(scene: Scene, problem_class=BeamProblem, **kwargs):
    problem = problem_class(scene, **kwargs)
    report = Solver(problem).solve()
    assert report.converged, report.message
    return problem, report


def dense(A: PETSc.Mat) -> np.ndarray:
    return A.convert("dense", PETSc.Mat()).getDenseArray().copy()


def unknowns(problem) -> np.ndarray:
    return np.concatenate([f.x.array for f in problem.unknowns])


@pytest.mark.parametrize(
    ("scene", "slack"),
    [
        pytest.param(elastica(), 0, id="elastica"),
        pytest.param(bend45(P=600.0, elements=8, degree=2), 0, id="bend45"),
        pytest.param(load_scene(ROOT / "meshes" / "report_chain.toml"), 0, id="report_chain"),
        # (5 steps of 2-5 iterations each way, every step ending at the residual's round-off
        # floor, ~1e-9: either tangent may take one more iteration there)
        pytest.param(load_scene(ROOT / "meshes" / "prismatic_cylindrical.toml"), 1, id="slides"),
    ],
)
def test_same_equilibrium_fewer_or_equal_iterations(scene, slack):
    exact, r_exact = solve(with_options(scene, tangent="exact"))
    mip, r_mip = solve(with_options(scene, tangent="mip"))
    for a, b in zip(exact.unknowns, mip.unknowns, strict=True):
        scale = max(1.0, np.abs(a.x.array).max())
        assert np.abs(a.x.array - b.x.array).max() <= 1e-8 * scale, a.name
    assert r_mip.newton_iterations <= r_exact.newton_iterations + slack


def test_slender_beam_converges_in_far_fewer_iterations():
    """The elastica in 4 load steps: each attempt of the exact tangent from the straight beam
    meets axial forces of about EA * (linear tip deflection)^2; the predicted stresses do not."""
    _, r_exact = solve(with_options(elastica(steps=4), tangent="exact"))
    _, r_mip = solve(with_options(elastica(steps=4), tangent="mip"))
    exact = r_exact.newton_iterations + r_exact.failed_iterations
    mip = r_mip.newton_iterations + r_mip.failed_iterations
    assert mip < 0.65 * exact, (mip, exact)
    assert r_mip.failed_iterations == 0


def test_planar_same_equilibrium():
    scene = elastica()
    exact, _ = solve(with_options(scene, tangent="exact"), PlanarProblem, rotation="angle")
    mip, _ = solve(with_options(scene, tangent="mip"), PlanarProblem, rotation="angle")
    assert np.abs(unknowns(exact) - unknowns(mip)).max() <= 1e-9


def test_arclength_keeps_the_exact_tangent():
    """Arc length reads the path's curvature from the iteration counts: exact tangent."""
    scene = with_options(bend45(P=600.0, elements=8, degree=2), path="arclength")
    problem = BeamProblem(scene)
    assert scene.solver.tangent == "mip" and not problem.uses_mip
    assert problem.predictor.unknowns == []


@pytest.mark.parametrize("problem_class", [BeamProblem, PlanarProblem])
def test_matrix_at_a_converged_state_is_the_exact_tangent(problem_class):
    """Linearised about itself (``anchor``), the "mip" matrix equals the exact derivative but
    for the gauge multiplier's curvature 2 mu I at each node's quaternion (3D: the planar
    "half-angle" problem has no gauge), which is small at an equilibrium; linearised about
    the unloaded state, it does not (so the comparison can fail)."""
    scene = straight_chain(
        lengths=[1.0, 1.0], elements=4, section=isotropic(EA=1e4), kinds=["revolute"],
        stiffness=0.5, force=(0.0, 0.5, 0.0),
    )  # fmt: skip
    matrices = {}
    for tangent in ("exact", "mip"):
        problem = problem_class(with_options(scene, tangent=tangent))
        solver = Solver(problem)
        assert solver.solve().converged
        x, A = solver._nlp.x, solver._nlp.A
        dolfinx.fem.petsc.assign(problem.unknowns, x)
        problem.predictor.anchor()
        solver.snes.computeJacobian(x, A, A)
        matrices[tangent] = dense(A)
    # the same state, the stresses predicted from the unloaded beams
    solution = [f.x.array.copy() for f in problem.unknowns]
    for f, x0 in zip(problem.unknowns, problem.reference_unknowns(), strict=True):
        f.x.array[:] = x0
    problem.predictor.anchor()
    for f, x1 in zip(problem.unknowns, solution, strict=True):
        f.x.array[:] = x1
    solver.snes.computeJacobian(x, A, A)
    off = dense(A)
    scale = np.abs(matrices["exact"]).max()
    difference = matrices["exact"] - matrices["mip"]
    curvature = np.diag(difference).copy()
    assert np.abs(difference - np.diag(curvature)).max() <= 1e-10 * scale
    nodes = sum(len(f.x.array) for f in problem.unknowns[: len(problem.groups)])
    size, _, rotation = problem.node_layout
    by_node = curvature[:nodes].reshape(-1, size)
    if problem.reduced:  # (no gauge)
        assert np.abs(curvature).max() <= 1e-10 * scale
    else:  # 2 mu w on the quaternion's four components, nothing elsewhere
        assert np.abs(curvature[nodes:]).max() <= 1e-14 * scale
        assert np.abs(np.delete(by_node, np.r_[rotation], axis=1)).max() <= 1e-14 * scale
        q = by_node[:, rotation]
        assert np.abs(q - q[:, :1]).max() <= 1e-12 * scale
        assert 1e-12 * scale < np.abs(q).max() <= 1e-8 * scale
    assert np.abs(off - matrices["exact"]).max() > 1e-6 * scale
