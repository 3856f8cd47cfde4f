"""A chain's block forms hold the integrals their unknowns appear in, and no others."""

import dataclasses
import sys
from pathlib import Path

import pytest
import ufl
from ufl.algorithms import expand_derivatives

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_planar import SCENES  # noqa: E402

from fenicsbeam.problem import BeamProblem  # noqa: E402


def _nonzero(form: ufl.Form | None) -> set[tuple[str, object]]:
    """(integral type, subdomain) of the integrals left once the derivatives are taken."""
    if form is None:
        return set()
    return {(i.integral_type(), i.subdomain_id()) for i in expand_derivatives(form).integrals()}


@pytest.mark.parametrize("tangent", ["mip", "exact"])
def test_blocks_hold_the_integrals_of_their_unknowns(tangent: str) -> None:
    """Each residual and Newton-matrix block of the report's chain (two groups and the
    joint's multipliers) is the derivative of only the Lagrangian's integrals that contain
    its unknowns: differentiated, it has the nonzero integrals of the derivative of the
    whole Lagrangian, and nothing else is carried: a group's rows integrate over its own
    cells only, and the blocks between the groups and the multipliers' rows over the
    joint (interior facets) only."""
    scene = SCENES["report_chain"]()
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, tangent=tangent))
    problem = BeamProblem(scene)
    F = problem.residual()
    J = problem.jacobian(F)
    G, unknowns = len(problem.groups), problem.form_unknowns
    assert G == 2 and len(unknowns) == 3 and problem.uses_mip == (tangent == "mip")

    def whole(strain: bool) -> ufl.Form:
        """The Lagrangian as one form (what every block was the derivative of before)."""
        terms = [*(problem.strain_energy if strain else []), problem.other_energy, problem.gauge]
        return ufl.Form([itg for t in terms if t is not None for itg in t.integrals()])

    for i, f in enumerate(unknowns):
        test = ufl.TestFunction(f.function_space)
        assert problem.virtual_work[i] is None  # (no moments in this scene)
        full = ufl.derivative(whole(True), f, test)
        assert _nonzero(F[i]) == _nonzero(full)
        assert len(F[i].integrals()) < len(full.integrals())  # the other blocks' terms left out
        if i < G:
            assert {s for t, s in _nonzero(F[i]) if t == "cell"} == {i}
        else:
            assert {t for t, _ in _nonzero(F[i])} == {"interior_facet"}
        full_rest = ufl.derivative(whole(tangent == "exact"), f, test)
        for j, g in enumerate(unknowns):
            expected = _nonzero(ufl.derivative(full_rest, g, ufl.TrialFunction(g.function_space)))
            if tangent == "mip" and i == j < G:
                expected |= _nonzero(problem._strain_tangent(i))
            if J[i][j] is None:  # a zero block: nothing to leave out
                assert not expected, (i, j)
                continue
            assert _nonzero(J[i][j]) == expected, (i, j)
            if i != j:
                assert {t for t, _ in _nonzero(J[i][j])} == {"interior_facet"}, (i, j)


@pytest.mark.parametrize("formulation", ["3d", "planar"])
def test_what_no_form_needs_is_made_when_read(formulation: str) -> None:
    """A set-up builds none of the groups' derived quantities (the current frame, the
    internal forces and, in the plane, the 3D quantities); read, they are the model's: in
    the reference state the frame is the reference frame and the forces vanish."""
    from mpi4py import MPI

    import dolfinx.fem

    from fenicsbeam import kinematics as kin
    from fenicsbeam.solver import Solver, discretise

    scene = SCENES["report_chain"]()
    scene = dataclasses.replace(
        scene, solver=dataclasses.replace(scene.solver, formulation=formulation)
    )
    problem = discretise(scene, MPI.COMM_WORLD)
    Solver(problem)
    assert problem.groups and all("_derived" not in vars(g) for g in problem.groups)

    def integral(density) -> float:  # (on the group's cells of the parent mesh)
        form = dolfinx.fem.form(density * problem.jac * g.dx, entity_maps=problem.entity_maps)
        return MPI.COMM_WORLD.allreduce(dolfinx.fem.assemble_scalar(form))

    for g in problem.groups:
        gap = g.Lambda - kin.rotation_matrix(g.reference.q0)
        size = integral(ufl.as_ufl(1.0))
        assert size > 0.1
        assert integral(ufl.inner(gap, gap)) < 1e-24 * size
        assert integral(ufl.inner(g.n, g.n) + ufl.inner(g.m, g.m)) < 1e-20 * size
        assert "_derived" in vars(g)
        if formulation == "planar":
            assert g.u.ufl_shape == (3,) and g.q.ufl_shape == (4,)
