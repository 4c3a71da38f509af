"""The TCP side of the GCS emulator: :class:`GCSServer` serves one
:class:`~qpucm.gcs.emulator.EmulatedController` to a few clients on 127.0.0.1.

Bounded in every way a client could make it grow: at most ``max_connections`` clients (a
further one is closed at once and logged), lines of at most ``max_line`` bytes (a longer one
is dropped and sets error 3), and a connection that sends nothing for ``idle_timeout_s`` is
closed. Commands from all clients run one at a time, under one lock, on the one controller
(a real controller has one error register too).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading

from qpucm.gcs import errors as E
from qpucm.gcs.emulator import EmulatedController

LOOPBACK = "127.0.0.1"
#: The longest command line accepted, bytes (without its LF).
MAX_LINE = 1024
#: s between two looks at the stop flag while waiting for a connection.
ACCEPT_POLL_S = 0.1
#: GCS speaks this code page (PIPython's too).
CODEPAGE = "cp1252"
LF, CR, TAB = 0x0A, 0x0D, 0x09

log = logging.getLogger("qpucm.gcs.server")


class CommandSplitter:
    """Bytes from a client -> GCS commands: LF-terminated lines, and the single-byte
    commands (``#5``, ``#7``, ``#24``: a control character on its own, without LF).

    A line longer than ``max_line`` bytes comes out as None (its bytes are not kept)."""

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.max_line = max_line
        self._buf = bytearray()
        self._too_long = False

    def feed(self, data: bytes) -> list[str | None]:
        out: list[str | None] = []
        for b in data:
            if b == LF:
                out.append(None if self._too_long else self._buf.decode(CODEPAGE, "replace"))
                self._buf.clear()
                self._too_long = False
            elif b < 0x20 and b not in (CR, TAB):
                out.append(chr(b))
            elif len(self._buf) < self.max_line:
                self._buf.append(b)
            else:
                self._too_long = True
        return out


class GCSServer:
    """A GCS emulator listening on ``host:port`` (port 0: any free one; see :attr:`port`).

    Args:
        host: address to bind; 127.0.0.1 unless you mean other machines to reach it.
        port: TCP port (PI's controllers use 50000).
        controller: the emulated controller (default: a new one, in real time).
        max_connections: clients served at once.
        max_line: longest command, bytes.
        idle_timeout_s: a client silent this long is disconnected, s.

    Raises:
        OSError: the address cannot be bound.
    """

    def __init__(
        self,
        host: str = LOOPBACK,
        port: int = 0,
        controller: EmulatedController | None = None,
        *,
        max_connections: int = 4,
        max_line: int = MAX_LINE,
        idle_timeout_s: float = 60.0,
    ) -> None:
        self.controller = controller if controller is not None else EmulatedController()
        self.max_connections, self.max_line = max_connections, max_line
        self.idle_timeout_s = idle_timeout_s
        self._sock = socket.create_server((host, port))
        self._sock.settimeout(ACCEPT_POLL_S)
        self.host, self.port = self._sock.getsockname()[:2]
        self._lock = threading.Lock()  # the controller and the set of connections
        self._conns: set[socket.socket] = set()
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def start(self) -> GCSServer:
        """Serve in a background thread; returns self."""
        t = threading.Thread(target=self.serve_forever, name="gcs-accept", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def serve_forever(self) -> None:
        """Accept clients until :meth:`close`."""
        while not self._stop.is_set():
            try:
                conn, peer = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                break  # the listening socket was closed
            self._admit(conn, peer)

    def _admit(self, conn: socket.socket, peer: tuple) -> None:
        with self._lock:
            full = len(self._conns) >= self.max_connections
            if not full:
                self._conns.add(conn)
        if full:
            log.warning("refused %s: already %d connections", peer, self.max_connections)
            _close(conn)
            return
        log.info("client %s connected", peer)
        t = threading.Thread(target=self._serve, args=(conn, peer), daemon=True)
        self._threads.append(t)
        t.start()

    def _serve(self, conn: socket.socket, peer: tuple) -> None:
        conn.settimeout(self.idle_timeout_s)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        splitter = CommandSplitter(self.max_line)
        try:
            while not self._stop.is_set():
                data = conn.recv(4096)
                if not data:
                    break
                for command in splitter.feed(data):
                    reply = self._execute(command)
                    if reply:
                        conn.sendall(reply.encode(CODEPAGE, "replace"))
        except TimeoutError:
            log.info("client %s idle for %g s: disconnected", peer, self.idle_timeout_s)
        except OSError as err:
            log.info("client %s: %s", peer, err)
        finally:
            with self._lock:
                self._conns.discard(conn)
            _close(conn)

    def _execute(self, command: str | None) -> str | None:
        with self._lock:
            if command is None:
                self.controller.error = E.COMMAND_TOO_LONG
                return None
            return self.controller.execute(command)

    def close(self) -> None:
        """Stop accepting, disconnect every client, wait for the threads (bounded)."""
        self._stop.set()
        _close(self._sock)
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            _close(conn)
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)

    def __enter__(self) -> GCSServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _close(sock: socket.socket) -> None:
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        sock.close()
