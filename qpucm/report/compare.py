"""``qpucm compare``: controllers side by side on the built-in scenarios, with the paper's
published figures in adjacent columns, written as a report folder.

The folder holds ``report.md``, ``metrics.json`` (every run's ``--json`` metrics plus its
job) and ``plots/<scenario>.png`` (error time series in the style of Figs. 12-14, 17-19).
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.io import atomic_write_json, atomic_write_text

LAMBDAS = (0.1, 1.0, 10.0)


@dataclass(frozen=True)
class Job:
    """One run of the comparison.

    Attributes:
        scenario: built-in scenario name.
        label: the controller's label in the tables (``paper``, ``paper printed``, ``qp``...).
        controller: ``paper`` or ``qp``.
        lam: lambda.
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
    job: Job
    metrics: dict[str, Any]
    series: dict[str, list[float]] = field(default_factory=dict)
    wall_s: float = 0.0
    error: str = ""


def default_jobs(scenarios: list[str], quick: bool) -> list[Job]:
    """The paper's controller at lambda = 0.1, 1, 10 (and the paper's own lambda where it
    differs) on every scenario, plus the printed hierarchy at lambda = 1 where it matters."""
    from qpucm.scenarios import load_scenario

    jobs: list[Job] = []
    for name in scenarios:
        sc = load_scenario(name)
        lams = [1.0] if quick else sorted(set(LAMBDAS) | {sc.gains.lam})
        for lam in lams:
            jobs.append(Job(name, "paper", "paper", lam))
        if name in ("rcm-helix-6.2", "ucm-word-6.3"):
            jobs.append(Job(name, "paper printed", "paper", 1.0, ("paper.priority=printed",)))
    if quick:
        return [j for j in jobs if j.label == "paper"]
    return jobs


def run_job(job: Job) -> JobResult:
    """Run one job (in a worker process); never raises: errors are reported in the result."""
    from qpucm.exceptions import QpucmError
    from qpucm.scenarios import load_scenario, run_scenario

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
            with dask_client(None, n_jobs) as client:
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


def compare_main(args: Any) -> int:
    """Entry point of ``qpucm compare``."""
    from qpucm.report.markdown import render_report
    from qpucm.scenarios import builtin_names

    names = builtin_names()
    if args.scenario:
        names = [n for n in names if any(p in n for p in args.scenario)]
        if not names:
            from qpucm.exceptions import UnknownNameError

            raise UnknownNameError("scenario pattern", ",".join(args.scenario), builtin_names())
    if args.quick:
        names = [n for n in names if n in QUICK] or names
    jobs = make_jobs(names, args.quick)
    t0 = time.perf_counter()
    results = run_jobs(jobs, args.jobs)
    wall = time.perf_counter() - t0
    out = FsPath(args.out)
    report = render_report(results, wall, quick=args.quick)
    _write_plots(results, out / "plots")
    atomic_write_json(out / "metrics.json", [_result_json(r) for r in results])
    atomic_write_text(out / "report.md", report)
    print(report)
    print(
        f"\nreport written to {out}/report.md ({len(results)} runs, {wall:.1f} s)", file=sys.stderr
    )
    failed = [r for r in results if r.error]
    return 1 if failed else 0


QUICK = ("rcm-helix-6.2", "ucm-word-6.3", "ucm-spiral-straight-7.3")


def make_jobs(names: list[str], quick: bool) -> list[Job]:
    """All jobs of a comparison (the QP's and the stress variants' come from issue 5)."""
    jobs = default_jobs(names, quick)
    try:
        from qpucm.report.variants import extra_jobs
    except ImportError:
        return jobs
    return jobs + extra_jobs(names, quick)


def _result_json(r: JobResult) -> dict[str, Any]:
    return {"job": asdict(r.job), "metrics": r.metrics, "wall_s": r.wall_s, "error": r.error}


def _write_plots(results: list[JobResult], folder: FsPath) -> None:
    from qpucm.viz.plots import plot_comparison

    by_scenario: dict[str, list[JobResult]] = {}
    for r in results:
        if not r.error and not r.job.variant:
            by_scenario.setdefault(r.job.scenario, []).append(r)
    for name, rs in by_scenario.items():
        plot_comparison(name, rs, folder / f"{name}.png")
