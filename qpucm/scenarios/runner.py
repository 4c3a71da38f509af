"""From a scenario to a run: place the robot, find the start pose, build the controller."""

from __future__ import annotations

import platform
from collections.abc import Sequence
from typing import Any

import numpy as np

from qpucm.constraints.base import Constraint
from qpucm.controllers.base import Controller, Phase
from qpucm.controllers.paper import PaperController
from qpucm.exceptions import ConfigError, GeometryError, UnknownNameError
from qpucm.geometry.poses import aligned_pose
from qpucm.geometry.se3 import Array, Pose, so3_exp
from qpucm.geometry.tools import Tool
from qpucm.robots import Drive, Robot, load_robot
from qpucm.scenarios.dry_run import Builders, RunSpec, warm_up_run
from qpucm.scenarios.model import CONTROLLERS, Scenario, check_outside_start
from qpucm.simulation.record import RunRecord
from qpucm.simulation.simulator import Progress, Sensor, simulate
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.lateral import LateralTask
from qpucm.tasks.path_following import PathFollowingTask


def through_hole_pose(sc: Scenario, tip_world: Array, guess: Pose) -> Pose:
    """Refine ``guess`` so the tip is at ``tip_world`` and the tool passes through O_r.

    Gauss-Newton on the 5 conditions (tip position, 2 lateral rows) with the tasks' own
    interaction matrices; the sixth direction keeps the guess's roll.
    """
    pose = guess
    lateral = LateralTask()
    for _ in range(200):
        snap = snapshot(pose, sc.tool, sc.incision)
        B = LateralTask.plane_basis(snap)
        rhs = np.concatenate([pose.R.T @ (tip_world - snap.tip_world), -B @ snap.d])
        if np.linalg.norm(rhs) < 1e-13:
            return pose
        J = np.vstack([PathFollowingTask.jacobian(snap), B @ lateral.jacobian(snap)])
        xi = np.linalg.lstsq(J, rhs, rcond=None)[0]
        scale = min(1.0, 0.2 / max(1e-12, float(np.linalg.norm(xi[3:]))))  # <= 0.2 rad a step
        pose = pose.moved(xi * scale, 1.0)
    raise GeometryError(
        f"no start pose puts the tip at {np.round(tip_world * 1e3, 3).tolist()} mm with the "
        "tool through the incision centre; check start.tip_offset_mm and the tool"
    )


def start_poses(sc: Scenario) -> tuple[Pose, Pose]:
    """(home pose, start pose), both world <- R_e.

    The home pose centres a limited robot's workspace: the tool aligned with the insertion
    direction and passing through O_r, with the tip at the start of the path (inside
    starts) or at O_r (outside starts). An outside start then offsets and tilts the tip.
    """
    inc, st = sc.incision, sc.start
    if st.phase == "inside" and sc.path is not None:
        tip = sc.path.start() + st.tip_offset
        guess = aligned_pose(sc.tool, inc.normal, tip, st.roll)
        home = through_hole_pose(sc, tip, guess)
        start = Pose(so3_exp(st.tilt) @ home.R, home.p)
        return home, _keep_tip(start, home, sc.tool)
    home = aligned_pose(sc.tool, inc.normal, inc.centre, st.roll)
    R = so3_exp(st.tilt) @ home.R
    tip = inc.centre + st.tip_offset
    return home, Pose(R, tip - R @ sc.tool.tip)


def _keep_tip(pose: Pose, ref: Pose, tool: Tool) -> Pose:
    """``pose`` translated so that its tip is where ``ref``'s tip is."""
    return Pose(pose.R, ref.act(tool.tip) - pose.R @ tool.tip)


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
    extra = [*extra_constraints(sc), *constraints]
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


def extra_constraints(sc: Scenario) -> list[Constraint]:
    """The scenario's ``constraints:`` entries as constraint objects (new ones per call)."""
    from qpucm.scenarios.extra_constraints import make_extra_constraint

    return [
        make_extra_constraint(spec, f"constraints[{k}]", sc.incision)
        for k, spec in enumerate(sc.constraints)
    ]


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


def scenario_robot(sc: Scenario) -> Robot:
    """A new robot of the scenario's ``robot:`` entry (unplaced)."""
    return sc.robot_spec.build() if sc.robot_spec is not None else load_robot(sc.robot)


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
    from qpucm import __version__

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
