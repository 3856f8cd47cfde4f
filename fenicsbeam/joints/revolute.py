"""Revolute joint, MODEL.md eqs. (12)-(15): a hinge with a restoring moment about its axis."""

from __future__ import annotations

from fenicsbeam.joints.base import JointKind
from fenicsbeam.scene import Joint

__all__ = ["Revolute"]


class Revolute(JointKind):
    """Positions coincide; the relative rotation is about the hinge axis (a common director).

    The restoring moment is ``kappa sin(phi)`` (``law = "sine"``, the report's) or
    ``kappa phi`` (``"linear"``) along the current axis; zero in the reference configuration.
    """

    name = "revolute"
    position = (True, True, True)
    rotation = (True, True, False)

    def springs(self, joint: Joint) -> dict[str, float]:
        """The rotational spring."""
        return {f"revolute_{joint.law}": joint.stiffness}
