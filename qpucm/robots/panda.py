"""A Franka Emika Panda arm (7 DOF) from ``example-robot-data``, holding the tool at R_e: one
:class:`~qpucm.robots.pinocchio_robot.PinocchioRobot`.

The URDF ships with the ``example-robot-data`` wheel (``cmeel.prefix/share/example-robot-data
/robots/panda_description``), so no network is needed. The two finger joints are locked
(removed) at 0, leaving nq = nv = 7. A frame ``R_e`` is added on the flange
(``panda_link8``) by the tool mount ``flange <- R_e``; by default R_e's +y axis is the
flange's +z axis (the tool sticks out of the flange), so with the home configuration the
tool points down (world -z). The base ``world <- panda_link0`` is set by :meth:`PandaArm.place`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpucm.geometry.se3 import Pose
from qpucm.robots.pinocchio_robot import (
    DEFAULT_MOUNT,
    PinocchioRobot,
    build_model,
    resolve_urdf,
)

__all__ = ["DEFAULT_MOUNT", "FLANGE", "FINGERS", "HOME_Q", "PandaArm", "panda_description_dir"]

#: Home configuration (rad): elbow up, flange z axis pointing down.
HOME_Q = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
FLANGE = "panda_link8"
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


def panda_description_dir() -> Path:
    """``panda_description`` folder shipped by the example-robot-data wheel.

    Raises:
        qpucm.exceptions.ConfigError: the package or its Panda files are missing.
    """
    return resolve_urdf("panda", "robot").parents[1]


def build_panda_model(mount: Pose = DEFAULT_MOUNT) -> tuple[pin.Model, int]:
    """The 7-DOF Panda (fingers locked at 0) with an ``R_e`` frame; returns (model, frame id)."""
    return build_model(resolve_urdf("panda"), FLANGE, mount, FINGERS, "robot")


class PandaArm(PinocchioRobot):
    """The Panda: its URDF, its fingers locked, the tool on the flange, elbow-up home.

    Configuration ``q`` (7,) = joint angles (rad); ``qdot`` (7,) in rad/s. The body
    Jacobian is Pinocchio's LOCAL frame Jacobian of R_e: ``xi_e = J @ qdot``, (v, omega)
    in R_e.

    Args:
        mount: tool mount ``flange <- R_e`` (default: :data:`DEFAULT_MOUNT`).
    """

    name = "panda"
    nq = 7
    nv = 7

    def __init__(self, mount: Pose = DEFAULT_MOUNT) -> None:
        super().__init__("panda", FLANGE, mount=mount, lock=FINGERS, home=HOME_Q, name="panda")
