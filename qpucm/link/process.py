"""A robot server in a child process (``qpucm serve``), owned by a handle in this one.

The child gets ``--exit-with-parent`` and a pipe on its stdin, so it stops its robot and exits
when this process dies, even by SIGKILL (:meth:`qpucm.link.server.RobotServer.exit_with_parent`).
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

from qpucm.exceptions import LinkError


class ServerProcess:
    """A robot server in a child process, owned by this handle (a context manager).

    Args:
        port: 0 picks a free port.
        log: file for the server's log (default: discarded).
        start_timeout: s to wait for the server to listen. A server loads the hexapod's
            kernels before it listens; the first one on a machine compiles them (about
            half a minute on 2 cores), later ones load them in about a second.
        extra: more ``qpucm serve`` arguments.
    """

    def __init__(
        self,
        port: int = 0,
        log: str | os.PathLike[str] | None = None,
        start_timeout: float = 120.0,
        extra: tuple[str, ...] = (),
    ) -> None:
        code = "import sys; from qpucm.link.cli import serve_cli; sys.exit(serve_cli())"
        args = [sys.executable, "-c", code, "--port", str(port), "--exit-with-parent", *extra]
        if log is not None:
            args += ["--log", str(Path(log))]
        self.proc = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.PIPE,  # closed when this process dies: the server follows
            text=True,
        )
        try:
            self.url = self._wait_listening(start_timeout)
        except BaseException:
            self.stop()
            raise

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _wait_listening(self, timeout: float) -> str:
        out = self.proc.stdout
        if out is None:  # pragma: no cover - stdout is a pipe
            raise LinkError("server has no stdout")
        ready, _, _ = select.select([out], [], [], timeout)
        line = out.readline() if ready else ""
        if "tcp://" not in line:
            raise LinkError(f"robot server did not start within {timeout:g} s: {line.strip()!r}")
        return line.strip().split()[-1]

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM (the server stops its robot and exits), then SIGKILL if needed."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        for pipe in (self.proc.stdout, self.proc.stdin):
            if pipe is not None:
                with contextlib.suppress(OSError):
                    pipe.close()
        return self.proc.returncode

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
