"""The QP controller's compiled step (``qp.engine: compiled``).

The same step as the reference one of :class:`qpucm.controllers.qp.QPController` (the
monitor at the reached pose, path following first, the lateral rows, the strokes, the
refinements and the seeded second-order corrections, the refusal of a step predicted to
breach, the progress watch), computed by the kernels of :mod:`qpucm.kernels` on arrays
allocated once, with one persistent DAQP workspace updated in place. Per step it allocates
the :class:`StepRecord` and the command, nothing else on the way; Python objects
(margins, messages) are built only when something is wrong.

``tests/test_compiled_step.py`` runs both steps in lock step over whole scenarios and
checks that their ``qdot`` agree to 1e-8 relative.

What it covers: the inside phase of the weighted hierarchy with RCM or the polyhedral UCM,
the joint strokes, DAQP, a straight or arc tool, any robot (the SpaceFab and the ideal
robot have kernels of their own; others are called through the :class:`Robot` interface)
and any path. Anything else is refused at construction with the reason
(:func:`unsupported`); the outside phase (the approach) runs the reference step.
"""

from __future__ import annotations

import math
from time import perf_counter
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from qpucm.constraints.base import Margin
from qpucm.constraints.lateral import not_through_message
from qpucm.constraints.limits import limiting_joints
from qpucm.constraints.monitor import (
    SINGULAR_RCOND,
    jacobian_problem,
    jump_message,
)
from qpucm.controllers.base import Controller, StepRecord
from qpucm.controllers.compiled_solver import DAQPModel
from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.se3 import Array, Pose, se3_exp
from qpucm.kernels import geometry as kg
from qpucm.kernels import qpstep as kq
from qpucm.kernels.paths import PROJECTION_SIZE
from qpucm.kernels.warmup import warm_up
from qpucm.tasks.path_following import MIN_ADVANCE, TRAVEL_FACTOR, PathFollowingTask

if TYPE_CHECKING:
    from qpucm.controllers.qp import QPController

SETTLED_MM = 1e-5


def unsupported(ctl: QPController) -> str:
    """Why the compiled step cannot run this controller (``""`` when it can)."""
    o = ctl.options
    checks = (
        (o.hierarchy != "weighted", f"hierarchy {o.hierarchy}"),
        (ctl.incision.mode == "ucm" and o.ucm_form != "polyhedral", f"ucm_form {o.ucm_form}"),
        (o.on_infeasible != "stop", f"on_infeasible {o.on_infeasible}"),
        (o.solver != "daqp", f"solver {o.solver}"),
        (ctl.pivot is not None, "pivot_weight > 0"),
        (o.feedforward, "feedforward"),
        (bool(ctl.extra_constraints), "extra constraints"),
        (getattr(ctl.tool, "kernel_params", None) is None, f"tool {type(ctl.tool).__name__}"),
    )
    for bad, what in checks:
        if bad:
            return what
    return ""


class CompiledStep:
    """The compiled inside-phase step of one :class:`QPController` (see the module)."""

    def __init__(self, ctl: QPController) -> None:
        why = unsupported(ctl)
        if why:
            raise ConfigError(
                "qp.engine", f"compiled does not support {why}; use engine: reference"
            )
        warm_up()
        self.ctl = ctl
        robot, o = ctl.robot, ctl.options
        nv = robot.nv
        self.nv = nv
        self.tool = np.ascontiguousarray(ctl.tool.kernel_params)  # type: ignore[attr-defined]
        self.tip = np.array(ctl.tool.tip, dtype=float)
        self.centre = np.array(ctl.incision.centre, dtype=float)
        self.rcm = ctl.incision.mode == "rcm"
        lateral = ctl.lateral
        self.normals = (
            np.zeros((0, 2)) if self.rcm else np.ascontiguousarray(lateral.normals)  # type: ignore[attr-defined]
        )
        self.rho = 0.0 if self.rcm else float(lateral.rho)  # type: ignore[attr-defined]
        self.bound = float(lateral.bound)  # type: ignore[attr-defined]
        k = 2 if self.rcm else self.normals.shape[0]
        limits = robot.limits
        self.limits = limits
        box = o.joint_limits and ctl.strokes is not None
        self.solver = DAQPModel(nv, k, self.rcm, box)
        self.D = np.ascontiguousarray(ctl.regularisation.D, dtype=float)
        # per-step arrays
        self.R, self.p, self.J = np.eye(3), np.zeros(3), np.zeros((6, nv))
        self.truth = np.zeros(kg.SNAP_SIZE)
        self.seen_snap = np.zeros(kg.SNAP_SIZE)
        self.nxt = np.zeros(kg.SNAP_SIZE)
        self.L, self.BL = np.zeros((3, 6)), np.zeros((2, 6))
        self.pd, self.g = np.zeros(2), np.zeros(6)
        self.Rn = np.eye(3)  # world <- R_e after the step
        self.v_base, self.v_t = np.zeros(k), np.zeros(3)
        self.c = np.zeros(nv)
        self.lower_h = np.zeros((nv, nv))
        self.mm, self.seen = np.zeros(3), np.zeros(3)
        self.dR, self.dp = np.eye(3), np.zeros(3)
        self.prev = np.zeros(6)  # the monitor's (had one, s, r, thales) of the last step
        self.figures = np.zeros(3)  # (||d||, worst stroke margin, last s) at the reached pose
        self.bound_mon = 0.0 if self.rcm else float(ctl.incision.d_max)
        self.q_min = self.q_max = self.v_max = np.zeros(0)
        if limits is not None:
            self.q_min = np.ascontiguousarray(limits.q_min, dtype=float)
            self.q_max = np.ascontiguousarray(limits.q_max, dtype=float)
            self.v_max = np.ascontiguousarray(limits.v_max, dtype=float)
        self.kin_into = getattr(robot, "fk_jacobian_into", None)
        self.motion_into = getattr(robot, "step_motion_into", None)
        self.ideal = robot.name == "ideal"
        task = ctl.path_task
        self.path_kernel = task.path.kernel_table() if task is not None else None
        self.law = np.zeros(7)
        if task is not None:
            end = float(task.path.end_tolerance)
            self.law[1:] = (task.window, end, task.beta, task.v_tis, TRAVEL_FACTOR, MIN_ADVANCE)
        self.last_tip = np.zeros(4)  # (had one, the tip (3), world, m) at the last projection
        self.pp = np.zeros(PROJECTION_SIZE)
        self.reset()

    def reset(self) -> None:
        self.solver.reset()
        self.prev[0] = 0.0
        self.history: tuple[Array, Array | None] | None = None  # the last two mismatches, mm

    # -- the step ---------------------------------------------------------------------------

    def step(self, q: Array, measured_pose: Pose | None = None) -> StepRecord:
        ctl = self.ctl
        if ctl.phase == "outside":
            self.prev[0] = 0.0
            rec = Controller.step(ctl, q, measured_pose)
            self._adopt_reference_state()
            return rec
        t0 = perf_counter()
        k = ctl.steps
        ctl.steps += 1
        q = np.ascontiguousarray(q, dtype=float)
        why = self._kinematics(q)
        margin, breaches, precondition = self._monitor(q)
        if measured_pose is None:
            snap, R, p = self.truth, self.R, self.p
        else:
            snap, R, p = self.seen_snap, np.asarray(measured_pose.R), np.asarray(measured_pose.p)
            kg.snapshot(R, p, self.tool, self.tip, self.centre, snap)
        if not why:
            why = self._must_stop(precondition, breaches, k)
        if why:
            rec = ctl._halt(why)
        else:
            rec = self._inside(q, snap, R, p, t0)
        rec.margin, rec.breaches = margin, breaches
        if not rec.stop:
            rec = self._watch_progress(q, rec, k)
        rec.total_s = perf_counter() - t0
        return rec

    def _kinematics(self, q: Array) -> str:
        """R, p (world <- R_e) and J at ``q``; a Jacobian failure is returned, an FK failure
        raises (as in the reference step)."""
        robot = self.ctl.robot
        if self.ideal:
            self.R[:, :] = q[3:12].reshape(3, 3)
            self.p[:] = q[:3]
            self.J[:, :] = np.eye(6)
            return ""
        try:
            if self.kin_into is not None:
                self.kin_into(q, self.R, self.p, self.J)
            else:
                pose = robot.forward(q)
                self.R[:, :], self.p[:] = pose.R, pose.p
                self.J[:, :] = robot.jacobian(q)
        except (GeometryError, np.linalg.LinAlgError) as err:
            pose = robot.forward(q)  # raises when the forward kinematics is what failed
            self.R[:, :], self.p[:] = pose.R, pose.p
            self.J[:, :] = 0.0
            return str(err)
        return ""

    def _monitor(self, q: Array) -> tuple[float, list[Margin], str]:
        """(the lateral margin, the breaches, a failed precondition) at the reached pose
        (:meth:`Controller.check_reached` and :class:`ConstraintMonitor`), from one kernel
        call; the margins become objects only when breached."""
        ctl, truth, fig = self.ctl, self.truth, self.figures
        code = kq.reached(
            self.R, self.p, self.tool, self.tip, self.centre, q, self.q_min, self.q_max,
            self.prev, ctl.monitor.through_tolerance, truth, fig,
        )  # fmt: skip
        lateral = float(fig[0])
        if self.rcm and ctl.start_phase == "outside" and ctl._entry is None:
            ctl._entry = (ctl.steps, lateral)
        margin = self.bound_mon - lateral
        tol = ctl.monitor.tolerance
        breaches: list[Margin] = []
        if margin < -tol:
            kind = "rcm" if self.rcm else "ucm"
            name = "bound" if self.rcm else "d_max"
            m = Margin(kind, "lateral", lateral, self.bound_mon, margin, "m", name)
            if ctl.breached(m):
                breaches.append(m)
        if fig[1] < -tol and ctl.strokes is not None:
            m = ctl.strokes.margin_at(q)
            if ctl.breached(m):
                breaches.append(m)
        why = ""
        if code == 1:
            why = not_through_message(float(truth[kg.CP]), lateral, "the incision", "O_r")
        elif code == 2:
            why = jump_message(float(fig[2]), float(truth[kg.CP]))
        return margin, breaches, why

    def _must_stop(self, precondition: str, breaches: list[Margin], k: int) -> str:
        ctl = self.ctl
        if precondition:
            return f"{precondition} at step {k}"
        if ctl.safety.check_jacobian and self._jacobian_suspect():
            bad = jacobian_problem(self.J)
            if bad:
                return f"{bad} at step {k}"
        if breaches and ctl.stop_on_breach:
            return breaches[0].describe(k, ctl.monitor.tolerance)
        return ""

    def _jacobian_suspect(self) -> bool:
        if self.ideal:
            return False  # J = I
        if getattr(self.ctl.robot, "jacobian_conditioned", False):
            # jacobian() refused cond(J) above COND_MAX << 1 / SINGULAR_RCOND: only a
            # non-finite J remains possible, which the kernel tests too
            return not math.isfinite(float(self.J.sum()))
        return kq.jacobian_ok(self.J, SINGULAR_RCOND) != 0

    # -- the inside QP ----------------------------------------------------------------------

    def _inside(self, q: Array, snap: Array, R: Array, p: Array, t0: float) -> StepRecord:
        ctl, o, sv = self.ctl, self.ctl.options, self.solver
        t_geo = perf_counter()
        done = self._path_target(snap, R)
        kq.objective(
            self.J, self.tip, self.v_t, self.D, o.eps_twist, o.eps_joint, sv.H, self.c, self.lower_h
        )
        status = kq.lateral_rows(
            snap, self.J, ctl.dt, ctl.gains.lam, self.normals, self.rho,
            self.L, self.BL, self.g, self.pd, sv.A, self.v_base,
        )  # fmt: skip
        if status:
            return self._geometry_stop(snap)
        if sv.n_box:
            kq.stroke_bounds(
                q, self.q_min, self.q_max, self.v_max, ctl.dt, o.stroke_margin,
                sv.lower[: sv.n_box], sv.upper[: sv.n_box],
            )  # fmt: skip
        sv.solve_s = 0.0
        x, settled = self._corrected_solve(q, snap, R, p)
        if x is not None and not settled:
            x = self._refuse_predicted_breach(q, snap, R, p, x)
        t_end = perf_counter()
        if x is None:
            sol = SimpleNamespace(iterations=sv.iterations, residual=self.residual)
            reason = f"QP {sv.status} (solver {o.solver}); robot stopped"
            return ctl._stopped(reason, sv.status, sol, t_geo - t0)  # type: ignore[arg-type]
        solve_s = sv.solve_s
        return StepRecord(
            x,
            self.J @ x,
            ctl.phase,
            done=done,
            lateral=float(snap[kg.LAT]),
            region="rcm" if self.rcm else ctl.ucm_region(float(snap[kg.LAT])),
            geometry_s=t_geo - t0,
            build_s=t_end - t_geo - solve_s,
            solve_s=solve_s,
            solver_status=sv.status,
            iterations=sv.iterations,
            residual=self.residual,
        )

    def _path_target(self, snap: Array, R: Array) -> bool:
        """Project the tip, advance the progress and set ``v_t`` (R_e, m/s) (eqs. 1-5,
        :meth:`PathFollowingTask.target`); True at the end of the path."""
        task = self.ctl.path_task
        assert task is not None  # the inside phase has a path
        kt = self.path_kernel
        law, last, pp = self.law, self.last_tip, self.pp
        law[0] = task.s
        if kt is None:  # a path of your own: its Python projection
            return self._python_path_target(task, snap, R)
        status = kq.path_target(*kt[:4], snap, R, law, last, pp, self.v_t)
        if status:
            self._python_path_target(task, snap, R)  # raises the path's own error
        task.s = float(pp[0])
        task._last_tip = (float(last[1]), float(last[2]), float(last[3]))
        return bool(pp[10])

    def _python_path_target(self, task: PathFollowingTask, snap: Array, R: Array) -> bool:
        from qpucm.geometry.se3 import Pose as _Pose  # noqa: F401  (typing only)

        x0, x1, x2 = snap[kg.TIP_W : kg.TIP_W + 3].tolist()
        window = task.window
        last = task._last_tip
        if last is not None:
            d0, d1, d2 = x0 - last[0], x1 - last[1], x2 - last[2]
            reach = TRAVEL_FACTOR * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + MIN_ADVANCE
            window = reach if reach < window else window
        pp = task.path.project(snap[kg.TIP_W : kg.TIP_W + 3], task.s, window)
        task.s = pp.s
        task._last_tip = (x0, x1, x2)
        self.last_tip[:] = (1.0, x0, x1, x2)
        d_pf = snap[kg.TIP_W : kg.TIP_W + 3] - pp.point
        v_ret = task.beta * d_pf
        n2 = float(v_ret @ v_ret)
        alpha = math.sqrt(task.v_tis**2 - n2) if n2 < task.v_tis**2 else 0.0
        self.v_t[:] = R.T @ (alpha * pp.tangent + v_ret)
        return bool(pp.at_end)

    def _solve_group(self, changed: str) -> Array | None:
        """The weighted QP and its refinements (:func:`qpucm.qp.weighted.solve_weighted`):
        the regulariser recentred on the last solution, the linear term alone updated."""
        sv, o = self.solver, self.ctl.options
        sv.f[:] = self.c
        x = self._accepted(changed)
        if x is None:
            return None
        for _ in range(o.refinements):
            sv.f[:] = self.c - self.lower_h @ x
            again = self._accepted("f")
            if again is None:
                break
            x = again
        return x

    def _accepted(self, changed: str) -> Array | None:
        """A solve, kept when DAQP found it and its residual is within tolerance
        (:func:`qpucm.qp.solved.accept`)."""
        sv = self.solver
        if not sv.solve(changed):
            self.residual = math.inf
            return None
        self.residual = kq.residual(sv.A, sv.upper, sv.lower, sv.n_box, sv.x)
        if not math.isfinite(self.residual):
            sv.status += " (x not finite)"
            sv.reset()
            return None
        if self.residual > self.ctl.options.residual_tolerance:
            sv.status = f"{sv.status} but residual {self.residual:.3g} mm"
            return None
        return sv.x.copy()

    def _set_rhs(self, m: Array | None) -> None:
        """The lateral rows' right-hand side, corrected by the mismatch ``m`` (mm) if given."""
        sv = self.solver
        rows = sv.upper[sv.n_box :]
        if m is None:
            rows[:] = self.v_base
        else:
            kq.corrected_rhs(self.v_base, self.normals, m, rows)
        if self.rcm:
            sv.lower[sv.n_box :] = rows

    def _corrected_solve(
        self, q: Array, snap: Array, R: Array, p: Array
    ) -> tuple[Array | None, bool]:
        """The step with second-order corrections of the lateral rows, seeded by the last
        two steps' mismatches (:meth:`QPController._solve`); (x, settled)."""
        o, hist = self.ctl.options, self.history
        inside = o.corrections > 0
        seen: Array | None = None
        if inside and o.seed_corrections and hist is not None:
            seen = hist[0] if hist[1] is None else 2.0 * hist[0] - hist[1]
        self._set_rhs(seen)
        best = self._solve_group("all")
        if (
            best is None
            or not inside
            or not kq.needs_correction(snap, self.L, self.J, best, self.ctl.dt, self.bound)
        ):
            self.history = None
            return best, True
        settled = False
        for _ in range(o.corrections):
            self._after(q, snap, R, p, best)
            mm = np.empty(3)
            kq.mismatch(
                snap, self.nxt, R, self.Rn, self.BL, self.pd, self.g, self.J, best, self.ctl.dt, mm
            )
            moved = np.abs(mm - seen) if seen is not None else np.abs(mm)
            settled = float(moved.max()) < SETTLED_MM
            seen = mm
            if settled:
                break
            self._set_rhs(mm)
            got = self._solve_group("bounds")
            if got is None:
                break
            best = got
        self.history = (seen, hist[0] if hist is not None else None)  # type: ignore[assignment]
        return best, settled

    def _after(self, q: Array, snap: Array, R: Array, p: Array, x: Array) -> None:
        """The snapshot ``nxt`` at the pose the step ``x`` reaches, and ``dR`` (R_e now <-
        R_e after) (:meth:`QPController._after`)."""
        dt = self.ctl.dt
        if self.ideal:
            dR, dp = se3_exp(x * dt)
            self.dR[:, :], self.dp[:] = dR, dp
        elif self.motion_into is not None:
            self.motion_into(q, x, dt, self.dR, self.dp)
        else:
            motion = self.ctl.robot.step_motion(q, x, dt)
            self.dR[:, :], self.dp[:] = motion.R, motion.p
        self.Rn[:, :] = R @ self.dR
        kg.snapshot(self.Rn, R @ self.dp + p, self.tool, self.tip, self.centre, self.nxt)

    def _refuse_predicted_breach(
        self, q: Array, snap: Array, R: Array, p: Array, x: Array
    ) -> Array | None:
        """``x``, or None when the lateral constraint's true margin after it would be a
        breach (:meth:`QPController._predicted_breach`): the robot stops before it."""
        ctl = self.ctl
        self._after(q, snap, R, p, x)
        lateral = float(self.nxt[kg.LAT])
        bound, name = (0.0, "bound") if self.rcm else (float(ctl.incision.d_max), "d_max")
        m = Margin(ctl.lateral.kind, "lateral", lateral, bound, bound - lateral, "m", name)  # type: ignore[attr-defined]
        if not ctl.breached(m):
            return x
        what = m.describe(None, ctl.monitor.tolerance)
        self.solver.status = "step refused, " + what.replace("breached", "would be breached")
        return None

    def _geometry_stop(self, snap: Array) -> StepRecord:
        thales = float(snap[kg.THALES])
        reason = (
            f"the incision point is at the tool's centre of curvature (1 - d.kappa = "
            f"{thales:.3g}); the closest point on the tool is not unique"
        )
        return self.ctl._stopped(reason, "geometry")

    def _watch_progress(self, q: Array, rec: StepRecord, k: int) -> StepRecord:
        """:meth:`Controller._watch_progress`, building the limiters only when there are some."""
        ctl = self.ctl
        limits = self.limits
        limiters = []
        if limits is not None and kq.limiter_count(
            q, rec.qdot, self.q_min, self.q_max, self.v_max, ctl.dt
        ):
            limiters = limiting_joints(q, rec.qdot, limits, ctl.dt)
        assert ctl.path_task is not None
        why = ctl.progress.update(ctl.path_task.s, k * ctl.dt, limiters)
        if not why:
            return rec
        stopped = ctl._halt(why)
        stopped.lateral, stopped.region = rec.lateral, rec.region
        stopped.margin, stopped.breaches = rec.margin, rec.breaches
        return stopped

    def _adopt_reference_state(self) -> None:
        """After a reference step: take over its mismatch history (the seeds)."""
        last = self.ctl._history._last.get(id(self.ctl.lateral))
        self.history = (
            None if last is None else (last[0].copy(), None if last[1] is None else last[1].copy())
        )
        self.solver.reset()
