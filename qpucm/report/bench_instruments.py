"""``qpucm bench``'s rows of several instruments and of the anatomy (issue 27, "Speed").

Two groups, each run in turns in one process (:func:`qpucm.report.timing.run_in_turns`), so
that the ratios within a group are of one run:

* **two instruments against one** (:data:`TWO_SCENARIO`): the coupled QP over both ideal
  robots' joints, on the compiled step (:mod:`qpucm.instruments.compiled_coupled`) and on the
  reference step, against its first instrument alone on the reference step, on ``auto`` (the
  compiled step, its cone canal a plug-in: :mod:`qpucm.kernels.ports`) and, without its cone
  canal, on the compiled step.
* **what a mesh adds** (:data:`MESH_SCENARIO`): its one instrument with its vessel mesh
  (20,000 triangles) and with the obstacle removed, both on ``auto``: the compiled step, the
  mesh's rows plain Python (:mod:`qpucm.controllers.python_rows`). The obstacle constraint
  times its own calls and the distance queries among them, and coal's distance query is
  timed alone over :data:`QUERY_CALLS` calls, so that what the mesh adds splits into the
  queries, the constraint's Python around them and the engine's plumbing.

A step's time is the controller's (``RunRecord.step_time_s``): from the step's start to its
command. Each instrument's record of a coupled step starts at the coupled step's start
(:meth:`~qpucm.instruments.coupled.CoupledQP.step_all`), so the latest of them spans the whole
coupled step: that is the row's step. The run's grading of the tool pairs at the poses
reached lies outside it (the row says what it costs).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from qpucm.anatomy import MeshObstacle, tool_obstacle_distance
from qpucm.constraints.clearance import ObstacleClearance
from qpucm.exceptions import QpucmError
from qpucm.geometry.se3 import Array, Pose
from qpucm.instruments.compiled_coupled import CompiledCoupledQP
from qpucm.instruments.run import MultiRun
from qpucm.report.bench_rows import Budget, turn_medians_us
from qpucm.report.timing import percentiles_us, run_in_turns
from qpucm.scenarios.instruments import MultiScenario, load_multi_scenario
from qpucm.scenarios.runner import prepare
from qpucm.simulation.simulator import Loop
from qpucm.tasks.state import State

#: Two straight tools through an endonasal cone, one coupled QP.
TWO_SCENARIO = "endonasal-2"
#: One curved tool beside a pulsing vessel mesh of 20,000 triangles.
MESH_SCENARIO = "anatomy-vessel"
#: Calls of coal's distance query timed alone.
QUERY_CALLS = 1000


@dataclass(frozen=True)
class InstrumentRowSpec:
    """One row: ``scenario`` (a scenario of :mod:`qpucm.scenarios.instruments`) run
    ``coupled`` (every instrument, one QP) or as its first instrument alone, on ``engine``;
    ``canals`` False leaves out that instrument's own constraints (its canal), ``obstacles``
    False the scenario's obstacles."""

    label: str
    scenario: str
    coupled: bool = False
    engine: str = "auto"
    canals: bool = True
    obstacles: bool = True


TWO_ROWS = (
    InstrumentRowSpec("two instruments, coupled QP", TWO_SCENARIO, coupled=True, engine="compiled"),
    InstrumentRowSpec(
        "two instruments, coupled QP", TWO_SCENARIO, coupled=True, engine="reference"
    ),
    InstrumentRowSpec("left alone", TWO_SCENARIO, engine="reference"),
    InstrumentRowSpec("left alone", TWO_SCENARIO, engine="auto"),
    InstrumentRowSpec(
        "left alone, without its cone canal", TWO_SCENARIO, engine="compiled", canals=False
    ),
)
MESH_ROWS = (
    InstrumentRowSpec("with its vessel mesh", MESH_SCENARIO),
    InstrumentRowSpec("obstacle removed", MESH_SCENARIO, obstacles=False),
)


class TimedObstacleClearance(ObstacleClearance):
    """:class:`ObstacleClearance` timing its own ``rows`` and ``margin`` calls (``own_s``,
    s) and, among them, its distance look-ups (``distance_s``, s); ``queries`` counts those
    that asked coal (a look-up at a state already measured returns the same result)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.own_s = self.distance_s = 0.0
        self.queries = 0
        self._last: object = None

    def distance(self, state: State) -> Any:
        t0 = perf_counter()
        found = super().distance(state)
        self.distance_s += perf_counter() - t0
        if found is not self._last:
            self.queries, self._last = self.queries + 1, found
        return found

    def rows(self, state: State) -> Any:
        t0 = perf_counter()
        try:
            return super().rows(state)
        finally:
            self.own_s += perf_counter() - t0

    def margin(self, state: State) -> Any:
        t0 = perf_counter()
        try:
            return super().margin(state)
        finally:
            self.own_s += perf_counter() - t0


# -- the rows ------------------------------------------------------------------------------


class _InstrumentRow:
    """A row's budget and bookkeeping (window, cap, wall, turns); subclasses advance it."""

    def __init__(self, spec: InstrumentRowSpec, budget: Budget) -> None:
        self.spec, self.budget = spec, budget
        self.wall = 0.0  # s spent in this row's steps (not its set-up)
        self.k = 0  # periods run
        self.capped = False
        self.error: str | None = None
        self.turn_ends: list[int] = []
        try:
            self._start()
        except QpucmError as err:
            self.error = " ".join(str(err).split())

    def _start(self) -> None:
        raise NotImplementedError

    def _ended(self) -> bool:
        raise NotImplementedError

    def _advance(self, n: int, deadline: float) -> int:
        """Run up to ``n`` periods, none started after ``deadline``; the periods run."""
        raise NotImplementedError

    @property
    def done(self) -> bool:
        window = self.budget.window
        full = window is not None and self.k >= window
        return self.error is not None or self.capped or full or self._ended()

    def run_chunk(self, steps: int) -> None:
        window = self.budget.window
        n = steps if window is None else min(steps, window - self.k)
        t0 = perf_counter()
        # a step is never cut short: one that crawls past the cap is the row's last
        self.k += self._advance(n, t0 + self.budget.cap_s - self.wall)
        self.wall += perf_counter() - t0
        self.capped = not self._ended() and self.wall > self.budget.cap_s
        self.turn_ends.append(self.k)

    def _head(self) -> dict[str, Any]:
        s = self.spec
        return {"label": s.label, "scenario": s.scenario, "coupled": s.coupled,
                "engine": s.engine, "canals": s.canals,
                "obstacles": s.obstacles}  # fmt: skip

    def _run_text(self, completed: bool, reason: str) -> tuple[str, str]:
        """(how the row ended, its outcome key)."""
        if self.capped:
            return f"capped after {self.k} steps ({self.budget.cap_s:g} s cap)", "capped"
        whole = "whole run" if self.budget.window is None else f"window of {self.budget.window}"
        if completed:
            return f"{whole}: end of path", "end of path"
        if self._ended():
            return f"{whole}: stopped at step {self.k}: {reason}", "stopped"
        return f"{whole}: {self.k} steps", "window"

    def _figures(self, step_s: Array, solve_s: Array) -> dict[str, Any]:
        return {
            "steps": int(len(step_s)),
            "step_us": percentiles_us(step_s),
            "solve_us": _median_us(solve_s),
            "rest_us": _median_us(step_s - solve_s),  # the step less the solver's own time
            "turn_medians_us": turn_medians_us(step_s, self.turn_ends),
            "wall_s": self.wall,
        }

    def result(self) -> dict[str, Any]:
        raise NotImplementedError


def _median_us(seconds: Array) -> float:
    return 1e6 * float(np.median(seconds)) if len(seconds) else math.nan


class CoupledRow(_InstrumentRow):
    """Every instrument of the scenario under the coupled QP, one period at a time: the body
    of :meth:`MultiRun.run <qpucm.instruments.run.MultiRun.run>` (grade the pairs at the
    poses reached, one coupled step, each instrument's loop one period)."""

    def _start(self) -> None:
        ms = load_multi_scenario(self.spec.scenario, [f"qp.engine={self.spec.engine}"])
        if self.budget.warmup:  # first-call costs, on a separate instance
            warm = _Periods(MultiRun(ms, "coupled"))
            warm.advance(self.budget.warmup, math.inf)
        self.periods = _Periods(MultiRun(ms, "coupled"))
        self.engine_used = self.periods.engine()

    def _ended(self) -> bool:
        return self.error is None and self.periods.ended()

    def _advance(self, n: int, deadline: float) -> int:
        return self.periods.advance(n, deadline)

    def result(self) -> dict[str, Any]:
        head = {**self._head(), "instruments": 0}  # counted once it has run
        if self.error is not None:
            return {**head, **_empty(), "run": f"not run: {self.error}", "outcome": "error"}
        records = [loop.finish() for loop in self.periods.run.loops]
        both = min(r.steps for r in records)  # the periods every instrument moved in
        step_s = np.max([r.step_time_s[:both] for r in records], axis=0)
        solve_s = records[0].solve_s[:both]  # one solve for all: the same in every record
        completed = all(r.completed for r in records)
        names = self.periods.run.names
        reason = "; ".join(f"{n}: {r.reason}" for n, r in zip(names, records, strict=True))
        run, outcome = self._run_text(completed, reason)
        return {
            **head,
            "instruments": len(records),
            "engine_used": self.engine_used,
            "engine_note": "",
            **self._figures(step_s, solve_s),
            "periods": self.k,
            "pair_grading_us": _median_us(np.asarray(self.periods.grade_s)),
            "run": run,
            "outcome": outcome,
        }


class _Periods:
    """A :class:`MultiRun`'s coupled loop, advanced a period at a time; ``grade_s``: each
    period's grading of the pairs at the poses reached, s."""

    def __init__(self, run: MultiRun) -> None:
        self.run = run
        self.k = 0
        self.grade_s: list[float] = []

    def engine(self) -> str:
        coupled = self.run.coupled
        if coupled is None:
            return ""
        return "compiled" if isinstance(coupled, CompiledCoupledQP) else "reference"

    def ended(self) -> bool:
        return self.run.ended

    def advance(self, n: int, deadline: float) -> int:
        ran = 0
        while ran < n and not self.ended() and perf_counter() <= deadline:
            self._period()
            ran += 1
        return ran

    def _period(self) -> None:
        run = self.run
        assert run.coupled is not None  # built in coupled mode
        t0 = perf_counter()
        breach = run.grade()
        self.grade_s.append(perf_counter() - t0)
        run.command(self.k, breach)
        self.k += 1


class SingleRow(_InstrumentRow):
    """The scenario's first instrument alone on its own QP (``spec.engine``), among the
    scenario's obstacles (each a :class:`TimedObstacleClearance`) unless left out."""

    def _start(self) -> None:
        ms = load_multi_scenario(self.spec.scenario)
        self.ms = ms
        if self.budget.warmup:
            warm = self._loop(ms)
            warm.advance(self.budget.warmup)
        self.loop = self._loop(ms)
        self.own_steps: list[tuple[float, float]] = []  # each step's (own, distance), s
        ctrl = self.loop.controller
        self.engine_used = getattr(ctrl, "engine", "")
        self.engine_note = _why_reference(ctrl) if self.engine_used == "reference" else ""

    def _loop(self, ms: MultiScenario) -> Loop:
        sc = ms.instruments[0].scenario
        sc = dataclasses.replace(sc, qp={**sc.qp, "engine": self.spec.engine})
        if not self.spec.canals:
            sc = dataclasses.replace(sc, constraints=())
        kept = ms.obstacles if self.spec.obstacles else ()
        self.obstacles = [TimedObstacleClearance(o, eta=ms.eta_per_s) for o in kept]
        ctrl, drive = prepare(sc, "qp", None, constraints=self.obstacles)
        return Loop(ctrl, drive, ms.dt, ms.max_time, sc.name)

    def _ended(self) -> bool:
        return self.error is None and self.loop.ended

    def _advance(self, n: int, deadline: float) -> int:
        before = self.loop.k
        if not self.obstacles:
            self.loop.advance(n, deadline=deadline)
            return self.loop.k - before
        for _ in range(n):  # a step at a time: each step's own time, for its median
            k, was = self.loop.k, self._own_totals()
            self.loop.advance(1, deadline=deadline)
            if self.loop.k == k:  # ended, or past the deadline
                break
            now = self._own_totals()
            self.own_steps.append((now[0] - was[0], now[1] - was[1]))
        return self.loop.k - before

    def _own_totals(self) -> tuple[float, float]:
        """The obstacle constraints' own and distance look-up times so far, s."""
        return sum(c.own_s for c in self.obstacles), sum(c.distance_s for c in self.obstacles)

    def result(self) -> dict[str, Any]:
        head = {**self._head(), "instruments": 1}
        if self.error is not None:
            return {**head, **_empty(), "run": f"not run: {self.error}", "outcome": "error"}
        rec = self.loop.finish()
        run, outcome = self._run_text(rec.completed, rec.reason)
        out = {
            **head,
            "engine_used": self.engine_used,
            "engine_note": self.engine_note,
            "constraints": [c.name for c in self.loop.controller.extra_constraints],
            **self._figures(rec.step_time_s, rec.solve_s),
            "run": run,
            "outcome": outcome,
        }
        if self.obstacles:
            out.update(self._obstacle_figures(rec.steps))
            out["coal_query"] = coal_query(self, QUERY_CALLS)
        return out

    def _obstacle_figures(self, steps: int) -> dict[str, Any]:
        """The obstacle constraints' own time a step (rows + margins, the distance
        look-ups among them), medians over the steps as the step's are, us; coal's queries
        a step (mean)."""
        own = np.array(self.own_steps).reshape(-1, 2)
        meshes = [o.mesh for o in self.ms.obstacles if isinstance(o, MeshObstacle)]
        return {
            "constraint_own_us": _median_us(own[:, 0]),
            "distance_us": _median_us(own[:, 1]),
            "queries_per_step": sum(c.queries for c in self.obstacles) / max(steps, 1),
            "triangles": sum(len(m.triangles) for m in meshes),
        }


def _why_reference(ctrl: Any) -> str:
    """Why the ``auto`` engine chose the reference step for ``ctrl`` ("" if asked for)."""
    if getattr(ctrl.options, "engine", "") != "auto":
        return ""
    from qpucm.controllers.compiled_setup import unsupported

    return f"auto: the compiled step does not support {unsupported(ctrl)}"


def coal_query(row: SingleRow, calls: int) -> dict[str, Any]:
    """coal's distance query alone (:func:`~qpucm.anatomy.tool_obstacle_distance`), the
    row's tool against its first obstacle at ``calls`` of the poses and times the row ran
    through, spread evenly over its steps: median and p90, us."""
    rec = row.loop.record
    n = len(rec.step_time_s)
    if n == 0 or not row.obstacles:
        return {"calls": 0, "median_us": math.nan, "p90_us": math.nan}
    tool, obstacle = row.loop.controller.tool, row.obstacles[0].obstacle
    took = np.empty(calls)
    for i in range(calls):
        k = i * n // calls
        pose = Pose(rec.pose[k, :3, :3].copy(), rec.pose[k, :3, 3].copy())  # world <- R_e
        t0 = perf_counter()
        tool_obstacle_distance(tool, pose, obstacle, float(rec.t_s[k]))
        took[i] = perf_counter() - t0
    got = percentiles_us(took)
    return {"calls": calls, "median_us": got["median"], "p90_us": got["p90"],
            "obstacle": obstacle.name}  # fmt: skip


def _empty() -> dict[str, Any]:
    return {"engine_used": "", "engine_note": "", "steps": 0, "step_us": percentiles_us([]),
            "solve_us": math.nan, "rest_us": math.nan, "turn_medians_us": [],
            "wall_s": 0.0}  # fmt: skip


def make_row(spec: InstrumentRowSpec, budget: Budget) -> _InstrumentRow:
    return CoupledRow(spec, budget) if spec.coupled else SingleRow(spec, budget)


def instrument_rows(budget: Budget, chunk: int) -> list[dict[str, Any]]:
    """The two groups' rows (:data:`TWO_ROWS`, :data:`MESH_ROWS`), each group in turns of
    ``chunk`` steps; every row says its ``group`` (``two_instruments`` or ``mesh``)."""
    out = []
    for group, specs in (("two_instruments", TWO_ROWS), ("mesh", MESH_ROWS)):
        runs = [make_row(s, budget) for s in specs]
        run_in_turns(runs, chunk)
        out += [{"group": group, **r.result()} for r in runs]
    return out


# -- the figures ---------------------------------------------------------------------------


def _find(rows: list[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def _med(row: dict[str, Any] | None) -> float:
    return float(row["step_us"]["median"]) if row and row.get("steps") else math.nan


def instrument_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The ratios and differences issue 27's speed targets are stated in, from ``rows``
    (:func:`instrument_rows`) of one run; NaN where a row did not run."""
    coupled = _find(rows, group="two_instruments", coupled=True, engine="compiled")
    coupled_ref = _find(rows, group="two_instruments", coupled=True, engine="reference")
    alone = {e: _find(rows, group="two_instruments", coupled=False, engine=e, canals=True)
             for e in ("reference", "auto")}  # fmt: skip
    fast = _find(rows, group="two_instruments", coupled=False, canals=False)
    two = {
        "coupled_us": _med(coupled),
        "coupled_engine": (coupled or {}).get("engine_used", ""),
        "coupled_reference_us": _med(coupled_ref),
        "one_reference_us": _med(alone["reference"]),
        "one_auto_us": _med(alone["auto"]),
        "one_auto_engine": (alone["auto"] or {}).get("engine_used", ""),
        "one_compiled_no_canal_us": _med(fast),
        "one_compiled_engine": (fast or {}).get("engine_used", ""),
    }
    two["coupled_over_one_reference"] = two["coupled_reference_us"] / two["one_reference_us"]
    two["coupled_compiled_over_reference"] = two["coupled_us"] / two["coupled_reference_us"]
    # the fast engine's one instrument: with its canal where auto compiled it, else without
    with_canal = two["one_auto_engine"] == "compiled"
    two["one_fast_us"] = two["one_auto_us"] if with_canal else two["one_compiled_no_canal_us"]
    two["one_fast_with_canal"] = with_canal
    two["coupled_over_one_fast"] = two["coupled_us"] / two["one_fast_us"]
    return {"two_instruments": two, "mesh": _mesh_figures(rows)}


def _mesh_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    with_mesh = _find(rows, group="mesh", obstacles=True)
    without = _find(rows, group="mesh", obstacles=False)
    w = with_mesh or {}
    query = w.get("coal_query") or {}
    adds = _med(with_mesh) - _med(without)
    own = float(w.get("constraint_own_us", math.nan))
    distance = float(w.get("distance_us", math.nan))
    return {
        "with_us": _med(with_mesh),
        "without_us": _med(without),
        "adds_us": adds,
        "engine_used": [w.get("engine_used", ""), (without or {}).get("engine_used", "")],
        "triangles": w.get("triangles", 0),
        "constraint_own_us": own,
        "distance_lookups_us": distance,
        "queries_per_step": w.get("queries_per_step", math.nan),
        "coal_query_median_us": query.get("median_us", math.nan),
        "constraint_python_us": own - distance,  # the constraint's own time beside coal's
        "engine_plumbing_us": adds - own,  # the engine's part of what the mesh adds
    }


# -- markdown ------------------------------------------------------------------------------


def _f(x: Any, fmt: str = ".1f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, fmt)


ROWS_HEAD = [
    "| group | row | instruments | engine asked | engine used | run | steps | step median | "
    "p90 | p99 | solve | step - solve | pairs graded | obstacle rows own | coal queries a step |",
    "|" + "---|" * 15,
]


def _row_line(r: dict[str, Any]) -> str:
    s = r["step_us"]
    return (
        f"| {r['group']} | {r['label']} | {r['instruments']} | {r['engine']} | "
        f"{r.get('engine_used') or '-'} | {r['run']} | {r['steps']} | {_f(s['median'])} | "
        f"{_f(s['p90'])} | {_f(s['p99'])} | {_f(r.get('solve_us'))} | {_f(r.get('rest_us'))} | "
        f"{_f(r.get('pair_grading_us'))} | {_f(r.get('constraint_own_us'))} | "
        f"{_f(r.get('queries_per_step'), '.2f')} |"
    )


INTRO = (
    "Two groups, each run in turns in one process. A step is the controller's, from its start "
    "to its command; a coupled step is the latest of its instruments' records, which all start "
    "at the coupled step's start. Pairs graded: the coupled run's grading of the tool pairs at "
    "the poses reached, outside the step (a single run grades its own constraints inside it). "
    "Obstacle rows own: the obstacle constraint's rows and margins a step, its distance "
    "look-ups included."
)


def instrument_lines(out: dict[str, Any]) -> list[str]:
    """The markdown section of the rows ``out["instruments"]`` and their figures
    (``out["ratios"]["instruments"]``); nothing when the group did not run."""
    rows = out.get("instruments") or []
    if not rows:
        return []
    figs = (out.get("ratios") or {}).get("instruments") or instrument_figures(rows)
    lines = ["## Several instruments and the anatomy (issue 27; us)", "", INTRO, "", *ROWS_HEAD]
    lines += [_row_line(r) for r in rows]
    notes = [f"- {r['label']} ({r['engine']}): {r['engine_note']}" for r in rows
             if r.get("engine_note")]  # fmt: skip
    lines += ["", *notes, *_two_lines(figs["two_instruments"]), *_mesh_lines(figs["mesh"], rows)]
    return [*lines, ""]


def _two_lines(two: dict[str, Any]) -> list[str]:
    return [
        f"- Two instruments against one ({TWO_SCENARIO}): the coupled step "
        f"{_f(two['coupled_us'])} us on the {two['coupled_engine'] or '-'} step, "
        f"{_f(two.get('coupled_reference_us'))} us on the reference step (compiled/reference "
        f"{_f(two.get('coupled_compiled_over_reference'), '.2f')}); its left instrument alone "
        f"{_f(two['one_reference_us'])} us on the reference step (coupled/alone there "
        f"{_f(two['coupled_over_one_reference'], '.2f')}), "
        f"{_f(two['one_auto_us'])} us on auto (which ran the {two['one_auto_engine'] or '-'} "
        f"step), {_f(two['one_compiled_no_canal_us'])} us on the compiled step without its "
        f"cone canal; the target's figure, over the fast engine's step "
        f"{'with' if two.get('one_fast_with_canal') else 'without'} its canal: "
        f"{_f(two['coupled_over_one_fast'], '.1f')}."
    ]


def _mesh_lines(mesh: dict[str, Any], rows: list[dict[str, Any]]) -> list[str]:
    query = (_find(rows, group="mesh", obstacles=True) or {}).get("coal_query") or {}
    return [
        f"- What a mesh adds ({MESH_SCENARIO}, {mesh['triangles']:,} triangles): "
        f"{_f(mesh['with_us'])} us with it, {_f(mesh['without_us'])} us without, "
        f"{_f(mesh['adds_us'])} us added. Of that, the obstacle constraint's own rows and "
        f"margins {_f(mesh['constraint_own_us'])} us a step: its distance look-ups "
        f"{_f(mesh['distance_lookups_us'])} us ({_f(mesh['queries_per_step'], '.2f')} coal "
        f"queries a step; one query alone {_f(query.get('median_us'))} us, median of "
        f"{query.get('calls', 0)} calls at the row's poses, p90 {_f(query.get('p90_us'))} us), "
        f"its Python beside them {_f(mesh['constraint_python_us'])} us; the rest, "
        f"{_f(mesh['engine_plumbing_us'])} us, is the engine's (the Python rows' plumbing, "
        f"a larger QP, a path changed by the obstacle)."
    ]
