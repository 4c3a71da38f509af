"""From a scenario to a run: place the robot, find the start pose, build the controller.

The start poses are geometry (:mod:`qpucm.geometry.start`); the scenario's robot, extra
constraints and start poses are built by :mod:`qpucm.scenarios.parts` (re-exported here, so
``from qpucm.scenarios.runner import start_poses`` keeps working)."""

from __future__ import annotations

import platform
from collections.abc import Sequence
from typing import Any

import numpy as np

from qpucm.constraints.base import Constraint
from qpucm.controllers.base import Controller, Phase
from qpucm.controllers.paper import PaperController
from qpucm.exceptions import ConfigError, UnknownNameError
from qpucm.geometry import start as geometry_start
from qpucm.geometry.se3 import Array, Pose
from qpucm.robots import Drive, Robot
from qpucm.scenarios.dry_run import Builders, RunSpec, warm_up_run
from qpucm.scenarios.model import CONTROLLERS, Scenario, check_outside_start
from qpucm.scenarios.parts import extra_constraints, robot_constraints, scenario_robot, start_poses
from qpucm.simulation.record import RunRecord
from qpucm.simulation.simulator import Progress, Sensor, simulate

__all__ = [
    "check_start",
    "extra_constraints",
    "make_controller",
    "prepare",
    "run_metadata",
    "run_prepared",
    "run_scenario",
    "scenario_robot",
    "start_poses",
    "through_hole_pose",
]


def through_hole_pose(sc: Scenario, tip_world: Array, guess: Pose) -> Pose:
    """Refine ``guess`` (world <- R_e) so the tip is at ``tip_world`` (3,), world, m, and the
    scenario's tool passes through its incision centre O_r
    (:func:`qpucm.geometry.start.through_hole_pose`)."""
    return geometry_start.through_hole_pose(sc.tool, sc.incision, tip_world, guess)


def make_controller(
    sc: Scenario,
    robot: Robot,
    name: str | None = None,
    solver: str | None = None,
    constraints: Sequence[Constraint] = (),
) -> Controller:
    """The scenario's controller (or ``name``) on ``robot``, with the scenario's extra
    constraints and then ``constraints`` (your own, any object with the Constraint protocol)."""
    name = name or sc.controller
    args = (robot, sc.tool, sc.incision, sc.path, sc.gains)
    phase: Phase = "inside" if sc.start.phase == "inside" else "outside"
    extra = [*extra_constraints(sc), *robot_constraints(sc, robot), *constraints]
    if name == "paper":
        return PaperController(*args, phase=phase, safety=sc.safety, constraints=extra, **sc.paper)
    if name == "qp":
        from qpucm.controllers.qp import QPController
        from qpucm.scenarios.qp_options import qp_options_from_spec

        opts = qp_options_from_spec(sc.qp, solver)
        return QPController(
            *args, phase=phase, options=opts, dt=sc.dt, safety=sc.safety, constraints=extra
        )
    raise UnknownNameError("controller", name, CONTROLLERS)


def prepare(
    sc: Scenario,
    controller: str | None = None,
    solver: str | None = None,
    *,
    constraints: Sequence[Constraint] = (),
    valid_start: bool = True,
    robot: Robot | None = None,
) -> tuple[Controller, Drive]:
    """Build the robot (placed on the task), its drive at the start pose, and the controller.

    ``robot``: a robot of your own (any :class:`qpucm.robots.Robot`, e.g. a
    :class:`qpucm.PinocchioRobot`) instead of the scenario's; it is placed on the task too
    (:meth:`Robot.place`: its home configuration at the scenario's home pose).
    ``constraints`` are hard constraints of your own for the inside phase (the QP holds
    them; every controller's monitor grades them).
    The start is checked by :func:`check_start` unless ``valid_start`` is False (to study
    what a controller does from a start that already breaks a constraint)."""
    if robot is None:
        robot = scenario_robot(sc)
    elif not isinstance(robot, Robot):
        raise ConfigError(
            "robot",
            f"must be a qpucm.robots.Robot (e.g. qpucm.PinocchioRobot), got {type(robot).__name__}",
        )
    home, start = start_poses(sc)
    robot.place(home)
    q0 = robot.inverse(start, robot.home())
    drive = Drive(robot, q0, policy=sc.limit_policy)  # type: ignore[arg-type]
    ctrl = make_controller(sc, robot, controller, solver, constraints)
    if valid_start:
        check_start(sc, ctrl, q0)
    # every kernel of the loop compiled now, not in the caller's first step (on copies)
    builders = Builders(make_controller, start_poses)
    warm_up_run(RunSpec(sc, robot, q0, controller, solver, constraints, builders), ctrl)
    return ctrl, drive


def check_start(sc: Scenario, ctrl: Controller, q0: Array) -> None:
    """Refuse a start that already breaks a hard constraint (an outside start is free: it
    approaches the hole first, but from above the skin: :func:`check_outside_start`).
    Raises ConfigError naming ``start`` and the constraint."""
    check_outside_start(sc.start, sc.incision, "start.tip_offset_mm")
    verdict = ctrl.check_reached(q0)
    where = f"start (phase {sc.start.phase}, tip_offset_mm {_mm(sc.start.tip_offset)})"
    if verdict.precondition:
        raise ConfigError(where, verdict.precondition)
    if verdict.breaches:
        raise ConfigError(where, verdict.breaches[0].describe(None, ctrl.monitor.tolerance))
    ctrl.reset()


def _mm(v: Array) -> list[float]:
    return [round(float(x) * 1e3, 6) for x in v]


def run_scenario(
    sc: Scenario,
    controller: str | None = None,
    solver: str | None = None,
    sensor: Sensor | None = None,
    progress: Progress | None = None,
    *,
    robot: Robot | None = None,
) -> RunRecord:
    """Run ``sc`` (optionally with another controller, solver or robot: see :func:`prepare`)
    and return its record."""
    ctrl, drive = prepare(sc, controller, solver, robot=robot)
    return run_prepared(sc, ctrl, drive, sensor, progress)


def run_prepared(
    sc: Scenario,
    ctrl: Controller,
    drive: Drive,
    sensor: Sensor | None = None,
    progress: Progress | None = None,
) -> RunRecord:
    """Run a controller and drive built by :func:`prepare`; the scenario's ``sensing:``
    section gives the sensor unless ``sensor`` is given."""
    if sensor is None:
        from qpucm.sensing import make_sensor

        sensor = make_sensor(sc.sensing, sc.dt, sc.seed)
    record = simulate(ctrl, drive, sc.dt, sc.max_time, sc.name, sensor=sensor, progress=progress)
    record.meta.update(run_metadata(sc, ctrl))
    return record


def run_metadata(sc: Scenario, ctrl: Controller) -> dict[str, Any]:
    """What a record needs to be reproduced: the scenario, the robot, versions."""
    from qpucm.version import __version__

    return {
        "robot": ctrl.robot.name,
        "seed": sc.seed,
        "spec": sc.spec,
        "lambda": sc.gains.lam,
        "qpucm": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "controller_options": getattr(ctrl, "options_summary", lambda: {})(),
    }
