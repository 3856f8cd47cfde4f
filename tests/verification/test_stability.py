"""Limit points, snap-back and buckling: arc-length continuation and the tangent's inertia.

References: Euler's cantilever column, P = pi^2 EI / (4 L^2); DaDeppo & Schmidt (1975),
the clamped-hinged deep circular arch (R = 100, 215 degrees, EI = 1e6) with limit load
897 (also Simo & Vu-Quoc 1986, 906 with coarser meshes); Lee's frame (two members of length
120, E = 720, A = 6, I = 2, load 24 from the corner; e.g. Schweizerhof & Wriggers 1986),
whose limit loads are P = 1.85 and, after the snap-back, P = -0.93 (in the units where
EI / L^2 = 0.1; often quoted as P L^2 / EI = 18.5).
"""

import dataclasses
import math

from mpi4py import MPI

import numpy as np
import pytest
from cases import cantilever, isotropic

from fenicsbeam.arclength import ArcLength
from fenicsbeam.problem import BeamProblem
from fenicsbeam.scene import Section, parse_scene
from fenicsbeam.solver import Solver, solve
from fenicsbeam.stability import critical_load


def column(elements: int, degree: int, load: float):
    """A cantilever of length 1 under a compressive dead tip force (EI1 = 1 < EI2 = 2)."""
    section = Section(EA=1e8, GA1=1e8, GA2=1e8, GJ=1.0, EI1=1.0, EI2=2.0)
    scene = cantilever(
        elements=elements, degree=degree, section=section, force=(-load, 0.0, 0.0), steps=6
    )
    return dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, stability=True))


@pytest.mark.mpi
def test_euler_column_buckling_converges():
    """The first critical load of the column tends to pi^2 EI / 4 L^2 at the elements' rate."""
    euler = math.pi**2 / 4
    errors = {}
    for degree, sizes in ((1, (4, 8, 16)), (2, (4, 8))):
        for n in sizes:
            point = critical_load(Solver(BeamProblem(column(n, degree, 3 * euler))), rtol=1e-12)
            assert point is not None and point.kind == "bifurcation"
            assert point.modes == (0, 1)
            errors[degree, n] = abs(3 * point.load_factor / 1.0 - 1.0)
    rate1 = math.log2(errors[1, 8] / errors[1, 16])
    rate2 = math.log2(errors[2, 4] / errors[2, 8])
    assert rate1 > 1.9, errors
    assert rate2 > 3.8, errors
    assert errors[2, 8] < 5e-6


@pytest.mark.mpi
@pytest.mark.parametrize("load", [3.0, 1.05])
def test_a_stalled_newton_next_to_a_bifurcation_keeps_its_kind(load, monkeypatch):
    """Newton may stall next to the singular tangent: the bifurcation seen above stays one.

    Every solve within 1e-6 of the critical load is made to fail, as a stall there would;
    at 1.05 P_cr the buckled equilibrium first seen is the full load's."""
    euler = math.pi**2 / 4
    exact = critical_load(Solver(BeamProblem(column(8, 1, load * euler))), rtol=1e-12)
    assert exact is not None and exact.kind == "bifurcation"
    solver = Solver(BeamProblem(column(8, 1, load * euler)))
    real = solver._try
    stalls = []

    def stall(load_factor: float):
        if abs(load_factor / exact.load_factor - 1) < 1e-6:
            stalls.append(load_factor)
            return False, 12, float("nan"), "stalled"
        return real(load_factor)

    monkeypatch.setattr(solver, "_try", stall)
    point = critical_load(solver, rtol=1e-12)
    assert stalls
    assert point is not None and point.kind == "bifurcation" and point.modes == (0, 1)
    assert abs(point.load_factor / exact.load_factor - 1) < 1e-6


@pytest.mark.mpi
def test_column_modes_counted_along_the_load_path():
    """Past P_cr one unstable mode (about d1), past 2 P_cr (EI2 = 2 EI1) a second one."""
    euler = math.pi**2 / 4
    scene = column(16, 2, 3 * euler)
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, steps=12))
    _, report = solve(scene, MPI.COMM_WORLD)
    assert report.converged
    for step in report.steps:
        load = 3 * step.load_factor  # in units of the Euler load
        expected = 0 if load < 0.999 else 1 if load < 1.999 else 2
        if abs(load - round(load)) > 1e-3:
            assert step.negative_eigenvalues == expected, (load, step)
    assert len(report.events) == 2 and all("bifurcation" in e for e in report.events)


def elastica(path: str):
    scene = cantilever(
        elements=16, degree=2, section=isotropic(EI=1.0, EA=1e4, GA=1e4),
        force=(0.0, 2.0, 0.0), steps=10,
    )  # fmt: skip
    return dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, path=path))


@pytest.mark.mpi
def test_arclength_reaches_the_load_path_answer():
    """On a path without limit points, arc length lands on the same equilibrium at load 1."""
    tips = {}
    for path in ("load", "arclength"):
        problem, report = solve(elastica(path), MPI.COMM_WORLD)
        assert report.converged, report.message
        assert report.steps[-1].load_factor == 1.0
        tips[path] = problem.end_state("beam", "end")[0]
    assert np.allclose(tips["load"], tips["arclength"], rtol=0, atol=1e-9)


@pytest.mark.mpi
def test_the_arc_length_assembles_the_load_of_forces_once():
    """Forces alone: P = F(x, l) - F(x, l + 1) at the answer is P at the start (the arc length
    assembles it once); with a 3D moment, or an added energy, P is assembled at every
    iteration, and the arc length still lands on the load path's answer."""
    solver = Solver(BeamProblem(elastica("arclength")))
    start = ArcLength(solver)
    start._residual(0.0)
    assert start._fixed_load and start._has_load
    report = solver.solve()
    assert report.converged, report.message
    end = ArcLength(solver)  # (P assembled afresh, at the answer)
    end._residual(1.0)
    scale = start.P.norm()
    assert scale > 0 and (end.P - start.P).norm() < 1e-12 * scale
    turned = cantilever(
        elements=8, degree=2, section=isotropic(EI=1.0, EA=1e4, GA=1e4),
        moment=(0.0, 0.0, 0.5 * math.pi), force=(0.0, 0.0, 0.2), steps=4,
    )  # fmt: skip
    tips = {}
    for path in ("load", "arclength"):
        scene = dataclasses.replace(turned, solver=dataclasses.replace(turned.solver, path=path))
        problem = BeamProblem(scene)
        solver = Solver(problem)
        assert not ArcLength(solver)._fixed_load
        report = solver.solve()
        assert report.converged, report.message
        tips[path] = problem.end_state("beam", "end")[0]
    assert np.allclose(tips["load"], tips["arclength"], rtol=0, atol=1e-9)
    extended = BeamProblem(elastica("arclength"))
    extended.add_energy(0.0 * extended.jac * extended.groups[0].dx)
    assert not ArcLength(Solver(extended))._fixed_load


def deep_arch(elements: int):
    """Clamped at the left, hinged at the right, a dead load of 1000 at the apex."""
    theta = math.radians(197.5)
    start = [100 * math.cos(theta), 100 * math.sin(theta), 0.0]
    direction = [math.sin(theta), -math.cos(theta), 0.0]
    section = {"EA": 1e8, "GA": 1e8, "GJ": 1e6, "EI": 1e6}
    half = {"radius": 100, "angle": 107.5, "axis": [0, 0, -1]}
    return parse_scene({
        "solver": {"degree": 2, "steps": 20, "path": "arclength", "max_steps": 50},
        "beam": [
            {"name": "left", "elements": elements, "start": start,
             "arc": {**half, "direction": direction}, **section},
            {"name": "right", "elements": elements, "start": [0, 100, 0],
             "arc": {**half, "direction": [1, 0, 0]}, **section},
        ],
        "joint": [{"name": "apex", "kind": "rigid", "parent": "left", "child": "right"}],
        "support": [
            {"beam": "left", "at": "start", "kind": "clamp"},
            {"beam": "right", "at": "end", "kind": "pivot", "axis": [0, 0, 1]},
        ],
        "load": [{"beam": "left", "at": "end", "force": [0, -1000.0, 0]}],
    })  # fmt: skip


@pytest.mark.mpi
def test_deep_arch_limit_load():
    """Arc length passes the limit point: the largest load is DaDeppo & Schmidt's 897."""
    _, report = solve(deep_arch(20), MPI.COMM_WORLD)
    factors = np.array([s.load_factor for s in report.steps])
    peak = int(np.argmax(factors))
    assert 0 < peak < len(factors) - 3, "the path must pass the limit point"
    assert np.all(np.diff(factors[peak:]) < 0), "past the limit point the load falls"
    assert abs(1000 * factors[peak] / 897 - 1) < 2e-3, 1000 * factors[peak]
    # the run stops at max_steps beyond the limit point, keeping every step and saying why
    assert not report.converged and "50 arc-length steps" in report.message


def lee_frame(*, path: str, elements: int = 10, load: float = 40.0, stability=False):
    """Lee's frame, with out-of-plane stiffness raised so that it stays planar-stable."""
    E, area, inertia = 720.0, 6.0, 2.0
    G = E / 2.6
    section = {
        "EA": E * area, "GA": G * area * 5 / 6, "GJ": 1e3 * G * 2 * inertia,
        "EI1": 1e3 * E * inertia, "EI2": E * inertia,
    }  # fmt: skip
    m = elements // 5
    return parse_scene({
        "solver": {"degree": 2, "steps": 20, "path": path, "max_steps": 100,
                   "stability": stability},
        "beam": [
            {"name": "column", "elements": elements, "start": [0, 0, 0], "end": [0, 120, 0],
             **section},
            {"name": "arm", "elements": m, "start": [0, 120, 0], "end": [24, 120, 0],
             **section},
            {"name": "beam", "elements": elements - m, "start": [24, 120, 0],
             "end": [120, 120, 0], **section},
        ],
        "joint": [
            {"name": "corner", "kind": "rigid", "parent": "column", "child": "arm"},
            {"name": "load point", "kind": "rigid", "parent": "arm", "child": "beam"},
        ],
        "support": [
            {"beam": "column", "at": "start", "kind": "pivot", "axis": [0, 0, 1]},
            {"beam": "beam", "at": "end", "kind": "pivot", "axis": [0, 0, 1]},
        ],
        "load": [{"beam": "arm", "at": "end", "force": [0, -load, 0]}],
    })  # fmt: skip


@pytest.mark.mpi
def test_lee_frame_snap_back():
    """Both limit points (1.85 and -0.93), the unstable branch between them, and the load
    of 40 reached on the far branch."""
    problem, report = solve(lee_frame(path="arclength", stability=True), MPI.COMM_WORLD)
    assert report.converged, report.message
    loads = np.array([40 * s.load_factor for s in report.steps])
    top = int(np.argmax(np.diff(loads) < 0))  # the first limit point: the load turns back
    bottom = int(np.argmin(loads))
    assert abs(loads[top] / 1.85 - 1) < 5e-3, loads[top]
    assert abs(loads[bottom] / -0.93 - 1) < 3e-2, loads[bottom]
    assert loads[-1] == 40.0
    modes = [s.negative_eigenvalues for s in report.steps]
    assert set(modes[:top]) == {0} and set(modes[top + 1 : bottom]) == {1}
    assert set(modes[bottom + 1 :]) == {0}
    assert [e.split(":")[0].split(" near")[0] for e in report.events] == ["limit point"] * 2
    # the load point went past the right support's vertical: the snap-back
    tip = problem.end_state("arm", "end")[0]
    assert tip[0] > 100 and tip[1] < 40


def test_critical_load_finds_the_limit_point():
    """Under load control the limit point is bisected to the last load Newton can reach."""
    point = critical_load(
        Solver(BeamProblem(lee_frame(path="load", load=2.0, stability=True))), rtol=1e-6
    )
    assert point is not None and point.kind == "limit point"
    assert abs(2 * point.load_factor / 1.85 - 1) < 5e-3


def argyris_frame(elements: int, force: list[float]):
    """Argyris et al. (1979): a right-angle frame of two legs of 240, thin rectangular
    section 30 x 0.6 (E = 71240, nu = 0.31), clamped at one end, loaded in its plane at the
    other, perpendicular to the free leg; it buckles laterally (out of its plane)."""
    E, nu, b, h, L = 71240.0, 0.31, 30.0, 0.6, 240.0
    G = E / (2 * (1 + nu))
    section = {
        "EA": E * b * h, "GA": G * b * h * 5 / 6, "GJ": G * b * h**3 / 3,
        "EI1": E * h * b**3 / 12, "EI2": E * b * h**3 / 12,  # d1 normal to the plane
    }  # fmt: skip
    legs = [([0, 0, 0], [0, L, 0]), ([0, L, 0], [L, L, 0])]
    return parse_scene({
        "solver": {"degree": 2, "steps": 30, "stability": True, "formulation": "3d"},
        "beam": [
            {"name": name, "elements": elements, "start": a, "end": b_, "normal": [0, 0, 1],
             **section}
            for name, (a, b_) in zip(("clamped", "free"), legs, strict=True)
        ],
        "joint": [{"name": "corner", "kind": "rigid", "parent": "clamped", "child": "free"}],
        "support": [{"beam": "clamped", "at": "start", "kind": "clamp"}],
        "load": [{"beam": "free", "at": "end", "force": force}],
    })  # fmt: skip


@pytest.mark.mpi
def test_argyris_frame_lateral_buckling():
    """The in-plane load that buckles the frame out of its plane: Argyris' 1.088."""
    loads = {}
    for n in (8, 16):
        point = critical_load(Solver(BeamProblem(argyris_frame(n, [0, 3.0, 0]))), rtol=1e-9)
        assert point is not None and point.kind == "bifurcation" and point.modes == (0, 1)
        loads[n] = 3.0 * point.load_factor
    assert abs(loads[16] / 1.088 - 1) < 1e-3, loads
    assert abs(loads[8] / loads[16] - 1) < 1e-4, loads  # converged in the mesh
