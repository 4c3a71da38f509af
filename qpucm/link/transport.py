"""The link's transport: ZeroMQ sockets, their timeouts, CURVE keys and the key check.

The server is a ROUTER socket, each client a DEALER: ZeroMQ frames every message, keeps
one queue per connection (fair-queued, so no connection can hold up another's ``halt``),
sends heartbeats and drops connections that do not complete their handshake. With keys
(:mod:`qpucm.link.keys`) every connection is a CURVE one: encrypted, and admitted only when
its public key is on the server's list (:class:`KeyCheck`, the ZAP handler of RFC 27).

The timeouts, in seconds (docs/link-protocol.md):

* :data:`HANDSHAKE_S`: a connection that has not completed the ZMTP handshake (greeting,
  CURVE, key check) within it is closed: a raw TCP client trickling bytes holds a socket
  no longer than this (plus the timer's granularity, a few ms);
* :data:`HEARTBEAT_IVL_S`, :data:`HEARTBEAT_TIMEOUT_S`: both ends PING every interval; a
  connection that sends nothing back within the timeout (a frozen process, a lost host)
  is closed. The robot's own safety is the server's watchdog (2 Te), not these.
"""

from __future__ import annotations

import errno
import logging
import os
from typing import Any

import zmq
from zmq.utils import z85
from zmq.utils.monitor import parse_monitor_message

from qpucm.link.keys import ClientKeys, ServerKeys
from qpucm.link.protocol import MAX_FRAME

__all__ = [
    "HANDSHAKE_S",
    "HEARTBEAT_IVL_S",
    "HEARTBEAT_TIMEOUT_S",
    "SEND_HWM",
    "ZAP_DOMAIN",
    "KeyCheck",
    "client_socket",
    "hung_up",
    "next_event",
    "readable",
    "refusal",
    "server_socket",
    "watch",
]

HANDSHAKE_S = 2.0
HEARTBEAT_IVL_S = 0.5
HEARTBEAT_TIMEOUT_S = 2.0
#: Replies queued for one connection that does not read them; beyond, they are dropped.
SEND_HWM = 1000
ZAP_DOMAIN = b"qpucm-link"
_EVENTS, _POLLIN = int(zmq.EVENTS), int(zmq.POLLIN)  # plain ints: no enum on the hot path
ZAP_ENDPOINT = "inproc://zeromq.zap.01"  # fixed by RFC 27: one key check per context
MONITORED = (
    zmq.EVENT_ACCEPTED
    | zmq.EVENT_DISCONNECTED
    | zmq.EVENT_HANDSHAKE_SUCCEEDED
    | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
    | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
    | zmq.EVENT_HANDSHAKE_FAILED_AUTH
    | zmq.EVENT_CONNECT_RETRIED
)


def _ms(seconds: float) -> int:
    return max(1, round(seconds * 1e3))


def _common(sock: zmq.Socket[Any]) -> None:
    sock.setsockopt(zmq.LINGER, 0)  # close at once: never wait for a dead peer
    sock.setsockopt(zmq.HANDSHAKE_IVL, _ms(HANDSHAKE_S))
    sock.setsockopt(zmq.HEARTBEAT_IVL, _ms(HEARTBEAT_IVL_S))
    sock.setsockopt(zmq.HEARTBEAT_TIMEOUT, _ms(HEARTBEAT_TIMEOUT_S))
    sock.setsockopt(zmq.HEARTBEAT_TTL, _ms(HEARTBEAT_TIMEOUT_S))


def server_socket(
    ctx: zmq.Context[Any], host: str, port: int, keys: ServerKeys | None
) -> tuple[zmq.Socket[Any], int]:
    """The server's ROUTER socket, bound to ``host:port`` (0: a free port); returns it and its
    port. With ``keys`` it is a CURVE server whose peers pass the key check (the context
    must have a :class:`KeyCheck` bound first); without, anyone who connects is served."""
    sock = ctx.socket(zmq.ROUTER)
    _common(sock)
    sock.setsockopt(zmq.MAXMSGSIZE, MAX_FRAME)
    sock.setsockopt(zmq.SNDHWM, SEND_HWM)
    sock.setsockopt(zmq.ROUTER_MANDATORY, 1)  # a reply to a gone or full peer raises
    if keys is not None:
        sock.setsockopt(zmq.CURVE_SERVER, 1)
        sock.setsockopt(zmq.CURVE_SECRETKEY, keys.pair.secret)
        sock.setsockopt(zmq.ZAP_DOMAIN, ZAP_DOMAIN)
    if port == 0:
        port = sock.bind_to_random_port(f"tcp://{host}")
    else:
        sock.bind(f"tcp://{host}:{port}")
    return sock, port


def client_socket(ctx: zmq.Context[Any], keys: ClientKeys | None) -> zmq.Socket[Any]:
    """A client's DEALER socket (not yet connected), a CURVE client with ``keys``."""
    sock = ctx.socket(zmq.DEALER)
    _common(sock)
    sock.setsockopt(zmq.IMMEDIATE, 1)  # queue nothing for a connection not yet made
    if keys is not None:
        sock.setsockopt(zmq.CURVE_SERVERKEY, keys.server_public)
        sock.setsockopt(zmq.CURVE_PUBLICKEY, keys.pair.public)
        sock.setsockopt(zmq.CURVE_SECRETKEY, keys.pair.secret)
    return sock


class KeyCheck:
    """The server's key check (a ZAP handler, RFC 27): admits a CURVE client whose public
    key is in ``allowed`` and names it (the ``User-Id`` of its messages); refuses any other,
    with one log line naming the reason.

    It must be bound before the server's socket, in the same context, and served from the
    server's loop (:meth:`serve_pending`) so that the whole server stays one thread.
    """

    def __init__(
        self, ctx: zmq.Context[Any], allowed: dict[bytes, str], log: logging.Logger
    ) -> None:
        self.allowed = allowed
        self.log = log
        self.refused = 0
        self.sock = ctx.socket(zmq.REP)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.bind(ZAP_ENDPOINT)

    def serve_pending(self) -> None:
        """Answer every key-check request waiting (never blocks)."""
        while readable(self.sock):
            self.sock.send_multipart(self._answer(self.sock.recv_multipart(zmq.NOBLOCK)))

    def _answer(self, frames: list[bytes]) -> list[bytes]:
        if len(frames) < 6:  # not a ZAP request: libzmq sends none such; answer it anyway
            return [b"1.0", b"", b"500", b"malformed request", b"", b""]
        version, request_id, _domain, address, _identity, mechanism = frames[:6]
        peer = address.decode("ascii", "replace")
        if mechanism != b"CURVE" or len(frames) != 7:
            return self._refuse(version, request_id, f"{peer}: mechanism {mechanism!r}, not CURVE")
        key = z85.encode(frames[6])
        name = self.allowed.get(key)
        if name is None:
            return self._refuse(
                version,
                request_id,
                f"{peer}: key {key[:8].decode()}... is not in the allowed clients "
                f"({len(self.allowed)} keys)",
            )
        self.log.info("admitted %s from %s", name, peer)
        return [version, request_id, b"200", b"OK", name.encode(), b""]

    def _refuse(self, version: bytes, request_id: bytes, why: str) -> list[bytes]:
        self.refused += 1
        self.log.warning("refused a connection from %s", why)
        return [version, request_id, b"400", b"key not allowed", b"", b""]

    def close(self) -> None:
        self.sock.close(0)


def readable(sock: zmq.Socket[Any]) -> bool:
    """True when a message waits on ``sock`` (no syscall, no raised ``Again``)."""
    return bool(int(sock.get(_EVENTS)) & _POLLIN)


def watch(sock: zmq.Socket[Any]) -> zmq.Socket[Any]:
    """A monitor socket for ``sock``'s connection events (:data:`MONITORED`)."""
    return sock.get_monitor_socket(MONITORED)


def next_event(monitor: zmq.Socket[Any]) -> dict[str, Any] | None:
    """The next event waiting on a monitor socket, or None (never blocks)."""
    if not readable(monitor):
        return None
    return dict(parse_monitor_message(monitor.recv_multipart(zmq.NOBLOCK)))


_PROTOCOL_ERRORS: dict[int, str] = {
    zmq.PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH: (
        "the two ends differ in security: one has CURVE keys, the other none"
    ),
    zmq.PROTOCOL_ERROR_ZMTP_CRYPTOGRAPHIC: (
        "its CURVE handshake does not decrypt: it holds a wrong server public key"
    ),
}


def refusal(event: dict[str, Any], handshake_s: float = HANDSHAKE_S) -> str | None:
    """Why a handshake failed, for the log (None for an event that is not a failure)."""
    kind, value = event["event"], int(event["value"])
    if kind == zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL:
        return _PROTOCOL_ERRORS.get(value, f"ZMTP protocol error 0x{value:08x}")
    if kind == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
        return f"its key was refused (status {value})"
    if kind == zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL and value == errno.EAGAIN:
        return f"no completed handshake within {handshake_s:g} s (not a ZeroMQ client?)"
    if kind == zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL:
        return f"it hung up during the handshake ({os.strerror(value)})"
    return None


#: What a handshake's hang-up may mean, for the server's log line.
HUNG_UP_HINT = (
    "; a client without CURVE keys (or not a ZeroMQ client) hangs up so before the server "
    "can name the mismatch"
)


def hung_up(event: dict[str, Any]) -> bool:
    """True for a handshake that failed because the peer went away (not a refusal)."""
    kind, value = event["event"], int(event["value"])
    return kind == zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL and value != errno.EAGAIN
