"""Joint kinds: one small class each, behind :class:`~fenicsbeam.joints.base.JointKind`."""

from __future__ import annotations

from fenicsbeam.joints.base import SPRINGS, JointKind, JointTerms, orthonormal_basis
from fenicsbeam.joints.cylindrical import Cylindrical
from fenicsbeam.joints.prismatic import Prismatic
from fenicsbeam.joints.revolute import Revolute
from fenicsbeam.joints.rigid import Rigid
from fenicsbeam.joints.spherical import Spherical

__all__ = ["KINDS", "SPRINGS", "JointKind", "JointTerms", "orthonormal_basis"]

#: Joint kinds by the scene's ``kind``.
KINDS: dict[str, JointKind] = {
    k.name: k() for k in (Revolute, Prismatic, Cylindrical, Rigid, Spherical)
}
