"""Stress tests of numerical stability: many turns, extreme stiffness ratios, units.

Longer variants belong in benchmarks/. Soft and free joints are reached by continuation from
stiffened ones (fenicsbeam.solver.Solver._stiffened).
"""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from cases import BEND_SECTION, cantilever, isotropic, straight_chain  # noqa: E402

from fenicsbeam.scene import (  # noqa: E402
    Arc,
    Beam,
    Joint,
    Load,
    Scene,
    Section,
    SolverOptions,
    Support,
)
from fenicsbeam.solver import solve  # noqa: E402


@pytest.mark.mpi
def test_six_full_turns_in_the_plane():
    """End moment 12 pi EI / L winds the beam six times onto the same circle."""
    scene = cantilever(
        elements=96, degree=3, section=isotropic(), moment=(0.0, 0.0, 12 * math.pi), steps=24
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    tip, frame = problem.end_state("beam", "end")
    assert np.linalg.norm(tip) < 1e-7
    assert np.allclose(frame, np.eye(3)[:, [1, 2, 0]], atol=1e-6)


@pytest.mark.parametrize("tangent", ["mip", "exact"])
def test_a_quarter_turn_per_step_in_3d(tangent):
    """One turn in 4 load steps by the 3D problem. The "mip" matrix, without the gauge
    multiplier's curvature, takes each quarter turn in 6 iterations; with it (the exact
    tangent, and the "mip" one before) Newton blew up from the second iterate and every step
    was halved. The blown-up attempts stop at once (they ran to max_iterations: 175
    iterations wasted). The answer is the circle either way."""
    scene = cantilever(
        elements=16, degree=3, section=isotropic(), moment=(0.0, 0.0, 2 * math.pi), steps=4
    )
    options = dataclasses.replace(scene.solver, formulation="3d", tangent=tangent)
    scene = dataclasses.replace(scene, solver=options)
    problem, report = solve(scene)
    assert report.converged, report.message
    if tangent == "mip":
        assert len(report.steps) == 4 and report.failed_iterations == 0
        assert report.newton_iterations <= 28
    else:
        assert len(report.steps) == 8  # every step halved: 4 failed attempts
        assert 0 < report.failed_iterations < 4 * scene.solver.max_iterations / 2
    tip, _ = problem.end_state("beam", "end")
    assert np.linalg.norm(tip) < 1e-7


def test_six_full_turns_in_3d():
    """Moment 12 pi EI / L and an out-of-plane force: a six-turn helix, converging in h."""
    tips = []
    for n in (96, 192):
        scene = cantilever(
            elements=n,
            degree=2,
            section=isotropic(),
            moment=(0.0, 0.0, 12 * math.pi),
            force=(0.0, 0.0, 2.0),
            steps=48,
        )
        problem, report = solve(scene)
        assert report.converged, report.message
        tips.append(problem.end_state("beam", "end")[0])
    assert abs(tips[1][2]) > 1e-3
    assert np.linalg.norm(tips[1] - tips[0]) < 2e-5


@pytest.mark.mpi
@pytest.mark.parametrize("kappa", [1.0, 1e4, 1e8, 1e12])
def test_stiff_joints_tend_to_rigid(kappa):
    """Hinge stiffness up to 1e12 EI / L: converges, the spring law holds, and the tip
    tends to the rigid joint's: the hinge turns by m / kappa, moving the tip by ~ L m / kappa."""
    options = {"lengths": [1.0, 1.0], "elements": 4, "section": isotropic(EI=1.0, EA=1e4)}
    rigid, _ = solve(straight_chain(kinds=["rigid"], force=(0.0, 0.5, 0.0), **options))
    scene = straight_chain(kinds=["revolute"], stiffness=kappa, force=(0.0, 0.5, 0.0), **options)
    problem, report = solve(scene)
    assert report.converged, report.message
    state = problem.joint_state("j0")
    moment = state.moment[2]
    assert abs(kappa * math.sin(state.angle) - moment) < 1e-9 * abs(moment)
    gap = np.linalg.norm(problem.end_state("b1", "end")[0] - rigid.end_state("b1", "end")[0])
    if kappa >= 1e4:
        assert gap < 2 * moment / kappa + 1e-10


@pytest.mark.mpi
def test_metres_and_millimetres_give_the_same_answer():
    """The 45-degree bend in length units L and 1000 L (EI scales by 1e6): same shape."""
    tips = []
    for scale in (1.0, 1000.0):
        s = BEND_SECTION
        section = Section(
            EA=s.EA,
            GA1=s.GA1,
            GA2=s.GA2,
            GJ=s.GJ * scale**2,
            EI1=s.EI1 * scale**2,
            EI2=s.EI2 * scale**2,
        )
        arc = Arc(radius=100.0 * scale, angle=45.0, direction=(1.0, 0, 0), axis=(0, 0, 1.0))
        scene = Scene(
            beams=(Beam("bend", 16, (0.0, 0.0, 0.0), section, arc=arc),),
            supports=(Support("bend", "start", "clamp"),),
            loads=(Load("bend", "end", force=(0.0, 0.0, 600.0)),),
            solver=SolverOptions(degree=2, steps=12),
        )
        problem, report = solve(scene)
        assert report.converged
        tips.append(problem.end_state("bend", "end")[0] / scale)
    assert np.linalg.norm(tips[0] - tips[1]) / np.linalg.norm(tips[0]) < 1e-10


def hinged_link(kappa: float) -> Scene:
    """A clamped link and a second one on a hinge of stiffness kappa, a transverse tip force."""
    return straight_chain(
        lengths=[1.0, 1.0],
        elements=4,
        section=isotropic(EI=1.0, EA=1e4),
        kinds=["revolute"],
        stiffness=kappa,
        force=(0.0, 0.5, 0.0),
    )


@pytest.mark.mpi
@pytest.mark.parametrize("kappa", [0.0, 1e-8])
def test_free_hinge_aligns_the_link_with_the_force(kappa):
    """Zero (or 1e-8 EI/L) hinge stiffness and a transverse tip force: an equilibrium exists
    (the link turns to carry the force axially, almost no moment at the hinge) and is found,
    by continuation from stiffened hinges."""
    problem, report = solve(hinged_link(kappa))
    assert report.converged, report.message
    state = problem.joint_state("j0")
    tip, _ = problem.end_state("b1", "end")
    joint, _ = problem.end_state("b1", "start")
    assert abs(state.moment[2] - kappa * math.sin(state.angle)) < 1e-9
    link = (tip - joint) / np.linalg.norm(tip - joint)
    # the spring's moment kappa sin(phi) is carried by the force's lever arm
    assert np.allclose(link, [0.0, 1.0, 0.0], atol=1e-9 + 4 * kappa)
    assert state.angle > 1.0


@pytest.mark.mpi
@pytest.mark.parametrize("kappa", [1e-5, 1e-4, 1e-3])
def test_soft_hinge_finds_the_stable_branch_in_every_formulation(kappa):
    """A soft hinge (kappa EI/L) and a transverse tip force: Newton's first step from the
    straight chain turns the link by the linear response, F L / kappa = 100 to 10 000 rad.
    The planar angle problems used to end there on the branch with the link against the
    force; the first load step now goes through the stiffened springs' homotopy. Statics of
    the second link: the hinge carries the tip force's moment about it, kappa sin(angle),
    with the link along the force; the planar problems give the 3D answer."""
    tips = {}
    for formulation in ("3d", "planar", "planar-angle", "planar-quaternion"):
        scene = hinged_link(kappa)
        options = SolverOptions(degree=2, steps=5, formulation=formulation)
        problem, report = solve(
            Scene(scene.beams, scene.supports, scene.loads, scene.joints, options)
        )
        assert report.converged, report.message
        tip, joint = (problem.end_state("b1", at)[0] for at in ("end", "start"))
        state = problem.joint_state("j0")
        lever = np.cross(tip - joint, [0.0, 0.5, 0.0])[2]
        assert abs(state.moment[2] - lever) < 1e-9
        assert abs(state.moment[2] - kappa * math.sin(state.angle)) < 1e-9
        assert (tip - joint)[1] > 0.99 * np.linalg.norm(tip - joint)  # with the force
        tips[formulation] = tip
    for formulation in ("planar", "planar-quaternion"):  # the 3D discretisation
        assert np.allclose(tips[formulation], tips["3d"], rtol=0, atol=1e-10), formulation
    # (the angle interpolated: another discretisation, the same limit)
    assert np.allclose(tips["planar-angle"], tips["3d"], rtol=0, atol=1e-5)


@pytest.mark.mpi
def test_the_homotopy_stages_before_the_last_stop_at_step_rtol():
    """One load step through the stiffened springs' homotopy (a hinge of 1e-3 EI/L, a swing
    of 1000 rad): its stages before the last stop at step_rtol, the last at rtol. The same
    equilibrium as with every stage solved to rtol (1e-10), in fewer Newton iterations."""
    runs = []
    for step_rtol in (1e-2, 0.0):
        scene = hinged_link(1e-3)
        options = SolverOptions(degree=2, steps=1, step_rtol=step_rtol)
        problem, report = solve(dataclasses.replace(scene, solver=options))
        assert report.converged, report.message
        runs.append((problem.end_state("b1", "end")[0], report))
    (loose, loose_report), (tight, tight_report) = runs
    assert np.allclose(loose, tight, rtol=0, atol=1e-10)
    assert loose_report.steps[0].residual <= 1e-9  # (the last stage: rtol's, or round-off)
    assert loose_report.newton_iterations < tight_report.newton_iterations


@pytest.mark.mpi
@pytest.mark.parametrize(
    ("law", "force", "kappa"),
    [("sine", 0.5, 3e-2), ("sine", 2.0, 1e-2), ("linear", 0.5, 1e-2), ("linear", 10.0, 5e-2)],
)
def test_moderately_soft_hinge_ends_on_the_stable_branch(law, force, kappa):
    """Hinges of 0.01-0.05 EI/L under 0.5-10 EI/L^2 (a swing F L / k of 17-1000 rad): the
    planar problem ended with the link against the force or wound a turn further (another
    equilibrium with the linear law), the 3D one against the force in two of these; with
    Newton's steps limited to 0.75 rad of turn both end on the stable branch, alike."""
    tips = {}
    for formulation in ("auto", "3d"):
        scene = straight_chain(
            lengths=[1.0, 1.0], elements=4, section=isotropic(EI=1.0, EA=1e4),
            kinds=["revolute"], stiffness=kappa, law=law, force=(0.0, force, 0.0),
        )  # fmt: skip
        solver = dataclasses.replace(scene.solver, formulation=formulation)
        problem, report = solve(dataclasses.replace(scene, solver=solver))
        assert report.converged, report.message
        state = problem.joint_state("j0")
        tip, _ = problem.end_state("b1", "end")
        joint, _ = problem.end_state("b1", "start")
        assert tip[1] - joint[1] > 0.9  # along the force, not against it
        assert -math.pi < state.angle < math.pi  # not a turn further
        spring = kappa * (math.sin(state.angle) if law == "sine" else state.angle)
        lever = float(np.cross(tip - joint, (0.0, force, 0.0))[2])
        assert abs(state.moment[2] - spring) < 1e-9
        assert abs(state.moment[2] - lever) < 1e-9 * force
        tips[formulation] = tip
    assert np.linalg.norm(tips["auto"] - tips["3d"]) < 1e-8


@pytest.mark.mpi
def test_five_soft_links_all_turn_with_the_force():
    """Five links on hinges of 0.1 EI/L under 10 EI/L^2: with Newton's turns limited to a
    radian the planar problem ended with the last link folded back against the force (an
    unstable equilibrium of the sine law, 2 short of the tip's height); at 0.75 rad every
    link follows the force, planar and 3D alike."""
    tips = {}
    for formulation in ("auto", "3d"):
        scene = straight_chain(
            lengths=[1.0] * 5, elements=4, section=isotropic(EI=1.0, EA=1e4),
            kinds=["revolute"] * 4, stiffness=0.1, force=(0.0, 10.0, 0.0),
        )  # fmt: skip
        solver = dataclasses.replace(scene.solver, formulation=formulation)
        problem, report = solve(dataclasses.replace(scene, solver=solver))
        assert report.converged, report.message
        for b in range(1, 5):
            start, _ = problem.end_state(f"b{b}", "start")
            end, _ = problem.end_state(f"b{b}", "end")
            assert end[1] - start[1] > 0.99  # along the force
        tips[formulation] = problem.end_state("b4", "end")[0]
    assert np.linalg.norm(tips["auto"] - tips["3d"]) < 1e-8


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["prismatic", "cylindrical"])
def test_a_slide_of_ten_thousand_lengths(kind):
    """An axial spring of 1e-4 and a unit axial force: the slide is F / k = 1e4 L. The
    residual's round-off grows with the coordinates, and with a floor of the scene's size
    Newton stalled at 4016 L after 8 step cuts; the floor now follows the displacements."""
    options = {"axial_stiffness": 1e-4} if kind == "cylindrical" else {"stiffness": 1e-4}
    scene = straight_chain(
        lengths=[1.0, 1.0], elements=4, section=isotropic(EI=1.0, EA=1e4), kinds=[kind],
        axis=(1.0, 0.0, 0.0), force=(1.0, 0.0, 0.0), **options,
    )  # fmt: skip
    problem, report = solve(scene)
    assert report.converged, report.message
    assert report.failed_iterations == 0
    assert abs(problem.joint_state("j0").slide - 1e4) < 1e-8


def test_soft_swing_is_the_linear_turn_of_the_softest_spring():
    """Solver's cue for the homotopy: the reference moment about a soft spring over k."""
    from fenicsbeam.solver import discretise

    scene = straight_chain(
        lengths=[1.0, 2.0],
        elements=2,
        section=isotropic(EI=1.0, EA=1e4),
        kinds=["revolute"],
        stiffness=1e-3,
        force=(0.0, 0.5, 0.0),
        moment=(0.0, 0.0, 0.1),
    )
    # the tip force 2 from the hinge, and the moment, about z: (2 x 0.5 + 0.1) / 1e-3
    assert discretise(scene).soft_swing() == pytest.approx(1100.0, rel=1e-12)
    stiff = dataclasses.replace(scene.joints[0], stiffness=1.0)
    assert discretise(dataclasses.replace(scene, joints=(stiff,))).soft_swing() == 0.0
    held = dataclasses.replace(
        scene, supports=(*scene.supports, Support("b1", "end", "pivot", axis=(0, 0, 1.0)))
    )
    assert discretise(held).soft_swing() == 0.0  # held beyond the hinge: no swing
    free = dataclasses.replace(scene.joints[0], stiffness=0.0)
    assert discretise(dataclasses.replace(scene, joints=(free,))).soft_swing() == math.inf
    # three links, the tip force 2 from the first hinge and 1 from the second: 2 x 0.5 / k
    three = straight_chain(
        lengths=[1.0, 1.0, 1.0],
        elements=2,
        section=isotropic(EI=1.0, EA=1e4),
        kinds=["revolute", "revolute"],
        stiffness=1e-3,
        force=(0.0, 0.5, 0.0),
    )
    assert discretise(three).soft_swing() == pytest.approx(1000.0, rel=1e-12)
    # a weight f per length on a free pivot: the whole chain's, f L^2 / 2 about the pivot
    weight = Beam(
        "w", 2, (0.0, 0, 0), isotropic(EI=1.0), end=(2.0, 0, 0), force_per_length=(0, -1.0, 0)
    )
    pivot = Support("w", "start", "pivot", axis=(0, 0, 1.0), stiffness=1e-4)
    hanging = Scene((weight,), (pivot,), (), (), SolverOptions(2, 4))
    assert discretise(hanging).soft_swing() == pytest.approx(2.0 / 1e-4, rel=1e-12)


@pytest.mark.mpi
def test_chain_on_a_free_pivot_hangs_under_gravity():
    """Three links on a spring-less pivot and free hinges, horizontal, under their weight f:
    they hang straight down, link k stretched by the weight below it (exact: v3 - 1 = N/EA)."""
    EA, f = 1e5, 1.0
    section = Section(EA=EA, GA1=EA, GA2=EA, GJ=10.0, EI1=10.0, EI2=10.0)
    beams = tuple(
        Beam(
            f"l{i}", 4, (float(i), 0, 0), section, end=(i + 1.0, 0, 0), force_per_length=(0, -f, 0)
        )
        for i in range(3)
    )
    joints = tuple(
        Joint(f"j{i}", "revolute", f"l{i}", f"l{i + 1}", axis=(0, 0, 1.0)) for i in range(2)
    )
    pivot = Support("l0", "start", "pivot", axis=(0, 0, 1.0))
    problem, report = solve(Scene(beams, (pivot,), (), joints, SolverOptions(2, 4)))
    assert report.converged, report.message
    depth = 0.0
    for i in range(3):
        depth += 1.0 + f * (3 - i - 0.5) / EA  # mean tension of link i over EA
        end, _ = problem.end_state(f"l{i}", "end")
        assert np.allclose(end, [0.0, -depth, 0.0], atol=1e-10)


def _two_links(kind: str, load: Load, *, max_cuts: int = 3) -> Scene:
    """A link on a support and a second link on a joint, nothing with a spring."""
    section = isotropic()
    beams = (
        Beam("arm", 4, (0.0, 0.0, 0.0), section, end=(1.0, 0.0, 0.0)),
        Beam("hand", 4, (1.0, 0.0, 0.0), section, end=(2.0, 0.0, 0.0)),
    )
    support = (
        Support("arm", "start", "pivot", axis=(0.0, 0.0, 1.0))
        if kind == "pivot"
        else Support("arm", "start", "clamp")
    )
    joint = Joint(
        "wrist", "rigid" if kind == "pivot" else kind, "arm", "hand",
        axis=None if kind == "pivot" else (1.0, 0.0, 0.0) if kind == "prismatic" else (0, 0, 1.0),
    )  # fmt: skip
    return Scene(
        beams=beams, supports=(support,), loads=(load,), joints=(joint,),
        solver=SolverOptions(degree=2, steps=2, max_cuts=max_cuts, max_iterations=15),
    )  # fmt: skip


@pytest.mark.mpi
@pytest.mark.parametrize(
    ("kind", "load", "free"),
    [
        ("pivot", Load("hand", "end", moment=(0.0, 0.0, 1.0)), "pivot at the start of beam 'arm'"),
        ("revolute", Load("hand", "end", moment=(0.0, 0.0, 1.0)), "revolute joint 'wrist'"),
        ("prismatic", Load("hand", "end", force=(1.0, 0, 0)), "prismatic joint 'wrist' (slide)"),
    ],
)
def test_mechanism_without_equilibrium_names_the_free_motion(kind, load, free):
    """A moment on a spring-less pivot or hinge, a pull on a spring-less slide: no
    equilibrium; the solve stops and says which pivot or joint is free."""
    problem, report = solve(_two_links(kind, load))
    assert not report.converged
    assert "mechanism" in report.message and free in report.message, report.message
    assert report.load_factor < 1e-2
    # the unknowns hold the last converged state: the unloaded one
    assert np.allclose(problem.end_state("hand", "end")[0], (2.0, 0.0, 0.0), atol=1e-12)


def test_a_mechanism_with_an_equilibrium_is_not_flagged():
    """A spring-less hinge under a force along the link: the same structure, at rest."""
    problem, report = solve(_two_links("revolute", Load("hand", "end", force=(1.0, 0, 0))))
    assert report.converged and report.message == ""


@pytest.mark.mpi
@pytest.mark.parametrize("slenderness", [10.0, 3e5])
def test_thick_and_extremely_slender_cantilevers(slenderness):
    """L/h = 10 (EA/EI = 1200: shear and stretch matter) and L/h = 3e5 (EA/EI = 1.1e12):
    both converge, and the tip of PL^2/EI = 2 matches the extensible, shearable Reissner
    rod (shooting) to the accuracy of a moderate slenderness: no locking."""
    from references import shearable_elastica_tip

    ratio = 12 * slenderness**2
    section = isotropic(EI=1.0, EA=ratio, GA=ratio * 5 / 12)
    scene = cantilever(elements=16, degree=3, section=section, force=(0.0, 2.0, 0.0), steps=10)
    problem, report = solve(scene)
    assert report.converged, report.message
    tip, _ = problem.end_state("beam", "end")
    assert np.allclose(tip[:2], shearable_elastica_tip(2.0, ratio, ratio * 5 / 12), atol=3e-7)


@pytest.mark.parametrize(("formulation", "elements"), [("auto", 2000), ("3d", 5000)])
def test_a_long_p3_cantilever_converges_at_its_round_off_floor(formulation, elements):
    """P3 elements in their thousands (a tip force out of the beam's axis, in one load step;
    "auto": the planar problem): the residual of the last iterations stagnates at 1100
    (planar) and 1700 (3D) floors, the estimate's constant not being this discretisation's,
    Newton's steps below 1e-10 of x. It converges there, in the iterations of a coarse beam,
    to the tip of 200 elements (1e-13 measured), instead of failing after eight cuts."""
    from fenicsbeam.solver import Solver, discretise

    tips, reports = {}, {}
    for n in (200, elements):
        scene = cantilever(elements=n, degree=3, section=isotropic(), force=(0, 2, 0.3), steps=1)
        scene = dataclasses.replace(
            scene, solver=dataclasses.replace(scene.solver, formulation=formulation)
        )
        solver = Solver(discretise(scene))
        reports[n] = solver.solve()
        assert reports[n].converged, reports[n].message
        tips[n] = solver.problem.end_state("beam", "end")[0]
    assert reports[elements].steps[-1].residual > 1e3 * solver._round_off_floor()  # (not at_floor)
    assert reports[elements].newton_iterations == reports[200].newton_iterations == 7
    assert np.abs(tips[elements] - tips[200]).max() < 1e-11
