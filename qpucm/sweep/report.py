"""``qpucm sweep SPEC --report``: tables and plots of a sweep's stored rows over 1-2 axes.

The spec's ``report:`` section names the x axis (``x``), the axis of the lines (``group``)
and the metrics (flattened ``--json`` names). Every other axis except ``seed`` splits the
lines further; seeds (and any repeat) are aggregated: each cell gives the number of runs,
the mean and the max of every metric, the fraction of runs that completed and the mean
fraction of the path done. Only the rows of the spec's current runs are used.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qpucm.exceptions import ConfigError
from qpucm.io import atomic_write_bytes, atomic_write_text
from qpucm.sweep.runs import expand
from qpucm.sweep.spec import SweepSpec
from qpucm.sweep.store import ResultStore

if TYPE_CHECKING:
    import pandas as pd

#: Metrics shown when the spec names none (those present in the table).
DEFAULT_METRICS = (
    "breaches.total",
    "inside.ucm_violations",
    "inside.lateral_mm.max",
    "inside.pf_error_mm.mean",
)
PROGRESS = "path_progress"
AGGREGATED = ("seed",)


def report_frame(spec: SweepSpec, folder: str | Path) -> pd.DataFrame:
    """The stored rows of the spec's runs (pandas), one per run."""
    hashes = [rc.hash for rc in expand(spec)]
    return ResultStore(folder).read(hashes).to_pandas()


def layout(spec: SweepSpec, columns: list[str]) -> tuple[str | None, list[str], list[str]]:
    """(x column, line columns, metric columns) of the report."""
    axes = [a.key for a in spec.axes]
    x = spec.report.get("x") or next((a for a in axes if a not in AGGREGATED), None)
    groups = [spec.report["group"]] if spec.report.get("group") else []
    groups += [a for a in axes if a not in (x, *groups, *AGGREGATED)]
    metrics = list(spec.report.get("metrics") or [m for m in DEFAULT_METRICS if m in columns])
    missing = [m for m in metrics if m not in columns]
    if missing and len(columns) > 1:
        raise ConfigError("report.metrics", f"not in the results: {', '.join(missing)}")
    return (None if x is None else f"cfg.{x}"), [f"cfg.{g}" for g in groups], metrics


def summarise(df: pd.DataFrame, x: str | None, groups: list[str], metrics: list[str]) -> Any:
    """One row per (groups..., x): runs, mean and max of each metric, completion."""
    import pandas as pd

    keys = [*groups, *([x] if x else [])]
    df = df.copy()
    df["_completed"] = df["completed"].fillna(False).astype(float)
    df["_progress"] = df[PROGRESS] if PROGRESS in df else math.nan
    grouped = df.groupby(keys, sort=True, dropna=False) if keys else [((), df)]
    rows = []
    for key, g in grouped:
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=False))
        row["runs"] = len(g)
        for m in metrics:
            values = pd.to_numeric(g[m], errors="coerce")
            row[f"{m} mean"] = values.mean()
            row[f"{m} max"] = values.max()
            if m.endswith(("violations", "breaches.total")):
                row[f"{m} runs>0"] = int((values > 0).sum())
        row["completed"] = g["_completed"].mean()
        row["path done"] = g["_progress"].mean()
        rows.append(row)
    return pd.DataFrame(rows)


def markdown_table(table: pd.DataFrame) -> str:
    head = "| " + " | ".join(c.removeprefix("cfg.") for c in table.columns) + " |"
    lines = [head, "|" + "---|" * len(table.columns)]
    for _, r in table.iterrows():
        lines.append("| " + " | ".join(_cell(v) for v in r) + " |")
    return "\n".join(lines)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def plot(table: pd.DataFrame, x: str, groups: list[str], metrics: list[str], title: str) -> bytes:
    """PNG: one panel per metric (mean over seeds, max dashed) and the fraction of the path
    done, against ``x``, one line per group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [*metrics, "path done"]
    cols = 2 if len(panels) == 4 else len(panels)
    rows = math.ceil(len(panels) / cols)
    fig, grid = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False)
    axs = [list(grid.flat)]
    parts = table.groupby(groups, sort=True) if groups else [((), table)]
    for key, g in parts:
        key = key if isinstance(key, tuple) else (key,)
        label = ", ".join(
            f"{c.removeprefix('cfg.')}={v}" for c, v in zip(groups, key, strict=False)
        )
        for ax, m in zip(axs[0], panels, strict=False):
            col = m if m == "path done" else f"{m} mean"
            (line,) = ax.plot(g[x], g[col], marker="o", label=label or None)
            if m != "path done":
                ax.plot(g[x], g[f"{m} max"], ls="--", color=line.get_color(), alpha=0.6)
    for ax, m in zip(axs[0], panels, strict=False):
        ax.set_xlabel(x.removeprefix("cfg."))
        ax.set_title(m if m == "path done" else f"{m} (mean; max dashed)", fontsize=9)
        ax.grid(alpha=0.3)
    if groups:
        axs[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def render(spec: SweepSpec, folder: str | Path, png_name: str = "plot.png") -> tuple[str, bytes]:
    """(markdown, PNG bytes; empty without an x axis) of the spec's stored rows."""
    df = report_frame(spec, folder)
    total = len(expand(spec))
    if df.empty:
        raise ConfigError("--report", f"no stored rows of {spec.name!r} in {folder}; run it first")
    x, groups, metrics = layout(spec, list(df.columns))
    table = summarise(df, x, groups, metrics)
    title = spec.report.get("title") or f"sweep {spec.name}"
    png = plot(table, x, groups, metrics, title) if x else b""
    errors = int((df["run.error"].fillna("") != "").sum()) if "run.error" in df else 0
    last = [s for s in ResultStore(folder).sessions() if s.get("sweep") == spec.name][-1:]
    session = (
        f" Last session: {last[0]['done']} runs in {last[0]['wall_s']:.0f} s on "
        f"{last[0]['workers']} workers ({last[0]['scheduler']}; {last[0]['machine']})."
        if last
        else ""
    )
    from qpucm.report.markdown import machine_line

    text = [
        f"# {title}",
        "",
        f"Sweep `{spec.name}`: {len(df)} of {total} runs stored ({errors} with errors), "
        f"{df['run.wall_s'].sum():.0f} s of run time in all."
        + (session or f" Rendered: {machine_line()}."),
        "",
        spec.description.strip(),
        "",
        "Each row aggregates the seeds: the mean and the max of each metric over the runs, "
        "`runs>0` the runs with at least one, `completed` the fraction of runs that completed "
        "and `path done` the mean fraction of the path done.",
        "",
        markdown_table(table),
        "",
    ]
    if png:
        text[-1:] = ["", f"![{spec.name}]({png_name})", ""]
    return "\n".join(text), png


def write_report(
    spec: SweepSpec, folder: str | Path, md: str | Path | None = None, png: str | Path | None = None
) -> Path:
    """Write the report (default ``FOLDER/report/report.md`` and ``plot.png``), atomically;
    returns the markdown path."""
    md_path = Path(md) if md else Path(folder) / "report" / "report.md"
    png_path = Path(png) if png else md_path.with_name("plot.png")
    rel = _relative(png_path, md_path.parent)
    text, image = render(spec, folder, rel)
    if image:
        atomic_write_bytes(png_path, image)
    atomic_write_text(md_path, text)
    return md_path


def _relative(path: Path, start: Path) -> str:
    import os

    return os.path.relpath(path.resolve(), start.resolve())
