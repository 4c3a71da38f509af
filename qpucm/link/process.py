"""A robot server in a child process (``qpucm serve``), owned by a handle in this one.

The child gets ``--exit-with-parent`` and a pipe on its stdin, so it stops its robot and exits
when this process dies, even by SIGKILL (:meth:`qpucm.link.server.RobotServer.exit_with_parent`).
Unless told ``insecure=True``, the server has keys: a fresh set in a temporary folder, or the
:class:`~qpucm.link.keys.KeyFolder` given; :attr:`ServerProcess.client_keys` lets a client in.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from qpucm.exceptions import LinkError
from qpucm.link.keys import ClientKeys, KeyFolder


class ServerProcess:
    """A robot server in a child process, owned by this handle (a context manager).

    Args:
        port: 0 picks a free port.
        log: file for the server's log (default: discarded).
        start_timeout: s to wait for the server to listen. A server loads the hexapod's
            kernels before it listens; the first one on a machine compiles them (about
            half a minute on 2 cores), later ones load them in about a second.
        extra: more ``qpucm serve`` arguments.
        keys: the key folder to serve with (default: a new one in a temporary folder,
            deleted by :meth:`stop`, with one client named ``client``).
        insecure: serve without keys (``--insecure-no-keys``); ``keys`` is then ignored.
        client_name: the client of the key folder whose keys :attr:`client_keys` holds.

    Attributes:
        url: ``tcp://127.0.0.1:PORT``.
        log: the log file (None: discarded).
        keys: the key folder (None when insecure).
        client_keys: the keys of the client ``client_name`` (None when insecure).
    """

    def __init__(
        self,
        port: int = 0,
        log: str | os.PathLike[str] | None = None,
        start_timeout: float = 120.0,
        extra: tuple[str, ...] = (),
        keys: KeyFolder | None = None,
        insecure: bool = False,
        client_name: str = "client",
    ) -> None:
        self._temp: Path | None = None
        self.log = None if log is None else Path(log)
        self.keys: KeyFolder | None = None
        if not insecure:
            if keys is None:
                self._temp = Path(tempfile.mkdtemp(prefix="qpucm-link-keys-"))
                keys = KeyFolder.create(self._temp / "keys")
            self.keys = keys
        self.client_keys: ClientKeys | None = (
            None if self.keys is None else self.keys.client_keys(client_name)
        )
        code = "import sys; from qpucm.link.cli import serve_cli; sys.exit(serve_cli())"
        args = [sys.executable, "-c", code, "--port", str(port), "--exit-with-parent", *extra]
        if self.keys is None:
            args.append("--insecure-no-keys")
        else:
            args += ["--keys", str(self.keys.server_key), "--clients", str(self.keys.clients)]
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
        """SIGTERM (the server stops its robot and exits), then SIGKILL if needed; deletes
        a temporary key folder."""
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
        if self._temp is not None:
            shutil.rmtree(self._temp, ignore_errors=True)
            self._temp = None
        return self.proc.returncode

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
