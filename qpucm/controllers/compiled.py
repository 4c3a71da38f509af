"""The QP controller's compiled step (``qp.engine: compiled``).

The same step as the reference one of :class:`qpucm.controllers.qp.QPController` (the
monitor at the reached pose, path following first, the lateral rows, the strokes, the
refinements and the seeded second-order corrections, the refusal of a step predicted to
breach, the progress watch), computed by the kernels of :mod:`qpucm.kernels.control_step`
on two vectors allocated once, with a persistent DAQP workspace updated in place (a
refinement updates the linear term, a correction the bounds) that the kernels solve through
DAQP's C functions (:mod:`qpucm.kernels.daqp_c`). A step is one kernel call, split around
Python for plain-Python constraints, another solver, or a robot whose kinematics is Python's
(a call after each round's motion). Python objects (margins, messages) are built only when
something is wrong.

The record's timings: ``geometry_s`` is the first kernel call (kinematics, monitor, path
target, objective and rows), ``solve_s`` the time in DAQP's calls (measured in the kernel),
``build_s`` the rest (the kernels between the solves and the Python around them).

``tests/test_compiled_step.py`` runs both steps in lock step over whole scenarios (1e-8
relative between their ``qdot``), ``tests/test_compiled_open.py`` and
``tests/test_kernel_constraint.py`` with user constraints and other solvers (1e-12 and 1e-9).

What it covers: the inside phase of the weighted or lexicographic hierarchy (its second
level on a second DAQP workspace: :mod:`qpucm.kernels.step_levels`), RCM, the polyhedral
or damper UCM, the joint strokes, a straight or arc tool, a built-in path, any robot (the
SpaceFab and the ideal robot in the kernels; others through ``fk_jacobian_into`` and
``step_motion_into``: :func:`robot_kind`), any solver (DAQP in the kernels; the others on the
step's arrays: :class:`~qpucm.controllers.compiled_solver.SolverBackend`), plug-ins (a
:class:`~qpucm.constraints.kernel.KernelConstraint`; a port, a canal, a cone of directions:
:func:`plugin_of`) and plain-Python constraints (:mod:`qpucm.controllers.compiled_extras`).
Anything else is refused at construction with the reason (:func:`unsupported`); the
outside phase (the approach) runs the reference step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from time import perf_counter
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from qpucm.constraints.base import Margin
from qpucm.constraints.kernel import plug_table
from qpucm.constraints.lateral import not_through_message
from qpucm.constraints.monitor import jacobian_problem, jump_message
from qpucm.controllers.base import Controller, StepRecord
from qpucm.controllers.compiled_extras import ExtraSteps, Outcome
from qpucm.controllers.compiled_setup import StepSetup, plugin_of, robot_kind, unsupported
from qpucm.controllers.compiled_solver import SolverBackend, flag_status, solve_outcome
from qpucm.controllers.compiled_warmup import dry_run, sense_entry
from qpucm.controllers.python_rows import PythonRows
from qpucm.exceptions import ConfigError, GeometryError, RowsError
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c
from qpucm.kernels import geometry as kg
from qpucm.kernels import plugins as kplug
from qpucm.kernels.jit import entry_point
from qpucm.kernels.paths import TABLE_WIDTH
from qpucm.kernels.step_layout import Layout
from qpucm.kernels.warmup import warm_up
from qpucm.robots import spacefab
from qpucm.tasks.state import State

if TYPE_CHECKING:
    from qpucm.controllers.qp_base import QPHost
    from qpucm.tasks.path_following import PathFollowingTask

# The kernels that take bound arguments (CompiledStep._bind_kernel_arguments): mypy cannot
# count the entries of the tuples that are unpacked into them.
_STEP_KERNEL: Callable[..., int] = kstep.step
_GROUP_KERNEL: Callable[..., bool] = kstep.group

_NO_STATE = np.zeros(1)
_STATUS = {1.0: flag_status(1)}  # the usual outcome's status, without the lookups
_SOLVED_SETTLED = kstep.SOLVED | kstep.SETTLED  # the usual step's result


def _status(flag: float) -> str:
    """DAQP's status of an exit flag (as a float from ``out``)."""
    return _STATUS.get(flag) or flag_status(int(flag))


class CompiledStep(StepSetup, ExtraSteps):
    """The compiled inside-phase step of one :class:`~qpucm.controllers.qp.QPController`
    (see the module), seen as its :class:`~qpucm.controllers.qp_base.QPHost`."""

    def __init__(self, ctl: QPHost) -> None:
        why = unsupported(ctl)
        if why:
            raise ConfigError(
                "qp.engine", f"compiled does not support {why}; use engine: reference"
            )
        self.ctl = ctl
        robot, o = ctl.robot, ctl.options
        nv = robot.nv
        self.rcm = ctl.incision.mode == "rcm"
        normals = np.asarray(getattr(ctl.lateral, "normals", np.zeros((0, 2))))  # RCM, damper
        k = 2 if self.rcm else max(normals.shape[0], 1)  # the damper: one row
        self.lay = lay = Layout(nv, k, normals.shape[0])
        self.P, self.W, self.off = np.zeros(lay.P_size), np.zeros(lay.W_size), lay.off
        box = o.joint_limits and ctl.strokes is not None
        self._k, self._box, self._lex = k, box, o.hierarchy == "lexicographic"
        # the extra constraints: plug-ins (compiled functions the kernels call) and a user's
        # plain-Python ones (their block sized at the first inside step)
        extra = ctl.extra_constraints
        forms = [plugin_of(c, ctl.tool) for c in extra]
        self.plugs = [f for f in forms if f is not None]
        plain = [c for c, f in zip(extra, forms, strict=True) if f is None]
        self.python = PythonRows(plain, self.rcm) if plain else None
        self.plug, self.pio = plug_table(self.plugs, nv, robot.nq, [0] * len(self.plugs))
        self._arrange_block(0, 0)
        # another solver than DAQP: the kernels build, it solves (on the model's arrays)
        name = o.solver
        self.backend = None if name == "daqp" else SolverBackend(ctl.stepper.solvers[0])
        self._bind_backend(self._first)
        self.kind = robot_kind(robot)
        # None for the others: their kernels' specialisation has no hexapod code (control_step)
        self.legs = robot.legs if self.kind == kstep.HEXAPOD else None  # type: ignore[attr-defined]
        self.st = robot.kernel_state if self.kind == kstep.HEXAPOD else _NO_STATE  # type: ignore[attr-defined]
        self._fill_parameters(normals, box)
        self._bound_mon = float(self.P[kstep.BOUND_MON])
        v = self.view
        self.R, self.p, self.J = v("R").reshape(3, 3), v("p"), v("J").reshape(6, nv)
        self.Rm, self.pm = v("Rm").reshape(3, 3), v("pm")
        self._now = (self.R, self.p)  # the pose at q that fk_jacobian_into wrote
        self.dR, self.dp = v("dR").reshape(3, 3), v("dp")
        self.fig, self.best, self.nxt, self.twist = v("fig"), v("best"), v("nxt"), v("twist")
        self.truth, self.pp, self.hist, self.last = v("truth"), v("pp"), v("hist"), v("last")
        self.seen, self.prev, self.law, self.c = v("seen"), v("prev"), v("law"), v("c")
        self.q_shape = (robot.nq,)
        self.out = np.zeros(kstep.out_size(nv))
        task = ctl.path_task
        kt = task.path.kernel_table() if task is not None else None
        self.path_args: tuple[Array, Array, Array, int] = (
            (kt.table, kt.data, kt.state, kt.composite)
            if kt is not None
            else (np.zeros((1, TABLE_WIDTH)), _NO_STATE, _NO_STATE, 0)  # no path: typing only
        )
        self._bind_kernel_arguments()
        warm_up(lambda: dry_run(self), self.kind)
        self._inputs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # see step
        self._kernel = entry_point(
            _STEP_KERNEL,
            (*self._head, np.zeros(robot.nq), *self._step_tail, kstep.FULL, *self._inputs),
        )
        self._external = self.kind == kstep.EXTERNAL
        self._whole = self.python is None and self.backend is None  # one kernel call a step
        # a step split around plain-Python constraints: begin's entry point, its first half
        self._begin = sense_entry(self) if self.python is not None else kstep.begin
        self._graded_at = -1  # the step whose plain-Python margins were graded
        self._cols = slice(0, robot.nv)  # the instrument's columns of x
        self._state: State | None = None  # the state they were graded at
        self._python_why = self._stop_status = ""  # why they stop this step, its status
        self.outcome: Outcome = ("", 0, 0.0)  # the last accepted solve's
        self._watch_entry = self.rcm and ctl.start_phase == "outside"
        # the record's names of the kernel monitor's two margins, and the extras' between
        names = ctl.margin_keys.names
        self._margin_keys = (names[0], names[-1] if ctl.strokes is not None else None)
        self._extra_keys = ctl.margin_keys.extra
        self._extra_is_plug = [f is not None for f in forms]
        self._plug_margin_at = np.array(
            [int(self.plug[i, kplug.PL_AT]) + kplug.io_offsets(nv, robot.nq, c.n_rows)[2]
             for i, c in enumerate(self.plugs)], dtype=np.int64,
        )  # fmt: skip
        self.reset()

    def reset(self) -> None:
        self.solver.reset()
        if self.backend is not None:
            self.backend.reset()
        self.prev[0] = 0.0
        self.hist[0] = 0.0
        self.last[0] = 0.0

    # -- the step ---------------------------------------------------------------------------

    def step(self, q: Array, measured_pose: Pose | None = None) -> StepRecord:
        ctl = self.ctl
        if ctl.phase == "outside":
            self.prev[0] = 0.0
            before = ctl.solve_counts()
            rec = Controller.step(ctl, q, measured_pose)
            ctl.count_solves(rec, before)
            self._adopt_reference_state()
            return rec
        t0 = perf_counter()
        k = ctl.steps
        ctl.steps = k + 1
        ctl.clock_s = k * ctl.dt
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.shape != self.q_shape:  # the kernels index q without bounds checks
            raise ConfigError("q", f"expected shape {self.q_shape}, got {q.shape}")
        if measured_pose is not None:
            self.Rm[:, :], self.pm[:] = measured_pose.R, measured_pose.p
        task = ctl.path_task
        assert task is not None  # the inside phase has a path
        # the period (the loop may set it after construction), COND_MAX (read at every
        # step, as the robot itself does), the progress watch's clock (s), the path's s
        # (numbers: the entry point converts them as numba would, and refuses the rest)
        dt = ctl.dt
        self._inputs = inputs = (
            dt, spacefab.COND_MAX, k * dt, 0.0 if measured_pose is None else 1.0, task.s
        )  # fmt: skip
        why = self._external_kinematics(q) if self._external else ""
        self._python_why = self._stop_status = ""
        if not why:  # the usual step: begin and the solves in one call
            if self._whole:
                code = self._kernel(*self._head, q, *self._step_tail, kstep.FULL, *inputs)
            else:
                code = self._split_step(q, k)
            if code == _SOLVED_SETTLED:  # with a backend, its summary first (DAQP: in its call)
                return self._settled(q, t0, k, task, self._backend_summary(q))
            if code & kstep.SOLVED:
                got = code & ~kstep.SOLVED
                if got == kstep.NEEDS_ROUNDS:  # an EXTERNAL robot: its rounds, then as above
                    got = self._rounds(q)
                    if got == kstep.SETTLED:
                        return self._settled(q, t0, k, task, None)
                rec = self._solved(q, got, t0)
                rec.margin = float(self.P[kstep.BOUND_MON]) - self._entered()
                rec.margins = self._margin_map(rec.margin)
                rec.breaches = self._python_breaches()
                return self._closed(q, rec, k, t0)
        else:
            code = self._step_kernel(q, kstep.MONITOR)
        if code & kstep.KIN_FAILED:
            why = self._kinematics_failure(q)
            code = self._step_kernel(q, kstep.MONITOR)
        if self.python is not None and self._graded_at != k:
            code |= self._python_grade(q, k)
        margin, breaches = self._margins(code, q)
        why = why or self._must_stop(code, breaches, k)
        if why:
            rec = ctl.halt_record(why, self._stop_status)
        else:
            if code & (
                kstep.NOT_THROUGH
                | kstep.JUMPED
                | kstep.LATERAL_LOW
                | kstep.STROKE_LOW
                | kstep.JACOBIAN_BAD
                | kstep.PLUG_LOW
            ):
                code = self._step_kernel(q, kstep.BUILD)  # flagged, yet no stop: build now
            rec = self._inside(q, code, t0)
        rec.margin, rec.breaches, rec.margins = margin, breaches, self._margin_map(margin)
        return self._closed(q, rec, k, t0)

    def _margin_map(self, lateral: float) -> dict[str, float]:
        """The step's ``{name: margin}`` (SI) from the kernel's monitor: the lateral margin
        (m), the plain-Python constraints' (their units) and the strokes' worst
        (``fig[1]``, m or rad), as the reference monitor grades them
        (:meth:`qpucm.controllers.margins.MarginKeys.of`)."""
        lateral_key, stroke_key = self._margin_keys
        out = {lateral_key: lateral}
        if self._extra_keys:  # the plain-Python ones alone: their list, already in order
            py = self.python
            values = py.values if py is not None and not self.plugs else self._extra_values()
            out.update(zip(self._extra_keys, values, strict=True))
        if stroke_key is not None:
            out[stroke_key] = float(self.fig[1])
        return out

    def _closed(self, q: Array, rec: StepRecord, k: int, t0: float) -> StepRecord:
        """``rec`` after the progress watch (a step that did not stop), with its total time
        and its solves and their iterations (the kernels' counts)."""
        acc = self.solver.ws.acc
        rec.solves, rec.iterations_total = int(acc[daqp_c.ACC_SOLVES]), int(acc[daqp_c.ACC_ITERS])
        if not rec.stop:
            rec = self.ctl.watch_progress(q, rec, k)
        rec.total_s = perf_counter() - t0
        return rec

    def _step_kernel(self, q: Array, mode: int = kstep.FULL) -> int:
        """:func:`qpucm.kernels.control_step.step` in ``mode``: its result."""
        return int(self._kernel(*self._head, q, *self._step_tail, mode, *self._inputs))

    def _external_kinematics(self, q: Array) -> str:
        """R, p (world <- R_e) and J at ``q`` from the robot; a Jacobian failure is returned,
        an FK failure raises (as in the reference step)."""
        robot = self.ctl.robot
        try:
            robot.fk_jacobian_into(q, self.R, self.p, self.J)
        except (GeometryError, np.linalg.LinAlgError) as err:
            return self._kinematics_failure(q, err)
        return ""

    def _kinematics_failure(self, q: Array, err: Exception | None = None) -> str:
        """After a failed FK or Jacobian: FK failures raise (robot.forward), a Jacobian
        failure gives J = 0 and the reason."""
        robot = self.ctl.robot
        pose = robot.forward(q)  # raises when the forward kinematics is what failed
        self.R[:, :], self.p[:] = pose.R, pose.p
        self.J[:, :] = 0.0
        if err is None:
            try:
                robot.jacobian(q)
            except (GeometryError, np.linalg.LinAlgError) as e:
                err = e
        return str(err)

    def _margins(self, code: int, q: Array) -> tuple[float, list[Margin]]:
        """The lateral margin at the reached pose and the breaches (objects only when the
        kernel flagged one) (:meth:`Controller.check_reached`)."""
        ctl = self.ctl
        lateral = self._entered()
        bound = float(self.P[kstep.BOUND_MON])
        breaches: list[Margin] = []
        if code & kstep.LATERAL_LOW:
            name = "bound" if self.rcm else "d_max"
            m = Margin(
                "rcm" if self.rcm else "ucm", "lateral", lateral, bound, bound - lateral, "m", name
            )
            if ctl.breached(m):
                breaches.append(m)
        breaches += self._python_breaches()
        if code & kstep.PLUG_LOW:
            breaches += self._plug_breaches(q, self.ctl.steps - 1)
        if code & kstep.STROKE_LOW and ctl.strokes is not None:
            m = ctl.strokes.margin_at(q)
            if ctl.breached(m):
                breaches.append(m)
        return bound - lateral, breaches

    def _entered(self) -> float:
        """The lateral distance at the reached pose (m); the RCM entry allowance's first
        inside step is noted (:meth:`Controller.check_reached`)."""
        lateral = float(self.fig[0])
        self._note_entry(lateral)
        return lateral

    def _note_entry(self, lateral: float) -> None:
        """Note the RCM entry allowance's first inside step, at ``lateral`` (m)."""
        ctl = self.ctl
        if self._watch_entry:
            ctl.note_entry(lateral)

    def _must_stop(self, code: int, breaches: list[Margin], k: int) -> str:
        ctl = self.ctl
        if self._python_why:  # a margin that cannot be graded, rows that cannot enter
            return self._python_why
        if code & kstep.NOT_THROUGH:
            why = not_through_message(
                float(self.truth[kg.CP]), float(self.fig[0]), "the incision", "O_r"
            )
            return f"{why} at step {k}"
        if code & kstep.JUMPED:
            return f"{jump_message(float(self.fig[2]), float(self.truth[kg.CP]))} at step {k}"
        if code & kstep.JACOBIAN_BAD:
            return f"{jacobian_problem(self.J)} at step {k}"
        if breaches and ctl.stop_on_breach:
            return breaches[0].describe(k, ctl.monitor.tolerance)
        return ""

    # -- the inside QP ----------------------------------------------------------------------

    def _inside(self, q: Array, code: int, t0: float) -> StepRecord:
        ctl = self.ctl
        t_geo = perf_counter()
        if code & kstep.PATH_FAILED:  # the path's own error, raised by its Python projection
            task = ctl.path_task
            assert task is not None
            task.path.project(self.truth[kg.TIP_W : kg.TIP_W + 3], task.s, task.window)
            raise GeometryError("the path projection failed")  # pragma: no cover
        if code & kstep.BAD_PLUG:
            return self._bad_plug_rows(ctl.steps - 1)
        if self.python is not None and self._python_rows(q, ctl.steps - 1):
            return ctl.stop_record(self._python_why, "bad rows")
        self._sync_path()
        if code & kstep.THALES:
            return self._geometry_stop()
        try:  # the kernel zeroes the solve time
            return self._record(q, self._corrected_solve(q), t0, t_geo)
        except GeometryError as err:
            return ctl.stop_record(str(err), "geometry")
        except RowsError as err:  # a plug-in's correction: never dropped, never solved
            return ctl.stop_record(f"{err} at step {ctl.steps - 1}; robot stopped", "bad rows")

    def _settled(
        self, q: Array, t0: float, k: int, task: PathFollowingTask, outcome: Outcome | None
    ) -> StepRecord:
        """The record of the usual step (solved in the kernel call, in an EXTERNAL robot's
        rounds or by a backend, whose last accepted ``outcome`` is given; the corrections
        settled), from the kernels' summary in one ``tolist``: the record :meth:`_solved`
        and :meth:`_command` make (the lock-step test, ``tests/test_compiled_step.py``,
        holds its ``qdot`` to 1e-8 relative and its stop, reason, phase, solves and
        iterations exactly (==)); the kernels counted the step in the progress watch's
        vector (only a stall's reason is Python's). One function on purpose: in a step of
        some microseconds each Python call and attribute lookup here is a visible share."""
        ctl, out = self.ctl, self.out
        (flag, iterations, res, _, _, _, s, at_end, t0_, t1_, t2_, lateral, entered, begun,
         solve_s, _, solves, total, stalled, region) = out[: kstep.OUT_SIZE].tolist()  # fmt: skip
        task.s, task.last_tip = s, (t0_, t1_, t2_)
        status, iterations, res = (_status(flag), iterations, res) if outcome is None else outcome
        if self._watch_entry:
            self._note_entry(entered)
        # positional: a dataclass's keyword call costs more here
        rec = StepRecord(
            self.best.copy(), self.twist.copy(), ctl.phase, at_end != 0.0, False, "", lateral,
            kstep.REGIONS[int(region)], math.nan, begun - t0, perf_counter() - begun - solve_s,
            solve_s, 0.0, status, int(iterations), res, 0.0, self._bound_mon - entered,
            self._python_breaches(),
            int(solves), int(total), self._margin_map(self._bound_mon - entered),
        )  # fmt: skip
        if stalled:
            held = ctl.margin_keys.active(rec.margins, ctl.binding_constraints(q, rec.qdot))
            rec = ctl.stalled_record(rec, ctl.progress.reason(s, k * ctl.dt, held))
        rec.total_s = perf_counter() - t0
        return rec

    def _solved(self, q: Array, got: int, t0: float) -> StepRecord:
        """The record of a step solved (by the kernels, or a backend) that did not settle."""
        self._sync_path()
        ctl = self.ctl
        try:
            if got == kstep.BAD_ROUND:
                raise self._bad_correction()
            solved = (
                (got != kstep.NOT_FOUND, got == kstep.SETTLED)
                if self.backend is not None
                else self._after_solve_step(q, got)
            )
            return self._record(q, solved, t0, float(self.solver.ws.acc[kstep.ACC_BEGUN]))
        except GeometryError as err:
            return ctl.stop_record(str(err), "geometry")
        except RowsError as err:  # a plug-in's correction: never dropped, never solved
            return ctl.stop_record(f"{err} at step {ctl.steps - 1}; robot stopped", "bad rows")

    def _sync_path(self) -> None:
        """The path task's progress and last tip, from the kernels' copies."""
        task = self.ctl.path_task
        assert task is not None
        pp, last = self.pp, self.last
        task.s = float(pp[0])
        task.last_tip = (float(last[1]), float(last[2]), float(last[3]))

    def _record(self, q: Array, solved: tuple[bool, bool], t0: float, t_geo: float) -> StepRecord:
        """The step's record after its solves (found, settled): a predicted breach refused,
        a failure stopped, else the command."""
        ctl, sv = self.ctl, self.solver
        found, settled = solved
        pp = self.pp
        if found and not settled:
            found = self._refuse_predicted_breach(q)
        t_end = perf_counter()
        status, iterations, residual = self.outcome
        if not found:
            sol = SimpleNamespace(iterations=iterations, residual=residual)
            reason = f"QP {status} (solver {ctl.options.solver}); robot stopped"
            return ctl.stop_record(reason, status, sol, t_geo - t0)  # type: ignore[arg-type]
        lateral = float((self.seen if self.P[kstep.MEASURED] else self.truth)[kg.LAT])
        return self._command(lateral, bool(pp[10]), t0, t_geo, sv.solve_s, t_end)

    def _command(
        self, lateral: float, done: bool, t0: float, t_geo: float, solve_s: float, t_end: float
    ) -> StepRecord:
        """The record of a step that commands ``best`` (its ``outcome`` accepted) and did not
        settle: lateral distance seen (m), path done, the step's start, the end of its first
        kernel call, the solve seconds and the end of its solves (its solves and their
        iterations come in :meth:`_closed`; :meth:`_settled` makes the settled step's)."""
        ctl = self.ctl
        status, iterations, residual = self.outcome
        return StepRecord(
            self.best.copy(), self.twist.copy(), ctl.phase, done, False, "", lateral,
            "rcm" if self.rcm else ctl.ucm_region(lateral), math.nan, t_geo - t0,
            t_end - t_geo - solve_s, solve_s, 0.0, status, iterations, residual, 0.0,
        )  # fmt: skip

    def _group(self, changed: int) -> bool:
        """The QP, its refinements or levels (:func:`qpucm.kernels.control_step.group`)."""
        return bool(_GROUP_KERNEL(*self._group_args, changed, self.ctl.options.refinements))

    def _corrected_solve(self, q: Array) -> tuple[bool, bool]:
        """The step's solves and corrections (:func:`qpucm.kernels.control_step.solve_step`); for
        an EXTERNAL robot, the correction rounds here, its kinematics giving each motion;
        (found, settled). ``outcome`` is the last accepted solve, or the failed one."""
        if self.backend is not None:
            got = self._backend_solve(q)
            if got == kstep.BAD_ROUND:
                raise self._bad_correction()
            return got != kstep.NOT_FOUND, got == kstep.SETTLED
        got = self._step_kernel(q, kstep.SOLVE) & ~kstep.SOLVED
        return self._after_solve_step(q, got)

    def _after_solve_step(self, q: Array, got: int) -> tuple[bool, bool]:
        """(found, settled) from solve_step's result: a failed motion raised, an EXTERNAL
        robot's rounds run; ``outcome`` set."""
        if got == kstep.MOTION_FAILED:
            self._motion_error(q)
        if got == kstep.NEEDS_ROUNDS:
            got = self._rounds(q)
        if got == kstep.BAD_ROUND:
            raise self._bad_correction()
        self.outcome = self._outcome(got != kstep.NOT_FOUND)
        return got != kstep.NOT_FOUND, got == kstep.SETTLED

    def _rounds(self, q: Array) -> int:
        """The correction rounds of an EXTERNAL robot (as in ``solve_step``); settled, the
        record's summary is in ``out`` (:func:`qpucm.kernels.control_step.correct`)."""
        sv = self.solver
        for _ in range(self.ctl.options.corrections):
            got = self._correct(q, kstep.ROUND_RECORD)
            if got == kstep.SETTLED_ROUND:  # settled: history and twist done
                return kstep.SETTLED
            if got == kstep.BAD_CORRECTION:
                return kstep.BAD_ROUND
            sv.f[:] = self.c
            if not self._group(daqp_c.BOUNDS):
                break
        self._post(kstep.RECORD)
        kstep.step_twist(self.P, self.W, self.off)
        return kstep.UNSETTLED

    def _outcome(self, found: bool) -> Outcome:
        """(status, iterations, residual) of the accepted solve, or of the failed one."""
        return solve_outcome(self.out, found)

    def _post(self, op: int) -> float:
        sv = self.solver
        return kstep.post(self.P, self.W, self.off, sv.x, sv.f, sv.A, sv.upper, sv.lower, op)

    def _correct(self, q: Array, op: int) -> int:
        """The snapshot after the step ``best`` and, for ROUND, a correction round (1:
        settled); raises the robot's GeometryError when its motion fails."""
        if self._external:
            ctl = self.ctl
            ctl.robot.step_motion_into(q, self.best, ctl.dt, self.dR, self.dp, self._now)
        kernel = self._correct_kernel  # its entry point once bound: Bound's call is a frame more
        out = (kernel.fn or kernel)(*self._head, q, *self._correct_tail, op)
        if out < 0:
            self._motion_error(q)
        return out

    def _motion_error(self, q: Array) -> None:
        """Raise the robot's own error for a failed motion of the step ``best``."""
        ctl = self.ctl
        ctl.robot.step_motion(q, self.best.copy(), ctl.dt)  # raises its error
        raise GeometryError("step motion failed")  # pragma: no cover

    def _refuse_predicted_breach(self, q: Array) -> bool:
        """False when the lateral constraint's true margin after ``best`` would be a breach
        (:meth:`qpucm.controllers.qp.QPController._predicted_breach`): the robot stops before it."""
        ctl = self.ctl
        self._correct(q, kstep.MOTION)
        lateral = float(self.nxt[kg.LAT])
        bound = float(self.P[kstep.BOUND_MON])
        name = "bound" if self.rcm else "d_max"
        kind = ctl.lateral.kind  # type: ignore[attr-defined]
        here = Margin(kind, "lateral", lateral, bound, bound - lateral, "m", name)
        m = here if ctl.breached(here) else self._python_ahead(q)
        if m is None:
            return True
        what = m.describe(None, ctl.monitor.tolerance).replace("breached", "would be breached")
        status, iterations, residual = self.outcome
        self.outcome = ("step refused, " + what, iterations, residual)
        return False

    def _geometry_stop(self) -> StepRecord:
        snap = self.seen if self.P[kstep.MEASURED] else self.truth
        reason = (
            f"the incision point is at the tool's centre of curvature (1 - d.kappa = "
            f"{float(snap[kg.THALES]):.3g}); the closest point on the tool is not unique"
        )
        return self.ctl.stop_record(reason, "geometry")

    def _adopt_reference_state(self) -> None:
        """After a reference step: its mismatch history (the seeds), its last tip."""
        ctl = self.ctl
        last = ctl.stepper.history.last(ctl.lateral)
        hist = self.hist
        hist[0] = 0.0 if last is None else (1.0 if last[1] is None else 2.0)
        if last is not None:
            hist[1:4] = last[0]
            if last[1] is not None:
                hist[4:7] = last[1]
        tip = ctl.path_task.last_tip if ctl.path_task is not None else None
        self.last[0] = tip is not None
        if tip is not None:
            self.last[1:4] = tip
        self.solver.reset()
