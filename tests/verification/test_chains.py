"""Chains and trees: invariance under rotation, planarity, branching, and MPI = serial."""

import math

from mpi4py import MPI

import numpy as np
import pytest
from cases import isotropic

from fenicsbeam.scene import Beam, Joint, Load, Scene, SolverOptions, Support
from fenicsbeam.solver import solve

SECTION = isotropic(EI=1.0, EA=1e4)


def rotation(axis, angle) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def kinked_arm(R: np.ndarray | None = None, comm=MPI.COMM_WORLD, elements: int = 6):
    """An L-shaped planar arm: clamped link along x, revolute elbow (axis z), link along y,
    a rigid kink to a third link along x, tip force and moment in the x-y plane."""

    R = np.eye(3) if R is None else R

    def p(x):
        return tuple(R @ np.asarray(x, dtype=float))

    beams = (
        Beam("a", elements, p([0, 0, 0]), SECTION, end=p([1, 0, 0]), normal=p([0, 0, 1])),
        Beam("b", elements, p([1, 0, 0]), SECTION, end=p([1, 1, 0]), normal=p([0, 0, 1])),
        Beam("c", elements, p([1, 1, 0]), SECTION, end=p([1.5, 1, 0]), normal=p([0, 0, 1])),
    )
    joints = (
        Joint("elbow", "revolute", "a", "b", axis=p([0, 0, 1]), stiffness=2.0),
        Joint("kink", "rigid", "b", "c"),
    )
    loads = (Load("c", "end", force=p([0.5, -1.5, 0]), moment=p([0, 0, 0.4])),)
    scene = Scene(beams, (Support("a", "start", "clamp"),), loads, joints, SolverOptions(2, 6))
    return solve(scene, comm)


@pytest.mark.mpi
def test_rotated_scene_gives_rotated_answer():
    R = rotation([0.3, -0.5, 0.8], 1.234)
    flat, _ = kinked_arm()
    turned, report = kinked_arm(R)
    assert report.converged
    for beam in ("a", "b", "c"):
        x, frame = flat.end_state(beam, "end")
        y, frame_r = turned.end_state(beam, "end")
        assert np.linalg.norm(R @ x - y) < 1e-10
        assert np.linalg.norm(R @ frame - frame_r) < 1e-10
    for j in ("elbow", "kink"):
        a, b = flat.joint_state(j), turned.joint_state(j)
        assert abs(a.angle - b.angle) < 1e-10
        assert np.linalg.norm(R @ a.force - b.force) < 1e-10
        assert np.linalg.norm(R @ a.moment - b.moment) < 1e-10


@pytest.mark.mpi
def test_planar_scene_stays_planar_and_keeps_its_kink():
    problem, report = kinked_arm()
    assert report.converged
    assert abs(problem.joint_state("elbow").angle) > 0.1
    for beam in ("a", "b", "c"):
        for at in ("start", "end"):
            x, frame = problem.end_state(beam, at)
            assert abs(x[2]) < 1e-12
            assert np.allclose(frame[:, 0], [0, 0, 1], atol=1e-12)  # d1 stays the normal
    # the rigid kink keeps its right angle: d3 of b's end is orthogonal to d3 of c's start
    _, fb = problem.end_state("b", "end")
    _, fc = problem.end_state("c", "start")
    assert abs(fb[:, 2] @ fc[:, 2]) < 1e-12


@pytest.mark.mpi
def test_tree_with_two_children_at_one_end():
    """A T: a clamped trunk along x, two symmetric branches at its end (+-y), each on a
    revolute joint; mirrored loads give mirrored answers, and each joint carries its branch."""
    beams = (
        Beam("trunk", 4, (0.0, 0, 0), SECTION, end=(1.0, 0, 0)),
        Beam("left", 4, (1.0, 0, 0), SECTION, end=(1.0, 1.0, 0)),
        Beam("right", 4, (1.0, 0, 0), SECTION, end=(1.0, -1.0, 0)),
    )
    joints = (
        Joint("jl", "revolute", "trunk", "left", axis=(0, 0, 1.0), stiffness=1.0),
        Joint("jr", "revolute", "trunk", "right", axis=(0, 0, 1.0), stiffness=1.0),
    )
    loads = (
        Load("left", "end", force=(0.4, 0.0, 0.2)),
        Load("right", "end", force=(0.4, 0.0, 0.2)),
    )
    scene = Scene(beams, (Support("trunk", "start", "clamp"),), loads, joints, SolverOptions(2, 4))
    problem, report = solve(scene)
    assert report.converged, report.message
    xl, _ = problem.end_state("left", "end")
    xr, _ = problem.end_state("right", "end")
    assert np.allclose(xl * [1, -1, 1], xr, atol=1e-10)
    left, right = problem.joint_state("jl"), problem.joint_state("jr")
    assert abs(left.angle + right.angle) < 1e-10 and abs(left.angle) > 1e-3
    assert np.allclose(left.force, [0.4, 0.0, 0.2], atol=1e-10)
    assert np.allclose(right.force, [0.4, 0.0, 0.2], atol=1e-10)


@pytest.mark.mpi
def test_parallel_equals_serial_with_joints_on_partition_boundaries():
    """The same long chain on all ranks and on one: equal to 1e-10."""
    comm = MPI.COMM_WORLD
    n = 8
    beams = tuple(
        Beam(f"b{i}", 3, (i / n, 0, 0), SECTION, end=((i + 1) / n, 0, 0)) for i in range(n)
    )
    kinds = ["revolute", "rigid", "spherical", "cylindrical", "prismatic", "revolute", "rigid"]
    options = {
        "revolute": {"axis": (0, 0.6, 0.8), "stiffness": 2.0},
        "prismatic": {"axis": (0, 0.6, 0.8), "stiffness": 2.0},
        "cylindrical": {"axis": (0, 0.6, 0.8), "rotational_stiffness": 1.0, "axial_stiffness": 5.0},
        "spherical": {"stiffness": 2.0},
        "rigid": {},
    }
    joints = tuple(
        Joint(f"j{i}", k, f"b{i}", f"b{i + 1}", **options[k]) for i, k in enumerate(kinds)
    )
    loads = (Load(f"b{n - 1}", "end", force=(0.2, 0.5, -0.4), moment=(0.1, 0.0, 0.2)),)
    scene = Scene(beams, (Support("b0", "start", "clamp"),), loads, joints, SolverOptions(2, 4))
    par, report = solve(scene, comm)
    assert report.converged, report.message
    ser, _ = solve(scene, MPI.COMM_SELF)
    for b in beams:
        assert (
            np.linalg.norm(par.end_state(b.name, "end")[0] - ser.end_state(b.name, "end")[0])
            < 1e-10
        )
    for j in joints:
        a, s = par.joint_state(j.name), ser.joint_state(j.name)
        assert abs(a.angle - s.angle) < 1e-10 and abs(a.slide - s.slide) < 1e-10
        assert np.linalg.norm(a.moment - s.moment) < 1e-10
    if comm.size > 1:  # some joint vertex is shared by two ranks
        bm = par.beam_mesh
        ghosts = bm.mesh.topology.index_map(0).num_ghosts
        local = {s.vertex for s in bm.joints if s.vertex >= 0}
        shared = sum(1 for v in local if v >= bm.mesh.topology.index_map(0).size_local)
        assert comm.allreduce(shared, op=MPI.SUM) > 0 and ghosts > 0


def _floppy_chain(n: int = 6) -> Scene:
    """A clamped chain of ``n`` links with spring hinges and a tip force (symmetric: LDL^T)."""
    beams = tuple(Beam(f"b{i}", 4, (i, 0, 0), SECTION, end=(i + 1, 0, 0)) for i in range(n))
    joints = tuple(
        Joint(f"j{i}", "revolute", f"b{i}", f"b{i + 1}", axis=(0, 0, 1.0), stiffness=1.0)
        for i in range(n - 1)
    )
    loads = (Load(f"b{n - 1}", "end", force=(0.0, 0.05, 0.005)),)
    return Scene(beams, (Support("b0", "start", "clamp"),), loads, joints, SolverOptions(1, 2))


def _failing_first_attempt(solver):
    """Make the solver's first Newton solve fail at its second iteration; the orderings
    (MUMPS' ICNTL(7)) each solve started with are listed in the returned list."""
    from petsc4py import PETSc

    test = solver.convergence_test()
    orderings: list[int] = []

    def converged(snes, it, norms):
        if it == 0:
            orderings.append(solver.ordering)
        if len(orderings) == 1 and it == 2:
            return PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT
        return test(snes, it, norms)

    solver.snes.setConvergenceTest(converged)
    return orderings


@pytest.mark.mpi
@pytest.mark.parametrize("ordering", [5, 0])
def test_failed_newton_with_metis_is_redone_with_amd(ordering):
    """A Newton solve that fails with METIS' ordering is redone once with AMD's, which is
    kept, without a step cut and with the same answer; with AMD's a failure cuts the step."""
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.solver import Solver

    comm = MPI.COMM_WORLD
    scene = _floppy_chain()
    clean = Solver(BeamProblem(scene, comm), petsc_options={"mat_mumps_icntl_7": ordering})
    assert clean.symmetric and clean.ordering == ordering
    reference = clean.solve()
    assert reference.converged and reference.failed_iterations == 0, reference.message
    solver = Solver(BeamProblem(scene, comm), petsc_options={"mat_mumps_icntl_7": ordering})
    orderings = _failing_first_attempt(solver)
    report = solver.solve()
    assert report.converged, report.message
    factor = solver.snes.getKSP().getPC().getFactorMatrix()
    if ordering == 5:
        assert orderings[:2] == [5, 0] and solver.ordering == 0
        assert factor.getMumpsIcntl(7) == 0
        assert report.failed_iterations == 0  # no step cut
        first, clean_first = report.steps[0].iterations, reference.steps[0].iterations
        assert first == 2 + clean_first  # both attempts counted
    else:
        assert solver.ordering == 0 and factor.getMumpsIcntl(7) == 0
        assert report.failed_iterations == 2  # the step was cut instead
        assert len(report.steps) > len(reference.steps)
    tip = solver.problem.end_state("b5", "end")[0]
    assert np.linalg.norm(tip - clean.problem.end_state("b5", "end")[0]) < 1e-10
