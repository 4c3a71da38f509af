"""The margin / noise / violations trade-off of the QP under a noisy camera (issue 7).

For ``ucm-spiral-straight-7.3`` (hexapod, d_max 0.75 mm, Te 50 ms), the QP runs with the
camera of :mod:`qpucm.sensing` (20 Hz) at several noise levels and safety margins
``qp.margin_mm``, over several seeds. UCM violations (steps with the TRUE lateral distance
above d_max + 1e-3 mm, inside phase) are counted against the true pose.

Two QP variants: ``qp.corrections`` as configured (its second-order correction predicts the
next pose from the joint configuration, i.e. from the encoders), and ``corrections=0``
(the constraint sees the camera only).

    python benchmarks/noise_margin.py [--seeds 10] [--out benchmarks/results/noise_margin.md]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpucm.io import atomic_write_text
from qpucm.report.markdown import machine_line
from qpucm.scenarios import load_scenario
from qpucm.scenarios.runner import run_scenario
from qpucm.sensing import make_sensor

SCENARIO = "ucm-spiral-straight-7.3"
MARGINS_MM = (0.0, 0.05, 0.1, 0.15, 0.2)
CAMERAS = (
    ("0.05 mm, 20 Hz", {"rate_hz": 20, "noise_position_mm": 0.05}),
    ("0.1 mm, 20 Hz", {"rate_hz": 20, "noise_position_mm": 0.1}),
    (
        "0.05 mm + 0.05 deg, 20 Hz, 50 ms late",
        {"rate_hz": 20, "noise_position_mm": 0.05, "noise_angle_deg": 0.05, "latency_ms": 50},
    ),
)
VARIANTS = (("default", ()), ("corrections=0", ("qp.corrections=0",)))


@dataclass
class Cell:
    """Aggregates over the seeds of one (camera, variant, margin)."""

    violations: list[int]
    lateral_max: list[float]
    pf_mean: list[float]
    completed: list[bool]

    def row(self) -> str:
        v = np.array(self.violations)
        return (
            f"{v.sum()} | {(v > 0).sum()}/{len(v)} | {max(self.lateral_max):.3f} | "
            f"{np.mean(self.pf_mean):.4f} | {sum(self.completed)}/{len(self.completed)}"
        )


def run_cell(camera: dict, variant: tuple[str, ...], margin: float, seeds: int) -> Cell:
    cell = Cell([], [], [], [])
    for seed in range(seeds):
        sc = load_scenario(SCENARIO, [f"qp.margin_mm={margin}", f"seed={seed}", *variant])
        m = run_scenario(sc, "qp", sensor=make_sensor(camera, sc.dt, sc.seed)).metrics()
        ins = m["inside"]
        cell.violations.append(ins["ucm_violations"])
        cell.lateral_max.append(ins["lateral_mm"]["max"])
        cell.pf_mean.append(ins["pf_error_mm"]["mean"])
        cell.completed.append(m["completed"])
    return cell


def ideal_row(variant: tuple[str, ...]) -> str:
    sc = load_scenario(SCENARIO, list(variant))
    m = run_scenario(sc, "qp").metrics()["inside"]
    return (
        f"{m['ucm_violations']} | - | {m['lateral_mm']['max']:.3f} | {m['pf_error_mm']['mean']:.4f}"
    )


def render(seeds: int) -> str:
    t0 = time.perf_counter()
    head = (
        "| camera | QP variant | margin (mm) | violations (sum) | runs with any | "
        "true lateral max (mm) | PF error mean (mm) | completed |"
    )
    lines = [head, "|" + "---|" * 8]
    for vname, variant in VARIANTS:
        lines.append(f"| ideal | {vname} | 0 | {ideal_row(variant)} | - |")
    for cname, camera in CAMERAS:
        for vname, variant in VARIANTS:
            for margin in MARGINS_MM:
                cell = run_cell(camera, variant, margin, seeds)
                lines.append(f"| {cname} | {vname} | {margin:g} | {cell.row()} |")
    wall = time.perf_counter() - t0
    return "\n".join(
        [
            "# UCM under camera noise: margin vs noise vs violations",
            "",
            f"Machine: {machine_line()}. {wall:.0f} s.",
            "",
            f"Scenario `{SCENARIO}` (SpaceFAB hexapod, straight tool, d_max 0.75 mm, Te 50 ms),",
            f"QP controller, polyhedral UCM, margin `qp.margin_mm` under d_max; {seeds} seeds per",
            "row (the camera's noise stream). The camera (qpucm.sensing) measures the pose at its",
            "rate with Gaussian noise per world axis; the controller uses the latest frame. UCM",
            "violations count inside-phase steps whose TRUE lateral distance exceeds d_max + 1e-3",
            "mm; the lateral maximum is over all seeds, on the true pose.",
            "",
            "`default`: the QP's second-order corrections (`qp.corrections`, default 3) predict",
            "the next pose from the joint configuration q (hexapod FK, i.e. the encoders), not",
            "from the camera, which masks part of the camera noise. `corrections=0`: the",
            "constraint sees the camera only, the honest measure of the margin a camera needs.",
            "",
            *lines,
            "",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "noise_margin.md"))
    args = ap.parse_args()
    text = render(args.seeds)
    atomic_write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
