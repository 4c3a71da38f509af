"""The qpucm link protocol, version 2: one JSON object per ZeroMQ message (docs/link-protocol.md).

ZeroMQ frames the messages (:mod:`qpucm.link.transport`); a request is a message of one frame
of 1 to :data:`MAX_FRAME` bytes of UTF-8 JSON encoding one object. Every request carries
``"v": 2``, an ``"id"`` (integer, echoed in the reply) and an ``"op"``. Every request gets
exactly one reply ``{"v": 2, "id": ..., "ok": true, ...}`` or
``{"v": 2, "id": ..., "ok": false, "error": {"code": ..., "message": ...}}``.

Numbers are SI (m, rad, s). The decoder is strict: no NaN/Infinity literals, no float that
overflows to infinity, integers within +-2^63, no duplicate keys, nesting at most
:data:`MAX_DEPTH`. This module only parses and validates; :mod:`qpucm.link.server` acts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError, LinkError
from qpucm.fields import Fields
from qpucm.geometry.se3 import Array, Pose

VERSION = 2
#: Largest message, bytes (ZeroMQ's ZMQ_MAXMSGSIZE on the server: a larger one closes the
#: connection that sent it).
MAX_FRAME = 65536
#: Deepest nesting of JSON arrays/objects accepted.
MAX_DEPTH = 8
#: Largest magnitude of a commanded joint velocity, SI (m/s or rad/s). Beyond it a command
#: is ``out_of_range`` and is not executed; below it, the drive's limits and policy apply.
MAX_ABS_QDOT = 1e3
#: Largest control period a command may span, s.
MAX_DT = 10.0
MAX_INT = 2**63
OPS = ("ping", "init", "command", "halt", "release", "state", "stats")
POLICIES = ("saturate", "stop")

# Error codes of the replies (docs/link-protocol.md lists them).
MALFORMED = "malformed"  # not one frame of UTF-8 JSON; NaN, duplicate key, too deep, not an object
VERSION_MISMATCH = "version"  # "v" absent or not VERSION
BAD_OP = "bad_op"  # unknown op
INVALID = "invalid"  # a field missing, of the wrong type, unknown, or out of range
NOT_READY = "not_initialised"  # command/halt before a successful init
NOT_OWNER = "not_owner"  # command or release from a connection that did not send the init
BUSY = "busy"  # init while another connection drives a moving robot
STOPPED = "stopped"  # the robot is stopped (halt, watchdog, limit stop); init again
INTERNAL = "internal"  # a bug in the server (logged with its traceback)


class ProtocolError(LinkError):
    """A message that breaks the protocol; ``code`` is the reply's error code."""

    def __init__(self, code: str, message: str) -> None:
        self.code = code
        super().__init__(f"{code}: {message}")
        self.detail = message


# -- encoding -----------------------------------------------------------------------------


def encode(obj: Mapping[str, Any]) -> bytes:
    """The message carrying ``obj``: strict JSON, UTF-8 (a NaN raises ValueError).

    Raises:
        ProtocolError: (``malformed``) more than :data:`MAX_FRAME` bytes.
    """
    payload = json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")
    if len(payload) > MAX_FRAME:
        raise ProtocolError(MALFORMED, f"message of {len(payload)} bytes; at most {MAX_FRAME}")
    return payload


def _reject_constant(name: str) -> Any:
    raise ProtocolError(MALFORMED, f"{name} is not a number in this protocol")


def _parse_float(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):
        raise ProtocolError(MALFORMED, f"number {text[:20]} overflows")
    return x


def _parse_int(text: str) -> int:
    if len(text) > 20:
        raise ProtocolError(MALFORMED, f"integer {text[:20]}... is too large")
    x = int(text)
    if abs(x) > MAX_INT:
        raise ProtocolError(MALFORMED, f"integer {x} is out of +-2^63")
    return x


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ProtocolError(MALFORMED, f"duplicate key {k[:40]!r}")
        out[k] = v
    return out


def _too_deep(obj: Any, limit: int) -> bool:
    """True when arrays/objects nest deeper than ``limit`` in a decoded JSON value."""
    level: list[Any] = [obj]
    for _ in range(limit):
        level = [
            c
            for x in level
            if isinstance(x, (list, dict))
            for c in (x.values() if isinstance(x, dict) else x)
        ]
        if not level:
            return False
    return any(isinstance(x, (list, dict)) for x in level)


def decode(payload: bytes) -> dict[str, Any]:
    """The JSON object of a message; ProtocolError(``malformed``) otherwise."""
    if not payload:
        raise ProtocolError(MALFORMED, "empty message")
    try:
        text = payload.decode("utf-8")
        obj = json.loads(
            text,
            parse_constant=_reject_constant,
            parse_float=_parse_float,
            parse_int=_parse_int,
            object_pairs_hook=_no_duplicates,
        )
    except UnicodeDecodeError:
        raise ProtocolError(MALFORMED, "payload is not UTF-8") from None
    except (ValueError, RecursionError) as err:  # JSONDecodeError is a ValueError
        raise ProtocolError(MALFORMED, f"not JSON ({str(err)[:60]})") from None
    if not isinstance(obj, dict):
        raise ProtocolError(MALFORMED, f"a message is a JSON object, got {type(obj).__name__}")
    if _too_deep(obj, MAX_DEPTH):
        raise ProtocolError(MALFORMED, f"nesting deeper than {MAX_DEPTH}")
    return obj


# -- requests -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Init:
    """``init``: build the robot and its drive.

    Attributes:
        robot: robot name (``qpucm.robots.ROBOT_NAMES``).
        home_pose: pose (world <- R_e) given to ``robot.place``, or None not to place.
        q0: initial configuration (nq,) — checked against nq and the strokes by the server.
        dt: control period Te, s.
        policy: ``saturate`` or ``stop`` (what the drive does at a limit).
        watchdog: the robot stops when no valid command arrives for this long, s
            (default ``2 * dt``).
    """

    robot: str
    home_pose: Pose | None
    q0: Array
    dt: float
    policy: str
    watchdog: float


@dataclass(frozen=True)
class Command:
    """``command``: apply ``qdot`` (nv,), m/s or rad/s, for ``dt`` s; ``step`` is recorded."""

    qdot: Array
    dt: float
    step: int


@dataclass(frozen=True)
class Request:
    """A validated request: its id, op and, for init/command/halt/release, its body (a
    halt's or a release's body is its reason)."""

    id: int
    op: str
    body: Init | Command | str | None = None


def request_id(msg: Mapping[str, Any]) -> int | None:
    """The request's id if it is a valid one (to echo in an error reply), else None."""
    i = msg.get("id")
    return i if isinstance(i, int) and not isinstance(i, bool) and 0 <= i < MAX_INT else None


def parse_request(msg: Mapping[str, Any]) -> Request:
    """Validate a decoded message into a :class:`Request`.

    Raises:
        ProtocolError: ``version``, ``bad_op`` or ``invalid`` (naming the field).
    """
    if msg.get("v") != VERSION or isinstance(msg.get("v"), bool):
        raise ProtocolError(
            VERSION_MISMATCH, f"protocol version {VERSION} expected, got {_short(msg.get('v'))}"
        )
    op = msg.get("op")
    if op not in OPS:
        raise ProtocolError(BAD_OP, f"unknown op {_short(op)}; valid: {', '.join(OPS)}")
    try:
        f = Fields(msg, "")
        f.integer("v")
        rid = f.integer("id", minimum=0)
        body = _BODIES[op](f) if op in _BODIES else None
        f.string("op")
        f.done()
    except ConfigError as err:
        raise ProtocolError(INVALID, str(err)) from None
    return Request(rid, op, body)


def _short(x: Any) -> str:
    text = repr(x)
    return text if len(text) <= 40 else text[:37] + "..."


def _init(f: Fields) -> Init:
    dt = f.number("dt", positive=True)
    if dt > MAX_DT:
        raise ConfigError("dt", f"must be <= {MAX_DT:g} s, got {dt:g}")
    watchdog = f.number("watchdog_s", 2.0 * dt, positive=True)
    if watchdog > MAX_DT:
        raise ConfigError("watchdog_s", f"must be <= {MAX_DT:g} s, got {watchdog:g}")
    raw_pose = f.raw("home_pose", None)
    return Init(
        robot=f.string("robot"),
        home_pose=None if raw_pose is None else pose_from_wire(raw_pose, "home_pose"),
        q0=number_list(f.raw("q0"), "q0", 64),
        dt=dt,
        policy=f.string("policy", "saturate", POLICIES),
        watchdog=watchdog,
    )


def _command(f: Fields) -> Command:
    qdot = number_list(f.raw("qdot"), "qdot", 64)
    if np.any(np.abs(qdot) > MAX_ABS_QDOT):
        j = int(np.argmax(np.abs(qdot)))
        raise ConfigError(
            f"qdot[{j}]", f"{qdot[j]:.6g} is out of range (|qdot| <= {MAX_ABS_QDOT:g} SI)"
        )
    dt = f.number("dt", positive=True)
    if dt > MAX_DT:
        raise ConfigError("dt", f"must be <= {MAX_DT:g} s, got {dt:g}")
    step = f.integer("step", -1, minimum=-1)
    return Command(qdot, dt, step)


def _halt(f: Fields) -> str:
    reason = f.string("reason", "halt requested")
    return reason[:200]


def _release(f: Fields) -> str:
    reason = f.string("reason", "run finished")
    return reason[:200]


_BODIES: dict[str, Callable[[Fields], Init | Command | str]] = {
    "init": _init,
    "command": _command,
    "halt": _halt,
    "release": _release,
}


def number_list(v: Any, field: str, max_len: int) -> Array:
    """A non-empty list of at most ``max_len`` finite real numbers, as a float array."""
    ok = isinstance(v, list) and 0 < len(v) <= max_len
    ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    if not ok:
        raise ConfigError(field, f"must be a list of 1 to {max_len} numbers, got {_short(v)}")
    arr = np.array(v, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, "must be finite")
    return arr


def pose_to_wire(pose: Pose) -> dict[str, list[Any]]:
    """``{"R": 3x3 nested list, "p": [x, y, z]}`` (world <- R_e, m)."""
    return {"R": np.asarray(pose.R, float).tolist(), "p": np.asarray(pose.p, float).tolist()}


def pose_from_wire(v: Any, field: str) -> Pose:
    """A pose ``{"R": [[3], [3], [3]], "p": [3]}``; R must be a rotation (to 1e-6)."""
    f = Fields(v, field)
    rows = f.raw("R")
    if not (isinstance(rows, list) and len(rows) == 3):
        raise ConfigError(f.name("R"), "must be 3 rows of 3 numbers")
    R = np.vstack([number_list(r, f.name(f"R[{i}]"), 3) for i, r in enumerate(rows)])
    p = number_list(f.raw("p"), f.name("p"), 3)
    f.done()
    if R.shape != (3, 3) or p.shape != (3,):
        raise ConfigError(field, "R must be 3x3 and p 3 numbers")
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0.0:
        raise ConfigError(f.name("R"), "must be a rotation matrix (orthonormal, det +1)")
    if np.max(np.abs(p)) > 1e3:
        raise ConfigError(f.name("p"), "must be within 1 km of the origin")
    return Pose(R, p)


# -- replies ------------------------------------------------------------------------------


def ok_reply(rid: int | None, **fields: Any) -> dict[str, Any]:
    """A success reply echoing ``rid``."""
    return {"v": VERSION, "id": rid, "ok": True, **fields}


def error_reply(rid: int | None, code: str, message: str) -> dict[str, Any]:
    """An error reply echoing ``rid`` (None when the request had no valid id)."""
    return {"v": VERSION, "id": rid, "ok": False, "error": {"code": code, "message": message[:300]}}
