"""Robots behind one interface: the ideal end effector, the SpaceFAB hexapod, a Panda arm,
and any Pinocchio arm (:class:`PinocchioRobot`, loaded on first use: it imports Pinocchio)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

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


#: names loaded on first use: ``{name: module}``
_LAZY = {
    "PinocchioRobot": "qpucm.robots.pinocchio_robot",
    "RobotSpec": "qpucm.robots.spec",
    "parse_robot": "qpucm.robots.spec",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'qpucm.robots' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


if TYPE_CHECKING:
    from qpucm.robots.pinocchio_robot import PinocchioRobot
    from qpucm.robots.spec import RobotSpec, parse_robot

__all__ = [
    "ROBOT_NAMES",
    "PinocchioRobot",
    "RobotSpec",
    "parse_robot",
    "Drive",
    "DriveStep",
    "IdealRobot",
    "JointLimits",
    "LimitEvent",
    "Robot",
    "WorkspaceLimits",
    "load_robot",
]
