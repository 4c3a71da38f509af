"""``qpucm compare``: controllers side by side on the built-in scenarios, with the paper's
published figures in adjacent columns, written as a report folder.

The folder holds ``report.md``, ``metrics.json`` (every run's ``--json`` metrics plus its
job) and ``plots/<scenario>.png`` (error time series in the style of Figs. 12-14, 17-19).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.exceptions import UnknownNameError
from qpucm.io import atomic_write_text, check_output_file, check_output_folder, write_each
from qpucm.report.compare_instruments import (
    instrument_jobs,
    instruments_section,
    is_instrument_job,
    run_instrument_job,
)
from qpucm.report.markdown import by_scenario, collapse, headline, render_report
from qpucm.report.results import Job, JobResult
from qpucm.report.variants import QUICK, plan_jobs
from qpucm.scenarios import builtin_names

__all__ = ["Job", "JobResult", "PlotComparison", "compare_main", "run_job", "run_jobs"]

#: ``plot(scenario, [(legend label, series)], png file, d_bounds_mm or None) -> file``, e.g.
#: :func:`qpucm.viz.plots.plot_comparison` (report and viz meet only in the CLI).
PlotComparison = Callable[
    [str, Sequence[tuple[str, dict[str, list[float]]]], FsPath, Sequence[float] | None], FsPath
]


def run_job(job: Job) -> JobResult:
    """Run one job (in a worker process); never raises: errors are reported in the result."""
    from qpucm.exceptions import QpucmError
    from qpucm.scenarios import load_scenario, run_scenario

    if is_instrument_job(job):
        return run_instrument_job(job)
    t0 = time.perf_counter()
    try:
        sc = load_scenario(job.scenario, [f"gains.lambda={job.lam}", *job.overrides])
        rec = run_scenario(sc, job.controller, job.solver)
    except QpucmError as err:
        return JobResult(job, {}, error=str(err), wall_s=time.perf_counter() - t0)
    step = max(1, rec.steps // 1500)
    series = {
        "t_s": rec.t_s[::step].tolist(),
        "inside": rec.phase[::step].tolist(),
        "rcm_angle_deg": np.nan_to_num(rec.rcm_angle_deg[::step]).tolist(),
        "lateral_mm": (1e3 * rec.lateral_m[::step]).tolist(),
        "pf_error_mm": np.nan_to_num(1e3 * rec.pf_error_m[::step]).tolist(),
    }
    m = rec.metrics()
    m["d_bounds_mm"] = [1e3 * rec.d_min_m, 1e3 * rec.d_max_m, 1e3 * rec.d_cri_m]
    m["stall_s_mm"] = float(1e3 * rec.s_path_m.max()) if rec.steps else 0.0
    return JobResult(job, m, series, time.perf_counter() - t0)


def run_jobs(jobs: list[Job], n_jobs: int = 0, progress: bool = True) -> list[JobResult]:
    """Run the jobs on the sweep engine's Dask workers (an embedded cluster, ``n_jobs``
    processes, default one per core), with a progress bar; results in job order."""
    from qpucm.sweep.engine import Counts, ProgressBar, dask_client, map_completed

    results: dict[int, JobResult] = {}
    counts = Counts(total=len(jobs), started_at=time.perf_counter())
    bar = ProgressBar(len(jobs), "compare", enabled=progress)
    try:
        if n_jobs == 1:  # in this process: no cluster to start
            for i, job in enumerate(jobs):
                results[i] = run_job(job)
                counts.done += 1
                bar.update(counts)
        else:
            with dask_client(None, n_jobs, compile_first=lambda: compile_jobs(jobs)) as client:
                for batch in map_completed(client, run_job, jobs):
                    for oc in batch:
                        if oc.error is not None:
                            raise oc.error
                        results[oc.index] = oc.result
                    counts.done += len(batch)
                    bar.update(counts)
    finally:
        bar.close()
    return [results[i] for i in range(len(jobs))]


def compile_jobs(jobs: Sequence[Job]) -> int:
    """Compile in this process the kernels of every kind of job (the first job of each:
    :func:`qpucm.scenarios.compile_plan.compile_runs`), before the cluster's workers start;
    the number of jobs prepared."""
    from qpucm.scenarios import load_scenario
    from qpucm.scenarios.compile_plan import compile_runs, spec_kind

    def planned(job: Job) -> Any:
        sets = [item.partition("=") for item in job.overrides]
        kind = (job.scenario, job.controller, job.solver, spec_kind({k: v for k, _, v in sets}))
        overrides = [f"gains.lambda={job.lam}", *job.overrides]
        return kind, lambda: (load_scenario(job.scenario, overrides), job.controller, job.solver)

    return compile_runs(planned(job) for job in jobs if not is_instrument_job(job))


def compare_main(args: Any, plot: PlotComparison | None = None) -> int:
    """Entry point of ``qpucm compare``: writes the report folder (with ``plots/`` when
    ``plot`` is given), prints the headline table and the report's path."""
    check_report_folder(args.out, plots=plot is not None)  # before minutes of runs
    several = instrument_jobs(args.scenario, args.quick)
    names = scenario_names(args.scenario, args.quick, allow_none=bool(several))
    jobs, dropped = plan_jobs(names, args.quick)
    t0 = time.perf_counter()
    everything = run_jobs(jobs + several, args.jobs)
    wall = time.perf_counter() - t0
    results = everything[: len(jobs)]
    out = FsPath(args.out)
    report = render_report(
        results, wall, args.quick, dropped, plots=plot is not None, runs=len(everything)
    )
    report += "\n".join(["", *instruments_section(everything), ""]) if several else ""
    metrics = json.dumps([_result_json(r) for r in everything], indent=2) + "\n"
    writers: list[tuple[str, FsPath, Callable[[], object]]] = [
        ("--out", out / "metrics.json", lambda: atomic_write_text(out / "metrics.json", metrics)),
        ("--out", out / "report.md", lambda: atomic_write_text(out / "report.md", report)),
    ]
    if plot is not None:
        writers.append(("--out", out / "plots", lambda: _write_plots(results, out / "plots", plot)))
    write_each(writers)  # each is tried: a failed plot keeps the report
    failed = [r for r in everything if r.error]
    print("\n".join(headline(results, dropped)))
    section = instruments_section(everything)
    if section:  # its table, without the paragraph that explains it
        print("\n" + "\n".join(line for line in section if line.startswith("|")))
    if failed:
        print(f"\n{len(failed)} runs could not start: see the report's last section")
    print(f"\nreport: {out / 'report.md'} ({len(everything)} runs, {wall:.1f} s)")
    return 1 if failed else 0


def check_report_folder(folder: str, plots: bool) -> None:
    """Raise ConfigError naming ``--out`` unless the report can be written into
    ``folder`` (created with its parents): a file where a folder is needed, an empty name
    or an unwritable place is refused before any run."""
    check_output_folder(folder, "--out", parents=True)
    out = FsPath(folder)
    if plots:
        check_output_folder(out / "plots", "--out", parents=True)
    for name in ("metrics.json", "report.md"):
        check_output_file(out / name, "--out", parents=True)


def scenario_names(patterns: list[str], quick: bool, allow_none: bool = False) -> list[str]:
    """The built-in scenarios whose name contains one of ``patterns`` (all without any);
    ``quick`` keeps the quick subset among them. ``allow_none``: patterns that name only
    scenarios of several instruments (:mod:`qpucm.report.compare_instruments`) are fine."""
    names = builtin_names()
    if patterns:
        names = [n for n in names if any(p in n for p in patterns)]
        if not names and not allow_none:
            raise UnknownNameError("scenario pattern", ",".join(patterns), builtin_names())
    if quick:
        names = [n for n in names if n in QUICK] or names
    return names


def _result_json(r: JobResult) -> dict[str, Any]:
    return {"job": asdict(r.job), "metrics": r.metrics, "wall_s": r.wall_s, "error": r.error}


def _write_plots(results: list[JobResult], folder: FsPath, plot: PlotComparison) -> None:
    """One figure per scenario of its base runs; identical runs share a line."""
    rows = [row for row in collapse(results) if not row.first.job.variant]
    for name, mine in by_scenario(rows).items():
        curves = [(f"{row.first.job.label} λ={row.lam_text}", row.first.series) for row in mine]
        bounds = mine[0].first.metrics.get("d_bounds_mm")
        plot(name, curves, folder / f"{name}.png", bounds)
