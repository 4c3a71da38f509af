"""The coupled QP of several instruments on the compiled step (``qp.engine: compiled``).

Each moving instrument's own compiled step (:class:`~qpucm.controllers.compiled.CompiledStep`)
grades the pose it reached and builds its problem in its kernels, in one call: its objective,
its lateral and plug-in rows and its strokes' bounds. :class:`JointProblem` puts those blocks
on the diagonal of one problem over every moving instrument's joints, adds one row per pair
of tools (:class:`~qpucm.constraints.clearance.ToolClearance`) and solves it in one DAQP
workspace, or block by block: while no pair row was near its bound at the last step's
solution, each group of solves (a solve and its refinements) is first made on every
instrument's own workspace, its block alone, as its own step's group, and kept when the
pair rows hold at the union (H is block-diagonal and the pair rows are the only rows
across blocks, so that union is the joint optimum: it solves a relaxation and is
feasible); when they do not, the joint problem is loaded and solved, and the step goes on
jointly (:attr:`JointProblem.split`; the solves' count is the longest block's, their
iterations the blocks' summed). Each solve goes back to every instrument's kernels
(``post``), which keep the solve, refine their linear term and, in the correction rounds,
correct their rows for the pose the solve reaches (``correct``).

These are the solves of :class:`~qpucm.instruments.coupled.CoupledQP` (the reference engine's
:class:`~qpucm.qp.stepper.StepSolver`), made for all instruments at once:

* a solve is kept when every block's residual and every pair's is within the tolerance;
* the corrections run when any instrument's rows need one, and every instrument's rows are
  corrected in each round, until all of them settle;
* a step that did not settle is refused when any instrument's constraints, or any pair, would
  be breached at the poses it leads to.

``tests/test_compiled_coupled.py`` runs both engines over whole scenarios and compares their
commands: 1e-8 relative, and their iterations exactly, with every solve joint; 1e-7 with the
split solves (the blocks' rounding is not the joint factorisation's).

The kernels are :mod:`qpucm.kernels.joint_qp`'s. When every instrument moves, the robots'
kinematics are the kernels' (no EXTERNAL robot) and every pair is of straight tools, the
whole step is one kernel call (:func:`qpucm.kernels.joint_qp.step`); otherwise the
instruments' first calls are one (``begin_all``), the pairs of other tools take their
constraint's rows, and each correction round's ``correct`` is called from here.

What it runs: the inside phase of the weighted QP with DAQP, and instruments whose compiled
step needs no plain-Python constraints. Anything else is refused at construction, with the
reason (:func:`unsupported`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from qpucm.constraints.base import Constraint, Margin, Rows
from qpucm.constraints.clearance import ToolClearance
from qpucm.controllers.base import Controller
from qpucm.controllers.compiled import CompiledStep
from qpucm.controllers.qp import QPController
from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import StraightTool
from qpucm.instruments.coupled import CoupledQP, Held
from qpucm.instruments.joint_problem import JointProblem
from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c
from qpucm.kernels import geometry as kg
from qpucm.kernels import joint_qp as kjoint
from qpucm.kernels import tool_pairs as _kpairs
from qpucm.kernels.jit import Bound
from qpucm.kernels.linalg import kernel_array
from qpucm.robots import spacefab
from qpucm.tasks.state import InstrumentState, State

_NO_COLUMNS = np.zeros((6, 0))
#: a compiled step's pose to read (R (3, 3), p (3,), world <- R_e), e.g. the one it sees
_PoseOf = Callable[[CompiledStep], tuple[Array, Array]]
#: begin's codes that grade a margin below its tolerance without stopping by themselves
_FLAGGED = (
    kstep.NOT_THROUGH | kstep.JUMPED | kstep.LATERAL_LOW | kstep.STROKE_LOW
    | kstep.JACOBIAN_BAD | kstep.PLUG_LOW
)  # fmt: skip


def unsupported(controllers: Sequence[Controller]) -> str:
    """Why the compiled coupled step cannot run these instruments (``""`` when it can)."""
    moving = [c for c in controllers if isinstance(c, QPController)]
    if not moving:
        return "a run without a moving instrument"
    o = moving[0].options
    if o.solver != "daqp":
        return f"the solver {o.solver} (DAQP only)"
    if o.hierarchy != "weighted":
        return f"the {o.hierarchy} hierarchy"
    for c in moving:
        if c.compiled is None:
            return f"an instrument on the reference step ({c.handover or 'its options'})"
        if c.start_phase != "inside":
            return "an instrument that starts outside (its approach runs the reference step)"
        if c.compiled.python is not None:
            names = ", ".join(k.name for k in c.compiled.python.constraints)
            return f"plain-Python constraints ({names})"
    return ""


@dataclass
class _Start:
    """An instrument's first kernel call of a step: its step number, configuration (nq,),
    begin's code, its lateral margin (m) and breaches at the reached pose, and the reason to
    stop (``""``: none) with the record's solver status."""

    k: int
    q: Array
    code: int
    margin: float
    breaches: list[Margin]
    why: str = ""
    status: str = ""


# the kernels whose argument types are the same for every instrument: one binding each
_SUMMARY = Bound(kstep.summary)


def _seen_pose(s: CompiledStep) -> tuple[Array, Array]:
    """The pose ``s`` sees (R (3, 3), p (3,), world <- R_e): the measured one, or the pose at q."""
    return (s.Rm, s.pm) if s.P[kstep.MEASURED] else (s.R, s.p)


def _after_pose(s: CompiledStep) -> tuple[Array, Array]:
    """The pose ``s``'s step leads to (R (3, 3), p (3,), world <- R_e), as its MOTION left it."""
    return s.view("Rn").reshape(3, 3), s.view("pn")


class CompiledCoupledQP(CoupledQP):
    """:class:`~qpucm.instruments.coupled.CoupledQP` on the compiled step (see the module):
    the same arguments; every moving controller runs ``qp.engine: compiled``.

    Raises:
        ConfigError: ``qp.engine``, naming what the compiled coupled step does not run.
    """

    def _set_up(self) -> None:
        why = unsupported(self.controllers)
        if why:
            raise ConfigError(
                "qp.engine", f"a coupled run on the compiled step does not support {why}; "
                "use engine: reference"
            )  # fmt: skip
        self.steps: list[CompiledStep | None] = [
            c.compiled if isinstance(c, QPController) else None for c in self.controllers
        ]
        self._joints: dict[tuple[int, ...], JointProblem] = {}
        self._pending: dict[int, _Start] = {}  # a fused step's starts, when it did not settle
        self._last_joint: tuple[list[int], JointProblem | None] = ([], None)
        #: whether the joint problems may split their solves block by block
        #: (:attr:`JointProblem.split`); set before the first step
        self.split = True

    def reset(self) -> None:
        super().reset()
        for j in self._joints.values():
            j.reset()
        for s in self.steps:
            if s is not None:
                s.reset()

    def _step(self, i: int) -> CompiledStep:
        s = self.steps[i]
        assert s is not None  # a moving instrument's
        return s

    # -- one step for all --------------------------------------------------------------

    def step_all(self, held: Sequence[Held], pair_breach: Margin | None, k: int) -> None:
        t0 = perf_counter()
        moving = [i for i, h in enumerate(held) if h.moving]
        joint = self._joint(moving)
        got: int | None = None
        fused = joint.fused is not None and pair_breach is None and len(moving) == len(held)
        if fused:
            got = self._fused(held, moving, joint, t0)
            if got == kstep.SETTLED:  # every record made from the kernels' summaries
                return
            starts = self._pending  # not settled, or handed back by the kernel (got None)
            fused = got is not None
        else:
            starts = self._begin_all(held, moving)
        why, status = self._first_stop(starts, pair_breach, k)
        if why:
            self._stop_all(starts, why, status, t0, 0.0)
            return
        t_geo = perf_counter()
        try:
            if got is None:
                joint.set_pairs(*self._pair_rows(held, moving, joint.nx))
                got = joint.solve_step([starts[i].q for i in moving], self.options.refinements,
                                       self.options.corrections)  # fmt: skip
            elif got == kstep.MOTION_FAILED:  # the robot's own error, raised
                i = moving[joint.bad_block]
                self._step(i)._motion_error(starts[i].q)
            if got == kstep.UNSETTLED:
                joint.outcome = self._refused(held, moving, starts, joint) or joint.outcome
        except GeometryError as err:
            self._stop_all(starts, str(err), "geometry", t0, t_geo)
            return
        why, status = self._solve_stop(got, moving, starts, joint)
        if why:
            self._stop_all(starts, why, status, t0, t_geo, joint.outcome)
            return
        settled = got == kstep.SETTLED
        for i in moving:
            self._commanded(i, starts[i], joint, settled, t0, t_geo)
            self._q[i] = held[i].q

    def _solve_stop(
        self, got: int, moving: list[int], starts: dict[int, _Start], joint: JointProblem
    ) -> tuple[str, str]:
        """The reason to stop after the solves (a failed or refused solve, a correction
        that is not finite) and its status; ``("", "")`` for a command."""
        if got == kstep.BAD_ROUND:
            i = moving[joint.bad_block]
            bad = self._step(i)._bad_correction()
            return f"{self.names[i]}: {bad} at step {starts[i].k}; robot stopped", "bad rows"
        status = joint.outcome[0]
        if got == kstep.NOT_FOUND or status.startswith("step refused"):
            return f"QP {status} (solver {self.options.solver}); robot stopped", status
        return "", ""

    # -- pieces ------------------------------------------------------------------------

    def _begin_all(self, held: Sequence[Held], moving: list[int]) -> dict[int, _Start]:
        """Every moving instrument's first kernel calls (:meth:`CompiledStep.step`'s): the
        kinematics, the monitor and, when nothing is flagged, its problem, in one kernel
        call for all when their data fit one typed list (:func:`qpucm.kernels.joint_qp.
        begin_all`), else one call each."""
        joint = self._joint(moving)
        pre = [self._inputs(i, held[i], joint.q[n]) for n, i in enumerate(moving)]
        if joint.begins is None:  # one call each
            return {i: self._begun(i, k, q, self._call(i, q, why), why)
                    for i, (k, q, why) in zip(moving, pre, strict=True)}  # fmt: skip
        modes, codes = joint.modes, joint.codes
        for n, (_, _, why) in enumerate(pre):
            modes[n] = kstep.MONITOR if why else kstep.SENSE_BUILD
        if joint.kernels.begin_all(joint.begins, modes, codes) == 0 and not any(
            w for _, _, w in pre
        ):
            return {i: self._usual(i, k, q) for i, (k, q, _) in zip(moving, pre, strict=True)}
        return {i: self._begun(i, k, q, int(codes[n]), why)
                for n, (i, (k, q, why)) in enumerate(zip(moving, pre, strict=True))}  # fmt: skip

    def _fused(
        self, held: Sequence[Held], moving: list[int], joint: JointProblem, t0: float
    ) -> int | None:
        """The step in one kernel call (:func:`qpucm.kernels.joint_qp.step`): solve_step's
        result, or None when the kernel handed the step back after the begins (a flag,
        graded here; touching centre lines). A settled step's records are made here, from
        the summaries the kernels wrote (:meth:`CompiledStep._settled`); any other result
        leaves the starts in ``_pending``."""
        pre = [self._inputs(i, held[i], joint.q[n]) for n, i in enumerate(moving)]
        assert joint.fused is not None
        got = int(joint.kernels.step(*joint.fused))
        if got == kstep.SETTLED:  # the joint solve's outcome is in every summary
            for i, (k, q, _) in zip(moving, pre, strict=True):
                self._settled(i, q, k, t0, None)
                self._q[i] = held[i].q
            return got
        if got == kjoint.FLAGGED:
            codes = [int(c) for c in joint.codes]
            self._pending = {
                i: self._begun(i, k, q, codes[n], why)
                for n, (i, (k, q, why)) in enumerate(zip(moving, pre, strict=True))
            }
            return None
        self._pending = {i: self._usual(i, k, q) for i, (k, q, _) in zip(moving, pre, strict=True)}
        if got == kjoint.TOUCH:
            return None
        joint.bad_block = int(joint.bad[0])
        joint._outcome(got != kstep.NOT_FOUND)
        return got

    def _settled(
        self, i: int, q: Array, k: int, t0: float, outcome: tuple[str, int, float] | None
    ) -> None:
        """Instrument ``i``'s record of a settled step whose summary the kernels wrote (the
        joint solves' seconds, count and iterations included), with the joint ``outcome``
        (None: the kernels wrote it into the summary too)."""
        s = self._step(i)
        if outcome is not None:
            s.outcome = outcome
        task = s.ctl.path_task
        assert task is not None
        self._records[i] = s._settled(q, t0, k, task, outcome)

    def _inputs(self, i: int, h: Held, q: Array) -> tuple[int, Array, str]:
        """Instrument ``i``'s step counted, its configuration copied into ``q`` (its kernels'
        buffer), its measured pose and its step's inputs written to its kernels' data;
        (its step number, ``q``, why its kinematics failed (an EXTERNAL robot's) or "")."""
        s = self.steps[i]
        assert s is not None  # a moving instrument's
        ctl = s.ctl
        k, dt = ctl.steps, ctl.dt
        t = k * dt
        ctl.steps, ctl.clock_s = k + 1, t
        q[:] = h.q
        measured = 0.0
        if h.measured is not None:
            s.Rm[:, :], s.pm[:] = h.measured.R, h.measured.p
            measured = 1.0
        task = ctl.path_task
        assert task is not None  # the inside phase has a path
        s._inputs = (dt, spacefab.COND_MAX, t, measured, task.s)
        P = s.P  # as the step kernel writes them before its begin
        P[kstep.DT], P[kstep.COND_MAX], P[kstep.T_NOW], P[kstep.MEASURED] = s._inputs[:4]
        P[s.off[kstep.O_LAW]] = task.s
        s._python_why = s._stop_status = ""
        return k, q, s._external_kinematics(q) if s._external else ""

    def _call(self, i: int, q: Array, why: str) -> int:
        """Instrument ``i``'s own first kernel call (MONITOR after failed kinematics)."""
        return self._step(i)._step_kernel(q, kstep.MONITOR if why else kstep.SENSE_BUILD)

    def _usual(self, i: int, k: int, q: Array) -> _Start:
        """The usual start: nothing flagged, the problem built; the lateral margin (m)."""
        s = self._step(i)
        return _Start(k, q, 0, float(s.P[kstep.BOUND_MON]) - s._entered(), [])

    def _begun(self, i: int, k: int, q: Array, code: int, why: str) -> _Start:
        """Instrument ``i``'s start after its first kernel call (``code``; ``why`` its
        kinematics failed): the monitor's margins and breaches, the reason to stop, and a
        flagged step that does not stop built in a second call."""
        if code == 0 and not why:
            return self._usual(i, k, q)
        s = self._step(i)
        if code & kstep.KIN_FAILED:
            why = s._kinematics_failure(q)
            code = s._step_kernel(q, kstep.MONITOR)
        margin, breaches = s._margins(code, q)
        why = why or s._must_stop(code, breaches, k)
        start = _Start(k, q, code, margin, breaches, why)
        if not why and code & _FLAGGED:
            start.code = code = s._step_kernel(q, kstep.BUILD)
        if not why:
            self._built_stop(s, start)
        return start

    def _built_stop(self, s: CompiledStep, start: _Start) -> None:
        """The stops a built problem may still hold (``start.why`` set): a path projection
        that failed, a plug-in's rows not finite, a tool's centre of curvature at the
        incision point (:meth:`CompiledStep._inside`'s)."""
        code = start.code
        if code & kstep.PATH_FAILED:
            task = s.ctl.path_task
            assert task is not None
            try:
                task.path.project(s.truth[kg.TIP_W : kg.TIP_W + 3], task.s, task.window)
            except GeometryError as err:
                start.why, start.status = str(err), "geometry"
            else:  # pragma: no cover - the kernels' projection failed where Python's did not
                start.why, start.status = "the path projection failed", "geometry"
        elif code & kstep.BAD_PLUG:
            rec = s._bad_plug_rows(start.k)
            start.why, start.status = rec.reason, "bad rows"
        elif code & kstep.THALES:
            rec = s._geometry_stop()
            start.why, start.status = rec.reason, "geometry"

    def _first_stop(
        self, starts: dict[int, _Start], pair: Margin | None, k: int
    ) -> tuple[str, str]:
        """The step's reason to stop every instrument before any solve, and its status."""
        for i, pre in starts.items():
            if pre.why:
                return f"{self.names[i]}: {pre.why}", pre.status
        if pair is not None:
            return pair.describe(k, self.tolerance), ""
        return "", ""

    def _joint(self, moving: list[int]) -> JointProblem:
        last_moving, last = self._last_joint
        if moving == last_moving and last is not None:  # the usual step: as the last one
            return last
        key = tuple(moving)
        got = self._joints.get(key)
        if got is None:
            steps = [self._step(i) for i in moving]
            got = JointProblem(steps, len(self.pairs), self.options.residual_tolerance)
            got.split = self.split
            got.fused = self._fusable(got, moving)
            self._joints[key] = got
        self._last_joint = (moving, got)
        return got

    def _fusable(self, joint: JointProblem, moving: list[int]) -> tuple[Any, ...] | None:
        """:func:`qpucm.kernels.joint_qp.step`'s arguments when the whole step runs in that
        one call: every instrument moves, their data fit one typed list (``joint.begins``),
        their kinematics are the kernels' (no EXTERNAL robot: its rounds' motion is Python's),
        and every pair is of straight tools with a gain the period allows."""
        steps, dt = joint.steps, self.controllers[moving[0]].dt
        if len(moving) != len(self.controllers) or joint.begins is None:
            return None
        if any(s.kind == kstep.EXTERNAL for s in steps):
            return None
        pairs = [self._straight_pair(p, dt) for p in self.pairs]
        if any(p is None for p in pairs):
            return None
        table = np.array(pairs, dtype=np.float64).reshape(len(pairs), 8)
        sense = np.full(len(steps), kstep.SENSE_BUILD, dtype=np.int64)  # every begin's mode
        o = self.options
        return (joint.begins, sense, joint.codes, table, *joint._first, dt, o.refinements,
                o.corrections, joint.out, joint.bad)  # fmt: skip

    def _straight_pair(self, pair: Constraint, dt: float) -> list[float] | None:
        """A pair of straight tools as the kernels take it, ``[a, b, length_a, diameter_a,
        length_b, diameter_b, eta, clearance]`` (m, 1/s), or None for any other pair or a
        gain the period ``dt`` (s) refuses (the constraint's own rows say why)."""
        if not isinstance(pair, ToolClearance) or pair.eta * dt > 1.0:
            return None
        ta, tb = self.controllers[pair.a].tool, self.controllers[pair.b].tool
        if type(ta) is not StraightTool or type(tb) is not StraightTool:
            return None
        return [pair.a, pair.b, ta.length, ta.diameter, tb.length, tb.diameter, pair.eta,
                pair.clearance_m]  # fmt: skip

    def _pair_rows(self, held: Sequence[Held], moving: list[int], nx: int) -> tuple[Array, Array]:
        """The tool pairs' rows at the poses the instruments see: M (n_pairs, nx), v
        (n_pairs,), mm; a pair of straight tools in one kernel call
        (:func:`qpucm.kernels.tool_pairs.straight_pair_row`), any other pair by its
        constraint's ``rows`` (which take the same kernels' floats)."""
        M, v = np.zeros((len(self.pairs), nx)), np.zeros(len(self.pairs))
        seen = self._seen_poses(held, moving, _seen_pose)
        state: State | None = None
        for j, pair in enumerate(self.pairs):
            got = self._straight_row(pair, seen, M[j])
            if got is None:
                if state is None:
                    state = self._seen_state(held, moving, nx, seen)
                rows = pair.rows(state)
                assert isinstance(rows, Rows)  # a pair's row: one inequality
                M[j], got = rows.M[0], float(rows.v[0])
            v[j] = got
        return M, v

    def _seen_poses(
        self, held: Sequence[Held], moving: list[int], pose_of: _PoseOf
    ) -> list[tuple[Array, Array, Array, slice]]:
        """Each instrument's (R (3, 3), p (3,), J (6, nv), columns of x): a moving one at the
        pose ``pose_of(step)`` gives (world <- R_e), a still one where it stands, with no
        column."""
        out, col = [], 0
        for i, h in enumerate(held):
            if i in moving:
                s = self._step(i)
                R, p = pose_of(s)
                nv = s.J.shape[1]
                out.append((R, p, s.J, slice(col, col + nv)))
                col += nv
            else:
                R, p = kernel_array(h.pose.R), kernel_array(h.pose.p)
                out.append((R, p, _NO_COLUMNS, slice(col, col)))
        return out

    def _straight_row(
        self, pair: Constraint, seen: list[tuple[Array, Array, Array, slice]], row: Array
    ) -> float | None:
        """A pair of straight tools' row into ``row`` (nx,) and its bound (mm), or None for
        any other pair (:meth:`_straight_pair`) or centre lines that touch."""
        dt = self.controllers[0].dt
        spec = self._straight_pair(pair, dt)
        if spec is None:
            return None
        a, b, la, da, lb, db, eta, clearance = spec
        (Ra, pa, Ja, ca), (Rb, pb, Jb, cb) = seen[int(a)], seen[int(b)]
        row_a, row_b = np.zeros(Ja.shape[1]), np.zeros(Jb.shape[1])
        v, _ = _kpairs.straight_pair_row(
            Ra, pa, la, da, Ja, Rb, pb, lb, db, Jb, eta, clearance, dt, row_a, row_b
        )
        if not math.isfinite(v):
            return None
        row[ca] += row_a
        row[cb] += row_b
        return float(v)

    def _seen_state(
        self, held: Sequence[Held], moving: list[int], nx: int,
        seen: list[tuple[Array, Array, Array, slice]],
    ) -> State:  # fmt: skip
        """Every instrument's state at the poses of ``seen`` (:meth:`_seen_poses`), copied (a
        constraint may keep what it is given)."""
        out = []
        for i, (h, (R, p, J, cols)) in enumerate(zip(held, seen, strict=True)):
            ctrl = self.controllers[i]
            pose = Pose(R.copy(), p.copy()) if i in moving else h.pose
            J = J.copy() if i in moving else J
            out.append(
                InstrumentState(ctrl.tool, h.q, pose, ctrl.robot.jacobian, cols, self.names[i], J)
            )
        ctl = self.controllers[moving[0]]
        return State(tuple(out), ctl.dt, nx, ctl.clock_s)

    def _refused(
        self, held: Sequence[Held], moving: list[int], starts: dict[int, _Start], j: JointProblem
    ) -> tuple[str, int, float] | None:
        """A step that did not settle: the refusal's outcome when an instrument's constraint
        or a pair would be breached at the poses it leads to (each instrument's kernels
        moved its tool by its share), else None."""
        _, iterations, residual = j.outcome
        for i in moving:
            s = self._step(i)
            if not s._refuse_predicted_breach(starts[i].q):
                what = s.outcome[0].removeprefix("step refused, ")
                return (f"step refused, {self.names[i]}: {what}", iterations, residual)
        reached = self._seen_poses(held, moving, _after_pose)
        after = self._seen_state(held, moving, j.nx, reached)
        for pair in self.pairs:
            m = pair.margin(after)
            if m.margin < -self.tolerance:
                what = m.describe(None, self.tolerance).replace("breached", "would be breached")
                return (f"step refused, {what}", iterations, residual)
        return None

    def _commanded(
        self, i: int, pre: _Start, j: JointProblem, settled: bool, t0: float, t_geo: float
    ) -> None:
        """Instrument ``i``'s record of a kept solve (its ``best``), as its own compiled step
        makes it, with the joint solves' seconds, count and iterations."""
        s, ctl = self._step(i), self.controllers[i]
        solve_s, solves, iterations = j.counts()
        acc = s.solver.ws.acc
        acc[daqp_c.ACC_SECONDS], acc[daqp_c.ACC_SOLVES], acc[daqp_c.ACC_ITERS] = (
            solve_s, solves, iterations
        )  # fmt: skip
        if settled:
            _SUMMARY(s.P, s.W, s.off, pre.q, acc, s.out, ctl.progress.state, True)
            self._settled(i, pre.q, pre.k, t0, j.outcome)
            return
        s.outcome = j.outcome
        s._sync_path()
        lateral = float((s.seen if s.P[kstep.MEASURED] else s.truth)[kg.LAT])
        rec = s._command(lateral, bool(s.pp[10]), t0, t_geo, solve_s, perf_counter())
        rec.margin = pre.margin
        rec.margins = s._margin_map(rec.margin)
        rec.breaches = pre.breaches
        self._records[i] = s._closed(pre.q, rec, pre.k, t0)

    def _stop_all(  # type: ignore[override]
        self,
        starts: dict[int, _Start],
        reason: str,
        status: str,
        t0: float,
        t_geo: float,
        outcome: tuple[str, int, float] | None = None,
    ) -> None:
        """Every moving instrument's stop, with ``reason`` and the solver's ``status``."""
        for i, pre in starts.items():
            s = self._step(i)
            s._sync_path()
            if outcome is not None:  # a solve ran, as the reference engine's stops say
                rec = self._stopped(i, reason, status, outcome[1])
            else:
                rec = s.ctl.halt_record(reason, status)
            rec.margin, rec.breaches = pre.margin, pre.breaches
            rec.margins = s._margin_map(pre.margin)
            self._records[i] = s._closed(pre.q, rec, pre.k, t0)
            self._q[i] = pre.q
