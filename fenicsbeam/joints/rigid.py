"""Rigid joint: the two ends welded, at any angle (a kinked frame)."""

from __future__ import annotations

from fenicsbeam.joints.base import JointKind

__all__ = ["Rigid"]


class Rigid(JointKind):
    """Positions coincide and the relative rotation stays the reference one."""

    name = "rigid"
    position = (True, True, True)
    rotation = (True, True, True)
