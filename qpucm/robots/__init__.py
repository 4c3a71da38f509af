"""Robots behind one interface: the ideal end effector, the SpaceFAB hexapod, a Panda arm,
and any Pinocchio arm (:class:`PinocchioRobot`, loaded on first use: it imports Pinocchio)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from qpucm.robots.base import Drive, DriveStep, JointLimits, LimitEvent, Robot, WorkspaceLimits
from qpucm.robots.catalogue import ROBOT_NAMES, load_robot
from qpucm.robots.ideal import IdealRobot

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
