"""Reference centrelines: straight, arc and mesh-file splines; frames and quaternions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from fenicsbeam.centreline import (
    CircularArc,
    SplineCurve,
    Straight,
    centreline,
    default_normal,
    frame_to_quaternion,
    quaternion_to_matrix,
    read_chain,
)
from fenicsbeam.scene import Arc, Beam, Section

MESHES = Path(__file__).resolve().parents[2] / "meshes"
SECTION = Section(EA=1.0, GA1=1.0, GA2=1.0, GJ=1.0, EI1=1.0, EI2=1.0)
HELIX_LENGTH = 2.0 * math.sqrt((2.0 * math.pi) ** 2 + 0.5**2)


def beam(**kw: object) -> Beam:
    args: dict[str, object] = {"name": "b", "elements": 4, "start": (0.0, 0.0, 0.0)}
    args.update(kw)
    return Beam(section=SECTION, **args)  # type: ignore[arg-type]


def assert_frames(f: npt.NDArray[np.float64], tol: float = 1e-14) -> None:
    """Orthonormal, right-handed, d2 = d3 x d1."""
    gram = np.einsum("nji,njk->nik", f, f)
    assert np.abs(gram - np.eye(3)).max() < tol
    assert np.abs(np.linalg.det(f) - 1.0).max() < tol
    assert np.abs(np.cross(f[:, :, 2], f[:, :, 0]) - f[:, :, 1]).max() < tol


def fd_tangent(curve: object, s: npt.NDArray[np.float64], h: float) -> npt.NDArray[np.float64]:
    pos = curve.position  # type: ignore[attr-defined]
    return (pos(s + h) - pos(s - h)) / (2.0 * h)


def random_rotations(n: int, rng: np.random.Generator) -> npt.NDArray[np.float64]:
    q = rng.normal(size=(n, 4))
    return quaternion_to_matrix(q)


# ------------------------------------------------------------------ straight


def test_straight_positions_and_frames() -> None:
    b = beam(start=(1.0, 2.0, 3.0), end=(1.0, 2.0, 7.0), normal=(1.0, 1.0, 5.0))
    c = centreline(b)
    assert isinstance(c, Straight)
    assert c.length == pytest.approx(4.0, rel=1e-15)
    s = np.linspace(0.0, 4.0, 5)
    np.testing.assert_allclose(c.position(s), [[1.0, 2.0, 3.0 + v] for v in s], atol=1e-15)
    f = c.frame(s)
    assert f.shape == (5, 3, 3)
    assert_frames(f)
    for k in range(5):
        np.testing.assert_allclose(f[k, :, 0], np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0))
        np.testing.assert_allclose(f[k, :, 1], np.array([-1.0, 1.0, 0.0]) / math.sqrt(2.0))
        np.testing.assert_allclose(f[k, :, 2], [0.0, 0.0, 1.0])


def test_scalar_parameter_gives_one_row() -> None:
    c = centreline(beam(end=(2.0, 0.0, 0.0)))
    assert c.position(1.0).shape == (1, 3)
    assert c.frame(1.0).shape == (1, 3, 3)


@pytest.mark.parametrize(
    ("end", "axis"),
    [
        ((1.0, 0.0, 0.0), 1),  # tie y/z -> y
        ((0.0, 1.0, 0.0), 0),  # tie x/z -> x
        ((0.0, 0.0, 1.0), 0),  # tie x/y -> x
        ((1.0, 1.0, 1.0), 0),  # three-way tie -> x
        ((-1.0, 2.0, 1.0), 0),  # tie |t_x| = |t_z| -> x
        ((3.0, 1.0, 2.0), 1),  # y least aligned
        ((0.2, 5.0, -3.0), 0),
        ((4.0, -3.0, 0.5), 2),
    ],
)
def test_default_normal_rule(end: tuple[float, float, float], axis: int) -> None:
    c = centreline(beam(end=end))
    f = c.frame(np.array([0.0]))[0]
    t = np.asarray(end) / np.linalg.norm(end)
    e = np.eye(3)[axis]
    expected = e - (e @ t) * t
    np.testing.assert_allclose(f[:, 0], expected / np.linalg.norm(expected), atol=1e-14)
    np.testing.assert_allclose(f[:, 2], t, atol=1e-15)
    assert_frames(f[None])


def test_default_normal_function() -> None:
    np.testing.assert_array_equal(default_normal(np.array([0.6, 0.0, 0.8])), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(default_normal(np.array([0.0, 0.6, 0.8])), [1.0, 0.0, 0.0])


def test_bad_straight_beams_name_the_beam() -> None:
    with pytest.raises(ValueError, match="'b'.*parallel"):
        centreline(beam(end=(0.0, 0.0, 2.0), normal=(0.0, 0.0, -1.0)))
    with pytest.raises(ValueError, match="'b'"):
        centreline(beam(end=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="'b'.*exactly one"):
        centreline(beam())
    with pytest.raises(ValueError, match="'b'.*exactly one"):
        centreline(beam(end=(1.0, 0.0, 0.0), arc=Arc(1.0, 90.0, (1.0, 0, 0), (0, 0, 1.0))))


# ------------------------------------------------------------------ arc


@pytest.mark.parametrize("angle", [45.0, 300.0])
def test_arc_against_closed_form(angle: float) -> None:
    radius = 2.5
    start = np.array([1.0, -2.0, 0.5])
    # direction +y, axis +x: turns from +y towards +z; centre at start + R (x cross y) = +z.
    b = beam(start=tuple(start), arc=Arc(radius, angle, (0.0, 3.0, 0.0), (2.0, 0.0, 0.0)))
    c = centreline(b)
    assert isinstance(c, CircularArc)
    phi = math.radians(angle)
    assert c.length == pytest.approx(radius * phi, rel=1e-15)
    ends = c.position(np.array([0.0, c.length]))
    np.testing.assert_allclose(ends[0], start, atol=1e-14)
    centre = start + radius * np.array([0.0, 0.0, 1.0])
    expected_end = centre + radius * np.array([0.0, math.sin(phi), -math.cos(phi)])
    np.testing.assert_allclose(ends[1], expected_end, atol=1e-14)
    s = np.linspace(0.0, c.length, 41)
    assert np.abs(np.linalg.norm(c.position(s) - centre, axis=1) - radius).max() < 1e-14
    f = c.frame(s)
    assert_frames(f)
    sm = s[1:-1]
    dr = fd_tangent(c, sm, 1e-5)
    assert np.abs(np.linalg.norm(dr, axis=1) - 1.0).max() < 1e-9
    np.testing.assert_allclose(dr, f[1:-1, :, 2], atol=1e-9)
    # default normal: tangent +y -> x; the axis is x, so d1 = x is constant for all s
    np.testing.assert_allclose(f[:, :, 0], np.tile([1.0, 0.0, 0.0], (41, 1)), atol=1e-14)
    # end frame: start frame rotated about x by phi
    np.testing.assert_allclose(f[-1, :, 2], [0.0, math.cos(phi), math.sin(phi)], atol=1e-14)


def test_arc_with_normal_is_rotated_start_frame() -> None:
    b = beam(arc=Arc(10.0, 90.0, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)), normal=(0.0, 0.0, 1.0))
    c = centreline(b)
    f = c.frame(np.array([0.0, c.length]))
    # d1 = z, d3 = x, d2 = d3 x d1 = -y
    np.testing.assert_allclose(
        f[0], np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]), atol=1e-15
    )
    # quarter turn about z: x -> y, -y -> x, z -> z
    np.testing.assert_allclose(f[1], np.column_stack([[0, 0, 1], [1, 0, 0], [0, 1, 0]]), atol=1e-14)
    np.testing.assert_allclose(c.position(np.array([c.length]))[0], [10.0, 10.0, 0.0], atol=1e-13)


def test_bad_arcs_name_the_beam() -> None:
    with pytest.raises(ValueError, match="'b'.*orthogonal"):
        centreline(beam(arc=Arc(1.0, 90.0, (1.0, 0.0, 0.0), (1.0, 0.0, 1.0))))
    with pytest.raises(ValueError, match="'b'.*radius"):
        centreline(beam(arc=Arc(-1.0, 90.0, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))))


# ------------------------------------------------------------------ quaternions


def test_quaternion_matrix_round_trip() -> None:
    rng = np.random.default_rng(7)
    r = list(random_rotations(200, rng))
    # half turns about coordinate axes and random axes, and the identity
    for axis in [np.eye(3)[i] for i in range(3)] + list(rng.normal(size=(5, 3))):
        a = axis / np.linalg.norm(axis)
        r.append(2.0 * np.outer(a, a) - np.eye(3))
    r.append(np.eye(3))
    mats = np.asarray(r)
    q = frame_to_quaternion(mats)
    assert q.shape == (mats.shape[0], 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_matrix(q), mats, atol=2e-15)


@pytest.mark.parametrize("n", [5, 63, 64, 300])
def test_sign_alignment_of_many_sequences_at_once(n: int, monkeypatch) -> None:
    """The vectorised sign rule negates the rows the row-at-a-time one does, rows whose
    product with the previous one is exactly zero included, and the frames of several beams
    in one call (``starts``) give each beam's quaternions as a call of its own, to the bit."""
    import fenicsbeam.centreline as centreline_module

    rng = np.random.default_rng(n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    # row 1 is negated (its product with row 0 is -0.6), and row 2's product with it is
    # exactly zero: the rule keeps row 2 as computed, not negated with row 1
    q[0:3] = [[0, 1.0, 0, 0], [0.8, -0.6, 0, 0], [0, 0, 1.0, 0]]
    mats = quaternion_to_matrix(q)
    monkeypatch.setattr(centreline_module, "_ROW_AT_A_TIME", 10**9)
    one_by_one = frame_to_quaternion(mats)
    monkeypatch.setattr(centreline_module, "_ROW_AT_A_TIME", 0)
    assert np.array_equal(frame_to_quaternion(mats), one_by_one)
    starts = np.unique(np.concatenate([[0], rng.integers(1, n, size=3)]))
    together = frame_to_quaternion(mats, starts)
    monkeypatch.setattr(centreline_module, "_ROW_AT_A_TIME", 10**9)
    for a, b in zip(starts, [*starts[1:], n], strict=True):
        assert np.array_equal(together[a:b], frame_to_quaternion(mats[a:b]))
    assert np.all(np.einsum("ij,ij->i", one_by_one[1:], one_by_one[:-1]) >= 0.0)
    np.testing.assert_allclose(quaternion_to_matrix(together), mats, atol=2e-15)


def test_quaternion_to_matrix_formula() -> None:
    # rotation by angle a about z: q = (cos a/2, 0, 0, sin a/2), any scale
    a = 0.7
    q = 3.0 * np.array([[math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]])
    expected = [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1.0]]
    np.testing.assert_allclose(quaternion_to_matrix(q)[0], expected, atol=1e-15)


def test_quaternions_sign_aligned_along_a_beam() -> None:
    # a full turn and a half about a tilted axis: q(phi) flips sign after one turn, but the
    # aligned sequence varies continuously.
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    b = beam(arc=Arc(1.0, 540.0, (2.0, -1.0, 0.0), tuple(axis)))  # direction is orthogonal
    c = centreline(b)
    s = np.linspace(0.0, c.length, 200)
    q = frame_to_quaternion(c.frame(s))
    assert q[0, 0] >= 0.0
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    assert dots.min() > 0.99
    mid = 0.5 * (q[1:] + q[:-1])
    assert np.linalg.norm(mid, axis=1).min() > 0.99


# ------------------------------------------------------------------ mesh files


def test_helix_msh() -> None:
    c = centreline(beam(start=(1.0, 0.0, 0.0), mesh=MESHES / "helix.msh"))
    assert isinstance(c, SplineCurve)
    assert c.length == pytest.approx(HELIX_LENGTH, rel=1e-6)
    per_segment = c.length / 96
    s = np.linspace(0.0, c.length, 96 * 16 + 1)
    p = c.position(s)
    np.testing.assert_allclose(p[0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(p[-1], [1.0, 0.0, 1.0], atol=1e-14)

    def off_helix(p: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        theta = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
        radial = np.abs(np.hypot(p[:, 0], p[:, 1]) - 1.0)
        axial = np.abs(p[:, 2] - 0.5 * theta / (2.0 * np.pi))
        return np.maximum(radial, axial)

    err = off_helix(p)
    # away from the not-a-knot end segments the O(h^4) error is below 1e-6; the two end
    # segments at each end are a few times larger
    inner = (s > 2 * per_segment) & (s < c.length - 2 * per_segment)
    assert err[inner].max() < 1e-6
    assert err.max() < 1e-5
    f = c.frame(s)
    assert_frames(f)
    sm = s[1:-1]
    dr = fd_tangent(c, sm, 1e-5)
    assert np.abs(np.linalg.norm(dr, axis=1) - 1.0).max() < 1e-8
    np.testing.assert_allclose(dr, f[1:-1, :, 2], atol=1e-8)
    # rotation-minimising: no twist of d1 about d3, d1' . d2 = 0
    h = 1e-5
    dd1 = (c.frame(sm + h)[:, :, 0] - c.frame(sm - h)[:, :, 0]) / (2 * h)
    assert np.abs(np.einsum("ij,ij->i", dd1, f[1:-1, :, 1])).max() < 1e-8
    # default normal at the start: tangent ~ (0, 0.995, 0.079) -> x, projected on the
    # spline's start tangent (which the not-a-knot end condition gets to O(h^3))
    t0 = f[0, :, 2]
    np.testing.assert_allclose(t0, np.array([0.0, 2 * np.pi, 0.5]) / (HELIX_LENGTH / 2), atol=1e-3)
    d1 = np.array([1.0, 0.0, 0.0]) - t0[0] * t0
    np.testing.assert_allclose(f[0, :, 0], d1 / np.linalg.norm(d1), atol=1e-14)


def test_helix_nodes_lie_on_curve() -> None:
    nodes = read_chain(MESHES / "helix.msh")
    assert nodes.shape == (97, 3)
    theta = np.linspace(0.0, 4.0 * np.pi, 97)
    np.testing.assert_allclose(nodes[:, 0], np.cos(theta), atol=1e-15)
    np.testing.assert_allclose(nodes[:, 2], 0.5 * theta / (2 * np.pi), atol=1e-15)


def test_helix_reversed_when_started_at_the_other_end() -> None:
    c = centreline(beam(start=(1.0, 0.0, 1.0), mesh=MESHES / "helix.msh"))
    p = c.position(np.array([0.0, c.length]))
    np.testing.assert_allclose(p, [[1.0, 0.0, 1.0], [1.0, 0.0, 0.0]], atol=1e-14)
    assert c.frame(np.array([0.0]))[0, 2, 2] < 0.0  # going down


def test_quarter_circle_xdmf() -> None:
    c = centreline(beam(mesh=MESHES / "quarter_circle.xdmf", normal=(0.0, 0.0, 1.0)))
    assert c.length == pytest.approx(50.0 * math.pi, rel=1e-7)
    s = np.linspace(0.0, c.length, 257)
    p = c.position(s)
    r = np.linalg.norm(p - np.array([0.0, 100.0, 0.0]), axis=1)
    assert np.abs(r - 100.0).max() < 1e-4
    np.testing.assert_allclose(p[-1], [100.0, 100.0, 0.0], atol=1e-12)
    f = c.frame(s)
    assert_frames(f)
    # planar curve: the transported d1 stays the plane normal
    np.testing.assert_allclose(f[:, :, 0], np.tile([0.0, 0.0, 1.0], (257, 1)), atol=1e-13)
    np.testing.assert_allclose(f[-1, :, 2], [0.0, 1.0, 0.0], atol=1e-4)  # O(h^3) end slope


def test_spline_reproduces_cubic_and_line() -> None:
    # a cubic in the chord-length parameter is not reproduced exactly in arc length, but a
    # straight polyline with unequal nodes is: a straight curve with a constant frame.
    nodes = np.array([[0.0, 0, 0], [0.3, 0.3, 0], [1.0, 1.0, 0], [1.2, 1.2, 0], [3.0, 3.0, 0]])
    c = SplineCurve.through(nodes, normal=(0.0, 0.0, 1.0))
    assert c.length == pytest.approx(3.0 * math.sqrt(2.0), rel=1e-14)
    s = np.linspace(0.0, c.length, 33)
    np.testing.assert_allclose(c.position(s), np.outer(s / math.sqrt(2.0), [1, 1, 0]), atol=1e-14)
    f = c.frame(s)
    np.testing.assert_allclose(f[:, :, 0], np.tile([0.0, 0.0, 1.0], (33, 1)), atol=1e-14)


def test_spline_slopes_not_a_knot_reproduce_cubics() -> None:
    from fenicsbeam.centreline import _hermite_coefficients, _spline_slopes

    t = np.array([0.0, 0.4, 1.1, 1.3, 2.0, 3.2])
    y = np.column_stack([t**3 - 2 * t, 1 - t**2 + 0.5 * t**3, 4 * t])
    slopes = _spline_slopes(t, y)
    np.testing.assert_allclose(slopes[:, 0], 3 * t**2 - 2, atol=1e-12)
    np.testing.assert_allclose(slopes[:, 1], -2 * t + 1.5 * t**2, atol=1e-12)
    coeffs = _hermite_coefficients(t, y, slopes)
    np.testing.assert_allclose(coeffs[:, 3, 0], 1.0, atol=1e-12)
    # three nodes: the parabola
    t3 = np.array([0.0, 1.0, 3.0])
    y3 = np.column_stack([t3**2, t3, np.zeros(3)])
    np.testing.assert_allclose(_spline_slopes(t3, y3)[:, 0], 2 * t3, atol=1e-14)


def _write_msh(path: Path, nodes: list[tuple[float, float, float]], lines: list[list[int]]) -> None:
    etype = 1 if len(lines[0]) == 2 else 8
    out = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat", "$Nodes"]
    n = len(nodes)
    out += [f"1 {n} 1 {n}", f"1 1 0 {n}"]
    out += [str(k + 1) for k in range(n)]
    out += [" ".join(repr(v) for v in p) for p in nodes]
    out += ["$EndNodes", "$Elements", f"1 {len(lines)} 1 {len(lines)}"]
    out += [f"1 1 {etype} {len(lines)}"]
    out += [" ".join(str(v) for v in [k + 1, *e]) for k, e in enumerate(lines)]
    out += ["$EndElements"]
    path.write_text("\n".join(out) + "\n")


def test_msh_three_node_elements_out_of_order(tmp_path: Path) -> None:
    # quarter circle of radius 1 in 4 quadratic elements, listed shuffled and flipped
    phi = np.linspace(0.0, 0.5 * np.pi, 9)
    pts = [(math.sin(a), 1.0 - math.cos(a), 0.0) for a in phi]
    tag = {0: 5, 1: 1, 2: 9, 3: 2, 4: 8, 5: 3, 6: 7, 7: 4, 8: 6}  # node row -> tag
    nodes = [pts[[k for k, v in tag.items() if v == j][0]] for j in range(1, 10)]
    elems = [[tag[4], tag[6], tag[5]], [tag[2], tag[0], tag[1]], [tag[8], tag[6], tag[7]]]
    elems.append([tag[2], tag[4], tag[3]])
    path = tmp_path / "q.msh"
    _write_msh(path, nodes, elems)
    chain = read_chain(path)
    if not np.allclose(chain[0], pts[0]):
        chain = chain[::-1]
    np.testing.assert_allclose(chain, pts, atol=1e-15)  # midpoints in place
    c = centreline(beam(mesh=path))
    assert c.length == pytest.approx(0.5 * math.pi, rel=1e-4)
    np.testing.assert_allclose(c.position(np.array([c.length]))[0], [1.0, 1.0, 0.0], atol=1e-14)


def test_two_node_mesh_is_straight(tmp_path: Path) -> None:
    path = tmp_path / "line.msh"
    _write_msh(path, [(0.0, 0.0, 0.0), (0.0, 3.0, 4.0)], [[1, 2]])
    c = centreline(beam(mesh=path))
    assert c.length == pytest.approx(5.0, rel=1e-15)
    np.testing.assert_allclose(c.position(np.array([2.5]))[0], [0.0, 1.5, 2.0], atol=1e-15)
    np.testing.assert_allclose(c.frame(np.array([4.0]))[0, :, 0], [1.0, 0.0, 0.0], atol=1e-15)


def test_branching_msh_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "branch.msh"
    pts = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0), (1.0, 1.0, 0.0)]
    _write_msh(path, pts, [[1, 2], [2, 3], [2, 4]])
    with pytest.raises(ValueError, match=r"branch\.msh.*branch"):
        read_chain(path)
    with pytest.raises(ValueError, match=r"'b'.*branch\.msh"):
        centreline(beam(mesh=path))


def test_loop_and_disconnected_msh(tmp_path: Path) -> None:
    pts = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (5.0, 5.0, 0.0), (6.0, 5.0, 0.0)]
    loop = tmp_path / "loop.msh"
    _write_msh(loop, pts[:3], [[1, 2], [2, 3], [3, 1]])
    with pytest.raises(ValueError, match=r"loop\.msh.*loop"):
        read_chain(loop)
    apart = tmp_path / "apart.msh"
    _write_msh(apart, pts, [[1, 2], [2, 3], [4, 5]])
    with pytest.raises(ValueError, match=r"apart\.msh.*disconnected"):
        read_chain(apart)


def test_start_not_at_chain_end(tmp_path: Path) -> None:
    path = tmp_path / "line.msh"
    _write_msh(path, [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)], [[1, 2], [2, 3]])
    with pytest.raises(ValueError, match=r"'b'.*line\.msh"):
        centreline(beam(start=(1.0, 0.0, 0.0), mesh=path))


def test_unknown_and_bad_formats_name_the_file(tmp_path: Path) -> None:
    vtk = tmp_path / "curve.vtk"
    vtk.write_text("# vtk DataFile Version 3.0\n")
    with pytest.raises(ValueError, match=r"curve\.vtk"):
        read_chain(vtk)
    with pytest.raises(ValueError, match=r"'b'.*curve\.vtk"):
        centreline(beam(mesh=vtk))
    old = tmp_path / "old.msh"
    old.write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n")
    with pytest.raises(ValueError, match=r"old\.msh.*4\.1"):
        read_chain(old)
    junk = tmp_path / "junk.msh"
    junk.write_text("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 2 1 2\n1 1 0 2\n1\n")
    with pytest.raises(ValueError, match=r"junk\.msh"):
        read_chain(junk)
    missing = tmp_path / "missing.xdmf"
    with pytest.raises(ValueError, match=r"missing\.xdmf"):
        read_chain(missing)
    hdf = tmp_path / "hdf.xdmf"
    text = (MESHES / "quarter_circle.xdmf").read_text().replace('Format="XML"', 'Format="HDF"')
    hdf.write_text(text)
    with pytest.raises(ValueError, match=r"hdf\.xdmf.*XML"):
        read_chain(hdf)
    broken = tmp_path / "broken.xdmf"
    broken.write_text("<Xdmf><Domain>")
    with pytest.raises(ValueError, match=r"broken\.xdmf"):
        read_chain(broken)
    tri = tmp_path / "tri.xdmf"
    tri.write_text((MESHES / "quarter_circle.xdmf").read_text().replace("Polyline", "Triangle"))
    with pytest.raises(ValueError, match=r"tri\.xdmf.*Polyline"):
        read_chain(tri)


def test_no_dolfinx_needed() -> None:
    import fenicsbeam.centreline as mod

    src = Path(mod.__file__).read_text()
    assert "import dolfinx" not in src and "from dolfinx" not in src


def test_a_beam_s_centreline_is_made_once_and_read_only():
    """The planar check and the mesh share a beam's centreline: made once per beam object,
    its arrays read-only, forgotten with the beam; another beam object gets its own."""
    import dataclasses
    import gc

    from fenicsbeam import centreline as module

    b = beam(end=(1.0, 2.0, 0.0))
    curve = centreline(b)
    assert centreline(b) is curve
    assert isinstance(curve, Straight) and not curve.frame0.flags.writeable
    with pytest.raises(ValueError):
        curve.start[0] = 5.0
    other = dataclasses.replace(b, end=(2.0, 2.0, 0.0))
    assert centreline(other) is not curve
    assert np.allclose(centreline(other).position([0.0, math.sqrt(8.0)])[1], [2.0, 2.0, 0.0])
    arc = beam(arc=Arc(radius=2.0, angle=90.0, direction=(1.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0)))
    assert centreline(arc) is centreline(arc)
    key = id(b)
    del b, curve
    gc.collect()
    assert key not in module._CURVES
