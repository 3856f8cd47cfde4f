"""Cases of one problem (``Solver.resolve``): other loads or stiffnesses, no new set-up.

From the reference configuration a case is a fresh solve to round-off; continuation from
the current state reaches the same equilibrium to the solver's tolerance. Against
published and closed-form answers: the 45-degree bend (Simo & Vu-Quoc's load levels, this
code's converged tips), the roll-up circle, Euler's column (its unstable mode counted past
P_cr) and the statics of hinges. A scene that is not a case of the problem is refused,
naming what differs, before anything changes.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from cases import bend45, cantilever, isotropic, straight_chain
from test_bend45 import CONVERGED

import fenicsbeam
from fenicsbeam.scene import SceneError, SolverOptions, scaled
from fenicsbeam.solver import Solver, discretise, solve

MESHES = Path(__file__).resolve().parents[2] / "meshes"


def tips(problem, scene):
    return np.concatenate([problem.end_state(ld.beam, ld.at)[0] for ld in scene.loads])


@pytest.mark.mpi
def test_bend_load_levels_against_converged_tips():
    """One problem solves the bend at 300, 450 and 600 (16 P2 elements: 3e-6 of the tip)."""
    solver = Solver(discretise(bend45(P=600.0, elements=16)))
    for start in ("reference", "current"):
        for P in (300.0, 450.0, 600.0):
            report = solver.resolve(bend45(P=P, elements=16), start=start)
            assert report.converged, report.message
            assert report.timings["compile"] == 0.0
            tip = solver.problem.end_state("bend", "end")[0]
            assert np.linalg.norm(tip - CONVERGED[P]) / np.linalg.norm(CONVERGED[P]) < 3e-6


@pytest.mark.mpi
@pytest.mark.parametrize(
    "name", ["bend45", "report_chain", "three_link_arm", "prismatic_cylindrical", "long_chain"]
)
def test_load_case_is_a_fresh_solve(name):
    """From the reference: a fresh solve's tips and iterations; continuation: its tips."""
    scene = fenicsbeam.load_scene(MESHES / f"{name}.toml")
    solver = Solver(discretise(scaled(scene, loads=0.5)))
    first = solver.solve()
    assert first.converged, first.message
    for factor in (1.0, 0.8):
        case = scaled(scene, loads=factor)
        problem, fresh = solve(case)
        assert fresh.converged, fresh.message
        expected = tips(problem, case)
        size = np.abs(expected).max()

        report = solver.resolve(case)
        assert report.converged, report.message
        assert report.newton_iterations == fresh.newton_iterations
        assert np.abs(tips(solver.problem, case) - expected).max() < 1e-12 * size

        solver.resolve(scaled(scene, loads=0.5))
        report = solver.resolve(case, start="current")
        assert report.converged, report.message
        assert np.abs(tips(solver.problem, case) - expected).max() < 1e-9 * size
        for joint in case.joints:  # the joints' constraints hold as in the fresh solve
            ours, theirs = solver.problem.joint_state(joint.name), problem.joint_state(joint.name)
            gaps = np.concatenate([ours.position_gap, ours.rotation_gap])
            assert np.abs(gaps).max() < 1e-9 * max(size, 1.0)
            assert np.allclose(ours.angle, theirs.angle, atol=1e-8)
            assert np.allclose(ours.slide, theirs.slide, atol=1e-8 * size)


@pytest.mark.mpi
def test_continued_steps_are_loose_relative_to_the_change_of_loads():
    """A continuation's unread steps stop at step_rtol of their share of the loads' change.

    The bend at 600, then at 603 in 5 steps from there: each step is one fifth of the
    change (0.5 %), not of the full load, so every step before the last takes Newton
    iterations and ends below step_rtol of it; the last is at rtol, the tip a fresh
    solve's to 1e-10.
    """
    solver = Solver(discretise(bend45(P=600.0, elements=16)))
    assert solver.solve().converged
    case = dataclasses.replace(bend45(P=603.0, elements=16), solver=SolverOptions(steps=5))
    report = solver.resolve(case, start="current")
    assert report.converged, report.message
    change = solver._path_scale
    assert change < 0.01 * solver.force_scale  # (the change of loads, not the whole load)
    *before, last = report.steps
    assert all(s.iterations > 0 and s.residual <= 1e-2 * change / 5 for s in before)
    problem, fresh = solve(case)
    assert fresh.converged, fresh.message
    tip, expected = (p.end_state("bend", "end")[0] for p in (solver.problem, problem))
    assert np.linalg.norm(tip - expected) / np.linalg.norm(expected) < 1e-10


@pytest.mark.mpi
def test_rollup_by_continuation_closes_the_circle():
    """M from pi EI/L (a half circle) to 2 pi EI/L by continuation: the tip at the clamp.

    At every step the moment is pi (1 + t) EI/L, so the tip is on the arc of radius EI/M:
    (sin M, 1 - cos M) / M for L = EI = 1.
    """
    half = cantilever(elements=16, degree=3, section=isotropic(), moment=(0.0, 0.0, math.pi))
    solver = Solver(discretise(half))
    assert solver.solve().converged
    tip = solver.problem.end_state("beam", "end")[0]
    assert np.allclose(tip, [0.0, 2 / math.pi, 0.0], atol=1e-8)
    path = []

    def on_step(step):
        M = math.pi * (1 + step.load_factor)
        exact = [math.sin(M) / M, (1 - math.cos(M)) / M, 0.0]
        path.append(np.linalg.norm(solver.problem.end_state("beam", "end")[0] - exact))

    report = solver.resolve(scaled(half, loads=2.0), start="current", on_step=on_step)
    assert report.converged, report.message
    assert len(path) == half.solver.steps and max(path) < 1e-7
    tip, frame = solver.problem.end_state("beam", "end")
    assert np.linalg.norm(tip) < 1e-7
    assert np.allclose(frame, np.eye(3)[:, [1, 2, 0]], atol=1e-7)


def test_distributed_force_and_free_end_moment_change():
    """Distributed force and moment scaled: the same tip as a fresh solve of the case."""
    base = cantilever(
        elements=8, degree=2, section=isotropic(), force=(0.0, 0.5, 0.2), moment=(0, 0.3, 0.4)
    )
    beam = dataclasses.replace(base.beams[0], force_per_length=(0.0, 0.0, -1.0))
    base = dataclasses.replace(base, beams=(beam,))
    solver = Solver(discretise(base))
    assert solver.solve().converged
    case = dataclasses.replace(
        scaled(base, loads=1.5), loads=(dataclasses.replace(base.loads[0], force=(0.0, 0.0, 0.0)),)
    )
    problem, fresh = solve(case)
    report = solver.resolve(case)
    assert report.converged and fresh.converged
    ours, theirs = solver.problem.end_state("beam", "end"), problem.end_state("beam", "end")
    assert np.allclose(ours[0], theirs[0], rtol=0, atol=1e-13)
    assert np.allclose(ours[1], theirs[1], rtol=0, atol=1e-13)


def test_not_a_load_case_is_refused_and_changes_nothing():
    scene = bend45(P=300.0)
    solver = Solver(discretise(scene))
    assert solver.solve().converged
    before = solver.problem.end_state("bend", "end")[0]
    bad = {
        "force_per_length": dataclasses.replace(
            scene, beams=(dataclasses.replace(scene.beams[0], force_per_length=(0, 0, 1.0)),)
        ),
        "a dead moment at a free end": dataclasses.replace(
            scene, loads=(dataclasses.replace(scene.loads[0], moment=(1.0, 0, 0)),)
        ),
        "'arc' differs": dataclasses.replace(
            scene,
            beams=(
                dataclasses.replace(
                    scene.beams[0], arc=dataclasses.replace(scene.beams[0].arc, radius=90.0)
                ),
            ),
        ),
        "'EA' must be > 0": dataclasses.replace(
            scene,
            beams=(
                dataclasses.replace(
                    scene.beams[0], section=dataclasses.replace(scene.beams[0].section, EA=0.0)
                ),
            ),
        ),
        "elements": dataclasses.replace(
            scene, beams=(dataclasses.replace(scene.beams[0], elements=9),)
        ),
        "degree": dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, degree=3)),
        "no beam named 'nowhere'": dataclasses.replace(
            scene, loads=(dataclasses.replace(scene.loads[0], beam="nowhere"),)
        ),
        "force must be 3 finite numbers": dataclasses.replace(
            scene, loads=(dataclasses.replace(scene.loads[0], force=(0, 0, math.nan)),)
        ),
    }
    for words, case in bad.items():
        with pytest.raises(SceneError, match=words):
            solver.resolve(case)
    with pytest.raises(ValueError, match="start must be"):
        solver.resolve(scene, start="middle")
    assert np.array_equal(solver.problem.end_state("bend", "end")[0], before)
    # options read at each solve may change
    more_steps = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, steps=20))
    report = solver.resolve(more_steps)
    assert report.converged and len(report.steps) == 20


def test_planar_problem_refuses_a_load_off_its_plane():
    scene = fenicsbeam.load_scene(MESHES / "three_link_arm.toml")
    problem = discretise(scene)
    assert type(problem).__name__ == "PlanarProblem"
    solver = Solver(problem)
    load = scene.loads[0]
    off = dataclasses.replace(scene, loads=(dataclasses.replace(load, force=(0, -20.0, 1.0)),))
    with pytest.raises(SceneError, match=rf"on '{load.beam}' end: force is out of the problem's"):
        solver.resolve(off)
    twice = dataclasses.replace(scene, loads=(dataclasses.replace(load, force=(0, -40.0, 0)),))
    assert solver.resolve(twice).converged


def test_failed_load_case_keeps_the_last_converged_step():
    """A continuation that fails after two steps stops with its reason; the state is the
    equilibrium of the loads at its last converged load factor."""
    scene = cantilever(elements=8, degree=2, section=isotropic(), force=(0.0, 1.0, 0.0))
    solver = Solver(discretise(scene))
    assert solver.solve().converged
    case = dataclasses.replace(
        scaled(scene, loads=5.0), solver=dataclasses.replace(scene.solver, steps=4, max_cuts=1)
    )

    def on_step(step):  # from the third step on, Newton may take one iteration only
        if step.load_factor >= 0.5 - 1e-12:
            solver.snes.setConvergenceTest(solver.convergence_test(max_iterations=1))

    report = solver.resolve(case, start="current", on_step=on_step)
    assert not report.converged and report.load_factor == 0.5
    assert "Newton failed at load factor 0.625 (last converged 0.5)" in report.message
    assert "after 1 step cuts: SNES DIVERGED_MAX_IT" in report.message
    problem, fresh = solve(scaled(scene, loads=3.0))  # halfway from 1 to 5
    assert fresh.converged
    expected = problem.end_state("beam", "end")[0]
    assert np.allclose(solver.problem.end_state("beam", "end")[0], expected, rtol=0, atol=1e-9)
    # the next load case starts afresh, with the scene's convergence test
    report = solver.resolve(scaled(scene, loads=5.0))
    assert report.converged, report.message


@pytest.mark.mpi
@pytest.mark.parametrize(
    "name, beam, load",
    [
        ("report_chain", "beam1", {"force": (0.0, 20.0, 5.0), "moment": (0.0, 0.0, 3.0)}),
        ("three_link_arm", "fore", {"force": (0.0, -5.0, 0.0), "moment": (0.0, 0.0, 0.5)}),
    ],
)
def test_loads_at_a_joint_change(name, beam, load):
    """A load at a joint's vertex (in the joint's integral) takes its new value."""
    scene = fenicsbeam.load_scene(MESHES / f"{name}.toml")
    at_joint = fenicsbeam.scene.Load(beam, "end", **load)
    base = dataclasses.replace(scene, loads=(*scene.loads, at_joint))
    solver = Solver(discretise(base))
    assert solver.solve().converged
    case = dataclasses.replace(base, loads=(*scene.loads, scaled(base, loads=-0.5).loads[-1]))
    problem, fresh = solve(case)
    assert fresh.converged, fresh.message
    report = solver.resolve(case)
    assert report.converged, report.message
    for b in (beam, case.loads[0].beam):
        ours, theirs = solver.problem.end_state(b, "end")[0], problem.end_state(b, "end")[0]
        assert np.allclose(ours, theirs, rtol=0, atol=1e-12 * np.abs(theirs).max())
    # and differs from the base case's (the joint load moved it)
    assert not np.allclose(
        problem.end_state(beam, "end")[0], solve(base)[0].end_state(beam, "end")[0]
    )


def test_load_case_check_names_the_table_at_fault():
    """Pure data (scene.check_case): the joint, support, beam or option that differs."""
    scene = fenicsbeam.load_scene(MESHES / "report_chain.toml")
    joint = dataclasses.replace(scene.joints[0], law="linear")
    cases = {
        r"report_chain.toml:\d+: \[\[joint\]\] 'elbow': 'law' differs": dataclasses.replace(
            scene, joints=(joint,)
        ),
        r"\[\[joint\]\] 'elbow': 'stiffness' must be >= 0": dataclasses.replace(
            scene, joints=(dataclasses.replace(scene.joints[0], stiffness=-1.0),)
        ),
        r"\[\[support\]\] #1: 'kind' differs": dataclasses.replace(
            scene, supports=(dataclasses.replace(scene.supports[0], kind="pivot"),)
        ),
        r"\[\[beam\]\] 'beam2': 'start' differs": dataclasses.replace(
            scene, beams=(scene.beams[0], dataclasses.replace(scene.beams[1], start=(0, 0, 1.0)))
        ),
        r"\[solver\] 'tangent' differs": dataclasses.replace(
            scene, solver=dataclasses.replace(scene.solver, tangent="exact")
        ),
        r"1 \[\[beam\]\] tables, the problem has 2": dataclasses.replace(
            scene, beams=scene.beams[:1]
        ),
    }
    for words, case in cases.items():
        with pytest.raises(SceneError, match=words):
            fenicsbeam.scene.check_case(scene, case)
    fenicsbeam.scene.check_case(scene, scaled(scene, loads=3.0))  # a load case


@pytest.mark.mpi
@pytest.mark.parametrize(
    "name", ["bend45", "three_link_arm", "prismatic_cylindrical", "long_chain"]
)
def test_stiffness_case_is_a_fresh_solve(name):
    """Sections, joint springs, pivot springs and end stops changed: a fresh solve's answer."""
    scene = fenicsbeam.load_scene(MESHES / f"{name}.toml")
    solver = Solver(discretise(scene))
    assert solver.solve().converged
    case = scaled(scene, sections=0.7, springs=0.7)
    joints = tuple(
        dataclasses.replace(j, max_slide=0.05) if j.max_slide is not None else j
        for j in case.joints
    )
    case = dataclasses.replace(case, joints=joints)
    problem, fresh = solve(case)
    assert fresh.converged, fresh.message
    expected = tips(problem, case)
    size = np.abs(expected).max()
    assert np.abs(tips(solver.problem, scene) - expected).max() > 1e-3 * size  # it moved
    report = solver.resolve(case)
    assert report.converged, report.message
    assert report.newton_iterations == fresh.newton_iterations
    assert np.abs(tips(solver.problem, case) - expected).max() < 1e-12 * size
    for joint in case.joints:
        ours, theirs = solver.problem.joint_state(joint.name), problem.joint_state(joint.name)
        assert abs(ours.slide - theirs.slide) < 1e-12 * size
        assert abs(ours.angle - theirs.angle) < 1e-10


@pytest.mark.mpi
@pytest.mark.parametrize("start", ["reference", "current"])
def test_soft_hinge_case_is_a_fresh_solve(start):
    """Three links: a free hinge j0 (solved through the solver's homotopy from stiffened
    hinges, whose base springs must be the case's) and a hinge j1 whose stiffness k goes from
    1 to 0.3, under a tip force and moment. The free hinge carries no moment, j1 the spring's
    k sin(angle); the answer is the fresh solve's."""

    def scene(k):
        chain = straight_chain(
            lengths=[1.0, 1.0, 1.0],
            elements=4,
            section=isotropic(EI=1.0, EA=1e4),
            kinds=["revolute", "revolute"],
            stiffness=0.0,
            force=(0.0, 0.5, 0.0),
            moment=(0.0, 0.0, 0.05),
        )
        return dataclasses.replace(
            chain, joints=(chain.joints[0], dataclasses.replace(chain.joints[1], stiffness=k))
        )

    solver = Solver(discretise(scene(1.0)))
    assert solver.solve().converged
    report = solver.resolve(scene(0.3), start=start)
    assert report.converged, report.message
    problem, fresh = solve(scene(0.3))
    assert fresh.converged, fresh.message
    ours, theirs = solver.problem.end_state("b2", "end")[0], problem.end_state("b2", "end")[0]
    assert np.allclose(ours, theirs, rtol=0, atol=1e-9)
    j0, j1 = (solver.problem.joint_state(name) for name in ("j0", "j1"))
    assert abs(j0.moment[2]) < 1e-9
    assert abs(j1.moment[2] - 0.3 * math.sin(j1.angle)) < 1e-9


def test_arc_length_and_stability_cases():
    """Arc length (the load factor an unknown) traces a case's path too, from the reference
    and by continuation; a case's steps count the unstable modes."""
    scene = bend45(P=600.0, elements=16)
    arc = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, path="arclength"))
    solver = Solver(discretise(scaled(arc, loads=0.5)))
    assert solver.solve().converged
    for start in ("reference", "current"):
        report = solver.resolve(arc, start=start)
        assert report.converged, report.message
        tip = solver.problem.end_state("bend", "end")[0]
        assert np.linalg.norm(tip - CONVERGED[600.0]) / np.linalg.norm(CONVERGED[600.0]) < 3e-6
        solver.resolve(scaled(arc, loads=0.5))
    # Euler's column (tests/verification/test_stability.py) from 0.5 to 1.5 P_cr by
    # continuation: no unstable mode below P_cr, one above, one bifurcation on the way
    from test_stability import column

    euler = math.pi**2 / 4
    solver = Solver(discretise(column(16, 2, 0.5 * euler)))
    assert solver.solve().converged
    report = solver.resolve(column(16, 2, 1.5 * euler), start="current")
    assert report.converged, report.message
    for step in report.steps:
        load = 0.5 + step.load_factor  # in units of the Euler load
        if abs(load - 1.0) > 1e-3:
            assert step.negative_eigenvalues == (0 if load < 1.0 else 1), (load, step)
    assert len(report.events) == 1 and "bifurcation" in report.events[0]


def test_a_constant_of_an_extension_changed_between_cases():
    """An energy added in UFL with a Constant (README "Extending the forms in UFL"): another
    value, the same scene re-solved on the same problem, is a fresh solve with that value."""
    import dolfinx.fem
    import ufl

    def foundation(k):
        def extend(problem):
            extend.k = dolfinx.fem.Constant(problem.beam_mesh.mesh, k)
            for g in problem.groups:
                problem.add_energy(0.5 * extend.k * ufl.dot(g.u, g.u) * problem.jac * g.dx)

        return extend

    scene = bend45(P=600.0)
    extend = foundation(40.0)
    problem = discretise(scene)
    extend(problem)
    solver = Solver(problem)
    assert solver.solve().converged
    before = problem.end_state("bend", "end")[0]
    extend.k.value = 80.0
    assert solver.resolve(scene).converged
    fresh, report = solve(scene, extend=foundation(80.0))
    assert report.converged
    tip = problem.end_state("bend", "end")[0]
    assert np.allclose(tip, fresh.end_state("bend", "end")[0], rtol=0, atol=1e-12)
    assert np.linalg.norm(tip - before) > 0.1
