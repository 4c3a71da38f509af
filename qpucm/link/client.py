"""The controller side of the link: a client, and :class:`RemoteDrive`, a drive over a socket.

:class:`RemoteDrive` has the interface of :class:`qpucm.robots.base.Drive` (attributes
``robot``, ``q``, ``policy``, ``stopped``, ``reason``; methods ``command(qdot, dt, step)``
and ``halt(reason)``), so ``simulate(controller, RemoteDrive(...), ...)`` drives a remote
robot. Floats cross the link as shortest round-trip JSON, so a remote run reproduces a local
one bit for bit.

A link failure never raises out of :meth:`RemoteDrive.command`: it returns a stopped
:class:`~qpucm.robots.base.DriveStep` whose reason says what happened, so the simulator ends
the run and keeps its record.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from qpucm.exceptions import CommandError, ConfigError, LinkError
from qpucm.geometry.se3 import Array, Pose
from qpucm.link import protocol as P
from qpucm.robots.base import DriveStep, LimitEvent, LimitPolicy, Robot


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


class LinkClient:
    """A blocking request/reply client of the link protocol.

    Args:
        url: ``tcp://HOST:PORT``.
        timeout: s to connect and to wait for each reply.
    """

    def __init__(self, url: str, timeout: float = 2.0) -> None:
        self.url = url
        self.timeout = timeout
        host, port = parse_url(url)
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as err:
            raise LinkError(f"cannot connect to the robot server at {url}: {err}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._next_id = 1

    def request(self, op: str, **fields: Any) -> dict[str, Any]:
        """Send one request and return its reply (``ok`` true or false).

        Raises:
            LinkError: the connection failed, timed out, or the reply is not a reply to it.
        """
        rid = self._next_id
        self._next_id += 1
        self.send_raw(P.frame({"v": P.VERSION, "id": rid, "op": op, **fields}))
        reply = self.receive()
        if reply.get("id") != rid:
            raise LinkError(f"reply {reply.get('id')!r} does not answer request {rid}")
        return reply

    def send_raw(self, data: bytes) -> None:
        """Send bytes as they are (for tests and fuzzing)."""
        try:
            self.sock.sendall(data)
        except OSError as err:
            raise LinkError(f"link to {self.url} lost while sending: {err}") from None

    def receive(self) -> dict[str, Any]:
        """Read one reply frame."""
        n = P.frame_length(self._exactly(P.HEADER.size))
        return P.decode(self._exactly(n))

    def _exactly(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            try:
                chunk = self.sock.recv(n - len(buf))
            except TimeoutError:
                raise LinkError(f"no reply from {self.url} within {self.timeout:g} s") from None
            except OSError as err:
                raise LinkError(f"link to {self.url} lost: {err}") from None
            if not chunk:
                raise LinkError(f"the robot server at {self.url} closed the connection")
            buf += chunk
        return bytes(buf)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()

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
    ) -> None:
        self.robot = robot
        self.policy = policy
        self.dt = float(dt)
        self.realtime = realtime
        self.stopped = False
        self.reason = ""
        self.client = LinkClient(url, timeout_s)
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
        try:
            reply = self.client.request("init", **init)
        except LinkError:
            self.client.close()
            raise
        if not reply.get("ok"):
            self.client.close()
            raise LinkError(f"the robot server refused init: {_error_text(reply)}")
        self.q = np.array(reply["q"], dtype=float)
        self.watchdog_s = float(reply["watchdog_s"])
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

    def close(self, reason: str = "controller finished") -> None:
        """Halt the robot (if it still runs) and close the link."""
        if not self.stopped:
            self.halt(reason)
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
