"""Robots behind one interface: the ideal end effector, the SpaceFAB hexapod, a Panda arm."""

from __future__ import annotations

from qpucm.exceptions import UnknownNameError
from qpucm.robots.base import Drive, DriveStep, JointLimits, LimitEvent, Robot, WorkspaceLimits
from qpucm.robots.ideal import IdealRobot

ROBOT_NAMES = ("ideal", "spacefab", "panda")


def load_robot(name: str) -> Robot:
    """Build a robot by name (``ideal``, ``spacefab`` or ``panda``)."""
    if name == "ideal":
        return IdealRobot()
    if name == "spacefab":
        from qpucm.robots.spacefab import SpaceFab

        return SpaceFab()
    if name == "panda":
        from qpucm.robots.panda import PandaArm

        return PandaArm()
    raise UnknownNameError("robot", name, ROBOT_NAMES)


__all__ = [
    "ROBOT_NAMES",
    "Drive",
    "DriveStep",
    "IdealRobot",
    "JointLimits",
    "LimitEvent",
    "Robot",
    "WorkspaceLimits",
    "load_robot",
]
