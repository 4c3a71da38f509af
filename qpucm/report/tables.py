"""Plain-text and markdown tables of run metrics."""

from __future__ import annotations

from typing import Any


def _f(x: Any, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def run_summary(m: dict[str, Any]) -> str:
    """The summary table ``qpucm run`` prints."""
    ins = m["inside"]
    status = "completed" if m["completed"] else "NOT completed"
    lines = [
        f"scenario {m['scenario']} | controller {m['controller']} | solver {m['solver'] or '-'}"
        f" | {status} ({m['reason']}) | {m['steps']} steps of {m['dt_s']:g} s",
        f"{'inside phase':22s}{'median':>11s}{'mean':>11s}{'std':>11s}{'max':>11s}",
    ]
    for label, key in (
        ("RCM angle (deg)", "rcm_angle_deg"),
        ("lateral (mm)", "lateral_mm"),
        ("PF error (mm)", "pf_error_mm"),
    ):
        s = ins[key]
        lines.append(
            f"{label:22s}" + "".join(f"{_f(s[k]):>11s}" for k in ("median", "mean", "std", "max"))
        )
    st = m["step_time_us"]
    lines.append(
        f"UCM violations {ins['ucm_violations']} | {breaches_cell(m)} | joint-limit "
        f"violations {ins['joint_limit_violations']} | step time median "
        f"{_f(st['median'], 3)} us, p99 {_f(st['p99'], 3)} us"
    )
    first = (m.get("breaches") or {}).get("first")
    if first:
        lines.append(f"first breach: {first}")
    lowered = (m.get("safety") or {}).get("lowered")
    if lowered:
        lines.append(f"safety lowered: {'; '.join(lowered)}")
    return "\n".join(lines)


def breaches_cell(m: dict[str, Any]) -> str:
    """``breaches N`` with the count per constraint (``breaches 765 (membrane 765)``): the
    poses reached in breach of a hard constraint, for any controller; ``breaches -`` when
    the metrics do not say."""
    b = m.get("breaches")
    if not b:
        return "breaches -"
    per = ", ".join(f"{k} {v}" for k, v in b.get("by_constraint", {}).items())
    return f"breaches {b['total']}" + (f" ({per})" if per else "")


def multi_summary(m: dict[str, Any]) -> str:
    """The summary table ``qpucm run`` prints for a run of several instruments (or of one
    among obstacles): every instrument's table, then each clearance's margin (distance
    less the required clearance, mm: ``>= 0`` holds) and its collision steps."""
    status = "completed" if m["completed"] else "NOT completed"
    lines = [f"scenario {m['scenario']} | mode {m['mode']} | {status} | {m['steps']} steps"]
    for name, one in m["instruments"].items():
        lines += ["", f"instrument {name}:", run_summary(one)]
    lines += ["", f"{'clearance':24s}{'min (mm)':>11s}{'median (mm)':>13s}{'collisions':>12s}"]
    for pair, c in m["clearance_mm"].items():
        lines.append(
            f"{pair:24s}{_f(c['min']):>11s}{_f(c['median']):>13s}{c['collision_steps']:>12d}"
        )
    return "\n".join(lines)
