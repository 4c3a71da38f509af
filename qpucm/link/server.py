"""The robot server: a simulated robot and its :class:`~qpucm.robots.base.Drive` behind a link.

One :class:`RobotServer` serves one robot over the link protocol
(:mod:`qpucm.link.protocol`, docs/link-protocol.md) on a ZeroMQ ROUTER socket
(:mod:`qpucm.link.transport`). It is one thread: one poll loop serves the messages, the key
check, the connection events and the watchdog, so they share no lock.

Safety, on the robot side:

* **keys**: with :class:`~qpucm.link.keys.ServerKeys`, only a client whose CURVE public key
  is listed connects at all; any other is refused during the handshake, with one log line
  naming the reason. Without keys (``insecure=True``) any process on the machine may drive
  the robot, and the server says so in its log;
* **limits on every command**: an ``init`` and a command are checked against the robot
  (:mod:`qpucm.link.limits`), then each command goes through the drive, which saturates or
  stops at the strokes and speeds (the ``init`` message's policy);
* **the watchdog**: once the robot has been commanded, it is stopped when no *valid*
  command arrives for ``watchdog_s`` (default ``2 * Te``) after the last one was executed;
  the stop lands no later than ``watchdog_s`` after the last valid command (it fires
  :data:`WATCHDOG_GUARD_FRACTION` of the timeout early to absorb scheduling delays).
  Invalid messages do not feed it. A ``release`` from the owner ends a run cleanly: the
  robot stops and the watchdog is off;
* **the owner**: the connection that sent ``init`` owns the robot; only it may command or
  release it, and the robot stops as soon as that connection closes (a killed controller).
  Any connection may ``halt`` (an emergency stop): ZeroMQ queues every connection apart and
  the loop serves them in turn, so no connection, idle or busy, can hold up a ``halt``. A
  stopped robot stays stopped until a new ``init``;
* **never crashes**: every request gets one reply (an error code for a bad one), every
  rejection is logged, a bug in a handler is logged with its traceback and answered
  ``internal``. ZeroMQ bounds the rest: messages of at most ``MAX_FRAME`` bytes,
  handshakes within :data:`~qpucm.link.transport.HANDSHAKE_S`, heartbeats.

It binds to 127.0.0.1 by default. :class:`~qpucm.link.process.ServerProcess` runs one in a
child process (re-exported here, like :func:`~qpucm.link.limits.build_drive`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
import zmq

from qpucm.exceptions import ConfigError, LinkError, QpucmError
from qpucm.link import binary as B
from qpucm.link import protocol as P
from qpucm.link import transport as T
from qpucm.link.keys import ServerKeys
from qpucm.link.limits import build_drive, check_command, limits_wire
from qpucm.link.process import ServerProcess
from qpucm.robots import Drive
from qpucm.version import __version__

__all__ = [
    "LOOPBACK",
    "MESSAGES_PER_TURN",
    "RELEASE_GRACE_S",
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
#: A watchdog stop is warned this long (s) after it, unless the owner's next message is a
#: ``release``: a run whose bookkeeping outlasted the watchdog (the simulator's last step,
#: then its record: 40-90 ms) ended; it did not go silent. The stop itself is not delayed.
RELEASE_GRACE_S = 1.0
#: Requests served in one turn of the loop before the watchdog and the events are checked.
MESSAGES_PER_TURN = 256


@dataclass
class _Peer:
    """One client connection: ``cid`` numbers it in the log and the owner rule, ``rid`` is its
    ZeroMQ routing id, ``fd`` the server's socket descriptor (which the connection events
    name), ``name`` its key's name in the allowed clients ("" without keys)."""

    cid: int
    rid: bytes
    fd: int
    name: str


@dataclass
class _Notice:
    """A watchdog stop not yet warned: the owner ``owner`` may still release the robot
    (the end of its run) until ``due`` (time.monotonic(), s); ``text`` is the warning."""

    owner: int
    due: float
    text: str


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
    """Serve one simulated robot over ZeroMQ (see the module docstring).

    Args:
        host: address to bind; 127.0.0.1 by default (loopback only).
        port: TCP port; 0 picks a free one (read :attr:`port` / :attr:`url`).
        keys: the server's key pair and the allowed clients' public keys.
        insecure: serve without keys (any local process may drive the robot); only on
            loopback.

    Raises:
        ConfigError: (``keys``) neither keys nor ``insecure``; ``insecure`` off loopback.
    """

    def __init__(
        self,
        host: str = LOOPBACK,
        port: int = 0,
        keys: ServerKeys | None = None,
        insecure: bool = False,
    ) -> None:
        if keys is None and not insecure:
            raise ConfigError("keys", "a robot server needs its key pair and the allowed clients")
        if keys is None and host not in (LOOPBACK, "localhost"):
            raise ConfigError("host", f"a server without keys binds 127.0.0.1 only, not {host}")
        self.ctx: zmq.Context[Any] = zmq.Context(io_threads=1)
        self.check = None if keys is None else T.KeyCheck(self.ctx, keys.allowed, LOG)
        self.sock, self.port = T.server_socket(self.ctx, host, port, keys)
        self.host = host
        self.monitor = T.watch(self.sock)
        self._wake_r, self._wake_w = socket.socketpair()
        for s in (self._wake_r, self._wake_w):
            s.setblocking(False)
        self.poller = zmq.Poller()
        for item in (self.sock, self.monitor, self._wake_r.fileno()):
            self.poller.register(item, zmq.POLLIN)
        if self.check is not None:
            self.poller.register(self.check.sock, zmq.POLLIN)
        self._parent_fd: int | None = None
        self.conns: dict[int, _Peer] = {}
        self._by_rid: dict[bytes, int] = {}
        self._by_fd: dict[int, int] = {}
        self._next_cid = 1
        self.robot: _Robot | None = None
        self.stats: Counter[str] = Counter()
        self.last_stop: dict[str, Any] | None = None
        self._notice: _Notice | None = None
        self._closing = False
        self._closed = False
        if keys is None:
            LOG.warning(
                "serving without keys: any process on this machine may halt, init and "
                "drive the robot"
            )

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
        ready = dict(self.poller.poll(max(0, round(timeout * 1e3))))
        if self._wake_r.fileno() in ready:
            with contextlib.suppress(OSError):
                self._wake_r.recv(4096)
        if self.check is not None:
            self.check.serve_pending()
        # Events before messages: a connection's close is seen before a newer connection
        # that reuses its descriptor sends anything (the owner rule relies on it).
        self._connection_events()
        if self.sock in ready:
            self._serve_requests()
        if self._parent_fd is not None and self._parent_fd in ready:
            self._parent_readable(self._parent_fd)
        self._check_watchdog(time.monotonic())

    def exit_with_parent(self, fd: int) -> None:
        """Shut down when ``fd`` (the read end of a pipe the parent holds) reaches EOF:
        a server started by a process that dies does not outlive it."""
        os.set_blocking(fd, False)
        self._parent_fd = fd
        self.poller.register(fd, zmq.POLLIN)

    def _parent_readable(self, fd: int) -> None:
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            LOG.warning("parent process gone: shutting down")
            self.poller.unregister(fd)
            self._parent_fd = None
            self.shutdown()

    def shutdown(self) -> None:
        """Ask the loop to stop (safe from a signal handler or another thread)."""
        self._closing = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def close(self) -> None:
        """Stop the robot and close every socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._warn_watchdog()
        if self.robot is not None and not self.robot.drive.stopped:
            self._stop("server shutting down", "shutdown")
        self.conns.clear()
        with contextlib.suppress(zmq.ZMQError):
            self.sock.disable_monitor()
        for s in (self.monitor, self.sock):
            s.close(0)
        if self.check is not None:
            self.check.close()
        self.ctx.term()
        for w in (self._wake_r, self._wake_w):
            w.close()

    def next_timeout(self) -> float:
        """How long (s) the loop may wait: until the watchdog's deadline or a pending
        warning's, at most 0.5 s."""
        deadlines = [time.monotonic() + 0.5]
        r = self.robot
        if r is not None and r.armed:
            deadlines.append(r.last_command + r.watchdog - self._guard(r))
        if self._notice is not None:
            deadlines.append(self._notice.due)
        return max(0.0, min(deadlines) - time.monotonic())

    @staticmethod
    def _guard(r: _Robot) -> float:
        return WATCHDOG_GUARD_FRACTION * r.watchdog

    # -- connections ----------------------------------------------------------------------

    def _connection_events(self) -> None:
        while (event := T.next_event(self.monitor)) is not None:
            kind = event["event"]
            if kind == zmq.EVENT_ACCEPTED:
                self.stats["connections"] += 1
            elif kind == zmq.EVENT_DISCONNECTED:
                self.stats["disconnects"] += 1
                cid = self._by_fd.pop(int(event["value"]), None)
                if cid is not None:
                    self._drop(cid, "disconnected")
            elif (why := T.refusal(event)) is not None:
                self._refused(event, why)

    def _refused(self, event: dict[str, Any], why: str) -> None:
        """One WARNING line per failed handshake.

        A peer that hangs up mid-handshake is logged as a warning too: a client without
        CURVE keys reads the server's greeting, sees the mismatch and hangs up, and in a
        race of the two ends' ZeroMQ I/O threads the server's engine may fail on writing to
        it (EPIPE) before it reads that client's mechanism (measured here: 78 of 200 keyless
        clients). The server cannot tell that client from any other that hung up, so the
        line says both."""
        if T.hung_up(event):
            self.stats["hung_up"] += 1
            LOG.warning("a connection ended during its handshake: %s%s", why, T.HUNG_UP_HINT)
            return
        self.stats["refused"] += 1
        if event["event"] == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
            LOG.info("handshake ended: %s", why)  # the key check logged the key
        else:
            LOG.warning("refused a connection: %s", why)

    def _serve_requests(self) -> None:
        for _ in range(MESSAGES_PER_TURN):
            if not T.readable(self.sock):
                return
            frames = self.sock.recv_multipart(zmq.NOBLOCK, copy=False)
            self._connection_events()  # a close before this message must be seen first
            peer = self._peer(frames[0].bytes, frames[1])
            reply: dict[str, Any] | bytes
            if len(frames) != 2:
                self.stats["received"] += 1
                reply = self._rejected(
                    peer.cid,
                    None,
                    P.MALFORMED,
                    f"a request is one frame, got {len(frames) - 1}",
                    b"",
                )
            else:
                reply = self.handle(peer.cid, frames[1].bytes)
            self._send(peer, reply)

    def _peer(self, rid: bytes, first: zmq.Frame) -> _Peer:
        """The connection a message came from (a new one on its first message)."""
        cid = self._by_rid.get(rid)
        if cid is not None and cid in self.conns:
            return self.conns[cid]
        fd = int(first.get(zmq.SRCFD))
        stale = self._by_fd.get(fd)
        if stale is not None:  # its close event was missed: it is gone (never seen so far)
            self._drop(stale, "its descriptor was reused")
        peer = _Peer(self._next_cid, rid, fd, _user_id(first))
        self._next_cid += 1
        self.conns[peer.cid] = peer
        self._by_rid[rid] = peer.cid
        self._by_fd[fd] = peer.cid
        LOG.info("conn %d: %s", peer.cid, peer.name or "(no key)")
        return peer

    def _send(self, peer: _Peer, reply: dict[str, Any] | bytes) -> None:
        payload = reply if isinstance(reply, bytes) else self._encoded(peer, reply)
        try:
            self.sock.send_multipart([peer.rid, payload], zmq.NOBLOCK)
        except zmq.Again:  # its queue is full: it does not read its replies
            self.stats["replies_dropped"] += 1
            LOG.warning("conn %d: does not read its replies; reply dropped", peer.cid)
        except zmq.ZMQError as err:  # EHOSTUNREACH: gone since its request
            self._drop(peer.cid, f"gone before its reply ({err})")

    @staticmethod
    def _encoded(peer: _Peer, reply: dict[str, Any]) -> bytes:
        try:
            return P.encode(reply)
        except (ValueError, P.ProtocolError) as err:  # a bug: a reply that is not strict JSON
            LOG.error("conn %d: unencodable reply %r: %s", peer.cid, reply.get("id"), err)
            return P.encode(P.error_reply(reply.get("id"), P.INTERNAL, "unencodable reply"))

    def _drop(self, cid: int, why: str) -> None:
        peer = self.conns.pop(cid, None)
        if peer is None:
            return
        self._by_rid.pop(peer.rid, None)
        if self._by_fd.get(peer.fd) == cid:
            del self._by_fd[peer.fd]
        LOG.info("conn %d closed: %s", cid, why)
        self._owner_spoke(cid)
        r = self.robot
        if r is not None and r.owner == cid and not r.drive.stopped and not self._closing:
            self._stop(f"owner connection lost ({why})", "connection")

    # -- the watchdog ---------------------------------------------------------------------

    def _check_watchdog(self, now: float) -> None:
        if self._notice is not None and now >= self._notice.due:
            self._warn_watchdog()
        r = self.robot
        if r is None or not r.armed or r.drive.stopped:
            return
        if now >= r.last_command + r.watchdog - self._guard(r):
            text = self._stop(
                f"watchdog: no valid command for {r.watchdog * 1e3:.1f} ms",
                "watchdog",
                logging.INFO,
            )
            self._notice = _Notice(r.owner, now + RELEASE_GRACE_S, text)

    def _warn_watchdog(self) -> None:
        """The watchdog stop was not the end of a run: say so (a WARNING)."""
        if self._notice is not None:
            LOG.warning("%s", self._notice.text)
            self._notice = None

    def _owner_spoke(self, cid: int) -> None:
        """Any message but ``release`` from the owner after a watchdog stop shows that the
        run was not over: the stop is warned at once."""
        if self._notice is not None and self._notice.owner == cid:
            self._warn_watchdog()

    def _stop(self, reason: str, cause: str, level: int = logging.WARNING) -> str:
        """Stop the robot; log it at ``level``; returns the log line."""
        r = self.robot
        if r is None:
            return ""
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
        text = f"robot stopped ({cause}): {reason}; {lat} after the last valid command"
        LOG.log(level, "%s", text)
        return text

    # -- messages -------------------------------------------------------------------------

    def handle(self, cid: int, payload: bytes) -> dict[str, Any] | bytes:
        """The reply to one request (a message's bytes) from connection ``cid``; never
        raises. A binary command (:mod:`qpucm.link.binary`) gets a binary reply when it
        ran without an event or a stop."""
        self.stats["received"] += 1
        rid: int | None = None
        binary = B.is_command(payload)
        try:
            if binary:
                rid, cmd = B.decode_command(payload)
                request = P.Request(rid, "command", cmd)
            else:
                msg = P.decode(payload)
                rid = P.request_id(msg)
                request = P.parse_request(msg)
            reply = self._dispatch(cid, request)
        except P.ProtocolError as err:
            return self._rejected(cid, rid, err.code, err.detail, payload)
        except QpucmError as err:  # the robot refused an init (unknown name, bad pose...)
            return self._rejected(cid, rid, P.INVALID, str(err), payload)
        except Exception as err:  # noqa: BLE001 - the server must answer and keep serving
            LOG.exception("conn %d: internal error on %r", cid, payload[:80])
            self.stats[P.INTERNAL] += 1
            return P.error_reply(rid, P.INTERNAL, f"{type(err).__name__}: {err}")
        self.stats["ok" if reply.get("ok") else str(reply["error"]["code"])] += 1
        fast = B.binary_reply(reply) if binary else None
        return reply if fast is None else fast

    def _rejected(
        self, cid: int, rid: int | None, code: str, message: str, payload: bytes
    ) -> dict[str, Any]:
        self.stats[code] += 1
        LOG.warning(
            "conn %d: rejected (%s) %s | %s", cid, code, _ascii(message), _ascii(repr(payload[:60]))
        )
        return P.error_reply(rid, code, message)

    def _dispatch(self, cid: int, req: P.Request) -> dict[str, Any]:
        if req.op not in ("release", "ping", "state", "stats"):
            self._owner_spoke(cid)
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
        if req.op == "release" and isinstance(req.body, str):
            return self._release(cid, req.id, req.body)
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
            binary_commands=True,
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
        try:
            ds = d.command(cmd.qdot, cmd.dt, cmd.step)
        except QpucmError as err:  # the model refused the step (e.g. singular pose)
            ds = d.halt(f"robot model: {err}")
        # The watchdog counts from the command's execution: a step of the model that takes
        # long (a first call) is not the controller's silence, and the controller cannot
        # send its next command before this reply.
        r.last_command = time.monotonic()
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

    def _release(self, cid: int, rid: int, reason: str) -> dict[str, Any]:
        """The owner's clean end of a run: the robot stops, without a warning, and waits
        for the next ``init`` (from any connection)."""
        r = self.robot
        if r is None:
            return P.error_reply(rid, P.NOT_READY, "send init first")
        if r.owner != cid:
            return P.error_reply(rid, P.NOT_OWNER, f"connection {r.owner} drives the robot")
        if self._notice is not None and self._notice.owner == cid:
            self._notice = None  # the end of its run, not a silent controller
            self.stats["released_after_watchdog"] += 1
            LOG.info("conn %d: released the robot the watchdog had stopped: %s", cid, reason)
        elif not r.drive.stopped:
            self._stop(f"released by its controller: {reason}", "release", logging.INFO)
        return P.ok_reply(rid, q=r.drive.q.tolist(), stopped=True, reason=r.drive.reason)


def _user_id(frame: zmq.Frame) -> str:
    """The key's name the key check gave the connection ("" without keys)."""
    try:
        return str(frame.get("User-Id"))
    except zmq.ZMQError:
        return ""


def _ascii(text: str) -> str:
    return text.encode("ascii", "backslashreplace").decode("ascii")
