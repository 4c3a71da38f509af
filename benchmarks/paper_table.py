"""Write ``benchmarks/results/paper_vs_qpucm.md``: our figures beside the paper's, per scenario.

Reads the ``metrics.json`` of a ``qpucm compare`` report (default
``benchmarks/results/compare/metrics.json``). The numbers come from that file; the reasons
are ours, written once and kept next to the table.

    python benchmarks/paper_table.py [METRICS_JSON] [OUT_MD]
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from qpucm.io import atomic_write_text
from qpucm.report.markdown import machine_line
from qpucm.report.paper_figures import PAPER

HERE = Path(__file__).resolve().parent
REASONS = {
    "rcm-helix-6.2": (
        "Our PF error sits on the first-order floor kappa v^2 Te / (2|beta|) = 4.39 um of "
        "notes item 13 (the helix median is within 1 % of it); the paper's 22 um is 5x above "
        "that floor, so its path or timing was coarser than its gains imply. The RCM angle "
        "falls with lambda as in Table II; ours is lower because our start is aligned and the "
        "exact hierarchy leaves only the discretisation error."
    ),
    "ucm-word-6.3": (
        "The word is our polyline reconstruction of Fig. 14(a) (2.5 mm letters), the tool's "
        "shaft and arc angle are our choices. Our exact hierarchy drops the spring where its "
        "stiffness is 0 and, where it acts, makes e_rcm decay at alpha lambda: the tool rides "
        "just above d_min (median ~1.03 mm) instead of at d_max as in Table III, and it never "
        "passes d_max at any lambda. The lateral median still falls with lambda. The printed "
        "hierarchy pins the tool near d_cri and stalls: the paper's figures are between the two."
    ),
    "rcm-spiral-7.2": (
        "The paper ran on the real hexapod with a 20 Hz camera; ours is simulated with ideal "
        "sensing on a hexapod model whose actuator speeds (10 mm/s) are placeholders. The "
        "baseline's twist exceeds those speeds, the drive saturates and RCM is lost (hundreds "
        "of limit events); the QP slows the tip instead and keeps RCM within 1 um."
    ),
    "ucm-spiral-straight-7.3": (
        "As for 7.2: simulated, ideal sensing, placeholder speeds. The baseline saturates the "
        "drive and passes d_max; the QP holds ||d|| <= d_max at every step."
    ),
    "ucm-spiral-curved-7.3": (
        "As for 7.2. The paper reports that a larger lambda 'generates poses not reachable'; "
        "our baseline hits the (placeholder) limits already at lambda = 0.5, so we reproduce "
        "the failure but not its threshold. The QP completes with 0 limit violations at every "
        "lambda, 2 included."
    ),
    "outside-6.1": "The paper gives figures only as plots (Fig. 12); no table to compare.",
}
METRICS = (("rcm_angle_deg", "RCM angle (deg)"), ("lateral_mm", "lateral (mm)"),
           ("pf_error_mm", "PF error (mm)"))  # fmt: skip


def _f(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.1e}"


def _triple(s: dict | None) -> str:
    return " / ".join(_f(s.get(k)) for k in ("median", "mean", "std")) if s else "-"


def main(argv: list[str]) -> int:
    src = Path(argv[1]) if len(argv) > 1 else HERE / "results" / "compare" / "metrics.json"
    out = Path(argv[2]) if len(argv) > 2 else HERE / "results" / "paper_vs_qpucm.md"
    runs = json.loads(src.read_text())
    lines = [
        "# Our figures beside the paper's",
        "",
        f"From `{src.relative_to(HERE.parent) if src.is_relative_to(HERE.parent) else src}`; "
        f"table written on {machine_line()}.",
        "Cells are median / mean / std over the inside phase. `paper` is the baseline "
        "(null-space + spring, exact hierarchy), `qp` the QP (polyhedral UCM, daqp).",
    ]
    for name in REASONS:
        rows = [r for r in runs if r["job"]["scenario"] == name and not r["job"]["variant"]
                and r["job"]["label"] in ("paper", "qp") and not r["error"]]  # fmt: skip
        lines += ["", f"## {name}", "", REASONS[name], ""]
        lines += ["| source | lambda | " + " | ".join(t for _, t in METRICS)
                  + " | UCM viol. | limit viol. | completed |", "|" + "---|" * 8]  # fmt: skip
        for lam, figs in sorted(PAPER.get(name, {}).items()):
            cells = " | ".join(_triple(figs.get(k)) for k, _ in METRICS)
            lines.append(f"| **paper (published)** | {lam:g} | {cells} | - | - | - |")
        for r in sorted(rows, key=lambda r: (r["job"]["label"], r["job"]["lam"])):
            ins = r["metrics"]["inside"]
            cells = " | ".join(_triple(ins[k]) for k, _ in METRICS)
            done = "yes" if r["metrics"]["completed"] else "no"
            lines.append(
                f"| {r['job']['label']} | {r['job']['lam']:g} | {cells} | {ins['ucm_violations']} "
                f"| {ins['joint_limit_violations']} | {done} |"
            )
    atomic_write_text(out, "\n".join(lines) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
