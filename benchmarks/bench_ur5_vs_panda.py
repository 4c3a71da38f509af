"""The UR5 (a generic PinocchioRobot declared in YAML) against the Panda: the median step
time of the compiled QP step over whole runs of rcm-helix-6.2 and ucm-word-6.3, both arms in
one process, alternating (so that both see the same machine load).

    python benchmarks/bench_ur5_vs_panda.py [rounds]

Prints each scenario's median step time (us) of each arm (the median over the rounds of each
run's median) and the ratio UR5 / Panda.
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


def main(rounds: int) -> None:
    for scenario in ("rcm-helix-6.2", "ucm-word-6.3"):
        times: dict[str, list[float]] = {arm: [] for arm in ARMS}
        for robot in ARMS.values():  # compile and warm up before timing
            step_median_us(scenario, robot)
        for _ in range(rounds):
            for arm, robot in ARMS.items():
                times[arm].append(step_median_us(scenario, robot))
        med = {arm: median(t) for arm, t in times.items()}
        print(
            f"{scenario}: panda {med['panda']:.1f} us, ur5 {med['ur5']:.1f} us, "
            f"ur5/panda {med['ur5'] / med['panda']:.2f} (median of {rounds} runs each)"
        )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
