"""The markdown report of ``qpucm compare``: tables laid out like Tables II and III."""

from __future__ import annotations

import platform
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any

from qpucm.report.paper_figures import paper_figures

if TYPE_CHECKING:
    from qpucm.report.compare import JobResult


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

    from qpucm import __version__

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


def render_report(results: list[JobResult], wall_s: float, quick: bool = False) -> str:
    lines = [
        "# qpucm compare" + (" (quick)" if quick else ""),
        "",
        f"Machine: {machine_line()}. {len(results)} runs in {wall_s:.1f} s.",
        "",
        "Each cell is median / mean / std over the inside phase; `paper` columns are the "
        "published figures (Tables II, III and Sec. 7). Lateral is the true ||d_rcm||; "
        "UCM violations count steps with lateral > d_max + 1e-3 mm, measured on the true pose. "
        "In the `camera 20 Hz` variant (0.05 mm noise) the QP keeps a 0.15 mm margin under "
        "d_max (3 sigma, see benchmarks/results/noise_margin.md); the paper's spring has none.",
    ]
    lines += ["", *_ucm_headline(results)]
    by_scenario: dict[str, list[JobResult]] = {}
    for r in results:
        by_scenario.setdefault(r.job.scenario, []).append(r)
    for name, rs in by_scenario.items():
        lines += ["", f"## {name}", "", *_table(name, rs)]
        lines += [f"![{name}](plots/{name}.png)"]
    errors = [r for r in results if r.error]
    if errors:
        lines += ["", "## Runs that could not start", ""]
        lines += [f"- {r.job.scenario} {r.job.label} lambda={r.job.lam}: {r.error}" for r in errors]
    return "\n".join(lines) + "\n"


def _ucm_headline(results: list[JobResult]) -> list[str]:
    """UCM rows: the paper's published lateral median, our baseline's and the QPs' violations."""
    rows: dict[tuple[str, str, float], dict[str, Any]] = {}
    for r in results:
        if r.error or r.metrics.get("d_bounds_mm", [0, 0, 0])[1] <= 0:
            continue
        key = (r.job.scenario, r.job.variant or "-", r.job.lam)
        row = rows.setdefault(key, {})
        row[r.job.label] = r.metrics["inside"]["ucm_violations"]
        row.setdefault("d_max", r.metrics["d_bounds_mm"][1])
        if r.job.label == "qp" or "lat_qp" not in row:
            row["lat_qp" if r.job.label.startswith("qp") else "lat_paper"] = r.metrics["inside"][
                "lateral_mm"
            ]["max"]
    if not rows:
        return []
    labels = sorted(
        {k for row in rows.values() for k in row if k not in ("d_max", "lat_qp", "lat_paper")}
    )
    out = [
        "## UCM at a glance: steps beyond d_max",
        "",
        "| scenario | variant | lambda | d_max (mm) | paper's published lateral median (mm) | "
        + " | ".join(f"{lb} violations" for lb in labels)
        + " |",
        "|" + "---|" * (5 + len(labels)),
    ]
    for (name, variant, lam), row in rows.items():
        fig = paper_figures(name, lam) if variant == "-" else None
        pub = _g(fig["lateral_mm"]["median"]) if fig and "lateral_mm" in fig else "-"
        cells = " | ".join(str(row.get(lb, "")) for lb in labels)
        out.append(f"| {name} | {variant} | {lam:g} | {_g(row['d_max'])} | {pub} | {cells} |")
    return out


_HEAD = (
    "| controller | variant | lambda | completed | RCM angle (deg) | paper | lateral (mm) | "
    "paper | lateral max | PF error (mm) | paper | UCM viol. | limit viol. | step (us) |"
)


def _table(name: str, rs: list[JobResult]) -> list[str]:
    rows = [_HEAD, "|" + "---|" * 14]
    for r in rs:
        if r.error:
            continue
        m, ins = r.metrics, r.metrics["inside"]
        fig = (
            paper_figures(name, r.job.lam) if not r.job.variant and r.job.label == "paper" else None
        )
        fig = fig or {}
        done = "yes" if m["completed"] else f"no ({m['reason']}, {_pct(m)})"
        rows.append(
            f"| {r.job.label} | {r.job.variant or '-'} | {r.job.lam:g} | {done} | "
            f"{_triple(ins['rcm_angle_deg'], 4)} | {_triple(fig.get('rcm_angle_deg'))} | "
            f"{_triple(ins['lateral_mm'])} | {_triple(fig.get('lateral_mm'))} | "
            f"{_g(ins['lateral_mm']['max'])} | {_triple(ins['pf_error_mm'], 4)} | "
            f"{_triple(fig.get('pf_error_mm'))} | {ins['ucm_violations']} | "
            f"{ins['joint_limit_violations']} | {_g(m['step_time_us']['median'], 0)} |"
        )
    return rows


def _pct(m: dict[str, Any]) -> str:
    p = m.get("path_progress")
    return (
        "-"
        if p is None
        else f"{100 * p:.0f}% of the path, stalled at s = {m.get('stall_s_mm', 0):.1f} mm"
    )
