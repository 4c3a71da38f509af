"""The link's round trip on loopback: one request, its reply, timed; the base of a 1 kHz loop.

``python -m qpucm.link.roundtrip [N] [--robot NAME] [--insecure]`` starts a robot server in
a child process (CURVE keys in a temporary folder unless ``--insecure``), sends ``N``
``command`` requests (10,000 by default) back to back and prints the median, p99 and maximum
round trip in microseconds, then the same for ``ping`` (the link alone, no robot step).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from qpucm.link.client import LinkClient
from qpucm.link.process import ServerProcess
from qpucm.robots import load_robot


@dataclass(frozen=True)
class RoundTrips:
    """Round-trip times of ``n`` requests, microseconds."""

    n: int
    median_us: float
    p99_us: float
    max_us: float

    def line(self, what: str) -> str:
        return (
            f"{what}: {self.n} round trips, median {self.median_us:.1f} us, "
            f"p99 {self.p99_us:.1f} us, max {self.max_us:.1f} us"
        )


def time_round_trips(send: Callable[[int], object], n: int, warm_up: int = 200) -> RoundTrips:
    """Time ``n`` calls of ``send(k)`` (each one request and its reply) after ``warm_up``."""
    for k in range(warm_up):
        send(k)
    times = np.empty(n)
    gc.collect()
    gc.disable()  # a collection inside the timed loop is not the link's time
    try:
        for k in range(n):
            t0 = time.perf_counter()
            send(k)
            times[k] = time.perf_counter() - t0
    finally:
        gc.enable()
    us = times * 1e6
    return RoundTrips(n, statistics.median(us), float(np.percentile(us, 99)), float(us.max()))


def measure(
    client: LinkClient, robot: str, n: int, dt: float = 1e-3
) -> tuple[RoundTrips, RoundTrips]:
    """(command, ping) round trips over ``client``; the robot ``robot`` is initialised at
    its neutral configuration and commanded with zero velocity (it stays in range)."""
    model = load_robot(robot)
    q0 = model.neutral().tolist()
    init = client.request("init", robot=robot, q0=q0, dt=dt, watchdog_s=10.0)
    if not init.get("ok"):
        raise SystemExit(f"init refused: {init}")
    zero = [0.0] * model.nv

    def command(k: int) -> object:
        return client.request("command", qdot=zero, dt=dt, step=k)

    def ping(k: int) -> object:
        return client.request("ping")

    commands = time_round_trips(command, n)
    pings = time_round_trips(ping, n)
    client.request("release")
    return commands, pings


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m qpucm.link.roundtrip", description=__doc__)
    p.add_argument("n", type=int, nargs="?", default=10_000, help="round trips (10,000)")
    p.add_argument("--robot", default="spacefab", help="the served robot (spacefab)")
    p.add_argument("--insecure", action="store_true", help="no CURVE keys (plain ZMTP)")
    args = p.parse_args(argv)
    with ServerProcess(insecure=args.insecure) as proc:
        with LinkClient(proc.url, keys=proc.client_keys) as client:
            commands, pings = measure(client, args.robot, args.n)
    security = "no keys" if args.insecure else "CURVE"
    print(commands.line(f"command ({args.robot}, {security})"))
    print(pings.line(f"ping ({security})"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
