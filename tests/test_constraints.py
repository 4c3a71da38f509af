"""Every built-in constraint and objective task on the State protocol: rows at a known state,
a violation, and the sign of every row against a finite difference of what it bounds."""

from __future__ import annotations

import numpy as np
import pytest
from test_tasks import H, twists

from qpucm.constraints import (
    AlignmentEquality,
    JointStrokes,
    RCMEquality,
    UCMCone,
    UCMDamper,
    UCMPolyhedral,
)
from qpucm.constraints.base import Bounds
from qpucm.geometry.paths import LinePath
from qpucm.geometry.se3 import Pose
from qpucm.robots.base import JointLimits
from qpucm.scenes import pose_through_hole
from qpucm.tasks.objectives import (
    ApproachObjective,
    PathFollowingObjective,
    PivotPenalty,
    Regularisation,
)
from qpucm.tasks.path_following import PathFollowingTask
from qpucm.tasks.state import State

DT = 0.01
CASES = [("straight", 0.030), ("arc", 0.047), ("spline", 0.050)]


def _state(tool, pose: Pose, dt: float = DT) -> State:
    return State.single(tool, np.zeros(6), pose, np.eye(6), dt)


def _pose(tool, s: float, lateral: float, incision) -> Pose:
    off = np.cross(tool.tangent(s), [0.3, 0.1, 0.7])
    return pose_through_hole(tool, s, off * lateral / np.linalg.norm(off), incision)


def _rate(fun, pose: Pose, xi: np.ndarray) -> np.ndarray:
    return (fun(pose.moved(xi, H)) - fun(pose.moved(xi, -H))) / (2 * H)


# -- lateral rows: their M x is the finite-difference change of what they bound ----------------


@pytest.mark.parametrize("name,s", CASES)
def test_rcm_rows_predict_the_in_plane_lateral_vector(tools, incision, name, s):
    """``M x = 1e3 dt B dd/dt`` (basis held fixed) and ``v = -1e3 lambda dt B d``."""
    tool = tools[name]
    pose = _pose(tool, s, 0.4e-3, incision)
    st = _state(tool, pose)
    rows = RCMEquality(incision, 2.0).rows(st)
    snap = st.snapshot(incision)
    B = snap.plane_basis
    np.testing.assert_allclose(rows.v, -1e3 * 2.0 * DT * (B @ snap.d))
    for xi in twists(4):
        num = _rate(lambda p: _state(tool, p).snapshot(incision).d, pose, xi)
        np.testing.assert_allclose(rows.M @ xi, 1e3 * DT * (B @ num), atol=1e-9)


@pytest.mark.parametrize("name,s", CASES)
def test_polyhedral_rows_bound_the_facet_projections(tools, incision, name, s):
    tool = tools[name]
    pose = _pose(tool, s, 1.0e-3, incision)
    st = _state(tool, pose)
    c = UCMPolyhedral(incision, 8)
    rows = c.rows(st)
    snap = st.snapshot(incision)
    p = snap.plane_basis @ snap.d
    np.testing.assert_allclose(rows.v, 1e3 * (c.rho - c.normals @ p))  # the slack of each facet
    for xi in twists(5):
        num = _rate(lambda q: _state(tool, q).snapshot(incision).d, pose, xi)
        np.testing.assert_allclose(
            rows.M @ xi, 1e3 * DT * (c.normals @ (snap.plane_basis @ num)), atol=1e-9
        )


@pytest.mark.parametrize("name,s", CASES)
def test_damper_row_bounds_the_rate_of_the_lateral_distance(tools, incision, name, s):
    tool = tools[name]
    pose = _pose(tool, s, 1.2e-3, incision)  # past the influence distance d_min = 1 mm
    st = _state(tool, pose)
    rows = UCMDamper(incision, incision.d_min, xi=0.5).rows(st)
    assert rows.norm_shift and rows.v[0] == pytest.approx(1e3 * 0.5 * (1.25e-3 - 1.2e-3))
    for xi in twists(6):
        num = _rate(lambda q: np.array([_state(tool, q).snapshot(incision).lateral]), pose, xi)
        assert rows.M[0] @ xi == pytest.approx(1e3 * DT * num[0], rel=1e-5, abs=1e-10)


def test_damper_is_an_always_true_row_inside_its_influence(tools, incision):
    tool = tools["arc"]
    rows = UCMDamper(incision, incision.d_min).rows(
        _state(tool, _pose(tool, 0.047, 0.3e-3, incision))
    )
    assert np.all(rows.M == 0.0) and rows.v[0] > 0


def test_cone_form_is_the_exact_disc(tools, incision):
    tool = tools["straight"]
    st = _state(tool, _pose(tool, 0.03, 0.9e-3, incision))
    rows = UCMCone(incision, margin=0.1e-3).rows(st)
    assert rows.kind == "cone" and rows.radius == pytest.approx(1e3 * (1.25e-3 - 0.1e-3))
    assert np.linalg.norm(rows.v) == pytest.approx(0.9, rel=1e-9)  # mm


@pytest.mark.parametrize("lateral_mm,breached", [(1.0, False), (1.3, True)])
@pytest.mark.parametrize("form", [UCMPolyhedral, UCMDamper, UCMCone])
def test_ucm_violation_is_a_negative_margin(tools, incision, form, lateral_mm, breached):
    tool = tools["arc"]
    st = _state(tool, _pose(tool, 0.047, lateral_mm * 1e-3, incision))
    c = form(incision, incision.d_min) if form is UCMDamper else form(incision)
    assert (c.margin(st).margin < 0) == breached


def test_alignment_rows_decay_the_misalignment(tools, incision):
    """Outside: rows on e_rcm orthogonal to the chord, ``v = -1e3 lambda dt B e``; their rate
    matches a finite difference of e_rcm."""
    from qpucm.tasks.alignment import AlignmentTask

    tool = tools["straight"]
    pose = Pose(np.eye(3), incision.centre - np.array([0.002, 0.06, -0.004]))
    st = _state(tool, pose)
    c = AlignmentEquality(incision, 1.5)
    rows = c.rows(st)
    task = AlignmentTask()
    for xi in twists(7):
        num = _rate(lambda p: task.error(_state(tool, p).snapshot(incision)), pose, xi)
        snap = st.snapshot(incision)
        chord = snap.closest.point / np.linalg.norm(snap.closest.point)
        from qpucm.geometry.se3 import orthogonal_basis

        B = orthogonal_basis(chord)
        np.testing.assert_allclose(rows.M @ xi, 1e3 * DT * (B @ num), atol=1e-8)
    assert c.margin(st).margin == np.inf  # a task of the outside phase, not a safety bound


def test_stroke_bounds_stop_at_the_stroke_and_the_speed():
    lim = JointLimits(np.zeros(2), np.ones(2), np.full(2, 0.5))
    strokes = JointStrokes(lim, "m", stroke_margin=0.01)
    st = State.single(None, np.array([0.995, 0.5]), Pose(np.eye(3), np.zeros(3)), np.eye(6), 0.1, 2)  # type: ignore[arg-type]
    b = strokes.rows(st)
    assert isinstance(b, Bounds)
    # joint 0 is past q_max - margin: the bound brings it back within the step
    assert b.ub[0] == pytest.approx((0.99 - 0.995) / 0.1) and b.lb[0] == pytest.approx(-0.5)
    assert b.ub[1] == pytest.approx(0.5) and b.lb[1] == pytest.approx(-0.5)
    assert strokes.margin(st).margin > 0
    st2 = State.single(
        None, np.array([1.001, 0.5]), Pose(np.eye(3), np.zeros(3)), np.eye(6), 0.1, 2
    )  # type: ignore[arg-type]
    assert strokes.margin(st2).margin == pytest.approx(-0.001)


# -- objective tasks: their jacobians are finite-difference rates ----------------------------


@pytest.mark.parametrize("name,s", CASES)
def test_path_following_task_is_the_tip_velocity_towards_the_law(tools, incision, name, s):
    tool = tools[name]
    pose = _pose(tool, s, 0.5e-3, incision)
    st = _state(tool, pose)
    path = LinePath(pose.act(tool.tip), [1.0, 0.0, 0.0], 0.01)
    task = PathFollowingObjective(PathFollowingTask(path, 2e-3, -3.0), incision)
    A = task.jacobian(st)
    b = task.target(st)
    assert np.linalg.norm(b) == pytest.approx(2.0, rel=1e-6)  # on the path: v_tis, mm/s
    for xi in twists(8):
        tip = _rate(lambda p: p.R.T @ (p.act(tool.tip) - pose.act(tool.tip)), pose, xi)
        np.testing.assert_allclose(A @ xi, 1e3 * tip, atol=1e-8)


def test_approach_task_points_the_tip_at_the_incision(tools, incision):
    tool = tools["straight"]
    pose = Pose(np.eye(3), incision.centre - np.array([0.0, 0.051, 0.0]))  # tip 1 mm short
    st = _state(tool, pose)
    task = ApproachObjective(incision, gamma=2.0)
    e = task.error(st)
    np.testing.assert_allclose(e, [0.0, 1e-3, 0.0], atol=1e-12)
    np.testing.assert_allclose(task.target(st), -1e3 * 2.0 * e)
    for xi in twists(9):
        # the world vector O_r - O_t in the R_e of now (the task's error, frame held fixed)
        num = _rate(lambda p: pose.R.T @ (incision.centre - p.act(tool.tip)), pose, xi)
        np.testing.assert_allclose(task.jacobian(st) @ xi, 1e3 * num, atol=1e-8)


def test_regularisation_hessian_is_its_rows_squared(tools):
    tool = tools["arc"]
    st = State.single(
        tool, np.zeros(6), Pose(np.eye(3), np.zeros(3)), np.diag([1, 2, 3, 4, 5, 6.0]), DT
    )
    reg = Regularisation(tool.length, 1e-4, 1e-9)
    A = reg.jacobian(st)
    P, c = reg.hessian(st)
    np.testing.assert_allclose(P, A.T @ A, rtol=1e-12)
    assert not np.any(c) and not np.any(reg.target(st))


def test_pivot_penalty_prices_the_lateral_velocity_at_the_incision(tools, incision):
    tool = tools["straight"]
    pose = _pose(tool, 0.03, 0.5e-3, incision)
    st = _state(tool, pose)
    task = PivotPenalty(incision, 0.5)
    snap = st.snapshot(incision)
    for xi in twists(10):
        num = _rate(lambda p: _state(tool, p).snapshot(incision).d, pose, xi)
        np.testing.assert_allclose(
            task.jacobian(st) @ xi, 1e3 * (snap.plane_basis @ num), atol=1e-8
        )


def test_rows_read_as_lower_a_upper(tools, incision):
    tool = tools["arc"]
    st = _state(tool, _pose(tool, 0.047, 0.8e-3, incision))
    eq = RCMEquality(incision, 1.0).rows(st)
    np.testing.assert_array_equal(eq.lower, eq.upper)
    ineq = UCMPolyhedral(incision).rows(st)
    assert np.all(np.isneginf(ineq.lower)) and ineq.A is ineq.M
    with pytest.raises(ValueError, match="cone"):
        _ = UCMCone(incision).rows(st).lower
