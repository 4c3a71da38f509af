"""Run a scenario of several instruments (or of one among obstacles): each instrument's loop
in turn, one period at a time, and every clearance graded at the poses reached.

Three modes (:data:`~qpucm.instruments.record.MODES`):

* ``coupled``: one QP over every joint (:class:`~qpucm.instruments.coupled.CoupledQP`);
* ``independent``: each instrument's own QP, blind to the others (``qp.coupling:
  independent``): it holds its incision and the anatomy, not the other tools;
* ``paper``: the paper's controller per instrument.

The same grading counts every mode's collisions: the bodies' distance of each pair of tools
and of each tool and obstacle, against the required clearance, at every step's reached pose.
A coupled run stops every robot at a breach; the blind baselines record it and go on.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.constraints.base import Margin
from qpucm.constraints.clearance import ObstacleClearance, ToolClearance
from qpucm.controllers.base import Controller
from qpucm.controllers.hold import HoldStill
from qpucm.controllers.qp import QPController
from qpucm.exceptions import ConfigError
from qpucm.instruments.compiled_coupled import CompiledCoupledQP
from qpucm.instruments.compiled_coupled import unsupported as coupled_unsupported
from qpucm.instruments.coupled import CoupledQP, Held, Member
from qpucm.instruments.joint_problem import helper_jobs
from qpucm.instruments.record import MODES, MultiRunRecord, PairTrace
from qpucm.kernels import joint_qp as kjoint
from qpucm.kernels import precompile
from qpucm.kernels.warmup import warm_up
from qpucm.robots import Drive
from qpucm.scenarios.dry_run import DRY_STEPS, faithful_copy
from qpucm.scenarios.runner import prepare, run_metadata
from qpucm.sensing import make_sensor
from qpucm.simulation.simulator import Loop, Progress, Sensor
from qpucm.tasks.state import InstrumentState, State

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Pose
    from qpucm.scenarios.instruments import MultiScenario


@dataclasses.dataclass
class _Pair:
    """A graded pair: its constraint, how to evaluate it, and its trace."""

    constraint: Any
    trace: PairTrace
    instrument: int = -1  # an obstacle pair's instrument (-1: a tool pair, on every tool)


def run_instruments(
    ms: MultiScenario,
    mode: str | None = None,
    solver: str | None = None,
    progress: Progress | None = None,
) -> MultiRunRecord:
    """Run ``ms`` in ``mode`` (default: ``paper`` when the scenario's controller is the
    paper's, else its ``qp.coupling``) and return the record.

    Raises:
        ConfigError: an unknown mode, or a start where two tools or a tool and an obstacle
            are already closer than their clearance.
    """
    return MultiRun(ms, resolved_mode(ms, mode), solver).run(progress)


def resolved_mode(ms: MultiScenario, mode: str | None = None) -> str:
    """``mode``, or by default ``paper`` when the scenario's controller is the paper's and
    its ``qp.coupling`` otherwise; ConfigError for a mode outside :data:`MODES`."""
    mode = mode or ("paper" if ms.controller == "paper" else ms.coupling)
    if mode not in MODES:
        raise ConfigError("mode", f"{mode!r}; allowed: {', '.join(MODES)}")
    return mode


class MultiRun:
    """The pieces of one run: each instrument's controller, drive and loop, the pairs."""

    def __init__(
        self, ms: MultiScenario, mode: str, solver: str | None = None, *, dry: bool = False
    ) -> None:
        self.ms, self.mode = ms, mode
        self.names = [inst.name for inst in ms.instruments]
        #: each instrument's camera (None: it sees its true pose), seeded from the scenario's
        #: seed plus its index, so two cameras' noises differ and every run repeats
        self.sensors: list[Sensor | None] = [
            make_sensor(inst.scenario.sensing, ms.dt, inst.scenario.seed + i)
            for i, inst in enumerate(ms.instruments)
        ]
        #: the poses the cameras gave this step (the coupled QP measures before the loops)
        self._seen: list[Pose | None] = [None] * len(self.sensors)
        obstacles = [
            [ObstacleClearance(o, eta=ms.eta_per_s) for o in ms.obstacles] for _ in self.names
        ]
        built = [
            self._prepare(inst.scenario, mode, solver, obstacles[i])
            for i, inst in enumerate(ms.instruments)
        ]
        #: which instruments keep their start pose (``hold: true``)
        self.holds = [inst.hold for inst in ms.instruments]
        self.controllers: list[Controller] = [
            HoldStill.like(c) if hold else c for (c, _), hold in zip(built, self.holds, strict=True)
        ]
        self.drives: list[Drive] = [d for _, d in built]
        self._tools = [c.tool for c in self.controllers]  # as the graded state holds them
        self.tool_pairs = [
            ToolClearance(a, b, ms.tool_clearance_m, ms.eta_per_s, f"{na}~{nb}")
            for a, na in enumerate(self.names)
            for b, nb in enumerate(self.names)
            if a < b
        ]
        self.pairs = self._pairs(obstacles)
        #: each pair's (distance, witness on the first, witness on the second) per step
        self.series: list[list[tuple[float, Any, Any]]] = [[] for _ in self.pairs]
        self.tolerance = min(c.monitor.tolerance for c in self.controllers)
        self.coupled: CoupledQP | None = None
        loop_ctrls: list[Any] = list(self.controllers)
        if mode == "coupled":
            qps: Any = self.controllers
            kind = CompiledCoupledQP if self._compiled(ms, qps) else CoupledQP
            self.coupled = kind(qps, self.names, self.tool_pairs, self.tolerance)
            loop_ctrls = [
                c if hold else Member(c, self.coupled, i)
                for i, (c, hold) in enumerate(zip(qps, self.holds, strict=True))
            ]
        self.loops = [
            Loop(c, d, ms.dt, ms.max_time, f"{ms.name}/{n}", self._loop_sensor(i))
            for i, (c, d, n) in enumerate(zip(loop_ctrls, self.drives, self.names, strict=True))
        ]
        self._check_start()
        if not dry:
            self._warm_up_coupled(solver)

    def _loop_sensor(self, i: int) -> Sensor | None:
        """What instrument ``i``'s loop measures with: its camera, or, in the coupled mode
        (whose QP measured every pose before the loops ran), that step's measurement again
        (a camera is called once a step)."""
        camera = self.sensors[i]
        if camera is None or self.mode != "coupled":
            return camera

        def measured(step: int, true_pose: Pose) -> Pose:
            seen = self._seen[i]
            return true_pose if seen is None else seen

        return measured

    @staticmethod
    def _compiled(ms: MultiScenario, controllers: list[Any]) -> bool:
        """Whether the coupled QP runs on the compiled step: an instrument's ``qp.engine:
        compiled`` (which refuses what it does not run), or every instrument's ``auto`` where
        it runs. Otherwise the instruments' compiled steps are dropped: the reference
        coupled QP steps their reference parts."""
        asked = {inst.scenario.qp.get("engine", "auto") for inst in ms.instruments}
        auto = asked == {"auto"}
        use = "compiled" in asked or (auto and not coupled_unsupported(controllers))
        if not use:
            for c in controllers:
                if isinstance(c, QPController):
                    c.compiled = None
        return use

    @staticmethod
    def _prepare(sc: Any, mode: str, solver: str | None, extra: list[Any]) -> Any:
        """An instrument's controller and drive (a coupled one's own step never runs: the
        coupled QP steps it, on its compiled step's kernels or on its reference parts)."""
        return prepare(sc, "paper" if mode == "paper" else "qp", solver, constraints=extra)

    def _pairs(self, obstacles: list[list[ObstacleClearance]]) -> list[_Pair]:
        out = [
            _Pair(p, PairTrace(p.name, "tools", self.names[p.a], self.names[p.b], p.clearance_m))
            for p in self.tool_pairs
        ]
        for i, mine in enumerate(obstacles):
            for c in mine:
                name = f"{self.names[i]}~{c.name}"
                trace = PairTrace(name, "obstacle", self.names[i], c.name, c.clearance_m)
                out.append(_Pair(c, trace, i))
        return out

    def _check_start(self) -> None:
        """Refuse a start where a pair is already closer than its clearance."""
        state = self._reached()
        for pair in self.pairs:
            m = self._margin(pair, state)
            if m.margin < -self.tolerance:
                raise ConfigError("instruments.start", m.describe(None, self.tolerance))

    def _warm_up_coupled(self, solver: str | None) -> None:
        """The compiled coupled step's kernels compiled (or loaded from numba's cache) now,
        not in the first step: :data:`~qpucm.scenarios.dry_run.DRY_STEPS` coupled steps of
        a run built from a copy of the scenario, once per process and kind
        (:func:`qpucm.kernels.warmup.warm_up`), as :func:`qpucm.scenarios.runner.prepare`
        does for each instrument's own step. Nothing of this run is touched; a scenario that
        cannot be copied is not warmed up (its kernels then compile in its first step)."""
        if not isinstance(self.coupled, CompiledCoupledQP):
            return

        def dry() -> None:
            try:
                ms = faithful_copy(self.ms)
            except Exception:  # noqa: BLE001 - a caller's object that cannot be copied
                return
            twin = MultiRun(ms, self.mode, solver, dry=True)
            helper = self._joint_helper(twin)
            try:
                for k in range(DRY_STEPS):
                    if twin.ended:
                        break
                    twin.step(k)
            finally:
                if helper is not None:
                    helper.finish()

        warm_up(dry, self._coupled_kind())

    @staticmethod
    def _joint_helper(twin: MultiRun) -> precompile.Helper | None:
        """On a cold start, a second process that compiles the kernels the one-call coupled
        step's compile reaches last (:func:`qpucm.instruments.joint_problem.helper_jobs`)
        while this one compiles the rest, as a single step's dry run does
        (:mod:`qpucm.controllers.compiled_warmup`); None when the step is not one call."""
        coupled = twin.coupled
        assert isinstance(coupled, CompiledCoupledQP)
        moving = [i for i, hold in enumerate(twin.holds) if not hold]
        fused = coupled._joint(moving).fused
        if fused is None:
            return None
        return precompile.start(helper_jobs(fused), unless=(kjoint.step, fused))

    def _coupled_kind(self) -> tuple[Any, ...]:
        """What the coupled kernels' argument types depend on (an over-fine key costs a
        second dry run only): each instrument's robot, tool, path and extra constraints,
        which instruments hold, and the pairs' kinds."""
        per = tuple(
            (type(c).__qualname__, type(c.robot).__qualname__, c.robot.name,
             type(c.tool).__qualname__, type(inst.scenario.path).__qualname__,
             tuple(type(x).__qualname__ for x in getattr(c, "extra_constraints", ())))
            for c, inst in zip(self.controllers, self.ms.instruments, strict=True)
        )  # fmt: skip
        pairs = tuple(type(p.constraint).__qualname__ for p in self.pairs)
        return ("coupled", per, tuple(self.holds), pairs)

    # -- the loop -------------------------------------------------------------------------

    @property
    def ended(self) -> bool:
        """Every instrument's run has ended (done, stopped or out of time); a held one's
        ends with the others' (with the time limit when all are held)."""
        moving = [loop for loop, hold in zip(self.loops, self.holds, strict=True) if not hold]
        return all(loop.ended for loop in moving or self.loops)

    def run(self, progress: Progress | None = None) -> MultiRunRecord:
        """Every step until each instrument's run has ended; the record."""
        n_max = max(loop.n_max for loop in self.loops)
        for k in range(n_max):
            if self.ended:
                break
            self.step(k)
            if progress is not None:
                progress(k + 1, self._fraction())
        return self.finish()

    def step(self, k: int) -> None:
        """Step ``k`` of every instrument still running: the pairs graded at the poses
        reached (:meth:`grade`), then the commands (:meth:`command`)."""
        self.command(k, self.grade())

    def grade(self) -> Margin | None:
        """Each pair's distance and witnesses at the poses reached, appended to
        :attr:`series`; the first tool pair breached (None: all hold). A pair of tools takes
        the reached poses alone (:meth:`ToolClearance.graded`); the state of every instrument
        is built only for the other pairs, or a breach's margin."""
        poses = [d.robot.forward(d.q) for d in self.drives]
        state: State | None = None
        breach = None
        for pair, out in zip(self.pairs, self.series, strict=True):
            c = pair.constraint
            if pair.instrument >= 0 or not isinstance(c, ToolClearance):
                state = state or self._reached()
                breach = self._grade_one(pair, state, out, breach)
                continue
            got = c.graded(self._tools[c.a], poses[c.a], self._tools[c.b], poses[c.b])
            out.append(got)
            if breach is None and got[0] - c.clearance_m < -self.tolerance:
                breach = c.margin(state or self._reached())
        return breach

    def command(self, k: int, breach: Margin | None) -> None:
        """Step ``k``'s commands: (coupled) one QP for all, stopping every instrument at a
        ``breach``, then each instrument's loop one period."""
        if self.coupled is not None:
            held = [self._measured(self._held(i), i) for i in range(len(self.loops))]
            self.coupled.step_all(held, breach, k)
        for loop in self.loops:
            if not loop.ended:
                loop.advance(1)

    def finish(self) -> MultiRunRecord:
        """The record of the steps run; a held instrument's is complete when it ran to the
        end of the run without a stop."""
        records = {n: loop.finish() for n, loop in zip(self.names, self.loops, strict=True)}
        for name, loop, hold in zip(self.names, self.loops, self.holds, strict=True):
            if hold and not loop.ended:
                records[name].completed = True
                records[name].reason = "held its pose"
        return self._record(records, self.series)

    def _held(self, i: int) -> Held:
        d = self.drives[i]
        q = d.q.copy()
        return Held(q, d.robot.forward(q), not (self.loops[i].ended or self.holds[i]))

    def _measured(self, held: Held, i: int) -> Held:
        """``held`` with the pose instrument ``i``'s camera gives at its loop's next step
        (kept for the loop to record); unchanged without a camera or once it stopped."""
        camera, self._seen[i] = self.sensors[i], None
        if camera is None or not held.moving:
            return held
        self._seen[i] = camera(self.loops[i].k, held.pose)
        return dataclasses.replace(held, measured=self._seen[i])

    def _reached(self) -> State:
        """Every instrument at the pose it reached (``forward(q)``), for the grading."""
        insts, col = [], 0
        for i, d in enumerate(self.drives):
            c = self.controllers[i]
            nv = d.robot.nv
            q = d.q.copy()  # the Jacobian is left lazy: grading a margin needs none
            insts.append(
                InstrumentState(
                    c.tool, q, d.robot.forward(q), d.robot.jacobian, slice(col, col + nv),
                    self.names[i],
                )
            )  # fmt: skip
            col += nv
        k = max(loop.k for loop in self.loops)
        return State(tuple(insts), self.ms.dt, col, k * self.ms.dt)

    def _margin(self, pair: _Pair, state: State) -> Margin:
        if pair.instrument < 0:
            return pair.constraint.margin(state)
        return pair.constraint.margin(state.alone(pair.instrument))

    def _grade_one(
        self, pair: _Pair, state: State, out: list[tuple[float, Any, Any]], breach: Margin | None
    ) -> Margin | None:
        """``pair``'s distance and witnesses at ``state``, appended to ``out``; ``breach``, or
        this pair's margin when it is the first tool pair breached."""
        own = state if pair.instrument < 0 else state.alone(pair.instrument)
        m = pair.constraint.margin(own)
        a, b = pair.constraint.witness(own)
        out.append((m.value, a, b))
        if breach is None and pair.instrument < 0 and m.margin < -self.tolerance:
            return m
        return breach

    def _fraction(self) -> float:
        done = []
        for c, loop in zip(self.controllers, self.loops, strict=True):
            path = c.path
            if loop.ended or path is None or path.length <= 0.0:
                done.append(1.0 if loop.ended else loop.k / loop.n_max)
            else:
                done.append(float(loop.buf.cols["s_path_m"][max(loop.k - 1, 0)]) / path.length)
        return min(done)

    def _record(
        self, records: dict[str, Any], series: list[list[tuple[float, Any, Any]]]
    ) -> MultiRunRecord:
        for pair, got in zip(self.pairs, series, strict=True):
            t = pair.trace
            t.distance_m = np.array([g[0] for g in got])
            t.point_first_w = np.array([g[1] for g in got]).reshape(-1, 3)
            t.point_second_w = np.array([g[2] for g in got]).reshape(-1, 3)
        for name, rec in records.items():
            i = self.names.index(name)
            rec.meta.update(run_metadata(self.ms.instruments[i].scenario, self.controllers[i]))
        completed = all(r.completed for r in records.values())
        reasons = "; ".join(f"{n}: {r.reason}" for n, r in records.items())
        meta = {"spec": self.ms.spec, "seed": self.ms.seed, "mode": self.mode}
        return MultiRunRecord(
            self.ms.name,
            self.mode,
            records,
            [p.trace for p in self.pairs],
            completed,
            reasons,
            meta,
        )
