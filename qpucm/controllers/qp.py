"""The QP controller: one small QP over joint velocities per control step.

Decision variable: the joint velocity ``x = qdot`` (nv,): the 6 actuator rates of the
hexapod, the n joint rates of an arm, the body twist for the ideal robot. Tasks are written
in R_e and mapped through the robot's body Jacobian J (6, nv).

* **Objective** (weighted mode): ``||L_pf J x - v_t||^2`` in (mm/s)^2, the paper's
  path-following target (eqs. 1-5, optionally with a curvature feed-forward), plus the
  regulariser ``eps_twist ||D J x||^2 + eps_joint ||x||^2`` with
  ``D = diag(1, 1, 1, l, l, l)`` in mm/s, ``l`` the tool length: a rotation rate is priced as
  the speed it gives a point at the tool's length, so the free roll about a straight
  shaft stays bounded.
* **Hard constraints**: RCM as an equality on the two in-plane rows of d_rcm; UCM as an
  inequality ``||d_rcm|| <= d_max - margin`` in one of three forms (polyhedral facets,
  velocity damper, exact second-order cone); joint strokes and speeds as bounds. Outside
  the hole, alignment is the constraint and the approach the objective (eq. 46's QP form).
* **Lexicographic mode**: level 1 the hard constraints, level 2 path following, level 3
  regularisation, as a sequence of QPs: level 3 keeps level 2's optimal tip velocity.
* **Infeasibility is never silent**: with ``on_infeasible="stop"`` (default) an infeasible
  QP or a solver failure stops the robot with the solver's status; with ``"slack"`` the
  lateral rows get slack variables priced at ``slack_weight`` and the slack's size is
  recorded every step.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.constraints import (
    UCM_FORMS,
    AlignmentEquality,
    RCMEquality,
    Rows,
    joint_velocity_bounds,
    make_ucm_constraint,
    predicted_mismatch,
)
from qpucm.constraints.base import Margin
from qpucm.constraints.monitor import SafetyOptions
from qpucm.controllers.base import Controller, Gains, Phase, StepRecord
from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import Tool
from qpucm.robots.base import Robot
from qpucm.scenarios.schema import MM, Fields
from qpucm.solvers import QPProblem, QPSolution, SecondOrderCone, make_solver
from qpucm.tasks.geometry import Snapshot, snapshot
from qpucm.tasks.path_following import PathFollowingTask

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

TO_MM = 1e3
HIERARCHIES = ("weighted", "lexicographic")


@dataclass(frozen=True)
class QPOptions:
    """Options of the QP controller (SI units; the scenario's ``qp:`` section is in mm).

    Attributes:
        solver: backend name (see ``qpucm.solvers.available_solvers``); default ``daqp``,
            ``clarabel`` for the cone form.
        ucm_form: ``polyhedral``, ``damper`` or ``soc``.
        facets: number of facets m of the polyhedral form.
        damper_xi: the damper's gain xi in (0, 1] (fraction of the remaining margin per step).
        margin: safety margin under d_max, m (for sensing noise).
        hierarchy: ``weighted`` or ``lexicographic``.
        feedforward: add the path's curvature to the tip target (aim along the secant).
        eps_twist, eps_joint: regularisation weights (dimensionless, relative to the
            path-following cost in (mm/s)^2).
        pivot_weight: UCM only, price of the tool's lateral velocity at the incision,
            relative to the path-following cost (both in (mm/s)^2); 0 lets the regulariser
            alone choose, which slides the tool to the wall.
        joint_limits: enforce strokes and speeds as bounds.
        stroke_margin: keep this far inside the strokes, m (or rad).
        on_infeasible: ``stop`` or ``slack``.
        slack_weight: price of slack, per mm^2.
        residual_tolerance: a solution violating a hard row by more than this (mm) is
            treated as a failure.
        corrections: at most this many second-order corrections of the lateral rows per
            step: after a solve, the true lateral vector at the predicted pose replaces the
            linear prediction and the QP is solved again (warm), until the mismatch settles
            to 1e-5 mm. 0 keeps the first-order rows (the linearisation error is then about
            ``omega^2 Te^2 l / 2`` a step: 10 um on rcm-spiral-7.2).
    """

    solver: str = ""
    ucm_form: str = "polyhedral"
    facets: int = 16
    damper_xi: float = 0.5
    margin: float = 0.0
    hierarchy: str = "weighted"
    feedforward: bool = False
    eps_twist: float = 1e-4
    eps_joint: float = 1e-9
    pivot_weight: float = 0.0
    joint_limits: bool = True
    stroke_margin: float = 0.0
    on_infeasible: str = "stop"
    slack_weight: float = 1e6
    residual_tolerance: float = 1e-6
    corrections: int = 3

    def __post_init__(self) -> None:
        if self.ucm_form not in UCM_FORMS:
            raise ConfigError("qp.ucm_form", f"{self.ucm_form!r}; allowed: {', '.join(UCM_FORMS)}")
        if self.hierarchy not in HIERARCHIES:
            raise ConfigError(
                "qp.hierarchy", f"{self.hierarchy!r}; allowed: weighted, lexicographic"
            )
        if self.on_infeasible not in ("stop", "slack"):
            raise ConfigError("qp.on_infeasible", f"{self.on_infeasible!r}; allowed: stop, slack")
        if self.on_infeasible == "slack" and self.ucm_form == "soc":
            raise ConfigError("qp.on_infeasible", "slack is not available with ucm_form soc")
        if not self.solver:
            object.__setattr__(self, "solver", "clarabel" if self.ucm_form == "soc" else "daqp")

    @staticmethod
    def from_spec(spec: dict[str, Any], solver: str | None = None) -> QPOptions:
        """Options from a scenario's ``qp:`` section (mm at the edge); ``solver`` overrides."""
        f = Fields(spec, "qp")
        d = QPOptions()
        opts = QPOptions(
            solver=solver or f.string("solver", ""),
            ucm_form=f.string("ucm_form", d.ucm_form, UCM_FORMS),
            facets=f.integer("facets", d.facets, minimum=3),
            damper_xi=f.number("damper_xi", d.damper_xi, positive=True),
            margin=f.number("margin_mm", 0.0, minimum=0.0) * MM,
            hierarchy=f.string("hierarchy", d.hierarchy, HIERARCHIES),
            feedforward=f.boolean("feedforward", d.feedforward),
            eps_twist=f.number("eps_twist", d.eps_twist, positive=True),
            eps_joint=f.number("eps_joint", d.eps_joint, positive=True),
            pivot_weight=f.number("pivot_weight", d.pivot_weight, minimum=0.0),
            joint_limits=f.boolean("joint_limits", d.joint_limits),
            stroke_margin=f.number("stroke_margin_mm", 0.0, minimum=0.0) * MM,
            on_infeasible=f.string("on_infeasible", d.on_infeasible, ("stop", "slack")),
            slack_weight=f.number("slack_weight", d.slack_weight, positive=True),
            residual_tolerance=f.number("residual_tolerance_mm", 1e-6, positive=True),
            corrections=f.integer("corrections", d.corrections, minimum=0),
        )
        f.done()
        return opts


@dataclass
class _Problem:
    """The pieces of one step's QP before they are stacked (x = qdot, nv)."""

    A_task: Array  # (3, nv) task rows of the objective, mm/s per unit of x
    b_task: Array  # (3,) target, mm/s
    P_reg: Array  # (nv, nv) regularisation Hessian R'R (weights folded in)
    rows: list[Rows]
    lb: Array | None
    ub: Array | None
    # (P, c) of the weighted objective, computed once a step: corrections only move rows
    cost: tuple[Array, Array] | None = None

    def with_rows(self, rows: list[Rows]) -> _Problem:
        """The same objective and bounds with other constraint rows."""
        return _Problem(self.A_task, self.b_task, self.P_reg, rows, self.lb, self.ub, self.cost)


class QPController(Controller):
    """Per-step QP over joint velocities; same interface as the paper's controller.

    Args:
        robot, tool, incision, path, gains, phase: see :class:`Controller`.
        options: :class:`QPOptions`.
        dt: the control period Te, s, over which the constraints are linearised.
        safety: the monitor's options; by default a breach of a hard constraint at the
            reached pose stops the robot.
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
    ) -> None:
        super().__init__(robot, tool, incision, path, gains, phase, safety)
        self.options = options or QPOptions()
        o = self.options
        self.solver_name = o.solver
        self._solvers = [make_solver(o.solver) for _ in range(3)]
        if incision.mode == "ucm" and o.ucm_form == "soc" and not self._solvers[0].supports_cones:
            raise ConfigError(
                "qp.ucm_form",
                f"soc needs a solver with second-order cones; {o.solver!r} has none: use clarabel",
            )
        self.rcm = RCMEquality(gains.lam)
        self.align = AlignmentEquality(gains.lam)
        self.ucm = (
            make_ucm_constraint(
                o.ucm_form, incision.d_max, incision.d_min, o.facets, o.damper_xi, o.margin
            )
            if incision.mode == "ucm"
            else None
        )
        lever = tool.length * TO_MM
        self._D = np.array([TO_MM, TO_MM, TO_MM, lever, lever, lever])  # diagonal of D
        self.dt = float(dt)  # Te, s: the constraints linearise over one period
        self._checked: tuple[object, ...] | None = None  # shapes of the last validated QP
        self._reg: tuple[bytes, Array] | None = None  # (J bytes, its regularisation Hessian)

    def options_summary(self) -> dict[str, Any]:
        return asdict(self.options)

    def reset(self) -> None:
        super().reset()
        for s in self._solvers:
            s.reset()

    def _step(self, q: Array, snap: Snapshot, t0: float, J: Array) -> StepRecord:
        try:
            done = self._advance_phase(snap)
            t_geo = perf_counter()
            prob, inside_done = self._build(q, snap, J)
            done = done or inside_done
            x, sol, slack, t_build = self._solve(prob, J.shape[1], q, snap, J)
        except GeometryError as err:
            return self._stopped(str(err), "geometry")
        t_end = perf_counter()
        if x is None:
            return self._stopped(
                f"QP {sol.status} (solver {self.options.solver}); robot stopped",
                sol.status,
                sol,
                t_geo - t0,
            )
        return StepRecord(
            x,
            J @ x,
            self.phase,
            done=done,
            lateral=snap.lateral,
            region=self._region(snap),
            geometry_s=t_geo - t0,
            build_s=t_build,
            solve_s=t_end - t_geo - t_build,
            solver_status=sol.status,
            iterations=sol.iterations,
            residual=sol.residual,
            slack=slack,
        )

    def _stopped(
        self, reason: str, status: str, sol: QPSolution | None = None, geo: float = 0.0
    ) -> StepRecord:
        zero = np.zeros(self.robot.nv)
        return StepRecord(
            zero,
            np.zeros(6),
            self.phase,
            stop=True,
            reason=reason,
            solver_status=status,
            iterations=sol.iterations if sol else 0,
            residual=sol.residual if sol else math.inf,
            geometry_s=geo,
        )

    def _region(self, snap: Snapshot) -> str:
        if self.phase == "outside":
            return "outside"
        return "rcm" if self.incision.mode == "rcm" else self.ucm_region(snap.lateral)

    # -- building ---------------------------------------------------------------------------

    def _build(self, q: Array, snap: Snapshot, J: Array) -> tuple[_Problem, bool]:
        dt, o = self.dt, self.options
        done = False
        if self.phase == "outside":
            A = TO_MM * (self.approach.jacobian(snap) @ J)
            b = -TO_MM * self.gains.gamma * self.approach.error(snap)
            rows = [self.align.rows(snap, J, dt)]
        else:
            target = self._path_target(snap)
            done = target.projection.at_end
            v_t = target.v_t
            if o.feedforward:
                kap = snap.pose.R.T @ target.projection.curvature
                v_t = v_t + 0.5 * target.alpha**2 * dt * kap
            A = TO_MM * (PathFollowingTask.jacobian(snap) @ J)
            b = TO_MM * v_t
            rows = self._lateral_rows(snap, J)
        lb = ub = None
        limits = self.robot.limits
        if o.joint_limits and limits is not None:
            lb, ub = joint_velocity_bounds(q, limits, dt, o.stroke_margin)
        P_reg = self._regularisation(J)
        if self.phase == "inside" and self.incision.mode == "ucm" and o.pivot_weight > 0.0:
            P_reg = P_reg + self._pivot_hessian(snap, J)
        return _Problem(A, b, P_reg, rows, lb, ub), done

    def _pivot_hessian(self, snap: Snapshot, J: Array) -> Array:
        """(nv, nv) ``w (1e3 B L J)'(1e3 B L J)``: the price of lateral velocity of the tool
        at the incision, in (mm/s)^2. It makes the QP pivot about the hole unless the path or
        the limits need the hole's width, instead of sliding to the wall because translation
        is cheaper than rotation in the regulariser."""
        M = TO_MM * (snap.plane_basis @ (snap.lateral_jacobian @ J))
        return self.options.pivot_weight * (M.T @ M)

    def _regularisation(self, J: Array) -> Array:
        """(nv, nv) Hessian ``R'R`` of the rows ``R = (sqrt(eps_twist) D J;
        sqrt(eps_joint) 1e3 I)``: ``eps_twist (DJ)'(DJ) + 1e6 eps_joint I``."""
        key = J.tobytes()
        if self._reg is not None and self._reg[0] == key:
            return self._reg[1]  # J did not change (the ideal robot: J = I)
        o = self.options
        DJ = self._D[:, None] * J
        P = o.eps_twist * (DJ.T @ DJ)
        P.flat[:: J.shape[1] + 1] += o.eps_joint * TO_MM * TO_MM
        self._reg = (key, P)  # shared between steps: nothing writes into a QP's arrays
        return P

    def _lateral_rows(self, snap: Snapshot, J: Array) -> list[Rows]:
        if self.incision.mode == "rcm":
            return [self.rcm.rows(snap, J, self.dt)]
        if self.ucm is None:  # pragma: no cover - set in __init__ for ucm mode
            raise ConfigError("incision.mode", "ucm without a UCM constraint")
        return [self.ucm.rows(snap, J, self.dt)]

    # -- solving ----------------------------------------------------------------------------

    def _solve(
        self, prob: _Problem, nv: int, q: Array, snap: Snapshot, J: Array
    ) -> tuple[Array | None, QPSolution, float, float]:
        """(x or None, last solution, slack size in mm, build time s), with corrections."""
        x, sol, slack, t_build = self._solve_once(prob, nv)
        m_prev = (0.0, 0.0, 0.0)  # the mismatch (m, m_norm) the last solve used, mm
        rounds = self.options.corrections if self.phase == "inside" else 0
        if x is not None and rounds and self._far_from_the_wall(snap, J, x):
            rounds = 0
        converged = rounds == 0
        for _ in range(rounds):
            if x is None or not any(r.shift is not None or r.norm_shift for r in prob.rows):
                converged = True
                break
            t = perf_counter()
            m, m_norm = predicted_mismatch(snap, self._predict(q, x, snap), J, x, self.dt)
            if _converged(m, m_norm, m_prev):  # the last solve already used this mismatch
                converged = True
                break
            m_prev = (float(m[0]), float(m[1]), m_norm)
            fixed = prob.with_rows([r.corrected(m, m_norm) for r in prob.rows])
            t_build += perf_counter() - t
            x2, sol2, slack2, t2 = self._solve_once(fixed, nv)
            t_build += t2
            if x2 is None:  # keep the first-order step rather than stop on a correction
                break
            x, sol, slack = x2, sol2, slack2
        if x is not None and not converged:
            ahead = self._predicted_breach(q, x, snap)
            if ahead is not None:
                what = ahead.describe(None, self.monitor.tolerance)
                sol.status = "step refused, " + what.replace("breached", "would be breached")
                return None, sol, slack, t_build
        return x, sol, slack, t_build

    def _predicted_breach(self, q: Array, x: Array, snap: Snapshot) -> Margin | None:
        """The corrections did not settle: grade the true lateral margin at the pose ``x``
        leads to, so that the robot stops before a breach rather than after it."""
        if self.monitor.lateral is None:  # pragma: no cover - always set
            return None
        m = self.monitor.lateral.margin(self._predict(q, x, snap), q)
        return m if self.breached(m) else None

    def _far_from_the_wall(self, snap: Snapshot, J: Array, x: Array) -> bool:
        """UCM only: the linear prediction of ||d|| after the step stays below 90 % of the
        bound, so a second-order error (nanometres to micrometres a step) cannot reach it."""
        if self.incision.mode != "ucm":
            return False
        d0, d1, d2 = (snap.d + self.dt * (snap.lateral_jacobian @ (J @ x))).tolist()
        bound = self.incision.d_max - self.options.margin
        return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < 0.9 * bound

    def _predict(self, q: Array, x: Array, snap: Snapshot) -> Snapshot:
        """Geometry at the pose the joint velocity ``x`` reaches after one period."""
        if self.robot.name == "ideal":  # the ideal robot integrates the twist exactly
            pose = snap.pose.moved(x, self.dt)
        else:  # the model's motion over the step, applied to the pose the controller sees
            pose = snap.pose * self.robot.step_motion(q, x, self.dt)
        return snapshot(pose, self.tool, self.incision)

    def _solve_once(self, prob: _Problem, nv: int) -> tuple[Array | None, QPSolution, float, float]:
        if self.options.hierarchy == "lexicographic":
            return self._solve_lexicographic(prob, nv)
        t = perf_counter()
        if prob.cost is None:
            A_t = prob.A_task.T
            prob.cost = (A_t @ prob.A_task + prob.P_reg, -(A_t @ prob.b_task))
        P, c = prob.cost
        qp, n_slack = self._assemble(P, c, prob, nv)
        t_build = perf_counter() - t
        sol = self._solvers[0].solve(qp)
        return self._accept(sol, nv, n_slack) + (t_build,)

    def _solve_lexicographic(
        self, prob: _Problem, nv: int
    ) -> tuple[Array | None, QPSolution, float, float]:
        t = perf_counter()
        tiny = 1e-12 * np.eye(nv)
        P2 = prob.A_task.T @ prob.A_task + tiny
        c2 = -prob.A_task.T @ prob.b_task
        qp2, n_slack = self._assemble(P2, c2, prob, nv)
        t_build = perf_counter() - t
        sol2 = self._solvers[1].solve(qp2)
        x2, sol2, slack = self._accept(sol2, nv, n_slack)
        if x2 is None:
            return None, sol2, slack, t_build
        t = perf_counter()
        keep = Rows("eq", prob.A_task, prob.A_task @ x2, name="level-2")  # no shift: not lateral
        level3 = prob.with_rows(prob.rows + [keep])
        P3 = prob.P_reg
        qp3, n_slack3 = self._assemble(P3, np.zeros(nv), level3, nv)
        t_build += perf_counter() - t
        sol3 = self._solvers[2].solve(qp3)
        x3, sol3, slack3 = self._accept(sol3, nv, n_slack3)
        if x3 is None:  # level 3 only regularises: level 2's answer is safe to use
            return x2, sol2, slack, t_build
        return x3, sol3, max(slack, slack3), t_build

    def _assemble(self, P: Array, c: Array, prob: _Problem, nv: int) -> tuple[QPProblem, int]:
        """Stack the rows into a QPProblem; with slack, append one slack per lateral row."""
        eq = [r for r in prob.rows if r.kind == "eq"]
        ineq = [r for r in prob.rows if r.kind == "ineq"]
        cones = [SecondOrderCone(r.M, r.v, r.radius) for r in prob.rows if r.kind == "cone"]
        slack = self.options.on_infeasible == "slack"
        if not slack:
            return self._qp_problem(P, c, eq, ineq, prob.lb, prob.ub, cones), 0
        n_eq = sum(len(r.v) for r in eq if r.name != "level-2") if slack else 0
        n_in = sum(len(r.v) for r in ineq) if slack else 0
        ns = n_eq + n_in
        A = _stack([r.M for r in eq], nv)
        b = np.concatenate([r.v for r in eq]) if eq else None
        G = _stack([r.M for r in ineq], nv)
        h = np.concatenate([r.v for r in ineq]) if ineq else None
        lb, ub = prob.lb, prob.ub
        if ns:
            P, c, A, G, lb, ub = self._with_slack(P, c, A, G, lb, ub, nv, n_eq, n_in)
            cones = [
                SecondOrderCone(np.hstack([k.F, np.zeros((len(k.g), ns))]), k.g, k.radius)
                for k in cones
            ]
        return QPProblem(P, c, G, h, A, b, lb, ub, cones), ns

    def _qp_problem(
        self,
        P: Array,
        c: Array,
        eq: list[Rows],
        ineq: list[Rows],
        lb: Array | None,
        ub: Array | None,
        cones: list[SecondOrderCone],
    ) -> QPProblem:
        """The QPProblem of these rows (no slack). Its shapes are validated the first time and
        whenever they change; a step with the same shapes reuses that check."""
        A = eq[0].M if len(eq) == 1 else _stack([r.M for r in eq], P.shape[0])
        b = eq[0].v if len(eq) == 1 else (np.concatenate([r.v for r in eq]) if eq else None)
        G = ineq[0].M if len(ineq) == 1 else _stack([r.M for r in ineq], P.shape[0])
        h = ineq[0].v if len(ineq) == 1 else (np.concatenate([r.v for r in ineq]) if ineq else None)
        shapes = (
            *(_shape(a) for a in (P, c, G, h, A, b, lb, ub)),
            *((k.F.shape, k.g.shape) for k in cones),
        )
        if shapes == self._checked:
            return QPProblem.unchecked(P, c, G, h, A, b, lb, ub, cones)
        qp = QPProblem(P, c, G, h, A, b, lb, ub, cones)
        self._checked = shapes
        return qp

    def _with_slack(
        self,
        P: Array,
        c: Array,
        A: Array | None,
        G: Array | None,
        lb: Array | None,
        ub: Array | None,
        nv: int,
        n_eq: int,
        n_in: int,
    ) -> tuple[Array, Array, Array | None, Array | None, Array | None, Array | None]:
        ns = n_eq + n_in
        w = self.options.slack_weight
        P = np.block([[P, np.zeros((nv, ns))], [np.zeros((ns, nv)), w * np.eye(ns)]])
        c = np.concatenate([c, np.zeros(ns)])
        if A is not None:
            S = np.zeros((A.shape[0], ns))
            S[:n_eq, :n_eq] = -np.eye(n_eq)
            A = np.hstack([A, S])
        if G is not None:
            S = np.zeros((G.shape[0], ns))
            S[:, n_eq:] = -np.eye(n_in)
            G = np.hstack([G, S])
        lo = np.concatenate([np.full(n_eq, -np.inf), np.zeros(n_in)])
        lb = np.concatenate([np.full(nv, -np.inf) if lb is None else lb, lo])
        ub = np.concatenate([np.full(nv, np.inf) if ub is None else ub, np.full(ns, np.inf)])
        return P, c, A, G, lb, ub

    def _accept(
        self, sol: QPSolution, nv: int, n_slack: int
    ) -> tuple[Array | None, QPSolution, float]:
        if not sol.found or sol.x is None:
            return None, sol, 0.0
        if sol.residual > self.options.residual_tolerance:
            sol.status = f"{sol.status} but residual {sol.residual:.3g} mm"
            return None, sol, 0.0
        slack = float(np.linalg.norm(sol.x[nv:])) if n_slack else 0.0
        return sol.x[:nv].copy(), sol, slack


def _converged(m: Array, m_norm: float, m_prev: tuple[float, float, float]) -> bool:
    """True when the linearisation mismatch (mm) differs from the one the last solve used
    (zero for the first, uncorrected solve) by less than 1e-5 mm: 1 % of the 1e-3 mm the
    constraints are held to."""
    m0, m1 = m.tolist()
    return max(abs(m0 - m_prev[0]), abs(m1 - m_prev[1]), abs(m_norm - m_prev[2])) < 1e-5


def _stack(blocks: list[Array], nv: int) -> Array | None:
    return np.vstack(blocks) if blocks else None


def _shape(a: Array | None) -> object:
    """What QPProblem's check of ``a`` depends on: its shape, for a float64 ndarray."""
    if a is None:
        return None
    if type(a) is not np.ndarray or a.dtype != np.float64:
        return object()  # equal to nothing: such a problem is always checked (and converted)
    return a.shape
