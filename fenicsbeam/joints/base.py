r"""What every joint kind shares: the constraint functions, the spring laws, the protocol.

At a joint the parent's end (position :math:`r_p`, rotation :math:`q_p` from its reference
frame) and the child's start (:math:`r_c`, :math:`q_c`) are tied by six constraint functions
of which each kind keeps some (the others' multipliers are held at zero):

.. math:: g_r = S^T (r_c - r_p) - o, \qquad
          g_\theta = B_h^T\,\mathrm{vec}(\bar q_p q_c),

with :math:`S = [s_1, s_2, s_3]` the slide frame (third axis the slide axis; fixed, or carried
by the parent, :math:`S = R(q_p) S_0`), :math:`o` the end-stop offset, :math:`B_h` the hinge
frame (third axis the hinge axis :math:`a`), and :math:`\bar q_p q_c` the relative rotation
of child and parent (identity in the reference configuration: joints at any angle are
stress free). The spring laws are functions of the relative rotation angle
:math:`\varphi = 2\,\mathrm{atan2}(a\cdot v, s)`, :math:`(s, v) = \bar q_p q_c`, and of the
slide :math:`\delta = s_3\cdot(r_c - r_p)` (MODEL.md eqs. 15, 25, 31).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt
import ufl

from fenicsbeam import kinematics as kin
from fenicsbeam.scene import Joint

__all__ = ["SPRINGS", "JointKind", "JointTerms", "orthonormal_basis"]


def orthonormal_basis(axis: npt.ArrayLike | None) -> npt.NDArray[np.float64]:
    """A rotation matrix whose third column is ``axis`` (identity for ``None``), shape (3, 3).

    The first column is ``e_k x axis``, normalised, for the ``e_k`` of the axis' smallest
    component; the second completes the right-handed triad. (In floats, not numpy: a chain
    asks for two per joint, and numpy's ``cross`` of one pair takes 20 microseconds.)
    """
    if axis is None:
        return np.eye(3)
    x, y, z = (float(c) for c in np.ravel(axis))
    n = math.sqrt(x * x + y * y + z * z)
    a = (x / n, y / n, z / n)
    k = min(range(3), key=lambda i: abs(a[i]))  # (the first of equal ones, as np.argmin)
    h = tuple(1.0 if i == k else 0.0 for i in range(3))
    b1 = _cross(h, a)
    m = math.sqrt(b1[0] * b1[0] + b1[1] * b1[1] + b1[2] * b1[2])
    b1 = (b1[0] / m, b1[1] / m, b1[2] / m)
    b2 = _cross(a, b1)
    return np.array([[b1[i], b2[i], a[i]] for i in range(3)])


def _cross(u: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, float, float]:
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


@dataclass(frozen=True)
class JointTerms:
    r"""The UFL quantities of one joint integral (parent side '+', child side '-').

    Attributes:
        gap: :math:`r_c - r_p`, shape (3,).
        slide_frame: :math:`S`, shape (3, 3).
        relative: :math:`\bar q_p q_c`, shape (4,).
        hinge_frame: :math:`B_h`, shape (3, 3).
    """

    gap: ufl.core.expr.Expr
    slide_frame: ufl.core.expr.Expr
    relative: ufl.core.expr.Expr
    hinge_frame: ufl.core.expr.Expr

    @property
    def axis_component(self) -> ufl.core.expr.Expr:
        r""":math:`a\cdot v`, the relative rotation's vector part along the hinge axis."""
        return ufl.dot(self.hinge_frame[:, 2], kin.vector_part(self.relative))

    @property
    def angle(self) -> ufl.core.expr.Expr:
        r""":math:`\varphi`, the relative rotation about the hinge axis (rad)."""
        return 2 * ufl.atan2(self.axis_component, self.relative[0])

    @property
    def cos_angle(self) -> ufl.core.expr.Expr:
        r"""Cosine of the angle without trigonometry.

        :math:`\cos\varphi = (s^2 - w^2)/(s^2 + w^2)` with :math:`w = a\cdot v`.
        """
        s, w = self.relative[0], self.axis_component
        return (s**2 - w**2) / (s**2 + w**2)

    @property
    def slide(self) -> ufl.core.expr.Expr:
        r""":math:`\delta = s_3\cdot(r_c - r_p)`."""
        return ufl.dot(self.slide_frame[:, 2], self.gap)


def _revolute_sine(t: JointTerms) -> ufl.core.expr.Expr:
    """Energy kappa (1 - cos phi): the report's restoring moment kappa sin(phi), eq. (25)."""
    return 1 - t.cos_angle


def _revolute_linear(t: JointTerms) -> ufl.core.expr.Expr:
    """Energy kappa phi^2 / 2: moment kappa phi."""
    return t.angle**2 / 2


def _slide(t: JointTerms) -> ufl.core.expr.Expr:
    """Energy kappa delta^2 / 2: restoring force kappa delta along the axis, eq. (31)."""
    return t.slide**2 / 2


def _spherical(t: JointTerms) -> ufl.core.expr.Expr:
    """Energy kappa (1 - cos phi) = 2 kappa |v|^2 / |q|^2 for a rotation phi about any axis."""
    v = kin.vector_part(t.relative)
    return 2 * ufl.dot(v, v) / ufl.dot(t.relative, t.relative)


#: Spring laws: name -> energy per unit stiffness as a function of the joint's terms.
SPRINGS = {
    "revolute_sine": _revolute_sine,
    "revolute_linear": _revolute_linear,
    "slide": _slide,
    "spherical": _spherical,
}


class JointKind:
    r"""One kind of joint: which constraints it keeps, which springs it has.

    Attributes:
        name: the scene's ``kind``.
        position: constrained components of :math:`g_r` (slide-frame axes 1, 2, 3).
        rotation: constrained components of :math:`g_\theta` (hinge-frame axes 1, 2, 3).
    """

    name: ClassVar[str]
    position: ClassVar[tuple[bool, bool, bool]]
    rotation: ClassVar[tuple[bool, bool, bool]]

    def hinge_axis(self, joint: Joint) -> npt.ArrayLike | None:
        """Axis of the hinge frame (reference, global)."""
        return joint.axis

    def slide_axis(self, joint: Joint) -> npt.ArrayLike | None:
        """Axis of the slide frame (reference, global)."""
        return None

    def carried(self, joint: Joint) -> bool:
        """The slide frame turns with the parent's end."""
        return joint.axis_frame == "parent"

    def springs(self, joint: Joint) -> dict[str, float]:
        """Stiffness of each spring law (names of :data:`SPRINGS`)."""
        return {}

    def max_slide(self, joint: Joint) -> float | None:
        """End stops on the slide, if any."""
        return None
