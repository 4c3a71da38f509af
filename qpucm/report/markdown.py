"""The markdown report of ``qpucm compare``: a headline table, then tables laid out like
Tables II and III.

Every row says how much of the path its run covered and why it stopped, when it did. Rows of
one controller whose metrics are identical (timings aside) for several lambdas are printed
once, with the reason; jobs dropped as repeats of another job are listed.
"""

from __future__ import annotations

import platform
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any

from qpucm.exceptions import QpucmError
from qpucm.report.paper_figures import paper_figures
from qpucm.report.results import Dropped, Job, JobResult, metric, outcome
from qpucm.scenarios.model import load_scenario

#: Why a QP's runs under UCM do not depend on lambda (the collapse itself is decided by
#: comparing the metrics; this only explains it).
UCM_QP_LAMBDA = (
    "λ enters only the RCM and alignment equalities, and a QP run under UCM, inside the "
    "hole, has neither"
)
SAME_METRICS = "λ changes none of the metrics reported here"


def _g(x: Any, d: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and x != 0 and abs(x) < 10 ** (-d):
        return f"{x:.1e}"
    return f"{x:.{d}f}" if isinstance(x, float) else str(x)


def _triple(s: dict[str, Any] | None, d: int = 3) -> str:
    if not s:
        return "-"
    return " / ".join(_g(s.get(k), d) for k in ("median", "mean", "std"))


def machine_line() -> str:
    """Date, CPU, Python and package versions, for committed results."""
    import numpy
    import pinocchio

    from qpucm.version import __version__

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        if names:
            cpu = f"{names[0]} ({len(names)} cores)"
    except OSError:
        pass
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"{now}; CPU {cpu}; Python {platform.python_version()}; qpucm {__version__}; "
        f"numpy {numpy.__version__}; pinocchio {pinocchio.__version__}"
    )


@dataclass(frozen=True)
class Row:
    """One table row: the runs of one job family whose metrics are identical (timings aside).

    Attributes:
        results: the runs, in job order (one unless collapsed); the row shows the first.
        why: the reason the runs are identical, "" for a single run.
    """

    results: tuple[JobResult, ...]

    @property
    def first(self) -> JobResult:
        return self.results[0]

    @property
    def lams(self) -> tuple[float, ...]:
        return tuple(r.job.lam for r in self.results)

    @property
    def lam_text(self) -> str:
        return ", ".join(f"{lam:g}" for lam in self.lams)

    @property
    def why(self) -> str:
        if len(self.results) == 1:
            return ""
        j = self.first.job
        return UCM_QP_LAMBDA if j.controller == "qp" and _is_ucm(self.first) else SAME_METRICS


def _is_ucm(r: JobResult) -> bool:
    return bool(metric(r.metrics, "d_bounds_mm", default=[0, 0, 0])[1] > 0)


def collapse(results: Sequence[JobResult]) -> list[Row]:
    """Rows of the runs that started, in report order (scenario, then its base runs before
    each variant, then job order); runs of the same job but lambda with identical outcomes
    (:func:`~qpucm.report.results.outcome`) share a row."""
    clusters: list[list[JobResult]] = []
    by_family: dict[tuple[Any, ...], list[list[JobResult]]] = {}
    for r in results:
        if r.error:
            continue
        j = r.job
        family = (j.scenario, j.label, j.variant, j.controller, j.overrides, j.solver)
        same = outcome(r.metrics)
        for cluster in by_family.setdefault(family, []):
            if outcome(cluster[0].metrics) == same:
                cluster.append(r)
                break
        else:
            by_family[family].append([r])
            clusters.append(by_family[family][-1])
    rank = _variant_rank([r.job for r in results])
    order = sorted(range(len(clusters)), key=lambda i: (*rank(clusters[i][0].job), i))
    return [Row(tuple(clusters[i])) for i in order]


def by_scenario(rows: Sequence[Row]) -> dict[str, list[Row]]:
    """``rows`` grouped by scenario, in order."""
    out: dict[str, list[Row]] = {}
    for row in rows:
        out.setdefault(row.first.job.scenario, []).append(row)
    return out


def _variant_rank(jobs: list[Job]) -> Any:
    """Sort key: scenario, then the base runs, then each variant in order of appearance."""
    first: dict[tuple[str, str], int] = {}
    for j in jobs:
        first.setdefault((j.scenario, j.variant), len(first))
    return lambda j: (j.scenario, 0 if not j.variant else 1 + first[(j.scenario, j.variant)])


class _Notes:
    """Footnotes of one table: the reasons rows were collapsed, numbered as they appear."""

    def __init__(self) -> None:
        self.reasons: list[str] = []

    @staticmethod
    def mark(i: int) -> str:
        return "¹²³⁴⁵⁶⁷⁸⁹"[i] if i < 9 else f"[{i + 1}]"

    def lam_cell(self, row: Row) -> str:
        lams = row.lam_text
        if not row.why:
            return lams
        if row.why not in self.reasons:
            self.reasons.append(row.why)
        return f"{lams} (identical{self.mark(self.reasons.index(row.why))})"

    def lines(self) -> list[str]:
        return [
            f"{self.mark(i)} Identical metrics (timings aside) for these λ: {why}."
            for i, why in enumerate(self.reasons)
        ]


def progress_cell(m: dict[str, Any]) -> str:
    """The fraction of the path the run reached, e.g. ``33 %`` (``-`` without a path)."""
    p = m.get("path_progress")
    return "-" if p is None else f"{100 * p:.0f} %"


def stop_cell(m: dict[str, Any]) -> str:
    """``-`` for a run that completed, else why it ended."""
    return "-" if m.get("completed") else str(m.get("reason", "?"))


def render_report(
    results: list[JobResult],
    wall_s: float,
    quick: bool = False,
    dropped: Sequence[Dropped] = (),
    plots: bool = True,
    runs: int | None = None,
) -> str:
    """The whole report; ``plots``: link ``plots/<scenario>.png`` under each table; ``runs``
    the runs that ``wall_s`` covers and ``metrics.json`` holds (default: ``results``')."""
    lines = [
        "# qpucm compare" + (" (quick)" if quick else ""),
        "",
        f"Machine: {machine_line()}. {len(results) if runs is None else runs} runs in "
        f"{wall_s:.1f} s.",
        "",
        "Each cell is median / mean / std over the inside phase; `paper` columns are the "
        "published figures (Tables II, III and Sec. 7). Lateral is the true ||d_rcm||; "
        "UCM violations count steps with lateral > d_max + 1e-3 mm, measured on the true pose; "
        "breaches count the true-constraint breaches of the monitor (`-`: not measured). "
        "`path done` is the farthest point of the path reached, as a fraction of its length; "
        "`path skipped` the longest stretch of path the tip never came near. "
        "In the `camera 20 Hz` variant (0.05 mm noise) the QP keeps a 0.15 mm margin under "
        "d_max (3 sigma, see benchmarks/results/noise_margin.md); the paper's spring has none. "
        "The monitor grades every hard constraint at the pose the robot reached with a "
        "tolerance of 0.001 mm; under the camera, RCM is graded to 0.25 mm (5 sigma), as no "
        "controller can hold 1 um on a pose it sees through 0.05 mm of noise. The QP stops at "
        "its first breach; the paper's controller records its breaches and goes on.",
    ]
    lines += ["", *headline(results, dropped)]
    for name, rows in by_scenario(collapse(results)).items():
        lines += ["", f"## {name}", "", *_extra_note(name), *_table(rows)]
        lines += [f"![{name}](plots/{name}.png)"] if plots else []
    lines += ["", *skipped_lines(results)]
    errors = [r for r in results if r.error]
    if errors:
        lines += ["", "## Runs that could not start", ""]
        lines += [f"- {r.job.scenario} {r.job.label} lambda={r.job.lam}: {r.error}" for r in errors]
    return "\n".join(lines) + "\n"


def _extra_note(name: str) -> list[str]:
    """For a scenario with constraints of its own: the paper's scheme has no equivalent."""
    try:
        specs = load_scenario(name).constraints
    except QpucmError:
        return []
    if not specs:
        return []
    names = ", ".join(str(s.get("name", s.get("type"))) for s in specs)
    return [
        f"This scenario adds constraints of its own ({names}). The paper's controller has no "
        "equivalent of them: it runs without them, and the monitor grades them all the same "
        "(its `breaches`).",
        "",
    ]


#: A stretch of path farther than this from the tip's trace counts as skipped, mm.
SKIPPED_MM = 0.05


def skipped_lines(results: Sequence[JobResult]) -> list[str]:
    """Which runs leave a stretch of path unvisited (``path_skipped_mm`` > 0.05), and why."""
    bad = [
        r
        for r in results
        if not r.error and (metric(r.metrics, "inside", "path_skipped_mm") or 0.0) > SKIPPED_MM
    ]
    out = ["## Path skipped", ""]
    if not bad:
        return out + [f"Every run came within {SKIPPED_MM} mm of every point of its path."]
    out += [
        f"{len(bad)} of {len(results)} runs leave a stretch of path farther than {SKIPPED_MM} "
        "mm from the tip's trace. Where the run completed, the projection did not jump (it "
        "advances at most twice the tip's step): the tip itself ran farther than 0.05 mm off "
        "the path along that stretch, as its PF max shows; the others stopped first.",
        "",
        "| scenario | variant | controller | lambda | path skipped (mm) | PF max (mm) | why |",
        "|" + "---|" * 7,
    ]
    for r in bad:
        m = r.metrics
        pf_max = metric(m, "inside", "pf_error_mm", "max")
        why = (
            f"the tip ran up to {_g(pf_max)} mm off the path"
            if m["completed"]
            else (f"stopped at {_pct(m)}: {m['reason']}")
        )
        out.append(
            f"| {r.job.scenario} | {r.job.variant or '-'} | {r.job.label} | {r.job.lam:g} | "
            f"{_g(metric(m, 'inside', 'path_skipped_mm'))} | {_g(pf_max)} | {why} |"
        )
    return out


def headline(results: Sequence[JobResult], dropped: Sequence[Dropped] = ()) -> list[str]:
    """The UCM runs at a glance: steps beyond d_max and breaches, each with the fraction of
    the path covered and the stop, if any; then the jobs not run as repeats."""
    rows = [r for r in collapse(results) if _is_ucm(r.first)]
    out: list[str] = []
    if rows:
        notes = _Notes()
        out += [
            "## UCM at a glance: steps beyond d_max, with the path covered",
            "",
            "| scenario | variant | controller | lambda | d_max (mm) | paper's published "
            "lateral median (mm) | lateral max (mm) | UCM viol. | breaches | path skipped (mm) "
            "| path done | stop |",
            "|" + "---|" * 12,
        ]
        for row in rows:
            r = row.first
            m = r.metrics
            fig = _published(row) or {}
            pub = metric(fig, "lateral_mm", "median")
            out.append(
                f"| {r.job.scenario} | {r.job.variant or '-'} | {r.job.label} | "
                f"{notes.lam_cell(row)} | {_g(m['d_bounds_mm'][1])} | "
                f"{_g(pub)} | "
                f"{_g(metric(m, 'inside', 'lateral_mm', 'max'))} | "
                f"{metric(m, 'inside', 'ucm_violations', default='-')} | {_breaches(m)} | "
                f"{_g(metric(m, 'inside', 'path_skipped_mm'))} | {progress_cell(m)} | "
                f"{stop_cell(m)} |"
            )
        out += ["", *notes.lines()] if notes.reasons else []
    if dropped:
        out += ["", *dropped_lines(dropped)]
    return out


def _published(row: Row) -> dict[str, Any] | None:
    """The paper's figures beside a row of our baseline on the scenario as built."""
    j = row.first.job
    if len(row.lams) > 1 or j.variant or j.label != "paper":
        return None
    return paper_figures(j.scenario, j.lam)


def _breaches(m: dict[str, Any]) -> str:
    return str(metric(m, "breaches", "total", default="-"))


def dropped_lines(dropped: Sequence[Dropped]) -> list[str]:
    """One line per (scenario, variant) of the jobs not run: their resolved configuration
    equals an earlier job's."""
    groups: dict[tuple[str, str], list[Dropped]] = {}
    for d in dropped:
        groups.setdefault((d.job.scenario, d.job.variant or "-"), []).append(d)
    out = ["Not run, as their resolved configuration equals an earlier run's:"]
    for (name, variant), ds in groups.items():
        same = "; ".join(f"{d.job.label} λ={d.job.lam:g} = {_describe(d.same_as)}" for d in ds)
        out.append(f"- {name}, variant {variant}: {same}")
    return out


def _describe(j: Job) -> str:
    return f"{j.label} λ={j.lam:g}" + (f" ({j.variant})" if j.variant else " (base run)")


_HEAD = (
    "| controller | variant | lambda | completed | RCM angle (deg) | paper | lateral (mm) | "
    "paper | lateral max | PF error (mm) | paper | UCM viol. | breaches | path skipped (mm) | "
    "limit viol. | step (us) |"
)


def _table(rows: list[Row]) -> list[str]:
    notes = _Notes()
    out = [_HEAD, "|" + "---|" * 16]
    for row in rows:
        r = row.first
        m, ins = r.metrics, r.metrics["inside"]
        fig = _published(row) or {}
        done = "yes" if m["completed"] else f"no ({m['reason']}, {_pct(m)})"
        out.append(
            f"| {r.job.label} | {r.job.variant or '-'} | {notes.lam_cell(row)} | {done} | "
            f"{_triple(ins['rcm_angle_deg'], 4)} | {_triple(fig.get('rcm_angle_deg'))} | "
            f"{_triple(ins['lateral_mm'])} | {_triple(fig.get('lateral_mm'))} | "
            f"{_g(ins['lateral_mm']['max'])} | {_triple(ins['pf_error_mm'], 4)} | "
            f"{_triple(fig.get('pf_error_mm'))} | {ins['ucm_violations']} | {_breaches(m)} | "
            f"{_g(metric(ins, 'path_skipped_mm'))} | {ins['joint_limit_violations']} | "
            f"{_g(m['step_time_us']['median'], 0)} |"
        )
    return out + (["", *notes.lines(), ""] if notes.reasons else [])


def _pct(m: dict[str, Any]) -> str:
    p = m.get("path_progress")
    return (
        "-"
        if p is None
        else f"{100 * p:.0f}% of the path, stalled at s = {m.get('stall_s_mm', 0):.1f} mm"
    )
