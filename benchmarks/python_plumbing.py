"""What the compiled step's plain-Python constraint path costs beyond the constraint's own
time (issue 25, "User constraints"): the median inside step of one scenario's run (default
the hexapod's ucm-spiral-curved-7.3, QP controller, DAQP, compiled step) without an extra
constraint, with a plain-Python constraint whose ``rows`` and ``margin`` cost nothing (they
return cached objects), and with :class:`qpucm.report.bench_constraints.TimedHalfSpace`
(which times its own calls), the runs interleaved in turns of a few steps so that all three
see the same machine load.

    python benchmarks/python_plumbing.py [scenario] [--rounds N] [--turn STEPS]

Prints each run's median step (us); the plumbing, i.e. the median step with the zero-cost
constraint less the one without (also as a ratio to the step without); and for the
half-space its own median rows + margin time per step and what the step adds beyond it.
The issue's target: plumbing <= 5 us on a machine where the step is 12 us (0.42x the step
without); the ratio is what carries across machines, so it is printed too.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from statistics import median
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.report.bench_constraints import TimedHalfSpace, bench_constraint
from qpucm.scenarios.model import Scenario, load_scenario
from qpucm.scenarios.runner import prepare

if TYPE_CHECKING:
    from qpucm.tasks.state import State


class ZeroCost:
    """A plain-Python constraint whose ``rows`` and ``margin`` cost nothing: one inequality
    row ``0 x <= 1e3`` (never binding) and a margin of 1 m, built once and returned again."""

    name = "zero-cost"

    def __init__(self) -> None:
        self._rows: Rows | None = None
        self._margin = Margin(self.name, "nothing", 0.0, 1.0, 1.0, "m", "bound")

    def rows(self, state: State) -> Rows:
        if self._rows is None:
            self._rows = Rows("ineq", np.zeros((1, state.nx)), np.array([1e3]), name=self.name)
        return self._rows

    def margin(self, state: State) -> Margin:
        return self._margin


@dataclass
class Run:
    """One controller's run and its inside steps' times (s); ``own`` the constraint's own
    time in each of those steps (s), when it times itself."""

    sc: Scenario
    constraint: Any
    times: list[float] = field(default_factory=list)
    own: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.restart()

    def restart(self) -> None:
        extra = [self.constraint] if self.constraint is not None else []
        self.ctrl, self.drive = prepare(self.sc, "qp", "daqp", constraints=extra)

    def turn(self, steps: int) -> bool:
        """Up to ``steps`` steps; False when the run ended (stopped or reached its end)."""
        timed = self.constraint if isinstance(self.constraint, TimedHalfSpace) else None
        for _ in range(steps):
            own0 = timed.own_s if timed is not None else 0.0
            t0 = perf_counter()
            rec = self.ctrl.step(self.drive.q)
            t1 = perf_counter()
            if rec.stop or rec.done:
                return False
            if self.ctrl.phase == "inside":
                self.times.append(t1 - t0)
                if timed is not None:
                    self.own.append(timed.own_s - own0)
            self.drive.command(rec.qdot, self.sc.dt)
        return True


def measure(scenario: str, rounds: int, turn: int) -> dict[str, Run]:
    """The three runs, each run ``rounds`` times to its end, interleaved by ``turn`` steps."""
    sc = load_scenario(scenario)
    makers = {
        "without": lambda: None,
        "zero-cost python": ZeroCost,
        "half-space python": lambda: bench_constraint("python half-space", sc),
    }
    runs = {name: Run(sc, make()) for name, make in makers.items()}
    engine = getattr(runs["zero-cost python"].ctrl, "engine", "?")
    if engine != "compiled":
        raise SystemExit(f"the constraint's controller runs the {engine} engine, not compiled")
    for _ in range(rounds):
        going = dict.fromkeys(runs, True)
        while any(going.values()):
            for name, run in runs.items():
                if going[name] and not run.turn(turn):
                    going[name] = False
                    run.restart()
    return runs


def report(runs: dict[str, Run]) -> list[str]:
    """The lines to print (us)."""
    med = {name: 1e6 * median(run.times) for name, run in runs.items()}
    base = med["without"]
    plumbing = med["zero-cost python"] - base
    own = 1e6 * median(runs["half-space python"].own)
    beyond = med["half-space python"] - base - own
    lines = [f"{name:18s} median {m:7.1f} us over {len(runs[name].times)} steps"
             for name, m in med.items()]  # fmt: skip
    lines.append(f"plumbing (zero-cost - without): {plumbing:.1f} us = {plumbing / base:.2f}x")
    lines.append(
        f"half-space: own rows+margin {own:.1f} us; added beyond it {beyond:.1f} us "
        f"= {beyond / base:.2f}x"
    )
    return lines


def main(argv: list[str]) -> None:
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 2
    turn = int(argv[argv.index("--turn") + 1]) if "--turn" in argv else 20
    named = [a for a in argv if not a.startswith("--") and not a.isdigit()]
    for line in report(measure(named[0] if named else "ucm-spiral-curved-7.3", rounds, turn)):
        print(line)


if __name__ == "__main__":
    main(sys.argv[1:])
