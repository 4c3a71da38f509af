"""No breach is hidden, and lowering safety is said aloud (issue 24, items 2 and 6).

The pose reached after the last command has no row of the record: its lateral distance
must still enter the figures that summarise the run (lateral max, UCM violations) when it
passed the bound, as its breach enters ``breaches``; the exit status says "breach"; the
summary line shows the breaches of either controller; a safety option that lowers safety
is named in a warning and in the run's JSON.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from qpucm.constraints.monitor import LOWERED_TOLERANCE, SafetyOptions
from qpucm.report.tables import run_summary
from qpucm.scenarios import load_scenario
from qpucm.scenarios.runner import prepare, run_prepared
from qpucm.simulation.record import (
    EXIT_BREACH,
    EXIT_COMPLETED,
    EXIT_STOPPED,
    UCM_VIOLATION_TOLERANCE_M,
    RunRecord,
    exit_status,
)
from qpucm.simulation.simulator import simulate
from qpucm.tasks import snapshot

#: The steps before the last command, and its sideways push (m) at the tool's frame.
LAST_STEP = 30
PUSH_M = 1.6e-3


def _pushed_run(push_m: float, controller: str = "qp") -> tuple[RunRecord, float]:
    """ucm-cone (ideal robot, d_max 1.25 mm) whose controller declares the task done at
    step LAST_STEP with a command that moves the tool ``push_m`` sideways in one period: the
    run completes, and only the final pose (which no step grades) may be in breach. Returns
    the record and the final pose's true lateral distance (m), measured here by the
    Python snapshot, independently of the simulator's probe."""
    sc = load_scenario("ucm-cone", ["max_time_s=2"])
    ctrl, drive = prepare(sc, controller)
    real_step = ctrl.step

    def step(q, seen=None):
        rec = real_step(q, seen)
        if ctrl.steps == LAST_STEP:
            # the ideal robot's qdot is the body twist (v, omega): x of R_e is across the
            # straight tool, whose axis is z
            rec.qdot = np.array([push_m / sc.dt, 0.0, 0.0, 0.0, 0.0, 0.0])
            rec.done = True
        return rec

    ctrl.step = step  # type: ignore[method-assign]
    record = simulate(ctrl, drive, sc.dt, sc.max_time, sc.name)
    final = snapshot(drive.robot.forward(drive.q), sc.tool, sc.incision).lateral
    return record, final


@pytest.fixture(scope="module")
def pushed() -> tuple[RunRecord, float]:
    return _pushed_run(PUSH_M)


@pytest.fixture(scope="module")
def clean() -> tuple[RunRecord, float]:
    return _pushed_run(0.0)


# -- the final pose enters every figure --------------------------------------------------


def test_a_final_pose_breach_enters_lateral_max_violations_and_breaches(pushed):
    rec, final = pushed
    assert rec.completed and rec.steps == LAST_STEP
    assert final > rec.d_max_m + 1e-4  # the construction: only the final pose is over
    assert np.all(rec.lateral_m[rec.inside] <= rec.d_max_m) and not rec.breach.any()
    m = rec.metrics()
    assert m["breaches"]["total"] == 1 and m["breaches"]["by_constraint"] == {"ucm": 1}
    assert m["inside"]["lateral_mm"]["max"] == pytest.approx(1e3 * final, rel=1e-9)
    assert m["inside"]["ucm_violations"] == 1
    steps = 1e3 * rec.lateral_m[rec.inside]  # the other figures stay the steps' own
    assert m["inside"]["lateral_mm"]["median"] == pytest.approx(float(np.median(steps)))
    assert rec.meta["final_pose"]["lateral_m"] == pytest.approx(final, rel=1e-9)
    assert exit_status(rec) == EXIT_BREACH


def test_a_final_pose_within_the_bound_changes_no_figure(clean):
    rec, final = clean
    assert rec.completed and final < rec.d_max_m
    m = rec.metrics()
    lateral = 1e3 * rec.lateral_m[rec.inside]  # the step rows alone, as before
    assert m["inside"]["lateral_mm"]["max"] == float(lateral.max())
    assert m["inside"]["lateral_mm"]["mean"] == pytest.approx(float(lateral.mean()), rel=1e-12)
    assert m["inside"]["ucm_violations"] == 0 and m["breaches"]["total"] == 0
    assert exit_status(rec) == EXIT_COMPLETED


def test_the_final_pose_survives_save_and_load(pushed, tmp_path):
    rec, _ = pushed
    back = RunRecord.load(rec.save(tmp_path / "r.npz"))
    assert back.metrics() == rec.metrics()


def test_the_summary_line_shows_the_final_pose_breach(pushed):
    rec, _ = pushed
    text = run_summary(rec.metrics())
    assert "UCM violations 1 | breaches 1 (ucm 1) |" in text
    assert "first breach: UCM breached: lateral" in text


# -- records built directly: the metrics code on known figures ---------------------------


def _record(lateral_mm, completed=True, final=None, breach_steps=(), mode="ucm"):
    n = len(lateral_mm)
    rec = RunRecord("s", "qp", None, 0.01, mode, 1e-3, 1.25e-3, 1.5e-3, completed=completed)
    rec.t_s = 0.01 * np.arange(n)
    rec.phase = np.ones(n, np.int8)
    rec.lateral_m = 1e-3 * np.asarray(lateral_mm, float)
    for name in ("rcm_angle_deg", "pf_error_m", "step_time_s"):
        setattr(rec, name, np.zeros(n))
    rec.limit_events = np.zeros(n, np.int32)
    rec.breach = np.zeros(n, bool)
    for k in breach_steps:
        rec.breach[k] = True
        rec.events.append({"step": k, "kind": "breach", "reason": f"at step {k}"})
        rec.meta.setdefault("breaches", {})[mode] = rec.meta.get("breaches", {}).get(mode, 0) + 1
    if final is not None:
        lateral, names = final
        rec.meta["final_pose"] = {"step": n, "phase": "inside", "lateral_m": 1e-3 * lateral,
                                  "breaches": names}  # fmt: skip
        for _ in names:
            rec.events.append({"step": n, "kind": "breach", "reason": "final", "final": True})
    return rec


def test_a_final_lateral_over_d_max_counts_once_as_a_violation():
    rec = _record([1.0, 1.2, 1.24], final=(1.2545, ["ucm"]))
    m = rec.metrics()["inside"]
    assert m["lateral_mm"]["max"] == pytest.approx(1.2545)
    assert m["ucm_violations"] == 1 and rec.metrics()["breaches"]["total"] == 1
    assert exit_status(rec) == EXIT_BREACH


def test_a_final_lateral_within_the_violation_tolerance_is_left_out():
    just = 1e3 * (1.25e-3 + 0.5 * UCM_VIOLATION_TOLERANCE_M)  # neither violation nor breach
    rec = _record([1.0, 1.2, 1.24], final=(just, []))
    m = rec.metrics()["inside"]
    assert m["lateral_mm"]["max"] == pytest.approx(1.24) and m["ucm_violations"] == 0
    assert exit_status(rec) == EXIT_COMPLETED


def test_an_rcm_final_breach_enters_the_lateral_max():
    rec = _record([0.0, 1e-4], final=(0.01, ["rcm"]), mode="rcm")
    m = rec.metrics()["inside"]
    assert m["lateral_mm"]["max"] == pytest.approx(0.01) and m["ucm_violations"] == 0
    assert exit_status(rec) == EXIT_BREACH


def test_a_final_pose_outside_or_a_stopped_robot_adds_nothing():
    rec = _record([1.0, 1.2], final=(2.0, []))
    rec.meta["final_pose"]["phase"] = "outside"
    assert rec.metrics()["inside"]["lateral_mm"]["max"] == pytest.approx(1.2)
    stopped = _record([1.0, 1.3], completed=False, breach_steps=[1])  # its last row is final
    assert stopped.metrics()["inside"]["lateral_mm"]["max"] == pytest.approx(1.3)
    assert stopped.metrics()["inside"]["ucm_violations"] == 1


@pytest.mark.parametrize(
    "record,status",
    [
        (_record([1.0, 1.2]), EXIT_COMPLETED),
        (_record([1.0, 1.2], completed=False), EXIT_STOPPED),
        (_record([1.0, 1.3], completed=False, breach_steps=[1]), EXIT_BREACH),
        (_record([1.0, 1.3], completed=True, breach_steps=[1]), EXIT_BREACH),
        (_record([1.0, 1.3]), EXIT_BREACH),  # a violation the monitor's tolerance let pass
    ],
    ids=["clean", "stopped short", "stopped on a breach", "completed with a breach", "violation"],
)
def test_exit_status(record, status):
    assert exit_status(record) == status
    assert (EXIT_COMPLETED, EXIT_STOPPED, EXIT_BREACH) == (0, 1, 3)


# -- the paper's controller: its breaches on the summary line ----------------------------


def test_the_summary_line_shows_the_paper_controllers_breaches():
    """Issue 24's ucm-two-walls with a tighter membrane: the paper's controller (which
    handles one incision) records its breaches of the membrane and goes on; its UCM
    violations (of the skin) stay 0, and the summary line must show the breaches."""
    membrane = (
        "{type: port, name: membrane, centre_mm: [0, 0, -8], normal: [0, 0, -1], d_max_mm: 0.6}"
    )
    sc = load_scenario("ucm-two-walls", ["max_time_s=3", f"constraints=[{membrane}]"])
    ctrl, drive = prepare(sc, "paper")
    rec = run_prepared(sc, ctrl, drive)
    m = rec.metrics()
    n = m["breaches"]["by_constraint"].get("membrane", 0)
    assert n > 0 and m["inside"]["ucm_violations"] == 0
    text = run_summary(m)
    assert f"UCM violations 0 | breaches {m['breaches']['total']} (membrane {n}) |" in text
    assert "first breach: MEMBRANE breached" in text
    assert "safety lowered" not in text  # the paper's default is not a lowering
    assert m["safety"]["lowered"] == [] and m["safety"]["stop_on_breach"] is False
    assert exit_status(rec) == EXIT_BREACH


def test_the_summary_line_of_an_old_record_without_breaches_says_so():
    m = _record([1.0]).metrics()
    del m["breaches"]
    assert "breaches -" in run_summary(m)


# -- lowering safety is said aloud -------------------------------------------------------


def test_default_safety_is_not_lowered():
    assert SafetyOptions().lowered() == [] and SafetyOptions().warning() == ""
    assert SafetyOptions(stop_on_breach=True).lowered() == []
    assert SafetyOptions(breach_tolerance=LOWERED_TOLERANCE).lowered() == []  # 0.01 mm


@pytest.mark.parametrize(
    "overrides,phrase",
    [
        (["safety.stop_on_breach=false"], "stop_on_breach is false"),
        (["safety.breach_tolerance_mm=10"], "breach_tolerance_mm is 10 "),
        (["safety.breach_tolerance_mm=0.011"], "breach_tolerance_mm is 0.011 "),
        (["safety.check_jacobian=false"], "check_jacobian is false"),
    ],
)
def test_a_lowering_is_named_in_one_warning_line(overrides, phrase):
    sc = load_scenario("ucm-cone", overrides)
    lowered = sc.safety.lowered()
    assert len(lowered) == 1 and phrase in lowered[0]
    warning = sc.safety.warning()
    assert warning.startswith("safety lowered: ") and phrase in warning and "\n" not in warning


def test_two_lowerings_share_the_warning_line():
    sc = load_scenario("ucm-cone", ["safety.stop_on_breach=false", "safety.breach_tolerance_mm=10"])
    w = sc.safety.warning()
    assert "stop_on_breach is false" in w and "breach_tolerance_mm is 10" in w and "\n" not in w


def test_a_lowered_run_records_it_in_its_json_and_summary():
    sc = load_scenario(
        "ucm-cone",
        ["max_time_s=0.05", "safety.stop_on_breach=false", "safety.breach_tolerance_mm=10"],
    )
    ctrl, drive = prepare(sc, "qp")
    rec = run_prepared(sc, ctrl, drive)
    m = json.loads(json.dumps(rec.metrics()))
    safety = m["safety"]
    assert safety["breach_tolerance_mm"] == pytest.approx(10.0)
    assert safety["stop_on_breach"] is False and safety["check_jacobian"] is True
    assert safety["lowered"] == sc.safety.lowered() and len(safety["lowered"]) == 2
    assert "safety lowered: stop_on_breach is false" in run_summary(m)


def test_a_default_qp_run_records_its_safety_unlowered():
    sc = load_scenario("ucm-cone", ["max_time_s=0.05"])
    ctrl, drive = prepare(sc, "qp")
    m = run_prepared(sc, ctrl, drive).metrics()
    assert m["safety"] == {"lowered": [], "breach_tolerance_mm": pytest.approx(1e-3),
                           "stop_on_breach": True, "check_jacobian": True}  # fmt: skip


def test_an_rcm_final_breach_is_a_breach_not_a_ucm_violation():
    """An RCM incision's bound is 0 (Incision(..., "rcm").d_max): a final pose 2 mm off the
    centre raises the lateral max and is a breach (exit 3), but no UCM violation (the steps'
    count for RCM is 0 too)."""
    from qpucm.geometry.incision import Incision

    rec = _record([0.0, 1e-4], final=(2.0, ["rcm"]), mode="rcm")
    rec.d_max_m = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "rcm").d_max
    m = rec.metrics()["inside"]
    assert m["lateral_mm"]["max"] == pytest.approx(2.0)
    assert m["ucm_violations"] == 0
    assert exit_status(rec) == EXIT_BREACH
