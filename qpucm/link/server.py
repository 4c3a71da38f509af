"""The robot server: a simulated robot and its :class:`~qpucm.robots.base.Drive` behind a socket.

One :class:`RobotServer` serves one robot over the link protocol
(:mod:`qpucm.link.protocol`, docs/link-protocol.md). It is a single-threaded ``selectors``
loop, so the drive, the watchdog and every connection share one thread and no lock.

Safety, on the robot side:

* **limits on every command**: an ``init`` and a command are checked against the robot
  (:mod:`qpucm.link.limits`), then each command goes through the drive, which saturates or
  stops at the strokes and speeds (the ``init`` message's policy);
* **the watchdog**: once the robot has been commanded, it is stopped when no *valid*
  command arrives for ``watchdog_s`` (default ``2 * Te``); the stop lands no later than
  ``watchdog_s`` after the last valid command (it fires :data:`WATCHDOG_GUARD_FRACTION`
  of the timeout early to absorb scheduling delays). Invalid messages do not feed it;
* **the owner**: the connection that sent ``init`` owns the robot; only it may command it,
  and the robot stops as soon as that connection closes (a killed controller). Any
  connection may ``halt`` (an emergency stop). A stopped robot stays stopped until a new
  ``init``;
* **never crashes**: every message gets one reply (an error code for a bad one), every
  rejection is logged, a bug in a handler is logged with its traceback and answered
  ``internal``; connections are bounded in number, in buffered bytes and in idle time.

It binds to 127.0.0.1 by default. :class:`~qpucm.link.process.ServerProcess` runs one in a
child process (re-exported here, like :func:`~qpucm.link.limits.build_drive`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import selectors
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpucm import __version__
from qpucm.exceptions import LinkError, QpucmError
from qpucm.link import protocol as P
from qpucm.link.limits import build_drive, check_command, limits_wire
from qpucm.link.process import ServerProcess
from qpucm.robots import Drive

__all__ = [
    "LOOPBACK",
    "MAX_PENDING_OUT",
    "RECV_CHUNK",
    "WATCHDOG_GUARD_FRACTION",
    "RobotServer",
    "ServerProcess",
    "build_drive",
]

LOG = logging.getLogger("qpucm.link.server")
LOOPBACK = "127.0.0.1"
#: The watchdog fires this fraction of its timeout early, so that the operating system's
#: scheduling delay (a Python loop on a loaded 2-core machine: seen up to 12 ms) still
#: lands the stop inside the timeout: with Te = 50 ms it fires 80 ms after the last command.
WATCHDOG_GUARD_FRACTION = 0.2
#: A connection whose unsent replies exceed this many bytes is dropped (it does not read).
MAX_PENDING_OUT = 1 << 20
RECV_CHUNK = 1 << 16


@dataclass
class _Conn:
    """One client connection and its buffers."""

    sock: socket.socket
    cid: int
    peer: str
    rbuf: bytearray = field(default_factory=bytearray)
    wbuf: bytearray = field(default_factory=bytearray)
    last_activity: float = 0.0
    closing: bool = False  # close once wbuf is flushed (after an oversized frame)


@dataclass
class _Robot:
    """The served robot: its drive, owner, watchdog state."""

    drive: Drive
    owner: int
    dt: float
    watchdog: float
    armed: bool = False
    last_command: float = math.nan


class RobotServer:
    """Serve one simulated robot over TCP (see the module docstring).

    Args:
        host: address to bind; 127.0.0.1 by default (loopback only).
        port: TCP port; 0 picks a free one (read :attr:`port` / :attr:`url`).
        max_connections: further connections are accepted and closed at once.
        idle_timeout: a connection silent this long (s) with a partial frame is closed.
    """

    def __init__(
        self,
        host: str = LOOPBACK,
        port: int = 0,
        max_connections: int = 16,
        idle_timeout: float = 10.0,
    ) -> None:
        self.max_connections = max_connections
        self.idle_timeout = idle_timeout
        self.listener = socket.create_server((host, port), backlog=64, reuse_port=False)
        self.listener.setblocking(False)
        self.host, self.port = self.listener.getsockname()[:2]
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.listener, selectors.EVENT_READ, None)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self.conns: dict[int, _Conn] = {}
        self._next_cid = 1
        self.robot: _Robot | None = None
        self.stats: Counter[str] = Counter()
        self.last_stop: dict[str, Any] | None = None
        self._closing = False

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    # -- the loop -------------------------------------------------------------------------

    def serve_forever(self) -> None:
        """Run until :meth:`shutdown`; then stop the robot and close every socket."""
        try:
            while not self._closing:
                self.poll(self.next_timeout())
        finally:
            self.close()

    def poll(self, timeout: float) -> None:
        """One turn of the loop: wait up to ``timeout`` s, serve what is ready, check timers."""
        for key, mask in self.sel.select(timeout):
            if key.data is None:
                self._accept()
            elif key.data == "wake":
                with contextlib.suppress(OSError):
                    self._wake_r.recv(4096)
            elif key.data == "parent":
                self._parent_readable(key.fd)
            else:
                self._service(key.data, mask)
        now = time.monotonic()
        self._check_watchdog(now)
        self._check_idle(now)

    def exit_with_parent(self, fd: int) -> None:
        """Shut down when ``fd`` (the read end of a pipe the parent holds) reaches EOF:
        a server started by a process that dies does not outlive it."""
        os.set_blocking(fd, False)
        self.sel.register(fd, selectors.EVENT_READ, "parent")

    def _parent_readable(self, fd: int) -> None:
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            LOG.warning("parent process gone: shutting down")
            self.sel.unregister(fd)
            self.shutdown()

    def shutdown(self) -> None:
        """Ask the loop to stop (safe from a signal handler or another thread)."""
        self._closing = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def close(self) -> None:
        """Stop the robot and close every socket (idempotent)."""
        if self.robot is not None and not self.robot.drive.stopped:
            self._stop("server shutting down", "shutdown")
        for conn in list(self.conns.values()):
            self._drop(conn, "server shutting down")
        for s in (self.listener, self._wake_r, self._wake_w):
            with contextlib.suppress(KeyError, ValueError, OSError):
                self.sel.unregister(s)
            s.close()
        self.sel.close()

    def next_timeout(self) -> float:
        """How long (s) the loop may wait: until the watchdog's deadline, at most 0.5 s."""
        r = self.robot
        if r is None or not r.armed:
            return 0.5
        deadline = r.last_command + r.watchdog - self._guard(r)
        return min(0.5, max(0.0, deadline - time.monotonic()))

    @staticmethod
    def _guard(r: _Robot) -> float:
        return WATCHDOG_GUARD_FRACTION * r.watchdog

    # -- connections ----------------------------------------------------------------------

    def _accept(self) -> None:
        try:
            sock, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError as err:
            LOG.error("accept failed: %s", err)
            return
        if len(self.conns) >= self.max_connections:
            LOG.warning("refused %s: %d connections open", addr, len(self.conns))
            self.stats["refused"] += 1
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn = _Conn(sock, self._next_cid, f"{addr[0]}:{addr[1]}", last_activity=time.monotonic())
        self._next_cid += 1
        self.conns[conn.cid] = conn
        self.sel.register(sock, selectors.EVENT_READ, conn)
        self.stats["connections"] += 1
        LOG.info("conn %d from %s", conn.cid, conn.peer)

    def _service(self, conn: _Conn, mask: int) -> None:
        if conn.cid not in self.conns:
            return
        if mask & selectors.EVENT_WRITE:
            self._flush(conn)
        if mask & selectors.EVENT_READ and conn.cid in self.conns and not conn.closing:
            self._read(conn)

    def _read(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(RECV_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as err:
            self._drop(conn, f"receive failed: {err}")
            return
        if not data:
            if conn.rbuf:
                self.stats["truncated"] += 1
                LOG.warning("conn %d: closed inside a frame (%d bytes)", conn.cid, len(conn.rbuf))
            self._drop(conn, "closed by the peer")
            return
        conn.last_activity = time.monotonic()
        conn.rbuf += data
        self._frames(conn)

    def _frames(self, conn: _Conn) -> None:
        """Handle every complete frame in the read buffer."""
        while len(conn.rbuf) >= P.HEADER.size and not conn.closing and conn.cid in self.conns:
            try:
                n = P.frame_length(bytes(conn.rbuf[: P.HEADER.size]))
            except P.ProtocolError as err:
                self._reject(conn, None, err)
                if err.code == P.OVERSIZED:
                    conn.closing = True  # cannot resynchronise: reply, then close
                    conn.rbuf.clear()
                else:
                    del conn.rbuf[: P.HEADER.size]
                continue
            if len(conn.rbuf) < P.HEADER.size + n:
                return
            payload = bytes(conn.rbuf[P.HEADER.size : P.HEADER.size + n])
            del conn.rbuf[: P.HEADER.size + n]
            self._send(conn, self.handle(conn.cid, payload))
        if conn.closing and not conn.wbuf:
            self._drop(conn, "oversized frame")

    def _send(self, conn: _Conn, reply: dict[str, Any]) -> None:
        try:
            conn.wbuf += P.frame(reply)
        except (ValueError, P.ProtocolError) as err:  # a bug: a reply that is not strict JSON
            LOG.error("conn %d: unencodable reply %r: %s", conn.cid, reply.get("id"), err)
            conn.wbuf += P.frame(P.error_reply(reply.get("id"), P.INTERNAL, "unencodable reply"))
        self._flush(conn)

    def _flush(self, conn: _Conn) -> None:
        try:
            sent = conn.sock.send(conn.wbuf) if conn.wbuf else 0
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as err:
            self._drop(conn, f"send failed: {err}")
            return
        del conn.wbuf[:sent]
        if len(conn.wbuf) > MAX_PENDING_OUT:
            self._drop(conn, "does not read its replies")
            return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.wbuf else 0)
        self.sel.modify(conn.sock, events, conn)
        if conn.closing and not conn.wbuf:
            self._drop(conn, "oversized frame")

    def _drop(self, conn: _Conn, why: str) -> None:
        if self.conns.pop(conn.cid, None) is None:
            return
        with contextlib.suppress(KeyError, ValueError, OSError):
            self.sel.unregister(conn.sock)
        conn.sock.close()
        LOG.info("conn %d closed: %s", conn.cid, why)
        r = self.robot
        if r is not None and r.owner == conn.cid and not r.drive.stopped and not self._closing:
            self._stop(f"owner connection lost ({why})", "connection")

    def _check_idle(self, now: float) -> None:
        for conn in list(self.conns.values()):
            if conn.rbuf and now - conn.last_activity > self.idle_timeout:
                self.stats["truncated"] += 1
                LOG.warning("conn %d: partial frame idle for %.1f s", conn.cid, self.idle_timeout)
                self._drop(conn, "idle inside a frame")

    # -- the watchdog ---------------------------------------------------------------------

    def _check_watchdog(self, now: float) -> None:
        r = self.robot
        if r is None or not r.armed or r.drive.stopped:
            return
        if now >= r.last_command + r.watchdog - self._guard(r):
            self._stop(f"watchdog: no valid command for {r.watchdog * 1e3:.1f} ms", "watchdog")

    def _stop(self, reason: str, cause: str) -> None:
        r = self.robot
        if r is None:
            return
        now = time.monotonic()
        r.drive.halt(reason)
        r.armed = False
        latency = now - r.last_command if math.isfinite(r.last_command) else None
        self.last_stop = {
            "reason": reason,
            "cause": cause,
            "latency_s": latency,
            "watchdog_s": r.watchdog,
            "dt_s": r.dt,
        }
        self.stats[f"stop_{cause}"] += 1
        lat = "-" if latency is None else f"{latency * 1e3:.2f} ms"
        LOG.warning("robot stopped (%s): %s; %s after the last valid command", cause, reason, lat)

    # -- messages -------------------------------------------------------------------------

    def handle(self, cid: int, payload: bytes) -> dict[str, Any]:
        """The reply to one frame's payload from connection ``cid``; never raises."""
        self.stats["received"] += 1
        rid: int | None = None
        try:
            msg = P.decode(payload)
            rid = P.request_id(msg)
            reply = self._dispatch(cid, P.parse_request(msg))
        except P.ProtocolError as err:
            return self._rejected(cid, rid, err.code, err.detail, payload)
        except QpucmError as err:  # the robot refused an init (unknown name, bad pose...)
            return self._rejected(cid, rid, P.INVALID, str(err), payload)
        except Exception as err:  # noqa: BLE001 - the server must answer and keep serving
            LOG.exception("conn %d: internal error on %r", cid, payload[:80])
            self.stats[P.INTERNAL] += 1
            return P.error_reply(rid, P.INTERNAL, f"{type(err).__name__}: {err}")
        self.stats["ok" if reply.get("ok") else str(reply["error"]["code"])] += 1
        return reply

    def _rejected(
        self, cid: int, rid: int | None, code: str, message: str, payload: bytes
    ) -> dict[str, Any]:
        self.stats[code] += 1
        LOG.warning(
            "conn %d: rejected (%s) %s | %s", cid, code, _ascii(message), _ascii(repr(payload[:60]))
        )
        return P.error_reply(rid, code, message)

    def _reject(self, conn: _Conn, rid: int | None, err: P.ProtocolError) -> None:
        self.stats["received"] += 1
        self._send(conn, self._rejected(conn.cid, rid, err.code, err.detail, b""))

    def _dispatch(self, cid: int, req: P.Request) -> dict[str, Any]:
        if req.op == "ping":
            return P.ok_reply(req.id, server="qpucm", protocol=P.VERSION, qpucm=__version__)
        if req.op == "stats":
            return P.ok_reply(req.id, stats=dict(self.stats), last_stop=self.last_stop)
        if req.op == "state":
            return P.ok_reply(req.id, **self._state())
        if req.op == "init" and isinstance(req.body, P.Init):
            return self._init(cid, req.id, req.body)
        if req.op == "command" and isinstance(req.body, P.Command):
            return self._command(cid, req.id, req.body)
        if req.op == "halt" and isinstance(req.body, str):
            return self._halt(req.id, req.body)
        raise LinkError(f"no handler for op {req.op!r}")  # pragma: no cover

    def _state(self) -> dict[str, Any]:
        r = self.robot
        if r is None:
            return {"initialised": False}
        d = r.drive
        return {
            "initialised": True,
            "robot": d.robot.name,
            "q": d.q.tolist(),
            "stopped": d.stopped,
            "reason": d.reason,
            "armed": r.armed,
            "owner_connected": r.owner in self.conns,
            "last_stop": self.last_stop,
        }

    def _init(self, cid: int, rid: int, init: P.Init) -> dict[str, Any]:
        r = self.robot
        if r is not None and r.owner != cid and r.owner in self.conns and not r.drive.stopped:
            return P.error_reply(rid, P.BUSY, f"connection {r.owner} drives the robot")
        drive = build_drive(init)
        self.robot = _Robot(drive, cid, init.dt, init.watchdog)
        self.last_stop = None
        LOG.info(
            "conn %d: init %s, Te %.4g s, watchdog %.4g s, policy %s",
            cid,
            init.robot,
            init.dt,
            init.watchdog,
            init.policy,
        )
        return P.ok_reply(
            rid,
            robot=drive.robot.name,
            nq=drive.robot.nq,
            nv=drive.robot.nv,
            q=drive.q.tolist(),
            limits=limits_wire(drive.robot),
            watchdog_s=init.watchdog,
        )

    def _command(self, cid: int, rid: int, cmd: P.Command) -> dict[str, Any]:
        r = self.robot
        if r is None:
            return P.error_reply(rid, P.NOT_READY, "send init first")
        if r.owner != cid:
            return P.error_reply(rid, P.NOT_OWNER, f"connection {r.owner} drives the robot")
        d = r.drive
        if d.stopped:
            return P.error_reply(rid, P.STOPPED, d.reason or "stopped")
        check_command(cmd, d.robot)
        r.last_command = time.monotonic()
        try:
            ds = d.command(cmd.qdot, cmd.dt, cmd.step)
        except QpucmError as err:  # the model refused the step (e.g. singular pose)
            ds = d.halt(f"robot model: {err}")
        if not np.all(np.isfinite(d.q)):  # pragma: no cover - a model bug
            ds = d.halt("non-finite configuration after the step")
        if ds.stopped:
            self._stop(ds.reason, "limit")
        else:
            r.armed = True
        return P.ok_reply(
            rid,
            q=ds.q.tolist(),
            qdot=np.asarray(ds.qdot, float).tolist(),
            events=[ev.__dict__ for ev in ds.events],
            stopped=ds.stopped,
            reason=ds.reason,
        )

    def _halt(self, rid: int, reason: str) -> dict[str, Any]:
        r = self.robot
        if r is None:
            return P.error_reply(rid, P.NOT_READY, "send init first")
        if not r.drive.stopped:
            self._stop(reason, "halt")
        return P.ok_reply(rid, q=r.drive.q.tolist(), stopped=True, reason=r.drive.reason)


def _ascii(text: str) -> str:
    return text.encode("ascii", "backslashreplace").decode("ascii")
