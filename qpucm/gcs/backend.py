"""The PI GCS backend: :class:`PIGCSDrive` drives a PI hexapod controller through PIPython.

``robot: {type: pi-gcs, host: 127.0.0.1, port: 50000}`` in a scenario (see :func:`parse_pi_gcs`
and :func:`scenario_drive`). The drive has the interface of
:class:`qpucm.robots.base.Drive` (attributes ``robot``, ``q``, ``policy``, ``stopped``,
``reason``; methods ``command(qdot, dt, step)`` and ``halt(reason)``), so the simulator runs
the real controller as it runs the simulated drive. The controller's model stays the
:class:`~qpucm.robots.spacefab.SpaceFab` (placed on the task); it must match the hexapod.

What it sends, through ``pipython.GCSDevice`` over its TCP socket (``PISocket``); PIPython
checks ``ERR?`` after every command:

- on connection: ``SAI?`` (the six axes X Y Z U V W), ``SVO`` (servo on), ``FRF?`` and, if an
  axis is not referenced, ``FRF``; a ``MOV`` to zero when U, V or W is not 0 (the pivot can
  only be set there); ``SPI R S T`` (the pivot point at the incision, when ``HLP?`` lists
  SPI) and ``SPI?``; ``VLS`` (the system velocity, when listed); then a ``MOV`` to the start
  pose;
- every period: the QP's command ``qdot`` (joint velocities of the model, limited by the
  drive's policy as in the simulation) becomes the pose after one period, sent as targets
  ``MOV X Y Z U V W`` (mm, deg); the drive waits on ``ONT?`` and reads ``POS?``, the
  measured pose, whose actuator positions become ``q``;
- ``HLT`` on a halt.

A GCS error (``ERR?`` not 0), a reply that does not come, or a lost connection stops the run
with one line naming the code and its meaning (:class:`~qpucm.gcs.errors.PIControllerError`,
kept in :attr:`PIGCSDrive.error`); :meth:`PIGCSDrive.command` does not raise it, as a remote
drive's link failure does not, so the record keeps the run up to there.

PIPython is imported when a drive connects: without it, ConfigError(``robot.type``) says how
to install it.
"""

from __future__ import annotations

import contextlib
import functools
import time
from typing import Any

import numpy as np

from qpucm.exceptions import CommandError, ConfigError, QpucmError
from qpucm.gcs.errors import PIControllerError, meaning
from qpucm.gcs.options import PIGCSOptions, parse_pi_gcs
from qpucm.geometry.hexapod_coordinates import (
    AXES,
    PIVOT_AXES,
    coordinates,
    from_wire,
    relative_pose,
    to_wire,
)
from qpucm.geometry.se3 import Array, Pose
from qpucm.robots.base import Drive, DriveStep, LimitPolicy
from qpucm.robots.spacefab import SpaceFab
from qpucm.units import MM_PER_M

__all__ = [
    "PIGCSDrive",
    "PIGCSOptions",
    "close_device",
    "open_device",
    "parse_pi_gcs",
    "scenario_drive",
]

PIPYTHON_HINT = 'pi-gcs needs PIPython: pip install "qpucm[pi]"'
#: How PIPython writes the numbers it sends: fixed point to 1e-9 mm and deg (its default,
#: ``.12g``, would write 1e-18 for a rounding error, in exponent notation).
SENT_FORMAT = ".9f"
#: A rotation below this (deg) counts as zero before SPI.
ZERO_ROTATION_DEG = 1e-6


@functools.cache
def _pipython() -> tuple[Any, Any]:
    """``(pipython, its socket class with a close that may be called twice)``."""
    try:
        import pipython
        from pipython.pidevice.interfaces.pisocket import PISocket
    except ImportError:
        raise ConfigError("robot.type", PIPYTHON_HINT) from None

    class Gateway(PISocket):  # type: ignore[misc, valid-type]
        """PISocket, closed once: GCSDevice closes its gateway again when collected."""

        def close(self) -> None:
            if self.connected:
                with contextlib.suppress(OSError):
                    super().close()

    return pipython, Gateway


def open_device(host: str, port: int, timeout_s: float = 2.0) -> Any:
    """A ``pipython.GCSDevice`` connected over TCP to ``host:port`` (PIPython's own client).

    Raises:
        ConfigError: PIPython is not installed.
        PIControllerError: no controller answers there.
    """
    pipython, gateway = _pipython()
    where = f"{host}:{port}"
    try:
        gw = gateway(host, port)
    except OSError as err:
        raise PIControllerError(where, "", None, f"cannot connect ({err})") from None
    gw.settimeout(int(timeout_s * 1000))
    try:
        return pipython.GCSDevice(gateway=gw)
    except (pipython.GCSError, OSError) as err:
        gw.close()
        if isinstance(err, OSError):
            raise PIControllerError(where, "connect", None, f"connection lost ({err})") from None
        raise _gcs_error(where, "connect", err) from None


def close_device(device: Any) -> None:
    """Close a ``GCSDevice`` as its context manager does: PIPython keeps every device in a
    class-wide list of callbacks, which a new connection calls, until then."""
    with contextlib.suppress(Exception):
        device.__exit__(None, None, None)


def _gcs_error(where: str, action: str, err: Any) -> PIControllerError:
    """PIControllerError of PIPython's GCSError ``err``, with PIPython's text of its code."""
    code = int(err.val) if isinstance(err.val, int) else None
    text = " ".join(str(err).split())
    if code is not None and text.endswith(f" {code}"):
        text = text[: -len(str(code)) - 1]
    if code is not None and code < 0:  # PIPython's interface errors: the link failed
        text = f"connection lost or no reply: {text}"
    return PIControllerError(where, action, code, text or meaning(code or 0))


class PIGCSDrive:
    """A drive whose robot is a PI hexapod behind a GCS controller (see the module docstring).

    Args:
        robot: the controller's model, placed on the task (world <- B set).
        q0: the start configuration (6,), m: the drive moves the hexapod there first.
        pivot_world_m: the pivot point for SPI (the incision centre), (3,), world frame, m.
        dt: the control period Te, s.
        options: the controller's address and timing.
        policy: ``saturate`` or ``stop``: how the command is limited before it is sent
            (the same as :class:`~qpucm.robots.base.Drive`'s).
        device: a connected ``GCSDevice`` to use instead of connecting (tests).

    Raises:
        ConfigError: PIPython is missing, or a bad policy.
        PIControllerError: the controller refused the set-up or the move to the start.
    """

    def __init__(
        self,
        robot: SpaceFab,
        q0: Array,
        pivot_world_m: Array,
        dt: float,
        options: PIGCSOptions | None = None,
        policy: LimitPolicy = "saturate",
        device: Any = None,
    ) -> None:
        if not isinstance(robot, SpaceFab):
            raise ConfigError(
                "robot", f"pi-gcs drives a hexapod model (spacefab), got {robot.name}"
            )
        self.options = options if options is not None else PIGCSOptions()
        self.robot, self.policy, self.dt = robot, policy, float(dt)
        self._limits = Drive(robot, q0, policy)  # enforces strokes and speeds as in simulation
        self.q = self._limits.q.copy()
        self.stopped, self.reason = False, ""
        self.error: PIControllerError | None = None
        self.where = f"{self.options.host}:{self.options.port}"
        self._home = robot.platform_pose(robot.home())  # world <- P0
        self._mount = robot.geometry.mount  # P <- R_e
        self.pivot_m = np.zeros(3)  # the pivot point in P, m
        self._pipython = _pipython()[0]
        self.device = device or open_device(
            self.options.host, self.options.port, self.options.timeout_s
        )
        self.device.floatformat = SENT_FORMAT
        try:
            self._set_up(np.asarray(pivot_world_m, dtype=float))
            self.q = self._move(self.q, "MOV to the start pose")
        except QpucmError:
            self.close()
            raise

    # ---- the Drive interface -------------------------------------------------------------
    def command(self, qdot: Array, dt: float, step: int = -1) -> DriveStep:
        """Send the pose after ``qdot`` (6,) for ``dt`` s; return the measured state."""
        qdot = np.asarray(qdot, dtype=float)
        if qdot.shape != (self.robot.nv,):  # a programming error: raise, as Drive does
            raise CommandError(
                f"PIGCSDrive.command: qdot must have shape ({self.robot.nv},), got shape "
                f"{qdot.shape}",
                (self.robot.nv,),
                qdot.shape,
            )
        if self.stopped:
            return self._still()
        self._limits.q, self._limits.stopped = self.q.copy(), False
        limited = self._limits.command(qdot, dt, step)
        if limited.stopped:
            self.halt(limited.reason)
            return DriveStep(self.q.copy(), np.zeros(6), limited.events, True, self.reason)
        try:
            self.q = self._move(limited.q, f"MOV at step {step}")
        except QpucmError as err:
            self.error = err if isinstance(err, PIControllerError) else None
            self.halt(" ".join(str(err).split()))
            return self._still()
        return DriveStep(self.q.copy(), limited.qdot, limited.events)

    def halt(self, reason: str) -> DriveStep:
        """Stop the hexapod (HLT) and remember why; later commands do nothing."""
        with contextlib.suppress(Exception):  # stopping must not fail on a dead link
            self.device.HLT(noraise=True)
        self.stopped, self.reason = True, reason
        return self._still()

    def close(self, reason: str = "controller finished") -> None:
        """Close the connection (the hexapod is at rest: every move waited on target)."""
        close_device(self.device)

    def __enter__(self) -> PIGCSDrive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- GCS -----------------------------------------------------------------------------
    def _call(self, action: str, method: str, *args: Any) -> Any:
        """``device.<method>(*args)``; GCS errors and a lost link as PIControllerError."""
        try:
            return getattr(self.device, method)(*args)
        except self._pipython.GCSError as err:
            raise _gcs_error(self.where, action, err) from None
        except OSError as err:
            raise PIControllerError(self.where, action, None, f"connection lost ({err})") from None

    def _set_up(self, pivot_world_m: Array) -> None:
        axes = self._call("SAI?", "qSAI")
        if any(a not in axes for a in AXES):
            raise PIControllerError(self.where, "SAI?", None, f"axes {axes}, expected {AXES}")
        self._call("SVO", "SVO", list(AXES), [True] * 6)
        if not all(self._call("FRF?", "qFRF", list(AXES)).values()):
            self._call("FRF", "FRF", list(AXES))
            self._wait_on_target("FRF")
        if self._turned():  # SPI needs U = V = W = 0
            self._call("MOV to zero", "MOV", list(AXES), [0.0] * 6)
            self._wait_on_target("MOV to zero")
        pivot_P = self._home.inverse().act(pivot_world_m)  # at zero, P is P0
        if self._call("HLP?", "HasSPI"):
            self._call("SPI", "SPI", list(PIVOT_AXES), (pivot_P * MM_PER_M).tolist())
        if self._call("HLP?", "HasqSPI"):
            got = self._call("SPI?", "qSPI", list(PIVOT_AXES))
            self.pivot_m = np.array([got[a] for a in PIVOT_AXES]) / MM_PER_M
        if self._call("HLP?", "HasVLS"):
            self._call("VLS", "VLS", self.options.velocity_mm_s)

    def _turned(self) -> bool:
        uvw = self._call("POS?", "qPOS", ["U", "V", "W"])
        return any(abs(v) > ZERO_ROTATION_DEG for v in uvw.values())

    def _move(self, q_target: Array, action: str) -> Array:
        """MOV to the platform pose of ``q_target`` (6,), wait on target, return the
        measured actuator positions (6,), m."""
        relative = self._home.inverse() * self.robot.platform_pose(q_target)
        self._call(action, "MOV", list(AXES), to_wire(coordinates(relative, self.pivot_m)))
        self._wait_on_target(action)
        return self._measure()

    def _wait_on_target(self, action: str) -> None:
        deadline = time.monotonic() + self.options.settle_timeout_s
        while not all(self._call("ONT?", "qONT", list(AXES)).values()):
            if time.monotonic() > deadline:
                raise PIControllerError(
                    self.where, action, None,
                    f"not on target within {self.options.settle_timeout_s:g} s",
                )  # fmt: skip
            if self.options.poll_s:
                time.sleep(self.options.poll_s)

    def _measure(self) -> Array:
        """POS? as actuator positions (6,), m (the model's IK of the measured pose)."""
        pos = self._call("POS?", "qPOS", list(AXES))
        coords = from_wire(np.array([pos[a] for a in AXES], dtype=float))
        pose: Pose = self._home * relative_pose(coords, self.pivot_m) * self._mount
        return self.robot.inverse(pose, within_strokes=False)

    def _still(self) -> DriveStep:
        return DriveStep(self.q.copy(), np.zeros(self.robot.nv), [], True, self.reason)


def scenario_drive(sc: Any, drive: Drive, options: PIGCSOptions) -> PIGCSDrive:
    """The drive of a scenario whose ``robot:`` is ``{type: pi-gcs}``, in place of the
    simulated ``drive`` that :func:`qpucm.scenarios.runner.prepare` built: same model (the
    SpaceFAB, placed on the task), start ``drive.q``, pivot at the incision centre, period
    ``sc.dt`` and limit policy."""
    return PIGCSDrive(
        drive.robot,  # type: ignore[arg-type]
        drive.q,
        sc.incision.centre,
        sc.dt,
        options,
        sc.limit_policy,
    )
