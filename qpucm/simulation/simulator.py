"""The closed loop: a controller commands a drive at a fixed period Te.

The simulator measures everything against the *true* pose of the robot, with its own
path projection, so a controller's own view (possibly from a noisy sensor) never grades
itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from time import perf_counter
from typing import TYPE_CHECKING

import numpy as np

from qpucm.constraints.base import Margin
from qpucm.controllers.base import Controller, StepRecord
from qpucm.exceptions import GeometryError, QpucmError
from qpucm.geometry.se3 import Pose
from qpucm.kernels import geometry as kg
from qpucm.kernels import ground_truth as kp
from qpucm.kernels.paths import PROJECTION_SIZE, TABLE_WIDTH
from qpucm.robots.base import Drive, DriveStep
from qpucm.simulation.record import RunRecord, path_skipped_length, sample_path
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.path_following import MIN_ADVANCE, TRAVEL_FACTOR, PathFollowingTask

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

#: ``sensor(step, true_pose) -> measured_pose``: what the controller sees of the pose.
Sensor = Callable[[int, Pose], Pose]
#: ``progress(step, path_fraction)``: after each step, the fraction of the path reached so far
#: (of the time limit when there is no path); once more with 1.0 when the run completes.
Progress = Callable[[int, float], None]


@dataclass(frozen=True)
class Measurement:
    """Ground truth at one instant (world frame, m; angle in degrees)."""

    lateral: float
    angle_deg: float
    pf_error: float
    s_path: float
    path_point: np.ndarray
    tip_world: np.ndarray


class Probe:
    """Ground-truth metrics of one instant: lateral distance, RCM angle, path error.

    A tool and a path with kernels are measured by :func:`qpucm.kernels.ground_truth.measure` in
    one call; others by the Python objects (the same floats: the two agree exactly (==) on
    three built-in scenarios' poses, ``tests/test_simulator_kernels.py``)."""

    def __init__(self, controller: Controller) -> None:
        self.tool = controller.tool
        self.incision = controller.incision
        path: Path | None = controller.path
        g = controller.gains
        self.path_task = PathFollowingTask(path, g.v_tis, g.beta, g.window) if path else None
        params = getattr(self.tool, "kernel_params", None)
        table = path.kernel_table() if path is not None else None
        self._kernel = params is not None and (path is None or table is not None)
        # Writable copies: the compiled step passes writable arrays to the same kernels, and
        # a read-only array is another numba type (another compile of each kernel).
        self._params = None if params is None else np.array(params, np.float64)
        self._tip = np.array(self.tool.tip, dtype=np.float64)
        self._centre = np.array(self.incision.centre, dtype=np.float64)
        self._snap = np.zeros(kg.SNAP_SIZE)
        self._R, self._p = np.zeros((3, 3)), np.zeros(3)  # the measured pose, world <- R_e
        self._path_args: tuple[np.ndarray, np.ndarray, np.ndarray, int] = (
            (table.table, table.data, table.state, table.composite)
            if table is not None
            else (np.zeros((1, TABLE_WIDTH)), np.zeros(1), np.zeros(1), 0)  # never projected
        )
        end = path.end_tolerance if path is not None else 0.0
        self._law = np.array((0.0, 0.0, g.window, end, TRAVEL_FACTOR, MIN_ADVANCE))
        self._last, self._pp = np.zeros(4), np.zeros(PROJECTION_SIZE)
        self.figures = np.zeros(kp.OUT_SIZE)

    def measure(self, pose: Pose, inside: bool) -> Measurement:
        """The ground truth at the true ``pose``; the path is projected only when inside."""
        f = self.measure_into(pose, inside)
        return Measurement(
            float(f[kp.LATERAL]), float(f[kp.ANGLE]), float(f[kp.PF_ERROR]),
            float(f[kp.S_PATH]), f[kp.POINT : kp.POINT + 3].copy(), f[kp.TIP : kp.TIP + 3].copy(),
        )  # fmt: skip

    def measure_into(self, pose: Pose, inside: bool) -> np.ndarray:
        """:meth:`measure` as ``figures`` (:data:`qpucm.kernels.ground_truth.OUT_SIZE`,), in the
        layout of :mod:`qpucm.kernels.ground_truth`, overwritten by the next call."""
        if not self._kernel:
            return self._measure_python(pose, inside)
        law, params = self._law, self._params
        assert params is not None  # with self._kernel
        law[0] = 1.0 if inside and self.path_task is not None else 0.0
        # Into writable buffers: a robot may hand out read-only pose arrays (the Pinocchio
        # arms' cached poses), another numba type, so another compile of the kernel.
        self._R[...] = pose.R
        self._p[...] = pose.p
        status = kp.measure(
            self._R,
            self._p,
            params, self._tip, self._centre, self._snap, *self._path_args, law, self._last,
            self._pp, self.figures,
        )  # fmt: skip
        if status:  # the path's own error
            assert self.path_task is not None
            tip = self.figures[kp.TIP : kp.TIP + 3]
            self.path_task.path.project(tip, float(law[1]), float(law[2]))
            raise GeometryError(f"the path projection failed (status {status})")
        return self.figures

    def _measure_python(self, pose: Pose, inside: bool) -> np.ndarray:
        """The figures from the Snapshot objects and the Python path (a tool or a path
        without kernels)."""
        snap = snapshot(pose, self.tool, self.incision)
        try:
            angle = AlignmentTask.angle_deg(snap)
        except ValueError:  # GeometryError: chord undefined
            angle = math.nan
        f = self.figures
        f[kp.LATERAL], f[kp.ANGLE], f[kp.TIP : kp.TIP + 3] = snap.lateral, angle, snap.tip_world
        if not inside or self.path_task is None:
            f[kp.PF_ERROR], f[kp.S_PATH], f[kp.POINT : kp.POINT + 3] = math.nan, 0.0, math.nan
            return f
        pp = self.path_task.project_tip(snap.tip_world)
        e0, e1, e2 = (snap.tip_world - pp.point).tolist()  # d_pf, world
        f[kp.PF_ERROR] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        f[kp.S_PATH], f[kp.POINT : kp.POINT + 3] = pp.s, pp.point
        return f


class _Buffers:
    """Preallocated per-step arrays, truncated to the steps actually run. The float64
    scalars of a step are one row of ``scalars`` (:data:`SCALARS` names its columns), so
    that a step stores them in one assignment."""

    SCALARS = (
        "t_s", "pf_error_m", "rcm_angle_deg", "lateral_m", "s_path_m", "alpha_obs",
        "step_time_s", "geometry_s", "build_s", "solve_s", "residual", "slack", "margin_m",
    )  # fmt: skip
    phase: np.ndarray
    tip_world_m: np.ndarray
    path_point_m: np.ndarray
    q: np.ndarray
    qdot_cmd: np.ndarray
    qdot: np.ndarray
    twist: np.ndarray
    region: np.ndarray
    iterations: np.ndarray
    solves: np.ndarray
    iterations_total: np.ndarray
    limit_events: np.ndarray
    breach: np.ndarray

    def __init__(self, n: int, nq: int, nv: int, margin_names: Sequence[str] = ()) -> None:
        self.n = 0
        self.scalars = np.zeros((n, len(self.SCALARS)))
        # every constraint's margin (SI), one column each; NaN where it was not graded
        self.margin_names = list(margin_names)
        self.margin_column = {name: j for j, name in enumerate(self.margin_names)}
        self.margins = np.full((n, len(self.margin_names)), np.nan)
        # the probe's path point and tip, side by side as in its figures: one assignment
        self.points = np.zeros((n, 6))
        self.pose_R, self.pose_p = np.zeros((n, 3, 3)), np.zeros((n, 3))
        self.cols: dict[str, np.ndarray] = {
            "phase": np.zeros(n, np.int8),
            "tip_world_m": self.points[:, 3:],
            "path_point_m": self.points[:, :3],
            "q": np.zeros((n, nq)),
            "qdot_cmd": np.zeros((n, nv)),
            "qdot": np.zeros((n, nv)),
            "twist": np.zeros((n, 6)),
            "region": np.zeros(n, dtype="<U10"),
            "iterations": np.zeros(n, np.int32),
            "solves": np.zeros(n, np.int32),
            "iterations_total": np.zeros(n, np.int32),
            "limit_events": np.zeros(n, np.int32),
            "breach": np.zeros(n, bool),
        }
        for name in ("phase", "tip_world_m", "path_point_m", "q", "qdot_cmd", "qdot", "twist",
                     "region", "iterations", "solves", "iterations_total", "limit_events",
                     "breach"):  # fmt: skip
            setattr(self, name, self.cols[name])
        for i, name in enumerate(self.SCALARS):
            self.cols[name] = self.scalars[:, i]

    def put_pose(self, k: int, pose: Pose) -> None:
        """Row k of the poses (the (4, 4) matrices are assembled by :meth:`into`)."""
        self.pose_R[k] = pose.R
        self.pose_p[k] = pose.p

    def put_margins(self, k: int, margins: Mapping[str, float]) -> None:
        """Row k of the margins: ``{name: margin}`` of a step record (SI)."""
        row, column = self.margins[k], self.margin_column
        for name, value in margins.items():
            row[column[name]] = value

    def into(self, record: RunRecord) -> None:
        for name, arr in self.cols.items():
            setattr(record, name, arr[: self.n].copy())
        record.constraint_margins = self.margins[: self.n].copy()
        record.margin_names = list(self.margin_names)
        pose = np.zeros((self.n, 4, 4))
        pose[:, :3, :3], pose[:, :3, 3], pose[:, 3, 3] = (
            self.pose_R[: self.n],
            self.pose_p[: self.n],
            1.0,
        )
        record.pose = pose


def simulate(
    controller: Controller,
    drive: Drive,
    dt: float,
    max_time: float,
    scenario: str = "",
    sensor: Sensor | None = None,
    progress: Progress | None = None,
) -> RunRecord:
    """Run the loop until the task is done, the robot stops, or ``max_time`` (s) passes.

    Args:
        controller: any qpucm controller (its ``step`` is called once per period).
        drive: the drive holding the robot's state; it enforces the limits.
        dt: control period Te, s.
        max_time: time limit, s.
        scenario: name stored in the record.
        sensor: optional ``sensor(step, true_pose) -> measured_pose`` for the controller.
        progress: optional ``progress(step, path_fraction)`` callback (see :data:`Progress`).

    Returns:
        The :class:`RunRecord`. A Ctrl-C stops the robot and returns what was recorded,
        with ``reason`` saying so.
    """
    loop = Loop(controller, drive, dt, max_time, scenario, sensor, progress)
    loop.advance(loop.n_max)
    return loop.finish()


class Loop:
    """:func:`simulate` in pieces: ``advance(n)`` runs up to n more steps, ``finish()``
    returns the record. Several loops can so be run in turns in one process (``qpucm
    bench`` interleaves its rows to compare them fairly); the arguments are
    :func:`simulate`'s."""

    def __init__(
        self,
        controller: Controller,
        drive: Drive,
        dt: float,
        max_time: float,
        scenario: str = "",
        sensor: Sensor | None = None,
        progress: Progress | None = None,
    ) -> None:
        inc = controller.incision
        controller.dt = dt  # the QP linearises its constraints over the loop's period
        self.record = RunRecord(
            scenario,
            controller.name,
            controller.solver_name,
            dt,
            inc.mode,
            inc.d_min,
            inc.d_max,
            inc.d_cri,
        )
        self.record.reason = ""
        self.controller, self.drive, self.dt, self.max_time = controller, drive, dt, max_time
        self.sensor, self.progress = sensor, progress
        self.n_max = max(1, int(math.ceil(max_time / dt)))
        names = controller.margin_keys.names
        self.buf = _Buffers(self.n_max, drive.robot.nq, drive.robot.nv, names)
        self.probe = Probe(controller)
        self.k = 0  # steps run
        self.ended = False  # done, stopped or out of time
        self._reached = 0.0

    def advance(self, n: int, deadline: float | None = None) -> bool:
        """Run up to ``n`` more steps, none started after ``deadline`` (a
        :func:`time.perf_counter` time) when given; True once the run has ended."""
        record, buf = self.record, self.buf
        try:
            for _ in range(n):
                if self.ended or (deadline is not None and perf_counter() > deadline):
                    break
                k = self.k
                ended = _one_step(
                    k, self.controller, self.drive, self.dt, self.sensor, self.probe, buf, record
                )
                self.k = k + 1
                self.ended = ended or self.k >= self.n_max
                if not ended and self.progress is not None:
                    self._reached = max(
                        self._reached, _fraction(self.controller, buf, k, self.n_max)
                    )
                    self.progress(k + 1, self._reached)
        except KeyboardInterrupt:
            self.drive.halt("interrupted")
            self._abort("interrupted (Ctrl-C): robot stopped, data saved")
        except QpucmError as err:  # e.g. a pose the robot model cannot assemble: keep the data
            self.drive.halt(str(err))
            self._abort(f"robot stopped: {' '.join(str(err).split())}")
        return self.ended

    def _abort(self, reason: str) -> None:
        self.ended = True
        self.record.completed = False
        self.record.reason = reason
        self.record.events.append({"step": self.buf.n, "kind": "stop", "reason": reason})

    def finish(self) -> RunRecord:
        """The record of the steps run (a loop not yet ended says so in its ``reason``)."""
        controller, record, buf = self.controller, self.record, self.buf
        if not record.reason:
            record.reason = (
                _time_limit_reason(controller, self.max_time)
                if self.ended
                else f"not run to the end: {self.k} of {self.n_max} steps"
            )
        _check_final_pose(controller, self.drive, buf.n, record, self.probe)
        record.meta["safety"] = controller.safety.summary(controller.stop_on_breach)
        buf.into(record)
        units = controller.margin_keys.units  # filled as the monitor graded them
        record.margin_units = [units.get(name, "m") for name in record.margin_names]
        if controller.path is not None and record.steps:
            record.meta["path_progress"] = float(record.s_path_m.max() / controller.path.length)
            tips = record.tip_world_m[record.inside]
            record.meta["path_skipped_m"] = path_skipped_length(sample_path(controller.path), tips)
        if self.progress is not None and record.completed:
            self.progress(record.steps, 1.0)
        return record


def _time_limit_reason(controller: Controller, max_time: float) -> str:
    """Never only the time limit: where the run got to and what limited it."""
    where = controller.progress_summary()
    return f"time limit {max_time:g} s reached" + (f" at {where}" if where else "")


def _check_final_pose(
    controller: Controller, drive: Drive, k: int, record: RunRecord, probe: Probe
) -> None:
    """The monitor's verdict at the last pose reached, which no step graded (a stopped
    drive did not move after its last graded step): its breaches are counted as a step's,
    and ``record.meta["final_pose"]`` keeps the pose's phase, true lateral distance (m)
    and breached constraints, for the metrics that summarise every pose reached
    (:meth:`RunRecord.metrics`)."""
    if drive.stopped:
        return
    controller.clock_s = k * controller.dt  # the final pose's time, s
    verdict = controller.check_reached(drive.q)
    _count_breaches(k, verdict.breaches, controller, record, opens=True, final=True)
    figures = probe.measure_into(drive.robot.forward(drive.q), False)
    record.meta["final_pose"] = {
        "step": k,
        "phase": controller.phase,
        "lateral_m": float(figures[kp.LATERAL]),
        "breaches": [m.constraint for m in verdict.breaches],
        "margins": controller.margin_keys.of(verdict),
    }


def _breach_event(k: int, m: Margin, controller: Controller, final: bool = False) -> dict:
    return {
        "step": k,
        "kind": "breach",
        "constraint": m.constraint,
        "quantity": m.quantity,
        "value": m.value,
        "bound": m.bound,
        "margin": m.margin,
        "reason": m.describe(k, controller.monitor.tolerance),
        **({"final": True} if final else {}),
    }


def _stop_reason(why: str) -> str:
    """``robot stopped: <why>``, saying it once: a controller's own reason may end in
    "; robot stopped" (the QP's does)."""
    parts = [p for p in why.split("; ") if p.strip() != "robot stopped"]
    return f"robot stopped: {'; '.join(parts)}"


def _fraction(controller: Controller, buf: _Buffers, k: int, n_max: int) -> float:
    """How far the run is after step ``k``: s / path length (k / n_max without a path)."""
    path = controller.path
    if path is None or path.length <= 0.0:
        return (k + 1) / n_max
    return float(buf.cols["s_path_m"][k]) / path.length


def _one_step(
    k: int,
    controller: Controller,
    drive: Drive,
    dt: float,
    sensor: Sensor | None,
    probe: Probe,
    buf: _Buffers,
    record: RunRecord,
) -> bool:
    """Run step ``k``; True when the run ends."""
    q = drive.q.copy()
    pose = drive.robot.forward(q)
    seen = sensor(k, pose) if sensor is not None else pose
    rec = controller.step(q, seen)
    inside = rec.phase == "inside"
    truth = probe.measure_into(pose, inside)
    _note_breaches(k, rec, controller, record, buf)
    if rec.stop:
        ds = drive.halt(rec.reason)
        record.events.append({"step": k, "kind": "stop", "reason": rec.reason})
    else:
        ds = drive.command(rec.qdot, dt, k)
    _store(k, buf, q, pose, rec, ds, inside, truth, dt)
    for ev in ds.events:
        record.events.append({"kind": "limit", **ev.__dict__})
    if ds.stopped:
        record.reason = _stop_reason(ds.reason)
        if not rec.stop:
            record.events.append({"step": k, "kind": "stop", "reason": ds.reason})
        return True
    if rec.done:
        record.completed = True
        record.reason = "end of path" if controller.path is not None else "approach reached"
        return True
    return False


def _note_breaches(
    k: int, rec: StepRecord, controller: Controller, record: RunRecord, buf: _Buffers
) -> None:
    """Count the step's breaches per constraint; an event opens each episode."""
    if rec.breaches:
        opens = k == 0 or not buf.cols["breach"][k - 1]
        _count_breaches(k, rec.breaches, controller, record, opens)


def _count_breaches(
    k: int,
    breaches: list[Margin],
    controller: Controller,
    record: RunRecord,
    opens: bool,
    final: bool = False,
) -> None:
    """``record.meta["breaches"]``: steps in breach per constraint name."""
    counts = record.meta.setdefault("breaches", {})
    for m in breaches:
        counts[m.constraint] = counts.get(m.constraint, 0) + 1
        if opens:
            record.events.append(_breach_event(k, m, controller, final))


def _store(
    k: int,
    buf: _Buffers,
    q: np.ndarray,
    pose: Pose,
    rec: StepRecord,
    ds: DriveStep,
    inside: bool,
    truth: np.ndarray,
    dt: float,
) -> None:
    """Row k of the buffers; ``truth``: the probe's figures (:mod:`qpucm.kernels.ground_truth`)."""
    f = truth.tolist()
    buf.scalars[k] = (
        k * dt, f[kp.PF_ERROR], f[kp.ANGLE], f[kp.LATERAL], f[kp.S_PATH], rec.alpha_obs,
        rec.total_s, rec.geometry_s, rec.build_s, rec.solve_s, rec.residual, rec.slack,
        rec.margin,
    )  # in the order of _Buffers.SCALARS  # fmt: skip
    buf.phase[k] = 1 if inside else 0
    buf.points[k] = truth[kp.POINT : kp.TIP + 3]  # path point (3), tip (3)
    buf.q[k] = q
    buf.qdot_cmd[k] = rec.qdot
    buf.qdot[k] = ds.qdot
    buf.twist[k] = rec.twist
    buf.region[k] = rec.region
    buf.iterations[k] = rec.iterations
    buf.solves[k] = rec.solves
    buf.iterations_total[k] = rec.iterations_total
    buf.limit_events[k] = len(ds.events)
    buf.breach[k] = bool(rec.breaches)
    buf.put_margins(k, rec.margins)
    buf.n = k + 1
    buf.put_pose(k, pose)
