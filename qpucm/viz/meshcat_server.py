"""A meshcat server that listens on the loopback interface only.

meshcat's own server binds its ZeroMQ port to 127.0.0.1 but its web port to every interface
(``Application.listen(port)`` with no address), which would show the robot to the whole
network. This one binds both to 127.0.0.1 and otherwise is meshcat's
(:class:`meshcat.servers.zmqserver.ZMQWebSocketBridge`): same ports (ZeroMQ from 6000, web
from 7000, the next free one), same protocol, so ``meshcat.Visualizer(zmq_url=...)`` talks
to it unchanged.

``python -m qpucm.viz.meshcat_server`` prints ``zmq_url=...`` and ``web_url=...`` on stdout, as
meshcat's server does, and serves until it is terminated.
"""

from __future__ import annotations

import atexit
import os
import subprocess
import sys
import threading
from typing import Any

from qpucm.exceptions import QpucmError

#: The only interface the server listens on.
HOST = "127.0.0.1"
#: Seconds given to a new server to print its addresses.
START_TIMEOUT_S = 30.0
#: Seconds given to a server to exit when terminated before it is killed.
CLOSE_TIMEOUT_S = 5.0
#: How often a server checks that the process that started it is alive, ms.
ORPHAN_CHECK_MS = 1000


class ViewerServerError(QpucmError, RuntimeError):
    """The meshcat server did not start (its last output is quoted)."""


def _bridge_class() -> Any:
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):  # type: ignore[misc]
        """meshcat's bridge with its web server bound to :data:`HOST` (``self.host``)."""

        def make_app(self) -> Any:
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port: int, **kwargs: Any) -> Any:
                return listen(port, address=self.host, **kwargs)

            app.listen = listen_on_host  # meshcat's port search calls app.listen(port)
            return app

    return LoopbackBridge


def serve() -> None:
    """Start the server in this process, print its addresses and serve until killed, or
    until the process that started it has gone (it cannot stop an orphan)."""
    import tornado.ioloop

    parent = os.getppid()
    bridge = _bridge_class()(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def exit_if_orphaned() -> None:
        if os.getppid() != parent:
            bridge.ioloop.stop()

    tornado.ioloop.PeriodicCallback(exit_if_orphaned, ORPHAN_CHECK_MS).start()
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


def start_server(timeout_s: float = START_TIMEOUT_S) -> tuple[subprocess.Popen, str, str]:
    """Start :func:`serve` in a child process; return (process, zmq_url, web_url).

    The child is in its own session (a Ctrl-C meant for the parent reaches the parent, which
    then stops the child itself). Raises :class:`ViewerServerError` if it exits or says
    nothing within ``timeout_s``.
    """
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "qpucm.viz.meshcat_server"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,  # "opened: <websocket>" lines nobody reads
        text=True,
        start_new_session=True,
    )
    urls: dict[str, str] = {}

    def read_addresses() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            key, _, value = line.strip().partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
            if len(urls) == 2:
                return

    reader = threading.Thread(target=read_addresses, daemon=True)
    reader.start()
    reader.join(timeout_s)
    if len(urls) < 2:
        proc.kill()
        proc.wait()
        raise ViewerServerError(
            f"the meshcat server did not start within {timeout_s:g} s "
            f"(exit status {proc.returncode})"
        )
    atexit.register(stop_process, proc)  # an exit that skips close() stops it too
    return proc, urls["zmq_url"], urls["web_url"]


def stop_process(proc: subprocess.Popen | None) -> None:
    """Terminate a server started by :func:`start_server` (killed if it lingers)."""
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(CLOSE_TIMEOUT_S)
    if proc.stdout is not None:
        proc.stdout.close()


if __name__ == "__main__":  # pragma: no cover - the child process of start_server
    serve()
