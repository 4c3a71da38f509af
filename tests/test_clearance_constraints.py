"""Clearance constraints (issue 27, items 2 and 3): :class:`ToolClearance` between two robots'
tools and :class:`ObstacleClearance` against the anatomy, on the State protocol.

* Rows against finite differences: the row's predicted rate of the distance, ``-(M @ x) /
  (1e3 dt)``, against central differences of the true distance at the poses the robots'
  own ``integrate`` and ``forward`` reach under a seeded joint velocity ``x`` (the ideal
  robot and the Panda in one state); with a moving obstacle, the motion term in ``v``
  against the distance's change over the step and its rate in time.
* Margins against brute force: the tools' own ``point`` sampled and zoomed (no code of
  :mod:`qpucm.geometry.distance`), a mesh's surface sampled (no coal, no capsule chain), to
  1 um.
* The law in closed loop: a commanded approach projected on the row's half-space never takes
  the distance below the clearance by more than 1 um, and does reach it (a moving obstacle
  included; with its instantaneous rate in the row it would not); and as an extra
  constraint of a controller on the reference and the compiled step.
* Errors naming the argument.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import qpucm
from qpucm.anatomy import (
    BoxObstacle,
    MeshObstacle,
    Obstacle,
    PlaneObstacle,
    Pulse,
    SphereObstacle,
    vessel_mesh,
)
from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.clearance import ObstacleClearance, ToolClearance
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose, so3_exp
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool, Tool
from qpucm.robots.base import Robot
from qpucm.robots.ideal import IdealRobot
from qpucm.robots.panda import HOME_Q, PandaArm
from qpucm.scenarios.runner import run_prepared
from qpucm.tasks.state import InstrumentState, State

DT = 0.01
MM = 1e3
UM = 1e-6
IDEAL = IdealRobot()


@pytest.fixture(scope="module")
def panda() -> PandaArm:
    return PandaArm()


def straight() -> StraightTool:
    return StraightTool(0.08, diameter=1.0e-3)


def arc() -> ArcTool:
    return ArcTool(0.04, 0.02, 1.1, bend=[1.0, 0.0, 0.4], diameter=1.2e-3)


def spline() -> SplineTool:
    y = np.linspace(0.0, 0.07, 7)
    return SplineTool(np.column_stack([6.0 * y**2, y, -30.0 * y**3]), diameter=0.8e-3)


TOOLS = {"straight": straight, "arc": arc, "spline": spline}


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def two_instruments(
    tools: tuple[Tool, Tool], robots: tuple[Robot, Robot], qs: tuple, dt: float = DT
) -> State:
    """A state of two instruments, robot 0's joint velocities first in ``x``."""
    insts, at = [], 0
    for k, (tool, robot, q) in enumerate(zip(tools, robots, qs, strict=True)):
        cols = slice(at, at + robot.nv)
        at += robot.nv
        name = ("left", "right")[k]
        insts.append(InstrumentState(tool, q, robot.forward(q), robot.jacobian, cols, name))
    return State(tuple(insts), dt, at)


def ideal_q(tool: Tool, s: float, R: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The ideal robot's configuration putting ``tool``'s point at arc length ``s`` on
    ``target`` (world) with rotation ``R``."""
    return IdealRobot.configuration(Pose(R, target - R @ tool.point(s)))


def pair_case(kinds: tuple[str, str], panda: PandaArm, rng: np.random.Generator):
    """Tool a on the ideal robot, tool b on the Panda near its home; a placed 2 to 4 mm from
    a point of b, in a random attitude."""
    ta, tb = TOOLS[kinds[0]](), TOOLS[kinds[1]]()
    qb = HOME_Q + rng.normal(size=7) * 0.05
    pb = panda.forward(qb)
    xb = pb.act(tb.point(rng.uniform(0.3, 0.9) * tb.length))
    R = so3_exp(unit(rng) * rng.uniform(0.3, 3.0))
    qa = ideal_q(ta, rng.uniform(0.3, 0.9) * ta.length, R, xb + rng.uniform(2e-3, 4e-3) * unit(rng))
    return (ta, tb), (IDEAL, panda), (qa, qb)


def distance_at(tools, robots, qs, x: np.ndarray, h: float) -> float:
    """The true body distance after each robot integrates its part of ``x`` for ``h`` s."""
    stepped, at = [], 0
    for robot, q in zip(robots, qs, strict=True):
        stepped.append(robot.integrate(q, x[at : at + robot.nv], h))
        at += robot.nv
    clearance = ToolClearance(0, 1, 0.0)
    return clearance.margin(two_instruments(tools, robots, tuple(stepped))).value


def distance_rate(tools, robots, qs, x: np.ndarray, h: float) -> float:
    """d(distance)/dt under ``x``, a central difference of step ``h`` s."""
    return (distance_at(tools, robots, qs, x, h) - distance_at(tools, robots, qs, x, -h)) / (2 * h)


# --------------------------------------------------------------------------------------------
# Tool to tool: rows against finite differences


@pytest.mark.parametrize(
    "kinds",
    [
        ("straight", "straight"),
        ("straight", "arc"),
        ("arc", "arc"),
        ("arc", "straight"),
        ("spline", "arc"),
    ],
    ids="-".join,
)
def test_tool_rows_predict_the_distance_rate_under_a_joint_step(kinds, panda):
    rng = np.random.default_rng(sum(map(ord, "".join(kinds))))
    h = 1e-6
    for _ in range(4):
        tools, robots, qs = pair_case(kinds, panda, rng)
        state = two_instruments(tools, robots, qs)
        clearance = ToolClearance(0, 1, 0.5e-3)
        rows = clearance.rows(state)
        assert rows.kind == "ineq" and rows.M.shape == (1, 13) and rows.v.shape == (1,)
        x = np.concatenate([rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.2])
        x = np.concatenate([x, rng.normal(size=7) * 0.1])
        predicted = -float(rows.M[0] @ x) / (MM * DT)
        fd = distance_rate(tools, robots, qs, x, h)
        assert abs(fd) > 1e-4  # the step does move the bodies: the check can fail
        assert predicted == pytest.approx(fd, rel=1e-6, abs=1e-11)
        d = clearance.margin(state).value
        assert rows.v[0] == pytest.approx(MM * DT * 5.0 * (d - 0.5e-3), rel=1e-12)


def test_each_robots_block_sits_in_its_own_columns(panda):
    """Moving only robot b leaves a's columns out of the rate, and the other way round."""
    rng = np.random.default_rng(11)
    tools, robots, qs = pair_case(("arc", "straight"), panda, rng)
    state = two_instruments(tools, robots, qs)
    M = ToolClearance(0, 1, 0.0).rows(state).M
    h = 1e-6
    for cols in (slice(0, 6), slice(6, 13)):
        x = np.zeros(13)
        x[cols] = rng.normal(size=cols.stop - cols.start) * 0.1
        fd = distance_rate(tools, robots, qs, x, h)
        assert -float(M[0] @ x) / (MM * DT) == pytest.approx(fd, rel=1e-6, abs=1e-11)
        assert abs(fd) > 1e-5


def test_the_pair_is_computed_once_per_state(panda, monkeypatch):
    import qpucm.constraints.clearance as module

    calls = []
    real = module.closest_pair
    monkeypatch.setattr(module, "closest_pair", lambda *a: calls.append(1) or real(*a))
    tools, robots, qs = pair_case(("arc", "arc"), panda, np.random.default_rng(2))
    clearance = ToolClearance(0, 1, 1e-3)
    state = two_instruments(tools, robots, qs)
    clearance.rows(state), clearance.margin(state), clearance.witness(state)
    assert len(calls) == 1
    clearance.margin(two_instruments(tools, robots, qs))  # a new state: its own poses
    assert len(calls) == 2


# --------------------------------------------------------------------------------------------
# Tool to tool: margins and witnesses against brute force


def _curve(tool: Tool, pose: Pose, s: np.ndarray) -> np.ndarray:
    return np.array([tool.point(float(x)) for x in s]) @ pose.R.T + pose.p


def brute_tool_distance(ta: Tool, pa: Pose, tb: Tool, pb: Pose) -> float:
    """Both centre curves sampled at 401 points through ``point``, then the best few sample
    pairs zoomed three times (81 points over +-2 cells), less both radii."""
    best = math.inf
    sa, sb = np.linspace(0.0, ta.length, 401), np.linspace(0.0, tb.length, 401)
    D = np.linalg.norm(_curve(ta, pa, sa)[:, None] - _curve(tb, pb, sb)[None], axis=2)
    for flat in np.argsort(D, axis=None)[:5]:
        i, j = np.unravel_index(flat, D.shape)
        ca, cb, wa, wb = sa[i], sb[j], sa[1] - sa[0], sb[1] - sb[0]
        for _ in range(3):
            za = np.linspace(max(ca - 2 * wa, 0.0), min(ca + 2 * wa, ta.length), 81)
            zb = np.linspace(max(cb - 2 * wb, 0.0), min(cb + 2 * wb, tb.length), 81)
            Z = np.linalg.norm(_curve(ta, pa, za)[:, None] - _curve(tb, pb, zb)[None], axis=2)
            k, m = np.unravel_index(np.argmin(Z), Z.shape)
            ca, cb, wa, wb = za[k], zb[m], za[1] - za[0], zb[1] - zb[0]
        best = min(best, float(Z[k, m]))
    return best - ta.diameter / 2 - tb.diameter / 2


@pytest.mark.parametrize(
    "kinds", [("straight", "arc"), ("arc", "arc"), ("spline", "straight")], ids="-".join
)
def test_tool_margin_is_the_brute_force_distance_to_1_um(kinds, panda):
    rng = np.random.default_rng(7 + len(kinds[0]))
    for _ in range(3):
        tools, robots, qs = pair_case(kinds, panda, rng)
        state = two_instruments(tools, robots, qs)
        clearance = ToolClearance.named(["left", "right"], 0, 1, 1e-3)
        m = clearance.margin(state)
        assert isinstance(m, Margin) and m.constraint == "left~right" == clearance.name
        assert (m.quantity, m.unit, m.bound_name, m.bound) == ("distance", "m", "clearance", 1e-3)
        poses = (state.instruments[0].pose, state.instruments[1].pose)
        brute = brute_tool_distance(tools[0], poses[0], tools[1], poses[1])
        assert m.value - 1e-9 <= brute <= m.value + UM  # exact, and not above the truth
        assert m.margin == pytest.approx(m.value - 1e-3, abs=1e-15)
        a_w, b_w = clearance.witness(state)
        assert a_w.shape == b_w.shape == (3,)
        assert np.linalg.norm(b_w - a_w) == pytest.approx(abs(m.value), abs=1e-12)


# --------------------------------------------------------------------------------------------
# Tool to obstacle


def _lateral(axis: np.ndarray, seed: np.ndarray) -> np.ndarray:
    u = np.cross(axis, seed)
    return u / np.linalg.norm(u)


def vessel_beyond_tip(tool: Tool, pose: Pose, gap: float, motion=None) -> MeshObstacle:
    """A coarse vessel (192 triangles) whose wall faces the tool's tip ``gap`` m beyond its
    body, the tool leaning on it: the nearest feature is a face's interior, at 49.5 deg
    along the centre line and 81 deg around (off the rings, edges and diagonals, where the
    distance has kinks), its outward normal ``u`` (world) against the tip's tangent."""
    theta, phi, rho = math.radians(49.5), math.radians(81.0), 1.2e-3
    normal = np.array([math.cos(phi) * math.cos(theta), math.cos(phi) * math.sin(theta)])
    n_l = np.array([*normal, math.sin(phi)])
    t_l = np.array([-math.sin(theta), math.cos(theta), 0.0])
    tip_tangent = pose.R @ tool.tangent(tool.length)
    u = -tip_tangent + 0.3 * _lateral(tip_tangent, np.array([0.1, 0.9, 0.2]))
    u /= np.linalg.norm(u)
    w = _lateral(u, np.array([0.5, -0.2, 0.4]))
    R = np.column_stack([u, w, np.cross(u, w)]) @ np.column_stack([n_l, t_l, np.cross(n_l, t_l)]).T
    on_wall = (0.012 + rho * math.cos(phi)) * np.array([math.cos(theta), math.sin(theta), 0.0])
    on_wall[2] = rho * math.sin(phi)
    target = pose.act(tool.tip) - (tool.diameter / 2 + gap) * u
    mesh = vessel_mesh(0.012, rho, math.pi / 2, 16, 6, Pose(R, target - R @ on_wall))
    return MeshObstacle("vessel", mesh, clearance_m=0.3e-3, motion=motion)


def obstacles_near(tool: Tool, pose: Pose, motion=None) -> dict[str, Obstacle]:
    """A sphere, a box, a wall and a vessel mesh 1.5 to 3 mm from the tool's body."""
    axis = pose.R @ tool.tangent(0.6 * tool.length)
    x = pose.act(tool.point(0.6 * tool.length))
    u = _lateral(axis, np.array([0.3, 0.2, 0.9]))
    v = np.cross(axis, u)
    r = tool.diameter / 2
    tip, t = pose.act(tool.tip), pose.R @ tool.tangent(tool.length)
    ut = _lateral(t, np.array([0.3, 0.2, 0.9]))
    return {
        "sphere": SphereObstacle("sphere", x + (r + 2e-3 + 1e-3) * u, 1e-3, 0.2e-3, motion),
        "box": BoxObstacle("box", x - (r + 3.5e-3) * v, [2e-3, 3e-3, 2e-3], [0.2, 0.4, 0.1]),
        "plane": PlaneObstacle(  # tilted: the tip is nearest (a wall along the shaft ties)
            "wall", tip - 1.5e-3 * t - 3e-3 * ut, ut + 0.2 * np.cross(t, ut) - 0.3 * t
        ),
        "mesh": vessel_beyond_tip(tool, pose, 1.5e-3, motion),
    }


def panda_state(tool: Tool, q: np.ndarray, panda: PandaArm, t: float = 0.0) -> State:
    return State.single(tool, q, panda.forward(q), panda.jacobian, DT, panda.nv, t)


def richardson(f, h: float) -> float:
    """``f'(0)`` from central differences at ``h`` and ``h / 2``, extrapolated (error
    ``O(h^4)``): a step large enough for coal's noise, without its truncation."""
    wide, narrow = (f(h) - f(-h)) / (2 * h), (f(h / 2) - f(-h / 2)) / h
    return (4.0 * narrow - wide) / 3.0


@pytest.mark.parametrize("which", ["straight", "arc"])
def test_obstacle_rows_predict_the_distance_rate_under_a_joint_step(which, panda):
    tool = TOOLS[which]()
    rng = np.random.default_rng(21 if which == "straight" else 22)
    q = HOME_Q + rng.normal(size=7) * 0.02
    h = 1e-4  # coal's distances hold about 1e-10 m of noise (GJK to 1e-9 m)
    for kind, obstacle in obstacles_near(tool, panda.forward(q)).items():
        clearance = ObstacleClearance(obstacle, eta=4.0)
        state = panda_state(tool, q, panda)
        rows = clearance.rows(state)
        d = clearance.margin(state).value
        assert rows.kind == "ineq" and rows.M.shape == (1, 7) and d > 0.5e-3, kind
        assert rows.v[0] == pytest.approx(MM * DT * 4.0 * (d - clearance.clearance_m), rel=1e-12)
        for _ in range(3):
            x = rng.normal(size=7) * 0.2

            def stepped(e: float) -> State:
                return panda_state(tool, panda.integrate(q, x, e), panda)  # noqa: B023

            fd = richardson(lambda e: clearance.margin(stepped(e)).value, h)  # noqa: B023
            assert abs(fd) > 1e-3, kind
            assert -float(rows.M[0] @ x) / (MM * DT) == pytest.approx(fd, rel=1e-6, abs=1e-9), kind


STILL = np.zeros(7)  # joint velocity, rad/s
MOTIONS = [Pulse(0.4e-3, 0.9, phase_rad=0.5), Pulse(1e-3, 1.3, "translation", [0.2, 1.0, -0.4])]


def motion_term(clearance: ObstacleClearance, state: State) -> float:
    """What the obstacle's motion adds to the row's allowed rate, m/s: ``v / (1e3 dt) -
    eta (d - c)``."""
    v = clearance.rows(state).v[0]
    return v / (MM * state.dt) - clearance.eta * clearance.margin(state).margin


@pytest.mark.parametrize("motion", MOTIONS, ids=["radial", "translation"])
def test_a_moving_obstacle_enters_the_rows_as_its_motion_over_the_step(motion, panda):
    """At a still tool, the motion term is the distance's change over the coming step
    divided by dt; over a short step, it is the distance's rate in time (a central
    difference); a joint step and time together move the distance at the row's rate plus
    that term."""
    tool = arc()
    rng = np.random.default_rng(31)
    q = HOME_Q + rng.normal(size=7) * 0.02
    h = 1e-6
    for kind in ("sphere", "mesh"):
        clearance = ObstacleClearance(obstacles_near(tool, panda.forward(q), motion)[kind])

        def distance(t: float, e: float = 0.0, x: np.ndarray = STILL) -> float:
            stepped = panda.integrate(q, x, e)
            return clearance.margin(panda_state(tool, stepped, panda, t)).value  # noqa: B023

        for t in (0.2, 0.75):
            over_step = (distance(t + DT) - distance(t)) / DT
            assert abs(over_step) > 1e-4, (kind, t)  # it does move
            term = motion_term(clearance, panda_state(tool, q, panda, t))
            # exact for a swelling and for a flat face; a sphere's normal turns as its
            # centre (3 mm or more from the tool's centre curve) moves by `shift`
            shift = float(np.linalg.norm(motion.translation(t + DT) - motion.translation(t)))
            turn = shift**2 / (2 * 3e-3) if kind == "sphere" else 0.0
            assert abs(term - over_step) * DT <= 1e-14 + turn, (kind, t)
            short = State.single(tool, q, panda.forward(q), panda.jacobian, h, 7, t)
            rate = (distance(t + h) - distance(t - h)) / (2 * h)
            assert motion_term(clearance, short) == pytest.approx(rate, rel=1e-5, abs=1e-9)
            x = rng.normal(size=7) * 0.2
            both = (distance(t + h, h, x) - distance(t - h, -h, x)) / (2 * h)
            predicted = -float(clearance.rows(short).M[0] @ x) / (MM * h)
            assert predicted + motion_term(clearance, short) == pytest.approx(
                both, rel=1e-5, abs=1e-9
            ), (kind, t)


def _triangle_samples(a, b, c, around_w, reach: float, spacing: float) -> np.ndarray:
    """Points of the triangle ``abc`` (world) within ``reach`` of ``around_w``: a square
    grid of ``spacing`` in its plane around the foot of ``around_w`` kept inside it, and
    its edges every ``spacing``."""
    centroid = (a + b + c) / 3
    size = max(np.linalg.norm(x - centroid) for x in (a, b, c))
    if np.linalg.norm(around_w - centroid) > size + reach:
        return np.empty((0, 3))  # no point of it is within reach
    e1 = (b - a) / np.linalg.norm(b - a)
    n = np.cross(b - a, c - a)
    e2 = np.cross(n / np.linalg.norm(n), e1)
    foot = around_w - ((around_w - a) @ n) / (n @ n) * n
    ticks = np.arange(-reach, reach + spacing, spacing)
    u, v = np.meshgrid(ticks, ticks, indexing="ij")
    grid = foot + u.reshape(-1, 1) * e1 + v.reshape(-1, 1) * e2
    v0, v1, rel = b - a, c - a, grid - a  # barycentric (beta, gamma) of the plane's points
    d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
    d20, d21 = rel @ v0, rel @ v1
    det = d00 * d11 - d01 * d01
    beta, gamma = (d11 * d20 - d01 * d21) / det, (d00 * d21 - d01 * d20) / det
    inside = (beta >= 0.0) & (gamma >= 0.0) & (beta + gamma <= 1.0)
    points = [grid[inside]]
    for p, q in ((a, b), (b, c), (c, a)):  # the edges, where a grid point may not fall
        f = np.linspace(0.0, 1.0, 1 + math.ceil(np.linalg.norm(q - p) / spacing))
        points.append(p + f[:, None] * (q - p))
    points = np.concatenate(points)
    return points[np.linalg.norm(points - around_w, axis=1) <= reach]


def sampled_mesh_distance(tool: Tool, pose: Pose, mesh, around_w: np.ndarray) -> float:
    """The least distance from the tool's true body to points sampled every 4 um on the
    mesh's triangles within 0.3 mm of ``around_w`` (their faces and edges): the candidates
    nearest the tool's centre curve sampled every 2 um, then each measured to the tool's
    exact closest point (no coal, no capsule chain)."""
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.triangles)]
    points = np.concatenate([_triangle_samples(*abc, around_w, 0.3e-3, 4e-6) for abc in corners])
    assert len(points) > 1000  # the witness does lie on the sampled surface
    s = np.linspace(0.0, tool.length, math.ceil(tool.length / 2e-6) + 1)
    d, _ = cKDTree(_curve(tool, pose, s)).query(points)
    local = (points[np.argsort(d)[:20]] - pose.p) @ pose.R  # R_e
    exact = min(float(np.linalg.norm(x - tool.closest_point(x).point)) for x in local)
    return exact - tool.diameter / 2


def brute_point_distance(tool: Tool, pose: Pose, x_w: np.ndarray) -> float:
    """The distance from ``x_w`` to the tool's centre curve, sampled and zoomed."""
    s = np.linspace(0.0, tool.length, 2001)
    for _ in range(4):
        d = np.linalg.norm(_curve(tool, pose, s) - x_w, axis=1)
        k, w = int(np.argmin(d)), s[1] - s[0]
        s = np.linspace(max(s[k] - 2 * w, 0.0), min(s[k] + 2 * w, tool.length), 41)
    return float(d[k])


@pytest.mark.parametrize("which", ["straight", "arc"])
def test_obstacle_margin_is_the_sampled_distance_to_1_um(which, panda):
    tool = TOOLS[which]()
    q = HOME_Q + np.random.default_rng(41).normal(size=7) * 0.02
    pose = panda.forward(q)
    pulse = Pulse(0.4e-3, 0.9)
    found = obstacles_near(tool, pose, pulse)
    for t in (0.0, 0.3):
        sphere = ObstacleClearance(found["sphere"])
        m = sphere.margin(panda_state(tool, q, panda, t))
        centre = found["sphere"].centre_m
        expected = brute_point_distance(tool, pose, centre) - 1e-3 - tool.diameter / 2
        expected -= pulse.offset(t)
        assert m.value - 1e-9 <= expected <= m.value + UM, t
        assert m.bound == 0.2e-3 and m.margin == pytest.approx(m.value - 0.2e-3, abs=1e-15)
    vessel = ObstacleClearance(obstacles_near(tool, pose)["mesh"], name="wall")
    state = panda_state(tool, q, panda)
    m = vessel.margin(state)
    tool_w, obstacle_w = vessel.witness(state)
    assert m.constraint == "wall" and m.bound == 0.3e-3
    on_mesh = sampled_mesh_distance(tool, pose, vessel.obstacle.mesh, obstacle_w)
    assert m.value - 1e-9 <= on_mesh <= m.value + UM
    assert np.linalg.norm(tool_w - obstacle_w) == pytest.approx(m.value, abs=1e-9)


def test_obstacle_clearance_works_on_either_instrument_of_a_state(panda):
    """On instrument 1 of two, the row is the single-instrument row in that one's columns."""
    rng = np.random.default_rng(51)
    tools, robots, qs = pair_case(("straight", "arc"), panda, rng)
    both = two_instruments(tools, robots, qs)
    sphere = obstacles_near(tools[1], both.instruments[1].pose)["sphere"]
    wide = ObstacleClearance(sphere, instrument=1).rows(both)
    alone = ObstacleClearance(sphere).rows(panda_state(tools[1], qs[1], panda))
    assert wide.M.shape == (1, 13)
    np.testing.assert_array_equal(wide.M[:, :6], 0.0)
    np.testing.assert_allclose(wide.M[:, 6:], alone.M, rtol=1e-14, atol=0)
    np.testing.assert_allclose(wide.v, alone.v, rtol=1e-14, atol=0)


# --------------------------------------------------------------------------------------------
# The law in closed loop


def projected(x: np.ndarray, rows: Rows, free: slice = slice(None)) -> np.ndarray:
    """``x`` projected on the half-space ``M x <= v`` of one row by the least change of its
    ``free`` entries (the robots that are commanded; the others keep their velocity)."""
    a = np.zeros_like(x)
    a[free] = rows.M[0, free]
    over = float(rows.M[0] @ x - rows.v[0])
    return x if over <= 0.0 else x - over / float(a @ a) * a


@pytest.mark.parametrize("kinds", [("straight", "arc"), ("arc", "arc")], ids="-".join)
def test_the_tool_law_holds_in_closed_loop(kinds):
    """Tool a (ideal robot) is driven at 20 mm/s towards b's witness while it rolls, b
    still; the command projected on the row's half-space, 300 steps of 10 ms."""
    rng = np.random.default_rng(61)
    ta, tb = TOOLS[kinds[0]](), TOOLS[kinds[1]]()
    qb = ideal_q(tb, 0.05, so3_exp(np.array([0.4, -0.3, 0.2])), np.zeros(3))
    R = so3_exp(unit(rng) * 1.2)
    qa = ideal_q(ta, 0.05, R, 6e-3 * unit(rng))
    clearance, c = ToolClearance(0, 1, 1e-3, eta=5.0), 1e-3
    roll = np.array([0.0, 0.3, 0.1])  # rad/s, R_e
    start = two_instruments((ta, tb), (IDEAL, IDEAL), (qa, qb))
    assert clearance.margin(start).value > c + 1e-3  # it starts well clear
    distances = []
    for _ in range(300):
        state = two_instruments((ta, tb), (IDEAL, IDEAL), (qa, qb))
        a_w, b_w = clearance.witness(state)
        towards = state.instruments[0].pose.R.T @ (b_w - a_w) / np.linalg.norm(b_w - a_w)
        x = np.concatenate([0.02 * towards, roll, np.zeros(6)])
        x = projected(x, clearance.rows(state), free=slice(0, 6))  # b is still
        qa = IDEAL.integrate(qa, x[:6], DT)
        distances.append(
            clearance.margin(two_instruments((ta, tb), (IDEAL, IDEAL), (qa, qb))).value
        )
    assert min(distances) >= c - UM
    assert min(distances) <= c + 20 * UM  # the row did hold the tool back


def approach(clearance: ObstacleClearance, tool: Tool, panda: PandaArm, instant: bool = False):
    """The Panda's tool driven by a joint velocity towards the obstacle's witness at 20 mm/s
    while it rolls, projected on the row, 300 steps of 10 ms from the home pose; the
    margins at each reached pose and time. ``instant``: the row with the obstacle's
    instantaneous rate (the paper's form) in place of its motion over the step."""
    q, margins = HOME_Q.copy(), []
    for k in range(300):
        state = panda_state(tool, q, panda, k * DT)
        tool_w, obstacle_w = clearance.witness(state)
        inst = state.main
        towards = inst.pose.R.T @ (obstacle_w - tool_w) / np.linalg.norm(obstacle_w - tool_w)
        twist = np.concatenate([0.02 * towards, [0.0, 0.2, 0.0]])
        rows = clearance.rows(state)
        if instant:
            found = clearance.distance(state)
            late = clearance.motion_over_step(found, state.t, DT) - found.motion_term_mps
            rows = Rows("ineq", rows.M, rows.v - MM * DT * late)
        q = panda.integrate(q, projected(np.linalg.lstsq(inst.J, twist)[0], rows), DT)
        margins.append(clearance.margin(panda_state(tool, q, panda, (k + 1) * DT)).margin)
    return np.array(margins)


@pytest.mark.parametrize("motion", [None, *MOTIONS], ids=["still", "radial", "translation"])
def test_the_obstacle_law_holds_in_closed_loop(motion, panda):
    """Against a sphere and a vessel mesh, still or moving: the margin never goes below
    -1 um and does come to 0; with the obstacle's instantaneous rate in the row, a moving
    one takes it several um below (why the row takes the motion over the step)."""
    tool = arc()
    for kind in ("sphere", "mesh"):
        obstacle = obstacles_near(tool, panda.forward(HOME_Q), motion)[kind]
        clearance = ObstacleClearance(obstacle, clearance_m=0.5e-3)
        margins = approach(clearance, tool, panda)
        assert margins.min() >= -UM, kind
        assert margins.min() <= 20 * UM, kind  # the row did hold the tool back
        if motion is not None:
            assert approach(clearance, tool, panda, instant=True).min() < -2 * UM, kind


# --------------------------------------------------------------------------------------------
# An extra constraint of a single controller, on both engines

FLOOR_Z_M = -7e-3  # the word scenario's tool comes down to it after about 3.8 s


@pytest.fixture(scope="module")
def floor_runs() -> dict[str, tuple]:
    """``ucm-word-6.3`` for 5 s with a wall below the word as an ObstacleClearance, on the
    reference and the compiled step."""
    out = {}
    for engine in ("reference", "compiled"):
        sc = qpucm.load_scenario("ucm-word-6.3", ["max_time_s=5", f"qp.engine={engine}"])
        wall = PlaneObstacle("floor", [0.0, 0.0, FLOOR_Z_M], [0.0, 0.0, 1.0])
        ctrl, drive = qpucm.prepare(sc, "qp", constraints=[ObstacleClearance(wall)])
        out[engine] = (ctrl, run_prepared(sc, ctrl, drive))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_an_obstacle_clearance_holds_as_a_controllers_extra_constraint(floor_runs, engine):
    """The body's height above the wall, recomputed from the recorded poses (the tool's
    centre curve sampled every 28 um, less its radius), never goes below -1 um and does come
    down to the wall; the recorded margins are the chain's (at most 1 um below that)."""
    ctrl, record = floor_runs[engine]
    assert ctrl.engine == engine
    tool = ctrl.tool
    curve = np.array([tool.point(float(s)) for s in np.linspace(0.0, tool.length, 2001)])
    R, p = record.pose[:, :3, :3], record.pose[:, :3, 3]
    z = np.einsum("kij,nj->kni", R, curve)[:, :, 2] + p[:, None, 2]
    height = z.min(axis=1) - tool.diameter / 2 - FLOOR_Z_M
    assert height.min() >= -UM
    assert height.min() <= 1e-5  # the wall held the tool: its row was in the QP
    recorded = record.margin_series("floor")
    assert np.all(recorded <= height + 1e-9) and np.all(height - recorded <= UM)
    other = floor_runs["compiled" if engine == "reference" else "reference"][1]
    np.testing.assert_allclose(recorded, other.margin_series("floor"), rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Errors


SPHERE = SphereObstacle("s", [0.0, 0.0, 0.0], 1e-3, clearance_m=0.2e-3)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: ToolClearance(0, 0, 1e-3), "ToolClearance.b"),
        (lambda: ToolClearance(-1, 1, 1e-3), "ToolClearance.a"),
        (lambda: ToolClearance(0, 1.0, 1e-3), "ToolClearance.b"),
        (lambda: ToolClearance(0, True, 1e-3), "ToolClearance.b"),
        (lambda: ToolClearance(0, 1, -1e-4), "ToolClearance.clearance_m"),
        (lambda: ToolClearance(0, 1, 1.0), "ToolClearance.clearance_m"),  # 1 m: mm as m?
        (lambda: ToolClearance(0, 1, math.nan), "ToolClearance.clearance_m"),
        (lambda: ToolClearance(0, 1, 1e-3, eta=0.0), "ToolClearance.eta"),
        (lambda: ToolClearance(0, 1, 1e-3, eta=-2.0), "ToolClearance.eta"),
        (lambda: ToolClearance(0, 1, 1e-3, name=3), "ToolClearance.name"),
        (lambda: ObstacleClearance("vessel"), "ObstacleClearance.obstacle"),
        (lambda: ObstacleClearance(SPHERE, clearance_m=-1e-4), "ObstacleClearance.clearance_m"),
        (lambda: ObstacleClearance(SPHERE, eta=math.inf), "ObstacleClearance.eta"),
        (lambda: ObstacleClearance(SPHERE, instrument=-1), "ObstacleClearance.instrument"),
    ],
)
def test_bad_arguments_are_refused_naming_the_argument(build, field):
    with pytest.raises(ConfigError) as err:
        build()
    assert err.value.field == field


def test_eta_dt_above_1_and_indices_beyond_the_state_are_refused_at_rows(panda):
    tools, robots, qs = pair_case(("straight", "straight"), panda, np.random.default_rng(3))
    slow = two_instruments(tools, robots, qs, dt=0.25)
    with pytest.raises(ConfigError, match="eta dt") as err:
        ToolClearance(0, 1, 1e-3, eta=5.0).rows(slow)
    assert err.value.field == "ToolClearance.eta"
    ToolClearance(0, 1, 1e-3, eta=4.0).rows(slow)  # eta dt = 1 is allowed
    with pytest.raises(ConfigError, match="eta dt") as err:
        pose = panda.forward(qs[1])
        ObstacleClearance(SPHERE, eta=5.0).rows(
            State.single(tools[1], qs[1], pose, panda.jacobian, 0.25)
        )
    assert err.value.field == "ObstacleClearance.eta"
    with pytest.raises(ConfigError, match="has 2 instrument") as err:
        ToolClearance(0, 2, 1e-3).margin(two_instruments(tools, robots, qs))
    assert err.value.field == "ToolClearance.b"
    single = panda_state(tools[1], qs[1], panda)
    with pytest.raises(ConfigError, match="has 1 instrument") as err:
        ObstacleClearance(SPHERE, instrument=1).rows(single)
    assert err.value.field == "ObstacleClearance.instrument"


def test_names_and_defaults():
    assert ToolClearance(1, 0, 1e-3).name == "tools1~0"
    assert ToolClearance.named(["instrument", "instrument"], 0, 1, 0.0).name == "tools0~1"
    assert ToolClearance.named(["left"], 0, 1, 0.0).name == "tools0~1"
    assert ToolClearance.named(["left", "right"], 1, 0, 0.0).name == "right~left"
    c = ObstacleClearance(SPHERE)
    assert (c.name, c.clearance_m, c.eta, c.instrument) == ("s", 0.2e-3, 5.0, 0)
    assert ObstacleClearance(SPHERE, clearance_m=0.0).clearance_m == 0.0
    assert c.kind == "ineq" and c.row_unit == "mm of motion over one step"
