"""The UR5 (a generic PinocchioRobot declared in YAML) against the Panda: the median step
time of the compiled QP step over whole runs of rcm-helix-6.2 and ucm-word-6.3, both arms in
one process, alternating (so that both see the same machine load).

    python benchmarks/bench_ur5_vs_panda.py [rounds] [--out FILE.md]

Prints each scenario's median step time (us) of each arm (the median over the rounds of each
run's median) and the ratio UR5 / Panda; ``--out`` writes the same lines, with the machine,
to a markdown file (``benchmarks/results/ur5_vs_panda.md``). The issue's target: UR5 / Panda
<= 1.5.
"""

from __future__ import annotations

import sys
from statistics import median

import numpy as np

from qpucm.scenarios.model import load_scenario
from qpucm.scenarios.runner import run_scenario

UR5 = "robot={type: pinocchio, model: ur5, frame: tool0, home_deg: [0, -90, 90, -90, -90, 0]}"
ARMS = {"panda": "robot=panda", "ur5": UR5}


def step_median_us(scenario: str, robot: str) -> float:
    sc = load_scenario(scenario, [robot, "controller=qp"])
    rec = run_scenario(sc)
    assert rec.completed and rec.breach_summary()["total"] == 0, rec.reason
    return float(np.median(rec.step_time_s)) * 1e6


def main(rounds: int) -> list[str]:
    lines = []
    for scenario in ("rcm-helix-6.2", "ucm-word-6.3"):
        times: dict[str, list[float]] = {arm: [] for arm in ARMS}
        for robot in ARMS.values():  # compile and warm up before timing
            step_median_us(scenario, robot)
        for _ in range(rounds):
            for arm, robot in ARMS.items():
                times[arm].append(step_median_us(scenario, robot))
        med = {arm: median(t) for arm, t in times.items()}
        lines.append(
            f"{scenario}: panda {med['panda']:.1f} us, ur5 {med['ur5']:.1f} us, "
            f"ur5/panda {med['ur5'] / med['panda']:.2f} (median of {rounds} runs each; "
            "compiled QP step, DAQP, every run to the end of its path with 0 breaches)"
        )
        print(lines[-1])
    return lines


if __name__ == "__main__":
    argv = sys.argv[1:]
    out = argv[argv.index("--out") + 1] if "--out" in argv else None
    rounds = [a for a in argv if a.isdigit()]
    found = main(int(rounds[0]) if rounds else 5)
    if out is not None:
        from qpucm.io import atomic_write_text
        from qpucm.report.markdown import machine_line

        head = ["# UR5 (example-robot-data, declared in YAML) against the Panda", ""]
        body = [f"Machine: {machine_line()}.", "", *(f"- {line}" for line in found)]
        atomic_write_text(out, "\n".join([*head, *body]) + "\n")
