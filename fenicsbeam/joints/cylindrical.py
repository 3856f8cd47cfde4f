"""Cylindrical joint, MODEL.md eqs. (35)-(37): revolute and prismatic about one axis."""

from __future__ import annotations

import numpy.typing as npt

from fenicsbeam.joints.base import JointKind
from fenicsbeam.scene import Joint

__all__ = ["Cylindrical"]


class Cylindrical(JointKind):
    """Shared hinge director, slide along it; a rotational and an axial spring."""

    name = "cylindrical"
    position = (True, True, False)
    rotation = (True, True, False)

    def slide_axis(self, joint: Joint) -> npt.ArrayLike | None:
        """The slide axis is the hinge axis."""
        return joint.axis

    def springs(self, joint: Joint) -> dict[str, float]:
        """Both springs."""
        return {f"revolute_{joint.law}": joint.rotational_stiffness, "slide": joint.axial_stiffness}

    def max_slide(self, joint: Joint) -> float | None:
        """End stops."""
        return joint.max_slide
