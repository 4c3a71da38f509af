"""The external reference of ``qpucm bench``: ``pink.solve_ik`` on the same arm and task.

pink (optional, ``pip install qpucm[bench]``) gets the same path-velocity task and the same
RCM equality, the latter as a pink *constraint* task, built from qpucm's geometry. Both loops
run ``rcm-helix-6.2`` on the Panda in this process, so their ratio is meaningful.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from qpucm.report.timing import percentiles_us, scenario_for_steps
from qpucm.scenarios import prepare
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.lateral import LateralTask
from qpucm.tasks.path_following import PathFollowingTask


def pink_rows(steps: int) -> list[dict[str, Any]]:
    """[pink's row, qpucm's row on the same loop], or a row saying why pink was not run."""
    try:
        import pink  # noqa: F401
    except ImportError:
        return [
            {
                "name": "pink.solve_ik",
                "note": "pin-pink is not installed (pip install 'qpucm[bench]')",
            }
        ]
    return [_pink_loop(steps), _ours_loop(steps)]


def _scene(steps: int) -> Any:
    sc = scenario_for_steps("rcm-helix-6.2", ("robot=panda",), steps)
    return sc, *prepare(sc, "qp", "daqp")


def _ours_loop(steps: int) -> dict[str, Any]:
    sc, ctrl, drive = _scene(steps)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        rec = ctrl.step(drive.q)
        times.append(time.perf_counter() - t0)
        drive.command(rec.qdot, sc.dt)
    return {
        "name": "qpucm QP (daqp) on the same loop",
        "step_us": percentiles_us(times),
        "note": "geometry + build + solve, corrections on",
    }


def _pink_loop(steps: int) -> dict[str, Any]:
    import pink
    from pink import solve_ik
    from pink.tasks import Task

    sc, ctrl, drive = _scene(steps)
    robot = ctrl.robot
    dt = sc.dt
    lat = LateralTask()
    state: dict[str, Any] = {}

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

    tip, rcm = TipVelocity(cost=1.0), RCM(cost=1.0, gain=sc.gains.lam * dt)
    model = robot.model  # type: ignore[attr-defined]
    data = model.createData()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        q = drive.q
        configuration = pink.Configuration(model, data, q)
        snap = snapshot(robot.forward(q), sc.tool, sc.incision)
        J = robot.jacobian(q)
        target = ctrl.path_task.target(snap)  # type: ignore[union-attr]
        B = LateralTask.plane_basis(snap)
        state.update(
            v_t=target.v_t,
            L_pf_J=PathFollowingTask.jacobian(snap) @ J,
            Bd=B @ snap.d,
            BLJ=B @ lat.jacobian(snap) @ J,
        )
        v = solve_ik(configuration, [tip], dt, solver="daqp", constraints=[rcm], safety_break=False)
        times.append(time.perf_counter() - t0)
        drive.command(v, dt)
    lateral = snapshot(robot.forward(drive.q), sc.tool, sc.incision).lateral
    return {
        "name": f"pink.solve_ik {pink.__version__} (daqp)",
        "step_us": percentiles_us(times),
        "note": f"path-velocity task + RCM constraint task; final lateral {1e3 * lateral:.2e} mm",
    }
