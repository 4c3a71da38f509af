"""What every controller shares: gains, the per-step record, the phase logic.

A controller is built from a robot, a tool, an incision, a path and gains, and is called
in a loop the user owns::

    rec = controller.step(q)            # or controller.step(q, measured_pose)
    q = drive.command(rec.qdot, Te).q

The paper's null-space controller and the QP expose this same interface, so they swap in
one line.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from time import perf_counter
from typing import TYPE_CHECKING, Literal

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool
from qpucm.robots.base import Robot
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import Snapshot, snapshot
from qpucm.tasks.path_following import ApproachTask, PathFollowingTask, PathTarget

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

Phase = Literal["outside", "inside"]


@dataclass(frozen=True)
class Gains:
    """Controller gains, SI units.

    Attributes:
        lam: lambda, gain of the alignment / lateral task, 1/s.
        gamma: gamma, gain of the approach task (outside phase), 1/s.
        v_tis: tool tip speed along the path, m/s.
        beta: return gain of the path-following law, 1/s (negative).
        approach_tolerance: the outside phase ends when the tip is this close to O_r, m.
        window: how far ahead of its progress the path projection may look, m.
    """

    lam: float = 1.0
    gamma: float = 1.0
    v_tis: float = 2e-3
    beta: float = -3.0
    approach_tolerance: float = 5e-5
    window: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("lam", "gamma", "v_tis", "approach_tolerance", "window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"gains.{_edge_name(name)}", f"must be > 0, got {v!r}")
        if not (math.isfinite(self.beta) and self.beta < 0):
            raise ConfigError(
                "gains.beta", f"must be < 0 (it points back to the path), got {self.beta!r}"
            )


def _edge_name(name: str) -> str:
    return {
        "lam": "lambda",
        "v_tis": "v_tis_mm_s",
        "approach_tolerance": "approach_tolerance_mm",
        "window": "window_mm",
    }.get(name, name)


@dataclass
class StepRecord:
    """What one controller step decided, with its timings.

    Attributes:
        qdot: joint velocity command (nv,), m/s or rad/s (zeros when ``stop``).
        twist: the corresponding body twist of R_e (6,), ``(v, omega)`` in R_e.
        phase: ``"outside"`` or ``"inside"`` (the phase this step was computed in).
        done: the task is finished (end of the path, or the approach for outside-only runs).
        stop: the controller asks to stop the robot (infeasible QP, solver failure, singular
            geometry); ``reason`` says why.
        lateral: ||d_rcm|| seen by the controller, m.
        region: UCM region (``free``, ``safe``, ``critical``, ``dangerous``), or the phase.
        alpha_obs: the paper's spring stiffness (NaN for controllers without one).
        geometry_s, build_s, solve_s, total_s: time spent in geometry and kinematics, in
            building the problem, in the solver, and in the whole step, s.
        solver_status, iterations, residual, slack: the QP's status, iterations, worst
            hard-constraint violation, and slack size (0 for the paper's controller).
    """

    qdot: Array
    twist: Array
    phase: Phase
    done: bool = False
    stop: bool = False
    reason: str = ""
    lateral: float = math.nan
    region: str = ""
    alpha_obs: float = math.nan
    geometry_s: float = 0.0
    build_s: float = 0.0
    solve_s: float = 0.0
    total_s: float = 0.0
    solver_status: str = ""
    iterations: int = 0
    residual: float = 0.0
    slack: float = 0.0


class Controller(ABC):
    """Base of the controllers: holds the scene and the phase/progress state.

    Args:
        robot: the robot carrying the tool (its body Jacobian maps qdot to the twist of R_e).
        tool: the tool, in R_e.
        incision: the incision hole, in the world.
        path: the path the tip must follow (world), or None for an approach-only task.
        gains: the gains.
        phase: the starting phase.
    """

    name = "controller"
    solver_name: str | None = None

    def __init__(
        self,
        robot: Robot,
        tool: Tool,
        incision: Incision,
        path: Path | None,
        gains: Gains,
        phase: Phase = "outside",
    ) -> None:
        self.robot = robot
        self.tool = tool
        self.incision = incision
        self.path = path
        self.gains = gains
        self.start_phase: Phase = phase
        self.phase: Phase = phase
        self.alignment = AlignmentTask()
        self.approach = ApproachTask()
        self.path_task = (
            PathFollowingTask(path, gains.v_tis, gains.beta, gains.window) if path else None
        )

    def reset(self) -> None:
        """Back to the starting phase and the start of the path."""
        self.phase = self.start_phase
        if self.path_task is not None:
            self.path_task.reset()

    def step(self, q: Array, measured_pose: Pose | None = None) -> StepRecord:
        """One control step at configuration ``q`` (nq,).

        ``measured_pose`` (world <- R_e) replaces ``robot.forward(q)`` when the pose comes
        from a sensor; the Jacobian is still evaluated at ``q``.
        """
        t0 = perf_counter()
        pose = measured_pose if measured_pose is not None else self.robot.forward(q)
        snap = snapshot(pose, self.tool, self.incision)
        rec = self._step(q, snap, t0)
        rec.total_s = perf_counter() - t0
        return rec

    @abstractmethod
    def _step(self, q: Array, snap: Snapshot, t0: float) -> StepRecord:
        """Compute the command from the snapshot; ``t0`` is the step's start time."""

    def _approach_done(self, snap: Snapshot) -> bool:
        e = self.approach.error(snap)
        return float(np.sqrt(e @ e)) <= self.gains.approach_tolerance

    def _advance_phase(self, snap: Snapshot) -> bool:
        """Switch outside -> inside when the tip reached O_r; True if the task is done."""
        if self.phase == "outside" and self._approach_done(snap):
            if self.path_task is None:
                return True
            self.phase = "inside"
        return False

    def _path_target(self, snap: Snapshot) -> PathTarget:
        if self.path_task is None:
            raise ConfigError("path", "the inside phase needs a path")
        return self.path_task.target(snap)

    def ucm_region(self, lateral: float) -> str:
        """The UCM region of Sec. 5.1/5.2 at lateral distance ``lateral`` (m)."""
        inc = self.incision
        if lateral <= inc.d_min:
            return "free"
        if lateral <= inc.d_max:
            return "safe"
        if lateral <= inc.d_cri:
            return "critical"
        return "dangerous"
