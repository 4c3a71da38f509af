"""What the server accepts from a client before its drive moves: the limits of a request.

An ``init`` asks for a robot by name, a placement and a start configuration ``q0``, which must
lie within the robot's strokes and be a valid assembly; a ``command``'s ``qdot`` must have one
number per velocity of the robot. Beyond these checks, the drive itself saturates or stops at
the strokes and speeds (:class:`qpucm.robots.base.Drive`, the ``init``'s policy).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.link import protocol as P
from qpucm.robots import Drive, Robot, load_robot


def build_drive(init: P.Init) -> Drive:
    """The drive an ``init`` asks for: robot by name, placed, at ``q0`` within its strokes.

    Raises:
        ConfigError / UnknownNameError / GeometryError: naming the field of the message.
    """
    robot = load_robot(init.robot)
    if init.home_pose is not None:
        robot.place(init.home_pose)
    if init.q0.shape != (robot.nq,):
        raise ConfigError(
            "q0", f"must have {robot.nq} numbers for {robot.name}, got {init.q0.size}"
        )
    lim = robot.limits
    if lim is not None:
        over = np.maximum(lim.q_min - init.q0, init.q0 - lim.q_max)
        j = int(np.argmax(over))
        if over[j] > 1e-12:
            raise ConfigError(
                f"q0[{j}]",
                f"{init.q0[j]:.6g} is beyond the stroke [{lim.q_min[j]:.6g}, {lim.q_max[j]:.6g}]",
            )
    pose = robot.forward(init.q0)
    if np.max(np.abs(pose.R.T @ pose.R - np.eye(3))) > 1e-6:
        raise ConfigError("q0", "is not a valid configuration (its rotation is not orthonormal)")
    _first_step(robot, init)
    return Drive(robot, init.q0, policy=init.policy)  # type: ignore[arg-type]


def _first_step(robot: Robot, init: P.Init) -> None:
    """One zero-velocity step on a throwaway drive: the model's first calls (loading its
    compiled kernels) happen during ``init``, not during the first command, which the
    watchdog would then have to wait for."""
    Drive(robot, init.q0.copy(), policy=init.policy).command(np.zeros(robot.nv), init.dt)  # type: ignore[arg-type]


def limits_wire(robot: Robot) -> dict[str, Any] | None:
    """The robot's joint limits for the ``init`` reply: ``q_min``, ``q_max`` (m or rad) and
    ``v_max`` (m/s or rad/s), lists of nq / nv numbers; None for a robot without limits."""
    lim = robot.limits
    if lim is None:
        return None
    return {k: getattr(lim, k).tolist() for k in ("q_min", "q_max", "v_max")}


def check_command(cmd: P.Command, robot: Robot) -> None:
    """A command's ``qdot`` has one number per velocity of ``robot``.

    Raises:
        ProtocolError: ``invalid``, naming ``qdot``.
    """
    if cmd.qdot.shape != (robot.nv,):
        raise P.ProtocolError(P.INVALID, f"qdot: must have {robot.nv} numbers, got {cmd.qdot.size}")
