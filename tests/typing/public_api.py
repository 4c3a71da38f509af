"""A user's program over every name of ``qpucm.__all__``, for ``mypy --strict`` only (never
run): ``tests/test_public_typing.py`` checks it, so an export whose signature is unannotated
(an untyped call), or whose types do not fit its documented use, fails the tests.
"""

from __future__ import annotations

import numpy as np

import qpucm
from qpucm.geometry.se3 import Array


def _floor_rows(
    R: Array, p: Array, J: Array, q: Array, dt: float, params: Array, M: Array, v: Array
) -> None:
    """A KernelConstraint's rows (numba compiles it): ``p_z + dt v_z >= z0``, in mm."""
    for j in range(J.shape[1]):
        M[0, j] = -1e3 * dt * (R[2, 0] * J[0, j] + R[2, 1] * J[1, j] + R[2, 2] * J[2, j])
    v[0] = 1e3 * (p[2] - params[0] - params[1])


def _floor_margin(R: Array, p: Array, q: Array, params: Array) -> float:
    return float(p[2] - params[0])


class AboveSurface:
    """A constraint of the user's own, as in docs/guides/own_constraint.md: the protocol
    must accept a plain class."""

    name = "organ"

    def __init__(self, point: Array, normal: Array) -> None:
        self.point, self.normal = point, normal

    def rows(self, state: qpucm.State) -> qpucm.Rows:
        inst = state.main
        h = float(self.normal @ (inst.pose.act(inst.tool.tip) - self.point))
        M = state.widen(np.zeros((1, state.nx)))
        return qpucm.Rows("ineq", M, np.array([1e3 * h]), name=self.name)

    def margin(self, state: qpucm.State) -> qpucm.Margin:
        inst = state.main
        h = float(self.normal @ (inst.pose.act(inst.tool.tip) - self.point))
        return qpucm.Margin(self.name, "tip height", h, 0.0, h, "m", "surface")


def the_readme_loop() -> bool:
    sc: qpucm.Scenario = qpucm.load_scenario("ucm-word-6.3", ["gains.lambda=10"])
    organ = AboveSurface(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    ctrl, drive = qpucm.prepare(sc, controller="qp", constraints=[organ])
    while not ((rec := ctrl.step(drive.q)).done or rec.stop):
        if drive.command(rec.qdot, sc.dt).stopped:
            break
    record: qpucm.RunRecord = qpucm.run_scenario(sc, "paper")
    again: qpucm.RunRecord = qpucm.simulate(ctrl, drive, sc.dt, sc.max_time)
    return rec.done and record.completed and again.completed


def from_parts() -> Array:
    incision = qpucm.Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3)
    pose = qpucm.Pose(np.eye(3), np.zeros(3))
    robot = qpucm.IdealRobot()
    drive = qpucm.Drive(robot, robot.inverse(pose))
    gains = qpucm.Gains(lam=1.0, v_tis=2e-3, beta=-3.0)
    sc = qpucm.load_scenario("ucm-word-6.3")
    safety = qpucm.SafetyOptions(breach_tolerance=1e-6)
    options = qpucm.QPOptions(ucm_form="soc")
    qp = qpucm.QPController(robot, sc.tool, incision, sc.path, gains, options=options, dt=0.01)
    paper = qpucm.PaperController(robot, sc.tool, incision, sc.path, gains, safety=safety)
    step: qpucm.StepRecord = paper.step(drive.q)
    state: qpucm.State = qp.state(drive.q, pose)
    tasks: list[qpucm.Task] = qp.tasks()
    constraints: list[qpucm.Constraint] = [
        *qp.constraints(),
        qpucm.RCMEquality(incision, 1.0),
        qpucm.UCMPolyhedral(incision),
        qpucm.UCMDamper(incision, influence=0.3e-3),
        qpucm.UCMCone(incision),
        qpucm.UCMPort(incision),
        qpucm.Canal(np.zeros((2, 3)), np.array([1e-3, 1e-3])),
        qpucm.DirectionCone(incision, 0.3),
        qpucm.KernelConstraint("floor", "ineq", 1, _floor_rows, _floor_margin, [0.0, 1e-6]),
    ]
    assert robot.limits is not None  # the ideal robot has none: typed as optional
    strokes = qpucm.JointStrokes(robot.limits)
    bounds: qpucm.Bounds = strokes.rows(state)
    print(qpucm.build_qp(state, tasks, constraints), bounds, step.qdot)
    arm: qpucm.PinocchioRobot = qpucm.PinocchioRobot("ur5", "tool0")
    print(arm.nv, qpucm.__version__)
    return qpucm.solve(state, tasks, constraints, 0.01, solver="daqp")


def errors() -> tuple[type[qpucm.QpucmError], ...]:
    return (qpucm.ConfigError, qpucm.GeometryError, qpucm.SolverError)


def several_instruments() -> dict[str, float | None]:
    ms: qpucm.MultiScenario = qpucm.load_multi_scenario("endonasal-2", ["max_time_s=0.5"])
    rec: qpucm.MultiRunRecord = qpucm.run_instruments(ms, "coupled")
    pair = qpucm.ToolClearance(0, 1, 0.5e-3, 5.0, "left~right")
    sphere = qpucm.ObstacleClearance(ms.obstacles[0]) if ms.obstacles else None
    print(pair.name, sphere)
    return {name: c["min"] for name, c in rec.clearance_mm().items()}
