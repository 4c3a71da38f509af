"""The jobs of ``qpucm compare``: the paper's controller and the QP on every scenario, and
the stress variants.

Stress variants are where a soft spring has no guarantee and a hard inequality should show
its worth: faster tips, a narrower hole, a slower loop, a camera, the printed hierarchy.
A job whose resolved configuration equals an earlier job's (a ``Te 0.05 s`` variant of a
scenario already at 0.05 s) is not run again: :func:`plan_jobs` drops it and says so.
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np

from qpucm.report.results import Dropped, Job
from qpucm.scenarios import load_scenario
from qpucm.scenarios.model import Scenario

LAMBDAS = (0.1, 1.0, 10.0)
QUICK = ("rcm-helix-6.2", "ucm-word-6.3", "ucm-spiral-straight-7.3")
UCM_FORMS = ("polyhedral", "damper", "soc")

#: The reliability issue's camera: 20 Hz, 0.05 mm position noise (sigma).
CAMERA = "sensing={rate_hz: 20, noise_position_mm: 0.05}"
#: The QP's safety margin under that camera: 3 sigma (benchmarks/results/noise_margin.md).
CAMERA_MARGIN = "qp.margin_mm=0.15"
#: RCM cannot be held to the monitor's default 1 um on a pose seen through 0.05 mm of noise
#: (both controllers breach it at once): under that camera, RCM is graded to 5 sigma.
CAMERA_RCM_TOLERANCE = "safety.breach_tolerance_mm=0.25"


def plan_jobs(names: list[str], quick: bool) -> tuple[list[Job], list[Dropped]]:
    """Every job of a comparison, in report order, without repeats: (jobs to run, jobs
    dropped because an earlier job has the same controller, solver and resolved scenario)."""
    jobs: list[Job] = []
    dropped: list[Dropped] = []
    seen: dict[Any, Job] = {}
    for job in default_jobs(names, quick) + extra_jobs(names, quick):
        key = (job.controller, job.solver, resolved_config(job_scenario(job)))
        if key in seen:
            dropped.append(Dropped(job, seen[key]))
        else:
            seen[key] = job
            jobs.append(job)
    return jobs, dropped


def job_scenario(job: Job) -> Scenario:
    """The scenario a job runs: its built-in scenario with its lambda and overrides."""
    return load_scenario(job.scenario, [f"gains.lambda={job.lam}", *job.overrides])


def resolved_config(sc: Scenario) -> Any:
    """``sc`` as hashable plain data (SI values, arrays as nested tuples), without the raw
    spec it was parsed from: equal for two spellings of the same configuration."""
    return _plain({f.name: getattr(sc, f.name) for f in fields(sc) if f.name != "spec"})


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return ("array", x.shape, tuple(x.ravel().tolist()))
    if isinstance(x, dict):
        return ("dict", tuple(sorted((str(k), _plain(v)) for k, v in x.items())))
    if isinstance(x, (list, tuple)):
        return tuple(_plain(v) for v in x)
    if isinstance(x, (str, int, float, bool, type(None))):
        return x
    if is_dataclass(x):
        return (type(x).__name__, _plain({f.name: getattr(x, f.name) for f in fields(x)}))
    if hasattr(x, "__dict__"):  # tools and paths: their parameters and derived arrays
        return (type(x).__name__, _plain(vars(x)))
    return (type(x).__name__, id(x))  # unknown: never equal to another object's


def default_jobs(scenarios: list[str], quick: bool) -> list[Job]:
    """The paper's controller at lambda = 0.1, 1, 10 (and the paper's own lambda where it
    differs) on every scenario, plus the printed hierarchy at lambda = 1 where it matters."""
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


def stress_variants(name: str) -> list[tuple[str, tuple[str, ...]]]:
    """(variant name, overrides) for the scenario ``name`` (built-in)."""
    sc = load_scenario(name)
    v = sc.gains.v_tis * 1e3
    out: list[tuple[str, tuple[str, ...]]] = [
        ("v_tis x2", (f"gains.v_tis_mm_s={2 * v:g}",)),
        ("v_tis x4", (f"gains.v_tis_mm_s={4 * v:g}",)),
        ("Te 0.05 s", ("Te_s=0.05",)),
    ]
    inc = sc.incision
    if inc.mode == "ucm":
        d = [1e3 * inc.d_min / 2, 1e3 * inc.d_max / 2, 1e3 * inc.d_cri / 2]
        out.append(
            (
                "d_max / 2",
                (
                    f"incision.d_min_mm={d[0]:g}",
                    f"incision.d_max_mm={d[1]:g}",
                    f"incision.d_cri_mm={d[2]:g}",
                ),
            )
        )
    camera = (CAMERA,) if inc.mode == "ucm" else (CAMERA, CAMERA_RCM_TOLERANCE)
    out.append(("camera 20 Hz", camera))
    return out


def _qp_overrides(overrides: tuple[str, ...]) -> tuple[str, ...]:
    """A QP keeps a margin under d_max when it sees the pose through the noisy camera."""
    return (*overrides, CAMERA_MARGIN) if CAMERA in overrides else overrides


def extra_jobs(names: list[str], quick: bool) -> list[Job]:
    """The QP (weighted, lexicographic, each UCM form) and the stress variants."""
    jobs: list[Job] = []
    for name in names:
        sc = load_scenario(name)
        own = sc.gains.lam
        lams = [1.0] if quick else sorted(set(LAMBDAS) | {own})
        jobs += [Job(name, "qp", "qp", lam) for lam in lams]
        jobs.append(Job(name, "qp lexicographic", "qp", own, ("qp.hierarchy=lexicographic",)))
        if sc.incision.mode == "ucm":
            for form in UCM_FORMS[1:]:
                jobs += [
                    Job(name, f"qp {form}", "qp", lam, (f"qp.ucm_form={form}",)) for lam in lams
                ]
        if sc.path is None:
            continue
        for variant, overrides in stress_variants(name)[: 2 if quick else None]:
            jobs.append(Job(name, "paper", "paper", own, overrides, variant))
            qp_over = _qp_overrides(overrides)
            jobs.append(Job(name, "qp", "qp", own, qp_over, variant))
            if sc.incision.mode == "ucm" and not quick:
                jobs.append(Job(name, "qp soc", "qp", own, (*qp_over, "qp.ucm_form=soc"), variant))
        if not quick:
            jobs.append(
                Job(name, "paper printed", "paper", own, ("paper.priority=printed",), "printed")
            )
    return jobs
