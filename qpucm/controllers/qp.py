"""The QP controller: one small QP over joint velocities per control step.

Decision variable: the joint velocity ``x = qdot`` (nv,): the 6 actuator rates of the
hexapod, the n joint rates of an arm, the body twist for the ideal robot. Tasks are written
in R_e and mapped through the robot's body Jacobian J (6, nv).

* **Objective** (weighted mode): ``||L_pf J x - v_t||^2`` in (mm/s)^2, the paper's
  path-following target (eqs. 1-5, optionally with a curvature feed-forward), plus the
  regulariser ``eps_twist ||D J x||^2 + eps_joint ||x||^2`` with
  ``D = diag(1, 1, 1, l, l, l)`` in mm/s, ``l`` the tool length: a rotation rate is priced as
  the speed it gives a point at the tool's length, so the free roll about a straight
  shaft stays bounded. **Path following comes first**: where a hard row is active the
  regulariser would bend the tip's velocity (PF median 2.33 um on ucm-word-6.3, against
  1.45 um for the paper's controller), so the weighted QP is re-solved ``refinements``
  times with the regulariser centred on the previous solution instead of on zero (proximal
  steps, the same Hessian and rows: warm, well conditioned). With a fixed active set each
  re-solve multiplies the pull by ``eps c / (1 + eps c)``, c the cost of the motion the row
  forces; two give the lexicographic figure (1.36 um) while the free directions keep the
  first solve's bounded motion. A 1000x smaller ``eps_twist``
  gives the same PF, but OSQP then fails its residual check on the hexapod spirals.
* **Hard constraints**: RCM as an equality on the two in-plane rows of d_rcm; UCM as an
  inequality ``||d_rcm|| <= d_max - margin`` in one of three forms (polyhedral facets,
  velocity damper, exact second-order cone); joint strokes and speeds as bounds. Outside
  the hole, alignment is the constraint and the approach the objective (eq. 46's QP form).
* **Lexicographic mode**: level 1 the hard constraints, level 2 path following, level 3
  regularisation, as a sequence of QPs: level 3 keeps level 2's optimal tip velocity.
* **Rows are checked** where they enter the QP, every step (:meth:`ConstraintRows.of`,
  the corrections): a kind outside the closed set, a wrong shape or a value that is not
  finite stops the robot with a reason naming the constraint, the kind and the fault.
* **Infeasibility is never silent**: with ``on_infeasible="stop"`` (default) an infeasible
  QP or a solver failure stops the robot with the solver's status; with ``"slack"`` the
  lateral rows get slack variables priced at ``slack_weight`` and the slack's size is
  recorded every step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.constraints import AlignmentEquality, RCMEquality, make_ucm_constraint
from qpucm.constraints.base import Constraint, Margin
from qpucm.constraints.monitor import SafetyOptions
from qpucm.controllers.base import Gains, Phase, StepRecord
from qpucm.controllers.compiled import CompiledStep, unsupported
from qpucm.controllers.compiled_extras import EngineHandover
from qpucm.controllers.qp_base import QPHost, QPOptions  # QPOptions: public here too
from qpucm.exceptions import ConfigError, GeometryError, RowsError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose, se3_exp
from qpucm.geometry.tools import Tool
from qpucm.kernels.linalg import dot
from qpucm.qp.builder import ConstraintRows
from qpucm.qp.solved import Solved
from qpucm.qp.stepper import StepSolver, refuse
from qpucm.robots.base import Robot
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.objectives import (
    ApproachObjective,
    PathFollowingObjective,
    PivotPenalty,
    Regularisation,
    Task,
)
from qpucm.tasks.state import State

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path


class QPController(QPHost):
    """Per-step QP over joint velocities; same interface as the paper's controller.

    The controller keeps the phase, the path progress, the solvers' warm starts and the
    record; the problem is built from :mod:`qpucm.tasks.objectives` tasks and
    :mod:`qpucm.constraints` constraints by :mod:`qpucm.qp`, which you can also call
    yourself (``qpucm.build_qp``, ``qpucm.solve``).

    Args:
        robot, tool, incision, path, gains, phase: see :class:`Controller`.
        options: :class:`QPOptions`.
        dt: the control period Te, s, over which the constraints are linearised.
        safety: the monitor's options; by default a breach of a hard constraint at the
            reached pose stops the robot.
        constraints: extra hard constraints of the inside phase (any object with the
            :class:`~qpucm.constraints.base.Constraint` protocol).
    """

    name = "qp"

    def __init__(
        self,
        robot: Robot,
        tool: Tool,
        incision: Incision,
        path: Path | None,
        gains: Gains,
        phase: Phase = "outside",
        options: QPOptions | None = None,
        dt: float = 0.01,
        safety: SafetyOptions | None = None,
        constraints: Sequence[Constraint] = (),
    ) -> None:
        super().__init__(robot, tool, incision, path, gains, phase, safety, constraints)
        self.options = options or QPOptions()
        o = self.options
        self.solver_name = o.solver
        self.stepper = StepSolver(o)  # the solvers, their warm starts, the corrections' seeds
        self._solvers = self.stepper.solvers
        self._history = self.stepper.history
        if incision.mode == "ucm" and o.ucm_form == "soc" and not self._solvers[0].supports_cones:
            raise ConfigError(
                "qp.ucm_form",
                f"soc needs a solver with second-order cones; {o.solver!r} has none: use clarabel",
            )
        self.lateral: Constraint = (
            RCMEquality(incision, gains.lam)
            if incision.mode == "rcm"
            else make_ucm_constraint(o.ucm_form, incision, o.facets, o.damper_xi, o.margin)
        )
        self.align = AlignmentEquality(incision, gains.lam)
        if self.strokes is not None:
            self.strokes.stroke_margin = o.stroke_margin
        self.regularisation = Regularisation(tool.length, o.eps_twist, o.eps_joint)
        self.approach_objective = ApproachObjective(incision, gains.gamma)
        self.path_objective = (
            PathFollowingObjective(self.path_task, incision, o.feedforward)
            if self.path_task is not None
            else None
        )
        self.pivot = (
            PivotPenalty(incision, o.pivot_weight)
            if incision.mode == "ucm" and o.pivot_weight > 0.0
            else None
        )
        self.dt = dt  # Te, s: the constraints linearise over one period (checked)
        #: why the ``auto`` engine handed over to the reference step mid-run ("": it did not)
        self.handover = ""
        self.compiled = self._compiled_step()

    def _compiled_step(self) -> CompiledStep | None:
        """The compiled step when the options ask for it (``auto``: where it applies)."""
        engine = self.options.engine
        if engine == "reference" or (engine == "auto" and unsupported(self)):
            return None
        return CompiledStep(self)

    @property
    def engine(self) -> str:
        """The engine in use: ``compiled`` or ``reference``."""
        return "reference" if self.compiled is None else "compiled"

    def step(self, q: Array, measured_pose: Pose | None = None) -> StepRecord:
        if self.compiled is not None:
            try:
                return self.compiled.step(q, measured_pose)
            except EngineHandover as why:  # auto: rows the compiled step cannot take
                self.compiled = None
                self.handover = str(why)
        before = self.solve_counts()
        rec = super().step(q, measured_pose)
        self.count_solves(rec, before)
        return rec

    def options_summary(self) -> dict[str, Any]:
        return asdict(self.options)

    def reset(self) -> None:
        super().reset()
        self.stepper.reset()
        if self.compiled is not None:
            self.compiled.reset()

    # -- the problem of this phase ------------------------------------------------------

    def tasks(self) -> list[Task]:
        """The objective's tasks in the current phase (priority 1, then 2)."""
        if self.phase == "outside" or self.path_objective is None:
            return [self.approach_objective, self.regularisation]
        extra: list[Task] = [self.pivot] if self.pivot is not None else []
        return [self.path_objective, self.regularisation, *extra]

    def constraints(self) -> list[Constraint]:
        """The hard constraints in the current phase (the bounds last)."""
        first = [self.align] if self.phase == "outside" else [self.lateral, *self.extra_constraints]
        limits = [self.strokes] if self.options.joint_limits and self.strokes is not None else []
        return [*first, *limits]

    # -- one step -----------------------------------------------------------------------

    def _step(self, q: Array, snap: Snapshot, t0: float, J: Array) -> StepRecord:
        try:
            done = self._advance_phase(snap)
            t_geo = perf_counter()
            state = self.state(q, snap.pose, snap)
            state.main._J = J
            tasks = self.tasks()
            if self.phase == "inside" and self.path_objective is not None:
                done = done or self.path_objective.path_target(state).projection.at_end
            rows = ConstraintRows.of(state, self.constraints())
            t_rows = perf_counter() - t_geo
            got = self._solve(state, tasks, rows, q)
        except GeometryError as err:
            return self.stop_record(str(err), "geometry")
        except RowsError as err:  # never dropped, never solved: the robot stops
            return self.stop_record(f"{err} at step {self.steps - 1}; robot stopped", "bad rows")
        t_end = perf_counter()
        sol = got.solution
        if got.x is None:
            return self.stop_record(
                f"QP {sol.status} (solver {self.options.solver}); robot stopped",
                sol.status,
                sol,
                t_geo - t0,
            )
        build = t_rows + got.build_s
        return self.command_record(got, J, snap, done, (t_geo - t0, build, t_end - t_geo - build))

    def command_record(
        self, got: Solved, J: Array, snap: Snapshot, done: bool, times: tuple[float, float, float]
    ) -> StepRecord:
        """The record of a command solved as ``got`` (its ``x`` (nv,) this robot's joint
        velocity), ``J`` (6, nv) the body Jacobian, ``snap`` the geometry seen, ``times`` the
        step's (geometry, build, solve) seconds."""
        assert got.x is not None
        x, sol = got.x, got.solution
        geometry_s, build_s, solve_s = times
        return StepRecord(
            x,
            dot(J, x),
            self.phase,
            done=done,
            lateral=snap.lateral,
            region=self._region(snap),
            geometry_s=geometry_s,
            build_s=build_s,
            solve_s=solve_s,
            solver_status=sol.status,
            iterations=sol.iterations,
            residual=sol.residual,
            slack=got.slack,
        )

    def _region(self, snap: Snapshot) -> str:
        if self.phase == "outside":
            return "outside"
        return "rcm" if self.incision.mode == "rcm" else self.ucm_region(snap.lateral)

    # -- solving --------------------------------------------------------------------------

    def _solve(self, state: State, tasks: list[Task], rows: ConstraintRows, q: Array) -> Solved:
        """The step, with second-order corrections of the rows (see :mod:`qpucm.qp.corrections`)
        and, when they did not settle, a refusal of a step predicted to breach."""
        got = self.stepper.solve(
            state, tasks, rows, self.phase == "inside", lambda x: self._after(state, q, x)
        )
        best = got.solved
        if best.x is not None and not got.settled:
            ahead = self._predicted_breach(state, q, best.x)
            if ahead is not None:
                refuse(best, ahead.describe(None, self.monitor.tolerance))
        return best

    def _after(self, state: State, q: Array, x: Array) -> State:
        """The state at the pose the joint velocity ``x`` reaches after one period."""
        pose = state.main.pose
        if self.robot.name == "ideal":  # the ideal robot integrates the twist exactly
            dR, dp = se3_exp(np.asarray(x, float) * self.dt)
        else:  # the model's motion over the step, applied to the pose the controller sees
            motion = self.robot.step_motion(q, x, self.dt)
            dR, dp = motion.R, motion.p
        # pose * motion in the kernels' loops, as the compiled step's motion takes it
        nxt = Pose(dot(pose.R, dR), dot(pose.R, dp) + pose.p)
        after = self.state(q, nxt)
        after.t = state.t + self.dt  # the pose one period later
        return after

    def _predicted_breach(self, state: State, q: Array, x: Array) -> Margin | None:
        """The true margins of the inside constraints at the pose ``x`` leads to: the robot
        stops before a breach rather than after it."""
        after = self._after(state, q, x)
        for c in (self.lateral, *self.extra_constraints):
            m = c.margin(after)
            if self.breached(m):
                return m
        return None
