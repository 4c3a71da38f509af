"""The constraints of issue 11 item 6 on the State protocol: a second wall (UCMPort), a canal,
a cone of directions, and their scenario specs.

For each: rows at a known state, a violation, the rows' ``M x`` against a central finite
difference of the constrained quantity under rigid twists (straight, arc and spline tools),
and a closed loop on the ideal robot (``min ||x - x_des||^2`` under the rows alone, with
x_des pushing through the bound) whose true margin never goes below -1e-6 (m or rad) in 500
steps while it does come within 1e-3 of the bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from test_tasks import fd, twists

from qpucm.constraints.canal import Canal, centreline_tangents
from qpucm.constraints.cone import MRAD, DirectionCone
from qpucm.constraints.lateral import predicted_mismatch
from qpucm.constraints.port import UCMPort
from qpucm.constraints.ucm import UCMPolyhedral
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose, look_rotation, so3_exp
from qpucm.kernels import direction_cone as kcone
from qpucm.kernels import geometry as kg
from qpucm.scenarios import load_scenario, run_scenario
from qpucm.scenarios.extra_constraints import make_extra_constraint
from qpucm.scenarios.paths_spec import path_from_spec as build_path
from qpucm.scenarios.runner import extra_constraints, start_poses
from qpucm.scenes import pose_through_hole
from qpucm.solvers import QPProblem, make_solver
from qpucm.tasks.geometry import point_velocity_matrix
from qpucm.tasks.state import State
from qpucm.units import MM_PER_M as MM

DT = 0.01
CASES = [("straight", 0.030), ("arc", 0.047), ("arc", 0.052), ("spline", 0.050)]
DOWN = np.array([0.0, 0.0, -1.0])


def state(tool, pose: Pose, dt: float = DT) -> State:
    """The ideal robot: x is the body twist (J = I6)."""
    return State.single(tool, np.zeros(6), pose, np.eye(6), dt)


def offset_pose(tool, s: float, lateral: float, incision: Incision, seed=(0.3, 0.1, 0.7)):
    """A pose where the incision centre is ``lateral`` m off the tool at arc length s."""
    off = np.cross(tool.tangent(s), seed)
    return pose_through_hole(tool, s, off * lateral / np.linalg.norm(off), incision)


def down_pose(tool, depth: float) -> Pose:
    """A straight tool along -z whose tip is ``depth`` m below the origin."""
    R = look_rotation(DOWN)
    return Pose(R, np.array([0.0, 0.0, -depth]) - R @ tool.tip)


def port(centre_z: float, d_max: float, name: str, facets: int = 16) -> UCMPort:
    return UCMPort.at(np.array([0.0, 0.0, centre_z]), DOWN, d_max, name, facets)


# --------------------------------------------------------------------------------------------
# UCMPort


def test_port_rows_equal_the_polyhedral_ucm_at_the_same_incision(tools, incision):
    tool = tools["arc"]
    pose = offset_pose(tool, 0.047, 0.8e-3, incision)
    wall = UCMPort(incision, "skin")
    rows = wall.rows(state(tool, pose))
    ref = UCMPolyhedral(incision).rows(state(tool, pose))
    np.testing.assert_array_equal(rows.M, ref.M)
    np.testing.assert_array_equal(rows.v, ref.v)
    assert rows.kind == "ineq" and rows.name == "skin" and rows.M.shape == (16, 6)


def test_port_rows_at_the_centre(tools):
    """Tool along -z through the centre: v = rho in mm; a body translation of 1 mm/s along
    R_e x moves d by -1 mm/s, so the row of the facet along B's first axis is -Te mm."""
    tool = tools["straight"]
    pose = down_pose(tool, 0.013)
    wall = port(0.0, 1.25e-3, "skin")
    rows = wall.rows(state(tool, pose))
    np.testing.assert_allclose(rows.v, 1.25 * math.cos(math.pi / 16), rtol=1e-12)
    x = np.array([1e-3, 0, 0, 0, 0, 0])
    B = state(tool, pose).snapshot(wall.incision).plane_basis
    np.testing.assert_allclose(rows.M @ x, -MM * DT * 1e-3 * (wall.normals @ (B @ [1, 0, 0])))
    m = wall.margin(state(tool, pose))
    assert (m.constraint, m.quantity, m.bound_name) == ("skin", "lateral", "d_max")
    assert m.margin == pytest.approx(1.25e-3, abs=1e-15)


def test_port_violation_has_a_negative_margin_and_infeasible_zero_step(tools, incision):
    tool = tools["straight"]
    pose = offset_pose(tool, 0.030, 1.4e-3, incision)
    wall = UCMPort(incision, "skin")
    m = wall.margin(state(tool, pose))
    assert m.margin == pytest.approx(-0.15e-3, abs=1e-12)
    assert "SKIN breached: lateral 1.4000 mm > d_max 1.2500 mm" in m.describe(3)
    assert wall.rows(state(tool, pose)).v.min() < 0.0  # x = 0 violates the rows


@pytest.mark.parametrize("name,s", CASES)
def test_port_rows_match_finite_difference(tools, incision, name, s):
    tool = tools[name]
    pose = offset_pose(tool, s, 0.9e-3, incision)
    wall = UCMPort(incision)
    st = state(tool, pose)
    rows, B = wall.rows(st), st.snapshot(incision).plane_basis
    for xi in twists(11):
        num = fd(
            lambda p: MM * DT * (wall.normals @ (B @ state(tool, p).snapshot(incision).d)), pose, xi
        )
        np.testing.assert_allclose(rows.M @ xi, num, atol=2e-7 * np.abs(num).max() + 1e-12)


@pytest.mark.parametrize("name,s", CASES)
def test_port_correction_gives_the_truth_after_the_step(tools, incision, name, s):
    """After the correction, ``v - M x`` is the true facet slack at the reached pose (mm),
    and the correction is second order: halving the step quarters it."""
    tool = tools[name]
    pose = offset_pose(tool, s, 0.9e-3, incision)
    wall = UCMPort(incision)
    st = state(tool, pose)
    xi = twists(12, 1)[0]
    after = state(tool, pose.moved(xi, DT))
    fixed = wall.corrected(wall.rows(st), st, xi, after)
    B = st.snapshot(incision).plane_basis
    truth = MM * (wall.rho - wall.normals @ (B @ after.snapshot(incision).d))
    np.testing.assert_allclose(fixed.v - fixed.M @ xi, truth, atol=1e-12)
    m1 = predicted_mismatch(st.snapshot(incision), after.snapshot(incision), xi, DT)[0]
    half = state(tool, pose.moved(xi, DT / 2)).snapshot(incision)
    m2 = predicted_mismatch(st.snapshot(incision), half, xi, DT / 2)[0]
    assert 3.0 < np.linalg.norm(m1) / np.linalg.norm(m2) < 5.0


def test_port_mismatch_is_second_order_under_a_roll(tools, incision):
    """A roll about the tool axis moves d in R_e; the rows predict it: no first-order error."""
    tool = tools["straight"]
    pose = offset_pose(tool, 0.030, 1.0e-3, incision)
    st = state(tool, pose)
    xi = np.array([0.0, 0.0, 0.0, 0.0, 0.2, 0.0])  # about R_e y, the tool axis
    after = state(tool, pose.moved(xi, DT)).snapshot(incision)
    m, _ = predicted_mismatch(st.snapshot(incision), after, xi, DT)
    assert np.linalg.norm(m) < 1e-5  # mm; Te omega |d| = 2e-3 mm would be first order


@pytest.mark.parametrize("name,s", CASES)
def test_the_main_ucm_and_a_port_correct_their_rows_with_one_formula(tools, incision, name, s):
    """Issue 25 item 1: the main incision's UCM rows and a port's take the same mismatch,
    second order under a roll about the tool's axis (rotating the truth back into the
    current R_e, the main UCM's formula before, erred by Te omega x d: 2e-3 mm here)."""
    tool = tools[name]
    pose = offset_pose(tool, s, 1.0e-3, incision)
    st = state(tool, pose)
    xi = np.array([0.0, 0.0, 0.0, 0.0, 0.2, 0.0])
    after = state(tool, pose.moved(xi, DT))
    main = UCMPolyhedral(incision).mismatch(st, xi, after)
    m, m_norm = predicted_mismatch(st.snapshot(incision), after.snapshot(incision), xi, DT)
    np.testing.assert_array_equal(main, [m[0], m[1], m_norm])
    wall = UCMPort(incision)
    fixed = wall.corrected(wall.rows(st), st, xi, after)
    via_main = UCMPolyhedral(incision).corrected(wall.rows(st), st, xi, after)
    np.testing.assert_array_equal(fixed.v, via_main.v)
    rotated_back = st.snapshot(incision).plane_basis @ (
        pose.R.T @ (after.snapshot(incision).pose.R @ after.snapshot(incision).d)
    )
    old = MM * (rotated_back - st.snapshot(incision).plane_d) - DT * MM * (
        st.snapshot(incision).plane_rate @ xi
    )
    print(f"\nFIGURE {name}: mismatch now {np.linalg.norm(m):.2e} mm, rotated back "
          f"{np.linalg.norm(old):.2e} mm")  # fmt: skip
    assert np.linalg.norm(m) < 1e-5 < 1e-4 < np.linalg.norm(old)


def test_port_precondition_names_the_wall(tools):
    tool = tools["straight"]
    membrane = port(-0.008, 1.5e-3, "membrane")
    assert membrane.precondition(state(tool, down_pose(tool, 0.013))) == ""
    why = membrane.precondition(state(tool, down_pose(tool, 0.005)))
    assert why.startswith("tool not through membrane") and "tip" in why


def test_port_rejects_bad_bounds(incision):
    with pytest.raises(ConfigError, match="facets"):
        UCMPort(incision, facets=2)
    with pytest.raises(ConfigError, match="margin"):
        UCMPort(incision, margin=2e-3)
    with pytest.raises(ConfigError, match="d_max"):
        UCMPort(Incision(np.zeros(3), DOWN))


# --------------------------------------------------------------------------------------------
# Canal


def arc_canal(tool, pose: Pose, s_values, radius: float, facets: int = 16) -> Canal:
    """A canal whose stations are the tool's own points at ``s_values`` at ``pose``."""
    centres = np.array([pose.act(tool.point(s)) for s in s_values])
    normals = np.array([pose.R @ tool.tangent(s) for s in s_values])
    return Canal(centres, np.full(len(s_values), radius), normals, facets=facets)


ARC_STATIONS = [0.046, 0.049, 0.052, 0.055]  # m of arc: all on the arc part (from 40 mm)


@pytest.fixture()
def arc_in_canal(tools, incision):
    tool = tools["arc"]
    pose = offset_pose(tool, 0.045, 0.0, incision)  # the arc part from s = 40 mm
    return tool, pose, arc_canal(tool, pose, ARC_STATIONS, 1.2e-3)


def test_canal_rows_stack_the_stations_and_start_at_their_centres(arc_in_canal):
    tool, pose, canal = arc_in_canal
    rows = canal.rows(state(tool, pose))
    assert rows.M.shape == (64, 6) and rows.kind == "ineq" and rows.name == "canal"
    np.testing.assert_allclose(rows.v, 1.2 * math.cos(math.pi / 16), atol=1e-9)
    m = canal.margin(state(tool, pose))
    assert m.margin == pytest.approx(1.2e-3, abs=1e-9) and m.quantity.startswith("lateral@station")
    assert canal.precondition(state(tool, pose)) == ""


def test_canal_violation_names_the_worst_station(arc_in_canal):
    tool, pose, canal = arc_in_canal
    # tilt the tool about the first station's centre: the deepest station is pushed out most
    c0 = canal.ports[0].incision.centre
    R = so3_exp(np.array([0.25, 0.0, 0.0]))
    moved = Pose(R @ pose.R, R @ (pose.p - c0) + c0)
    m = canal.margin(state(tool, moved))
    assert m.quantity == "lateral@station 3" and m.margin < 0.0
    assert m.margin == min(p.margin(state(tool, moved)).margin for p in canal.ports)


@pytest.mark.parametrize("name,s", CASES)
def test_canal_rows_match_finite_difference(tools, incision, name, s):
    tool = tools[name]
    pose = offset_pose(tool, s, 0.0, incision)
    stations = [max(0.005, s - 0.006), s - 0.002, min(tool.length - 0.001, s + 0.003)]
    canal = arc_canal(tool, pose, stations, 1.2e-3)
    # move off the centreline so every station has a lateral vector of its own
    pose = pose.moved(np.array([4e-4, 1e-4, -3e-4, 0.02, -0.01, 0.03]), 1.0)
    st = state(tool, pose)
    rows = canal.rows(st)

    def facets(p: Pose) -> np.ndarray:
        out = []
        for wall in canal.ports:
            B = st.snapshot(wall.incision).plane_basis  # held fixed, as the rows do
            out.append(MM * DT * (wall.normals @ (B @ state(tool, p).snapshot(wall.incision).d)))
        return np.concatenate(out)

    for xi in twists(13):
        num = fd(facets, pose, xi)
        np.testing.assert_allclose(rows.M @ xi, num, atol=2e-7 * np.abs(num).max() + 1e-12)


def test_canal_correction_is_per_station(arc_in_canal):
    tool, pose, canal = arc_in_canal
    st = state(tool, pose)
    xi = twists(14, 1)[0]
    after = state(tool, pose.moved(xi, DT))
    fixed = canal.corrected(canal.rows(st), st, xi, after)
    for k, wall in enumerate(canal.ports):
        own = wall.corrected(wall.rows(st), st, xi, after)
        np.testing.assert_allclose(fixed.v[16 * k : 16 * (k + 1)], own.v, atol=1e-15)


def test_canal_normals_from_a_bent_centreline_and_from_a_path():
    phi = np.linspace(0.0, 0.6, 5)
    pts = 0.016 * np.column_stack([np.sin(phi), np.zeros(5), np.cos(phi)])
    exact = np.column_stack([np.cos(phi), np.zeros(5), -np.sin(phi)])
    t = centreline_tangents(pts)
    assert np.degrees(np.arccos(np.clip((t * exact).sum(1), -1, 1))).max() < 8.0  # ends
    assert np.degrees(np.arccos(np.clip((t[1:-1] * exact[1:-1]).sum(1), -1, 1))).max() < 0.1
    line = build_path({"type": "line", "length_mm": 20, "direction": [0, 0, -1]}, "path")
    canal = Canal.along(line, np.array([0.002, 0.006, 0.010]), np.full(3, 1e-3))
    np.testing.assert_allclose(canal.ports[2].incision.centre, [0, 0, -0.010], atol=1e-12)
    np.testing.assert_allclose(canal.ports[1].incision.normal, DOWN, atol=1e-12)
    with pytest.raises(ConfigError, match="differ"):
        centreline_tangents(np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="radius"):
        Canal(pts, np.ones(4))


# --------------------------------------------------------------------------------------------
# DirectionCone


def tilted_pose(tool, depth: float, tilt: float) -> Pose:
    """A straight tool through the origin, tilted by ``tilt`` rad about world x from -z, tip
    ``depth`` m below the origin along its axis."""
    axis = so3_exp(np.array([tilt, 0.0, 0.0])) @ DOWN
    R = look_rotation(axis)
    return Pose(R, depth * axis - R @ tool.tip)


def test_cone_rows_and_margin_at_a_known_tilt(tools, incision):
    """Tilted by 3 deg about world x: B_n u has norm sin(3 deg); v = 1e3 (rho - N B_n u)."""
    tool = tools["straight"]
    alpha, tilt = math.radians(5.0), math.radians(3.0)
    cone = DirectionCone(incision, alpha)
    st = state(tool, tilted_pose(tool, 0.013, tilt))
    rows = cone.rows(st)
    p = cone.plane @ tool_axis(st.snapshot(incision))
    assert np.linalg.norm(p) == pytest.approx(math.sin(tilt), rel=1e-12)
    assert rows.M.shape == (16, 6) and rows.kind == "ineq"
    rho = math.sin(alpha) * math.cos(math.pi / 16)
    np.testing.assert_allclose(rows.v, MRAD * (rho - cone.normals @ p), rtol=1e-12)
    m = cone.margin(st)
    assert m.margin == pytest.approx(math.radians(2.0), abs=1e-12) and m.unit == "rad"
    # a rotation about world x by omega turns u in the plane by omega cos(tilt) along the
    # tilt's own direction: the facet facing it sees 1e3 Te omega cos(tilt)
    R = st.main.pose.R
    x = np.concatenate([np.zeros(3), R.T @ [0.1, 0.0, 0.0]])
    k = int(np.argmax(cone.normals @ p))
    expected = MRAD * DT * 0.1 * math.cos(tilt) * (cone.normals[k] @ p) / np.linalg.norm(p)
    assert (rows.M @ x)[k] == pytest.approx(expected, rel=1e-9)


def test_cone_violation(tools, incision):
    tool = tools["straight"]
    cone = DirectionCone(incision, math.radians(5.0), "port-cone")
    st = state(tool, tilted_pose(tool, 0.013, math.radians(7.0)))
    m = cone.margin(st)
    assert m.margin == pytest.approx(-math.radians(2.0), abs=1e-12)
    assert "PORT-CONE breached: axis angle 7.0000 deg > alpha 5.0000 deg" in m.describe(None)
    assert cone.rows(st).v.min() < 0.0
    assert cone.precondition(st) == ""
    backwards = state(tool, tilted_pose(tool, 0.013, math.pi))  # through O_r, pointing out
    assert cone.precondition(backwards) == "tool axis points out of the wall at port-cone"


def tool_axis(snap) -> np.ndarray:
    """The oracle of the axis: ``u = R t`` (world), the tangent at the closest point."""
    return snap.pose.R @ snap.closest.tangent


def axis_rate(cone: DirectionCone, tool, snap) -> np.ndarray:
    """(2, 6) the kernels' rate of ``B_n u`` per unit body twist at ``snap`` (what the rows
    and the corrections of every tool run)."""
    params = cone.params(np.zeros(kg.TOOL_SIZE), np.asarray(tool.tip, dtype=float))
    rate = np.empty((2, 6))
    assert kcone.axis_rate(np.ascontiguousarray(snap.pose.R), params, snap.array, rate)
    return rate


@pytest.mark.parametrize("name,s", CASES)
def test_cone_rows_match_finite_difference(tools, incision, name, s):
    tool = tools[name]
    pose = offset_pose(tool, s, 0.9e-3, incision)
    cone = DirectionCone(incision, math.radians(20.0))
    st = state(tool, pose)
    rows = cone.rows(st)
    rate = axis_rate(cone, tool, st.snapshot(incision))
    for xi in twists(15):
        num = fd(lambda p: cone.plane @ tool_axis(state(tool, p).snapshot(incision)), pose, xi)
        np.testing.assert_allclose(rate @ xi, num, atol=1e-8)
        np.testing.assert_allclose(rows.M @ xi, MRAD * DT * (cone.normals @ num), atol=1e-7)


def test_cone_curvature_term_matters_on_a_curved_tool(tools, incision):
    """Inserting the arc along its tangent turns the axis at the incision (the closest point
    slides along the arc): a rigid-rotation rate alone would see nothing, as the twist has
    no rotation."""
    tool = tools["arc"]
    pose = offset_pose(tool, 0.050, 0.5e-3, incision)
    cone = DirectionCone(incision, math.radians(20.0))
    snap = state(tool, pose).snapshot(incision)
    insert = np.concatenate([2e-3 * tool.tangent(0.050), np.zeros(3)])
    num = fd(lambda p: cone.plane @ tool_axis(state(tool, p).snapshot(incision)), pose, insert)
    assert np.linalg.norm(num) > 0.05  # rad/s, in the wall's plane
    np.testing.assert_allclose(axis_rate(cone, tool, snap) @ insert, num, atol=1e-8)


def test_cone_correction_gives_the_truth_after_the_step(tools, incision):
    tool = tools["arc"]
    pose = offset_pose(tool, 0.050, 0.5e-3, incision)
    cone = DirectionCone(incision, math.radians(30.0))
    st = state(tool, pose)
    xi = twists(16, 1)[0]
    after = state(tool, pose.moved(xi, DT))
    fixed = cone.corrected(cone.rows(st), st, xi, after)
    truth = MRAD * (cone.rho - cone.normals @ (cone.plane @ tool_axis(after.snapshot(incision))))
    np.testing.assert_allclose(fixed.v - fixed.M @ xi, truth, atol=1e-12)


def test_cone_rejects_bad_angles(incision):
    with pytest.raises(ConfigError, match="alpha"):
        DirectionCone(incision, math.radians(90.0))
    with pytest.raises(ConfigError, match="facets"):
        DirectionCone(incision, 0.1, facets=2)


# --------------------------------------------------------------------------------------------
# Closed loops on the ideal robot: min ||x - x_des||^2 under the rows alone


def run_loop(
    tool,
    pose: Pose,
    constraints: list,
    x_des: Callable[[Pose], np.ndarray],
    steps: int = 500,
    correct: bool = False,
) -> np.ndarray:
    """(steps, n) true margins at every reached pose; the QP is infeasible -> test fails."""
    solver = make_solver("daqp")
    margins = []
    for _ in range(steps):
        st = state(tool, pose)
        for c in constraints:
            assert c.precondition(st) == ""
        rows = [c.rows(st) for c in constraints]
        target = x_des(pose)
        x = _solve(solver, rows, target)
        if correct:
            after = state(tool, pose.moved(x, DT))
            rows = [c.corrected(r, st, x, after) for c, r in zip(constraints, rows, strict=True)]
            x = _solve(solver, rows, target)
        pose = pose.moved(x, DT)
        margins.append([c.margin(state(tool, pose)).margin for c in constraints])
    return np.array(margins)


#: The ideal robot's speed limits (as joint velocity bounds in the controller's QP): without
#: them a curved tool could hold its axis in the cone by sliding ever faster along its arc,
#: and a first-order prediction of an unbounded step is no prediction.
SPEED = np.array([0.01, 0.01, 0.01, 0.5, 0.5, 0.5])  # m/s, rad/s


def _solve(solver, rows, target: np.ndarray) -> np.ndarray:
    G = np.vstack([r.M for r in rows])
    h = np.concatenate([r.v for r in rows])
    sol = solver.solve(QPProblem(np.eye(6), -target, G, h, lb=-SPEED, ub=SPEED))
    assert sol.found, sol.status
    return sol.x


def pivot_twist(pose: Pose, centre: np.ndarray, w_world: np.ndarray, v_world=None):
    """Body twist of a rotation ``w_world`` (rad/s) about the world point ``centre`` plus a
    world translation ``v_world`` (m/s)."""
    v = np.cross(w_world, pose.p - centre) + (np.zeros(3) if v_world is None else v_world)
    return np.concatenate([pose.R.T @ v, pose.R.T @ w_world])


def assert_holds_and_is_active(margins: np.ndarray, bounds: list[float], column: int) -> None:
    assert margins.min() >= -1e-6, f"breach: {margins.min():.3g}"
    closest = margins[:, column].min()
    assert closest <= 1e-3 * bounds[column], f"never active: {closest:.3g}"


FACETS = 128  # the polygon's inner circle within 3e-4 of the wall, whatever the direction


@pytest.mark.parametrize("correct", [False, True])
def test_two_walls_hold_in_a_closed_loop(tools, correct):
    """Tilting about the skin pushes the tool into the membrane 8 mm below; the drift
    sideways pushes it into the skin's wall too."""
    tool = tools["straight"]
    skin, membrane = port(0.0, 1.25e-3, "skin", FACETS), port(-0.008, 1.5e-3, "membrane", FACETS)
    w, v = np.array([0.0, 0.1, 0.0]), np.array([0.0, 1e-3, 0.0])
    margins = run_loop(
        tool,
        down_pose(tool, 0.013),
        [skin, membrane],
        lambda p: pivot_twist(p, np.zeros(3), w, v),
        correct=correct,
    )
    assert_holds_and_is_active(margins, [1.25e-3, 1.5e-3], 1)
    assert_holds_and_is_active(margins, [1.25e-3, 1.5e-3], 0)


@pytest.mark.parametrize("correct", [False, True])
def test_canal_holds_in_a_closed_loop(arc_in_canal, correct):
    """The curved tool pushed sideways (out of its plane) and turned about the canal's
    entry, at 2 mm/s and 0.05 rad/s: the canal's wall stops it."""
    tool, pose, _ = arc_in_canal
    canal = arc_canal(tool, pose, ARC_STATIONS, 1.2e-3, FACETS)
    entry = canal.ports[0].incision.centre
    side = pose.R @ tool.normal  # out of the arc's plane
    margins = run_loop(
        tool,
        pose,
        [canal],
        lambda p: pivot_twist(p, entry, 0.05 * (pose.R @ [1, 0, 0]), 2e-3 * side),
        correct=correct,
    )
    assert_holds_and_is_active(margins, [1.2e-3], 0)


@pytest.mark.parametrize("name", ["straight", "arc"])
@pytest.mark.parametrize("correct", [False, True])
def test_cone_holds_in_a_closed_loop(tools, incision, name, correct):
    """Tilting about the incision centre at 0.1 rad/s would leave a 5 deg cone after 0.9 s;
    on the arc the tool is also inserted, so the axis at the incision turns as it slides."""
    tool = tools[name]
    s = 0.030 if name == "straight" else 0.046
    pose = offset_pose(tool, s, 0.0, incision)
    # start with the axis at the incision along the wall's normal
    t_world = pose.R @ tool.tangent(s)
    turn = _rotation_between(t_world, DOWN)
    pose = Pose(turn @ pose.R, turn @ pose.p)
    cone = DirectionCone(incision, math.radians(5.0))
    insert = 1e-3 if name == "arc" else 0.0

    def x_des(p: Pose) -> np.ndarray:
        snap = state(tool, p).snapshot(incision)
        along = insert * (p.R @ snap.closest.tangent)
        return pivot_twist(p, np.zeros(3), np.array([0.1, 0.05, 0.0]), along)

    margins = run_loop(tool, pose, [cone], x_des, correct=correct)
    assert_holds_and_is_active(margins, [cone.alpha], 0)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    axis = np.cross(a, b)
    angle = math.atan2(np.linalg.norm(axis), float(a @ b))
    return so3_exp(axis / max(np.linalg.norm(axis), 1e-300) * angle)


# --------------------------------------------------------------------------------------------
# The factory and the scenario files


def test_factory_builds_each_type(incision):
    wall = make_extra_constraint(
        {
            "type": "port",
            "name": "membrane",
            "centre_mm": [0, 0, -8],
            "normal": [0, 0, -2],
            "d_max_mm": 1.5,
        },
        "constraints[0]",
    )
    assert isinstance(wall, UCMPort) and wall.name == "membrane" and wall.d_max == 1.5e-3
    np.testing.assert_allclose(wall.incision.normal, DOWN)
    canal = make_extra_constraint(
        {
            "type": "canal",
            "stations_mm": [[0, 0, -1], [0, 0, -3], [0, 1, -5]],
            "radii_mm": [1, 1.2, 1.4],
            "facets": 8,
        },
        "constraints[1]",
    )
    assert isinstance(canal, Canal) and len(canal.ports) == 3
    assert canal.ports[2].d_max == pytest.approx(1.4e-3) and canal.ports[0].size == 8
    cone = make_extra_constraint({"type": "cone", "alpha_deg": 5}, "constraints[2]", incision)
    assert isinstance(cone, DirectionCone) and cone.incision is incision
    assert cone.alpha == pytest.approx(math.radians(5.0))
    own = make_extra_constraint(
        {
            "type": "cone",
            "alpha_deg": 10,
            "incision": {"centre_mm": [0, 0, -8], "normal": [0, 0, -1]},
        },
        "constraints[3]",
    )
    np.testing.assert_allclose(own.incision.centre, [0, 0, -0.008])


@pytest.mark.parametrize(
    "spec,field,match",
    [
        ({"type": "wall"}, "c.type", "allowed: port, canal, cone"),
        (
            {"type": "port", "centre_mm": [0, 0, 0], "normal": [0, 0, 1], "d_max_mm": 1, "r": 1},
            "c.r",
            "allowed: type, centre_mm, normal, d_max_mm, name, facets",
        ),
        (
            {"type": "port", "centre_mm": [0, 0, 0], "normal": [0, 0, 0], "d_max_mm": 1},
            "c.normal",
            "non-zero",
        ),
        (
            {"type": "port", "centre_mm": [0, 0, 0], "normal": [0, 0, 1], "d_max_mm": -1},
            "c.d_max_mm",
            "> 0",
        ),
        (
            {"type": "canal", "stations_mm": [[0, 0, 0]], "radii_mm": [1]},
            "c.stations_mm",
            "at least 2",
        ),
        (
            {"type": "canal", "stations_mm": [[0, 0, 0], [0, 0, "a"]], "radii_mm": [1, 1]},
            "c.stations_mm",
            "[x, y, z] finite numbers",
        ),
        (
            {"type": "canal", "stations_mm": [[0, 0, 0], [0, 0, 1]], "radii_mm": [1]},
            "c.radii_mm",
            "2 numbers",
        ),
        (
            {"type": "canal", "stations_mm": [[0, 0, 0], [0, 0, 0]], "radii_mm": [1, 1]},
            "c.stations_mm",
            "differ",
        ),
        (
            {"type": "canal", "stations_mm": [[0, 0, 0], [0, 0, 1]], "radii_mm": [1, 0]},
            "c.radii_mm.1",
            "> 0",
        ),
        ({"type": "cone", "alpha_deg": 95}, "c.alpha_deg", "(0, 89.999] deg"),
        ({"type": "cone", "alpha_deg": 5, "incision": "skin"}, "c.incision", "main or"),
        (
            {
                "type": "cone",
                "alpha_deg": 5,
                "incision": {"centre_mm": [0, 0, 0], "normal": [0, 0, 1], "d": 1},
            },
            "c.incision.d",
            "allowed: centre_mm, normal",
        ),
        ({"type": "cone", "alpha_deg": 5, "facets": 2}, "c.facets", ">= 3"),
        ({"type": "cone", "alpha_deg": 5, "size": 1}, "c.size", "allowed: type, alpha_deg"),
    ],
)
def test_factory_rejects_bad_specs(incision, spec, field, match):
    with pytest.raises(ConfigError, match=re_escape(match)) as err:
        make_extra_constraint(spec, "c", incision)
    assert err.value.field == field


def test_factory_main_cone_needs_the_incision():
    with pytest.raises(ConfigError, match="needs the scenario's incision"):
        make_extra_constraint({"type": "cone", "alpha_deg": 5}, "c")


def re_escape(text: str) -> str:
    import re

    return re.escape(text)


SCENARIO_FILES = ["ucm-canal", "ucm-cone", "ucm-two-walls"]


def scenario_constraints(name: str):
    """(the built-in scenario, its ``constraints:`` list built with the factory)."""
    sc = load_scenario(name)
    return sc, extra_constraints(sc)


@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_scenario_constraints_build_and_hold_at_the_start(name):
    sc, built = scenario_constraints(name)
    assert built and sc.name == name
    _, start = start_poses(sc)
    st = state(sc.tool, start, sc.dt)
    for c in built:
        assert c.precondition(st) == ""
        m = c.margin(st)
        assert m.margin > 0.5 * m.bound, f"{c.name} starts near its bound: {m}"
        rows = c.rows(st)
        assert rows.M.shape[1] == 6 and (rows.v > 0).all()


@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_scenario_paths_are_reachable_under_every_constraint(name):
    """A tip-following QP (min ||J_tip x - v_des||^2, the skin's UCM and the file's
    constraints as rows, speed bounds) follows each scenario's path at 2 mm/s to within
    0.05 mm with every true margin >= -1e-6: the geometry leaves the lead's QP a way through."""
    sc, built = scenario_constraints(name)
    constraints = [UCMPort(sc.incision, "skin"), *built]
    _, pose = start_poses(sc)
    solver, path, speed = make_solver("daqp"), sc.path, 2e-3
    assert path is not None
    s, worst, tip_error = 0.0, np.inf, 0.0
    for _ in range(int(path.length / (speed * sc.dt)) + 100):
        st = state(sc.tool, pose, sc.dt)
        assert all(c.precondition(st) == "" for c in constraints)
        s = min(path.length, s + speed * sc.dt)
        tip = st.snapshot(sc.incision).tip_world
        v_des = 0.5 * (path.point(s) - tip) / sc.dt + 0.5 * speed * path.tangent(s)
        J_tip = pose.R @ point_velocity_matrix(sc.tool.tip)
        rows = [c.rows(st) for c in constraints]
        G, h = np.vstack([r.M for r in rows]), np.concatenate([r.v for r in rows])
        P = J_tip.T @ J_tip + 1e-6 * np.eye(6)
        sol = solver.solve(QPProblem(P, -J_tip.T @ v_des, G, h, lb=-SPEED, ub=SPEED))
        assert sol.found, sol.status
        pose = pose.moved(sol.x, sc.dt)
        reached = state(sc.tool, pose, sc.dt)
        worst = min(worst, *(c.margin(reached).margin for c in constraints))
        tip_error = max(
            tip_error,
            float(np.linalg.norm(reached.snapshot(sc.incision).tip_world - path.point(s))),
        )
    assert worst >= -1e-6 and tip_error < 5e-5
    assert np.linalg.norm(state(sc.tool, pose).snapshot(sc.incision).tip_world - path.end()) < 5e-5


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_the_qp_controller_holds_every_constraint_of_the_new_scenarios(name):
    """Through the real controller and the monitor: the QP completes the path with no
    breach of any constraint (the skin, and the canal, the cone or the membrane) at any
    reached pose; the paper's controller, which knows none of them, is graded the same way."""
    sc = load_scenario(name)
    m = run_scenario(sc, "qp").metrics()
    assert m["completed"] and m["reason"] == "end of path", m["reason"]
    assert m["breaches"]["total"] == 0, m["breaches"]
    assert m["inside"]["path_skipped_mm"] <= 0.05
    paper = run_scenario(sc, "paper").metrics()["breaches"]
    extra = {c["name"] if "name" in c else c["type"] for c in sc.constraints}
    assert set(paper["by_constraint"]) <= {"ucm", *extra}
