"""The monitor of the true constraint state: margins, preconditions, progress, and the
guarantee that no run completes with a breach (issue 10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpucm.cli import main
from qpucm.constraints import RCMEquality, UCMCone, UCMDamper, UCMPolyhedral
from qpucm.constraints.limits import JointStrokes, Limiter, LimiterWatch, limiting_joints
from qpucm.constraints.monitor import ConstraintMonitor, SafetyOptions, jacobian_problem
from qpucm.controllers.progress import ProgressWatch
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose
from qpucm.kernels import geometry as kg
from qpucm.robots.base import JointLimits
from qpucm.scenarios import load_scenario, run_scenario
from qpucm.scenes import pose_through_hole
from qpucm.tasks import snapshot
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.state import State

H = 1e-6


def _snap(tools, incision, name="arc", s=0.047, lateral=0.8e-3):
    tool = tools[name]
    offset = np.cross(tool.tangent(s), [0.3, 0.1, 0.7])
    offset *= lateral / np.linalg.norm(offset)
    pose = pose_through_hole(tool, s, offset, incision)
    return tool, pose, snapshot(pose, tool, incision)


def _state(tool, pose, q=None) -> State:
    return State.single(tool, np.zeros(6) if q is None else q, pose, np.eye(6), 0.01)


# -- margins at a known state -----------------------------------------------------------


@pytest.mark.parametrize("lateral_mm", [0.3, 1.2, 1.3])
@pytest.mark.parametrize("form", [UCMPolyhedral, UCMDamper, UCMCone])
def test_ucm_margin_is_d_max_minus_the_true_lateral_distance(tools, incision, form, lateral_mm):
    tool, pose, _ = _snap(tools, incision, lateral=lateral_mm * 1e-3)
    args = (incision, incision.d_min) if form is UCMDamper else (incision,)
    c = form(*args, margin=0.2e-3)  # the QP's safety margin does not move the true bound
    m = c.margin(_state(tool, pose))
    assert m.constraint == "ucm" and m.bound == incision.d_max
    assert m.margin == pytest.approx(incision.d_max - lateral_mm * 1e-3, abs=1e-12)
    assert (m.margin < 0) == (lateral_mm > 1.25)


def test_rcm_margin_is_minus_the_lateral_distance(tools, incision):
    tool, pose, _ = _snap(tools, incision, lateral=5e-6)
    m = RCMEquality(incision, 1.0).margin(_state(tool, pose))
    assert m.margin == pytest.approx(-5e-6, abs=1e-12)
    assert "RCM breached: lateral 0.0050 mm > bound 0.0000 mm" in m.describe(7, 1e-6)
    assert m.describe(7, 1e-6).endswith("at step 7")


@pytest.mark.parametrize("name,s", [("straight", 0.03), ("arc", 0.047), ("spline", 0.05)])
def test_margin_rate_matches_the_lateral_rows_by_finite_difference(tools, incision, name, s):
    """d(margin)/dt = -g . xi with g the norm-rate row that the UCM rows linearise: the
    monitor and the rows grade the same quantity, with the same sign."""
    tool, pose, snap = _snap(tools, incision, name, s, lateral=1.1e-3)
    c = UCMCone(incision)
    rng = np.random.default_rng(3)
    for _ in range(5):
        xi = np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.2, 3)])

        def margin(p: Pose) -> float:
            return c.margin(_state(tool, p)).margin

        num = (margin(pose.moved(xi, H)) - margin(pose.moved(xi, -H))) / (2 * H)
        assert -(snap.norm_rate @ xi) == pytest.approx(num, rel=1e-5, abs=1e-10)


def test_stroke_margin_names_the_worst_joint_and_its_side():
    lim = JointLimits(np.full(3, -1.0), np.full(3, 1.0), np.ones(3))
    strokes = JointStrokes(lim, "m")
    m = strokes.margin_at(np.array([0.2, 1.0 + 3e-6, -0.5]))
    assert (m.quantity, m.bound_name) == ("q[1]", "q_max")
    assert m.margin == pytest.approx(-3e-6)
    m = strokes.margin_at(np.array([-0.9999, 0.0, 0.5]))
    assert (m.quantity, m.bound_name, m.margin > 0) == ("q[0]", "q_min", True)


# -- preconditions ----------------------------------------------------------------------


def test_a_tool_whose_tip_stops_short_of_the_hole_is_not_through_it(tools, incision):
    """The case of issue 10: O_r beyond the tip, along the tip's own direction. Its in-plane
    lateral vector is 0, yet the tool is not through the hole."""
    tool = tools["straight"]
    tip_dir = tool.tangent(tool.length)
    x_e = tool.tip + 2e-3 * tip_dir  # O_r 2 mm beyond the tip, on the axis
    R = np.eye(3)
    pose = Pose(R, incision.centre - R @ x_e)
    snap = snapshot(pose, tool, incision)
    assert snap.closest.clamped and np.linalg.norm(snap.plane_d) < 1e-12
    mon = ConstraintMonitor(incision, [UCMCone(incision)])
    v = mon.check(_state(tool, pose), inside=True)
    assert v.precondition.startswith("tool not through the incision")
    assert "its tip, 2.000 mm from O_r" in v.precondition
    assert [m.constraint for m in v.breaches] == ["ucm"]  # 2 mm > d_max as well


def test_a_jump_of_the_closest_point_is_a_precondition_failure(tools, incision):
    """O_r did not move in R_e, yet the closest point is 17 mm further along the tool: two
    branches are (nearly) as close, so the point is not unique."""
    tool, pose, snap = _snap(tools, incision, "arc", 0.047, lateral=0.5e-3)
    mon = ConstraintMonitor(incision, [UCMCone(incision)])
    assert mon.check(_state(tool, pose), inside=True).precondition == ""
    moved = snap.array.copy()
    moved[kg.CP] -= 0.017  # the closest point's arc length
    jumped = Snapshot(snap.pose, moved, snap.tip)
    state = _state(tool, pose)
    state.main._snaps[id(incision)] = (incision, jumped)  # the same pose, another branch
    why = mon.check(state, inside=True).precondition
    assert why.startswith("closest point not unique: it jumped from s = 47.000 mm"), why
    mon.reset()  # no history, no jump
    assert mon.check(state, inside=True).precondition == ""


@pytest.mark.parametrize(
    "J,expected",
    [
        (np.eye(6), ""),
        (np.diag([1, 1, 1, 1, 1, 1e-12]), "singular"),
        (np.full((6, 6), np.nan), "not finite"),
    ],
)
def test_jacobian_problems(J, expected):
    got = jacobian_problem(J)
    assert (expected in got) if expected else got == ""


# -- limits and progress ----------------------------------------------------------------


def test_limiting_joints_finds_active_speed_and_stroke_bounds():
    lim = JointLimits(np.zeros(3), np.ones(3), np.full(3, 0.1))
    q = np.array([0.5, 0.999, 0.5])
    got = limiting_joints(q, np.array([0.1, 0.1, 0.01]), lim, 0.01)
    assert Limiter(0, "speed", "upper") in got and Limiter(1, "stroke", "upper") in got
    assert all(x.joint != 2 for x in got)


def test_limiter_watch_follows_a_change_of_limits():
    """The watch prepares a robot's bounds once, and again when the limits object changes."""
    watch = LimiterWatch()
    q, qdot = np.array([0.5, 0.999, 0.5]), np.array([0.1, 0.1, 0.01])
    wide = JointLimits(np.full(3, -9.0), np.full(3, 9.0), np.full(3, 9.0))
    narrow = JointLimits(np.zeros(3), np.ones(3), np.full(3, 0.1))
    assert watch(q, qdot, wide, 0.01) == ()
    assert list(watch(q, qdot, narrow, 0.01)) == limiting_joints(q, qdot, narrow, 0.01) != []
    assert watch(q, qdot, wide, 0.01) == ()


def test_progress_watch_stops_a_stall_and_names_what_limits_it():
    w = ProgressWatch(no_progress_s=1.0, v_tis=2e-3, path_length=0.05)
    lim = [Limiter(4, "stroke", "upper")]
    reasons = [w.update(1e-4, 0.01 * k, lim) for k in range(150)]
    first = next(i for i, r in enumerate(reasons) if r)
    assert first == 100  # 1 s at 0.01 s a step
    assert reasons[first].startswith("no progress for 1.0 s at s = 0.100 mm of 50.000 mm")
    assert "the stroke of joint 4 (upper) in 100 % of the steps" in reasons[first]


def test_progress_watch_counts_each_limiter_over_the_steps_that_reached_it():
    """Steps are counted by their set of limiters; a reason counts each limiter over every
    set it is in: since the last progress (the first step), joint 1 in 3 of 4 steps and
    joint 2 in 2; over the whole phase 4 and 2 of 5. Joint 3's one step is third."""
    w = ProgressWatch(no_progress_s=0.04, v_tis=2e-3, path_length=0.05)
    a, b = Limiter(1, "speed", "upper"), Limiter(2, "stroke", "lower")
    c = Limiter(3, "speed", "lower")
    steps = [(a,), (a, b), [a], (c, b), (a,)]
    reasons = [w.update(1e-4, 0.01 * k, lims) for k, lims in enumerate(steps)]
    assert reasons[:4] == ["", "", "", ""]
    assert reasons[4].endswith(
        "limited by the speed of joint 1 (upper) in 75 % of the steps, "
        "then the stroke of joint 2 (lower) in 50 % of the steps"
    )
    assert w.summary() == (
        "limited by the speed of joint 1 (upper) in 80 % of the steps, "
        "then the stroke of joint 2 (lower) in 40 % of the steps"
    )


def test_progress_watch_reports_equal_counts_in_the_order_first_seen():
    """Over the phase two limiters in as many steps: the one seen first is named first, as
    a Counter of the steps' sets ranked them; the stall (after the first step's progress)
    counts its own steps. A reset empties the counts in place (the compiled step holds the
    watch's vector)."""
    w = ProgressWatch(no_progress_s=0.02, v_tis=2e-3, path_length=0.05, joints=6)
    a, b = Limiter(5, "speed", "lower"), Limiter(0, "stroke", "upper")
    reasons = [w.update(1e-4, 0.01 * k, lims) for k, lims in enumerate([(a,), (b,), (b, a)])]
    assert reasons[2].endswith(
        "limited by the stroke of joint 0 (upper) in 100 % of the steps, "
        "then the speed of joint 5 (lower) in 50 % of the steps"
    )
    assert w.summary() == (
        "limited by the speed of joint 5 (lower) in 67 % of the steps, "
        "then the stroke of joint 0 (upper) in 67 % of the steps"
    )
    state = w.state
    w.reset()
    assert w.state is state and w.summary().startswith("no joint limit was active")


def test_progress_watch_refuses_a_joint_it_does_not_have():
    w = ProgressWatch(no_progress_s=1.0, v_tis=2e-3, path_length=0.05, joints=3)
    with pytest.raises(ConfigError, match=r"^limiters: the speed of joint 3 \(upper\) is not"):
        w.update(0.0, 0.0, [Limiter(3, "speed", "upper")])


def test_progress_watch_is_quiet_while_the_path_advances():
    w = ProgressWatch(no_progress_s=0.5, v_tis=2e-3, path_length=0.05)
    assert not any(w.update(2e-3 * 0.01 * k, 0.01 * k, []) for k in range(300))


def test_safety_options_are_validated():
    with pytest.raises(ConfigError, match="safety.breach_tolerance_mm"):
        SafetyOptions(breach_tolerance=math.nan)
    with pytest.raises(ConfigError, match="safety.no_progress_s"):
        SafetyOptions(no_progress_s=0.0)
    with pytest.raises(ConfigError, match="safety.stop_on_breach"):
        load_scenario("ucm-word-6.3", ["safety.stop_on_breach=3"])


# -- the issue's cases: refused, kept, or stopped with a reason -------------------------


def _outcome(name: str, overrides: list[str], controller: str = "qp") -> str:
    """``refused`` (one-line ConfigError at load), ``kept`` (completed, 0 breaches) or
    ``stopped`` (not completed, with a reason that names a constraint or a precondition);
    anything else fails the test. The paper's controller may complete in breach, but every
    breached step is counted (``recorded``)."""
    try:
        sc = load_scenario(name, overrides)
        rec = run_scenario(sc, controller)
    except ConfigError as err:
        assert "\n" not in str(err) and str(err).startswith("start")
        return "refused"
    m = rec.metrics()
    bound = 0.0 if rec.mode == "rcm" else rec.d_max_m
    past = np.count_nonzero(rec.inside & (rec.lateral_m > bound + 1e-6))
    if controller == "paper":  # the baseline records its breaches, every one, and goes on
        assert m["breaches"]["by_constraint"].get(rec.mode, 0) >= past
        return "recorded"
    if m["completed"]:
        assert m["breaches"]["total"] == 0 and past == 0, (name, overrides, m["breaches"])
        return "kept"
    named = ("breached", "not through", "not unique", "no progress", "infeasible", "limit")
    assert any(w in m["reason"].lower() for w in named), m["reason"]
    return "stopped"


ISSUE_CASES = [
    ("ucm-word-6.3", ["incision.centre_mm=[3,0,0]"]),
    ("rcm-helix-6.2", ["incision.centre_mm=[5,0,0]"]),
    ("ucm-word-6.3", ["start.tip_offset_mm=[2,0,0]"]),
]
#: Cases like the issue's, not tuned on: other offsets, axes, tilts and scenarios.
SIMILAR_CASES = [
    ("ucm-word-6.3", ["incision.centre_mm=[0,-1.5,0]"]),
    ("ucm-word-6.3", ["start.tip_offset_mm=[0,0.9,0]"]),
    ("rcm-helix-6.2", ["start.tip_offset_mm=[0,0,0.5]"]),
    ("rcm-helix-6.2", ["start.tilt_deg=[0,2,0]"]),
    ("ucm-spiral-straight-7.3", ["incision.centre_mm=[0,0,-2]"]),
    ("ucm-spiral-curved-7.3", ["start.tilt_deg=[3,0,0]"]),
    ("ucm-word-6.3", ["gains.v_tis_mm_s=20", "max_time_s=6"]),
    ("rcm-spiral-7.2", ["gains.v_tis_mm_s=30", "max_time_s=4"]),
]


@pytest.mark.slow
@pytest.mark.parametrize("name,overrides", ISSUE_CASES + SIMILAR_CASES)
@pytest.mark.parametrize("controller", ["qp", "paper"])
def test_no_run_completes_with_a_breach(name, overrides, controller):
    _outcome(name, ["max_time_s=8", *overrides], controller)


def test_the_issues_offset_starts_are_refused_at_load_with_one_line(capsys):
    code = main(["run", "ucm-word-6.3", "--set", "start.tip_offset_mm=[2,0,0]", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and len(err) <= 300
    assert "start" in err and "not through the incision" in err


def test_a_qp_breach_stops_with_the_constraint_value_bound_and_step(tmp_path):
    """rcm-spiral-7.2 without second-order corrections drifts past 1 um: the monitor, not
    the solver's residual, stops it, and the record keeps the event."""
    sc = load_scenario("rcm-spiral-7.2", ["qp.corrections=0"])
    rec = run_scenario(sc, "qp")
    assert not rec.completed
    ev = [e for e in rec.events if e["kind"] == "breach"]
    assert ev and ev[0]["constraint"] == "rcm" and ev[0]["value"] > 1e-6
    assert f"at step {ev[0]['step']}" in rec.reason and rec.breach[-1]
    assert np.all(rec.residual[:-1] < 1e-6)  # the rows the solver saw were all held


def test_the_paper_controller_records_its_breaches_and_goes_on():
    sc = load_scenario("ucm-spiral-curved-7.3", ["gains.lambda=2", "max_time_s=20"])
    rec = run_scenario(sc, "paper")
    m = rec.metrics()
    assert m["breaches"]["by_constraint"].get("ucm", 0) > 0
    # the monitor and the record's own test of the true lateral agree, step by step
    ucm_steps = rec.breach & rec.inside & (rec.lateral_m > rec.d_max_m + 1e-6)
    fin = rec.meta.get("final_pose") or {}  # the pose after the last command counts too
    final = fin.get("phase") == "inside" and fin["lateral_m"] > rec.d_max_m + 1e-6
    assert np.count_nonzero(ucm_steps) + final == m["inside"]["ucm_violations"]
    assert "breached" not in m["reason"]


@pytest.mark.parametrize("controller", ["qp", "paper"])
def test_a_stalled_run_says_what_limits_it(controller):
    """A spiral the tool reaches but the hexapod cannot (12 mm radius, 35 mm deep): the run
    stops with its stalled progress and the limiting joint bound, never with only the time
    limit."""
    sc = load_scenario("ucm-spiral-straight-7.3", ["path.r_max_mm=12", "max_time_s=30"])
    rec = run_scenario(sc, controller)
    assert not rec.completed
    assert rec.reason.startswith("robot stopped: no progress for 2.0 s at s = "), rec.reason
    assert "limited by the stroke of joint" in rec.reason
    assert rec.t_s[-1] < 29.0
