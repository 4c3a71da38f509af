"""``qpucm serve --gcs``: the GCS emulator (:mod:`qpucm.gcs.emulator`) on a TCP port.

Wiring (in ``qpucm/link/cli.py``, which owns ``qpucm serve``)::

    from qpucm.gcs.cli import add_gcs_arguments, serve_gcs_main
    add_gcs_arguments(p)                          # in add_serve_arguments(p)
    if args.gcs: return serve_gcs_main(args)      # first line of serve_main(args)
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
from collections.abc import Callable
from types import FrameType

from qpucm.exceptions import ConfigError
from qpucm.gcs.emulator import EmulatedController, HexapodModel
from qpucm.gcs.server import LOOPBACK, GCSServer
from qpucm.units import RAD_PER_DEG

#: PI's controllers listen on this port.
GCS_PORT = 50000


def add_gcs_arguments(p: argparse.ArgumentParser) -> None:
    """``--gcs`` and ``--gcs-time-scale`` for ``qpucm serve`` (which has ``--host``,
    ``--port``, ``--max-connections`` and ``--idle-timeout-s`` already)."""
    p.add_argument(
        "--gcs",
        action="store_true",
        help="serve the GCS emulator of a PI hexapod controller (a subset of GCS 2.0 on "
        "qpucm's SpaceFAB model; not PI's firmware) instead of the qpucm link",
    )
    p.add_argument(
        "--gcs-time-scale",
        type=float,
        default=1.0,
        metavar="K",
        help="with --gcs: the emulated clock runs K times faster than the wall clock (default 1)",
    )
    p.add_argument(
        "--gcs-rotation-range-deg",
        type=float,
        default=None,
        metavar="DEG",
        help="with --gcs: U, V, W travel +-DEG (default: the model's, 5 deg)",
    )


def serve_gcs_main(args: argparse.Namespace) -> int:
    """``qpucm serve --gcs``: reads ``host``, ``port``, ``gcs_time_scale`` and
    ``gcs_rotation_range_deg`` from ``args``, and ``max_connections`` and ``idle_timeout_s``
    when ``qpucm serve`` has them (default 4 and 60 s)."""
    return serve_gcs(
        args.host,
        args.port,
        max_connections=getattr(args, "max_connections", 4),
        idle_timeout_s=getattr(args, "idle_timeout_s", 60.0),
        time_scale=args.gcs_time_scale,
        rotation_range_deg=args.gcs_rotation_range_deg,
    )


def serve_gcs(
    host: str = LOOPBACK,
    port: int = GCS_PORT,
    *,
    max_connections: int = 4,
    idle_timeout_s: float = 60.0,
    time_scale: float = 1.0,
    rotation_range_deg: float | None = None,
    ready: Callable[[GCSServer], None] | None = None,
) -> int:
    """Serve the emulator until SIGTERM or Ctrl-C (``rotation_range_deg``: U, V, W travel,
    default the model's 5 deg); prints ``qpucm serve --gcs: listening on
    HOST:PORT`` once it accepts connections (or calls ``ready(server)``).

    Returns the exit status (0; 130 after Ctrl-C). Raises ConfigError for a bad option and
    OSError if the port is taken.
    """
    _check(port, max_connections, idle_timeout_s, time_scale)
    if rotation_range_deg is not None and not 0 < rotation_range_deg <= 45:
        raise ConfigError(
            "--gcs-rotation-range-deg", f"must be in (0, 45] deg, got {rotation_range_deg}"
        )
    log = logging.getLogger("qpucm.gcs.server")
    if host not in (LOOPBACK, "localhost", "::1"):
        log.warning("binding %s: the emulator is reachable from other machines", host)
    from qpucm.robots.spacefab import warm_up

    warm_up()  # the model's compiled kernels, before the first client
    rotation = None if rotation_range_deg is None else rotation_range_deg * RAD_PER_DEG
    controller = EmulatedController(
        HexapodModel(rotation_range_rad=rotation), time_scale=time_scale
    )
    server = GCSServer(
        host, port, controller, max_connections=max_connections, idle_timeout_s=idle_timeout_s
    )
    if ready is None:
        print(f"qpucm serve --gcs: listening on {server.address}", flush=True)
    else:
        ready(server)

    def on_term(signum: int, frame: FrameType | None) -> None:
        server.close()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        return 130
    finally:
        server.close()
        signal.signal(signal.SIGTERM, previous)
    return 0


def _check(port: int, max_connections: int, idle_timeout_s: float, time_scale: float) -> None:
    if not 0 <= port < 65536:
        raise ConfigError("--port", f"must be in 0..65535, got {port}")
    if max_connections < 1:
        raise ConfigError("--max-connections", f"must be >= 1, got {max_connections}")
    if not (math.isfinite(idle_timeout_s) and idle_timeout_s > 0):
        raise ConfigError("--idle-timeout-s", f"must be > 0, got {idle_timeout_s}")
    if not (math.isfinite(time_scale) and 0 < time_scale <= 1e4):
        raise ConfigError("--gcs-time-scale", f"must be in (0, 10000], got {time_scale}")


def main(argv: list[str] | None = None) -> int:
    """``python -m qpucm.gcs.cli [--host H] [--port P] [--gcs-time-scale K]``."""
    p = argparse.ArgumentParser(prog="qpucm serve --gcs")
    p.add_argument("--host", default=LOOPBACK)
    p.add_argument("--port", type=int, default=GCS_PORT)
    p.add_argument("--max-connections", type=int, default=4)
    p.add_argument("--idle-timeout-s", type=float, default=60.0)
    add_gcs_arguments(p)
    args = p.parse_args(argv)
    try:
        return serve_gcs_main(args)
    except (ConfigError, OSError) as err:
        print(f"qpucm: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
