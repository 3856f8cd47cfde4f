r"""Planar scenes: three unknowns per node, the 3D discretisation restricted to the plane.

A scene is *planar* (:func:`is_planar`) when every reference centreline lies in one plane
(normal :math:`n`), every force and distributed force lies in it, every moment is along
:math:`n`, every revolute, cylindrical and pivot axis is along :math:`n`, every prismatic axis
is in the plane or along :math:`n`, and every section bends in the plane with one stiffness
(:math:`n` a principal axis of the section, or an isotropic section). Such a scene is
symmetric under the reflection through its plane, so the 3D problem [P] has an equilibrium in
the plane (the principle of symmetric criticality), with rotations about :math:`n` only; the
3D Newton, started in the plane, stays on it. (Whether that equilibrium is stable against
out-of-plane buckling is not checked, here or in 3D.)

Plane basis :math:`(e_1, e_2, n)`, right-handed. Unknowns per node: the in-plane displacement
:math:`u = (u_1, u_2)` and the rotation about :math:`n` from the reference frame, as

* ``rotation="half-angle"`` (the default, 3 per node): the nodal angle :math:`\theta_i`; the
  forms are those of ``"quaternion"`` without the gauge, on the quaternion interpolated from
  the nodal unit pairs :math:`(\cos\tfrac{\theta_i}{2}, \sin\tfrac{\theta_i}{2})`, and Newton
  runs on the angles through the chain rule (:mod:`fenicsbeam.reduced`,
  :mod:`fenicsbeam.nodal`);
* ``rotation="quaternion"`` (5 per node): the half-angle pair :math:`(c, s)` of the 3D
  quaternion :math:`q = (c, s\,n)` and its gauge multiplier;
* ``rotation="angle"`` (3 per node): the angle :math:`\theta` interpolated, additive.

``"half-angle"`` and ``"quaternion"`` are exactly the 3D discretisation restricted to the
plane (the same interpolation of the rotation), so their answers equal
:class:`~fenicsbeam.problem.BeamProblem`'s to solver tolerance; ``"angle"`` interpolates the
angle instead of the quaternion, which changes the answer at the level of the
discretisation error (both converge to the same solution; the tests check the rate).

With :math:`R` the rotation by :math:`\theta` about :math:`n` and the reference frame
:math:`\Lambda_0` (its tangent :math:`t_0`, in-plane normal :math:`n_0 = n\times t_0`,
interpolated as in 3D), the strains of MODEL.md eqs. (3)-(4) are, exactly,

.. math:: y = R^T r' - r_0', \quad \Gamma_t = n_0\cdot y, \quad \Gamma_3 = t_0\cdot y,
          \quad K - K_0 = \Lambda_0^T n\,\theta',

and the energy (eq. 5) is :math:`w = \tfrac12 GA_t\Gamma_t^2 + \tfrac12 EA\,\Gamma_3^2 +
\tfrac12 EI_n\theta'^2` with, for :math:`n = \nu_1 d_1 + \nu_2 d_2` in the section frame,
:math:`EI_n = EI_1\nu_1^2 + EI_2\nu_2^2` and :math:`GA_t = GA_1\nu_2^2 + GA_2\nu_1^2` (so a
section with :math:`d_1 = n` bends with :math:`EI_1` and shears with :math:`GA_2`). Dead and
follower moments about :math:`n` are one and the same, with potential :math:`-M\theta`; a pivot
spring is :math:`\tfrac12 k\theta^2`.

Joints keep the 3D layout (multipliers on the point submeshes of the joint vertices, springs
and joint-end loads as two-sided point integrals, end stops as an active set) with three
constraint functions each: :math:`g = (p\cdot(r_c - r_p),\; s\cdot(r_c - r_p) - o,\;
g_\theta)`, :math:`s` the slide axis (fixed or turned by the parent), :math:`p = n\times s`, and
:math:`g_\theta = \theta_c - \theta_p` (``"angle"``) or :math:`\mathrm{vec}(\bar q_p q_c)\cdot n`
(``"quaternion"``). The joint angle is :math:`\varphi = \theta_c - \theta_p`.

:class:`PlanarProblem` has the public interface of :class:`~fenicsbeam.problem.BeamProblem`
(``Solver(PlanarProblem(scene))``, :func:`fenicsbeam.results.summary`, the outputs), and
reports positions, frames, forces and moments as 3D vectors in global coordinates.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from mpi4py import MPI

import dolfinx
import dolfinx.fem
import numpy as np
import numpy.typing as npt
import ufl

from fenicsbeam import kinematics as kin
from fenicsbeam.centreline import (
    CircularArc,
    SplineCurve,
    centreline,
    frame_to_quaternion,
    quaternion_to_matrix,
)
from fenicsbeam.geometry import (
    BeamMesh,
    Group,
    ReferenceFields,
    cellwise,
    chord_fields,
    create_beam_mesh,
    lagrange_element,
)
from fenicsbeam.joints import KINDS, orthonormal_basis
from fenicsbeam.problem import (
    ChainProblem,
    Derived,
    JointState,
    StressPredictor,
    _node_condition,
    _pivot_axes,
    sum_forms,
)
from fenicsbeam.reduced import HalfAnglePredictor, NodalMap
from fenicsbeam.scene import Joint, Load, Scene, SceneError, check_scene
from fenicsbeam.signature import integrate

__all__ = ["PLANE_TOLERANCE", "PlanarGroup", "PlanarProblem", "Plane", "is_planar", "plane_of"]

FloatArray = npt.NDArray[np.float64]

#: Relative tolerance of "in the plane" and "along the normal" (positions relative to the
#: scene's size, directions and stiffness differences relative to their magnitude).
PLANE_TOLERANCE = 1e-10

#: Planar spring laws (index in the joints' ``springs`` data): 3D laws mapped onto them.
_SPRINGS = ("sine", "linear", "slide")
_SPRING_OF = {"revolute_sine": "sine", "spherical": "sine", "revolute_linear": "linear"}
_ROTATIONAL = ("revolute_sine", "revolute_linear", "spherical")


# -- the plane ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Plane:
    """The plane of a planar scene.

    Attributes:
        origin: a point of the plane (the first beam's start), shape (3,).
        normal: unit normal n, shape (3,).
        basis: columns e1, e2, n (right-handed, orthonormal), shape (3, 3).
        section_normals: per beam (nu1, nu2) = (d1 . n, d2 . n), shape (beams, 2).
    """

    origin: FloatArray
    normal: FloatArray
    basis: FloatArray
    section_normals: FloatArray

    @property
    def in_plane(self) -> FloatArray:
        """Columns e1, e2, shape (3, 2): in-plane coordinates to global vectors."""
        return self.basis[:, :2]


def _unit(v: npt.ArrayLike) -> FloatArray:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


def _parallel(a: npt.ArrayLike, n: FloatArray) -> bool:
    return float(np.linalg.norm(np.cross(_unit(a), n))) <= PLANE_TOLERANCE


def _orthogonal(a: npt.ArrayLike, n: FloatArray) -> bool:
    return abs(float(_unit(a) @ n)) <= PLANE_TOLERANCE


def _pivot_axis(axis: npt.ArrayLike | None) -> FloatArray:
    """A pivot without an axis turns about global z (the 3D problem's basis is the identity)."""
    return _unit((0.0, 0.0, 1.0) if axis is None else axis)


def _section_normal(scene: Scene, i: int, curve: Any, n: FloatArray) -> FloatArray | str:
    """(nu1, nu2) = (d1 . n, d2 . n), the same along the beam, or why the beam is not planar."""
    beam = scene.beams[i]
    frames = curve.frame(np.linspace(0.0, curve.length, beam.elements + 1))
    nu = np.einsum("kij,i->kj", frames, n)  # (vertices, 3): d_j . n
    where = f"{scene.locate('beam', i)}: beam {beam.name!r}"
    if np.abs(nu[:, 2]).max() > PLANE_TOLERANCE:
        return f"{where}: its centreline leaves the plane normal to {n.tolist()}"
    if np.abs(nu[:, :2] - nu[0, :2]).max() > PLANE_TOLERANCE:
        return f"{where}: its section frame turns out of the plane"
    nu1, nu2 = float(nu[0, 0]), float(nu[0, 1])
    why = _off_principal(beam.section, nu1, nu2)
    return np.array([nu1, nu2]) if why is None else f"{where}: normal: {why}"


def _off_principal(sec: Any, nu1: float, nu2: float) -> str | None:
    """Why a section whose axes make (d1 . n, d2 . n) = (nu1, nu2) bends out of the plane."""
    for what, a, b in (("EI1, EI2", sec.EI1, sec.EI2), ("GA1, GA2", sec.GA1, sec.GA2)):
        if abs(a - b) * abs(nu1 * nu2) > PLANE_TOLERANCE * max(abs(a), abs(b)):
            return (
                f"the plane normal is not a principal axis of the section (d1 . n = "
                f"{nu1:.6g}, d2 . n = {nu2:.6g}) and {what} differ, so bending in the plane "
                "also bends out of it"
            )
    return None


def _reasons(
    scene: Scene, curves: list[Any], n: FloatArray, origin: FloatArray, size: float
) -> str | None:
    """Why the scene is not planar with normal ``n`` (None: it is)."""
    for i, (b, curve) in enumerate(zip(scene.beams, curves, strict=True)):
        where = f"{scene.locate('beam', i)}: beam {b.name!r}"
        if isinstance(curve, CircularArc):
            if not _parallel(curve.axis, n):
                return f"{where}: arc: its axis is not normal to the plane"
            points = curve.position(np.array([0.0, curve.length]))
        elif isinstance(curve, SplineCurve):
            points = curve.nodes
        else:
            points = curve.position(np.array([0.0, curve.length]))
        if np.abs((points - origin) @ n).max() > PLANE_TOLERANCE * size:
            return f"{where} does not lie in the plane normal to {n.tolist()}"
        if any(b.force_per_length) and not _orthogonal(b.force_per_length, n):
            return f"{where}: force_per_length is out of the plane"
    for i, ld in enumerate(scene.loads):
        where = f"{scene.locate('load', i)}: [[load]] on {ld.beam!r} {ld.at}"
        if any(ld.force) and not _orthogonal(ld.force, n):
            return f"{where}: force is out of the plane"
        if any(ld.moment) and not _parallel(ld.moment, n):
            return f"{where}: moment is not normal to the plane"
    for i, sup in enumerate(scene.supports):
        if sup.kind == "pivot" and not _parallel(_pivot_axis(sup.axis), n):
            where = f"{scene.locate('support', i)}: [[support]] on {sup.beam!r} {sup.at}"
            return f"{where}: pivot axis is not normal to the plane"
    for i, j in enumerate(scene.joints):
        where = f"{scene.locate('joint', i)}: [[joint]] {j.name!r}"
        if j.kind in ("revolute", "cylindrical") and not _parallel(j.axis or (0, 0, 1), n):
            return f"{where}: axis: a {j.kind} axis must be normal to the plane"
        if j.kind == "prismatic":
            axis = j.axis or (0, 0, 1)
            if not (_parallel(axis, n) or _orthogonal(axis, n)):
                return f"{where}: axis: a prismatic axis must be in the plane or normal to it"
    return None


def _normal_of(vectors: list[FloatArray]) -> FloatArray | None:
    """The direction least represented in ``vectors``, if they span more than a line.

    (The thin SVD of three or more vectors: the full one makes an n x n U, and took a 4000-
    beam chain's set-up from 2.3 to 3.2 s in ``bench_setup.py --chain 4000``.)
    """
    if not vectors:
        return None
    _, sv, vt = np.linalg.svd(np.array(vectors), full_matrices=len(vectors) < 3)
    return vt[2] if sv.size > 1 and sv[1] > PLANE_TOLERANCE * sv[0] else None


def _plane_of(scene: Scene) -> Plane | str:
    """The plane of ``scene``, or why there is none (a message naming the key at fault).

    The normal comes from the centrelines if they span a plane, else from the first arc,
    joint or pivot axis or moment (which must be along it), else from the centrelines and
    the forces; a scene on one line with no axis lies in the planes through it holding d1
    or d2 of its first beam. Then every item is checked against that plane.
    """
    curves = [centreline(b) for b in scene.beams]
    origin = np.asarray(scene.beams[0].start, dtype=np.float64)
    points = [origin[None, :]]
    tangents: list[FloatArray] = []
    normal_like: list[FloatArray] = []  # must be along n
    forces: list[FloatArray] = []  # must be orthogonal to n
    for b, c in zip(scene.beams, curves, strict=True):
        if isinstance(c, SplineCurve):
            points.append(c.nodes)
        else:
            points.append(c.position(np.array([0.0, c.length])))
        if isinstance(c, CircularArc):
            normal_like.append(c.axis)
            tangents.append(c.tangent0)
        if any(b.force_per_length):
            forces.append(_unit(b.force_per_length))
    all_points = np.vstack(points)
    size = float(np.linalg.norm(all_points - origin, axis=1).max())
    geometry = list((all_points - origin) / size) + tangents
    normal_like += [
        _unit(j.axis or (0, 0, 1)) for j in scene.joints if j.kind in ("revolute", "cylindrical")
    ]
    normal_like += [_pivot_axis(s.axis) for s in scene.supports if s.kind == "pivot"]
    for ld in scene.loads:
        if any(ld.moment):
            normal_like.append(_unit(ld.moment))
        if any(ld.force):
            forces.append(_unit(ld.force))
    n = _normal_of(geometry)
    if n is None and normal_like:
        n = normal_like[0]
    if n is None:
        n = _normal_of(geometry + forces)
    if n is not None:
        candidates = [n]
    else:  # everything on one line: a plane through it holding a section axis
        f0 = curves[0].frame(np.zeros(1))[0]
        candidates = [f0[:, 1], f0[:, 0]]
    reason = ""
    for n in candidates:
        n = _unit(n)
        n = n if n[int(np.argmax(np.abs(n)))] > 0 else -n
        why = _reasons(scene, curves, n, origin, size)
        normals = []
        if why is None:
            for i, c in enumerate(curves):
                nu = _section_normal(scene, i, c, n)
                if isinstance(nu, str):
                    why = nu
                    break
                normals.append(nu)
        if why is None:
            plane = Plane(origin, n, orthonormal_basis(n), np.array(normals))
            for value in vars(plane).values():  # (shared: read-only)
                value.setflags(write=False)
            return plane
        reason = reason or why
    return reason


def _find_plane(scene: Scene) -> Plane | str:
    """:func:`_plane_of`, once per scene: ``discretise`` asks, then the planar problem.

    (Not kept for centrelines read from files, which may change.)
    """
    kept = _PLANES.get(id(scene))
    if kept is not None and kept[0]() is scene:
        return kept[1]
    plane = _plane_of(scene)
    if any(b.mesh is not None for b in scene.beams):
        return plane
    key = id(scene)
    _PLANES[key] = (weakref.ref(scene, lambda _: _PLANES.pop(key, None)), plane)
    return plane


#: The planes found (or why there is none), by the scene (alive) they were found for.
_PLANES: dict[int, tuple[weakref.ref[Scene], Plane | str]] = {}


def plane_of(scene: Scene) -> Plane:
    """The plane of a planar scene.

    Raises:
        SceneError: the scene is not planar; the message names the key at fault.
    """
    plane = _find_plane(scene)
    if isinstance(plane, str):
        raise SceneError(f"not a planar scene: {plane}")
    return plane


def is_planar(scene: Scene) -> tuple[FloatArray, FloatArray] | None:
    """``(origin, normal)`` of the scene's plane (shapes (3,)), or ``None`` if not planar.

    Planar (module docstring): centrelines (straight, arcs about the normal, mesh curves) in
    one plane; forces in it; moments, revolute, cylindrical and pivot axes along its normal;
    prismatic axes in it or along the normal; each section bending in the plane with one
    stiffness. Spherical and rigid joints are planar at any axis; so is a cylindrical joint
    whose axis is the normal (a hinge whose slide stays zero). A cylindrical joint with an
    in-plane axis turns out of the plane: not planar. Pure numpy, not collective.
    """
    plane = _find_plane(scene)
    return None if isinstance(plane, str) else (plane.origin, plane.normal)


# -- rotation representations ---------------------------------------------------------------
class _Angle:
    """Rotation about n as the angle theta: (u1, u2, theta)."""

    name = "angle"
    size = 3
    #: values of the form unknowns in the reference configuration, and at a clamp
    identity = {0: 0.0, 1: 0.0, 2: 0.0}
    #: Newton's unknowns per node, and their reference values
    nodes = 3
    nodal_identity = identity

    def cos_sin(self, w: Any) -> tuple[Any, Any]:
        return ufl.cos(w[2]), ufl.sin(w[2])

    def angle(self, w: Any) -> Any:
        return w[2]

    def curvature(self, w: Any, d_ds: Any) -> Any:
        return d_ds(w[2])

    def relative(self, wp: Any, wc: Any) -> tuple[Any, Any, Any]:
        """(phi, cos phi, g_theta) of child against parent."""
        phi = wc[2] - wp[2]
        return phi, ufl.cos(phi), phi

    def gauge(self, w: Any) -> Any:
        return None

    def half_angle(self, node: FloatArray) -> tuple[float, float]:
        """Unit (cos, sin) of half the rotation at a node."""
        return float(np.cos(node[2] / 2)), float(np.sin(node[2] / 2))

    def reaction(self, wp: FloatArray, wc: FloatArray) -> float:
        """Moment on the child per unit rotation multiplier: d g_theta / d theta_c."""
        return 1.0


class _Quaternion:
    """Rotation about n as the 3D quaternion (c, s n) and its gauge: (u1, u2, c, s, mu)."""

    name = "quaternion"
    size = 5
    identity = {0: 0.0, 1: 0.0, 2: 1.0, 3: 0.0, 4: 0.0}
    nodes = 5
    nodal_identity = identity

    def cos_sin(self, w: Any) -> tuple[Any, Any]:
        c, s = w[2], w[3]
        return (c**2 - s**2) / (c**2 + s**2), 2 * c * s / (c**2 + s**2)

    def angle(self, w: Any) -> Any:
        return 2 * ufl.atan2(w[3], w[2])

    def curvature(self, w: Any, d_ds: Any) -> Any:
        c, s = w[2], w[3]  # kin.material_curvature of (c, 0, 0, s), along n
        return 2 * (c * d_ds(s) - d_ds(c) * s) / (c**2 + s**2)

    def relative(self, wp: Any, wc: Any) -> tuple[Any, Any, Any]:
        sr = wp[2] * wc[2] + wp[3] * wc[3]  # q_p^* q_c = (sr, wr n)
        wr = wp[2] * wc[3] - wp[3] * wc[2]
        return 2 * ufl.atan2(wr, sr), (sr**2 - wr**2) / (sr**2 + wr**2), wr

    def gauge(self, w: Any) -> Any:
        return w[4], w[2] ** 2 + w[3] ** 2 - 1  # (the multiplier, its condition)

    def half_angle(self, node: FloatArray) -> tuple[float, float]:
        c, s = node[2], node[3]
        norm = float(np.hypot(c, s))
        return float(c / norm), float(s / norm)

    def reaction(self, wp: FloatArray, wc: FloatArray) -> float:
        cp, sp = self.half_angle(wp)
        cc, sc = self.half_angle(wc)
        return 0.5 * (cp * cc + sp * sc)


class _HalfAngle(_Quaternion):
    """Newton on the nodal angles (u1, u2, theta); the forms on (u1, u2, c, s).

    The quaternion (c, s n) is interpolated from the nodal unit pairs (cos theta/2, sin
    theta/2) (:mod:`fenicsbeam.reduced`): the 3D discretisation, without a gauge.
    """

    name = "half-angle"
    size = 4
    identity = {0: 0.0, 1: 0.0, 2: 1.0, 3: 0.0}
    nodes = 3
    nodal_identity = {0: 0.0, 1: 0.0, 2: 0.0}

    def gauge(self, w: Any) -> Any:
        return None

    def half_angle(self, node: FloatArray) -> tuple[float, float]:
        """Of the nodal unknowns (u1, u2, theta)."""
        return float(np.cos(node[2] / 2)), float(np.sin(node[2] / 2))


_ROTATIONS: dict[str, _Angle | _Quaternion] = {
    "angle": _Angle(),
    "quaternion": _Quaternion(),
    "half-angle": _HalfAngle(),
}


# -- joints in the plane --------------------------------------------------------------------
@dataclass(frozen=True)
class _PlanarJoint:
    """A joint seen in the plane.

    Attributes:
        active: constrained components of (transverse, slide, rotation).
        slide: in-plane slide axis s (plane coordinates), shape (2,).
        carried: the slide axis turns with the parent's end.
        springs: stiffness per planar law of ``_SPRINGS``.
        max_slide: end stops (prismatic with an in-plane axis), or None.
    """

    active: tuple[bool, bool, bool]
    slide: FloatArray
    carried: bool
    springs: dict[str, float]
    max_slide: float | None


def _planar_joint(joint: Joint, plane: Plane) -> _PlanarJoint:
    """Constraints, axis and springs of a joint in the plane (the scene is planar)."""
    kind = KINDS[joint.kind]
    springs: dict[str, float] = {}
    for name, k in kind.springs(joint).items():
        if name in _SPRING_OF:
            springs[_SPRING_OF[name]] = springs.get(_SPRING_OF[name], 0.0) + k
    e1 = np.array([1.0, 0.0])
    if joint.kind == "prismatic":
        axis = _unit(joint.axis or (0, 0, 1))
        if not _parallel(axis, plane.normal):  # slides in the plane
            springs["slide"] = joint.stiffness
            s = plane.in_plane.T @ axis
            return _PlanarJoint(
                (True, False, True), s / np.linalg.norm(s), kind.carried(joint), springs,
                kind.max_slide(joint),
            )  # fmt: skip
        return _PlanarJoint((True, True, True), e1, False, springs, None)  # rigid in the plane
    welded = joint.kind == "rigid"
    return _PlanarJoint((True, True, welded), e1, False, springs, None)


def _vertex_dofs(V: dolfinx.fem.FunctionSpace, vertex: int) -> npt.NDArray[np.int32]:
    return dolfinx.fem.locate_dofs_topological(
        V, 0, np.array([vertex], dtype=np.int32), remote=False
    )


def _qmul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product of quaternions (q0, q1, q2, q3), shape (4,)."""
    return np.concatenate(
        [[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])]
    )


def _conj(q: FloatArray) -> FloatArray:
    return np.concatenate([[q[0]], -q[1:]])


def _rotation_about(n: FloatArray, c: float, s: float) -> FloatArray:
    """Rotation by the angle of (cos, sin) = (c, s) about the unit axis n, shape (3, 3)."""
    skew = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    nn = np.outer(n, n)
    return nn + c * (np.eye(3) - nn) + s * skew


@dataclass
class PlanarGroup:
    """The unknowns and kinematics of one group of beams in the plane.

    The 3D quantities (``u``, ``r``, ``q``, ``Lambda``, ``Gamma``, ``K``, ``n``, ``m``) have the
    meaning and shapes of :class:`~fenicsbeam.problem.BeamGroup`'s, in global coordinates.
    The planar forms do not use them: they are made (UFL expressions) when first read
    (:class:`~fenicsbeam.problem.Derived`), by the fields written or a user's energy, not by
    every set-up. The planar kinematics (``u_plane``, ``theta``, ``strain_energy_density``,
    ``test``, ``strains``) are made when the forms first read them, which a set-up from a
    recipe does not (:mod:`fenicsbeam.recipe`).

    Attributes:
        group: its mesh and maps.
        W: space of the forms' unknowns per node: (u1, u2, theta), (u1, u2, c, s, mu) or
            (u1, u2, c, s) (``"half-angle"``).
        w: the forms' unknown function.
        unknown: what Newton solves for: ``w``, or the nodal (u1, u2, theta) from which
            ``"half-angle"`` sets ``w`` (:meth:`PlanarProblem.sync`).
        reference: 3D reference position and frame fields.
        rho0: reference half-angle pair of the tangent in the plane basis, shape (2,):
            the tangent is t0 = (c0^2 - s0^2, 2 c0 s0) / (c0^2 + s0^2).
        u_plane: in-plane displacement (u1, u2), shape (2,).
        theta: rotation angle about the normal (rad).
        u, r: displacement and position, shape (3,).
        q: the rotation as a 3D quaternion (c, s n), shape (4,).
        Lambda: current frame [d1, d2, d3], shape (3, 3).
        Gamma, K: material strains, shape (3,).
        n, m: spatial internal force and moment, shape (3,).
        strain_energy_density: w of eq. (5), per unit reference length.
        dx: beam measure of this group (reduced Gauss; multiply by ``jac`` for ds).
        test: the test function of ``W``.
        strains: the pairs (stiffness, strain) of (Gamma_t, Gamma_3, kappa), as functions of
            any unknown of the space (``w = 1/2 sum C e^2``).
    """

    group: Group
    W: dolfinx.fem.FunctionSpace
    w: dolfinx.fem.Function
    reference: ReferenceFields
    rho0: dolfinx.fem.Function
    dx: ufl.Measure
    unknown: dolfinx.fem.Function
    kinematics: Callable[[], dict[str, Any]]  # the UFL attributes below (:class:`Derived`)

    u_plane = Derived("kinematics")
    theta = Derived("kinematics")
    strain_energy_density = Derived("kinematics")
    test = Derived("kinematics")
    strains = Derived("kinematics")
    derived = Derived("kinematics")  # makes the 3D quantities
    u = Derived()
    r = Derived()
    q = Derived()
    Lambda = Derived()
    Gamma = Derived()
    K = Derived()
    n = Derived()
    m = Derived()


class PlanarProblem(ChainProblem):
    """Spaces, fields and forms of a planar scene, with :class:`BeamProblem`'s interface.

    Args:
        scene: a planar scene (:func:`is_planar`).
        comm: communicator to distribute the beams over.
        rotation: ``"half-angle"`` (3 unknowns per node, the 3D discretisation restricted
            to the plane: the same answers as ``BeamProblem``), ``"quaternion"`` (the same
            with the quaternion's 2 components and its gauge: 5) or ``"angle"`` (3, the
            angle interpolated: the same limit as h -> 0).

    Attributes:
        scene: the description solved.
        plane: its plane.
        rotation: the rotation representation.
        beam_mesh: parent mesh, groups and joint sites.
        groups: unknowns and kinematics of each beam group.
        multipliers: joint multipliers (transverse, slide, rotation), one DG0 (3,) function
            per slot.
        load_factor: :class:`dolfinx.fem.Constant` scaling every load, 0 to 1.
        tau, jac: chord direction and ds/dx (DG0 on the parent mesh).
        energy: total potential (UFL form; every load is conservative in the plane).
        gauge: the quaternion's gauge term (``None`` for ``"half-angle"`` and ``"angle"``).
        virtual_work: per unknown block, ``None`` (no non-conservative loads in the plane).
        bcs: Dirichlet conditions; a list that may change between solves, never re-created.
        stops: touched end stops, joint index -> offset.
    """

    def __init__(
        self,
        scene: Scene,
        comm: MPI.Comm = MPI.COMM_WORLD,
        *,
        rotation: Literal["half-angle", "angle", "quaternion"] = "half-angle",
    ):
        """Build the discretisation of ``scene`` on ``comm`` (collective)."""
        if rotation not in _ROTATIONS:
            raise ValueError(
                f"rotation must be 'half-angle', 'angle' or 'quaternion', got {rotation!r}"
            )
        self.scene = scene
        self.plane = plane_of(scene)  # checks first: before any collective call
        _pivot_axes(scene)
        check_scene(scene)
        self.rotation = rotation
        self._rot = _ROTATIONS[rotation]
        self._index = {b.name: i for i, b in enumerate(scene.beams)}
        self._joints = [_planar_joint(j, self.plane) for j in scene.joints]
        self.beam_mesh: BeamMesh = create_beam_mesh(scene, comm)
        msh = self.beam_mesh.mesh
        self.tau, self.jac = chord_fields(self.beam_mesh)
        self.load_factor = dolfinx.fem.Constant(msh, 0.0)
        self._zero = dolfinx.fem.Constant(msh, 0.0)
        E = self.plane.in_plane
        self._E = dolfinx.fem.Constant(msh, np.ascontiguousarray(E))
        self._Et = dolfinx.fem.Constant(msh, np.ascontiguousarray(E.T))
        self._normal = dolfinx.fem.Constant(msh, self.plane.normal.copy())
        self._define_data()
        self._define_measures()
        self._define_unknowns_and_forms()

    def _structure(self) -> tuple[Any, ...]:
        """The rotation representation and the spring laws present (the plane is data)."""
        present = {name for pj in self._joints for name in pj.springs}
        return self.rotation, tuple(sorted(present))

    def _form_data(self) -> dict[str, Any]:
        objects = {
            "E": self._E, "Et": self._Et, "normal": self._normal, "C": self.C, "nu": self.nu,
            "f": self.f, "point_force": self.point_force, "point_moment": self.point_moment,
            "pivot_stiffness": self.pivot_stiffness,
        }  # fmt: skip
        for i, g in enumerate(self.groups):
            objects |= {f"rho0_{i}": g.rho0, f"x{i}": g.unknown}
            objects |= {f"X{i}": g.unknown.function_space}
        return objects

    # -- set-up ---------------------------------------------------------------------------
    def _define_data(self) -> None:
        """Cellwise section data and loads in the plane; vertex-valued point loads."""
        msh, bm = self.beam_mesh.mesh, self.beam_mesh
        nu = self.plane.section_normals
        DG0 = bm.space(msh, ("DG", 0, (3,)))
        DG0_2 = bm.space(msh, ("DG", 0, (2,)))
        #: (GA_t, EA, EI_n): shear, axial and bending stiffness in the plane
        self.C = dolfinx.fem.Function(DG0, name="C_plane")
        self.nu = dolfinx.fem.Function(DG0_2, name="section_normal")
        self.f = dolfinx.fem.Function(DG0_2, name="force_per_length")
        self._assign_sections()
        cellwise(self.nu, nu[bm.cell_beam])

        P1v = bm.space(msh, ("Lagrange", 1, (2,)))
        P1 = bm.space(msh, ("Lagrange", 1))
        self.point_force = dolfinx.fem.Function(P1v, name="point_force")
        self.point_moment = dolfinx.fem.Function(P1, name="point_moment")
        self.pivot_stiffness = dolfinx.fem.Function(P1, name="pivot_stiffness")
        self._joint_end_map = self._joint_ends()
        self._terms = self.load_terms(self.scene)
        self._assign_loads()
        self._assign_pivot_springs()

    def _assign_sections(self) -> None:
        sections = [b.section for b in self.scene.beams]
        C = np.array(
            [
                (s.GA1 * v[1] ** 2 + s.GA2 * v[0] ** 2, s.EA, s.EI1 * v[0] ** 2 + s.EI2 * v[1] ** 2)
                for s, v in zip(sections, self.plane.section_normals, strict=True)
            ]
        )
        cellwise(self.C, C[self.beam_mesh.cell_beam])

    def _assign_springs(self) -> None:
        self._joints = [_planar_joint(j, self.plane) for j in self.scene.joints]
        self._write_sites(
            "springs", lambda site: [self._joints[site.joint].springs.get(n, 0.0) for n in _SPRINGS]
        )

    def _terms_of(self, load: Load) -> set[str]:
        if (load.beam, load.at) in self._joint_end_map:  # in the joint's integral
            return {"joint loads"}
        terms = {"force"} if any(load.force) else set()
        return terms | ({"moment"} if any(load.moment) else set())  # dead = follower

    def _check_loads(self, scene: Scene) -> None:
        """Every load of ``scene`` in the problem's plane, every section bending in it.

        (A case of a planar problem stays planar.)
        """
        n = self.plane.normal
        for j, (b, nu) in enumerate(zip(scene.beams, self.plane.section_normals, strict=True)):
            why = _off_principal(b.section, float(nu[0]), float(nu[1]))
            if why is not None:
                raise SceneError(
                    f"{scene.locate('beam', j)}: [[beam]] {b.name!r}: {why}: make a 3D "
                    "problem for this case"
                )
        for j, b in enumerate(scene.beams):
            if any(b.force_per_length) and not _orthogonal(b.force_per_length, n):
                raise SceneError(
                    f"{scene.locate('beam', j, 'force_per_length')}: [[beam]] {b.name!r}: "
                    f"force_per_length is out of the problem's plane {n.tolist()}"
                )
        for i, load in enumerate(scene.loads):
            where = f"{scene.locate('load', i)}: [[load]] #{i + 1} on {load.beam!r} {load.at}"
            if any(load.force) and not _orthogonal(load.force, n):
                raise SceneError(f"{where}: force is out of the problem's plane {n.tolist()}")
            if any(load.moment) and not _parallel(load.moment, n):
                raise SceneError(
                    f"{where}: moment is not along the normal of the problem's plane {n.tolist()}"
                )

    def _load_functions(self) -> list[dolfinx.fem.Function]:
        slots = [d["loads"] for d in getattr(self, "_slot_data", [])]
        return [self.f, self.point_force, self.point_moment, *slots]

    def _assign_loads(self) -> None:
        """Distributed forces, point loads at free ends, and at joints (``_joint_loads``)."""
        bm, n, E = self.beam_mesh, self.plane.normal, self.plane.in_plane
        f = np.array([b.force_per_length for b in self.scene.beams], dtype=np.float64) @ E
        cellwise(self.f, f[bm.cell_beam])
        self._joint_loads = {}
        for load in self.scene.loads:
            force = np.asarray(load.force, dtype=np.float64) @ E
            moment = float(np.asarray(load.moment, dtype=np.float64) @ n)  # dead = follower
            key = (load.beam, load.at)
            if key in self._joint_end_map:  # applied in that joint's integral, on its side
                j, side = self._joint_end_map[key]
                store = self._joint_loads.setdefault(j, np.zeros(6))
                store[3 * side : 3 * side + 3] += [*force, moment]
                continue
            self._at_vertex(self.point_force, load.beam, load.at, force)
            self._at_vertex(self.point_moment, load.beam, load.at, moment)

    def _reference_half_angles(self, ref: ReferenceFields, degree: int) -> dolfinx.fem.Function:
        """(c0, s0) at the nodes with R(q0) = Rot(n, 2 atan2(s0, c0)) F_e1, interpolated as q0.

        ``F_e1`` is a fixed frame with d3 = e1; since ``q0 = (c0, s0 n) F_e1`` node by node,
        interpolating (c0, s0) gives the rotation of the 3D problem's interpolated ``q0``.
        """
        n, E = self.plane.normal, self.plane.in_plane
        rho = dolfinx.fem.Function(
            self.beam_mesh.space(ref.r0.function_space.mesh, lagrange_element(degree, (2,)))
        )
        beams, node_beam = np.unique(ref.node_beam, return_inverse=True)
        # (reshaped: a rank may hold no node of this group)
        f0 = np.array([self.beam_mesh.curves[b].frame(np.zeros(1))[0] for b in beams])
        f0 = f0.reshape(len(beams), 3, 3)
        t = f0[:, :, 2] @ E  # (the tangent at s = 0 in the plane)
        beta = np.arctan2(t[:, 1], t[:, 0])
        # q_e1 = q_n(-beta) q_f0: the frame at s = 0 turned back so that d3 = e1 (all beams
        # at once, each quaternion aligned on its own, as one at a time)
        q_f0 = frame_to_quaternion(f0, starts=np.arange(len(beams)))
        c, s_ = np.cos(beta / 2), -np.sin(beta / 2)
        # Hamilton product (c, s_ n) q_f0, then its conjugate e
        e0 = c * q_f0[:, 0] - s_ * (q_f0[:, 1:] @ n)
        ev = c[:, None] * q_f0[:, 1:] + q_f0[:, [0]] * s_[:, None] * n
        ev += s_[:, None] * np.cross(n, q_f0[:, 1:])
        e = np.column_stack([e0, -ev])[node_beam]  # rel = q0 e, node by node
        q0 = ref.q0.x.array.reshape(-1, 4)
        a0, av = q0[:, 0], q0[:, 1:]
        values = rho.x.array.reshape(-1, 2)
        values[:, 0] = a0 * e[:, 0] - np.einsum("ij,ij->i", av, e[:, 1:])
        values[:, 1] = (a0[:, None] * e[:, 1:] + e[:, [0]] * av + np.cross(av, e[:, 1:])) @ n
        return rho

    def _define_group(self, group: Group) -> PlanarGroup:
        """Space, unknowns and kinematics of one group: MODEL.md eqs. (2)-(6) in the plane."""
        degree = self.scene.solver.degree
        rot = self._rot
        W = self.beam_mesh.space(group.mesh, lagrange_element(degree, (rot.size,)))
        w = dolfinx.fem.Function(W, name=f"unknowns_{group.index}")
        for c, value in rot.identity.items():  # the reference configuration
            w.x.array.reshape(-1, rot.size)[:, c] = value
        unknown = w
        if rot.nodes != rot.size:  # Newton on the nodal angles, in their own space
            W3 = self.beam_mesh.space(group.mesh, lagrange_element(degree, (rot.nodes,)))
            unknown = dolfinx.fem.Function(W3, name=f"nodal_unknowns_{group.index}")
        ref = ReferenceFields.create(self.beam_mesh, group, degree)
        rho0 = self._reference_half_angles(ref, degree)
        return PlanarGroup(
            group=group, W=W, w=w, reference=ref, rho0=rho0, dx=self._dx(group.index),
            unknown=unknown, kinematics=lambda: self._group_kinematics(W, w, ref, rho0),
        )  # fmt: skip

    def _group_kinematics(
        self, W: dolfinx.fem.FunctionSpace, w: dolfinx.fem.Function, ref: ReferenceFields,
        rho0: dolfinx.fem.Function,
    ) -> dict[str, Any]:  # fmt: skip
        """The UFL attributes of a group's :class:`PlanarGroup` (made when first read)."""
        rot = self._rot
        u2 = ufl.as_vector([w[0], w[1]])
        c0, s0 = rho0[0], rho0[1]
        t0 = ufl.as_vector([c0**2 - s0**2, 2 * c0 * s0]) / (c0**2 + s0**2)
        n0 = ufl.as_vector([-t0[1], t0[0]])
        dr0 = self._Et * self.d_ds(ref.r0)
        C = self.C

        def pairs(x: Any) -> list[tuple[Any, Any]]:
            """(GA_t, Gamma_t), (EA, Gamma_3), (EI_n, kappa) of an unknown ``x``."""
            cos, sin = rot.cos_sin(x)
            R = ufl.as_matrix([[cos, -sin], [sin, cos]])
            u2 = ufl.as_vector([x[0], x[1]])
            y = R.T * (dr0 + self.d_ds(u2)) - dr0  # Lambda0^T y = Gamma (in-plane components)
            return [
                (C[0], ufl.dot(n0, y)),
                (C[1], ufl.dot(t0, y)),
                (C[2], rot.curvature(x, self.d_ds)),
            ]

        own = pairs(w)

        def strains(x: Any) -> list[tuple[Any, Any]]:
            return own if x is w else pairs(x)

        (_, gamma_t), (_, gamma_3), (_, kappa) = own
        w_density = 0.5 * (C[0] * gamma_t**2 + C[1] * gamma_3**2 + C[2] * kappa**2)

        if rot.name != "angle":
            theta = rot.angle(w)
        else:
            theta = w[2]
        n3, nu = self._normal, self.nu

        def derived() -> dict[str, ufl.core.expr.Expr]:
            """The 3D quantities (outputs and user energies), in global coordinates."""
            cos, sin = rot.cos_sin(w)
            R = ufl.as_matrix([[cos, -sin], [sin, cos]])
            u3 = self._E * u2
            nn = ufl.outer(n3, n3)
            skew = ufl.as_matrix([[0, -n3[2], n3[1]], [n3[2], 0, -n3[0]], [-n3[1], n3[0], 0]])
            R3 = nn + cos * (ufl.Identity(3) - nn) + sin * skew
            if rot.name != "angle":
                q3 = ufl.as_vector([w[2], *(w[3] * n3)])
            else:
                q3 = ufl.as_vector([ufl.cos(w[2] / 2), *(ufl.sin(w[2] / 2) * n3)])
            force = self._E * (R * (C[1] * gamma_3 * t0 + C[0] * gamma_t * n0))
            return {
                "u": u3, "r": ref.r0 + u3, "q": q3, "Lambda": R3 * kin.rotation_matrix(ref.q0),
                "Gamma": ufl.as_vector([nu[1] * gamma_t, -nu[0] * gamma_t, gamma_3]),
                "K": ufl.as_vector([nu[0] * kappa, nu[1] * kappa, 0 * kappa]),
                "n": force, "m": C[2] * kappa * n3,
            }  # fmt: skip

        return {
            "u_plane": u2, "theta": theta, "strain_energy_density": w_density,
            "test": ufl.TestFunction(W), "strains": strains, "derived": derived,
        }  # fmt: skip

    def _define_joint_data(self) -> list[dolfinx.fem.Function]:
        """Per slot: the multipliers and the joints' axes, springs, offsets and loads."""
        bm = self.beam_mesh
        self._slot_data: list[dict[str, dolfinx.fem.Function]] = []
        multipliers = []
        for k, (point_mesh, _) in enumerate(bm.slot_meshes):
            shapes: dict[str, tuple[int, ...]] = {
                "slide": (2,),
                "carried": (),
                "springs": (len(_SPRINGS),),
                "offset": (),
                "loads": (6,),
                "multipliers": (3,),
            }
            data = self._slot_functions(point_mesh, k, shapes)
            multipliers.append(data.pop("multipliers"))
            cells = self._slot_cells(k)
            for site in bm.joints:
                if site.slot != k or site.vertex < 0:
                    continue
                pj = self._joints[site.joint]
                values: dict[str, Any] = {
                    "slide": pj.slide,
                    "carried": float(pj.carried),
                    "springs": [pj.springs.get(name, 0.0) for name in _SPRINGS],
                    "loads": self._joint_loads.get(site.joint, np.zeros(6)),
                }
                for key, value in values.items():
                    f = data[key]
                    bs = f.function_space.dofmap.bs
                    dof = f.function_space.dofmap.list[cells[site.vertex], 0]
                    f.x.array[dof * bs : (dof + 1) * bs] = np.ravel(value)
            self._slot_data.append(data)
        return multipliers

    def _define_forms(self) -> None:
        """Energy (eq. 5, the loads, pivot springs, the joints) and the gauge."""
        scene, lf, jac, rot = self.scene, self.load_factor, self.jac, self._rot
        terms = self._terms  # (a load case may change their values, not these)
        has_f, has_force = "force_per_length" in terms, "force" in terms
        has_moment = "moment" in terms
        has_pivot = any(s.kind == "pivot" for s in scene.supports)
        energy: list[ufl.Form | None] = []
        gauge: list[ufl.Form | None] = []
        self._gauge_parts = []

        self.strain_energy = [integrate(g.strain_energy_density * jac, g.dx) for g in self.groups]
        for i, g in enumerate(self.groups):
            dx, ds = g.dx, self._ds(g.group.index)
            if has_f:
                energy.append(integrate(-lf * ufl.dot(self.f, g.u_plane) * jac, dx))
            if has_force:
                energy.append(integrate(-lf * ufl.dot(self.point_force, g.u_plane), ds))
            if has_moment:  # dead and follower moments about n alike: work M delta theta
                energy.append(integrate(-lf * self.point_moment * g.theta, ds))
            if has_pivot:
                energy.append(integrate(0.5 * self.pivot_stiffness * g.theta**2, ds))
            parts = rot.gauge(g.w)
            self._gauge_parts.append(parts)
            if parts is not None:
                gauge.append(integrate(parts[0] * parts[1], self._dx_nodes(i)))
        if scene.joints:
            energy.append(self._joint_lagrangian())
        self.other_energy = sum_forms(energy)
        total = sum_forms([*self.strain_energy, self.other_energy])
        assert total is not None
        self.energy = total
        self.gauge = sum_forms(gauge)
        self.virtual_work = [None] * len(self.unknowns)

    def _joint_lagrangian(self) -> ufl.Form:
        """Constraints lambda . g, springs and joint-end loads, MODEL.md eqs. (12)-(37)."""
        lf, rot = self.load_factor, self._rot
        present = {name for pj in self._joints for name in pj.springs}
        has_loads = "joint loads" in self._terms
        total: list[ufl.Form | None] = []
        for i, slot, a, b in self._joints_integrated:
            gp, gc = self.groups[a], self.groups[b]
            data = {key: f("+") for key, f in self._slot_data[slot].items()}
            lam = self.multipliers[slot]("+")
            wp, wc = gp.w("+"), gc.w("-")
            cos, sin = rot.cos_sin(wp)
            Rp = ufl.as_matrix([[cos, -sin], [sin, cos]])
            carried = data["carried"]
            s0 = data["slide"]
            s = carried * (Rp * s0) + (1 - carried) * s0
            p = ufl.as_vector([-s[1], s[0]])
            gap = self._Et * (gc.reference.r0("-") - gp.reference.r0("+")) + (
                gc.u_plane("-") - gp.u_plane("+")
            )
            phi, cos_phi, g_theta = rot.relative(wp, wc)
            slide = ufl.dot(s, gap)
            g = ufl.as_vector([ufl.dot(p, gap), slide - data["offset"], g_theta])
            density = ufl.dot(lam, g) + 0.5 * self._zero * ufl.dot(lam, lam)
            springs = data["springs"]
            laws = {"sine": 1 - cos_phi, "linear": phi**2 / 2, "slide": slide**2 / 2}
            for k, name in enumerate(_SPRINGS):
                if name in present:
                    density += springs[k] * laws[name]
            if has_loads:
                L = data["loads"]
                for side, (grp, rst) in enumerate(((gp, "+"), (gc, "-"))):
                    F = ufl.as_vector([L[3 * side], L[3 * side + 1]])
                    M = L[3 * side + 2]
                    density -= lf * (ufl.dot(F, grp.u_plane(rst)) + M * grp.theta(rst))
            total.append(integrate(density, self._dS(i)))
        joints = sum_forms(total)
        assert joints is not None
        return joints

    def _define_supports(self) -> list[dolfinx.fem.DirichletBC]:
        """Clamp (eq. 8): u = 0 and the identity rotation. Pivot (eq. 9, axis n): u = 0."""
        rot = self._rot
        clamp = np.array([rot.nodal_identity[c] for c in range(rot.nodes)])  # (every unknown)
        bcs = []
        for g in self.groups:
            held = self._supported_vertices(g.group)
            W = g.unknown.function_space
            if (clamped := held["clamp"]) is not None:  # every unknown: one condition
                bcs.append(_node_condition(W, clamped, clamp))
            if (pivoted := held["pivot"]) is not None:  # u = 0
                for c in [0, 1]:
                    V = W.sub(c)
                    dofs = dolfinx.fem.locate_dofs_topological(V, 0, np.array(pivoted, np.int32))
                    bcs.append(dolfinx.fem.dirichletbc(np.float64(0.0), dofs, V))
        return bcs

    def _inactive_multiplier_bc(self, slot: int, c: int) -> dolfinx.fem.DirichletBC:
        """Multiplier component ``c`` held at zero where a joint lacks that constraint (now)."""
        inactive = []
        for site in self.beam_mesh.joints:
            active = self._joints[site.joint].active[c] or (c == 1 and site.joint in self.stops)
            if site.slot == slot and not active:
                inactive.append(site.joint)
        cells = self._slot_cells(slot)
        sites = self.beam_mesh.joints
        local = [cells[sites[j].vertex] for j in inactive if sites[j].vertex >= 0]
        V = self._multiplier_space(slot, c)
        dofs = dolfinx.fem.locate_dofs_topological(V, 0, np.array(local, dtype=np.int32))
        return dolfinx.fem.dirichletbc(np.float64(0.0), dofs, V)

    def set_stop(self, joint: int, offset: float | None) -> None:
        """Touch an end stop (slide held at ``offset``) or release it (``None``). Collective."""
        site = self.beam_mesh.joints[joint]
        if offset is None:
            self.stops.pop(joint, None)
        else:
            self.stops[joint] = offset
        if site.vertex >= 0:
            f = self._slot_data[site.slot]["offset"]
            cell = self._slot_cells(site.slot)[site.vertex]
            f.x.array[f.function_space.dofmap.list[cell, 0]] = offset or 0.0
            lam = self.multipliers[site.slot]
            if offset is None:  # a released stop carries no force
                lam.x.array[3 * lam.function_space.dofmap.list[cell, 0] + 1] = 0.0
        i = self._multiplier_bc_index[(site.slot, 1)]
        self.bcs[i] = self._inactive_multiplier_bc(site.slot, 1)  # in place: SNES holds the list

    # -- soft joints ------------------------------------------------------------------------

    def stiffen_rotations(self, extra: float) -> None:
        """Add ``extra`` (moment per radian) to every rotational joint spring and pivot."""
        if not hasattr(self, "_springs0"):
            self._springs0 = [d["springs"].x.array.copy() for d in self._slot_data]
            self._pivot0 = self.pivot_stiffness.x.array.copy()
            self._pivot_mask = np.zeros_like(self._pivot0)
            for sup in self.scene.supports:
                if sup.kind == "pivot":
                    v = self.beam_mesh.end_vertices.get((self._index[sup.beam], sup.at))
                    if v is not None:
                        self._pivot_mask[_vertex_dofs(self.pivot_stiffness.function_space, v)] = 1
        for slot, (data, base) in enumerate(zip(self._slot_data, self._springs0, strict=True)):
            values = base.copy().reshape(-1, len(_SPRINGS))
            for site in self.beam_mesh.joints:
                if site.vertex < 0 or site.slot != slot:
                    continue
                joint = self.scene.joints[site.joint]
                dof = data["springs"].function_space.dofmap.list[
                    self._slot_cells(slot)[site.vertex], 0
                ]
                for name in KINDS[joint.kind].springs(joint):
                    if name in _ROTATIONAL:
                        values[dof, _SPRINGS.index(_SPRING_OF[name])] += extra
            data["springs"].x.array[:] = values.ravel()
        self.pivot_stiffness.x.array[:] = self._pivot0 + extra * self._pivot_mask

    # -- the public forms -------------------------------------------------------------------

    @property
    def node_layout(self) -> tuple[int, slice, slice]:
        """Components per node of a group's unknown, and which are displacement, rotation.

        ``(3, 0:2, 2:3)`` for ``"half-angle"`` and ``"angle"``, ``(5, 0:2, 2:4)`` for
        ``"quaternion"`` (the 3D problem's would be ``(8, 0:3, 3:7)``).
        """
        size = self._rot.nodes
        return size, slice(0, 2), slice(2, 3 if size == 3 else 4)

    def reference_unknowns(self) -> list[FloatArray]:
        """Arrays of every unknown in the reference configuration (no multipliers)."""
        arrays = [np.zeros_like(f.x.array) for f in self.unknowns]
        for a in arrays[: len(self.groups)]:
            for c, value in self._rot.nodal_identity.items():
                a.reshape(-1, self._rot.nodes)[:, c] = value
        return arrays

    @property
    def unknowns(self) -> list[dolfinx.fem.Function]:
        """What Newton solves for: the groups' (nodal) unknowns, then the joint multipliers."""
        return [g.unknown for g in self.groups] + self.multipliers

    @property
    def reduced(self) -> bool:
        """The forms are written on other functions than Newton's unknowns (``"half-angle"``)."""
        return self._rot.nodes != self._rot.size

    @property
    def predictor(self) -> StressPredictor:
        """The ``"mip"`` tangent's iterates, made on first use.

        :class:`~fenicsbeam.reduced.HalfAnglePredictor` for ``"half-angle"``.
        """
        if "_predictor" not in self.__dict__:
            if self.reduced and self.uses_mip:
                nodal = [g.unknown for g in self.groups]
                self._predictor = HalfAnglePredictor(nodal, [g.w for g in self.groups])
            else:
                return super().predictor
        return self._predictor

    def sync(self) -> None:
        """Set the forms' (u1, u2, c, s) from the nodal (u1, u2, theta) (``"half-angle"``)."""
        if "_nodal_maps" not in self.__dict__:  # (views of the arrays, made on first use)
            self._nodal_maps = (
                [NodalMap(g.unknown.x.array, g.w.x.array) for g in self.groups]
                if self.reduced else []
            )  # fmt: skip
        for phi in self._nodal_maps:
            phi()

    def active_constraints(self) -> int:
        """Number of active equality constraints (collective: global sizes).

        The gauge of every node but the clamped ones (``"quaternion"`` only), each joint's
        kept constraints, and the slide of a joint resting on an end stop. The inertia of
        the Newton matrix minus this is the number of unstable modes *in the plane*.
        """
        gauges = 0
        if self.gauge is not None:
            nodes = sum(g.W.dofmap.index_map.size_global for g in self.groups)
            gauges = nodes - sum(1 for s in self.scene.supports if s.kind == "clamp")
        kept = sum(
            sum(pj.active) + (1 if i in self.stops and not pj.active[1] else 0)
            for i, pj in enumerate(self._joints)
        )
        return gauges + kept

    # -- reading results ---------------------------------------------------------------------
    def _node(self, beam: int, vertex: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Unknowns, 3D position and 3D reference quaternion at a local parent vertex."""
        g = self.groups[self.beam_mesh.beam_group[beam]]
        v = int(g.group.vertex_to_sub[vertex])
        V = g.unknown.function_space
        node = g.unknown.x.array.reshape(-1, self._rot.nodes)[_vertex_dofs(V, v)[0]]
        d = _vertex_dofs(g.reference.r0.function_space, v)[0]
        r0 = g.reference.r0.x.array.reshape(-1, 3)[d]
        q0 = g.reference.q0.x.array.reshape(-1, 4)[d]
        return node.copy(), r0 + self.plane.in_plane @ node[:2], q0

    def _node_state(self, beam: int, vertex: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, spatial rotation quaternion (unit, (c, s n)) and frame at a vertex."""
        node, r, q0 = self._node(beam, vertex)
        n = self.plane.normal
        c, s = self._rot.half_angle(node)
        q = np.concatenate([[c], s * n])
        frame = _rotation_about(n, c * c - s * s, 2 * c * s) @ quaternion_to_matrix(q0[None])[0]
        return r, q, frame

    def joint_state(self, name: str) -> JointState:
        """Angle, slide, transmitted force and moment of a joint, in the 3D layout (collective).

        ``multipliers`` are those the 3D problem would have (its six constraint functions
        and their frames), computed from the planar reactions.
        """
        names = [j.name for j in self.scene.joints]
        if name not in names:
            raise KeyError(f"no joint named {name!r}")
        i = names.index(name)
        site = self.beam_mesh.joints[i]
        kind = KINDS[self.scene.joints[i].kind]
        data = np.zeros(2 + 3 * 4 + 6)
        if site.owned:
            data = self._local_joint_state(i)
        data = self.beam_mesh.comm.allreduce(data, op=MPI.SUM)
        mask = np.array(kind.position + kind.rotation, dtype=float)
        if i in self.stops:
            mask[2] = 1.0
        return JointState(
            angle=float(data[0]), slide=float(data[1]), force=data[2:5], moment=data[5:8],
            position_gap=data[8:11] * mask[:3], rotation_gap=data[11:14] * mask[3:],
            multipliers=data[14:20],
        )  # fmt: skip

    def _local_joint_state(self, i: int) -> FloatArray:
        """The joint's numbers on the rank owning its vertex, from nodal values."""
        joint, site, pj = self.scene.joints[i], self.beam_mesh.joints[i], self._joints[i]
        kind, n, E = KINDS[joint.kind], self.plane.normal, self.plane.in_plane
        beam_p, beam_c = self._index[joint.parent], self._index[joint.child]
        wp, _, _ = self._node(beam_p, site.vertex)
        wc, _, _ = self._node(beam_c, site.vertex)
        rp, qp, _ = self._node_state(beam_p, site.vertex)
        rc, qc, _ = self._node_state(beam_c, site.vertex)
        # the planar reactions: force and moment on the child's start, dL/dr_c and dL/dtheta_c
        lam = self._joint_multipliers(i)
        cp, sp = self._rot.half_angle(wp)
        cc, sc = self._rot.half_angle(wc)
        Rp2 = np.array([[cp * cp - sp * sp, -2 * cp * sp], [2 * cp * sp, cp * cp - sp * sp]])
        s2 = Rp2 @ pj.slide if pj.carried else pj.slide
        p2 = np.array([-s2[1], s2[0]])
        gap = rc - rp
        slide2 = float(s2 @ (E.T @ gap))
        force = E @ (lam[0] * p2 + lam[1] * s2 + pj.springs.get("slide", 0.0) * slide2 * s2)
        if self._rot.name == "angle":
            phi = float(wc[2] - wp[2])
        else:
            phi = 2 * float(np.arctan2(cp * sc - sp * cc, cp * cc + sp * sc))
        moment = lam[2] * self._rot.reaction(wp, wc) + pj.springs.get("sine", 0.0) * np.sin(phi)
        moment = (moment + pj.springs.get("linear", 0.0) * phi) * n
        # the 3D problem's view of the same state (problem.BeamProblem._local_joint_state)
        Rp = quaternion_to_matrix(qp[None])[0]
        hinge = orthonormal_basis(kind.hinge_axis(joint))
        S = orthonormal_basis(kind.slide_axis(joint))
        if kind.carried(joint):
            S = Rp @ S
        rel = _qmul(_conj(qp), qc)
        s, v = rel[0], rel[1:]
        a = hinge[:, 2]
        # 3D's angle, 2 atan2(a . v, s), from phi (no cancellation in v at small angles)
        half = np.array([np.cos(phi / 2), np.sin(phi / 2)])
        angle = (
            2 * np.arctan2((a @ n) * half[1], half[0])
            if kind.name != "spherical"
            else 2 * np.arctan2(abs(half[1]), abs(half[0]))
        )
        slide = float(S[:, 2] @ gap)
        springs = kind.springs(joint)
        spring_moment = np.zeros(3)
        if "revolute_sine" in springs:
            spring_moment += springs["revolute_sine"] * np.sin(angle) * (Rp @ a)
        if "revolute_linear" in springs:
            spring_moment += springs["revolute_linear"] * angle * (Rp @ a)
        if "spherical" in springs and np.linalg.norm(v) > 0:
            spring_moment += springs["spherical"] * np.sin(angle) * (Rp @ (v / np.linalg.norm(v)))
        mask = np.array(kind.position + kind.rotation, dtype=bool)
        if i in self.stops:
            mask[2] = True
        lam3 = np.zeros(6)
        lam3[:3] = S.T @ (force - springs.get("slide", 0.0) * slide * S[:, 2])
        # moment = 1/2 Rp sum_k lambda_k (s h_k + v x h_k) over the constrained rotations
        A = 0.5 * Rp @ np.column_stack([s * h + np.cross(v, h) for h in hinge.T])
        on = mask[3:]
        if on.any():
            lam3[3:][on] = np.linalg.lstsq(A[:, on], moment - spring_moment, rcond=None)[0]
        lam3[:3] *= mask[:3]
        g_r = S.T @ gap - np.array([0.0, 0.0, self.stops.get(i, 0.0)])
        g_t = hinge.T @ v
        return np.concatenate([[angle, slide], force, moment, g_r, g_t, lam3])

    def _joint_multipliers(self, i: int) -> FloatArray:
        site = self.beam_mesh.joints[i]
        cell = self._slot_cells(site.slot)[site.vertex]
        lam = self.multipliers[site.slot]
        dof = lam.function_space.dofmap.list[cell, 0]
        return lam.x.array[3 * dof : 3 * dof + 3].copy()
