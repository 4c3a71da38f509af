"""The QP controller in closed loop: every hard constraint at every step, for every solver."""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.constraints.monitor import SafetyOptions
from qpucm.controllers.qp import QPController, QPOptions
from qpucm.exceptions import ConfigError, SolverNotFound
from qpucm.robots.base import JointLimits
from qpucm.robots.spacefab import SpaceFab
from qpucm.scenarios import load_scenario, prepare, run_scenario
from qpucm.scenarios.runner import run_prepared
from qpucm.solvers import available_solvers, known_solvers

# The solvers qpucm knows, installed or not: a missing one shows as a skip with its reason.
SOLVERS = [s for s in known_solvers() if not s.startswith("qpsolvers:")] + [
    "qpsolvers:proxqp",
    "qpsolvers:osqp",
    "qpsolvers:quadprog",
    "qpsolvers:clarabel",
]
CONE_SOLVERS = ("clarabel",)
TOL_M = 1e-6  # 1e-3 mm, the bound


def _needs(solver: str) -> None:
    if solver not in available_solvers():
        pytest.skip(f"solver {solver!r} is not installed here")


def _run(name: str, *overrides: str, solver: str | None = None):
    return run_scenario(load_scenario(name, list(overrides)), "qp", solver)


@pytest.mark.parametrize("solver", SOLVERS)
def test_ucm_bound_holds_at_every_step_for_each_solver(solver):
    _needs(solver)
    rec = _run("ucm-word-6.3", "max_time_s=12", solver=solver)
    assert rec.reason.startswith("time limit"), rec.reason  # ran the whole window, no stop
    inside = rec.inside
    assert inside.sum() > 1000
    assert np.all(rec.lateral_m[inside] <= rec.d_max_m + TOL_M), rec.lateral_m.max()
    assert rec.lateral_m[inside].max() > rec.d_max_m - 0.05e-3  # the bound was reached


@pytest.mark.parametrize("solver", SOLVERS)
def test_rcm_equality_holds_at_every_step_for_each_solver(solver):
    _needs(solver)
    rec = _run("rcm-helix-6.2", "max_time_s=10", solver=solver)
    assert np.all(rec.lateral_m[rec.inside] <= TOL_M), rec.lateral_m.max()


@pytest.mark.parametrize("form", ["polyhedral", "damper", "soc"])
@pytest.mark.parametrize(
    "name", ["ucm-word-6.3", "ucm-spiral-straight-7.3", "ucm-spiral-curved-7.3"]
)
def test_each_ucm_form_completes_with_zero_violations(name, form):
    m = _run(name, f"qp.ucm_form={form}").metrics()
    assert m["completed"], m["reason"]
    assert m["inside"]["ucm_violations"] == 0
    bound = load_scenario(name).incision.d_max * 1e3
    assert m["inside"]["lateral_mm"]["max"] <= bound + 0.001
    assert m["inside"]["joint_limit_violations"] == 0


def test_rcm_on_the_hexapod_spiral_within_a_micrometre():
    m = _run("rcm-spiral-7.2").metrics()
    assert m["completed"], m["reason"]
    assert m["inside"]["lateral_mm"]["max"] <= 0.001


def test_first_order_rows_alone_drift_on_the_hexapod_spiral():
    """Without the second-order correction the linearisation error is about 10 um here,
    so the correction is what holds RCM to 1 um (and this test can see it go): the monitor
    stops the drifting run at its first breach; recording only, it drifts past 3 um."""
    m = _run("rcm-spiral-7.2", "qp.corrections=0").metrics()
    assert not m["completed"] and "RCM breached" in m["reason"], m["reason"]
    assert m["breaches"]["by_constraint"] == {"rcm": 1}
    m = _run("rcm-spiral-7.2", "qp.corrections=0", "safety.stop_on_breach=false").metrics()
    assert m["inside"]["lateral_mm"]["max"] > 0.003 and m["breaches"]["total"] > 100


def test_limits_respected_where_the_paper_failed():
    paper = run_scenario(load_scenario("ucm-spiral-curved-7.3", ["gains.lambda=2"]), "paper")
    assert paper.metrics()["inside"]["joint_limit_violations"] > 0
    m = _run("ucm-spiral-curved-7.3", "gains.lambda=2").metrics()
    assert m["completed"] and m["inside"]["joint_limit_violations"] == 0


def test_lexicographic_mode_holds_constraints_and_follows_the_path():
    lex = _run("ucm-word-6.3", "qp.hierarchy=lexicographic", "max_time_s=12")
    wtd = _run("ucm-word-6.3", "max_time_s=12")
    assert np.all(lex.lateral_m[lex.inside] <= lex.d_max_m + TOL_M)
    pf_lex = np.median(lex.pf_error_m[lex.inside])
    pf_wtd = np.median(wtd.pf_error_m[wtd.inside])
    assert pf_lex <= 1.1 * pf_wtd + 1e-6


@pytest.mark.slow
def test_word_path_following_comes_first_and_visits_the_whole_path():
    """Issue 10: on ucm-word-6.3 the QP's PF median is no worse than the paper's (the
    regulariser used to bend it to 2.3 um against 1.45 um), and neither controller skips the
    out-and-back tail of the "C" (0.86 mm skipped before the projection was made continuous)."""
    sc = load_scenario("ucm-word-6.3")
    qp, paper = run_scenario(sc, "qp").metrics(), run_scenario(sc, "paper").metrics()
    assert qp["completed"] and paper["completed"], (qp["reason"], paper["reason"])
    pf_qp = qp["inside"]["pf_error_mm"]["median"]
    assert pf_qp <= paper["inside"]["pf_error_mm"]["median"]
    assert pf_qp < 1.6e-3  # mm: at 2.3e-3 the regulariser is back in charge
    assert qp["inside"]["ucm_violations"] == 0
    for m in (qp, paper):
        assert m["inside"]["path_skipped_mm"] <= 0.05, m["controller"]


def test_curvature_feedforward_lowers_the_path_error_on_the_helix():
    base = _run("rcm-helix-6.2", "max_time_s=15")
    ff = _run("rcm-helix-6.2", "max_time_s=15", "qp.feedforward=true")
    sel = base.inside & (base.s_path_m > 0.016)
    sel_ff = ff.inside & (ff.s_path_m > 0.016)
    assert np.median(ff.pf_error_m[sel_ff]) < 0.5 * np.median(base.pf_error_m[sel])


def test_straight_tool_roll_stays_bounded():
    rec = _run("rcm-helix-6.2", "max_time_s=8")
    roll_rate = np.abs(rec.twist[:, 4])  # omega about R_e's y, the shaft
    assert roll_rate.max() < 1e-3  # rad/s


class _CrawlingHexapod(SpaceFab):
    """The hexapod with actuators too slow for any useful motion."""

    @property
    def limits(self) -> JointLimits:
        lim = super().limits
        return JointLimits(lim.q_min, lim.q_max, np.full(6, 1e-9))


def _crawling(*overrides: str):
    """A hexapod too slow to correct a tilted start (0.6 mm off RCM, refused at load, so
    built with ``valid_start=False``; the monitor records and lets the QP decide)."""
    sc = load_scenario("rcm-spiral-7.2", ["start.tilt_deg=[1, 0, 0]", *overrides])
    fast, drive = prepare(sc, "qp", valid_start=False)
    slow = _CrawlingHexapod()
    slow.place(fast.robot.forward(fast.robot.home()))
    assert isinstance(fast, QPController)
    safety = SafetyOptions(stop_on_breach=False)
    args = (slow, sc.tool, sc.incision, sc.path, sc.gains, "inside", fast.options, sc.dt, safety)
    drive.robot = slow
    return sc, QPController(*args), drive


def test_infeasible_qp_stops_the_robot_with_the_solver_status():
    sc, ctrl, drive = _crawling("max_time_s=1")
    rec = run_prepared(sc, ctrl, drive)
    assert not rec.completed
    assert rec.reason.startswith("robot stopped: QP"), rec.reason
    stops = [e for e in rec.events if e["kind"] == "stop"]
    assert stops and "QP" in stops[0]["reason"]
    assert rec.steps == 1 and np.all(rec.qdot[-1] == 0.0)


def test_slack_keeps_going_and_records_its_size():
    sc, ctrl, drive = _crawling("max_time_s=0.5", "qp.on_infeasible=slack")
    rec = run_prepared(sc, ctrl, drive)
    assert rec.reason.startswith("time limit"), rec.reason
    assert np.all(rec.slack > 0.0)
    assert np.all(np.abs(rec.qdot) <= 1e-9 * (1 + 1e-6))


def test_measured_pose_is_used_instead_of_forward_kinematics():
    sc = load_scenario("rcm-helix-6.2")
    ctrl, drive = prepare(sc, "qp")
    pose = drive.robot.forward(drive.q)
    a = ctrl.step(drive.q).qdot
    ctrl.reset()
    b = ctrl.step(drive.q, pose).qdot
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_bad_options_and_unknown_solver_are_clear_errors():
    with pytest.raises(ConfigError, match="qp.ucm_form"):
        load_scenario("ucm-word-6.3", ["qp.ucm_form=sphere"])
    with pytest.raises(ConfigError, match="qp.bogus: unknown key"):
        load_scenario("ucm-word-6.3", ["qp.bogus=1"])
    with pytest.raises(SolverNotFound, match="no-such-solver"):
        _run("ucm-word-6.3", solver="no-such-solver")
    with pytest.raises(ConfigError, match="clarabel"):
        _run("ucm-word-6.3", "qp.ucm_form=soc", solver="daqp")
    with pytest.raises(ConfigError, match="qp.engine"):
        load_scenario("ucm-word-6.3", ["qp.engine=fast"])
    with pytest.raises(ConfigError, match="qp.engine"):
        QPOptions(engine="fast")


def test_the_scenario_chooses_the_engine():
    for engine in ("reference", "compiled"):
        ctrl, _ = prepare(load_scenario("ucm-word-6.3", [f"qp.engine={engine}"]), "qp")
        assert ctrl.options.engine == engine


def test_readme_example_runs():
    """The five-line loop of the README, executed as written."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## In your own loop.*?```python\n(.*?)```", readme, re.S)
    assert block, "the README lost its example"
    scope: dict = {}
    exec(block.group(1), scope)  # noqa: S102 - our own README
    rec = scope["rec"]
    assert rec.done and not rec.stop, rec.reason


@pytest.mark.parametrize("bad", ["0.01", 0.0, -0.01, float("nan"), float("inf"), True, None])
def test_a_period_that_is_not_a_positive_number_is_refused(bad):
    """Both controllers' ``dt`` is checked when set (the compiled step hands it to its kernel
    unchecked), with a one-line error that names the field."""
    for controller in ("qp", "paper"):
        ctl, _ = prepare(load_scenario("ucm-word-6.3"), controller)
        with pytest.raises(ConfigError, match=r"^dt: must be a finite period > 0 s, got "):
            ctl.dt = bad
        assert ctl.dt == load_scenario("ucm-word-6.3").dt  # left as it was
    ctl.dt = np.float32(0.005)
    assert ctl.dt == pytest.approx(0.005) and type(ctl.dt) is float
