"""The runs of ``qpucm compare`` as data: what to run (:class:`Job`) and what it gave
(:class:`JobResult`). Job definition, execution, rendering and plots all import this module;
it imports none of them, so the report's modules form no cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Job:
    """One run of the comparison.

    Attributes:
        scenario: built-in scenario name.
        label: the controller's label in the tables (``paper``, ``paper printed``, ``qp``...).
        controller: ``paper`` or ``qp``.
        lam: lambda, 1/s.
        overrides: extra ``--set`` overrides.
        variant: ``""`` for the scenario as built, or the stress variant's name.
        solver: QP backend, or None.
    """

    scenario: str
    label: str
    controller: str
    lam: float
    overrides: tuple[str, ...] = ()
    variant: str = ""
    solver: str | None = None


@dataclass
class JobResult:
    """A job's ``--json`` metrics (plus ``d_bounds_mm`` and ``stall_s_mm``), its downsampled
    time series for the plots, its wall time (s) and the error that kept it from starting."""

    job: Job
    metrics: dict[str, Any]
    series: dict[str, list[float]] = field(default_factory=dict)
    wall_s: float = 0.0
    error: str = ""


@dataclass(frozen=True)
class Dropped:
    """A job left out because its resolved configuration equals ``same_as``'s."""

    job: Job
    same_as: Job


def metric(metrics: dict[str, Any], *keys: str, default: Any = None) -> Any:
    """``metrics[k0][k1]...``, or ``default`` when a key is missing (a metric another part
    of qpucm adds, read before it exists, or a run that could not start)."""
    value: Any = metrics
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            return default
        value = value[key]
    return value


def outcome(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics without timings (keys ending in ``_us``): two runs with equal outcomes
    did the same thing, whatever the machine's load."""
    return {
        k: outcome(v) if isinstance(v, dict) else v
        for k, v in metrics.items()
        if not k.endswith("_us")
    }
