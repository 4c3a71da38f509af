"""``qpucm bench --loop``: the QP controller at 1 kHz against a simulated robot served by
another process, through the link on loopback, measured end to end.

The controller runs here (the compiled QP step on the ideal robot's helix at 0.5 mm/s, a path
of more than 60 s at Te = 1 ms); the robot runs in a ``qpucm serve`` child process, with keys.
Each period ``k`` starts at ``t0 + k T`` (an absolute schedule: a late period does not shift
the next): the loop sleeps until :data:`SPIN_S` before the start, then spins; it then steps the
controller on the last measured q and sends the command, whose reply brings the next q.

What it reports, over the measured periods (after a warm-up of :data:`WARMUP_S`, then
``gc.collect()`` and ``gc.freeze()``; the process pinned to one core and the server to the
other where the machine allows it):

* ``period_error_us``: how late each period started against its schedule (p50, p99, max;
  a loop whose periods take longer than T falls further behind at every period), and
  ``achieved_period_us``, the periods it did take, start to start;
* ``missed``: the periods whose command was answered more than :data:`DEADLINE_S` after the
  period's start;
* ``step_share``: the controller's step over the period (p50, p99), and the round trip of
  the command through the link (``roundtrip_us``);
* ``gc``: the collections during the measured periods and the longest pause.

The loop's own buffers are allocated before it starts; the controller's step allocates its
record and its command (a few small objects a step): ``gc.freeze()`` keeps the warm-up's
objects out of every later collection. The server's watchdog is set to :data:`WATCHDOG_S`
(not 2 Te): the bench measures the loop's timing, it does not stop at the first late period
(the periods past the deadline are counted).
"""

from __future__ import annotations

import gc
import math
import os
import time
from typing import Any

import numpy as np

from qpucm.link.cli import link_drive
from qpucm.link.process import ServerProcess

PERIOD_S = 1e-3
DURATION_S = 60.0
WARMUP_S = 1.0
#: A period whose command is answered later than this after its start missed its deadline.
DEADLINE_S = 2e-3
#: The server's watchdog during the bench, s.
WATCHDOG_S = 0.5
#: The scenario: the helix at 0.5 mm/s (60.1 s of path), Te = 1 ms, on the ideal robot.
SCENARIO = "rcm-helix-6.2"
OVERRIDES = ("gains.v_tis_mm_s=0.5", "controller=qp", "qp.engine=compiled")
SPIN_S = 200e-6  # the last part of a wait is spun, not slept (a sleep overshoots its end)


def _pin(pid: int, core: int) -> bool:
    """Pin ``pid`` to ``core`` when this machine has it and allows it."""
    try:
        if core in os.sched_getaffinity(0) or pid != 0:
            os.sched_setaffinity(pid, {core})
            return True
    except (AttributeError, OSError):
        pass
    return False


class _GCWatch:
    """The collections and their pauses while armed (a gc callback)."""

    def __init__(self) -> None:
        self.armed = False
        self.count = 0
        self.longest_s = 0.0
        self._t = 0.0

    def __call__(self, phase: str, info: dict[str, Any]) -> None:
        if not self.armed:
            return
        if phase == "start":
            self._t = time.perf_counter()
        else:
            self.count += 1
            self.longest_s = max(self.longest_s, time.perf_counter() - self._t)


def _percentiles_us(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    us = 1e6 * x
    return {
        "p50": float(np.median(us)),
        "p99": float(np.percentile(us, 99)),
        "max": float(us.max()),
    }


def _wait_until(t: float) -> None:
    ahead = t - time.perf_counter() - SPIN_S
    if ahead > 0:
        time.sleep(ahead)
    while time.perf_counter() < t:
        pass


def run_loop(
    duration_s: float = DURATION_S, period_s: float = PERIOD_S, warmup_s: float = WARMUP_S
) -> dict[str, Any]:
    """The loop for ``duration_s`` (after ``warmup_s``) at ``period_s``: its figures (see
    the module), with ``ended`` saying why it ended."""
    from qpucm.scenarios import load_scenario, prepare
    from qpucm.scenarios.parts import start_poses

    sc = load_scenario(SCENARIO, [*OVERRIDES, f"Te_s={period_s}"])
    ctrl, local = prepare(sc)
    home, _ = start_poses(sc)
    two = len(os.sched_getaffinity(0)) >= 2 if hasattr(os, "sched_getaffinity") else False
    with ServerProcess() as srv:
        pinned = _pin(0, 0) and (not two or _pin(srv.proc.pid, 1))
        drive = link_drive(
            srv.url, local.robot, local.q, home, period_s, sc.limit_policy,  # type: ignore[arg-type]
            watchdog_s=WATCHDOG_S, keys=srv.client_keys,
        )  # fmt: skip
        try:
            out = _measure(ctrl, drive, duration_s, period_s, warmup_s)
        finally:
            drive.close()
    out["pinned"] = pinned
    out["scenario"] = f"{SCENARIO} ({', '.join(OVERRIDES)}, Te_s={period_s})"
    return out


def _measure(
    ctrl: Any, drive: Any, duration_s: float, period_s: float, warmup_s: float
) -> dict[str, Any]:
    n_warm = int(round(warmup_s / period_s))
    n = int(round(duration_s / period_s))
    late, step, trip, answered, began = (np.zeros(n) for _ in range(5))
    watch = _GCWatch()
    gc.callbacks.append(watch)
    ended, k_done = "duration", 0
    try:
        t0 = time.perf_counter()
        for k in range(n_warm + n):
            if k == n_warm:  # measured from here: the warm-up's objects out of every GC
                gc.collect()
                gc.freeze()
                watch.armed = True
                t0 = time.perf_counter() - k * period_s
            start_at = t0 + k * period_s
            _wait_until(start_at)
            t1 = time.perf_counter()
            rec = ctrl.step(drive.q)
            t2 = time.perf_counter()
            st = drive.command(rec.qdot, period_s)
            t3 = time.perf_counter()
            if k >= n_warm:
                i = k - n_warm
                late[i], step[i], began[i] = t1 - start_at, t2 - t1, t1
                trip[i], answered[i] = t3 - t2, t3 - start_at
                k_done = i + 1
            if rec.stop or st.stopped or rec.done:
                ended = rec.reason or st.reason or ("end of path" if rec.done else "stopped")
                break
    finally:
        watch.armed = False
        gc.callbacks.remove(watch)
        gc.unfreeze()
    late, step, trip, answered, began = (a[:k_done] for a in (late, step, trip, answered, began))
    share = step / period_s
    return {
        "period_s": period_s,
        "periods": k_done,
        "ended": ended,
        "period_error_us": _percentiles_us(late),
        "missed": int((answered > DEADLINE_S).sum()),
        "deadline_ms": 1e3 * DEADLINE_S,
        "step_share": {
            "p50": float(np.median(share)) if k_done else math.nan,
            "p99": float(np.percentile(share, 99)) if k_done else math.nan,
        },
        "step_us": _percentiles_us(step),
        "roundtrip_us": _percentiles_us(trip),
        # the periods the loop achieved (start to start): above T, the schedule falls behind
        "achieved_period_us": _percentiles_us(np.diff(began)),
        "gc": {"collections": watch.count, "longest_pause_us": 1e6 * watch.longest_s},
    }


def render_loop(loop: dict[str, Any], machine: str) -> str:
    """The loop's figures as markdown."""
    pe, rt, st = loop["period_error_us"], loop["roundtrip_us"], loop["step_us"]
    ap = loop["achieved_period_us"]
    return "\n".join(
        [
            "# qpucm bench --loop",
            "",
            f"Machine: {machine}.",
            "",
            f"{loop['scenario']}: {loop['periods']} periods of {1e3 * loop['period_s']:g} ms "
            f"measured (ended: {loop['ended']}); process pinned: {loop['pinned']}.",
            "",
            "| figure | p50 | p99 | max |",
            "|---|---|---|---|",
            f"| period error (us) | {pe['p50']:.1f} | {pe['p99']:.1f} | {pe['max']:.1f} |",
            f"| controller step (us) | {st['p50']:.1f} | {st['p99']:.1f} | {st['max']:.1f} |",
            f"| command round trip (us) | {rt['p50']:.1f} | {rt['p99']:.1f} | {rt['max']:.1f} |",
            f"| achieved period, start to start (us) | {ap['p50']:.1f} | {ap['p99']:.1f} | "
            f"{ap['max']:.1f} |",
            "",
            f"Missed {loop['deadline_ms']:g} ms deadlines: {loop['missed']}. Step share of the "
            f"period: p50 {loop['step_share']['p50']:.1%}, p99 {loop['step_share']['p99']:.1%}. "
            f"GC: {loop['gc']['collections']} collections, the longest "
            f"{loop['gc']['longest_pause_us']:.0f} us.",
            "",
            "Targets (issue 28): period error p99 <= 100 us: "
            + ("met" if pe["p99"] <= 100.0 else "NOT met")
            + "; no missed 2 ms deadline: "
            + ("met" if loop["missed"] == 0 else "NOT met")
            + ".",
            "",
        ]
    )
