"""``qpucm bench``'s rows of the built-in constraints beyond the main incision (issue 25):
a second wall, a canal, a cone of directions, and the lexicographic hierarchy, each against
the ideal robot's default step (``ucm-word-6.3``, compiled, DAQP), in turns in one process.
The target: each <= 2.5x that step."""

from __future__ import annotations

import math
from typing import Any

from qpucm.report.bench_rows import RowSpec, Scene

#: The default step of the ideal robot, which the others are measured against.
BASE = Scene("ideal", "ucm-word-6.3")
#: The scenarios with built-in walls (each its own robot's: all the ideal robot).
WALL_SCENARIOS = ("ucm-two-walls", "ucm-canal", "ucm-cone")
LEXICOGRAPHIC = "qp.hierarchy=lexicographic"
#: A row's ratio to the default step is met at or below this.
LIMIT = 2.5


def mark_variants(rows: list[dict[str, Any]], specs: list[RowSpec]) -> list[dict[str, Any]]:
    """``rows`` (of ``specs``, in order) with the lexicographic one named."""
    for row, spec in zip(rows, specs, strict=True):
        row["variant"] = "lexicographic" if LEXICOGRAPHIC in spec.extra else ""
    return rows


def wall_specs() -> list[RowSpec]:
    """The rows: the default step, each wall's scenario (the engine ``auto`` picks), the
    lexicographic hierarchy on the word."""
    specs = [RowSpec(BASE, "qp", "daqp", "auto")]
    specs += [RowSpec(Scene("ideal", name), "qp", "daqp", "auto") for name in WALL_SCENARIOS]
    specs.append(RowSpec(BASE, "qp", "daqp", "auto", (LEXICOGRAPHIC,)))
    return specs


def _label(row: dict[str, Any]) -> str:
    return row["scenario"] + (f" ({row['variant']})" if row.get("variant") else "")


def _median(row: dict[str, Any]) -> float:
    return float(row["step_us"]["median"]) if row.get("steps") else math.nan


def wall_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Each row's median over the default step's (same run), with the engine it ran on."""
    if not rows:
        return {}
    base = _median(rows[0])
    return {
        _label(r): {"step_us": _median(r), "over_default": _median(r) / base,
                    "engine_used": r.get("engine_used") or "?"}
        for r in rows[1:]
    }  # fmt: skip


def wall_targets(figures: dict[str, Any]) -> list[dict[str, Any]]:
    """One target line per row (met at <= :data:`LIMIT`)."""
    out = []
    for label, f in figures.items():
        x = f["over_default"]
        what = (
            f"{label} / the ideal robot's default step (ucm-word-6.3), medians, engine "
            f"{f['engine_used']}"
        )
        if not math.isfinite(x):
            out.append({"target": what, "figure": None, "met": None, "text": "not measured"})
            continue
        met = x <= LIMIT
        word = "met" if met else "NOT met"
        text = f"{word}: {x:.3g} (target <= {LIMIT:g})"
        out.append({"target": what, "figure": x, "met": met, "text": text})
    return out


def wall_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The markdown section of the rows."""
    if not rows:
        return []
    base = _median(rows[0])
    lines = [
        "## Walls, canal, cone and the lexicographic hierarchy (issue 25; us)", "",
        "In turns in one process; `auto` runs the compiled step where it can. Ratio: the "
        "row's median over the first row's (the ideal robot's default step).", "",
        "| scenario | engine used | run | steps | step median | p90 | p99 | ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        s = r["step_us"]
        lines.append(
            f"| {_label(r)} | {r.get('engine_used') or '-'} | {r['run']} | {r.get('steps', 0)} "
            f"| {s['median']:.1f} | {s['p90']:.1f} | {s['p99']:.1f} | {_median(r) / base:.2f} |"
        )
    return [*lines, ""]
