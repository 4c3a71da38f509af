"""The rows of ``qpucm bench``: closed-loop runs timed at every step, run in turns.

A row is one controller (and QP backend and engine) on one scene (robot and scenario). It
runs its scenario to the end (its own time limit) unless a window is asked for (quick mode),
and a wall-clock cap stops a row that crawls: its figures are then over the steps done, and
the row says "capped after N steps".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from qpucm.exceptions import QpucmError
from qpucm.report.timing import percentiles_us, scenario_for
from qpucm.scenarios import prepare
from qpucm.sensing import make_sensor
from qpucm.simulation.record import RunRecord
from qpucm.simulation.simulator import Loop


@dataclass(frozen=True)
class Scene:
    """A robot on a scenario (with overrides), the unit the rows are grouped in."""

    robot: str
    scenario: str
    overrides: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.robot} {self.scenario}"


#: The scenes of the per-step table: each robot on its UCM scenario; the Panda also on the
#: RCM helix that pink runs too.
SCENES: tuple[Scene, ...] = (
    Scene("ideal", "ucm-word-6.3"),
    Scene("spacefab", "ucm-spiral-curved-7.3"),
    Scene("panda", "rcm-helix-6.2", ("robot=panda",)),
    Scene("panda", "ucm-word-6.3", ("robot=panda",)),
)

#: The backends, each timed with both engines (the compiled step builds the problem in its
#: kernels; DAQP solves there, the others on its arrays).
BOTH_ENGINES = (
    "daqp",
    "osqp",
    "proxqp",
    "clarabel",
    "qpsolvers:daqp",
    "qpsolvers:osqp",
    "qpsolvers:proxqp",
    "qpsolvers:clarabel",
)
REFERENCE_ONLY: tuple[str, ...] = ()


@dataclass(frozen=True)
class RowSpec:
    """One row: ``controller`` (paper or qp) with ``solver`` and ``engine`` on ``scene``."""

    scene: Scene
    controller: str
    solver: str | None = None
    engine: str | None = None
    extra: tuple[str, ...] = ()  # more overrides (scaling rows)
    constraint: str = ""  # a user constraint (qpucm.report.bench_constraints.KINDS)

    @property
    def label(self) -> str:
        if self.controller == "paper":
            return "paper"
        with_c = f" + {self.constraint}" if self.constraint else ""
        return f"qp {self.solver} ({self.engine}){with_c}"

    def overrides(self) -> tuple[str, ...]:
        engine = (f"qp.engine={self.engine}",) if self.engine else ()
        return (*self.scene.overrides, *self.extra, *engine)


def plan_rows(scene: Scene, solvers: list[str], compiled_all: bool = True) -> list[RowSpec]:
    """paper; qp with both engines for every backend (only the installed ones); with
    ``compiled_all`` False, the compiled engine for daqp only (the notebooks' quick rows)."""
    rows = [RowSpec(scene, "paper")]
    for s in BOTH_ENGINES:
        if s in solvers:
            both = compiled_all or s == "daqp"
            rows += [RowSpec(scene, "qp", s, e) for e in ("reference", "compiled")[: 1 + both]]
    rows += [RowSpec(scene, "qp", s, "reference") for s in REFERENCE_ONLY if s in solvers]
    return rows


@dataclass(frozen=True)
class Budget:
    """How a row runs: ``window`` steps (None: the whole scenario), at most ``cap_s`` s of
    wall clock, after ``warmup`` untimed steps of a separate instance (first-call costs:
    imports, caches)."""

    window: int | None = None
    cap_s: float = 60.0
    warmup: int = 3


class RowRun:
    """One row's closed loop, run a chunk at a time; :meth:`result` gives its figures."""

    def __init__(self, spec: RowSpec, budget: Budget) -> None:
        self.spec, self.budget = spec, budget
        self.wall = 0.0  # s spent in this row's steps (the simulator's loop, not the set-up)
        self.capped = False
        self.error: str | None = None
        self.loop: Loop | None = None
        self.turn_ends: list[int] = []  # the steps run after each turn
        self.constraints: list[Any] = []
        self.engine_used = ""
        try:
            self._start()
        except QpucmError as err:
            self.error = " ".join(str(err).split())

    def _start(self) -> None:
        s = self.spec
        sc = scenario_for(s.scene.scenario, s.overrides(), self.budget.window)
        if self.budget.warmup:
            ctrl, drive = prepare(sc, s.controller, s.solver, constraints=self._constraints(sc))
            for _ in range(self.budget.warmup):
                rec = ctrl.step(drive.q)
                if rec.stop:
                    break
                drive.command(rec.qdot, sc.dt)
        self.constraints = self._constraints(sc)
        ctrl, drive = prepare(sc, s.controller, s.solver, constraints=self.constraints)
        self.engine_used = getattr(ctrl, "engine", "")
        sensor = make_sensor(sc.sensing, sc.dt, sc.seed)
        self.loop = Loop(ctrl, drive, sc.dt, sc.max_time, sc.name, sensor)

    def _constraints(self, sc: Any) -> list[Any]:
        if not self.spec.constraint:
            return []
        from qpucm.report.bench_constraints import bench_constraint

        return [bench_constraint(self.spec.constraint, sc)]

    @property
    def done(self) -> bool:
        return self.loop is None or self.capped or self.loop.ended

    def run_chunk(self, steps: int) -> None:
        loop = self.loop
        assert loop is not None
        t0 = perf_counter()
        # a step is never cut short: one that crawls past the cap is the row's last
        loop.advance(steps, deadline=t0 + self.budget.cap_s - self.wall)
        t1 = perf_counter()
        self.wall += t1 - t0
        self.capped = not loop.ended and self.wall > self.budget.cap_s
        self.turn_ends.append(loop.k)

    def result(self) -> dict[str, Any]:
        s = self.spec
        head: dict[str, Any] = {
            "robot": s.scene.robot,
            "scene": s.scene.label,
            "scenario": s.scene.scenario,
            "controller": s.controller,
            "solver": s.solver,
            "engine": s.engine,
            "label": s.label,
        }
        if self.loop is None:
            return {**head, **empty_figures(), "run": f"not run: {self.error}", "outcome": "error"}
        rec = self.loop.finish()
        turns = {"turn_medians_us": turn_medians_us(rec.step_time_s, self.turn_ends)}
        own = [c.own_s / max(c.calls, 1) for c in self.constraints if hasattr(c, "own_s")]
        head["engine_used"] = self.engine_used
        head["constraint"] = s.constraint
        head["constraint_own_us"] = 1e6 * own[0] if own else math.nan
        return {**head, **figures(rec), "wall_s": self.wall, **turns, **self._run(rec)}

    def _run(self, rec: RunRecord) -> dict[str, Any]:
        n, whole = rec.steps, self.loop.n_max if self.loop else 0
        if self.capped:
            last = float(rec.step_time_s[-1]) if n else 0.0
            run = f"capped after {n} steps ({self.budget.cap_s:g} s cap"
            run += f"; the last step alone took {last:.1f} s)" if last > 1.0 else ")"
            outcome = "capped"
        else:
            run = "whole run" if self.budget.window is None else f"window of {self.budget.window}"
            if rec.completed:
                outcome, run = "end of path", run + ": end of path"
            elif not any(e["kind"] == "stop" for e in rec.events):
                outcome, run = "time limit", run + f": time limit ({n} steps)"
            else:
                outcome, run = "stopped", run + f": stopped at step {n}: {_short(rec.reason)}"
        return {
            "run": run,
            "outcome": outcome,
            "reason": rec.reason,
            "capped": self.capped,
            "completed": rec.completed,
            "limit": whole,
        }


def turn_medians_us(step_time_s: np.ndarray, turn_ends: list[int]) -> list[float]:
    """The median step (us) of each turn of a row (the steps between consecutive
    ``turn_ends``): how far the machine's state moves one row's figure within a run."""
    out, start = [], 0
    for end in turn_ends:
        end = min(end, len(step_time_s))
        if end > start:
            out.append(1e6 * float(np.median(step_time_s[start:end])))
        start = end
    return out


def _short(reason: str, width: int = 90) -> str:
    text = reason.removeprefix("robot stopped: ")
    return text if len(text) <= width else text[: width - 3] + "..."


def figures(rec: RunRecord) -> dict[str, Any]:
    """Per-step figures of a record: every step counts."""
    n = rec.steps
    if n == 0:
        return empty_figures()
    st = rec.step_time_s
    share = rec.solve_s[st > 0] / st[st > 0]
    return {
        "steps": n,
        "step_us": percentiles_us(st),
        "solve_share": float(np.median(share)) if share.size else math.nan,
        "solve_us": 1e6 * float(np.median(rec.solve_s)),
        # the step less the solver's own time, median over the steps: the engine's share
        "rest_us": 1e6 * float(np.median(st - rec.solve_s)),
        "geometry_us": 1e6 * float(np.median(rec.geometry_s)),
        "build_us": 1e6 * float(np.median(rec.build_s)),
        "iterations": float(np.median(rec.iterations)),
        "iterations_p90": float(np.percentile(rec.iterations, 90)),
        **_per_step_counts("solves", rec.solves, n),
        **_per_step_counts("iterations_total", rec.iterations_total, n),
        "residual_max": float(np.max(rec.residual)),
        "ucm_violations": int(rec.ucm_violation_mask().sum()),
        "failures": sum(1 for e in rec.events if e["kind"] == "stop"),
        "samples_us": (1e6 * st[:: max(1, n // 400)]).tolist(),
    }


def _per_step_counts(name: str, counts: np.ndarray, n: int) -> dict[str, float]:
    """Median and p90 of a per-step count (NaN for a record without it)."""
    if len(counts) != n:
        return {name: math.nan, f"{name}_p90": math.nan}
    return {name: float(np.median(counts)), f"{name}_p90": float(np.percentile(counts, 90))}


def empty_figures() -> dict[str, Any]:
    nan = math.nan
    return {
        "steps": 0,
        "step_us": percentiles_us([]),
        "solve_share": nan,
        "solve_us": nan,
        "rest_us": nan,
        "geometry_us": nan,
        "build_us": nan,
        "iterations": nan,
        "iterations_p90": nan,
        "solves": nan,
        "solves_p90": nan,
        "iterations_total": nan,
        "iterations_total_p90": nan,
        "residual_max": nan,
        "ucm_violations": 0,
        "failures": 1,
        "samples_us": [],
        "wall_s": 0.0,
        "capped": False,
        "completed": False,
        "limit": 0,
    }
