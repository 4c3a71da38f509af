"""The built-in robots by name: the one place that maps a name to its class."""

from __future__ import annotations

from qpucm.exceptions import UnknownNameError
from qpucm.robots.base import Robot
from qpucm.robots.ideal import IdealRobot

ROBOT_NAMES = ("ideal", "spacefab", "panda")


def load_robot(name: str) -> Robot:
    """Build a robot by name (``ideal``, ``spacefab`` or ``panda``).

    Raises:
        UnknownNameError: naming the field ``robot`` and the allowed names.
    """
    if name == "ideal":
        return IdealRobot()
    if name == "spacefab":
        from qpucm.robots.spacefab import SpaceFab

        return SpaceFab()
    if name == "panda":
        from qpucm.robots.panda import PandaArm

        return PandaArm()
    raise UnknownNameError("robot", name, ROBOT_NAMES)
