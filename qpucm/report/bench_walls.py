"""``qpucm bench``'s rows of the built-in constraints beyond the main incision (issue 25):
a second wall, a canal, a cone of directions, the lexicographic hierarchy and UCM's damper
form, each against
the ideal robot's default step (``ucm-word-6.3``, compiled, DAQP), in turns in one process.
The target, each <= 2.5x that step, and the figures are :mod:`qpucm.report.bench_report`'s."""

from __future__ import annotations

from typing import Any

from qpucm.report.bench_rows import RowSpec, Scene

#: The default step of the ideal robot, which the others are measured against.
BASE = Scene("ideal", "ucm-word-6.3")
#: The scenarios with built-in walls (each its own robot's: all the ideal robot).
WALL_SCENARIOS = ("ucm-two-walls", "ucm-canal", "ucm-cone")
LEXICOGRAPHIC = "qp.hierarchy=lexicographic"
DAMPER = "qp.ucm_form=damper"
#: The variants of the word, by the override that makes each.
VARIANTS = {LEXICOGRAPHIC: "lexicographic", DAMPER: "damper"}


def mark_variants(rows: list[dict[str, Any]], specs: list[RowSpec]) -> list[dict[str, Any]]:
    """``rows`` (of ``specs``, in order) with the word's variants named."""
    for row, spec in zip(rows, specs, strict=True):
        row["variant"] = next((VARIANTS[o] for o in spec.extra if o in VARIANTS), "")
    return rows


def wall_specs() -> list[RowSpec]:
    """The rows: the default step, each wall's scenario (the engine ``auto`` picks), the
    word's variants (the lexicographic hierarchy, the damper form)."""
    specs = [RowSpec(BASE, "qp", "daqp", "auto")]
    specs += [RowSpec(Scene("ideal", name), "qp", "daqp", "auto") for name in WALL_SCENARIOS]
    specs += [RowSpec(BASE, "qp", "daqp", "auto", (variant,)) for variant in VARIANTS]
    return specs


def label(row: dict[str, Any]) -> str:
    """A row's name in the figures and the table: its scenario and variant."""
    return row["scenario"] + (f" ({row['variant']})" if row.get("variant") else "")
