"""Prismatic joint, MODEL.md eqs. (30)-(33): a slider with a restoring force along its axis."""

from __future__ import annotations

import numpy.typing as npt

from fenicsbeam.joints.base import JointKind
from fenicsbeam.scene import Joint

__all__ = ["Prismatic"]


class Prismatic(JointKind):
    """End frames rigidly linked; the ends separate only along the axis, force ``kappa delta``.

    The axis is carried by the parent's end frame (``axis_frame = "parent"``, exact) or fixed
    in space (``"global"``, the report's first approximation); ``max_slide`` adds end stops.
    """

    name = "prismatic"
    position = (True, True, False)
    rotation = (True, True, True)

    def hinge_axis(self, joint: Joint) -> npt.ArrayLike | None:
        """No hinge: the rotations are welded."""
        return None

    def slide_axis(self, joint: Joint) -> npt.ArrayLike | None:
        """The slide axis."""
        return joint.axis

    def springs(self, joint: Joint) -> dict[str, float]:
        """The axial spring."""
        return {"slide": joint.stiffness}

    def max_slide(self, joint: Joint) -> float | None:
        """End stops."""
        return joint.max_slide
