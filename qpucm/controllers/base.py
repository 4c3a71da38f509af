"""What every controller shares: gains, the per-step record, the phase logic.

A controller is built from a robot, a tool, an incision, a path and gains, and is called
in a loop the user owns::

    rec = controller.step(q)            # or controller.step(q, measured_pose)
    q = drive.command(rec.qdot, Te).q

The paper's null-space controller and the QP expose this same interface, so they swap in
one line.
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import TYPE_CHECKING, Literal

import numpy as np

from qpucm.constraints import RCMEquality, UCMCone
from qpucm.constraints.base import Constraint, Margin
from qpucm.constraints.limits import JointStrokes, Limiter, LimiterWatch
from qpucm.constraints.monitor import (
    ConstraintMonitor,
    SafetyOptions,
    Verdict,
    jacobian_problem,
)
from qpucm.controllers.margins import MarginKeys, binding_rows
from qpucm.controllers.progress import ProgressWatch
from qpucm.exceptions import ConfigError, GeometryError, quote
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool, si_number
from qpucm.robots.base import Robot
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import Snapshot, snapshot
from qpucm.tasks.path_following import ApproachTask, PathFollowingTask, PathTarget
from qpucm.tasks.state import State

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

Phase = Literal["outside", "inside"]


@dataclass(frozen=True)
class Gains:
    """Controller gains, SI units.

    Attributes:
        lam: lambda, gain of the alignment / lateral task, 1/s, > 0.
        gamma: gamma, gain of the approach task (outside phase), 1/s, > 0.
        v_tis: tool tip speed along the path, m/s, up to 0.1 m/s (:data:`V_TIS_MAX_M_S`).
        beta: return gain of the path-following law, 1/s (negative).
        approach_tolerance: the outside phase ends when the tip is this close to O_r, m,
            up to 10 mm.
        window: how far ahead of its progress the path projection may look, m, up to 0.1 m.

    Raises:
        ConfigError: naming the argument (``Gains.v_tis``...) and its SI unit, for a value
            that is not a number or not plausible (``Gains(v_tis=2.0)`` asks for 2 m/s); the
            scenario loader checks its own keys (``gains.v_tis_mm_s``...) first.
    """

    lam: float = 1.0
    gamma: float = 1.0
    v_tis: float = 2e-3
    beta: float = -3.0
    approach_tolerance: float = 5e-5
    window: float = 1e-3

    def __post_init__(self) -> None:
        for name, hi, what, unit in _GAIN_RANGES:
            v = si_number(f"Gains.{name}", getattr(self, name), 0.0, hi, what, unit, lo_open=True)
            object.__setattr__(self, name, v)
        beta = self.beta
        if isinstance(beta, bool) or not isinstance(beta, numbers.Real):
            raise ConfigError("Gains.beta", f"must be a number in 1/s, got {quote(beta)}")
        if not (math.isfinite(beta) and beta < 0):
            raise ConfigError(
                "Gains.beta", f"must be < 0 1/s (it points back to the path), got {beta!r}"
            )
        object.__setattr__(self, "beta", float(beta))


#: Plausible tip speed ``Gains.v_tis``, m/s: at most 0.1 m/s (100 mm/s).
V_TIS_MAX_M_S = 0.1
#: (argument, largest plausible value, what it is, SI unit) of the positive gains.
_GAIN_RANGES = (
    ("lam", math.inf, "gain lambda", "1/s"),
    ("gamma", math.inf, "gain gamma", "1/s"),
    ("v_tis", V_TIS_MAX_M_S, "tip speed", "m/s"),
    ("approach_tolerance", 1e-2, "approach tolerance", "m"),
    ("window", 0.1, "projection window", "m"),
)
#: The largest plausible value of each positive gain, SI (the scenario reader's mm ranges).
GAIN_MAX_SI = {name: hi for name, hi, _what, _unit in _GAIN_RANGES}


def _constraint_label(k: int, c: object) -> str:
    """``constraints[k] (its repr)``, for messages."""
    name = getattr(c, "name", None)
    shown = repr(name) if isinstance(name, str) and name else quote(c, 60)
    return f"constraints[{k}] ({shown})"


def check_constraints(constraints: Sequence[Constraint]) -> list[Constraint]:
    """``constraints`` as a list, each checked to have the members of the
    :class:`~qpucm.constraints.base.Constraint` protocol: ``name`` (a str), ``rows(state)``
    and ``margin(state)`` (callables).

    Raises:
        ConfigError: naming ``constraints[k]`` (and the object) and the missing member.
    """
    if isinstance(constraints, (str, bytes)) or not hasattr(constraints, "__iter__"):
        raise ConfigError("constraints", f"must be a list of constraints, got {quote(constraints)}")
    out = list(constraints)
    need = "a constraint needs name (a str), rows(state) and margin(state) (see qpucm.Constraint)"
    for k, c in enumerate(out):
        missing = [m for m in ("name", "rows", "margin") if not hasattr(c, m)]
        if missing:
            raise ConfigError(_constraint_label(k, c), f"has no {', '.join(missing)}; {need}")
        if not isinstance(c.name, str):
            raise ConfigError(
                _constraint_label(k, c), f"name must be a str, got {quote(c.name)}; {need}"
            )
        for member in ("rows", "margin"):
            if not callable(getattr(c, member)):
                raise ConfigError(_constraint_label(k, c), f"{member} is not callable; {need}")
    return out


def check_margins(constraints: Sequence[Constraint], state: State) -> None:
    """Evaluate each constraint's ``margin(state)`` once and check that it is a
    :class:`~qpucm.constraints.base.Margin` (the first inside step does it, so that a
    ``margin()`` returning a float fails with its name, not an AttributeError later).

    Raises:
        ConfigError: naming ``constraints[k]`` and the type it returned.
    """
    for k, c in enumerate(constraints):
        m = c.margin(state)
        if not isinstance(m, Margin):
            raise ConfigError(
                f"{_constraint_label(k, c)}.margin",
                f"returned {type(m).__name__} {quote(m, 40)}; it must return a qpucm.Margin("
                "constraint, quantity, value, bound, margin), SI, margin >= 0 when it holds",
            )


@dataclass
class StepRecord:
    """What one controller step decided, with its timings.

    Attributes:
        qdot: joint velocity command (nv,), m/s or rad/s (zeros when ``stop``).
        twist: the corresponding body twist of R_e (6,), ``(v, omega)`` in R_e.
        phase: ``"outside"`` or ``"inside"`` (the phase this step was computed in).
        done: the task is finished (end of the path, or the approach for outside-only runs).
        stop: the controller asks to stop the robot (infeasible QP, solver failure, singular
            geometry); ``reason`` says why.
        lateral: ||d_rcm|| seen by the controller, m.
        region: UCM region (``free``, ``safe``, ``critical``, ``dangerous``), or the phase.
        alpha_obs: the paper's spring stiffness (NaN for controllers without one).
        geometry_s, build_s, solve_s, total_s: time spent in geometry and kinematics, in
            building the problem, in the solver, and in the whole step, s.
        solver_status, iterations, residual, slack: the QP's status, iterations, worst
            hard-constraint violation, and slack size (0 for the paper's controller).
        margin: the true margin of the lateral constraint at the pose the robot reached
            when the step began, m (NaN outside); see :mod:`qpucm.constraints.monitor`.
        breaches: the hard constraints breached at that pose (each a ``Margin``).
        solves, iterations_total: the QP solves of the step (its refinements, corrections
            and a backend's retry included) and their iterations summed (-1 when the
            backend does not report them); ``iterations`` is the last solve's alone.
        margins: every hard constraint the monitor graded at that pose, ``{name: signed
            margin}``, SI (m, or rad for an angle or a revolute stroke; negative when
            breached): the lateral one (``rcm`` or ``ucm``) and the extra ones in the
            inside phase, the strokes (``stroke``) in both (names of
            :class:`~qpucm.controllers.margins.MarginKeys`).
    """

    qdot: Array
    twist: Array
    phase: Phase
    done: bool = False
    stop: bool = False
    reason: str = ""
    lateral: float = math.nan
    region: str = ""
    alpha_obs: float = math.nan
    geometry_s: float = 0.0
    build_s: float = 0.0
    solve_s: float = 0.0
    total_s: float = 0.0
    solver_status: str = ""
    iterations: int = 0
    residual: float = 0.0
    slack: float = 0.0
    margin: float = math.nan
    breaches: list[Margin] = field(default_factory=list)
    solves: int = 0
    iterations_total: int = 0
    margins: dict[str, float] = field(default_factory=dict)


@dataclass
class StepStart:
    """What :meth:`Controller.begin_step` found before any command.

    Attributes:
        k: the step's index. snap: the tool's geometry at the pose the controller sees.
        verdict: the monitor's grades at the pose reached (``forward(q)``).
        J: (6, nv) the body Jacobian at ``q`` (zeros when it could not be evaluated).
        why: the reason the robot must stop now, or ``""``.
    """

    k: int
    snap: Snapshot
    verdict: Verdict
    J: Array
    why: str


class Controller(ABC):
    """Base of the controllers: holds the scene and the phase/progress state.

    Args:
        robot: the robot carrying the tool (its body Jacobian maps qdot to the twist of R_e).
        tool: the tool, in R_e.
        incision: the incision hole, in the world.
        path: the path the tip must follow (world), or None for an approach-only task.
        gains: the gains.
        phase: the starting phase.
        safety: what the monitor checks and whether a breach stops the robot
            (:class:`~qpucm.constraints.monitor.SafetyOptions`).
        constraints: hard constraints of the inside phase besides the incision's own (a
            second wall, a canal, a cone of directions, your own): the QP holds them, and
            the monitor grades them for every controller. Each must have ``name`` (a str),
            ``rows(state)`` and ``margin(state)``: checked here (ConfigError naming
            ``constraints[k]``), and ``margin``'s result (a ``Margin``) at its first use.

    Every step first grades the pose the robot reached (``forward(q)``): the true margins of
    the hard constraints, the tool through the hole, a usable Jacobian. A breach stops the
    robot when ``stop_on_breach`` (the QP's default) and is recorded either way; a failed
    precondition always stops it. In the inside phase, a path progress that stalls for
    ``safety.no_progress_s`` stops the robot with what limited it (counted from the start of
    the inside phase: an approach before it does not count).
    """

    name = "controller"
    solver_name: str | None = None
    #: whether a breach stops the robot when ``SafetyOptions.stop_on_breach`` is None
    stops_on_breach = True

    def __init__(
        self,
        robot: Robot,
        tool: Tool,
        incision: Incision,
        path: Path | None,
        gains: Gains,
        phase: Phase = "outside",
        safety: SafetyOptions | None = None,
        constraints: Sequence[Constraint] = (),
    ) -> None:
        self.robot = robot
        self.tool = tool
        self.incision = incision
        self.path = path
        self.gains = gains
        self.start_phase: Phase = phase
        self.phase: Phase = phase
        self.alignment = AlignmentTask()
        self.approach = ApproachTask()
        self.path_task = (
            PathFollowingTask(path, gains.v_tis, gains.beta, gains.window) if path else None
        )
        self.dt = 0.01  # Te, s; the simulator sets the loop's period
        self.steps = 0  # steps since the last reset
        #: the time of the pose being graded, s: ``k Te`` during step k (a moving obstacle
        #: reads it through :attr:`State.t`); the loop sets it for the final pose
        self.clock_s = 0.0
        self.extra_constraints: list[Constraint] = check_constraints(constraints)
        self._margins_checked = False  # the extra constraints' margin() types, at first use
        limits = robot.limits
        self.strokes = JointStrokes(limits, robot.joint_unit) if limits is not None else None
        self.configure_safety(safety or SafetyOptions())

    def configure_safety(self, safety: SafetyOptions) -> None:
        """Use ``safety`` from now on (rebuilds the monitor and the progress watch)."""
        self.safety = safety
        lateral: Constraint = (
            RCMEquality(self.incision, self.gains.lam)
            if self.incision.mode == "rcm"
            else UCMCone(self.incision)
        )
        self.monitor = ConstraintMonitor(
            self.incision,
            [lateral, *self.extra_constraints],
            [self.strokes] if self.strokes is not None else [],
            safety.breach_tolerance,
            self.gains.approach_tolerance,
        )
        self.margin_keys = MarginKeys.of_monitor(self.monitor, self.incision.mode)
        length = self.path.length if self.path is not None else 0.0
        self.progress = ProgressWatch(safety.no_progress_s, self.gains.v_tis, length, self.robot.nv)
        self._limiters = LimiterWatch()  # the joint bounds each command reached
        self._entry: tuple[int, float] | None = None  # (step, lateral) entering the hole

    def state(self, q: Array, pose: Pose, snap: Snapshot | None = None) -> State:
        """The :class:`State` at configuration ``q`` (nq,) with the tool at ``pose``
        (world <- R_e), ``snap`` its already computed snapshot at the main incision."""
        st = State.single(
            self.tool, q, pose, self.robot.jacobian, self.dt, self.robot.nv, self.clock_s
        )
        if snap is not None:
            st.main._snaps[id(self.incision)] = (self.incision, snap)
        return st

    @property
    def dt(self) -> float:
        """The control period Te (s): the QP linearises its constraints over it, and the loop
        that runs the controller sets it (:func:`qpucm.simulation.simulator.simulate`)."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        number = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or value <= 0.0:
            raise ConfigError("dt", f"must be a finite period > 0 s, got {quote(value)}")
        self._dt = float(value)

    @property
    def stop_on_breach(self) -> bool:
        s = self.safety.stop_on_breach
        return self.stops_on_breach if s is None else s

    def reset(self) -> None:
        """Back to the starting phase and the start of the path."""
        self.phase = self.start_phase
        self.steps = 0
        self.clock_s = 0.0
        self.monitor.reset()
        self.progress.reset()
        self._entry = None
        if self.path_task is not None:
            self.path_task.reset()

    def step(self, q: Array, measured_pose: Pose | None = None) -> StepRecord:
        """One control step at configuration ``q`` (nq,).

        ``measured_pose`` (world <- R_e) replaces ``robot.forward(q)`` when the pose comes
        from a sensor; the Jacobian is still evaluated at ``q``, and the monitor always
        grades ``forward(q)``, the pose the robot reached.
        """
        t0 = perf_counter()
        pre = self.begin_step(q, measured_pose)
        rec = self.halt_record(pre.why) if pre.why else self._step(q, pre.snap, t0, pre.J)
        return self.end_step(q, pre, rec, t0)

    def begin_step(self, q: Array, measured_pose: Pose | None = None) -> StepStart:
        """The first half of :meth:`step`: count the step, grade the pose reached, evaluate
        the Jacobian, and say whether the robot must stop before any command (a coupled
        controller of several instruments, :mod:`qpucm.instruments.coupled`, runs it for
        each instrument, then one QP for all)."""
        k = self.steps
        self.steps += 1
        self.clock_s = k * self.dt
        truth = snapshot(self.robot.forward(q), self.tool, self.incision)
        snap = truth if measured_pose is None else snapshot(measured_pose, self.tool, self.incision)
        verdict = self.check_reached(q, truth)
        try:
            J = self.robot.jacobian(q)
        except (GeometryError, np.linalg.LinAlgError) as err:  # e.g. a near-singular hexapod
            J, why = np.zeros((6, self.robot.nv)), str(err)
        else:
            why = self._must_stop(verdict, J, k)
        return StepStart(k, snap, verdict, J, why)

    def end_step(self, q: Array, pre: StepStart, rec: StepRecord, t0: float) -> StepRecord:
        """The second half of :meth:`step`: the margins graded in :meth:`begin_step` into
        the record ``rec`` of the command, then the progress watch."""
        rec.margin = pre.verdict.lateral_margin
        rec.breaches = pre.verdict.breaches
        rec.margins = self.margin_keys.of(pre.verdict)
        if not rec.stop and rec.phase == "inside" and self.path_task is not None:
            rec = self.watch_progress(q, rec, pre.k)
        rec.total_s = perf_counter() - t0
        return rec

    def check_reached(self, q: Array, truth: Snapshot | None = None) -> Verdict:
        """The monitor's verdict at ``forward(q)`` (``truth``, its snapshot, if known)."""
        pose = truth.pose if truth is not None else self.robot.forward(q)
        state = self.state(q, pose, truth)
        inside = self.phase == "inside"
        if inside:
            self.check_margins_once(self.extra_constraints, state)
        v = self.monitor.check(state, inside)
        if inside and self.incision.mode == "rcm" and self.start_phase == "outside":
            self.note_entry(state.snapshot(self.incision).lateral)
            v.breaches = [m for m in v.breaches if self.breached(m)]
        return v

    def check_margins_once(self, constraints: Sequence[Constraint], state: State) -> None:
        """At the first inside step only: each constraint's ``margin(state)`` is a
        :class:`Margin` (a wrong type raises, naming the constraint)."""
        if not self._margins_checked:
            check_margins(constraints, state)
            self._margins_checked = True

    def note_entry(self, lateral: float) -> None:
        """Note the first inside step of an RCM approach and its lateral error (m): the
        start of the entry allowance that :meth:`breached` lets decay."""
        if self._entry is None:
            self._entry = (self.steps, lateral)

    def breached(self, m: Margin) -> bool:
        """``m`` is a breach: below ``-tolerance``, or, for RCM after an approach, below
        the decay of the entry error. An approach ends with the tip within
        ``approach_tolerance`` of O_r, so RCM's lateral error starts there, not at 0, and
        decays at the rate lambda: until it has, the RCM bound is ``d_entry exp(-lambda t)``."""
        allowed = 0.0
        if m.constraint == "rcm" and self._entry is not None:
            k0, d0 = self._entry
            allowed = d0 * math.exp(-self.gains.lam * self.dt * (self.steps - k0))
        return m.margin < -(allowed + self.monitor.tolerance)

    def _must_stop(self, v: Verdict, J: Array, k: int) -> str:
        """The reason to stop before computing a command, or ``""``."""
        if v.precondition:
            return f"{v.precondition} at step {k}"
        if self.safety.check_jacobian and not self.robot.jacobian_conditioned:
            bad = jacobian_problem(J)
            if bad:
                return f"{bad} at step {k}"
        if v.breaches and self.stop_on_breach:
            return v.breaches[0].describe(k, self.monitor.tolerance)
        return ""

    def halt_record(self, reason: str, status: str = "") -> StepRecord:
        """A stop command (zero velocity) with its reason (and the solver's ``status``:
        ``"bad rows"`` when rows could not enter the QP)."""
        nv = self.robot.nv
        return StepRecord(
            np.zeros(nv), np.zeros(6), self.phase, stop=True, reason=reason, solver_status=status
        )

    def watch_progress(self, q: Array, rec: StepRecord, k: int) -> StepRecord:
        limits = self.robot.limits
        limiters = self._limiters(q, rec.qdot, limits, self.dt) if limits is not None else ()
        return self._progress(rec, k, limiters, q)

    def _progress(
        self, rec: StepRecord, k: int, limiters: tuple[Limiter, ...], q: Array | None = None
    ) -> StepRecord:
        """``rec``, or a stop when the path progress has stalled (``limiters``: the joint
        bounds this step's command reached; at a stall, the constraints near their bound
        or whose rows bound the command at ``q`` are named)."""
        assert self.path_task is not None  # checked by the caller

        def active(margins: Mapping[str, float]) -> list[str]:  # called only at a stall
            return self.margin_keys.active(margins, self.binding_constraints(q, rec.qdot))

        why = self.progress.update(self.path_task.s, k * self.dt, limiters, rec.margins, active)
        return self.stalled_record(rec, why) if why else rec

    def binding_constraints(self, q: Array | None, qdot: Array) -> list[str]:
        """The extra constraints whose rows at ``q`` bind the command ``qdot``."""
        if q is None or not self.extra_constraints:
            return []
        state = self.state(q, self.robot.forward(q))
        keys = self.margin_keys
        return binding_rows(self.extra_constraints, keys.extra, state, qdot)

    def stalled_record(self, rec: StepRecord, why: str) -> StepRecord:
        """The stop that replaces ``rec`` when the progress watch said ``why``."""
        stopped = self.halt_record(why)
        stopped.lateral, stopped.region = rec.lateral, rec.region
        stopped.margin, stopped.breaches, stopped.margins = rec.margin, rec.breaches, rec.margins
        stopped.solves, stopped.iterations_total = rec.solves, rec.iterations_total
        return stopped

    def progress_summary(self) -> str:
        """Where the path progress is and what limited the commands (for time limits)."""
        if self.path_task is None:
            return ""
        return f"{self.progress.where(self.path_task.s)}; {self.progress.summary()}"

    @abstractmethod
    def _step(self, q: Array, snap: Snapshot, t0: float, J: Array) -> StepRecord:
        """Compute the command from the snapshot and the body Jacobian ``J`` (6, nv) at
        ``q``; ``t0`` is the step's start time."""

    def _approach_done(self, snap: Snapshot) -> bool:
        e = self.approach.error(snap)
        return float(np.sqrt(e @ e)) <= self.gains.approach_tolerance

    def _advance_phase(self, snap: Snapshot) -> bool:
        """Switch outside -> inside when the tip reached O_r; True if the task is done.

        The progress watch restarts then: the approach's time does not count against the
        path's progress (``safety.no_progress_s`` applies to the path alone)."""
        if self.phase == "outside" and self._approach_done(snap):
            if self.path_task is None:
                return True
            self.phase = "inside"
            self.progress.restart((self.steps - 1) * self.dt)  # this step's time, s
        return False

    def _path_target(self, snap: Snapshot) -> PathTarget:
        if self.path_task is None:
            raise ConfigError("path", "the inside phase needs a path")
        return self.path_task.target(snap)

    def ucm_region(self, lateral: float) -> str:
        """The UCM region of Sec. 5.1/5.2 at lateral distance ``lateral`` (m)."""
        inc = self.incision
        if lateral <= inc.d_min:
            return "free"
        if lateral <= inc.d_max:
            return "safe"
        if lateral <= inc.d_cri:
            return "critical"
        return "dangerous"
