"""What ``qpucm bench`` and its pink reference share: a scenario cut to a number of steps,
and step-time percentiles."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from qpucm.scenarios import apply_overrides, load_spec, parse_scenario
from qpucm.scenarios.model import Scenario


def scenario_for_steps(name: str, overrides: tuple[str, ...], steps: int) -> Scenario:
    """The scenario ``name`` with its time limit set to exactly ``steps`` periods."""
    spec = apply_overrides(load_spec(name), list(overrides))
    dt = parse_scenario(spec).dt
    return parse_scenario(apply_overrides(spec, [f"max_time_s={steps * dt:g}"]))


def percentiles_us(seconds: Sequence[float] | np.ndarray[Any, Any]) -> dict[str, float]:
    """Median, p90 and p99 of durations given in s, in microseconds."""
    x = 1e6 * np.asarray(seconds, float)
    return {
        "median": float(np.median(x)),
        "p90": float(np.percentile(x, 90)),
        "p99": float(np.percentile(x, 99)),
    }
