"""The controller side of the link: a client, and :class:`RemoteDrive`, a drive over the link.

:class:`RemoteDrive` has the interface of :class:`qpucm.robots.base.Drive` (attributes
``robot``, ``q``, ``policy``, ``stopped``, ``reason``; methods ``command(qdot, dt, step)``
and ``halt(reason)``), so ``simulate(controller, RemoteDrive(...), ...)`` drives a remote
robot. Floats cross the link as shortest round-trip JSON, so a remote run reproduces a local
one bit for bit: the same steps, ``q`` and inside-phase metrics, exactly (==)
(``tests/test_link.py``).

A link failure never raises out of :meth:`RemoteDrive.command`: it returns a stopped
:class:`~qpucm.robots.base.DriveStep` whose reason says what happened, so the simulator ends
the run and keeps its record.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import zmq

from qpucm.exceptions import CommandError, ConfigError, LinkError
from qpucm.geometry.se3 import Array, Pose
from qpucm.link import binary as B
from qpucm.link import protocol as P
from qpucm.link import transport as T
from qpucm.link.keys import ClientKeys
from qpucm.robots.base import DriveStep, LimitEvent, LimitPolicy, Robot

#: The environment variables ``qpucm run --link`` reads its keys from: the client's key pair
#: file and the server's public key file (``qpucm keys``).
KEY_ENV, SERVER_KEY_ENV = "QPUCM_LINK_KEY", "QPUCM_LINK_SERVER_KEY"
#: How long an ``init`` may take, s: a server's first one builds its robot and may compile
#: the model's kernels (seconds on a cold, loaded 2-core machine); the commands keep the
#: drive's own timeout.
INIT_TIMEOUT_S = 60.0


def parse_url(url: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port); ConfigError(``--link``) otherwise."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or not parts.hostname or port is None or not 0 < port < 65536:
        raise ConfigError("--link", f"expected tcp://HOST:PORT, got {url!r}")
    return parts.hostname, port


def keys_from_environment() -> ClientKeys | None:
    """The client keys named by ``QPUCM_LINK_KEY`` and ``QPUCM_LINK_SERVER_KEY``; None when
    neither is set (a client without keys, for a server run with ``--insecure-no-keys``).

    Raises:
        ConfigError: only one of them set, or a file that is not a key file.
    """
    key, server = os.environ.get(KEY_ENV), os.environ.get(SERVER_KEY_ENV)
    if not key and not server:
        return None
    if not key or not server:
        missing = KEY_ENV if not key else SERVER_KEY_ENV
        raise ConfigError(missing, f"set both {KEY_ENV} and {SERVER_KEY_ENV}, or neither")
    return ClientKeys.from_files(key, server)


_CLIENT_REFUSALS = {
    zmq.EVENT_HANDSHAKE_FAILED_AUTH: "the server refused this client's key (not in its clients)",
    zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "the handshake failed: the two ends differ in security",
    zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL: (
        "the server ended the handshake: a client without a key, or with a wrong server public key"
    ),
    zmq.EVENT_DISCONNECTED: "the server closed the connection during the handshake",
}


class LinkClient:
    """A blocking request/reply client of the link protocol (a ZeroMQ DEALER socket).

    The constructor waits for the connection and its handshake, so that a refused key or
    a missing server is a :class:`~qpucm.exceptions.LinkError` here, not a silent wait.

    Args:
        url: ``tcp://HOST:PORT``.
        timeout: s to connect and to wait for each reply.
        keys: the client's key pair and the server's public key; None for a server
            without keys.
    """

    def __init__(self, url: str, timeout: float = 2.0, keys: ClientKeys | None = None) -> None:
        self.url = url
        self.timeout = timeout
        host, port = parse_url(url)
        self.sock = T.client_socket(zmq.Context.instance(), keys)
        self._poller = zmq.Poller()  # one for every reply: Socket.poll() makes one per call
        self._poller.register(self.sock, zmq.POLLIN)
        self._next_id = 1
        try:
            self._connect(f"tcp://{host}:{port}", keys is not None)
        except BaseException:
            self.close()
            raise

    def _connect(self, endpoint: str, keyed: bool) -> None:
        monitor = T.watch(self.sock)
        try:
            self.sock.connect(endpoint)
            why = self._handshake(monitor)
        finally:
            self.sock.disable_monitor()
            monitor.close(0)
        if why:
            refused = why.startswith(("the server", "the handshake"))
            hint = f" (this client has no key: set {KEY_ENV} and {SERVER_KEY_ENV})"
            hint = hint if refused and not keyed else ""
            raise LinkError(f"cannot connect to the robot server at {self.url}: {why}{hint}")

    def _handshake(self, monitor: zmq.Socket[Any]) -> str:
        """The empty string once the handshake succeeded, else why it did not."""
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            if not monitor.poll(max(1, round(left * 1e3))):
                break
            event = T.next_event(monitor)
            if event is None:
                continue
            kind = event["event"]
            if kind == zmq.EVENT_HANDSHAKE_SUCCEEDED:
                return ""
            if kind == zmq.EVENT_CONNECT_RETRIED:
                return "connection refused (no server listens there)"
            why = _CLIENT_REFUSALS.get(kind)
            if why is not None:
                return why
        return f"no handshake within {self.timeout:g} s"

    def request(self, op: str, timeout: float | None = None, **fields: Any) -> dict[str, Any]:
        """Send one request and return its reply (``ok`` true or false), waiting up to
        ``timeout`` s (default the client's).

        Raises:
            LinkError: the connection failed, timed out, or the reply is not a reply to it.
        """
        rid = self._next_id
        self._next_id += 1
        self.send_raw(P.encode({"v": P.VERSION, "id": rid, "op": op, **fields}))
        reply = self.receive(timeout)
        if reply.get("id") != rid:
            raise LinkError(f"reply {reply.get('id')!r} does not answer request {rid}")
        return reply

    def command(self, qdot: Array, dt: float, step: int) -> dict[str, Any]:
        """A ``command`` in binary (:mod:`qpucm.link.binary`); its reply as
        :meth:`request` returns it."""
        rid = self._next_id
        self._next_id += 1
        self.send_raw(B.encode_command(rid, qdot, dt, step))
        reply = self.receive()
        if reply.get("id") != rid:
            raise LinkError(f"reply {reply.get('id')!r} does not answer request {rid}")
        return reply

    def send_raw(self, *frames: bytes) -> None:
        """Send one message of these frames as they are (for tests and fuzzing)."""
        try:
            self.sock.send_multipart(list(frames), zmq.NOBLOCK)
        except zmq.ZMQError as err:  # Again: no connection (IMMEDIATE) or a full queue
            raise LinkError(f"link to {self.url} lost while sending: {err}") from None

    def receive(self, timeout: float | None = None) -> dict[str, Any]:
        """Read one reply (waiting up to ``timeout`` s, default the client's)."""
        wait = self.timeout if timeout is None else timeout
        try:
            if not T.readable(self.sock) and not self._poller.poll(max(1, round(wait * 1e3))):
                raise LinkError(f"no reply from {self.url} within {wait:g} s")
            frames = self.sock.recv_multipart(zmq.NOBLOCK)
        except zmq.ZMQError as err:
            raise LinkError(f"link to {self.url} lost: {err}") from None
        if len(frames) != 1:
            raise LinkError(f"a reply of {len(frames)} frames from {self.url}")
        frame = frames[0]
        return B.decode_reply(frame) if B.is_reply(frame) else P.decode(frame)

    def close(self) -> None:
        self.sock.close(0)

    def __enter__(self) -> LinkClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RemoteDrive:
    """A :class:`~qpucm.robots.base.Drive` whose robot runs in a robot server.

    Args:
        url: ``tcp://127.0.0.1:PORT`` of a ``qpucm serve``.
        robot: the local kinematic model (same name as the remote one, already placed at
            ``home_pose``); the controller and the simulator use it for ``forward`` and
            ``jacobian``.
        q0: initial configuration (nq,).
        home_pose: the pose (world <- R_e) the server's robot is placed at, or None.
        dt: the control period Te, s (the server's watchdog defaults to ``2 * dt``).
        policy: ``saturate`` or ``stop``, enforced by the server.
        watchdog_s: the server's watchdog timeout, s (default ``2 * dt``).
        timeout_s: s to wait for each reply before the link counts as lost.
        realtime: send command k no earlier than ``k * dt`` after the first (wall clock),
            as a real controller would; otherwise lockstep, as fast as the link goes.
        keys: the client's key pair and the server's public key (None: a server without
            keys).

    Raises:
        LinkError: cannot connect, or the server refused the init (its message says why).
    """

    def __init__(
        self,
        url: str,
        robot: Robot,
        q0: Array,
        home_pose: Pose | None,
        dt: float,
        policy: LimitPolicy = "saturate",
        watchdog_s: float | None = None,
        timeout_s: float = 2.0,
        realtime: bool = False,
        keys: ClientKeys | None = None,
    ) -> None:
        self.robot = robot
        self.policy = policy
        self.dt = float(dt)
        self.realtime = realtime
        self.stopped = False
        self.reason = ""
        self.client = LinkClient(url, timeout_s, keys)
        init: dict[str, Any] = {
            "robot": robot.name,
            "q0": np.asarray(q0, float).tolist(),
            "dt": self.dt,
            "policy": policy,
        }
        if home_pose is not None:
            init["home_pose"] = P.pose_to_wire(home_pose)
        if watchdog_s is not None:
            init["watchdog_s"] = float(watchdog_s)
        try:  # the server's first init may compile its robot's kernels: seconds, cold
            reply = self.client.request("init", max(timeout_s, INIT_TIMEOUT_S), **init)
        except LinkError:
            self.client.close()
            raise
        if not reply.get("ok"):
            self.client.close()
            raise LinkError(f"the robot server refused init: {_error_text(reply)}")
        self.q = np.array(reply["q"], dtype=float)
        self.watchdog_s = float(reply["watchdog_s"])
        #: the server takes binary commands (qpucm.link.binary): the 1 kHz loop's path
        self.binary = reply.get("binary_commands") is True
        if (reply["nq"], reply["nv"]) != (robot.nq, robot.nv):
            self.client.close()
            raise LinkError(
                f"remote robot has nq, nv = {reply['nq']}, {reply['nv']}; the "
                f"local model {robot.nq}, {robot.nv}"
            )
        self._t0 = math.nan
        self._n = 0

    def command(self, qdot: Array, dt: float, step: int = -1) -> DriveStep:
        """Apply ``qdot`` (nv,) for ``dt`` s on the remote robot; returns what it did."""
        qdot = np.asarray(qdot, dtype=float)
        if self.stopped:
            return self._still()
        if qdot.shape != (self.robot.nv,):  # a programming error: raise, as Drive does
            raise CommandError(
                f"RemoteDrive.command: qdot must have shape ({self.robot.nv},), got shape "
                f"{qdot.shape}",
                (self.robot.nv,),
                qdot.shape,
            )
        if not np.all(np.isfinite(qdot)):
            return self.halt("invalid command: qdot not finite")
        self._pace()
        try:
            if self.binary:
                reply = self.client.command(qdot, float(dt), max(-1, int(step)))
            else:
                reply = self.client.request(
                    "command", qdot=qdot.tolist(), dt=float(dt), step=max(-1, int(step))
                )
        except (LinkError, ValueError) as err:
            return self._lost(f"link lost: {err}")
        if not reply.get("ok"):
            if reply.get("error", {}).get("code") == P.STOPPED:
                return self._latch(f"robot server: {reply['error'].get('message', '')}")
            return self.halt(f"robot server rejected the command: {_error_text(reply)}")
        self.q = np.array(reply["q"], dtype=float)
        events = [LimitEvent(**e) for e in reply["events"]]
        if reply["stopped"]:
            self.stopped, self.reason = True, str(reply["reason"])
        return DriveStep(
            self.q.copy(),
            np.array(reply["qdot"], float),
            events,
            bool(reply["stopped"]),
            str(reply["reason"]),
        )

    def halt(self, reason: str) -> DriveStep:
        """Stop the remote robot (zero velocity from now on) and remember why."""
        try:
            reply = self.client.request("halt", reason=reason[:200])
            if reply.get("ok"):
                self.q = np.array(reply["q"], dtype=float)
        except LinkError:
            pass  # the server's watchdog or its owner check stops the robot
        return self._latch(reason)

    def state(self) -> dict[str, Any]:
        """The server's ``state`` reply (q, stopped, reason, last_stop)."""
        return self.client.request("state")

    def release(self, reason: str = "run finished") -> None:
        """End the run cleanly: the server stops the robot without a watchdog trip or a
        warning (the ``release`` message). A failed release leaves the watchdog to stop it."""
        if self.stopped:
            return
        try:
            reply = self.client.request("release", reason=reason[:200])
            if reply.get("ok"):
                self.q = np.array(reply["q"], dtype=float)
        except LinkError:
            pass  # the server's watchdog or its owner check stops the robot
        self._latch(reason)

    def close(self, reason: str = "controller finished") -> None:
        """Release the robot (if it still runs) and close the link."""
        self.release(reason)
        self.client.close()

    def __enter__(self) -> RemoteDrive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _pace(self) -> None:
        if not self.realtime:
            return
        now = time.monotonic()
        if math.isnan(self._t0):
            self._t0 = now
        wait = self._t0 + self._n * self.dt - now
        if wait > 0:
            time.sleep(wait)
        self._n += 1

    def _latch(self, reason: str) -> DriveStep:
        self.stopped, self.reason = True, reason
        return self._still()

    def _lost(self, reason: str) -> DriveStep:
        self.client.close()
        return self._latch(reason)

    def _still(self) -> DriveStep:
        return DriveStep(self.q.copy(), np.zeros(self.robot.nv), [], True, self.reason)


def _error_text(reply: dict[str, Any]) -> str:
    err = reply.get("error") or {}
    return f"{err.get('code', '?')}: {err.get('message', '')}"
