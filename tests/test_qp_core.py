"""The open QP core: the state, the pure builder, the one-call solve, and a constraint
written outside qpucm plugged into the controller (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.constraints import RCMEquality, UCMPolyhedral
from qpucm.constraints.base import Margin, Rows
from qpucm.controllers.paper import PaperController
from qpucm.controllers.qp import QPController
from qpucm.exceptions import SolverError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose
from qpucm.qp import build_qp, solve
from qpucm.robots import IdealRobot
from qpucm.scenarios import load_scenario, prepare
from qpucm.scenarios.runner import run_prepared
from qpucm.scenes import pose_through_hole
from qpucm.tasks.geometry import point_velocity_matrix
from qpucm.tasks.objectives import Regularisation
from qpucm.tasks.state import State


class TipTowards:
    """A task written outside qpucm: the tip's velocity in R_e towards ``v`` (mm/s)."""

    name = "tip"
    weight = 1.0
    priority = 1

    def __init__(self, v_mm_s: np.ndarray) -> None:
        self.v = v_mm_s

    def jacobian(self, state: State) -> np.ndarray:
        return 1e3 * point_velocity_matrix(state.main.tool.tip) @ state.main.J

    def target(self, state: State) -> np.ndarray:
        return self.v

    def error(self, state: State) -> np.ndarray:
        return np.zeros(3)


class TipFloor:
    """A constraint written outside qpucm: the tool tip stays above the plane z = z_floor
    (world, m): an organ below the path. Rows in mm over the step, like qpucm's own."""

    name = "tip-floor"

    def __init__(self, z_floor: float) -> None:
        self.z_floor = z_floor

    def _tip_z(self, state: State) -> tuple[float, np.ndarray]:
        inst = state.main
        R = inst.pose.R
        z = float((inst.pose.p + R @ inst.tool.tip)[2])
        rate = (R @ point_velocity_matrix(inst.tool.tip))[2] @ inst.J  # dz/dt per unit qdot
        return z, rate

    def rows(self, state: State) -> Rows:
        z, rate = self._tip_z(state)
        # z + dt rate x >= z_floor  <=>  -dt rate x <= z - z_floor
        return Rows("ineq", -1e3 * state.dt * rate[None, :], np.array([1e3 * (z - self.z_floor)]))

    def margin(self, state: State) -> Margin:
        z, _ = self._tip_z(state)
        return Margin(self.name, "tip z", z, self.z_floor, z - self.z_floor, "m", "z_floor")


@pytest.fixture()
def state(tools) -> State:
    incision = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3, 1.5e-3)
    tool = tools["straight"]
    pose = pose_through_hole(tool, 0.03, np.array([0.0, 0.0, 0.0]), incision)
    st = State.single(tool, np.zeros(6), pose, np.eye(6), 0.01)
    st.incision = incision  # type: ignore[attr-defined]  # for the tests below
    return st


def test_build_qp_is_pure_inspectable_and_printable(state):
    inc = state.incision
    tasks = [TipTowards(np.array([1.0, 0.0, 0.0])), Regularisation(0.05, 1e-4, 1e-9)]
    cons = [UCMPolyhedral(inc, 16), RCMEquality(inc, 1.0)]
    a = build_qp(state, tasks, cons)
    b = build_qp(state, tasks, cons)
    np.testing.assert_array_equal(a.problem.P, b.problem.P)
    assert a.problem.n_in == 16 and a.problem.n_eq == 2 and a.nx == 6
    text = str(a)
    assert "ucm-polyhedral: 16 ineq rows" in text and "rcm: 2 eq rows" in text


def test_solve_is_one_call_and_its_rows_hold(state):
    inc = state.incision
    tasks = [TipTowards(np.array([5.0, 0.0, 0.0])), Regularisation(0.05, 1e-4, 1e-9)]
    x = solve(state, tasks, [RCMEquality(inc, 1.0)], dt=0.01)
    build = build_qp(state, tasks, [RCMEquality(inc, 1.0)])
    assert build.problem.residual(x) < 1e-9
    tip_v = 1e3 * point_velocity_matrix(state.main.tool.tip) @ x
    assert tip_v[0] > 1.0  # it moves the tip the way the task asks


def test_solve_raises_a_solver_error_on_an_infeasible_problem(state):
    inc = state.incision
    a = Rows("ineq", np.eye(6)[:1], np.array([-1.0]), name="x0 <= -1")
    b = Rows("ineq", -np.eye(6)[:1], np.array([-1.0]), name="x0 >= 1")

    class Fixed:
        def __init__(self, rows):
            self.name = rows.name
            self._rows = rows

        def rows(self, state):
            return self._rows

        def margin(self, state):  # pragma: no cover - not graded here
            return Margin(self.name, "x", 0.0, 0.0, 0.0)

    with pytest.raises(SolverError) as err:
        solve(state, [Regularisation(0.05, 1e-4, 1e-9)], [Fixed(a), Fixed(b), RCMEquality(inc, 1)])
    assert err.value.problem is not None  # the QPBuild, for debugging


def test_a_users_constraint_plugs_into_the_controller_and_holds():
    """The word lies in the plane z = -13 mm; a floor 2 um above it keeps the tip off it.
    The constraint is active (the tip rides it), and its true margin never goes negative."""
    sc = load_scenario("ucm-word-6.3", ["controller=qp", "max_time_s=9"])
    ctrl, drive = prepare(sc)
    assert isinstance(ctrl, QPController)
    z_floor = -13e-3 + 2e-6
    floor = TipFloor(z_floor)
    user = QPController(
        ctrl.robot, sc.tool, sc.incision, sc.path, sc.gains, "inside", ctrl.options, sc.dt,
        constraints=[floor],
    )  # fmt: skip
    rec = run_prepared(sc, user, drive)
    tip_z = rec.tip_world_m[rec.inside, 2]
    assert np.all(tip_z >= z_floor - 1e-9), tip_z.min() - z_floor
    assert tip_z.min() - z_floor < 1e-7  # active: the floor is what stops it
    assert rec.metrics()["breaches"]["total"] == 0


def test_the_monitor_grades_a_users_constraint_for_the_paper_controller_too():
    sc = load_scenario("ucm-word-6.3", ["max_time_s=9"])
    ctrl, drive = prepare(sc, "paper")
    paper = PaperController(
        ctrl.robot,
        sc.tool,
        sc.incision,
        sc.path,
        sc.gains,
        "inside",
        constraints=[TipFloor(-12.99e-3)],
    )
    rec = run_prepared(sc, paper, drive)
    m = rec.metrics()["breaches"]
    assert m["by_constraint"].get("tip-floor", 0) > 0  # the paper knows no floor: it is counted
    assert rec.completed or "breached" not in rec.reason  # and not stopped for it


def test_state_widen_places_an_instruments_columns(tools):
    tool = tools["straight"]
    pose = Pose(np.eye(3), np.zeros(3))
    st = State.single(tool, np.zeros(6), pose, np.eye(6), 0.01)
    M = np.ones((2, 6))
    assert st.widen(M) is M  # one instrument: x = qdot
    robot = IdealRobot()
    assert st.main.J.shape == (6, robot.nv)
