"""``benchmarks/results/paper_vs_qpucm.md``: our figures beside the paper's, per scenario,
every figure (tables and the reasons' prose) from the committed ``metrics.json``.

The reasons are ours, written once here; where they quote a figure it comes from the runs
(or, for the helix's PF floor and the hexapod's speed limits, from the scenario and robot
files), and where they state a trend or a bound the run data decide which words are used.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from qpucm.report.figures_data import (
    COMPARE_DIR,
    Results,
    Run,
    count,
    lam_text,
    pct,
    sig,
    span,
    trend,
    um,
)
from qpucm.report.paper_figures import PAPER, paper_figures

PAPER_VS = Path("benchmarks") / "results" / "paper_vs_qpucm.md"
SCENARIOS = (
    "rcm-helix-6.2",
    "ucm-word-6.3",
    "rcm-spiral-7.2",
    "ucm-spiral-straight-7.3",
    "ucm-spiral-curved-7.3",
    "outside-6.1",
)
METRICS = (("rcm_angle_deg", "RCM angle (deg)"), ("lateral_mm", "lateral (mm)"),
           ("pf_error_mm", "PF error (mm)"))  # fmt: skip


def _f(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.1e}"


def _triple(s: dict | None) -> str:
    return " / ".join(_f(s.get(k)) for k in ("median", "mean", "std")) if s else "-"


def _base(res: Results, name: str, label: str) -> list[Run]:
    return res.by_lam(name, label) if res.select(name, [label]) else []


def _limits_text(runs: list[Run]) -> str:
    return f"{span((r.limits for r in runs), count)} limit events a run"


def _helix(res: Results, name: str) -> str:
    paper = _base(res, name, "paper")
    floor = res.helix_floor_mm(name)
    head = res.one(name, "paper")
    med = head.stat("pf_error_mm", "median")
    published = paper_figures(name, head.lam) or {}
    pub_pf = (published.get("pf_error_mm") or {}).get("median")
    means = [r.stat("rcm_angle_deg", "mean") for r in paper]
    pub = [(paper_figures(name, r.lam) or {}).get("rcm_angle_deg", {}).get("mean") for r in paper]
    lower = [r.lam for r, m, p in zip(paper, means, pub, strict=True) if p is not None and m < p]
    other = [r.lam for r, p in zip(paper, pub, strict=True) if p is not None and r.lam not in lower]
    text = (
        f"Our PF error sits on the first-order floor kappa v^2 Te / (2|beta|) = {um(floor)} um "
        f"of notes item 13 (the helix median, {um(med)} um, is within "
        f"{100 * abs(med - floor) / floor:.0f} % of it)"
    )
    if pub_pf:
        text += (
            f"; the paper's {um(pub_pf)} um is {pub_pf / floor:.0f}x that floor, so its path or "
            "timing was coarser than its gains imply"
        )
    pub_vals = [float(p) for p in pub if p is not None]
    text += f". The RCM angle {trend(means)} with lambda"
    if len(pub_vals) == len(means) and trend(pub_vals) == trend(means):
        text += " as in Table II"
    if lower:
        at = "every lambda" if not other else f"lambda = {', '.join(map(lam_text, lower))}"
        text += (
            f"; our mean is lower at {at} because our start is aligned and the exact "
            "hierarchy leaves only the discretisation error"
        )
    if lower and other:
        text += (
            f" (at lambda = {', '.join(map(lam_text, other))} the paper prints a mean of "
            + ", ".join(_f(p) for r, p in zip(paper, pub, strict=True) if r.lam in other)
            + " deg, rounded)"
        )
    return text + "."


def _word(res: Results, name: str) -> str:
    paper = _base(res, name, "paper")
    d_min, d_max, d_cri = (float(x) for x in paper[0].m["d_bounds_mm"])
    medians = [r.stat("lateral_mm", "median") for r in paper]
    viol = max(r.ucm for r in paper)
    near = all(d_min <= m < (d_min + d_max) / 2 for m in medians)
    letters = sig(float((res.spec(name).get("path") or {}).get("height_mm", float("nan"))))
    text = (
        f"The word is our polyline reconstruction of Fig. 14(a) ({letters} mm letters), the tool's "
        "shaft and arc angle are our choices. Our exact hierarchy drops the spring where its "
        "stiffness is 0 and, where it acts, makes e_rcm decay at alpha lambda: the tool rides "
        f"{'just above d_min' if near else 'between d_min and d_max'} (lateral median "
        f"{span(medians, sig)} mm, d_min {sig(d_min)}, d_max {sig(d_max)} mm) instead of at "
        "d_max as in Table III, and it "
        + (
            "never passes d_max at any lambda"
            if viol == 0
            else f"passes d_max (up to {count(viol)} steps)"
        )  # fmt: skip
        + f". The lateral median {trend(medians)} with lambda."
    )
    printed = res.select(name, ["paper printed"])
    if printed:
        p = printed[0]
        med = p.stat("lateral_mm", "median")
        where = (
            "past d_cri"
            if med > d_cri
            else "between d_max and d_cri"
            if med > d_max
            else ("within d_max")
        )
        text += (
            f" The printed hierarchy holds the tool {where} (lateral median {sig(med)} mm, "
            f"d_cri {sig(d_cri)} mm, {count(p.ucm)} steps past d_max) and "
            + ("completes" if p.completed else f"stalls at {pct(p.m['path_progress'])} of the path")
        )
        pubs = [
            (paper_figures(name, r.lam) or {}).get("lateral_mm", {}).get("median") for r in paper
        ]
        lo, hi = min(medians), med
        if pubs and all(x is not None and lo < x < hi for x in pubs):
            text += f": the paper's medians ({span(pubs, sig)} mm) are between the two"
        text += "."
    return text


def _hexapod_intro(res: Results) -> str:
    return f"whose actuator speeds ({span(res.hexapod_speeds_mm_s(), sig)} mm/s) are placeholders"


def _spiral(res: Results, name: str) -> str:
    paper, qp = _base(res, name, "paper"), _base(res, name, "qp")
    lat = max(r.stat("lateral_mm", "max") for r in qp)
    saturates = min(r.limits for r in paper) > 0
    return (
        "The paper ran on the real hexapod with a 20 Hz camera; ours is simulated with ideal "
        f"sensing on a hexapod model {_hexapod_intro(res)}. "
        + (
            "The baseline's twist exceeds those speeds, the drive saturates and RCM is lost "
            if saturates
            else "The baseline "
        )
        + f"({_limits_text(paper)}, lateral up to "
        f"{sig(max(r.stat('lateral_mm', 'max') for r in paper), 2)} mm); the QP "
        f"{'slows the tip instead and ' if saturates else ''}keeps RCM within {sig(lat * 1e3, 2)} "
        f"um ({span((r.limits for r in qp), count)} limit events)."
    )


def _straight(res: Results, name: str) -> str:
    paper, qp = _base(res, name, "paper"), _base(res, name, "qp")
    q = max(r.ucm for r in qp)
    return (
        "As for 7.2: simulated, ideal sensing, placeholder speeds. The baseline "
        f"{'saturates the drive' if min(r.limits for r in paper) > 0 else 'stays within'} "
        f"({_limits_text(paper)}) and passes d_max in {span((r.ucm for r in paper), count)} "
        "steps a run; the QP "
        + ("holds ||d|| <= d_max at every step" if q == 0 else f"passes it in up to {q} steps")
        + "."
    )


def _curved(res: Results, name: str) -> str:
    paper, qp = _base(res, name, "paper"), _base(res, name, "qp")
    hit = [r.lam for r in paper if r.limits > 0]
    pub = sorted(PAPER.get(name, {}))
    text = "As for 7.2. The paper reports that a larger lambda 'generates poses not reachable'"
    if hit:
        first = min(hit)
        smallest = " (the smallest we run)" if first == min(r.lam for r in paper) else ""
        text += (
            f" (its figures are at lambda = {', '.join(lam_text(x) for x in pub)}); our "
            f"baseline hits the (placeholder) limits already at lambda = {lam_text(first)}"
            f"{smallest}, {_limits_text(paper)}, so we reproduce the failure but not its "
            "threshold"
        )
    lim = max(r.limits for r in qp)
    done = all(r.completed for r in qp)
    text += (
        f". The QP {'completes' if done else 'runs'} with {count(lim)} limit violations at "
        f"every lambda ({', '.join(lam_text(r.lam) for r in qp)})."
    )
    return text


def _outside(res: Results, name: str) -> str:
    return "The paper gives figures only as plots (Fig. 12); no table to compare."


REASONS = {
    "rcm-helix-6.2": _helix,
    "ucm-word-6.3": _word,
    "rcm-spiral-7.2": _spiral,
    "ucm-spiral-straight-7.3": _straight,
    "ucm-spiral-curved-7.3": _curved,
    "outside-6.1": _outside,
}


def _table(res: Results, name: str) -> list[str]:
    lines = [
        "| source | lambda | " + " | ".join(t for _, t in METRICS)
        + " | UCM viol. | limit viol. | completed |",
        "|" + "---|" * 8,
    ]  # fmt: skip
    for lam, figs in sorted(PAPER.get(name, {}).items()):
        cells = " | ".join(_triple(figs.get(k)) for k, _ in METRICS)
        lines.append(f"| **paper (published)** | {lam:g} | {cells} | - | - | - |")
    rows = [r for r in res.select(name, ["paper", "qp"])]
    for r in sorted(rows, key=lambda r: (r.label, r.lam)):
        ins: dict[str, Any] = r.inside
        cells = " | ".join(_triple(ins.get(k)) for k, _ in METRICS)
        lines.append(
            f"| {r.label} | {r.lam:g} | {cells} | {r.ucm} | {r.limits} | "
            f"{'yes' if r.completed else 'no'} |"
        )
    return lines


def render_paper_vs(res: Results) -> str:
    """The whole of ``paper_vs_qpucm.md``."""
    lines = [
        "# Our figures beside the paper's",
        "",
        f"Generated by `python -m qpucm.report.readme_figures` from "
        f"`{(COMPARE_DIR / 'metrics.json').as_posix()}` (the compare run of "
        f"{res.compare_machine}).",
        "Cells are median / mean / std over the inside phase. `paper` is the baseline "
        "(null-space + spring, exact hierarchy), `qp` the QP (polyhedral UCM, daqp).",
    ]
    for name in SCENARIOS:
        if not res.select(name):
            continue
        lines += ["", f"## {name}", "", REASONS[name](res, name), ""]
        lines += _table(res, name)
    return "\n".join(lines) + "\n"
