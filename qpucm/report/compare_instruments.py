"""The scenarios of several instruments (or of one among obstacles) in ``qpucm compare``:
each under the coupled QP and against its two baselines, the blind QPs
(``qp.coupling=independent``) and the paper's controller per instrument.

Their table counts what the monitor saw at every pose reached: each instrument's own
breaches, the steps in collision of each pair (distance below its clearance by more than
1 um) and the smallest margin of each pair (distance less the clearance, mm: ``>= 0`` holds).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from qpucm.report.results import Job, JobResult

#: (label, controller, overrides) of each run of a scenario with several instruments.
INSTRUMENT_RUNS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("qp coupled", "qp", ()),
    ("qp blind", "qp", ("qp.coupling=independent",)),
    ("paper", "paper", ()),
)
#: The label of a job of this module (its ``variant``): told apart from the others.
VARIANT = "instruments"


def instrument_jobs(patterns: list[str], quick: bool) -> list[Job]:
    """The jobs of the built-in scenarios of several instruments whose names contain one of
    ``patterns`` (all without any); ``quick`` runs them only when named."""
    from qpucm.scenarios.instruments import instrument_scenario_names

    names = instrument_scenario_names()
    if patterns:
        names = [n for n in names if any(p in n for p in patterns)]
    elif quick:
        names = []
    return [
        Job(name, label, controller, math.nan, overrides, VARIANT)
        for name in names
        for label, controller, overrides in INSTRUMENT_RUNS
    ]


def is_instrument_job(job: Job) -> bool:
    return job.variant == VARIANT


def run_instrument_job(job: Job) -> JobResult:
    """Run one job of this module (in a worker); never raises: errors are in the result."""
    from qpucm.exceptions import QpucmError
    from qpucm.instruments.run import run_instruments
    from qpucm.scenarios.instruments import load_multi_scenario

    t0 = time.perf_counter()
    try:
        ms = load_multi_scenario(job.scenario, list(job.overrides))
        rec = run_instruments(ms, "paper" if job.controller == "paper" else None, job.solver)
    except QpucmError as err:
        return JobResult(job, {}, error=str(err), wall_s=time.perf_counter() - t0)
    step = max(1, rec.steps // 1500)
    series = {f"{p.name}_mm": (1e3 * p.margin_m[::step]).tolist() for p in rec.pairs}
    return JobResult(job, rec.metrics(), series, time.perf_counter() - t0)


def instruments_section(results: list[JobResult]) -> list[str]:
    """The report's section of these runs (empty when there are none)."""
    mine = [r for r in results if is_instrument_job(r.job)]
    if not mine:
        return []
    lines = [
        "## Several instruments and the anatomy",
        "",
        "Each scenario under the coupled QP (one QP over every joint, the tool-to-tool and "
        "tool-to-anatomy distances as hard inequalities), the blind QPs (one per instrument, "
        "blind to the other tools, `qp.coupling=independent`) and the paper's controller per "
        "instrument. `collisions`: steps a pair was closer than its clearance by more than "
        "1 um, at the poses reached; `min clearance`: each pair's smallest distance less its "
        "clearance, mm (>= 0 holds); `breaches`: the instruments' own hard constraints; "
        "`path done`: the least path progress of the instruments.",
        "",
        "| scenario | controller | completed | breaches | collisions | min clearance (mm) "
        "| PF median (mm) | path done |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in mine:
        lines.append(_row(r))
    return lines


def _row(r: JobResult) -> str:
    head = f"| {r.job.scenario} | {r.job.label} |"
    if r.error:
        return f"{head} could not start: {r.error} | | | | | |"
    m = r.metrics
    clear = ", ".join(f"{k} {_mm(v['min'])}" for k, v in m["clearance_mm"].items())
    runs = m["instruments"].values()
    pf = ", ".join(_mm(one["inside"]["pf_error_mm"]["median"]) for one in runs)
    done = min((one.get("path_progress") or 0.0) for one in runs)
    return (
        f"{head} {'yes' if m['completed'] else 'no'} | {m['breaches']} | {m['collision_steps']}"
        f" | {clear} | {pf} | {done:.2f} |"
    )


def _mm(x: Any) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.4g}"
