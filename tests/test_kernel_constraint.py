"""Plug-in constraints (issue 25 item 2b): a constraint written as two numba functions, which
the compiled step calls from its kernels through a C entry point and every other controller
calls from Python (:class:`qpucm.KernelConstraint`).

The example is a floor under the tool tip (``tip_z >= z0``), written once as numba
functions here and once, independently, as the Python ``test_margins.Floor``:

* its rows are the finite difference of its margin under rigid twists (the interface hands
  the functions the right pose, Jacobian and period);
* on the compiled step it gives the commands of the reference step with the Python floor,
  to 1e-9 relative (the two implementations sum in other orders: 2.5e-13 seen), and holds
  at every recorded pose while it binds;
* mixed with a plain-Python constraint and run by another solver on the Panda (RCM: the
  equalities and the inequalities of the extra block in their own slices), the compiled
  step gives the reference step's commands;
* rows that turn non-finite, a margin that turns NaN and a breach stop the run with the
  constraint's name, in both engines.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from test_margins import FLOOR_BLOCKING_M, Floor

import qpucm
from qpucm.constraints.kernel import KernelConstraint
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose, look_rotation
from qpucm.geometry.tools import StraightTool
from qpucm.scenarios.runner import run_prepared
from qpucm.tasks.state import State

CUSHION_M = 1e-6


@numba.njit  # a function the rows call is a numba function too
def floor_height(R, p, params):
    """The tip's height above the plane z = params[0] (m); params[2:5]: the tip in R_e."""
    return R[2, 0] * params[2] + R[2, 1] * params[3] + R[2, 2] * params[4] + p[2] - params[0]


def floor_rows(R, p, J, q, dt, params, M, v):
    """``h + dt dh/dt >= cushion`` in mm: ``-1e3 dt (dh/dxi) J x <= 1e3 (h - cushion)``;
    dh/dxi = (a, tip x a) with a = R' e_z (the body twist (v, omega) in R_e)."""
    t0, t1, t2 = params[2], params[3], params[4]
    a0, a1, a2 = R[2, 0], R[2, 1], R[2, 2]
    row = (a0, a1, a2, t1 * a2 - t2 * a1, t2 * a0 - t0 * a2, t0 * a1 - t1 * a0)
    for j in range(J.shape[1]):
        s = 0.0
        for i in range(6):
            s += row[i] * J[i, j]
        M[0, j] = -1e3 * dt * s
    h = floor_height(R, p, params)
    bad = params[5] != 0.0 and p[2] < params[5]  # a fault planted below a depth
    v[0] = math.nan if bad else 1e3 * (h - params[1])


def floor_margin(R, p, q, params):
    if params[6] != 0.0 and p[2] < params[6]:
        return math.nan
    return floor_height(R, p, params)


def kernel_floor(z: float, tip, cushion: float = CUSHION_M, nan_rows_below: float = 0.0,
                 nan_margin_below: float = 0.0) -> KernelConstraint:  # fmt: skip
    params = [z, cushion, *tip, nan_rows_below, nan_margin_below]
    return KernelConstraint("floor", "ineq", 1, floor_rows, floor_margin, params, "tip height")


def _run(name, overrides, constraints, solver=None):
    sc = qpucm.load_scenario(name, overrides)
    ctrl, drive = qpucm.prepare(sc, "qp", solver, constraints=constraints)
    steps = []
    step = ctrl.step

    def recorded(q, pose=None):
        rec = step(q, pose)
        steps.append(rec)
        return rec

    ctrl.step = recorded
    return ctrl, steps, run_prepared(sc, ctrl, drive)


def test_its_rows_are_the_finite_difference_of_its_margin():
    tool = StraightTool(0.05)
    c = kernel_floor(-0.02, tool.tip)
    rng = np.random.default_rng(7)
    dt, h = 0.01, 1e-7
    for _ in range(20):
        R = look_rotation(rng.normal(size=3))
        pose = Pose(R, rng.normal(scale=0.01, size=3))
        st = State.single(tool, np.zeros(6), pose, np.eye(6), dt)
        rows = c.rows(st)
        for j in range(6):
            xi = np.zeros(6)
            xi[j] = 1.0
            up = c.margin(State.single(tool, np.zeros(6), pose.moved(xi, h), np.eye(6), dt))
            dn = c.margin(State.single(tool, np.zeros(6), pose.moved(xi, -h), np.eye(6), dt))
            rate = (up.margin - dn.margin) / (2 * h)  # m/s per unit twist
            assert rows.M[0, j] == pytest.approx(-1e3 * dt * rate, rel=1e-6, abs=1e-12)
        m = c.margin(st).margin
        assert rows.v[0] == pytest.approx(1e3 * (m - CUSHION_M), rel=1e-12, abs=1e-12)


@pytest.fixture(scope="module")
def floor_runs():
    over = ["max_time_s=8"]
    sc = qpucm.load_scenario("ucm-word-6.3")
    tip = sc.tool.tip
    python_floor = Floor([0.0, 0.0, FLOOR_BLOCKING_M], [0.0, 0.0, 1.0])
    ref = _run("ucm-word-6.3", [*over, "qp.engine=reference"], [python_floor])
    got = _run("ucm-word-6.3", [*over, "qp.engine=compiled"], [kernel_floor(FLOOR_BLOCKING_M, tip)])
    return ref, got


def test_the_compiled_step_runs_it_with_the_reference_commands(floor_runs):
    (_, ref_steps, _), (ctrl, steps, _) = floor_runs
    assert ctrl.engine == "compiled"
    ref = np.array([s.qdot for s in ref_steps])
    got = np.array([s.qdot for s in steps])
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_it_holds_at_every_recorded_pose_and_binds(floor_runs):
    _, (ctrl, steps, record) = floor_runs
    R, p = record.pose[:, :3, :3], record.pose[:, :3, 3]
    height = (R @ ctrl.tool.tip + p)[:, 2] - FLOOR_BLOCKING_M  # afresh, from the poses
    assert -1e-9 <= height.min() <= 1e-5
    np.testing.assert_allclose(record.margin_series("floor"), height, rtol=0, atol=1e-12)
    assert all(
        s.margins["floor"] == pytest.approx(h, abs=1e-12)
        for s, h in zip(steps, height, strict=False)
    )


def test_mixed_with_a_python_constraint_on_the_panda_with_another_solver():
    """RCM (equality rows) with two inequality blocks after them, one the kernels', one
    Python's; OSQP solves: the compiled step's commands are the reference step's."""
    sc = qpucm.load_scenario("rcm-helix-6.2")
    tip = sc.tool.tip
    z0 = float(sc.incision.centre[2]) - 0.2  # far below: inactive, still in the QP

    def cons():
        return [kernel_floor(z0, tip), Floor([0.0, 0.0, z0 - 0.01], [0.0, 0.0, 1.0])]

    over = ["max_time_s=1.5"]
    ctrl, steps, _ = _run("rcm-helix-6.2", [*over, "qp.engine=compiled"], cons(), "osqp")
    assert ctrl.engine == "compiled"
    _, ref_steps, _ = _run("rcm-helix-6.2", [*over, "qp.engine=reference"], cons(), "osqp")
    assert not steps[-1].stop, steps[-1].reason
    ref, got = np.array([s.qdot for s in ref_steps]), np.array([s.qdot for s in steps])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    assert set(steps[-1].margins) >= {"rcm", "floor", "floor#2"}


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize(
    ("fault", "said"),
    [("rows", "v holds nan at row 0"), ("margin", "margin(state) returned margin nan")],
)
def test_a_fault_stops_the_run_naming_it(engine, fault, said):
    sc = qpucm.load_scenario("ucm-word-6.3")
    tip = sc.tool.tip
    start_z = float(qpucm.prepare(sc)[1].q[2])  # the ideal robot's q holds the pose
    depth = start_z - 2e-3  # 2 mm into the run
    c = (
        kernel_floor(-1.0, tip, nan_rows_below=depth)
        if fault == "rows"
        else kernel_floor(-1.0, tip, nan_margin_below=depth)
    )
    _, steps, _ = _run("ucm-word-6.3", ["max_time_s=8", f"qp.engine={engine}"], [c])
    last = steps[-1]
    assert last.stop and "floor" in last.reason and said in last.reason, last.reason
    assert not last.qdot.any()


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_breach_of_its_margin_stops_the_run(engine):
    """Rows 1 mm looser than the margin: the QP lets the tip below the plane, the monitor
    sees the breach at the reached pose and stops the robot."""
    sc = qpucm.load_scenario("ucm-word-6.3")
    c = kernel_floor(FLOOR_BLOCKING_M, sc.tool.tip, cushion=-1e-3)
    _, steps, _ = _run("ucm-word-6.3", ["max_time_s=8", f"qp.engine={engine}"], [c])
    last = steps[-1]
    assert last.stop and "FLOOR breached: tip height" in last.reason, last.reason
    assert last.margins["floor"] < 0.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "Eq"}, "KernelConstraint.kind"),
        ({"n_rows": 0}, "KernelConstraint.n_rows"),
        ({"params": [math.nan]}, "KernelConstraint.params"),
        ({"unit": "mm"}, "KernelConstraint.unit"),
        ({"name": ""}, "KernelConstraint.name"),
    ],
)
def test_bad_construction_names_the_argument(kwargs, field):
    args = {"name": "floor", "kind": "ineq", "n_rows": 1, "rows": floor_rows,
            "margin": floor_margin, "params": [0.0] * 7, **kwargs}  # fmt: skip
    with pytest.raises(ConfigError, match=field):
        KernelConstraint(**args)


def test_the_benchs_two_half_spaces_are_one_constraint():
    """``qpucm bench``'s user constraint in its two forms: the same rows and margins, and
    rows that are the finite difference of the margin (so the bench times real rows)."""
    from qpucm.report.bench_constraints import TimedHalfSpace, kernel_half_space

    tool = StraightTool(0.05)
    python, kernel = TimedHalfSpace(-0.2, tool.tip), kernel_half_space(-0.2, tool.tip)
    rng = np.random.default_rng(3)
    dt, h = 0.01, 1e-7
    for _ in range(10):
        pose = Pose(look_rotation(rng.normal(size=3)), rng.normal(scale=0.01, size=3))
        J = rng.normal(size=(6, 6))
        st = State.single(tool, np.zeros(6), pose, J, dt)
        a, b = python.rows(st), kernel.rows(st)
        np.testing.assert_allclose(a.M, b.M, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.v, b.v, rtol=1e-12, atol=1e-15)
        assert python.margin(st).margin == pytest.approx(kernel.margin(st).margin, abs=1e-15)
        for j in range(6):
            xi = J[:, j]
            up = python.margin(State.single(tool, np.zeros(6), pose.moved(xi, h), J, dt))
            dn = python.margin(State.single(tool, np.zeros(6), pose.moved(xi, -h), J, dt))
            rate = (up.margin - dn.margin) / (2 * h)
            assert a.M[0, j] == pytest.approx(-1e3 * dt * rate, rel=1e-6, abs=1e-12)
    assert python.calls == 10 and python.own_s > 0.0
