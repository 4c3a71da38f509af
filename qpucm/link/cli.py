"""Command-line pieces of the link: ``qpucm serve``, ``qpucm keys`` and ``qpucm run --link``.

Wiring (in ``qpucm/cli.py``)::

    from qpucm.link.cli import add_keys_parser, add_serve_parser, keys_main, serve_main
    add_serve_parser(sub); add_keys_parser(sub)            # in build_parser()
    if args.command == "serve": return serve_main(args)    # in _dispatch()
    if args.command == "keys": return keys_main(args)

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
from qpucm.link.client import RemoteDrive, keys_from_environment
from qpucm.link.keys import ClientKeys, ServerKeys, write_key_pair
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
    """The options of ``qpucm serve`` (``--gcs``: :mod:`qpucm.gcs.cli`'s)."""
    from qpucm.gcs.cli import add_gcs_arguments

    add_gcs_arguments(p)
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
    p.add_argument("--keys", metavar="FILE", help="the server's key pair ('qpucm keys FILE')")
    p.add_argument(
        "--clients",
        metavar="FILE",
        help="the public keys of the clients allowed in (their .pub files, concatenated)",
    )
    p.add_argument(
        "--insecure-no-keys",
        action="store_true",
        help="serve without keys: any local process may drive the robot (127.0.0.1 only)",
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
    ``--gcs`` serves the GCS emulator instead (:func:`qpucm.gcs.cli.serve_gcs_main`).
    """
    if getattr(args, "gcs", False):
        from qpucm.gcs.cli import serve_gcs_main

        return serve_gcs_main(args)
    if not 0 <= args.port < 65536:
        raise ConfigError("--port", f"must be in 0..65535, got {args.port}")
    keys = _server_keys(args)
    _configure_logging(args.log, args.verbose)
    if args.host not in (LOOPBACK, "localhost", "::1"):
        logging.getLogger("qpucm.link.server").warning(
            "binding %s: the robot is reachable from other machines", args.host
        )
    # Load the hexapod's compiled kernels before listening: the first init must not wait.
    from qpucm.robots.spacefab import warm_up

    warm_up()
    server = RobotServer(args.host, args.port, keys, insecure=keys is None)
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


def _server_keys(args: argparse.Namespace) -> ServerKeys | None:
    """The keys of ``--keys`` and ``--clients``; None with ``--insecure-no-keys``."""
    if args.insecure_no_keys:
        if args.keys or args.clients:
            raise ConfigError("--insecure-no-keys", "is not for a server given --keys/--clients")
        if args.host not in (LOOPBACK, "localhost"):
            raise ConfigError("--insecure-no-keys", f"binds 127.0.0.1 only, not {args.host}")
        return None
    if not args.keys or not args.clients:
        raise ConfigError(
            "--keys" if not args.keys else "--clients",
            "a robot server needs --keys FILE (its pair) and --clients FILE (the allowed "
            "public keys); make them with 'qpucm keys FILE'. Or --insecure-no-keys",
        )
    return ServerKeys.from_files(args.keys, args.clients)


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
    keys: ClientKeys | None = None,
) -> RemoteDrive:
    """The drive of ``qpucm run ... --link URL``: the robot server at ``url`` builds the
    robot named ``robot.name``, places it at ``home_pose``, starts at ``q0`` and executes
    the commands; ``robot`` (already placed the same way) stays the controller's model.
    ``watchdog_s`` overrides the server's watchdog timeout (default ``2 * dt``). ``keys``
    default to the files named by ``QPUCM_LINK_KEY`` and ``QPUCM_LINK_SERVER_KEY``.

    Raises:
        ConfigError: a malformed URL (field ``--link``), a bad key file.
        LinkError: no server there, it refused the key, or it refused the init.
    """
    if keys is None:
        keys = keys_from_environment()
    return RemoteDrive(
        url, robot, q0, home_pose, dt, policy, realtime=realtime, watchdog_s=watchdog_s, keys=keys
    )


def add_keys_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``keys`` command to ``qpucm``'s subparsers; returns its parser."""
    p = subparsers.add_parser(
        "keys", help="make a CURVE key pair for the robot link (docs/link-protocol.md)"
    )
    p.add_argument("out", metavar="OUT", help="the key pair file to create (mode 0600)")
    p.add_argument("--name", help="the key's name in the server's log (default: OUT's stem)")
    return p


def keys_main(args: argparse.Namespace) -> int:
    """Write a key pair to OUT (mode 0600) and its public key to OUT.pub; never overwrite.

    Prints the public key file's path. Raises ConfigError (field ``OUT``) if a file exists.
    """
    pair = write_key_pair(args.out, args.name)
    print(f"qpucm keys: wrote {args.out} (secret, mode 0600) and {args.out}.pub ({pair.name})")
    return 0
