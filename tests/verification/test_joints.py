"""Joints: MODEL.md eqs. (12)-(37) against closed forms, one beam, and their own reactions.

Every test also checks that the joint's kinematic conditions hold to solver tolerance.
"""

import math

import numpy as np
import pytest
from cases import isotropic, straight_chain

from fenicsbeam.scene import Section
from fenicsbeam.solver import solve

FLEX = isotropic(EI=1.0, EA=1e4)


def stiff(EI: float) -> Section:
    return Section(EA=1e3 * EI, GA1=1e3 * EI, GA2=1e3 * EI, GJ=EI, EI1=EI, EI2=EI)


def check_constraints(problem, tol: float = 1e-10) -> None:
    for j in problem.scene.joints:
        state = problem.joint_state(j.name)
        assert np.all(np.abs(state.position_gap) < tol), (j.name, state.position_gap)
        assert np.all(np.abs(state.rotation_gap) < tol), (j.name, state.rotation_gap)


def root(f, lo: float, hi: float) -> float:
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.mpi
@pytest.mark.parametrize("law", ["sine", "linear"])
def test_revolute_spring_between_stiff_links(law):
    """Link 1 clamped, link 2 on a hinge (axis z) with spring kappa, tip force P along y.

    Rigid links: kappa sin(phi) = P L cos(phi) (sine law) or kappa phi = P L cos(phi)
    (linear law). The links' own flexibility perturbs this by O(P L^2 / EI): the error falls
    as 1 / EI.
    """
    P, kappa, L = 1.0, 2.0, 1.0
    law_moment = math.sin if law == "sine" else (lambda phi: phi)
    phi = root(lambda a: kappa * law_moment(a) - P * L * math.cos(a), 0.0, math.pi / 2)
    errors = []
    for EI in (1e3, 1e4):
        scene = straight_chain(
            lengths=[L, L],
            elements=4,
            section=stiff(EI),
            kinds=["revolute"],
            stiffness=kappa,
            law=law,
            force=(0.0, P, 0.0),
        )
        problem, report = solve(scene)
        assert report.converged, report.message
        check_constraints(problem)
        errors.append(abs(problem.joint_state("j0").angle - phi))
    assert errors[1] < 2e-4
    assert 7 < errors[0] / errors[1] < 13  # O(1 / EI)


@pytest.mark.mpi
@pytest.mark.parametrize("kinds", [["rigid"], ["rigid", "rigid", "rigid"]])
def test_rigid_joints_reproduce_one_beam(kinds):
    load = {"force": (0.3, 2.0, -0.7), "moment": (0.4, -0.2, 0.5)}
    n = len(kinds) + 1
    chain = straight_chain(
        lengths=[1.0 / n] * n, elements=8 // n, section=FLEX, kinds=kinds, **load
    )
    one = straight_chain(lengths=[1.0], elements=8, section=FLEX, kinds=[], **load)
    problem, report = solve(chain)
    assert report.converged
    check_constraints(problem)
    single, _ = solve(one)
    tip, frame = problem.end_state(f"b{n - 1}", "end")
    tip1, frame1 = single.end_state("b0", "end")
    assert np.linalg.norm(tip - tip1) < 1e-10
    assert np.linalg.norm(frame - frame1) < 1e-10


@pytest.mark.mpi
def test_revolute_tends_to_rigid():
    load = {"force": (0.3, 2.0, -0.7), "moment": (0.4, -0.2, 0.5)}
    rigid, _ = solve(
        straight_chain(lengths=[0.5, 0.5], elements=4, section=FLEX, kinds=["rigid"], **load)
    )
    tip_rigid = rigid.end_state("b1", "end")[0]
    errors = []
    for kappa in (1e3, 1e4):
        problem, report = solve(
            straight_chain(
                lengths=[0.5, 0.5],
                elements=4,
                section=FLEX,
                kinds=["revolute"],
                stiffness=kappa,
                **load,
            )
        )
        assert report.converged
        check_constraints(problem)
        errors.append(np.linalg.norm(problem.end_state("b1", "end")[0] - tip_rigid))
    assert 7 < errors[0] / errors[1] < 13  # O(1 / kappa)


@pytest.mark.mpi
@pytest.mark.parametrize("axis_frame", ["parent", "global"])
def test_prismatic_slides_force_over_stiffness(axis_frame):
    F, kappa, EA = 3.0, 40.0, 1e4
    scene = straight_chain(
        lengths=[1.0, 1.0],
        elements=4,
        section=isotropic(EA=EA),
        kinds=["prismatic"],
        axis=(1.0, 0.0, 0.0),
        stiffness=kappa,
        force=(F, 0.0, 0.0),
        axis_frame=axis_frame,
    )
    problem, report = solve(scene)
    assert report.converged
    check_constraints(problem)
    state = problem.joint_state("j0")
    assert abs(state.slide - F / kappa) < 1e-12
    tip, _ = problem.end_state("b1", "end")
    assert abs(tip[0] - (2.0 + F / kappa + 2 * F / EA)) < 1e-12  # slide + both stretches
    assert np.allclose(state.force, [F, 0.0, 0.0], atol=1e-12)


@pytest.mark.mpi
def test_cylindrical_turns_and_slides():
    """Torque T about the axis x and axial force F: angle from the spring law, slide F / k."""
    T, F, kr, ka = 0.5, 2.0, 1.5, 20.0
    scene = straight_chain(
        lengths=[1.0, 1.0],
        elements=4,
        section=stiff(1e3),
        kinds=["cylindrical"],
        axis=(1.0, 0.0, 0.0),
        force=(F, 0.0, 0.0),
        moment=(T, 0.0, 0.0),
        rotational_stiffness=kr,
        axial_stiffness=ka,
    )
    problem, report = solve(scene)
    assert report.converged
    check_constraints(problem)
    state = problem.joint_state("j0")
    assert abs(state.slide - F / ka) < 1e-12
    # torsion of the links (GJ = 1e3) does not change the joint moment: kr sin(phi) = T
    assert abs(state.angle - math.asin(T / kr)) < 1e-12


@pytest.mark.mpi
def test_spherical_spring_under_moment():
    """Ball joint with spring kappa (1 - cos phi) under a dead moment M: kappa sin phi = |M|."""
    M, kappa = np.array([0.3, -0.4, 1.2]), 2.0
    scene = straight_chain(
        lengths=[1.0, 1.0],
        elements=4,
        section=stiff(1e4),
        kinds=["spherical"],
        stiffness=kappa,
        moment=tuple(M),
    )
    problem, report = solve(scene)
    assert report.converged
    check_constraints(problem)
    state = problem.joint_state("j0")
    assert abs(state.angle - math.asin(np.linalg.norm(M) / kappa)) < 1e-9
    assert np.allclose(state.moment, M, atol=1e-10)
    assert np.allclose(state.force, 0.0, atol=1e-10)


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["rigid", "revolute", "spherical", "cylindrical", "prismatic"])
def test_reactions_are_the_resultants_beyond_the_joint(kind):
    """n and m at the joint = the tip load's force and its moment about the joint."""
    F, M = np.array([0.2, 0.5, -0.3]), np.array([0.1, 0.05, -0.2])
    scene = straight_chain(
        lengths=[1.0, 1.0],
        elements=4,
        section=FLEX,
        kinds=[kind],
        axis=(0.0, 0.0, 1.0),
        stiffness=3.0,
        force=tuple(F),
        moment=tuple(M),
        **({"rotational_stiffness": 3.0, "axial_stiffness": 3.0} if kind == "cylindrical" else {}),
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    check_constraints(problem)
    state = problem.joint_state("j0")
    tip, _ = problem.end_state("b1", "end")
    joint, _ = problem.end_state("b1", "start")
    assert np.allclose(state.force, F, atol=1e-10)
    assert np.allclose(state.moment, np.cross(tip - joint, F) + M, atol=1e-10)


@pytest.mark.mpi
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_prismatic_end_stops(sign):
    """Beyond the stop the slide stays at max_slide and the stop takes F - kappa max_slide;
    below it the stop is released."""
    kappa, limit = 10.0, 0.1
    for F, expected in ((2.0, limit), (0.5, 0.05)):
        scene = straight_chain(
            lengths=[1.0, 1.0],
            elements=2,
            section=isotropic(EA=1e6),
            kinds=["prismatic"],
            axis=(1.0, 0.0, 0.0),
            stiffness=kappa,
            force=(sign * F, 0.0, 0.0),
            max_slide=limit,
        )
        problem, report = solve(scene)
        assert report.converged, report.message
        check_constraints(problem)
        state = problem.joint_state("j0")
        assert abs(state.slide - sign * expected) < 1e-12
        assert np.allclose(state.force, [sign * F, 0.0, 0.0], atol=1e-10)


@pytest.mark.mpi
@pytest.mark.parametrize("axis_frame", ["parent", "global"])
def test_prismatic_axis_fixed_or_carried_by_the_parent(axis_frame):
    """A transverse load turns the parent's end: the slide follows the parent's axis d3
    ("parent", exact) or stays along x ("global", the report's first approximation)."""
    scene = straight_chain(
        lengths=[1.0, 1.0],
        elements=4,
        section=isotropic(EA=1e4),
        kinds=["prismatic"],
        axis=(1.0, 0.0, 0.0),
        stiffness=2.0,
        force=(1.0, 0.4, 0.2),
        axis_frame=axis_frame,
    )
    problem, report = solve(scene)
    assert report.converged
    check_constraints(problem)
    rp, frame_p = problem.end_state("b0", "end")
    rc, _ = problem.end_state("b1", "start")
    gap = rc - rp
    axis = frame_p[:, 2] if axis_frame == "parent" else np.array([1.0, 0.0, 0.0])
    assert np.linalg.norm(np.cross(gap, axis)) < 1e-12
    assert np.linalg.norm(gap) > 0.1 and np.linalg.norm(np.cross(frame_p[:, 2], [1, 0, 0])) > 0.05
    assert abs(problem.joint_state("j0").slide - gap @ axis) < 1e-12
