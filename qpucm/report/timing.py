"""What ``qpucm bench`` and its pink reference share: a scenario run whole or cut to a
window of steps, step-time percentiles, and loops run in turns in one process."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from qpucm.scenarios import apply_overrides, load_spec, parse_scenario
from qpucm.scenarios.model import Scenario


def scenario_for_steps(name: str, overrides: tuple[str, ...], steps: int) -> Scenario:
    """The scenario ``name`` with its time limit set to exactly ``steps`` periods."""
    spec = apply_overrides(load_spec(name), list(overrides))
    dt = parse_scenario(spec).dt
    return parse_scenario(apply_overrides(spec, [f"max_time_s={steps * dt:g}"]))


def scenario_for(name: str, overrides: tuple[str, ...], window: int | None) -> Scenario:
    """The whole scenario (its own time limit) when ``window`` is None, else cut to
    ``window`` steps."""
    if window is None:
        return parse_scenario(apply_overrides(load_spec(name), list(overrides)))
    return scenario_for_steps(name, overrides, window)


def percentiles_us(seconds: Sequence[float] | np.ndarray[Any, Any]) -> dict[str, float]:
    """Median, p90 and p99 of durations given in s, in microseconds (NaN when empty)."""
    x = 1e6 * np.asarray(seconds, float)
    if x.size == 0:
        return {"median": math.nan, "p90": math.nan, "p99": math.nan}
    return {
        "median": float(np.median(x)),
        "p90": float(np.percentile(x, 90)),
        "p99": float(np.percentile(x, 99)),
    }


class Turns(Protocol):
    """A loop that can run a chunk of its steps at a time."""

    @property
    def done(self) -> bool: ...

    def run_chunk(self, steps: int) -> None: ...


#: How loops share the process, for the report.
TURNS_NOTE = (
    "the loops of one group run in turns in one process, {chunk} steps each turn, the first "
    "loop of a turn rotating, so that drifts of the machine (clock, other load) fall on all "
    "of them alike"
)


def run_in_turns(
    loops: Sequence[Turns], chunk: int, tick: Callable[[int], None] | None = None
) -> int:
    """Run ``loops`` round-robin, ``chunk`` steps a turn, until each is done; the number of
    turns. ``tick(turn)`` is called after each turn (progress)."""
    turn = 0
    while True:
        live = [lp for lp in loops if not lp.done]
        if not live:
            return turn
        k = turn % len(live)
        for lp in live[k:] + live[:k]:
            lp.run_chunk(chunk)
        turn += 1
        if tick is not None:
            tick(turn)
