"""The robot interface: a kinematic model plus a drive that enforces its limits.

A :class:`Robot` is a pure kinematic model. Its configuration ``q`` (shape (nq,)) and its
joint velocity ``qdot`` (shape (nv,)) are what the real robot's joints/actuators see.
Controllers only need :meth:`Robot.forward` and :meth:`Robot.jacobian`; the *body*
Jacobian maps joint velocities to the end-effector twist expressed in the end-effector
frame R_e (the paper's ``^e v_e``):  ``xi_e = J(q) @ qdot``.

A :class:`Drive` is what a controller commands, like the controller of a real drive:
it holds the state, integrates commanded joint velocities over one period, and enforces
strokes and speeds by saturation (default) or by stopping with a reason. Every time it
acts, it returns a :class:`LimitEvent`; the run's record keeps them and their count is
``joint_limit_violations``. The socket link of the reliability issue puts a Drive behind a
server with the same methods.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from qpucm.exceptions import CommandError, ConfigError, quote
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels.inside_qp import advance, all_finite, within_limits

#: The drive lets a speed pass its limit by this fraction, and a stroke by this many m (rad
#: for a revolute joint), before it steps in: the rounding of a command at its bound.
SPEED_TOL, STROKE_TOL_M = 1e-9, 1e-12

LimitPolicy = Literal["saturate", "stop"]


@dataclass(frozen=True)
class JointLimits:
    """Box limits of the joint (actuator) space.

    Attributes:
        q_min, q_max: position limits, shape (nv,), in m (prismatic) or rad (revolute).
            For robots whose configuration is not a vector space (the ideal robot), use None.
        v_max: speed limits, shape (nv,), in m/s or rad/s, strictly positive.
    """

    q_min: Array
    q_max: Array
    v_max: Array


@dataclass(frozen=True)
class WorkspaceLimits:
    """Platform workspace limits relative to a home pose, for controllers that want them.

    Attributes:
        home: the reference pose (world <- end effector).
        translation_m: half-ranges of the translation of R_e from ``home``, along the home
            frame's axes, shape (3,), in metres.
        rotation_rad: half-ranges of the rotation vector of ``home^-1 * pose``, shape (3,).
    """

    home: Pose
    translation_m: Array
    rotation_rad: Array


@dataclass(frozen=True)
class LimitEvent:
    """One intervention of a drive: a limit that was reached and what the drive did.

    Attributes:
        step: simulation step index (set by the caller, -1 if unknown).
        kind: ``"velocity"``, ``"position"`` or ``"singular"``.
        joint: index of the joint (-1 when not a single joint).
        value: the commanded value (m, m/s, rad or rad/s, as ``kind`` says).
        limit: the limit it hit.
        action: ``"saturated"`` or ``"stopped"``.
    """

    step: int
    kind: str
    joint: int
    value: float
    limit: float
    action: str


class Robot(ABC):
    """Kinematic model of a robot carrying the tool at its end effector R_e.

    Subclasses set ``name``, ``nq``, ``nv`` (and ``joint_unit`` for revolute joints), and
    implement the abstract methods.
    """

    name: str = "robot"
    nq: int = 0
    nv: int = 0
    #: unit of the joint positions in messages: ``"m"`` (prismatic) or ``"rad"`` (revolute)
    joint_unit: str = "m"
    #: True when :meth:`jacobian` never returns a J that the monitor's singularity test
    #: (:func:`qpucm.constraints.monitor.jacobian_problem`) would reject, so that the
    #: controllers skip the test (an SVD every step)
    jacobian_conditioned: bool = False

    @property
    def limits(self) -> JointLimits | None:
        """Joint limits, or None when the robot has none (the ideal robot)."""
        return None

    @property
    def workspace(self) -> WorkspaceLimits | None:
        """Platform workspace limits, or None."""
        return None

    @abstractmethod
    def forward(self, q: Array) -> Pose:
        """End-effector pose ``world <- R_e`` at configuration ``q`` (nq,)."""

    @abstractmethod
    def jacobian(self, q: Array) -> Array:
        """Body Jacobian (6, nv): ``xi_e = J @ qdot``, twist ``(v, omega)`` in R_e."""

    @abstractmethod
    def inverse(self, pose: Pose, q_guess: Array | None = None) -> Array:
        """A configuration ``q`` with ``forward(q) == pose``; raises UnreachablePose."""

    @abstractmethod
    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        """Configuration after moving at ``qdot`` (nv,) for ``dt`` seconds (no limits)."""

    def step_motion(self, q: Array, qdot: Array, dt: float) -> Pose:
        """Motion of R_e over one period at ``qdot`` (nv,): ``R_e(now) <- R_e(after)``,
        i.e. ``forward(q)^-1 * forward(integrate(q, qdot, dt))``. Robots with an iterative
        forward model override it with something cheaper (the SpaceFab's motion is within
        1e-10 of its former Python kinematics': ``tests/test_kernels_hexapod.py``)."""
        return self.forward(q).inverse() * self.forward(self.integrate(q, qdot, dt))

    def fk_jacobian_into(self, q: Array, R: Array, p: Array, J: Array) -> None:
        """``forward(q)`` into ``R`` (3, 3), ``p`` (3,) (world <- R_e) and ``jacobian(q)``
        into ``J`` (6, nv), for a control loop that allocates nothing: robots with a
        cheaper path override it (same values, same exceptions; the values exactly (==) for
        the SpaceFab and a Pinocchio arm: ``tests/test_kernels_hexapod.py``,
        ``tests/test_panda.py``)."""
        pose = self.forward(q)
        R[:, :], p[:] = pose.R, pose.p
        J[:, :] = self.jacobian(q)

    def step_motion_into(
        self,
        q: Array,
        qdot: Array,
        dt: float,
        dR: Array,
        dp: Array,
        now: tuple[Array, Array] | None = None,
    ) -> None:
        """:meth:`step_motion` into ``dR`` (3, 3), ``dp`` (3,). ``now``: ``forward(q)`` as
        (R (3, 3), p (3,)) when the caller has it (its own floats), which a robot may use
        instead of computing it again."""
        motion = self.step_motion(q, qdot, dt)
        dR[:, :], dp[:] = motion.R, motion.p

    def joint_velocity(self, q: Array, twist: Array, J: Array | None = None) -> Array:
        """Joint velocity (nv,) producing the body twist ``twist`` (6,) of R_e.

        Exact for a square Jacobian; the minimum-norm least-squares solution otherwise.
        ``J`` is the body Jacobian (6, nv) at ``q`` when the caller already has it.
        """
        if J is None:
            J = self.jacobian(q)
        if J.shape[0] == J.shape[1]:
            return np.linalg.solve(J, twist)
        return np.linalg.lstsq(J, twist, rcond=None)[0]

    def neutral(self) -> Array:
        """A default configuration (nq,)."""
        return np.zeros(self.nq)

    def home(self) -> Array:
        """The configuration at the centre of the robot's workspace (nq,)."""
        return self.neutral()

    def place(self, home_pose: Pose) -> None:
        """Move the robot's base so that ``forward(home()) == home_pose`` (world <- R_e).

        Scenarios call this so that a limited robot has its workspace centred on the task.
        The default does nothing (robots without a base, such as the ideal end effector).
        """
        return None


@dataclass
class DriveStep:
    """What a drive did with one command.

    Attributes:
        q: configuration after the step (nq,).
        qdot: the joint velocity actually applied (nv,), after saturation.
        events: limit interventions during this step.
        stopped: True if the drive stopped the robot (policy ``stop`` or a singular pose).
        reason: why it stopped, ``""`` otherwise.
    """

    q: Array
    qdot: Array
    events: list[LimitEvent] = field(default_factory=list)
    stopped: bool = False
    reason: str = ""


class Drive:
    """A simulated drive: holds ``q`` and executes joint-velocity commands within limits.

    Args:
        robot: the kinematic model.
        q0: initial configuration (nq,), m or rad (the robot's own coordinates).
        policy: ``"saturate"`` clips speeds and keeps positions inside the strokes;
            ``"stop"`` refuses a command that would pass a limit and stops the robot.
    """

    def __init__(self, robot: Robot, q0: Array, policy: LimitPolicy = "saturate") -> None:
        if policy not in ("saturate", "stop"):
            raise ConfigError("robot.limit_policy", f"{policy!r}; allowed: saturate, stop")
        self.robot = robot
        self.q = np.asarray(q0, dtype=float).copy()
        self.policy = policy
        self.stopped = False
        self.reason = ""

    def command(self, qdot: Array, dt: float, step: int = -1) -> DriveStep:
        """Apply ``qdot`` (nv,), m/s or rad/s, for ``dt`` s; returns what happened.

        Check the returned :attr:`DriveStep.stopped` (and ``reason``): a command with a
        non-finite entry, or one that passes a limit under the ``stop`` policy, stops the
        robot (zero velocity from then on), as a real drive would; every later command
        returns ``stopped`` too.

        Raises:
            CommandError: ``qdot`` does not have the shape ``(nv,)`` (a programming error:
                the drive raises and keeps its state, it does not stop the robot).
        """
        nv = self.robot.nv
        try:
            qdot = np.asarray(qdot, dtype=float)
        except (TypeError, ValueError):
            raise CommandError(
                f"Drive.command: qdot must be {nv} joint velocities, shape ({nv},); got "
                f"{quote(qdot)}",
                (nv,),
            ) from None
        if qdot.shape != (nv,):
            raise CommandError(
                f"Drive.command: qdot must have shape ({nv},) (one velocity per joint of "
                f"{self.robot.name}), got shape {qdot.shape}",
                (nv,),
                qdot.shape,
            )
        if self.stopped:
            return DriveStep(self.q.copy(), np.zeros(nv), [], True, self.reason)
        if not all_finite(_f64(qdot)):
            bad = np.flatnonzero(~np.isfinite(qdot)).tolist()
            return self._stop(f"invalid command: qdot not finite at joints {bad[:8]}")
        lim = self.robot.limits
        events: list[LimitEvent] = []
        if lim is not None:
            qdot, events = self._enforce(qdot, dt, lim, step)
            if events and self.policy == "stop":
                ev = events[0]
                return self._stop(
                    f"{ev.kind} limit of joint {ev.joint}: {ev.value:.6g} beyond {ev.limit:.6g}",
                    events,
                )
        self.q = self.robot.integrate(self.q, qdot, dt)
        return DriveStep(self.q.copy(), qdot, events)

    def halt(self, reason: str) -> DriveStep:
        """Stop the robot (zero velocity from now on) and remember why."""
        return self._stop(reason)

    def _stop(self, reason: str, events: list[LimitEvent] | None = None) -> DriveStep:
        self.stopped = True
        self.reason = reason
        return DriveStep(self.q.copy(), np.zeros(self.robot.nv), events or [], True, reason)

    def _enforce(
        self, qdot: Array, dt: float, lim: JointLimits, step: int
    ) -> tuple[Array, list[LimitEvent]]:
        out = qdot.copy()
        if _within(self.q, out, dt, lim):
            return out, []
        action = "saturated" if self.policy == "saturate" else "stopped"
        events = []
        for j in range(self.robot.nv):
            if abs(out[j]) > lim.v_max[j] * (1 + SPEED_TOL):
                events.append(
                    LimitEvent(step, "velocity", j, float(out[j]), float(lim.v_max[j]), action)
                )
                out[j] = np.sign(out[j]) * lim.v_max[j]
            q_next = self.q[j] + dt * out[j]
            if q_next > lim.q_max[j] + STROKE_TOL_M or q_next < lim.q_min[j] - STROKE_TOL_M:
                bound = lim.q_max[j] if q_next > lim.q_max[j] else lim.q_min[j]
                events.append(LimitEvent(step, "position", j, float(q_next), float(bound), action))
                out[j] = (bound - self.q[j]) / dt
        return out, events


def _within(q: Array, qdot: Array, dt: float, lim: JointLimits) -> bool:
    """True when no joint passes its speed or its stroke (the per-joint tests of
    :meth:`Drive._enforce`, in one kernel call): then the drive has nothing to do."""
    return bool(
        within_limits(
            _f64(q), _f64(qdot), float(dt), _f64(lim.q_min), _f64(lim.q_max), _f64(lim.v_max),
            SPEED_TOL, STROKE_TOL_M,
        )
    )  # fmt: skip


def _f64(x: Array) -> Array:
    return np.ascontiguousarray(x, dtype=np.float64)


def finite_vector(x: Array, n: int, field: str) -> Array:
    """``x`` as a float64 C-contiguous (n,) array (itself when it already is one), or a
    ConfigError naming ``field`` when its shape is not (n,) or an entry is not finite."""
    arr = _f64(x)
    if arr.shape != (n,) or not all_finite(arr):
        raise ConfigError(field, f"expected {n} finite numbers, got shape {arr.shape}")
    return arr


def integrate_vectors(q: Array, qdot: Array, dt: float, n: int) -> Array:
    """``q + dt * qdot`` for two (n,) vectors (numpy's floats, in one kernel call), or the
    ConfigError of :func:`finite_vector` naming ``q`` or ``qdot``."""
    a, b = _f64(q), _f64(qdot)
    out = np.empty(n)
    if a.shape == (n,) and b.shape == (n,) and advance(a, b, float(dt), out):
        return out
    finite_vector(q, n, "q")
    finite_vector(qdot, n, "qdot")
    raise AssertionError("unreachable: one of q, qdot is not finite")  # pragma: no cover
