"""Command-line pieces of the link: ``qpucm serve`` and ``qpucm run ... --link URL``.

Wiring (in ``qpucm/cli.py``)::

    from qpucm.link.cli import add_serve_parser, serve_main
    add_serve_parser(sub)                          # in build_parser()
    if args.command == "serve": return serve_main(args)   # in _dispatch()

and, for ``run --link tcp://127.0.0.1:PORT``, build the drive with :func:`link_drive`
instead of :class:`~qpucm.robots.base.Drive`.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence
from types import FrameType
from typing import Any

from qpucm.exceptions import ConfigError, QpucmError
from qpucm.geometry.se3 import Array, Pose
from qpucm.link.client import RemoteDrive
from qpucm.link.server import LOOPBACK, RobotServer
from qpucm.robots.base import LimitPolicy, Robot

DEFAULT_PORT = 7373


def add_serve_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``serve`` command to ``qpucm``'s subparsers; returns its parser."""
    p = subparsers.add_parser(
        "serve", help="serve a simulated robot over TCP (docs/link-protocol.md)"
    )
    add_serve_arguments(p)
    return p


def add_serve_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``qpucm serve``."""
    p.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"TCP port (default {DEFAULT_PORT}; 0: any free port)",
    )
    p.add_argument(
        "--host", default=LOOPBACK, help="address to bind (default 127.0.0.1, loopback only)"
    )
    p.add_argument("--log", metavar="FILE", help="append the log to FILE (default: stderr)")
    p.add_argument("--max-connections", type=int, default=16, metavar="N")
    p.add_argument(
        "--idle-timeout-s",
        type=float,
        default=10.0,
        metavar="S",
        help="close a connection stuck inside a frame for S seconds",
    )
    p.add_argument("--verbose", action="store_true", help="log connections and inits too")
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="shut down when stdin reaches EOF (the parent process died)",
    )


def serve_main(args: argparse.Namespace) -> int:
    """Run a robot server until SIGTERM or Ctrl-C (the robot is stopped on the way out).

    Prints ``qpucm serve: listening on tcp://HOST:PORT`` on stdout once it accepts
    connections. Raises ConfigError for a bad option and OSError if the port is taken.
    """
    if not 0 <= args.port < 65536:
        raise ConfigError("--port", f"must be in 0..65535, got {args.port}")
    if args.max_connections < 1:
        raise ConfigError("--max-connections", f"must be >= 1, got {args.max_connections}")
    if not args.idle_timeout_s > 0:
        raise ConfigError("--idle-timeout-s", f"must be > 0, got {args.idle_timeout_s}")
    _configure_logging(args.log, args.verbose)
    if args.host not in (LOOPBACK, "localhost", "::1"):
        logging.getLogger("qpucm.link.server").warning(
            "binding %s: the robot is reachable from other machines", args.host
        )
    # Load the hexapod's compiled kernels before listening: the first init must not wait.
    from qpucm.robots.spacefab import warm_up

    warm_up()
    server = RobotServer(args.host, args.port, args.max_connections, args.idle_timeout_s)
    if args.exit_with_parent:
        server.exit_with_parent(sys.stdin.fileno())
    print(f"qpucm serve: listening on {server.url}", flush=True)

    def on_term(signum: int, frame: FrameType | None) -> None:
        server.shutdown()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.close()
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


def _configure_logging(path: str | None, verbose: bool) -> None:
    handler: logging.Handler = (
        logging.FileHandler(path, encoding="utf-8") if path else logging.StreamHandler(sys.stderr)
    )
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log = logging.getLogger("qpucm.link.server")
    log.handlers[:] = [handler]
    log.setLevel(logging.INFO if verbose else logging.WARNING)
    log.propagate = False


def serve_cli(argv: Sequence[str] | None = None) -> int:
    """``qpucm serve`` on its own (``python -c`` in :class:`~qpucm.link.server.ServerProcess`):
    one-line errors, exit status 2."""
    p = argparse.ArgumentParser(prog="qpucm serve")
    add_serve_arguments(p)
    args = p.parse_args(argv)
    try:
        return serve_main(args)
    except (QpucmError, OSError) as err:
        print(f"qpucm: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2


def link_drive(
    url: str,
    robot: Robot,
    q0: Array,
    home_pose: Pose | None,
    dt: float,
    policy: LimitPolicy = "saturate",
    realtime: bool = False,
    watchdog_s: float | None = None,
) -> RemoteDrive:
    """The drive of ``qpucm run ... --link URL``: the robot server at ``url`` builds the
    robot named ``robot.name``, places it at ``home_pose``, starts at ``q0`` and executes
    the commands; ``robot`` (already placed the same way) stays the controller's model.
    ``watchdog_s`` overrides the server's watchdog timeout (default ``2 * dt``).

    Raises:
        ConfigError: a malformed URL (field ``--link``).
        LinkError: no server there, or it refused the init.
    """
    return RemoteDrive(
        url, robot, q0, home_pose, dt, policy, realtime=realtime, watchdog_s=watchdog_s
    )
