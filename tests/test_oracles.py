"""Tests that stand without a twin (issue 25): what a run of the compiled step recorded,
checked against a computation of its own from the recorded poses and joints.

No check of a run compares the compiled step with the reference one, nor calls the kernels
of :mod:`qpucm.kernels` or the tools' ``closest_point`` (which run them):

- the lateral distance is the distance of the incision centre to the tool's centre curve,
  sampled at :data:`SAMPLES` points from the tool's own dimensions and refined by a golden
  section search between the neighbours of the nearest sample;
- the strokes' margin is the worst joint's ``min(q - q_min, q_max - q)`` of the recorded
  joint values and the model's limits;
- the bounds are the incision's: the pose reached at every step (and the pose the last
  command led to) within ``d_max`` (UCM) or on the axis (RCM), and every command within the
  joints' speeds.

Each run is a whole built-in scenario on the compiled engine, for the ideal robot, the
hexapod and the Panda, with the step records kept beside the run record. The oracle is
itself checked against closed forms, and the start-pose solver
(:mod:`qpucm.geometry.start`) against its definition (the tip where asked, the sampled tool
through the incision centre) and its Jacobian against finite differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.linalg import expm

import qpucm
from qpucm.controllers.base import Controller, StepRecord
from qpucm.geometry.incision import Incision
from qpucm.geometry.poses import aligned_pose
from qpucm.geometry.se3 import Pose, orthogonal_basis
from qpucm.geometry.start import conditions, through_hole_pose
from qpucm.geometry.tools import ArcTool, StraightTool, Tool, ToolPoint
from qpucm.robots.base import Drive
from qpucm.scenarios.runner import run_prepared
from qpucm.simulation import RunRecord
from qpucm.simulation.record import UCM_VIOLATION_TOLERANCE_M

#: Samples of the tool's centre curve, evenly spaced in arc length, both ends included.
SAMPLES = 20_001
#: Golden-section steps of the refinement: the bracket of two sample spacings (5 um on a
#: 50 mm tool) shrinks by 0.618 a step, to below 1e-20 m, far under the doubles' spacing.
REFINE_STEPS = 80
#: Agreement of a recorded lateral distance or margin with the oracle's, m. Both are exact
#: distances computed in doubles from the same pose: over the runs below they differ by at
#: most 2e-17 m (measured on 2026-12-24), so 1e-12 m leaves 5 orders for rounding, and is
#: still 100 times below the RCM runs' largest lateral errors (1.2e-9 to 2e-8 m), so that
#: a distance off by 10 % is seen there too, not only at the UCM's millimetre.
LATERAL_TOL_M = 1e-12
#: Agreement of a recorded stroke margin with the oracle's, m or rad: the same subtraction
#: of the same doubles, so only the worst joint's choice could differ.
STROKE_TOL = 1e-15
#: A command's speed may pass v_max by this fraction: DAQP holds its bounds to its own
#: feasibility tolerance (measured: 9.4e-13 relative at most, on the hexapod).
SPEED_RELATIVE_TOL = 1e-9

#: (scenario, overrides): each robot with RCM and UCM, on the compiled engine.
RUNS = [
    ("ucm-word-6.3", ()),  # ideal robot, curved tool, UCM at d_max over the word
    ("rcm-helix-6.2", ()),  # ideal robot, straight tool, RCM
    ("ucm-spiral-curved-7.3", ()),  # hexapod, curved tool, UCM
    ("rcm-spiral-7.2", ()),  # hexapod, straight tool, RCM
    ("ucm-word-6.3", ("robot=panda",)),  # Panda, curved tool, UCM
    ("rcm-helix-6.2", ("robot=panda",)),  # Panda, straight tool, RCM
]
RUN_IDS = [f"{name}{''.join(o)}" for name, o in RUNS]


# -- the oracle: the tool's centre curve, sampled ------------------------------------------


def centre_curve(tool: Tool, s: np.ndarray) -> np.ndarray:
    """Points (..., 3) in R_e (m) of the tool's centre curve at arc lengths ``s`` (...,),
    from the tool's dimensions: a straight tool runs along R_e's +y axis; an arc tool's
    shaft along +y for ``shaft_length``, then a circle of ``radius`` bending towards
    ``bend``, whose centre is ``shaft_length y + radius bend``."""
    s = np.asarray(s, dtype=float)
    y = np.array([0.0, 1.0, 0.0])
    if isinstance(tool, StraightTool):
        return s[..., None] * y
    if not isinstance(tool, ArcTool):
        raise TypeError(f"no oracle for the tool {type(tool).__name__}")
    shaft, radius, bend = tool.shaft_length, tool.radius, np.asarray(tool.bend, float)
    phi = np.clip(s - shaft, 0.0, None)[..., None] / radius
    centre = shaft * y + radius * bend
    on_arc = centre + radius * (np.sin(phi) * y - np.cos(phi) * bend)
    return np.where((s <= shaft)[..., None], s[..., None] * y, on_arc)


def tool_length(tool: Tool) -> float:
    """The centre curve's arc length, m."""
    if isinstance(tool, ArcTool):
        return tool.shaft_length + tool.radius * tool.arc_angle
    return float(tool.length)


def lateral_distances(tool: Tool, poses: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(N,) distances (m) of the incision centre ``centre`` (3,), world, to the tool's
    centre curve at each pose ``poses`` (N, 4, 4), world <- R_e."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    R, p = poses[:, :3, :3], poses[:, :3, 3]
    x = np.einsum("nji,nj->ni", R, centre - p)  # the centre in R_e: R' (c - p)
    length = tool_length(tool)
    s = np.linspace(0.0, length, SAMPLES)
    curve = centre_curve(tool, s)
    nearest = np.empty(len(x), dtype=np.int64)
    for i in range(0, len(x), 64):  # 64 poses at a time: 64 x 20,001 x 3 doubles
        block = x[i : i + 64, None, :] - curve[None, :, :]
        nearest[i : i + 64] = np.argmin(np.einsum("nsk,nsk->ns", block, block), axis=1)
    lo = s[np.maximum(nearest - 1, 0)]
    hi = s[np.minimum(nearest + 1, SAMPLES - 1)]
    return np.sqrt(_golden_minimum(tool, x, lo, hi))


def _golden_minimum(tool: Tool, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) the smallest squared distance of ``x[n]`` (R_e, m) to the curve on the arc
    lengths ``[lo[n], hi[n]]``, by golden section (the squared distance is unimodal on a
    bracket of two sample spacings around the nearest sample), the ends included."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0

    def d2(s: np.ndarray) -> np.ndarray:
        e = x - centre_curve(tool, s)
        return np.einsum("nk,nk->n", e, e)

    a, b = lo.copy(), hi.copy()
    for _ in range(REFINE_STEPS):
        c, d = b - ratio * (b - a), a + ratio * (b - a)
        left = d2(c) < d2(d)
        b, a = np.where(left, d, b), np.where(left, a, c)
    return np.minimum.reduce([d2(0.5 * (a + b)), d2(lo), d2(hi)])


def stroke_margins(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """(N,) the worst joint's ``min(q - q_min, q_max - q)`` of each configuration ``q``
    (N, nq), m or rad (negative past a stroke)."""
    return np.minimum(q - q_min, q_max - q).min(axis=1)


def twist_matrix(xi: np.ndarray) -> np.ndarray:
    """The (4, 4) matrix of the body twist ``xi = (v, w)`` (6,), for scipy's ``expm``."""
    v, w = xi[:3], xi[3:]
    return np.array(
        [
            [0.0, -w[2], w[1], v[0]],
            [w[2], 0.0, -w[0], v[1]],
            [-w[1], w[0], 0.0, v[2]],
            [0.0, 0.0, 0.0, 0.0],
        ]
    )


# -- the runs ------------------------------------------------------------------------------


@dataclass
class Run:
    """A scenario's run on the compiled engine: its controller, drive (at the final
    configuration), the step records in order, and the run record."""

    sc: qpucm.Scenario
    ctrl: Controller
    drive: Drive
    steps: list[StepRecord]
    record: RunRecord

    @property
    def inside(self) -> np.ndarray:
        return self.record.inside

    @property
    def bound(self) -> float:
        """The lateral bound at the reached pose, m: d_max (UCM), 0 (RCM)."""
        return self.record.d_max_m if self.record.mode == "ucm" else 0.0

    def series(self, name: str) -> np.ndarray:
        """(N,) the recorded margin ``name`` of every step."""
        return self.record.margin_series(name)


def _run(name: str, overrides: tuple[str, ...]) -> Run:
    sc = qpucm.load_scenario(name, [*overrides, "qp.engine=compiled"])
    ctrl, drive = qpucm.prepare(sc, "qp")
    assert ctrl.engine == "compiled"  # type: ignore[attr-defined]
    steps: list[StepRecord] = []
    step = ctrl.step

    def recorded(q: np.ndarray, pose: object = None) -> StepRecord:
        rec = step(q, pose)  # type: ignore[arg-type]
        steps.append(rec)
        return rec

    ctrl.step = recorded  # type: ignore[method-assign]
    return Run(sc, ctrl, drive, steps, run_prepared(sc, ctrl, drive))


@pytest.fixture(scope="module", params=RUNS, ids=RUN_IDS)
def run(request: pytest.FixtureRequest) -> Run:
    return _run(*request.param)


@pytest.fixture(scope="module")
def oracle_lateral(run: Run) -> np.ndarray:
    """(N,) the oracle's lateral distance at every recorded pose, m."""
    return lateral_distances(run.sc.tool, run.record.pose, run.sc.incision.centre)


# -- the oracle checked against closed forms -----------------------------------------------


def test_the_oracle_finds_the_closed_form_distances():
    """A straight tool's distance is the point's to a segment; an arc tool's, off the
    shaft and facing the arc, ``|r - |x - C||`` in the arc's plane, with the out-of-plane
    height added in quadrature (seeded points)."""
    rng = np.random.default_rng(25)
    straight = StraightTool(0.05)
    x = rng.uniform([-3e-3, -5e-3, -3e-3], [3e-3, 55e-3, 3e-3], (200, 3))
    along = np.clip(x[:, 1], 0.0, 0.05)
    expected = np.linalg.norm(x - along[:, None] * np.array([0.0, 1.0, 0.0]), axis=1)
    got = lateral_distances(straight, _poses_at(x), np.zeros(3))
    np.testing.assert_allclose(got, expected, rtol=0, atol=LATERAL_TOL_M)

    arc = ArcTool(0.04, 0.016, math.radians(60))  # bends towards +z, arc in the y-z plane
    phi = rng.uniform(0.1, math.radians(55), 200)
    radial = rng.uniform(-2e-3, 2e-3, 200)  # off the circle, in its plane
    height = rng.uniform(-2e-3, 2e-3, 200)  # off the plane, along x
    rho = arc.radius + radial
    centre = np.array([0.0, arc.shaft_length, arc.radius])
    x = centre + np.stack([height, rho * np.sin(phi), -rho * np.cos(phi)], axis=1)
    expected = np.hypot(np.abs(arc.radius - rho), height)
    got = lateral_distances(arc, _poses_at(x), np.zeros(3))
    np.testing.assert_allclose(got, expected, rtol=0, atol=LATERAL_TOL_M)


def _poses_at(x: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses world <- R_e that put the world origin at ``x`` (N, 3) in R_e."""
    poses = np.tile(np.eye(4), (len(x), 1, 1))
    poses[:, :3, 3] = -x
    return poses


# -- what the runs recorded ----------------------------------------------------------------


def test_every_run_reaches_the_end_of_its_path(run):
    """The runs are whole (a stop would leave the checks below a part of the path)."""
    assert run.record.completed, run.record.reason


def test_the_recorded_lateral_distance_is_the_sampled_tools(run, oracle_lateral):
    """The run record's true lateral distance, and the one each inside step saw (no
    sensor: the reached pose), at the recorded pose."""
    rec = run.record
    assert rec.steps > 100 and run.inside.sum() > 100
    np.testing.assert_allclose(rec.lateral_m, oracle_lateral, rtol=0, atol=LATERAL_TOL_M)
    seen = np.array([s.lateral for s in run.steps])
    inside = run.inside & ~np.array([s.stop for s in run.steps])
    np.testing.assert_allclose(seen[inside], oracle_lateral[inside], rtol=0, atol=LATERAL_TOL_M)


def test_the_recorded_lateral_margin_is_the_bound_less_the_sampled_distance(run, oracle_lateral):
    """The monitor's margin of the incision's constraint at the reached pose: ``d_max -
    lateral`` (UCM) or ``-lateral`` (RCM), in the run record (``margin_m``, its margin
    column) and in every step record (``margin``, ``margins``)."""
    rec, mode = run.record, run.record.mode
    expected = np.where(run.inside, run.bound - oracle_lateral, np.nan)
    graded = run.inside
    for got in (
        rec.margin_m,
        rec.margin_series(mode),
        np.array([s.margin for s in run.steps]),
        np.array([s.margins.get(mode, np.nan) for s in run.steps]),
    ):
        np.testing.assert_allclose(got[graded], expected[graded], rtol=0, atol=LATERAL_TOL_M)


def test_the_recorded_stroke_margin_is_the_worst_joints(run):
    """The strokes' margin at every step, from the recorded joints and the model's limits
    (m for the hexapod's legs, rad for the Panda's joints)."""
    limits = run.ctrl.robot.limits
    if limits is None:
        assert "stroke" not in run.record.margin_names  # the ideal robot has no joints
        return
    rec = run.record
    expected = stroke_margins(rec.q, limits.q_min, limits.q_max)
    np.testing.assert_allclose(rec.margin_series("stroke"), expected, rtol=0, atol=STROKE_TOL)
    steps = np.array([s.margins["stroke"] for s in run.steps])
    np.testing.assert_allclose(steps, expected, rtol=0, atol=STROKE_TOL)
    assert np.ptp(expected) > 1e-4  # the joints moved: a constant would not test it


def test_every_command_keeps_the_joint_speeds_and_strokes(run):
    """``|qdot| <= v_max`` for every recorded command, and every joint within its stroke."""
    limits = run.ctrl.robot.limits
    if limits is None:
        return
    rec = run.record
    over = np.abs(rec.qdot_cmd) / limits.v_max
    assert over.max() <= 1.0 + SPEED_RELATIVE_TOL, f"a speed at {over.max():.12g} v_max"
    assert stroke_margins(rec.q, limits.q_min, limits.q_max).min() >= 0.0


def test_every_reached_pose_holds_the_lateral_bound(run, oracle_lateral):
    """UCM: the lateral distance at every pose reached inside (the recorded ones, and the
    one the last command led to) is within d_max + 1e-3 mm (a UCM violation's definition);
    the word and the spiral press against it (within 1 % of d_max). RCM: within the
    monitor's tolerance of the axis."""
    rec = run.record
    lateral = np.append(oracle_lateral[run.inside], _final_lateral(run))
    if rec.mode == "ucm":
        assert lateral.max() >= 0.99 * rec.d_max_m  # the bound was active
    allowed = _allowed(run)
    worst = int(np.argmax(lateral))
    assert lateral[worst] <= allowed, (
        f"{rec.mode}: lateral {lateral[worst] * 1e3:.6f} mm at inside pose {worst}, "
        f"allowed {allowed * 1e3:.6f} mm"
    )


def test_no_command_leads_past_the_lateral_bound(run):
    """The body twist each inside step commanded, applied for one period from its pose
    (scipy's matrix exponential), keeps the lateral distance within the bound: what the
    controller itself predicted of its command (first order in the joints, exact in the
    pose)."""
    rec = run.record
    moving = run.inside & (np.abs(rec.twist).max(axis=1) > 0.0)
    k = np.flatnonzero(moving)
    assert len(k) > 100
    after = np.array([rec.pose[i] @ expm(twist_matrix(rec.dt_s * rec.twist[i])) for i in k])
    lateral = lateral_distances(run.sc.tool, after, run.sc.incision.centre)
    # the bound of a reached pose; the hexapod's and the arm's motion over one period
    # departs from its twist's by second-order terms, ~1e-8 m here, well inside it
    allowed = _allowed(run)
    worst = int(np.argmax(lateral))
    assert lateral[worst] <= allowed, (
        f"step {k[worst]} commands a pose at lateral {lateral[worst] * 1e3:.6f} mm"
    )


def _final_lateral(run: Run) -> float:
    """The oracle's lateral distance at the pose the last command led to, m (the drive's
    final configuration)."""
    pose = run.ctrl.robot.forward(run.drive.q)
    return float(lateral_distances(run.sc.tool, pose.as_matrix(), run.sc.incision.centre)[0])


def _allowed(run: Run) -> float:
    """The largest lateral distance a reached pose may have, m: d_max plus 1e-3 mm (a UCM
    violation's definition), or the monitor's tolerance off the RCM axis."""
    if run.record.mode == "ucm":
        return run.record.d_max_m + UCM_VIOLATION_TOLERANCE_M
    return float(run.ctrl.monitor.tolerance)


# -- the start poses, from their definition ------------------------------------------------


@pytest.mark.parametrize("kind", ["straight", "arc"])
def test_a_through_hole_pose_puts_the_tip_there_with_the_tool_through_the_centre(kind):
    """The start-pose solver's result, checked by the oracle: the tip at the point asked,
    the sampled tool within 1e-12 m of the incision centre (seeded targets)."""
    tool, incision = _tool(kind), _incision()
    rng = np.random.default_rng(7)
    for tip in rng.uniform([-2e-3, -2e-3, -14e-3], [2e-3, 2e-3, -8e-3], (5, 3)):
        guess = aligned_pose(tool, incision.normal, tip)
        pose = through_hole_pose(tool, incision, tip, guess)
        np.testing.assert_allclose(pose.act(tool.tip), tip, rtol=0, atol=1e-12)
        lateral = lateral_distances(tool, pose.as_matrix(), incision.centre)[0]
        assert lateral <= LATERAL_TOL_M


@pytest.mark.parametrize("kind", ["straight", "arc"])
def test_the_start_conditions_jacobian_matches_finite_differences(kind):
    """:func:`qpucm.geometry.start.conditions`' (5, 6) matrix against central differences,
    along seeded twists: of the tip's position, and of the lateral vector ``d`` in each
    pose's own R_e, the plane basis held at the pose's (R_e, m)."""
    tool = _tool(kind)
    incision = _incision()
    tip = np.array([0.5e-3, -0.3e-3, -11e-3])
    nudge = np.array([2e-4, -1e-4, 3e-4, 0.01, -0.02, 0.005])  # off the solution, inside
    pose = aligned_pose(tool, incision.normal, tip).moved(nudge, 1.0)
    _, J = conditions(tool, incision, tip, pose)
    basis = orthogonal_basis(_closest(tool, incision, pose).tangent)
    rng = np.random.default_rng(3)
    h = 1e-6
    for xi in rng.normal(size=(4, 6)) * np.array([1e-3] * 3 + [1e-2] * 3):
        plus, minus = pose.moved(xi, h), pose.moved(xi, -h)
        tip_rate = pose.R.T @ (plus.act(tool.tip) - minus.act(tool.tip)) / (2 * h)
        np.testing.assert_allclose(J[:3] @ xi, tip_rate, rtol=1e-7, atol=1e-12)
        d_rate = _lateral_vector(tool, incision, plus) - _lateral_vector(tool, incision, minus)
        np.testing.assert_allclose(J[3:] @ xi, basis @ d_rate / (2 * h), rtol=1e-6, atol=1e-11)


def _tool(kind: str) -> Tool:
    return StraightTool(0.05) if kind == "straight" else ArcTool(0.04, 0.016, math.radians(60))


def _incision() -> Incision:
    return Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3, 1.5e-3)


def _closest(tool: Tool, incision: Incision, pose: Pose) -> ToolPoint:
    """The tool's point closest to the incision centre at ``pose`` (R_e)."""
    return tool.closest_point(pose.inverse_act(incision.centre))


def _lateral_vector(tool: Tool, incision: Incision, pose: Pose) -> np.ndarray:
    """``d = O_r - p_t'`` (3,) in the R_e of ``pose``, m."""
    return pose.inverse_act(incision.centre) - _closest(tool, incision, pose).point
