"""The external reference of ``qpucm bench``: ``pink.solve_ik`` on the same arm and task.

pink (optional, ``pip install qpucm[bench]``) gets the same path-velocity task and the same
RCM equality, the latter as a pink *constraint* task, built from qpucm's geometry. pink's
loop and qpucm's (both engines) run ``rcm-helix-6.2`` on the Panda to its end, in turns in
one process, so their ratio is meaningful.

In the same turns, pink and qpucm run the task again with one extra constraint each, the
same one: the tool tip's half-space of :mod:`qpucm.report.pink_constraint`, whose plane cuts
into every turn of the helix (a hard ``Limit`` row in pink's QP; a plain-Python constraint
and a :class:`~qpucm.KernelConstraint` in qpucm's). Every loop grades the plane's true
margin at each pose it reached, on a robot of its own (untimed), so each row says how many
steps the tip rode on the plane and how far it went beyond it.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.report.pink_constraint import (
    CUT_M,
    NAME,
    HoldLog,
    TipHalfSpace,
    helix_cut,
    kernel_tip_half_space,
    pink_tip_limit,
)
from qpucm.report.timing import percentiles_us, run_in_turns, scenario_for
from qpucm.scenarios import prepare
from qpucm.scenarios.parts import scenario_robot, start_poses
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.lateral import LateralTask
from qpucm.tasks.path_following import PathFollowingTask

#: The task pink and qpucm's QP share: the RCM helix on the Panda.
PINK_SCENARIO, PINK_OVERRIDES = "rcm-helix-6.2", ("robot=panda",)
#: qpucm's forms of the extra constraint: "python" (Rows/Margin) or "kernel".
FORMS = ("python", "kernel")


def pink_rows(
    window: int | None, chunk: int = 100, cap_s: float = 60.0
) -> dict[str, list[dict[str, Any]]]:
    """``{"pink": [pink's row, qpucm's rows (reference, compiled engine)], "pink_constraint":
    [pink with the tip half-space, qpucm compiled with it (python, kernel), qpucm reference
    with it (python)]}`` on the same loop, the seven run in turns (``chunk`` steps each) over
    the whole run (``window``: that many steps); a row saying why when pink is missing."""
    try:
        import pink  # noqa: F401
    except ImportError:
        note = "pin-pink is not installed (pip install 'qpucm[bench]')"
        return {
            key: [{"name": "pink.solve_ik", "note": note}] for key in ("pink", "pink_constraint")
        }
    plain: list[_Timed] = [
        _PinkLoop(window, cap_s),
        _OursLoop(window, cap_s, "reference"),
        _OursLoop(window, cap_s, "compiled"),
    ]
    extra: list[_Timed] = [
        _PinkLoop(window, cap_s, with_plane=True),
        _OursLoop(window, cap_s, "compiled", "python"),
        _OursLoop(window, cap_s, "compiled", "kernel"),
        _OursLoop(window, cap_s, "reference", "python"),
    ]
    run_in_turns([*plain, *extra], chunk)
    return {"pink": [lp.result() for lp in plain], "pink_constraint": [lp.result() for lp in extra]}


def hold_run(window: int, engine: str, constraint: Any, cap_s: float = 60.0) -> dict[str, Any]:
    """qpucm's loop alone with ``constraint`` (any qpucm constraint, e.g. a faulty one) in
    place of the bench's: its row, whose ``half_space`` grades the bench's plane."""
    loop = _OursLoop(window, cap_s, engine, "python", constraint=constraint)
    run_in_turns([loop], 100)
    return loop.result()


def _scene(window: int | None, engine: str = "reference", constraints: Any = ()) -> Any:
    sc = scenario_for(PINK_SCENARIO, (*PINK_OVERRIDES, f"qp.engine={engine}"), window)
    return sc, *prepare(sc, "qp", "daqp", constraints=constraints)


class _Grader:
    """The plane's true margin at each pose reached, on a robot of its own (the loop's robot
    caches its last poses: grading on it would change what its next step computes)."""

    def __init__(self, sc: Any, plane: TipHalfSpace) -> None:
        self.robot = scenario_robot(sc)
        self.robot.place(start_poses(sc)[0])
        self.plane = plane
        self.log = HoldLog()

    def grade(self, q: np.ndarray) -> None:
        self.log.add(self.plane.margin_at(self.robot.forward(q)))


class _Timed:
    """A hand-written loop over the scenario's steps, timed each step, run in chunks."""

    name = ""
    note = ""
    library = ""  # "pink" or "qpucm"
    engine: str | None = None  # qpucm's engine
    constraint = ""  # the extra constraint's form, "" without it
    grader: _Grader | None = None
    own_python: Any = None  # the Python form that times its own calls (own_s)

    def __init__(self, window: int | None, cap_s: float) -> None:
        self.times: list[float] = []
        self.cap_s, self.wall = cap_s, 0.0
        self.ended = self.capped = False
        self.n_max = 0  # set by the subclass from its scenario

    @property
    def done(self) -> bool:
        return self.ended or self.capped

    def run_chunk(self, steps: int) -> None:
        t0 = time.perf_counter()
        for _ in range(steps):
            self.ended = self.one_step() or len(self.times) >= self.n_max
            if self.ended:
                break
            if self.wall + time.perf_counter() - t0 > self.cap_s:
                self.capped = True
                break
        self.wall += time.perf_counter() - t0

    def _grade(self, q: np.ndarray) -> None:
        """The plane's margin at the pose reached, untimed."""
        if self.grader is not None:
            self.grader.grade(q)

    def one_step(self) -> bool:
        """Time one step into ``times``; True when the task is done."""
        raise NotImplementedError

    def result(self) -> dict[str, Any]:
        n = len(self.times)
        run = f"capped after {n} steps ({self.cap_s:g} s cap)" if self.capped else f"{n} steps"
        row = {
            "name": self.name,
            "steps": n,
            "run": run,
            "step_us": percentiles_us(self.times),
            "note": self.note,
            "library": self.library,
            "engine": self.engine,
        }
        if self.grader is not None:
            plane = self.grader.plane
            row["constraint"] = self.constraint
            # a Python form's own rows + margin (pink: its Limit) a step; none for a kernel's
            own = self.own_python.own_s / n if self.own_python is not None and n else math.nan
            row["constraint_own_us"] = 1e6 * own
            row["half_space"] = {
                "normal_world": plane.normal.tolist(),
                "offset_mm": 1e3 * plane.offset,
                "cut_into_path_mm": 1e3 * CUT_M,
                **self.grader.log.summary(),
            }
        return row


class _OursLoop(_Timed):
    library = "qpucm"

    def __init__(
        self, window: int | None, cap_s: float, engine: str, form: str = "",
        constraint: Any = None,
    ) -> None:  # fmt: skip
        super().__init__(window, cap_s)
        if form and form not in FORMS:
            raise ConfigError("form", f"{form!r}; allowed: {', '.join(FORMS)} or '' (none)")
        plane = helix_cut(scenario_for(PINK_SCENARIO, PINK_OVERRIDES, window))
        if form and constraint is None:
            constraint = plane if form == "python" else kernel_tip_half_space(plane)
        self.sc, self.ctrl, self.drive = _scene(window, engine, [constraint] if form else [])
        if form == "python" and hasattr(constraint, "own_s"):
            constraint.own_s = 0.0  # prepare's dry run called it too
            self.own_python = constraint
        self.grader = _Grader(self.sc, plane)
        self.n_max = max(1, math.ceil(self.sc.max_time / self.sc.dt))
        self.engine, self.constraint = engine, form
        self.name = f"qpucm QP (daqp, {engine} engine) on the same loop"
        self.note = "geometry + build + solve, corrections on"
        if form:
            self.name += f" + {NAME} ({form})"
            self.note += f"; the {NAME} as a " + (
                "plain-Python constraint (Rows/Margin)" if form == "python" else
                "qpucm.KernelConstraint (numba rows and margin)"
            )  # fmt: skip

    def one_step(self) -> bool:
        t0 = time.perf_counter()
        rec = self.ctrl.step(self.drive.q)
        self.times.append(time.perf_counter() - t0)
        if rec.stop:
            self.note += f"; stopped: {rec.reason}"
            return True
        self.drive.command(rec.qdot, self.sc.dt)
        self._grade(self.drive.q)
        return rec.done


class _PinkLoop(_Timed):
    library = "pink"

    def __init__(self, window: int | None, cap_s: float, with_plane: bool = False) -> None:
        import pink

        super().__init__(window, cap_s)
        self.sc, self.ctrl, self.drive = _scene(window)
        self.n_max = max(1, math.ceil(self.sc.max_time / self.sc.dt))
        self.name = f"pink.solve_ik {pink.__version__} (daqp)"
        self.state: dict[str, Any] = {}
        self.tip, self.rcm = _pink_tasks(self.state, self.sc)
        self.lat = LateralTask()
        self.model = self.ctrl.robot.model  # type: ignore[attr-defined]
        self.data = self.model.createData()
        plane = helix_cut(self.sc)
        self.grader = _Grader(self.sc, plane)
        self.plane_limit: Any = None
        if with_plane:
            self.constraint = "pink Limit"
            self.name += f" + {NAME}"
            self.plane_limit = pink_tip_limit(plane, self._pose_J)
            self.own_python = plane

    def _pose_J(self) -> tuple[Any, np.ndarray]:
        return self.state["pose"], self.state["J"]

    def _limits(self, configuration: Any) -> list[Any] | None:
        """pink's default limits (the model's configuration and velocity limits), and the
        half-space: the loop without the plane leaves ``limits`` None, as pink's default."""
        if self.plane_limit is None:
            return None
        model = configuration.model
        return [model.configuration_limit, model.velocity_limit, self.plane_limit]

    def one_step(self) -> bool:
        import pink
        from pink import solve_ik

        sc, ctrl, drive = self.sc, self.ctrl, self.drive
        robot = ctrl.robot
        t0 = time.perf_counter()
        q = drive.q
        configuration = pink.Configuration(self.model, self.data, q)
        pose = robot.forward(q)
        snap = snapshot(pose, sc.tool, sc.incision)
        J = robot.jacobian(q)
        target = ctrl.path_task.target(snap)  # type: ignore[union-attr]
        B = LateralTask.plane_basis(snap)
        self.state.update(
            v_t=target.v_t,
            L_pf_J=PathFollowingTask.jacobian(snap) @ J,
            Bd=B @ snap.d,
            BLJ=B @ self.lat.jacobian(snap) @ J,
            pose=pose,
            J=J,
        )
        v = solve_ik(
            configuration, [self.tip], sc.dt, solver="daqp", constraints=[self.rcm],
            limits=self._limits(configuration), safety_break=False,
        )  # fmt: skip
        self.times.append(time.perf_counter() - t0)
        drive.command(v, sc.dt)
        self._grade(drive.q)
        return bool(target.projection.at_end)

    def result(self) -> dict[str, Any]:
        sc = self.sc
        lateral = snapshot(self.ctrl.robot.forward(self.drive.q), sc.tool, sc.incision).lateral
        self.note = (
            f"path-velocity task + RCM constraint task; final lateral {1e3 * lateral:.2e} mm"
        )
        if self.plane_limit is not None:
            self.note += (
                f"; the {NAME} as a pink Limit (hard rows G dq <= h beside pink's "
                "configuration and velocity limits)"
            )
        return super().result()


def _pink_tasks(state: dict[str, Any], sc: Any) -> tuple[Any, Any]:
    """pink tasks reading this step's figures from ``state``: the tip velocity (cost) and
    the RCM (constraint)."""
    from pink.tasks import Task

    dt = sc.dt

    class TipVelocity(Task):  # type: ignore[misc]
        """J dq = v_t dt: error -v_t dt, gain 1 (pink drives J dq + gain e to 0)."""

        def compute_error(self, configuration: Any) -> np.ndarray:
            return -state["v_t"] * dt

        def compute_jacobian(self, configuration: Any) -> np.ndarray:
            return state["L_pf_J"]

        def __repr__(self) -> str:
            return "TipVelocity"

    class RCM(Task):  # type: ignore[misc]
        """B (d + J dq) = (1 - lambda dt) B d: error B d, gain lambda dt."""

        def compute_error(self, configuration: Any) -> np.ndarray:
            return state["Bd"]

        def compute_jacobian(self, configuration: Any) -> np.ndarray:
            return state["BLJ"]

        def __repr__(self) -> str:
            return "RCM"

    return TipVelocity(cost=1.0), RCM(cost=1.0, gain=sc.gains.lam * dt)
