"""Spherical (ball) joint: positions coincide, rotation free, optional isotropic spring."""

from __future__ import annotations

from fenicsbeam.joints.base import JointKind
from fenicsbeam.scene import Joint

__all__ = ["Spherical"]


class Spherical(JointKind):
    """Not in the report; robotics users expect it. Spring energy ``kappa (1 - cos phi)``."""

    name = "spherical"
    position = (True, True, True)
    rotation = (False, False, False)

    def springs(self, joint: Joint) -> dict[str, float]:
        """The isotropic rotational spring."""
        return {"spherical": joint.stiffness}
