"""The floor of a 1 kHz loop on this machine (issue 28): a process that does nothing but wait
for each period's start, measured as ``qpucm bench --loop`` measures the controller's loop.

No controller, no link, no other process of ours: pinned to one core (where allowed), the
garbage collector frozen, each period's wait either the loop bench's own (sleep until
:data:`qpucm.link.loop_bench.SPIN_S` before the start, then spin) or a spin for the whole
period. The lateness of each period's start (the period error) and the periods that start
more than 100 us, 1 ms and 2 ms late are what any loop on this machine inherits: when this
process misses, no design of the loop can do better here.

Then the floor of the link's transport: a ZeroMQ round trip at 1 kHz between this process
and a child that echoes (DEALER to ROUTER on 127.0.0.1, 200 bytes, no keys, nothing else),
each pinned to its own core, with a blocking poll at both ends and with both ends
busy-polling: what any command through a ZeroMQ link on this machine pays at least.

    python benchmarks/loop_floor.py [--seconds 60] [--out benchmarks/results/loop_floor.md]
"""

from __future__ import annotations

import argparse
import gc
import json
import multiprocessing as mp
import os
import time
from typing import Any

import numpy as np
import zmq

from qpucm.io import write_output
from qpucm.link.loop_bench import SPIN_S
from qpucm.report.markdown import machine_line

PERIOD_S = 1e-3
LATE_US = (100.0, 1000.0, 2000.0)


def _pin() -> bool:
    try:
        os.sched_setaffinity(0, {CORES[0]})
    except (IndexError, OSError):
        return False
    return True


def measure(seconds: float, spin_s: float) -> dict[str, object]:
    """Each period's lateness (us) over ``seconds``, waiting by sleeping until ``spin_s``
    before the start and spinning the rest."""
    n = int(round(seconds / PERIOD_S))
    late = np.empty(n)
    gc.collect()
    gc.freeze()
    try:
        t0 = time.perf_counter() + 0.01
        for k in range(n):
            due = t0 + k * PERIOD_S
            ahead = due - time.perf_counter() - spin_s
            if ahead > 0.0:
                time.sleep(ahead)
            while time.perf_counter() < due:
                pass
            late[k] = time.perf_counter() - due
    finally:
        gc.unfreeze()
    return _figures(1e6 * late)


#: The cores this process may run on, before it pins itself (a child inherits its pin).
CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


def _pin_to(core: int) -> None:
    if len(CORES) > core:
        os.sched_setaffinity(0, {CORES[core]})


def _take(sock: zmq.Socket[Any], poller: zmq.Poller, busy: bool) -> list[bytes]:
    """One message: spun for (busy) or waited for in a blocking poll (at most 5 s)."""
    while busy:
        try:
            return sock.recv_multipart(zmq.NOBLOCK)
        except zmq.Again:
            continue
    if not poller.poll(5000):
        raise TimeoutError("no message within 5 s")
    return sock.recv_multipart(zmq.NOBLOCK)


def _echo(ports: Any, busy: bool, n: int) -> None:
    """The child: echo ``n`` messages back on 127.0.0.1, pinned to the second core."""
    _pin_to(1)
    ctx = zmq.Context(1)
    sock = ctx.socket(zmq.ROUTER)
    ports.put(sock.bind_to_random_port("tcp://127.0.0.1"))
    poller = zmq.Poller()
    poller.register(sock, zmq.POLLIN)
    for _ in range(n):
        sock.send_multipart(_take(sock, poller, busy))
    sock.close(0)
    ctx.term()


def round_trips(seconds: float, busy: bool) -> dict[str, object]:
    """Round trips (us) at 1 kHz for ``seconds`` to a child that echoes."""
    n = int(round(seconds / PERIOD_S))
    ports: Any = mp.Queue()
    child = mp.Process(target=_echo, args=(ports, busy, n), daemon=True)
    child.start()
    ctx = zmq.Context(1)
    sock = ctx.socket(zmq.DEALER)
    sock.connect(f"tcp://127.0.0.1:{ports.get(timeout=30)}")
    poller = zmq.Poller()
    poller.register(sock, zmq.POLLIN)
    took = np.empty(n)
    try:
        for k in range(n):
            t0 = time.perf_counter()
            sock.send(b"x" * 200)
            _take(sock, poller, busy)
            took[k] = time.perf_counter() - t0
            while time.perf_counter() < t0 + PERIOD_S:  # the next period, spun
                pass
    finally:
        sock.close(0)
        ctx.term()
        child.join(10)
    return _figures(1e6 * took)


def _figures(us: np.ndarray) -> dict[str, object]:
    return {
        "periods": len(us),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        **{f"over_{int(t)}_us": int((us > t).sum()) for t in LATE_US},
    }


def render(rows: dict[str, dict[str, object]], pinned: bool, seconds: float) -> str:
    lines = [
        "# The floor of a 1 kHz loop on this machine (issue 28)", "",
        f"Machine: {machine_line()}.", "",
        f"One process waiting for each 1 ms period's start, {seconds:g} s a row, the rows one "
        f"after the other; pinned to one core: {pinned}; gc frozen. Nothing else of qpucm "
        "runs: what any loop here inherits (`benchmarks/loop_floor.py`).", "",
        "Then a ZeroMQ round trip at 1 kHz to a child process that echoes, each pinned to its "
        "own core (the figures are the round trip's, not a lateness).", "",
        "| row | periods | p50 (us) | p99 | max | > 100 us | > 1 ms | > 2 ms |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['periods']} | {r['p50_us']:.1f} | {r['p99_us']:.1f} | "
            f"{r['max_us']:.0f} | {r['over_100_us']} | {r['over_1000_us']} | "
            f"{r['over_2000_us']} |"
        )
    lines += ["", "```", json.dumps(rows, indent=1), "```", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--out", default="-")
    args = ap.parse_args()
    pinned = _pin()
    rows = {
        f"sleep, then spin the last {1e6 * SPIN_S:.0f} us (the loop bench's)": measure(
            args.seconds, SPIN_S
        ),
        "spin the whole period": measure(args.seconds, PERIOD_S),
    }
    _pin_to(0)
    for busy in (False, True):
        how = "both ends busy-poll" if busy else "both ends block in a poll"
        rows[f"ZeroMQ round trip, {how}"] = round_trips(args.seconds, busy)
    write_output(args.out, render(rows, pinned, args.seconds), "--out")


if __name__ == "__main__":
    main()
