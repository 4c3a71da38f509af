"""The external reference of ``qpucm bench``: ``pink.solve_ik`` on the same arm and task.

pink (optional, ``pip install qpucm[bench]``) gets the same path-velocity task and the same
RCM equality, the latter as a pink *constraint* task, built from qpucm's geometry. pink's
loop and qpucm's (both engines) run ``rcm-helix-6.2`` on the Panda to its end, in turns in
one process, so their ratio is meaningful.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from qpucm.report.timing import percentiles_us, run_in_turns, scenario_for
from qpucm.scenarios import prepare
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.lateral import LateralTask
from qpucm.tasks.path_following import PathFollowingTask

#: The task pink and qpucm's QP share: the RCM helix on the Panda.
PINK_SCENARIO, PINK_OVERRIDES = "rcm-helix-6.2", ("robot=panda",)


def pink_rows(window: int | None, chunk: int = 100, cap_s: float = 60.0) -> list[dict[str, Any]]:
    """[pink's row, qpucm's rows (reference, compiled engine)] on the same loop, the three
    run in turns (``chunk`` steps each) over the whole run (``window``: that many steps), or
    a row saying why pink was not run."""
    try:
        import pink  # noqa: F401
    except ImportError:
        return [
            {
                "name": "pink.solve_ik",
                "note": "pin-pink is not installed (pip install 'qpucm[bench]')",
            }
        ]
    loops: list[_Timed] = [
        _PinkLoop(window, cap_s),
        _OursLoop(window, cap_s, "reference"),
        _OursLoop(window, cap_s, "compiled"),
    ]
    run_in_turns(loops, chunk)
    return [lp.result() for lp in loops]


def _scene(window: int | None, engine: str = "reference") -> Any:
    sc = scenario_for(PINK_SCENARIO, (*PINK_OVERRIDES, f"qp.engine={engine}"), window)
    return sc, *prepare(sc, "qp", "daqp")


class _Timed:
    """A hand-written loop over the scenario's steps, timed each step, run in chunks."""

    name = ""
    note = ""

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

    def one_step(self) -> bool:
        """Time one step into ``times``; True when the task is done."""
        raise NotImplementedError

    def result(self) -> dict[str, Any]:
        n = len(self.times)
        run = f"capped after {n} steps ({self.cap_s:g} s cap)" if self.capped else f"{n} steps"
        return {
            "name": self.name,
            "steps": n,
            "run": run,
            "step_us": percentiles_us(self.times),
            "note": self.note,
        }


class _OursLoop(_Timed):
    def __init__(self, window: int | None, cap_s: float, engine: str) -> None:
        super().__init__(window, cap_s)
        self.sc, self.ctrl, self.drive = _scene(window, engine)
        self.n_max = max(1, math.ceil(self.sc.max_time / self.sc.dt))
        self.engine = engine
        self.name = f"qpucm QP (daqp, {engine} engine) on the same loop"
        self.note = "geometry + build + solve, corrections on"

    def one_step(self) -> bool:
        t0 = time.perf_counter()
        rec = self.ctrl.step(self.drive.q)
        self.times.append(time.perf_counter() - t0)
        if rec.stop:
            self.note += f"; stopped: {rec.reason}"
            return True
        self.drive.command(rec.qdot, self.sc.dt)
        return rec.done


class _PinkLoop(_Timed):
    def __init__(self, window: int | None, cap_s: float) -> None:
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

    def one_step(self) -> bool:
        import pink
        from pink import solve_ik

        sc, ctrl, drive = self.sc, self.ctrl, self.drive
        robot = ctrl.robot
        t0 = time.perf_counter()
        q = drive.q
        configuration = pink.Configuration(self.model, self.data, q)
        snap = snapshot(robot.forward(q), sc.tool, sc.incision)
        J = robot.jacobian(q)
        target = ctrl.path_task.target(snap)  # type: ignore[union-attr]
        B = LateralTask.plane_basis(snap)
        self.state.update(
            v_t=target.v_t,
            L_pf_J=PathFollowingTask.jacobian(snap) @ J,
            Bd=B @ snap.d,
            BLJ=B @ self.lat.jacobian(snap) @ J,
        )
        v = solve_ik(
            configuration, [self.tip], sc.dt, solver="daqp", constraints=[self.rcm],
            safety_break=False,
        )  # fmt: skip
        self.times.append(time.perf_counter() - t0)
        drive.command(v, sc.dt)
        return bool(target.projection.at_end)

    def result(self) -> dict[str, Any]:
        sc = self.sc
        lateral = snapshot(self.ctrl.robot.forward(self.drive.q), sc.tool, sc.incision).lateral
        self.note = (
            f"path-velocity task + RCM constraint task; final lateral {1e3 * lateral:.2e} mm"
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
