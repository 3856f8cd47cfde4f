"""The planar formulation (fenicsbeam.planar) against the 3D one and against closed forms.

``rotation="half-angle"`` (the default: 3 unknowns per node) and ``"quaternion"`` (5) are
the 3D discretisation restricted to the plane: every position, frame, joint angle, slide,
reaction and multiplier equals BeamProblem's to 1e-10, and the half-angle Newton matrix is
the derivative of its residual (the nodal map's chain rule). ``rotation="angle"``
interpolates the angle instead of the quaternion: its answers differ from 3D's by the
discretisation error (the difference falls at the 3D model's rate), it meets the closed
forms at least as well, and its reactions satisfy the statics exactly.
"""

import dataclasses
import math
from pathlib import Path

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl
from cases import cantilever, isotropic, straight_chain
from references import elastica_tip

from fenicsbeam.io import centrelines
from fenicsbeam.planar import PlanarProblem, is_planar
from fenicsbeam.problem import BeamProblem
from fenicsbeam.results import summary
from fenicsbeam.scene import (
    Arc,
    Beam,
    Joint,
    Load,
    Scene,
    SceneError,
    Section,
    SolverOptions,
    Support,
    load_scene,
)
from fenicsbeam.solver import Solver

ROOT = Path(__file__).resolve().parents[2]
ASYM = Section(EA=1e4, GA1=300.0, GA2=900.0, GJ=2.0, EI1=1.0, EI2=3.0)

# a plane through (0.5, 0, 0) with normal (1, 2, 2) / 3
N = np.array([1.0, 2.0, 2.0]) / 3
E1 = np.array([2.0, 1.0, -2.0]) / 3
E2 = np.cross(N, E1)
ORIGIN = np.array([0.5, 0.0, 0.0])


def in_plane(x: float, y: float) -> tuple[float, float, float]:
    return tuple(ORIGIN + x * E1 + y * E2)


def report_chain(out_of_plane: float = 0.0) -> Scene:
    """The report's chain, its tip force in the hinge's plane (or a little out of it)."""
    path = ROOT / "meshes" / "report_chain.toml"
    scene = load_scene(path if path.exists() else ROOT / "demos" / "report_chain.toml")
    loads = tuple(
        dataclasses.replace(ld, force=(ld.force[0], ld.force[1], out_of_plane))
        for ld in scene.loads
    )
    return dataclasses.replace(scene, loads=loads)


def elastica(alpha: float = 10.0, elements: int = 8, degree: int = 2, EA: float = 1e4) -> Scene:
    section = isotropic(EI=1.0, EA=EA)
    return cantilever(elements=elements, degree=degree, section=section, force=(0, alpha, 0))


def rollup(elements: int = 16, degree: int = 2) -> Scene:
    moment = (0.0, 0.0, 2 * math.pi)
    return cantilever(elements=elements, degree=degree, section=isotropic(), moment=moment)


def end_stop() -> Scene:
    """A prismatic slider driven past its stop, with a transverse load turning the parent."""
    return straight_chain(
        lengths=[1.0, 1.0], elements=4, section=isotropic(EA=1e4), kinds=["prismatic"],
        axis=(1.0, 0.0, 0.0), stiffness=10.0, force=(2.0, 0.3, 0.0), max_slide=0.1,
    )  # fmt: skip


def hanging_chain() -> Scene:
    """Three horizontal links on a pivot with a spring, hinged, swinging down under their weight."""
    section = Section(EA=1e5, GA1=1e5, GA2=1e5, GJ=10.0, EI1=10.0, EI2=10.0)
    beams = tuple(
        Beam(f"l{i}", 4, (i, 0, 0), section, end=(i + 1, 0, 0), force_per_length=(0, -1.0, 0))
        for i in range(3)
    )
    joints = (
        Joint("j0", "revolute", "l0", "l1", axis=(0, 0, 1), stiffness=1.0, law="linear"),
        Joint("j1", "revolute", "l1", "l2", axis=(0, 0, -1), stiffness=0.5),
    )
    pivot = Support("l0", "start", "pivot", axis=(0, 0, 1), stiffness=0.5)
    # 16 steps follow the path: with 4, 3D's first Newton solve folds the last link over
    # (j1 at -3.05 rad) onto another equilibrium, which the half-angle Newton does not
    return Scene(beams, (pivot,), (), joints, SolverOptions(degree=2, steps=16))


def tilted_chain(axis_frame: str = "global") -> Scene:
    """A chain in the plane normal to (1, 2, 2): an arc, a kink, asymmetric sections bending
    with EI1 (d1 = n) or EI2 (d2 = n); rigid, revolute, prismatic joints; a tip force and
    moment, a follower moment at a joint end."""
    a = math.radians(60.0)
    arc_end = np.array([1 + 0.8 * math.sin(a), 0.8 * (1 - math.cos(a))])
    t = np.array([math.cos(a), math.sin(a)])
    p2, p3 = arc_end + 0.7 * t, arc_end + 1.3 * t
    p4 = p3 + 0.5 * np.array([1.0, -0.4]) / np.linalg.norm([1.0, -0.4])
    arc = Arc(radius=0.8, angle=60.0, direction=tuple(E1), axis=tuple(N))
    beams = (
        Beam("b0", 4, in_plane(0, 0), ASYM, end=in_plane(1, 0), normal=tuple(N)),
        Beam("b1", 6, in_plane(1, 0), ASYM, arc=arc, normal=tuple(E2)),
        Beam("b2", 4, in_plane(*arc_end), isotropic(EI=2.0), end=in_plane(*p2)),
        Beam("b3", 4, in_plane(*p2), ASYM, end=in_plane(*p3), normal=tuple(-N)),
        Beam("b4", 4, in_plane(*p3), isotropic(EI=1.5), end=in_plane(*p4)),
    )
    joints = (
        Joint("weld", "rigid", "b0", "b1"),
        Joint("hinge", "revolute", "b1", "b2", axis=tuple(-N), stiffness=2.0),
        Joint("slider", "prismatic", "b2", "b3", axis=tuple(t[0] * E1 + t[1] * E2),
              stiffness=5.0, axis_frame=axis_frame),
        Joint("kink", "rigid", "b3", "b4"),
    )  # fmt: skip
    loads = (
        Load("b4", "end", force=tuple(0.6 * E1 - 0.8 * E2), moment=tuple(0.3 * N)),
        Load("b1", "end", moment=tuple(-0.2 * N), moment_type="follower"),
    )
    return Scene(beams, (Support("b0", "start", "clamp"),), loads, joints, SolverOptions(2, 5))


def odd_joints() -> Scene:
    """Spherical (spring), cylindrical and prismatic joints about the normal: in the plane
    they are a hinge, a hinge whose slide stays zero, and a weld."""
    return straight_chain(
        lengths=[1.0] * 4, elements=4, section=isotropic(EI=1.0, EA=1e4),
        kinds=["spherical", "cylindrical", "prismatic"], axis=(0.0, 0.0, 1.0), stiffness=2.0,
        rotational_stiffness=3.0, axial_stiffness=3.0, force=(0.3, 0.5, 0.0),
        moment=(0.0, 0.0, 0.2),
    )  # fmt: skip


def lopsided_chain() -> Scene:
    """A long beam and a one-element link on a sprung hinge: on 2 ranks the link's group has
    no node on one of them (the planar set-up failed there: an empty array of frames)."""
    scene = straight_chain(
        lengths=[1.0, 0.2], elements=1, section=isotropic(), kinds=["revolute"],
        stiffness=2.0, force=(0.0, -0.5, 0.0),
    )  # fmt: skip
    first = dataclasses.replace(scene.beams[0], elements=30)
    return dataclasses.replace(scene, beams=(first, scene.beams[1]))


def mesh_curve() -> Scene:
    """The quarter circle of radius 100 from meshes/quarter_circle.xdmf, an in-plane tip force."""
    section = isotropic(EI=1e6, EA=1e8)
    beam = Beam("b", 16, (0, 0, 0), section, mesh=ROOT / "meshes" / "quarter_circle.xdmf")
    return Scene(
        (beam,), (Support("b", "start", "clamp"),), (Load("b", "end", force=(-300.0, 200, 0)),),
        solver=SolverOptions(degree=2, steps=4),
    )  # fmt: skip


SCENES = {
    "elastica": elastica,
    "mesh_curve": mesh_curve,
    "rollup": rollup,
    "report_chain": report_chain,
    "end_stop": end_stop,
    "hanging_chain": hanging_chain,
    "tilted_chain": tilted_chain,
    "odd_joints": odd_joints,
    "lopsided_chain": lopsided_chain,
}


def solve_with(problem):
    report = Solver(problem).solve()
    assert report.converged, report.message
    return problem, report


def state(problem, report) -> dict[str, np.ndarray]:
    """Every number a user reads: the summary's, and each joint's multipliers and gaps."""
    data = summary(problem, report)
    out = {}
    for name, beam in data["beams"].items():
        for key in ("start", "end", "end_frame"):
            out[f"{name}.{key}"] = np.array(beam[key])
    for j in problem.scene.joints:
        s = problem.joint_state(j.name)
        for key in ("angle", "slide", "force", "moment", "multipliers", "position_gap"):
            out[f"{j.name}.{key}"] = np.atleast_1d(getattr(s, key))
    return out


SCALES = {  # quantities compared relative to the same scale
    "length": ("start", "end", "slide", "position_gap"),
    "one": ("end_frame", "angle"),
    "load": ("force", "moment", "multipliers"),
}


def assert_same(a: dict, b: dict, rtol: float, length: float = 0.0) -> None:
    """Equal to ``rtol`` relative to the largest length (at least ``length``: a chain rolled
    up into a circle ends where it starts), 1 (rotations), the largest load."""
    assert a.keys() == b.keys()
    floors = {"length": length, "one": 1.0, "load": 0.0}
    for kind, kinds in SCALES.items():
        keys = [k for k in a if k.split(".")[-1] in kinds]
        scale = max([floors[kind]] + [np.abs(b[k]).max() for k in keys])
        for k in keys:
            assert np.abs(a[k] - b[k]).max() <= rtol * scale, (k, a[k], b[k])


def loads_beyond(scene: Scene, joint: Joint, problem) -> tuple[np.ndarray, np.ndarray]:
    """Resultant force, and moment about the joint, of the point loads on the child's side."""
    children = {j.parent: [] for j in scene.joints}
    for j in scene.joints:
        children[j.parent].append(j.child)
    beyond, stack = set(), [joint.child]
    while stack:
        b = stack.pop()
        beyond.add(b)
        stack += children.get(b, [])
    at, _ = problem.end_state(joint.child, "start")
    force, moment = np.zeros(3), np.zeros(3)
    for ld in scene.loads:
        if ld.beam in beyond:
            r, _ = problem.end_state(ld.beam, ld.at)
            force += ld.force
            moment += np.cross(r - at, ld.force) + np.asarray(ld.moment)
    return force, moment


# -- which scenes are planar ----------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "normal"),
    [(elastica, (0, 0, 1)), (rollup, (0, 0, 1)), (report_chain, (0, 0, 1)), (tilted_chain, N)],
)
def test_is_planar_finds_the_plane(make, normal):
    origin, n = is_planar(make())
    assert abs(abs(n @ normal) - 1) < 1e-14
    assert origin.shape == (3,)


def test_the_plane_is_found_once_per_scene():
    """``discretise`` and the planar problem share it: the same read-only Plane for the same
    scene, a new one for another scene and for centrelines read from files (which may
    change)."""
    from fenicsbeam.planar import _find_plane

    scene = SCENES["report_chain"]()
    plane = _find_plane(scene)
    assert _find_plane(scene) is plane
    assert not plane.normal.flags.writeable and not plane.section_normals.flags.writeable
    assert plane.section_normals.shape == (len(scene.beams), 2)
    other = dataclasses.replace(scene)
    assert _find_plane(other) is not plane
    assert np.array_equal(_find_plane(other).normal, plane.normal)
    from_file = mesh_curve()
    assert _find_plane(from_file) is not _find_plane(from_file)


def test_a_beam_on_a_line_is_planar():
    """An axial load only: any plane through the beam holding a section axis."""
    scene = cantilever(elements=2, degree=1, section=ASYM, force=(3.0, 0, 0))
    _, n = is_planar(scene)
    assert abs(n[0]) < 1e-14


def _replace_joint(scene: Scene, name: str, **changes) -> Scene:
    joints = tuple(dataclasses.replace(j, **changes) if j.name == name else j for j in scene.joints)
    return dataclasses.replace(scene, joints=joints)


def _oblique_section() -> Scene:
    """An asymmetric section with its principal axes at 30 degrees to the plane."""
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    beam = Beam("beam", 4, (0, 0, 0), ASYM, end=(1, 0, 0), normal=(0, c, s))
    return dataclasses.replace(elastica(), beams=(beam,))


NOT_PLANAR = {
    "out-of-plane force": (lambda: report_chain(out_of_plane=-40.0), "force is out of the plane"),
    "tilted hinge": (
        lambda: _replace_joint(tilted_chain(), "hinge", axis=tuple(N + 0.1 * E1)),
        r"\[\[joint\]\] 'hinge': axis: a revolute axis must be normal to the plane",
    ),
    "cylindrical in-plane axis": (
        lambda: _replace_joint(tilted_chain(), "hinge", kind="cylindrical", axis=tuple(E1)),
        "axis: a cylindrical axis must be normal",
    ),
    "slide axis": (
        lambda: _replace_joint(tilted_chain(), "slider", axis=tuple(N + E1)),
        "a prismatic axis must be in the plane or normal to it",
    ),
    "out-of-plane moment": (
        lambda: dataclasses.replace(
            report_chain(), loads=(Load("beam2", "end", moment=(0.0, 1.0, 1.0)),)
        ),
        r"\[\[load\]\] on 'beam2' end: moment is not normal to the plane",
    ),
    "oblique asymmetric section": (_oblique_section, "not a principal axis of the section"),
    "pivot axis": (
        lambda: dataclasses.replace(
            hanging_chain(), supports=(Support("l0", "start", "pivot", axis=(0, 1.0, 1.0)),)
        ),
        "pivot axis is not normal to the plane",
    ),
}


@pytest.mark.parametrize("case", sorted(NOT_PLANAR))
def test_not_planar_names_the_key_at_fault(case):
    make, message = NOT_PLANAR[case]
    scene = make()
    assert is_planar(scene) is None
    with pytest.raises(SceneError, match=message):
        PlanarProblem(scene)


def test_an_isotropic_section_may_sit_at_any_angle():
    scene = _oblique_section()
    beam = dataclasses.replace(scene.beams[0], section=isotropic(EI=1.0, EA=1e4, GA=300.0))
    assert is_planar(dataclasses.replace(scene, beams=(beam,))) is not None


def test_a_case_whose_section_bends_out_of_the_plane_is_refused():
    """A planar problem of an oblique isotropic section: a case making it anisotropic would
    bend out of the plane (not a planar problem any more); a stiffer isotropic one is fine."""
    scene = _oblique_section()
    beam = dataclasses.replace(scene.beams[0], section=isotropic(EI=1.0, EA=1e4, GA=300.0))
    scene = dataclasses.replace(scene, beams=(beam,))
    solver = Solver(PlanarProblem(scene))
    assert solver.solve().converged
    anisotropic = dataclasses.replace(scene, beams=(dataclasses.replace(beam, section=ASYM),))
    with pytest.raises(SceneError, match=r"'beam'.*not a principal axis.*make a 3D problem"):
        solver.resolve(anisotropic)
    stiffer = isotropic(EI=2.0, EA=1e4, GA=300.0)
    case = dataclasses.replace(scene, beams=(dataclasses.replace(beam, section=stiffer),))
    assert solver.resolve(case).converged


# -- the same answers as 3D -------------------------------------------------------------------
PARALLEL = ("elastica", "end_stop", "report_chain", "tilted_chain", "lopsided_chain")


@pytest.mark.parametrize("rotation", ["half-angle", "quaternion"])
@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[pytest.mark.mpi] * (n in PARALLEL)) for n in sorted(SCENES)]
)
def test_planar_equals_3d(name, rotation):
    """Positions, frames, joint angles, slides, reactions and multipliers to 1e-10."""
    scene = SCENES[name]()
    problem, report = solve_with(PlanarProblem(scene, rotation=rotation))
    three_d = state(*solve_with(BeamProblem(scene)))
    longest = max(c.length for c in problem.beam_mesh.curves)
    assert_same(state(problem, report), three_d, rtol=1e-10, length=longest)


@pytest.mark.parametrize(
    "name",
    ["report_chain", "odd_joints", *(pytest.param(n, marks=pytest.mark.mpi) for n in PARALLEL[1:])],
)
def test_planar_angle_chains(name):
    """Close to 3D (the discretisations differ in how the rotation is interpolated), the
    joints' kinematic conditions to 1e-10, and the reactions exactly the loads beyond.

    (The slide axis is carried by the parent: a fixed one takes a moment from the ground.)
    """
    scene = tilted_chain("parent") if name == "tilted_chain" else SCENES[name]()
    problem, report = solve_with(PlanarProblem(scene, rotation="angle"))
    assert_same(state(problem, report), state(*solve_with(BeamProblem(scene))), rtol=1e-4)
    for j in scene.joints:
        s = problem.joint_state(j.name)
        assert np.abs(s.position_gap).max() < 1e-10 and np.abs(s.rotation_gap).max() < 1e-10
        force, moment = loads_beyond(scene, j, problem)
        assert np.allclose(s.force, force, rtol=0, atol=1e-10 * np.abs(force).max())
        assert np.allclose(s.moment, moment, rtol=0, atol=1e-10 * np.abs(moment).max())


@pytest.mark.mpi
@pytest.mark.parametrize("rotation", ["half-angle", "angle", "quaternion"])
def test_end_stop_holds_the_slide(rotation):
    """The stop holds the slide at max_slide and takes F_axial - kappa max_slide."""
    problem, _ = solve_with(PlanarProblem(end_stop(), rotation=rotation))
    s = problem.joint_state("j0")
    assert abs(s.slide - 0.1) < 1e-12
    _, frame = problem.end_state("b0", "end")
    axial = s.force @ frame[:, 2]  # the slide axis is carried by the parent's end
    assert abs(s.multipliers[2] - (axial - 10.0 * 0.1)) < 1e-10


# -- the angle formulation against closed forms ---------------------------------------------
@pytest.mark.mpi
@pytest.mark.parametrize("alpha", [1.0, 10.0])
def test_planar_angle_elastica(alpha):
    """Tip against the elliptic-integral solution: the 3D test's tolerance, at 16 P3."""
    scene = elastica(alpha, elements=16, degree=3, EA=1e7)
    problem, _ = solve_with(PlanarProblem(scene, rotation="angle"))
    tip, _ = problem.end_state("beam", "end")
    assert np.allclose([1 - tip[0], tip[1]], elastica_tip(alpha), atol=5e-6)


def test_planar_angle_converges_to_3d_at_its_rate():
    """|angle - 3D| at the tip of the elastica PL^2/EI = 2 falls as h^4 with P2 (the rate of
    either's error), so both converge to one solution."""
    counts = (4, 8, 16, 32)
    gaps = []
    for n in counts:
        scene = elastica(2.0, elements=n, degree=2, EA=1e3)
        a, _ = solve_with(PlanarProblem(scene, rotation="angle"))
        b, _ = solve_with(BeamProblem(scene))
        gaps.append(np.linalg.norm(a.end_state("beam", "end")[0] - b.end_state("beam", "end")[0]))
    rate = -np.polyfit(np.log(counts), np.log(gaps), 1)[0]
    assert rate > 3.75, (gaps, rate)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_planar_angle_rollup_closes(degree):
    """M = 2 pi EI / L: the angle is linear in s, so every degree holds it exactly and the
    tip, a Gauss sum over whole periods of the circle, is back at the clamp to round-off."""
    problem, _ = solve_with(PlanarProblem(rollup(elements=8, degree=degree), rotation="angle"))
    tip, frame = problem.end_state("beam", "end")
    assert np.linalg.norm(tip) < 1e-9
    assert np.allclose(frame, problem.end_state("beam", "start")[1], atol=1e-9)


# -- interface --------------------------------------------------------------------------------
def test_unknowns_per_node():
    """3 per node and 3 per joint (half-angle, angle), 5 (quaternion), against 8 and 6 in 3D."""
    scene = report_chain()
    nodes = sum(2 * b.elements + 1 for b in scene.beams)  # P2; the joint node counted twice
    for problem, per_node, per_joint in (
        (PlanarProblem(scene), 3, 3),
        (PlanarProblem(scene, rotation="angle"), 3, 3),
        (PlanarProblem(scene, rotation="quaternion"), 5, 3),
        (BeamProblem(scene), 8, 6),
    ):
        sizes = [
            f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
            for f in problem.unknowns
        ]
        assert sum(sizes[:-1]) == per_node * nodes
        assert sizes[-1] == per_joint * len(scene.joints)


@pytest.mark.parametrize("rotation", ["half-angle", "quaternion"])
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0)])
def test_strains_and_resultants_equal_3d(normal, rotation):
    """Gamma, K, n, m at the Gauss points of an asymmetric section bending with EI1 (d1 = n)
    and with EI2 (d2 = n): the planar groups' 3D quantities equal BeamProblem's."""
    beam = Beam("beam", 4, (0, 0, 0), ASYM, end=(1, 0, 0), normal=normal)
    scene = Scene(
        (beam,), (Support("beam", "start", "clamp"),),
        (Load("beam", "end", force=(-20.0, 30.0, 0.0), moment=(0, 0, 2.0)),),
        solver=SolverOptions(degree=2, steps=4),
    )  # fmt: skip
    values = []
    for problem in (PlanarProblem(scene, rotation=rotation), BeamProblem(scene)):
        solve_with(problem)
        g = problem.groups[0]
        fields = (g.Gamma, g.K, g.n, g.m)
        table = dolfinx.fem.Expression(
            ufl.as_matrix([[f[i] for i in range(3)] for f in fields]),
            np.array([[0.5 - 0.5 / math.sqrt(3)], [0.5 + 0.5 / math.sqrt(3)]]),  # 2-point Gauss
        )
        cells = np.arange(g.group.mesh.topology.index_map(1).size_local, dtype=np.int32)
        values.append(table.eval(g.group.mesh, cells))
    assert np.allclose(values[0], values[1], rtol=0, atol=1e-10 * np.abs(values[1]).max())


@pytest.mark.parametrize("rotation", ["half-angle", "quaternion"])
def test_outputs_and_extensions(rotation):
    """io.centrelines reads a planar problem; an energy added in UFL on the 3D ``u`` acts."""
    scene = elastica(alpha=3.0)
    lines = []
    for make in (lambda s: PlanarProblem(s, rotation=rotation), BeamProblem):
        problem = make(scene)
        for g in problem.groups:  # an elastic foundation k/2 |u|^2 per length
            problem.add_energy(0.5 * 40.0 * (g.u[0] ** 2 + g.u[1] ** 2 + g.u[2] ** 2)
                               * problem.jac * g.dx)  # fmt: skip
        solve_with(problem)
        lines.append(centrelines(problem))
    if lines[0]:  # rank 0
        x0, x = lines[0]["beam"]
        assert np.allclose(x, lines[1]["beam"][1], rtol=0, atol=1e-12)
        assert np.linalg.norm(x[-1] - x0[-1]) > 0.05


@pytest.mark.parametrize("rotation", ["half-angle", "angle", "quaternion"])
def test_stability_counts_the_modes_in_the_plane(rotation):
    """Euler column along x (EI1 = 1 about d1 = y, EI2 = 2 about d2 = z, the plane's normal):
    the inertia of the planar Newton matrix minus its active constraints counts the unstable
    modes in the plane: none below the in-plane Euler load 2 pi^2 EI1 / 4, one above (3D also
    counts the mode out of the plane, from pi^2 EI1 / 4)."""
    from fenicsbeam.stability import Inertia

    euler = math.pi**2 / 4
    section = Section(EA=1e8, GA1=1e8, GA2=1e8, GJ=1.0, EI1=1.0, EI2=2.0)
    scene = cantilever(elements=8, degree=2, section=section, force=(-3 * euler, 0, 0), steps=6)
    _, n = is_planar(scene)
    assert np.allclose(n, [0, 0, 1])
    problem = PlanarProblem(scene, rotation=rotation)
    solver = Solver(problem)
    inertia = Inertia(problem.beam_mesh.comm)
    counts = {}

    def count(step) -> None:
        nlp = solver._nlp
        dolfinx.fem.petsc.assign(nlp.u, nlp.x)
        solver.snes.computeJacobian(nlp.x, nlp.A, nlp.A)
        counts[3 * step.load_factor] = inertia.negative_eigenvalues(nlp.A)
        counts[3 * step.load_factor] -= problem.active_constraints()

    assert solver.solve(count).converged
    inertia.destroy()
    assert counts.keys() == {0.5, 1.0, 1.5, 2.0, 2.5, 3.0}
    expected = {0.5: 0, 1.0: 0, 1.5: 0, 2.5: 1, 3.0: 1}  # (2.0: the critical load, to O(h^4))
    assert all(counts[load] == modes for load, modes in expected.items()), counts


def _constrained(solver: Solver) -> np.ndarray:
    """Owned entries of Newton's vectors under a Dirichlet condition."""
    callbacks, b = solver._callbacks, solver._nlp.b
    callbacks._conditions()
    mask = np.zeros(b.getLocalSize(), dtype=bool)
    mask[callbacks._owned_conditions(b)[0]] = True
    return mask


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["elastica", "report_chain", "tilted_chain"])
def test_half_angle_newton_matrix_is_the_derivative(name):
    """The half-angle Newton matrix T^T J T + D (exact tangent) against central differences
    of its residual at an arbitrary state, column group by column group (displacements,
    angles, multipliers: each at its own scale), on every unconstrained row: the nodal map's
    second-derivative term D included (without it the error is 1e-4 to 1e-3), the
    multipliers' columns with a step of 1e-2 (the residual is linear in them; a small step
    would only measure the round-off of the stiff rows)."""
    scene = SCENES[name]()
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, tangent="exact"))
    problem = PlanarProblem(scene, rotation="half-angle")
    solver = Solver(problem)
    nlp, snes = solver._nlp, solver.snes
    problem.set_load_factor(0.7)
    x = nlp.x
    rng = np.random.default_rng(7 + x.getOwnershipRange()[0])
    free = ~_constrained(solver)
    kinds = np.full(x.getLocalSize(), 2)  # multipliers
    offset = 0
    for g in problem.groups:
        V = g.unknown.function_space
        n = V.dofmap.index_map.size_local * 3
        kinds[offset : offset + n] = np.tile([0, 0, 1], n // 3)  # u1, u2, theta
        offset += n
    x.array[:] = np.where(free, 0.2 * rng.standard_normal(x.getLocalSize()), 0.0)
    x0 = x.copy()
    snes.computeFunction(x0, nlp.b)
    snes.computeJacobian(x0, nlp.A, nlp.A)
    Fp, Fm, Jv, v, xs = (x.duplicate() for _ in range(5))
    comm = x.getComm().tompi4py()
    for kind in (0, 1, 2):
        h = 1e-2 if kind == 2 else 1e-6  # (the residual is linear in the multipliers)
        v.array[:] = np.where(free & (kinds == kind), rng.standard_normal(x.getLocalSize()), 0.0)
        nlp.A.mult(v, Jv)
        for sign, out in ((1.0, Fp), (-1.0, Fm)):
            x0.copy(xs)
            xs.axpy(sign * h, v)
            snes.computeFunction(xs, out)
        fd = (Fp.array - Fm.array) / (2 * h)
        for rows in (0, 1, 2):  # each kind of row at its own scale too
            on = free & (kinds == rows)
            scale = comm.allreduce(np.abs(np.where(on, fd, 0.0)).max(initial=0.0), op=max)
            err = np.abs(np.where(on, Jv.array - fd, 0.0)).max(initial=0.0)
            assert comm.allreduce(err, op=max) <= 1e-6 * scale + 1e-9, (kind, rows)


@pytest.mark.parametrize("count", [2, 3, 8000])
def test_normal_of_spanning_vectors(count):
    """The least represented direction of vectors in a plane is its normal, from two
    vectors (a full SVD) to the 8000 points of a long chain (the thin one)."""
    from fenicsbeam.planar import _normal_of

    rng = np.random.default_rng(7)
    n = np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)
    a = np.cross(n, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    c = rng.normal(size=(count, 2))
    found = _normal_of(list(c[:, :1] * a + c[:, 1:] * b))
    assert found is not None and abs(abs(float(found @ n)) - 1.0) < 1e-12
    assert _normal_of([a, 2 * a]) is None  # one line: no plane
