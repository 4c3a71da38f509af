"""The binary form of the link's hot path: a ``command`` and its reply in fixed
little-endian frames (docs/link-protocol.md, "Binary commands").

JSON cost the 1 kHz loop more than the ZeroMQ round trip itself: encoding, strict decoding
and validating a command and its reply (CHANGELOG.md and benchmarks/results/loop.md have the
figures). A binary command carries the same fields as
the JSON one and is validated to the same rules; its reply is binary when the command ran
without a limit event or a stop, and JSON otherwise (the events and the reason are text).

Frames, all little-endian:

* command (:data:`COMMAND_MAGIC`): magic ``QCB2`` (4 bytes), id (u64), step (i64),
  dt (f64, s), n (u16), then qdot (n f64, m/s or rad/s);
* reply (:data:`REPLY_MAGIC`): magic ``QRB2``, id (u64), nq (u16), nv (u16), then q
  (nq f64) and the executed qdot (nv f64).

A frame that starts with a magic but breaks its layout is ``malformed``; a value out of its
range is ``invalid`` naming the field, as in JSON. A server announces binary commands in its
``init`` reply (``"binary_commands": true``); a client sends them only then.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.link import protocol as P

COMMAND_MAGIC = b"QCB2"
REPLY_MAGIC = b"QRB2"
_COMMAND = struct.Struct("<4sQqdH")  # magic, id, step, dt, n
_REPLY = struct.Struct("<4sQHH")  # magic, id, nq, nv
#: Most joint velocities a command carries (as in JSON).
MAX_JOINTS = 64


def is_command(payload: bytes) -> bool:
    return payload[:4] == COMMAND_MAGIC


def is_reply(payload: bytes) -> bool:
    return payload[:4] == REPLY_MAGIC


def encode_command(rid: int, qdot: Array, dt: float, step: int) -> bytes:
    """The binary command ``rid``: apply ``qdot`` (nv,) for ``dt`` s (``step`` recorded)."""
    q = np.ascontiguousarray(qdot, dtype="<f8")
    return _COMMAND.pack(COMMAND_MAGIC, rid, step, dt, q.size) + q.tobytes()


def decode_command(payload: bytes) -> tuple[int, P.Command]:
    """(id, command) of a binary command, validated as a JSON one is.

    Raises:
        ProtocolError: ``malformed`` (layout) or ``invalid`` (a value out of its range,
            naming the field).
    """
    head = _COMMAND.size
    if len(payload) < head:
        raise P.ProtocolError(P.MALFORMED, f"binary command of {len(payload)} bytes < {head}")
    _, rid, step, dt, n = _COMMAND.unpack_from(payload)
    if not 0 < n <= MAX_JOINTS or len(payload) != head + 8 * n:
        raise P.ProtocolError(
            P.MALFORMED, f"binary command of {len(payload)} bytes for n = {n} (1 to {MAX_JOINTS})"
        )
    if rid >= P.MAX_INT:
        raise P.ProtocolError(P.INVALID, f"id: {rid} is out of +-2^63")
    values = struct.unpack_from(f"<{n}d", payload, head)  # a few floats: no numpy call
    for j, x in enumerate(values):
        if not abs(x) <= P.MAX_ABS_QDOT:  # NaN fails it too
            raise P.ProtocolError(
                P.INVALID, f"qdot[{j}]: {x!r} is out of range (|qdot| <= {P.MAX_ABS_QDOT:g} SI)"
            )
    qdot = np.array(values)
    if not (math.isfinite(dt) and 0.0 < dt <= P.MAX_DT):
        raise P.ProtocolError(P.INVALID, f"dt: must be in (0, {P.MAX_DT:g}] s, got {dt!r}")
    if step < -1:
        raise P.ProtocolError(P.INVALID, f"step: must be >= -1, got {step}")
    return rid, P.Command(qdot, dt, step)


def encode_reply(rid: int, q: Array, qdot: Array) -> bytes:
    """The binary reply to command ``rid``: the configuration ``q`` (nq,) after it and the
    executed joint velocity ``qdot`` (nv,)."""
    qa = np.ascontiguousarray(q, dtype="<f8")
    va = np.ascontiguousarray(qdot, dtype="<f8")
    return _REPLY.pack(REPLY_MAGIC, rid, qa.size, va.size) + qa.tobytes() + va.tobytes()


def decode_reply(payload: bytes) -> dict[str, Any]:
    """A binary reply as the JSON one reads (``ok``, ``q``, ``qdot``, no events, not
    stopped); ProtocolError(``malformed``) for a frame that breaks the layout."""
    head = _REPLY.size
    if len(payload) < head:
        raise P.ProtocolError(P.MALFORMED, f"binary reply of {len(payload)} bytes < {head}")
    _, rid, nq, nv = _REPLY.unpack_from(payload)
    if len(payload) != head + 8 * (nq + nv) or not (0 < nq <= MAX_JOINTS and 0 < nv <= nq):
        raise P.ProtocolError(P.MALFORMED, f"binary reply of {len(payload)} bytes")
    values = np.frombuffer(payload, "<f8", nq + nv, head).astype(float)
    return {
        "v": P.VERSION,
        "id": rid,
        "ok": True,
        "q": values[:nq],
        "qdot": values[nq:],
        "events": [],
        "stopped": False,
        "reason": "",
    }


def binary_reply(reply: dict[str, Any]) -> bytes | None:
    """``reply`` (a command's, as the server builds it) in binary, or None when it holds
    what only JSON carries: an error, a limit event, a stop."""
    if not reply.get("ok") or reply.get("events") or reply.get("stopped"):
        return None
    return encode_reply(int(reply["id"]), reply["q"], reply["qdot"])
