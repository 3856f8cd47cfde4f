r"""Rotations as quaternions and the strain measures of MODEL.md eqs. (3)-(4), in UFL.

A rotation is carried by a quaternion :math:`q = (q_0, \mathbf{q}_v)` of any non-zero length:
it stands for the rotation of :math:`q/|q|`, so every formula below is homogeneous of degree
zero in :math:`q` and is a polynomial over :math:`|q|^2` (no square roots, no trigonometry,
no singularity at any angle). The discrete unknowns are held at unit length at the nodes by a
Lagrange multiplier (see :mod:`fenicsbeam.problem`).

Conventions: quaternions are UFL vectors of length 4, ``(q0, q1, q2, q3)``; 3-vectors are
UFL vectors of length 3; the director frame is :math:`\Lambda = [d_1, d_2, d_3]` (columns).
"""

from __future__ import annotations

import ufl

__all__ = [
    "conjugate",
    "material_curvature",
    "material_spin",
    "multiply",
    "rotation_matrix",
    "scalar_part",
    "spatial_spin",
    "vector_part",
]


def scalar_part(q: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    """:math:`q_0`."""
    return q[0]


def vector_part(q: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r""":math:`\mathbf{q}_v = (q_1, q_2, q_3)`."""
    return ufl.as_vector([q[1], q[2], q[3]])


def _quaternion(s: ufl.core.expr.Expr, v: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    return ufl.as_vector([s, v[0], v[1], v[2]])


def conjugate(q: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r""":math:`\bar q = (q_0, -\mathbf{q}_v)`."""
    return _quaternion(q[0], -vector_part(q))


def multiply(a: ufl.core.expr.Expr, b: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r"""Hamilton product :math:`ab = (a_0 b_0 - a_v\cdot b_v,\; a_0 b_v + b_0 a_v + a_v\times b_v)`.

    ``rotation_matrix(multiply(a, b)) == rotation_matrix(a) * rotation_matrix(b)``.
    """
    av, bv = vector_part(a), vector_part(b)
    return _quaternion(a[0] * b[0] - ufl.dot(av, bv), a[0] * bv + b[0] * av + ufl.cross(av, bv))


def rotation_matrix(q: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r"""The rotation of :math:`q/|q|`, shape (3, 3).

    .. math:: R(q) = \frac{(q_0^2 - \mathbf{q}_v\cdot\mathbf{q}_v) I
              + 2\,\mathbf{q}_v \otimes \mathbf{q}_v + 2 q_0 [\mathbf{q}_v]_\times}{|q|^2}
    """
    q0, qv = q[0], vector_part(q)
    skew = ufl.as_matrix([[0, -qv[2], qv[1]], [qv[2], 0, -qv[0]], [-qv[1], qv[0], 0]])
    return ((q0**2 - ufl.dot(qv, qv)) * ufl.Identity(3) + 2 * ufl.outer(qv, qv) + 2 * q0 * skew) / (
        ufl.dot(q, q)
    )


def material_curvature(q: ufl.core.expr.Expr, dq: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r"""Curvature: the axial vector of :math:`R^T R'` (MODEL.md eq. 3, :math:`u_j`).

    Given :math:`q` and :math:`q'`,

    .. math:: K = \frac{2\,\mathrm{vec}(\bar q\, q')}{|q|^2}
              = \frac{2 (q_0 \mathbf{q}_v' - q_0' \mathbf{q}_v - \mathbf{q}_v\times\mathbf{q}_v')}
                     {|q|^2}

    The same formula with a variation :math:`\delta q` in place of :math:`q'` is the material
    spin (:func:`material_spin`).
    """
    qv, dqv = vector_part(q), vector_part(dq)
    return 2 * (q[0] * dqv - dq[0] * qv - ufl.cross(qv, dqv)) / ufl.dot(q, q)


def material_spin(q: ufl.core.expr.Expr, dq: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r"""Material (body-frame) virtual rotation :math:`\delta\Theta`.

    :math:`R^T\delta R = [\delta\Theta]_\times`.

    The virtual work of a follower moment :math:`R M` is :math:`M\cdot\delta\Theta`.
    """
    return material_curvature(q, dq)


def spatial_spin(q: ufl.core.expr.Expr, dq: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
    r"""Spatial virtual rotation :math:`\delta\theta`.

    :math:`\delta R\, R^T = [\delta\theta]_\times`, and

    .. math:: \delta\theta = \frac{2 (q_0 \delta\mathbf{q}_v - \delta q_0 \mathbf{q}_v
              + \mathbf{q}_v\times\delta\mathbf{q}_v)}{|q|^2}

    The virtual work of a dead moment :math:`M` (fixed spatial axis) is :math:`M\cdot\delta\theta`;
    in 3D it is not the variation of any function of the rotation.
    """
    qv, dqv = vector_part(q), vector_part(dq)
    return 2 * (q[0] * dqv - dq[0] * qv + ufl.cross(qv, dqv)) / ufl.dot(q, q)
