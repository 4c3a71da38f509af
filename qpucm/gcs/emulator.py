"""An emulator of a subset of PI's GCS 2.0 for hexapods, on qpucm's SpaceFAB model.

This is NOT PI's firmware and not a model of a C-887 controller: it answers the handful of
GCS commands that :mod:`qpucm.gcs.backend` and PIPython's connection use, in the syntax of
PI's GCS 2.0 documentation, on the kinematic model :class:`qpucm.robots.spacefab.SpaceFab`
(strokes, speeds and travel ranges from ``robots/spacefab/params.yaml``). Use it to test a
client; never take its behaviour as evidence of what a real controller does.

Commands (one per line, LF-terminated; ``#5``, ``#7`` and ``#24`` are single bytes)::

    *IDN?  CSV?  HLP?  VER?  ERR?       identification, syntax version 2.0, help, last error
    SAI? [ALL]                          the axes X Y Z U V W
    SVO {<axis> <0|1>}  SVO? [axes]     servo on/off (MOV needs all six on)
    FRF [axes]  FRF? [axes]             reference: all six axes at once, then move to zero
    MOV {<axis> <pos>}  MOV? [axes]     absolute targets (mm, deg) / the targets
    POS? [axes]  ONT? [axes]            positions (mm, deg) / on target (1 or 0)
    HLT [axes]  STP  #24                stop where the platform is (sets error 10)
    SPI {<R|S|T> <pos>}  SPI? [R S T]   pivot point in the platform frame, mm
    VLS <v>  VLS?                       system velocity, mm/s
    TMN? [axes]  TMX? [axes]            travel range
    #5  #7                              moving axes (hex mask) / controller ready

Semantics (the emulator's, following PI's documentation where it is explicit):

- **Coordinates** (:mod:`qpucm.geometry.hexapod_coordinates`): X Y Z (mm) move the
  pivot point along the axes of the platform at zero; U V W (deg) rotate about it in the
  order U -> V -> W.
- **Travel ranges**: each coordinate within +-half the SF-3000 BS travel, read as full
  ranges like the model's workspace: X +-25, Y +-50, Z +-6.35 mm, U V W +-5 deg (the
  datasheet's 50, 100, 12.7 mm and 10 deg). A MOV with any target outside them, or a pose
  the legs cannot reach within their strokes, moves no axis and sets error 7 (position out
  of limits). MOV needs every axis referenced (FRF) and servo on: error 5 otherwise.
- **Motion**: from where the platform is, each actuator moves linearly to its target so that
  all arrive together, in the time the slowest needs at its speed limit, or longer if the
  pivot point would pass the system velocity (VLS). A new MOV starts from where the platform
  is. ONT? is 1 once it has arrived.
- **Clock**: a simulated clock advanced by wall time times ``time_scale`` (1: real time;
  tests run it faster). Motion is computed lazily at each command from that clock.
- **Errors**: ERR? returns the code of the last error and resets it to 0; a later error
  replaces an earlier one. An unknown command sets error 2 (an unknown query, ending in
  ``?``, also gets an empty line, so that a client waiting for a reply is not left hanging);
  a query with a bad argument gets an empty line too. SPI while U, V or W is not 0 sets
  error 9.
- **Resolution**: replies give positions to 6 decimals: 1e-6 mm and 1e-6 deg.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError, UnreachablePose
from qpucm.gcs import errors as E
from qpucm.geometry.hexapod_coordinates import (
    AXES,
    PIVOT_AXES,
    coordinates,
    from_wire,
    relative_pose,
    to_wire,
)
from qpucm.geometry.se3 import Array
from qpucm.robots.spacefab import SpaceFab
from qpucm.units import M_PER_MM, MM_PER_M

#: Decimals of every position in a reply (mm and deg): the emulator's resolution.
DECIMALS = 6
#: The largest system velocity VLS accepts, and the one it starts with, mm/s.
VLS_MAX_MM_S, VLS_DEFAULT_MM_S = 20.0, 10.0
#: A rotation below this (rad) counts as zero for SPI.
ZERO_ROTATION_RAD = 1e-12
IDN = "qpucm,C-887 GCS subset emulator (not PI firmware),0,1.0"


@dataclass
class Segment:
    """One straight move in actuator space, started at simulated time ``t0`` (s).

    Attributes:
        q_from, q_to: actuator positions (6,), m, at the start and at the end.
        x_from, x_to: the GCS coordinates (6,) (m and rad) there.
        duration: s to go from one to the other.
    """

    q_from: Array
    q_to: Array
    x_from: Array
    x_to: Array
    t0: float
    duration: float

    def fraction(self, t: float) -> float:
        """How far along the move is at simulated time ``t`` (s), in [0, 1]."""
        if self.duration <= 0.0:
            return 1.0
        return min(1.0, max(0.0, (t - self.t0) / self.duration))


class HexapodModel:
    """The platform of the SpaceFAB model moved by GCS coordinates (SI units).

    Frames: the model is unplaced (world = base B); ``P0`` is the platform frame at the
    home (mid-stroke) configuration; the coordinates are those of ``P0 <- P``.

    Args:
        robot: the model (default: the SpaceFAB of ``params.yaml``).
        rotation_range_rad: half travel range of U, V and W, rad (default: the model's
            workspace, 5 deg); the translations' are the model's (25, 50, 6.35) mm.
    """

    def __init__(
        self, robot: SpaceFab | None = None, rotation_range_rad: float | None = None
    ) -> None:
        self.robot = robot if robot is not None else SpaceFab()
        self.home = self.robot.platform_pose(self.robot.home())  # B <- P0
        self.mount = self.robot.geometry.mount  # P <- R_e
        geo = self.robot.geometry
        rotation = np.array(geo.workspace_rotation_rad, dtype=float)
        if rotation_range_rad is not None:
            rotation[:] = rotation_range_rad
        #: half travel ranges (6,): m for X Y Z, rad for U V W
        self.half_range = np.array([*geo.workspace_translation_m, *rotation])
        self.speed = self.robot.limits.v_max  # actuator speed limits (6,), m/s

    def actuators(self, coords: Array, pivot_m: Array) -> Array:
        """Actuator positions (6,) of ``coords`` (6,); UnreachablePose beyond a stroke."""
        pose_e = self.home * relative_pose(coords, pivot_m) * self.mount
        return self.robot.inverse(pose_e)

    def coordinates(self, q: Array, pivot_m: Array) -> Array:
        """The coordinates (6,) of the platform at actuator positions ``q`` (6,)."""
        return coordinates(self.home.inverse() * self.robot.platform_pose(q), pivot_m)

    def within_range(self, coords: Array) -> bool:
        return bool(np.all(np.abs(coords) <= self.half_range * (1 + 1e-12)))


class EmulatedController:
    """The GCS command interpreter: :meth:`execute` one command, get its reply or None.

    Args:
        model: the hexapod model (default: the SpaceFAB of ``params.yaml``).
        clock: wall clock, s (injectable for tests).
        time_scale: simulated seconds per wall second.

    Not thread-safe: the server serialises the calls.
    """

    def __init__(
        self,
        model: HexapodModel | None = None,
        clock: Callable[[], float] = time.monotonic,
        time_scale: float = 1.0,
    ) -> None:
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ConfigError("time_scale", f"must be > 0, got {time_scale!r}")
        self.model = model if model is not None else HexapodModel()
        self.clock, self.time_scale = clock, float(time_scale)
        self._wall0 = clock()
        self.error = E.NO_ERROR
        self.servo = [False] * 6
        self.referenced = False
        self.pivot_m = np.zeros(3)
        self.vls_m_s = VLS_DEFAULT_MM_S * M_PER_MM
        q0 = self.model.robot.home()
        x0 = self.model.coordinates(q0, self.pivot_m)
        self.segment = Segment(q0, q0, x0, x0, 0.0, 0.0)
        self._commands: dict[str, Callable[[list[str]], str | None]] = {
            "*IDN?": lambda a: _reply([IDN]),
            "CSV?": lambda a: _reply(["2.0"]),
            "HLP?": lambda a: _reply(HELP),
            "VER?": lambda a: _reply([f"FW_ARM: {IDN}"]),
            "ERR?": self._err,
            "SAI?": self._sai,
            "SVO": self._svo,
            "SVO?": lambda a: self._per_axis(a, [str(int(on)) for on in self.servo]),
            "FRF": self._frf,
            "FRF?": lambda a: self._per_axis(a, [str(int(self.referenced))] * 6),
            "MOV": self._mov,
            "MOV?": lambda a: self._per_axis(a, _fmts(to_wire(self.segment.x_to))),
            "POS?": lambda a: self._per_axis(a, _fmts(to_wire(self.position()[1]))),
            "ONT?": lambda a: self._per_axis(a, [str(int(self.on_target()))] * 6),
            "HLT": self._hlt,
            "STP": lambda a: self._stop(),
            "SPI": self._spi,
            "SPI?": self._spi_query,
            "VLS": self._vls,
            "VLS?": lambda a: _reply([_fmt(self.vls_m_s * MM_PER_M)]),
            "TMN?": lambda a: self._per_axis(a, _fmts([-x for x in self._half_wire()])),
            "TMX?": lambda a: self._per_axis(a, _fmts(self._half_wire())),
            "\x05": lambda a: _reply(["0" if self.on_target() else "3F"]),
            "\x07": lambda a: _reply([chr(177)]),
            "\x18": lambda a: self._stop(),
        }

    # ---- the interpreter ---------------------------------------------------------------
    def execute(self, line: str) -> str | None:
        """Run one command (without its LF); its reply (LF-terminated) or None."""
        tokens = line.split()
        if not tokens:
            return None
        name = tokens[0].upper()
        handler = self._commands.get(name)
        if handler is None:
            self.error = E.UNKNOWN_COMMAND
            return "\n" if name.endswith("?") else None
        return handler(tokens[1:])

    def now(self) -> float:
        """Simulated time, s."""
        return (self.clock() - self._wall0) * self.time_scale

    def position(self) -> tuple[Array, Array]:
        """``(q, coords)`` now: actuator positions (6,), m, and coordinates (6,), SI."""
        seg = self.segment
        f = seg.fraction(self.now())
        if f >= 1.0:
            return seg.q_to, seg.x_to
        q = seg.q_from + f * (seg.q_to - seg.q_from)
        return q, self.model.coordinates(q, self.pivot_m)

    def on_target(self) -> bool:
        return self.segment.fraction(self.now()) >= 1.0

    # ---- motion ------------------------------------------------------------------------
    def move_to(self, target: Array) -> None:
        """Start moving to ``target`` coordinates (6,) (SI), or set error 7 and stay."""
        if not self.model.within_range(target):
            self.error = E.POS_OUT_OF_LIMITS
            return
        try:
            q_to = self.model.actuators(target, self.pivot_m)
        except (UnreachablePose, GeometryError):
            self.error = E.POS_OUT_OF_LIMITS
            return
        q, x = self.position()
        slowest = float(np.max(np.abs(q_to - q) / self.model.speed))
        pivot_travel = float(np.linalg.norm(target[:3] - x[:3])) / self.vls_m_s
        self.segment = Segment(
            q.copy(),
            q_to,
            x.copy(),
            np.array(target, float),
            self.now(),
            max(slowest, pivot_travel),
        )

    def _stop(self) -> None:
        q, x = self.position()
        self.segment = Segment(q.copy(), q.copy(), x.copy(), x.copy(), self.now(), 0.0)
        self.error = E.STOPPED_BY_COMMAND
        return None

    # ---- commands ----------------------------------------------------------------------
    def _err(self, args: list[str]) -> str:
        code, self.error = self.error, E.NO_ERROR
        return _reply([str(code)])

    def _sai(self, args: list[str]) -> str:
        if args and [a.upper() for a in args] != ["ALL"]:
            self.error = E.PARAM_SYNTAX
            return "\n"
        return _reply(list(AXES))

    def _per_axis(self, args: list[str], values: list[str], names: tuple[str, ...] = AXES) -> str:
        """A query's reply ``<axis>=<value>`` for each axis asked (all when none);
        ``values`` (6,) or (3,): the text of every axis' value, in the order of ``names``."""
        asked = args or list(names)
        if any(a not in names for a in asked):
            self.error = E.INVALID_AXIS
            return "\n"
        return _reply([f"{a}={values[names.index(a)]}" for a in asked])

    def _pairs(self, args: list[str], names: tuple[str, ...]) -> list[tuple[int, float]] | None:
        """``{<name> <number>}`` as (index, value) pairs, or None with the error set."""
        if not args or len(args) % 2:
            self.error = E.PARAM_SYNTAX
            return None
        pairs = []
        for name, text in zip(args[::2], args[1::2], strict=True):
            if name not in names:
                self.error = E.INVALID_AXIS
                return None
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                self.error = E.PARAM_SYNTAX
                return None
            pairs.append((names.index(name), value))
        return pairs

    def _axes(self, args: list[str]) -> bool:
        """True when every name in ``args`` is an axis (else error 15)."""
        if all(a in AXES for a in args):
            return True
        self.error = E.INVALID_AXIS
        return False

    def _svo(self, args: list[str]) -> None:
        pairs = self._pairs(args, AXES)
        if pairs is None:
            return None
        if any(v not in (0.0, 1.0) for _, v in pairs):
            self.error = E.PARAM_OUT_OF_RANGE
            return None
        for i, v in pairs:
            self.servo[i] = v == 1.0
        if not all(self.servo):  # servo off: the platform stays where it is
            q, x = self.position()
            self.segment = Segment(q.copy(), q.copy(), x.copy(), x.copy(), self.now(), 0.0)
        return None

    def _frf(self, args: list[str]) -> None:
        if not self._axes(args):
            return None
        if not all(self.servo):
            self.error = E.MOVE_WITHOUT_REF_OR_NO_SERVO
            return None
        self.referenced = True  # a hexapod references all its axes together
        self.move_to(np.zeros(6))
        return None

    def _mov(self, args: list[str]) -> None:
        pairs = self._pairs(args, AXES)
        if pairs is None:
            return None
        if not (self.referenced and all(self.servo)):
            self.error = E.MOVE_WITHOUT_REF_OR_NO_SERVO
            return None
        wire = to_wire(self.segment.x_to)  # the axes not named keep their targets
        for i, v in pairs:
            wire[i] = v
        self.move_to(from_wire(np.array(wire)))
        return None

    def _hlt(self, args: list[str]) -> None:
        if self._axes(args):
            self._stop()
        return None

    def _spi(self, args: list[str]) -> None:
        pairs = self._pairs(args, PIVOT_AXES)
        if pairs is None:
            return None
        _, x = self.position()
        turned = np.abs(np.concatenate([x[3:], self.segment.x_to[3:]])) > ZERO_ROTATION_RAD
        if np.any(turned):
            self.error = E.SET_PIVOT_NOT_POSSIBLE
            return None
        for i, v in pairs:
            self.pivot_m[i] = v * M_PER_MM
        return None

    def _spi_query(self, args: list[str]) -> str:
        return self._per_axis(args, _fmts(self.pivot_m * MM_PER_M), PIVOT_AXES)

    def _vls(self, args: list[str]) -> None:
        try:
            (value,) = (float(a) for a in args)
        except ValueError:
            self.error = E.PARAM_SYNTAX
            return None
        if not 0.0 < value <= VLS_MAX_MM_S:
            self.error = E.VEL_OUT_OF_LIMITS
            return None
        self.vls_m_s = value * M_PER_MM
        return None

    def _half_wire(self) -> list[float]:
        return to_wire(self.model.half_range)


def _fmt(x: float) -> str:
    """A number at the emulator's resolution (never "-0.000000")."""
    return f"{round(float(x), DECIMALS) + 0.0:.{DECIMALS}f}"


def _fmts(values: Array | list[float]) -> list[str]:
    return [_fmt(x) for x in values]


def _reply(lines: list[str]) -> str:
    """A GCS reply: every line but the last ends in a space before its LF."""
    return " \n".join(lines) + "\n"


#: HLP?'s reply: a header, one line a command (its name first), an end line.
HELP = [
    "The following commands are available (qpucm GCS subset emulator, not PI firmware):",
    "*IDN? Get Device Identification",
    "CSV? Get Current Syntax Version",
    "ERR? Get Error Number",
    "FRF [{<AxisID>}] Fast Reference Move To Reference Switch",
    "FRF? [{<AxisID>}] Get Referencing Result",
    "HLP? Get List Of Available Commands",
    "HLT [{<AxisID>}] Halt Motion Smoothly",
    "MOV {<AxisID> <Position>} Set Target Position",
    "MOV? [{<AxisID>}] Get Target Position",
    "ONT? [{<AxisID>}] Get On Target State",
    "POS? [{<AxisID>}] Get Real Position",
    "SAI? [ALL] Get List Of Current Axis Identifiers",
    "SPI {<PPCoordinate> <Position>} Set Pivot Point",
    "SPI? [{<PPCoordinate>}] Get Pivot Point",
    "STP Stop All Axes",
    "SVO {<AxisID> <ServoState>} Set Servo State",
    "SVO? [{<AxisID>}] Get Servo State",
    "TMN? [{<AxisID>}] Get Minimum Commandable Position",
    "TMX? [{<AxisID>}] Get Maximum Commandable Position",
    "VER? Get Versions Of Firmware And Drivers",
    "VLS <SystemVelocity> Set System Velocity",
    "VLS? Get System Velocity",
    "#5 Request Motion Status",
    "#7 Request Controller Ready Status",
    "#24 Stop All Axes",
    "end of help",
]
