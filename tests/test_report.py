"""The comparison report and the bench, as functions (their figures live in benchmarks/)."""

from __future__ import annotations

import copy
import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from qpucm.cli import _Bar
from qpucm.report import compare
from qpucm.report.bench import run_group
from qpucm.report.bench_report import ratios, render_markdown, targets
from qpucm.report.bench_rows import Budget, RowSpec, Scene
from qpucm.report.compare import Job, compare_main, run_job
from qpucm.report.markdown import UCM_QP_LAMBDA, collapse, headline
from qpucm.report.results import JobResult, metric
from qpucm.report.startup import _process
from qpucm.report.timing import run_in_turns
from qpucm.report.variants import plan_jobs, resolved_config
from qpucm.scenarios import load_scenario, prepare, run_scenario
from qpucm.sensing import make_sensor
from qpucm.simulation.simulator import Loop
from qpucm.viz.plots import plot_comparison


def test_compare_writes_report_metrics_and_plots(tmp_path, capsys):
    args = SimpleNamespace(scenario=["outside-6.1"], quick=True, out=str(tmp_path), jobs=1)
    assert compare_main(args, plot=plot_comparison) == 0
    report = (tmp_path / "report.md").read_text()
    assert "## outside-6.1" in report and "Machine:" in report
    out = capsys.readouterr().out
    assert "## outside-6.1" not in out and out.strip().endswith("s)")
    assert f"report: {tmp_path / 'report.md'}" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics and all(m["metrics"]["completed"] for m in metrics)
    png = (tmp_path / "plots" / "outside-6.1.png").read_bytes()
    assert png[:4] == b"\x89PNG"


def test_a_job_that_cannot_start_is_reported_not_raised():
    res = run_job(Job("ucm-word-6.3", "qp", "qp", 1.0, ("qp.ucm_form=cube",)))
    assert res.error and "qp.ucm_form" in res.error


def _bench_out(rows, **extra):
    out = {"machine": "m", "quick": True, "window_steps": 20, "cap_s": 10.0, "warmup_steps": 1,
           "interleave": "in turns", "per_step": rows, "scaling": [], "wall_6000_steps": [],
           "pink": [{"name": "pink.solve_ik", "note": "not installed"}], **extra}  # fmt: skip
    out["ratios"] = ratios(out)
    return out


def test_bench_rows_run_in_turns_and_render():
    scene = Scene("ideal", "ucm-word-6.3")
    pairs = (("daqp", "reference"), ("daqp", "compiled"), ("qpsolvers:daqp", "reference"))
    specs = [RowSpec(scene, "paper"), *(RowSpec(scene, "qp", s, e) for s, e in pairs)]
    rows = run_group(specs, Budget(window=20, cap_s=30.0, warmup=1), chunk=7, progress=False)
    for r in rows:
        assert r["steps"] == 20 and r["failures"] == 0 and not r["capped"]
        assert r["run"] == "window of 20: time limit (20 steps)" and len(r["samples_us"]) == 20
        assert r["step_us"]["median"] > 0 and 0 <= r["solve_share"] <= 1
    assert [r["engine"] for r in rows] == [None, "reference", "compiled", "reference"]
    out = _bench_out(rows)
    per = out["ratios"]["per_scene"]["ideal ucm-word-6.3"]
    assert per["best_native_compiled"] == "daqp"
    assert set(per["qpsolvers_over_native"]) == {"daqp (reference)", "daqp (compiled)"}
    md = render_markdown(out)
    assert "| ideal ucm-word-6.3 | qp | compiled | daqp |" in md and "not measured" in md
    assert "QUICK mode" in md and "first 20 steps" in md
    order = md.split("## Order of the solvers")[1].split("##")[0]
    reference = order.split("Compiled engine")[0]  # the paragraph follows the data
    named = re.findall(r"(\S+) (\d+) us \(", reference)
    by_median = sorted((rows[1], rows[3]), key=lambda r: r["step_us"]["median"])
    assert [n for n, _ in named] == [r["solver"] for r in by_median]
    assert [int(us) for _, us in named] == [round(r["step_us"]["median"]) for r in by_median]
    assert "## Targets" in md and "6,000-step run" in md


def test_a_row_past_its_cap_says_so_and_a_row_that_cannot_start_too():
    scene = Scene("ideal", "ucm-word-6.3")
    bad = RowSpec(scene, "qp", "daqp", "reference", ("qp.ucm_form=cube",))
    capped, broken = run_group(
        [RowSpec(scene, "qp", "daqp", "reference"), bad], Budget(None, cap_s=0.0, warmup=0),
        progress=False,
    )  # fmt: skip
    assert capped["capped"] and capped["run"].startswith("capped after 0 steps (0 s cap")
    assert capped["steps"] == 0
    assert broken["steps"] == 0 and "qp.ucm_form" in broken["run"]
    md = render_markdown(_bench_out([capped, broken]))
    assert "capped after 0 steps" in md and "Whole runs" not in md


def test_targets_say_met_or_not_met_with_the_figure():
    row = {"robot": "spacefab", "scene": "spacefab s", "controller": "qp", "solver": "daqp",
           "engine": "compiled", "steps": 5, "step_us": {"median": 20.0}, "outcome": "end of path",
           "run": "whole run: end of path"}  # fmt: skip
    slow = {**row, "step_us": {"median": 40.0}}
    for r, word in ((row, "met: 20"), (slow, "NOT met: 40")):
        got = {"quick": False, "per_step": [r]}
        t = targets(got, {"per_scene": {}})[0]
        assert t["text"].startswith(word) and "<= 30" in t["text"]
    assert targets({"per_step": []}, {"per_scene": {}})[0]["met"] is None


def test_interleaved_loops_match_one_whole_run():
    sc = load_scenario("ucm-word-6.3", ["max_time_s=0.5"])
    whole = run_scenario(sc, "qp", "daqp")
    ctrl, drive = prepare(sc, "qp", "daqp")
    loop = Loop(ctrl, drive, sc.dt, sc.max_time, sc.name, make_sensor(sc.sensing, sc.dt, sc.seed))
    while not loop.advance(7):
        pass
    rec = loop.finish()
    assert rec.steps == whole.steps == 50 and rec.reason == whole.reason
    np.testing.assert_array_equal(rec.q, whole.q)


def test_run_in_turns_rotates_and_finishes_every_loop():
    order = []

    class Counter:
        def __init__(self, name, steps):
            self.name, self.left = name, steps

        @property
        def done(self):
            return self.left <= 0

        def run_chunk(self, steps):
            order.append(self.name)
            self.left -= steps

    loops = [Counter("a", 4), Counter("b", 2), Counter("c", 6)]
    assert run_in_turns(loops, 2) == 3
    assert order == ["a", "b", "c", "c", "a", "c"] and all(lp.done for lp in loops)


def test_a_fresh_process_is_timed_and_its_stderr_read(tmp_path):
    got = _process("reference", str(tmp_path), timeout_s=120)
    assert got["ok"] and got["steps"] == 100 and got["wall_s"] > 0
    assert got["compiling_notice"] in (True, False)


def test_the_qp_keeps_its_margin_in_the_camera_variant():
    from qpucm.report.variants import CAMERA, CAMERA_MARGIN, extra_jobs

    cam = [j for j in extra_jobs(["ucm-word-6.3"], quick=False) if j.variant == "camera 20 Hz"]
    assert {j.label for j in cam} == {"paper", "qp", "qp soc"}
    for j in cam:
        assert CAMERA in j.overrides
        assert (CAMERA_MARGIN in j.overrides) == (j.controller == "qp")


# -- what the report says: synthetic runs, so every case is exact and fast ------------------


def _metrics(lateral_max=1.25, viol=0, completed=True, progress=1.0, reason="end of path",
             step_us=100.0, d_max=1.25, **extra):  # fmt: skip
    stats = {"median": 0.5, "mean": 0.5, "std": 0.1, "max": lateral_max}
    m = {
        "completed": completed, "reason": reason, "steps": 100, "dt_s": 0.01,
        "inside": {"rcm_angle_deg": stats, "lateral_mm": stats, "pf_error_mm": stats,
                   "ucm_violations": viol, "joint_limit_violations": 0},
        "step_time_us": {"median": step_us, "p99": 2 * step_us},
        "path_progress": progress, "d_bounds_mm": [1.0, d_max, 1.5], "stall_s_mm": 6.4,
    }  # fmt: skip
    for key, value in extra.items():  # "inside.path_skipped_mm" -> m["inside"]["path_skipped_mm"]
        *head, last = key.split(".")
        target = m
        for k in head:
            target = target.setdefault(k, {})
        target[last] = value
    return m


def _runs(label, controller, per_lam, scenario="ucm-word-6.3", variant=""):
    return [
        JobResult(Job(scenario, label, controller, lam, variant=variant), m)
        for lam, m in per_lam.items()
    ]


SAME = _metrics()
COLLAPSE_CASES = [
    # (runs, expected lambda groups, expected reason (substring) of the collapsed row)
    (_runs("qp", "qp", {0.1: SAME, 1.0: SAME, 10.0: SAME}), [(0.1, 1.0, 10.0)], UCM_QP_LAMBDA),
    (
        _runs("qp", "qp", {0.1: SAME, 1.0: SAME, 10.0: _metrics(lateral_max=1.2)}),
        [(0.1, 1.0), (10.0,)],
        UCM_QP_LAMBDA,
    ),
    (  # timings differ, nothing else: still identical
        _runs("paper", "paper", {0.1: SAME, 1.0: _metrics(step_us=250.0)}),
        [(0.1, 1.0)],
        "none of the metrics",
    ),
    (_runs("paper", "paper", {0.1: SAME, 1.0: _metrics(viol=3)}), [(0.1,), (1.0,)], ""),
    (  # same metrics but different variants are different rows
        _runs("qp", "qp", {1.0: SAME}) + _runs("qp", "qp", {1.0: SAME}, variant="v_tis x2"),
        [(1.0,), (1.0,)],
        "",
    ),
    (  # identical metrics but a different stop: not identical
        _runs("qp", "qp", {0.1: SAME, 1.0: _metrics(completed=False, reason="QP INFEASIBLE")}),
        [(0.1,), (1.0,)],
        "",
    ),
]


@pytest.mark.parametrize(("runs", "groups", "why"), COLLAPSE_CASES)
def test_rows_with_identical_metrics_collapse_with_the_reason(runs, groups, why):
    rows = collapse(runs)
    assert [row.lams for row in rows] == groups
    collapsed = [row for row in rows if len(row.lams) > 1]
    assert all(why and why in row.why for row in collapsed)
    text = "\n".join(headline(runs))
    for row in collapsed:
        assert f"| {row.lam_text} (identical¹) |" in text
        assert f"¹ Identical metrics (timings aside) for these λ: {row.why}." in text
    if not collapsed:
        assert "identical" not in text


def test_the_ucm_reason_is_only_given_for_the_qp_under_ucm():
    rcm = _metrics(d_max=0.0)
    rows = collapse(_runs("qp", "qp", {0.1: rcm, 1.0: copy.deepcopy(rcm)}, "rcm-helix-6.2"))
    assert len(rows) == 1 and rows[0].why != UCM_QP_LAMBDA


STOPPED = _metrics(
    completed=False, progress=0.33, reason="robot stopped: QP INFEASIBLE (solver daqp)"
)
HEADLINE_CASES = [
    # (metrics, cells the row must contain)
    (SAME, ["| 100 % | - |", "| 1.250 | 0 | - | - |"]),
    (STOPPED, ["| 33 % | robot stopped: QP INFEASIBLE (solver daqp) |"]),
    (_metrics(**{"breaches.total": 7, "inside.path_skipped_mm": 0.48}),
     ["| 0 | 7 | 0.480 | 100 % |"]),
    (_metrics(completed=False, progress=0.16, reason="time limit 120 s reached"), ["| 16 % |"]),
]  # fmt: skip


@pytest.mark.parametrize(("m", "cells"), HEADLINE_CASES)
def test_every_headline_row_carries_path_progress_and_stop(m, cells):
    (row,) = [ln for ln in headline(_runs("qp", "qp", {1.0: m})) if ln.startswith("| ucm-")]
    for cell in cells:
        assert cell in row
    assert row.count("robot stopped") <= 1


@pytest.mark.parametrize(
    ("keys", "expected"),
    [
        (("breaches", "total"), None),
        (("inside", "ucm_violations"), 0),
        (("inside", "x", "y"), None),
    ],
)
def test_metric_reads_missing_keys_as_none(keys, expected):
    assert metric(SAME, *keys) == expected


VARIANT_CASES = [
    # (scenario, variant, dropped?): Te 0.05 s is the base run where Te is already 0.05 s
    ("ucm-spiral-straight-7.3", "Te 0.05 s", True),
    ("ucm-word-6.3", "Te 0.05 s", False),
    ("ucm-word-6.3", "v_tis x2", False),
    ("ucm-word-6.3", "printed", True),  # = the base job "paper printed" at lambda 1
]


@pytest.fixture(scope="module")
def plan():
    return plan_jobs(["ucm-spiral-straight-7.3", "ucm-word-6.3"], quick=False)


@pytest.mark.parametrize(("scenario", "variant", "dropped"), VARIANT_CASES)
def test_variants_equal_to_an_earlier_run_are_dropped(plan, scenario, variant, dropped):
    jobs, gone = plan
    ran = [j for j in jobs if (j.scenario, j.variant) == (scenario, variant)]
    left_out = [d for d in gone if (d.job.scenario, d.job.variant) == (scenario, variant)]
    assert bool(left_out) == dropped and bool(ran) != dropped
    for d in left_out:
        assert (d.same_as.scenario, d.same_as.label, d.same_as.lam) == (
            d.job.scenario, d.job.label, d.job.lam)  # fmt: skip
    if dropped:
        assert f"- {scenario}, variant {variant}:" in "\n".join(headline([], gone))


@pytest.mark.parametrize(
    ("a", "b", "equal"),
    [
        (["Te_s=0.05"], [], True),  # the scenario's own value
        (["Te_s=5e-2"], ["Te_s=0.050"], True),  # two spellings
        (["Te_s=0.02"], [], False),
        (["gains.lambda=1"], ["gains.lambda=1.0"], True),
        (["qp.ucm_form=soc"], [], False),
    ],
)
def test_resolved_configuration_decides_equality(a, b, equal):
    name = "ucm-spiral-straight-7.3"
    same = resolved_config(load_scenario(name, a)) == resolved_config(load_scenario(name, b))
    assert same == equal


def _fake_run_jobs(jobs, n_jobs=0, progress=True):
    """Runs without simulation: the QP's metrics do not depend on lambda, the paper's do."""
    series = {
        "t_s": [0.0, 1.0],
        "rcm_angle_deg": [0, 0],
        "lateral_mm": [0, 1],
        "pf_error_mm": [0, 0],
    }
    out = []
    for j in jobs:
        m = _metrics() if j.controller == "qp" else _metrics(lateral_max=1.0 + j.lam / 100)
        out.append(JobResult(j, m, series))
    return out


def test_compare_prints_the_headline_and_the_report_path_only(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(compare, "run_jobs", _fake_run_jobs)
    args = SimpleNamespace(scenario=["ucm-word-6.3"], quick=False, out=str(tmp_path), jobs=1)
    assert compare_main(args) == 0
    out = capsys.readouterr().out.rstrip("\n").split("\n")
    report = (tmp_path / "report.md").read_text()
    assert out[0].startswith("## UCM at a glance") and "## ucm-word-6.3" not in out
    assert out[-1].startswith(f"report: {tmp_path / 'report.md'} (")
    table = [ln for ln in out if ln.startswith("| ucm-word-6.3 |")]
    assert "| qp | 0.1, 1, 10 (identical¹) |" in "\n".join(table)
    assert len(out) < len(report.splitlines()) / 2  # the headline, not the whole report
    assert "\n".join(out[:-1]).strip() in report
    assert not (tmp_path / "plots").exists() and "plots/" not in report  # no plot function


# -- the progress bar and the stop reason of real runs -----------------------------------------


@pytest.mark.parametrize(
    ("overrides", "completed", "reason"),
    [
        ([], True, "end of path"),
        (["qp.margin_mm=1.3"], False, "robot stopped: QP"),  # margin above d_max: infeasible
        (["gains.v_tis_mm_s=20", "max_time_s=1"], False, "time limit"),  # long before the end
    ],
)
def test_progress_reports_the_path_fraction_and_ends_at_100_percent(overrides, completed, reason):
    sc = load_scenario("ucm-word-6.3", ["controller=qp", *overrides])
    calls = []
    bar = _Bar()
    try:
        rec = run_scenario(sc, progress=lambda k, f: (calls.append((k, f)), bar(k, f)))
    finally:
        bar.close()
    assert rec.completed == completed and rec.reason.startswith(reason), rec.reason
    assert rec.reason.count("robot stopped") == reason.count("robot stopped")
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and all(0.0 <= f <= 1.0 for f in fractions)
    if completed:
        assert calls[-1] == (rec.steps, 1.0) and bar.bar.n == 100
    else:
        assert 1.0 not in fractions and bar.bar.n < 100
    if calls and not completed:  # the bar stops where the record says the run stopped
        assert fractions[-1] == pytest.approx(rec.metrics()["path_progress"], abs=1e-3)


def test_the_report_says_which_runs_skip_path_and_why():
    from qpucm.report.markdown import skipped_lines

    kept = _runs("qp", "qp", {1.0: _metrics(**{"inside.path_skipped_mm": 0.0})})
    lagging = _runs(
        "paper", "paper", {1.0: _metrics(**{"inside.path_skipped_mm": 5.1})}, "rcm-spiral-7.2"
    )
    stopped = _runs(
        "qp", "qp", {2.0: _metrics(completed=False, progress=0.3, reason="robot stopped: x",
                                   **{"inside.path_skipped_mm": 9.0})},
    )  # fmt: skip
    assert skipped_lines(kept)[-1].startswith("Every run came within 0.05 mm")
    text = "\n".join(skipped_lines(kept + lagging + stopped))
    assert "2 of 3 runs" in text
    assert (
        "| rcm-spiral-7.2 | - | paper | 1 | 5.100 | 1.250 | the tip ran up to 1.250 mm off" in text
    )
    assert "| ucm-word-6.3 | - | qp | 2 | 9.000 | 1.250 | stopped at 30% of the path" in text


def test_a_scenario_with_its_own_constraints_says_the_paper_has_no_equivalent():
    from qpucm.report.markdown import _extra_note

    assert (
        "no equivalent" in " ".join(_extra_note("ucm-canal"))
        and "canal" in _extra_note("ucm-canal")[0]
    )
    assert _extra_note("ucm-word-6.3") == []


def test_a_rows_turn_medians_split_its_steps_where_its_turns_ended():
    from qpucm.report.bench_rows import turn_medians_us

    steps_s = np.array([1e-6, 3e-6, 2e-6, 10e-6, 30e-6, 20e-6, 5e-6])
    assert turn_medians_us(steps_s, [3, 6, 7, 7]) == pytest.approx([2.0, 20.0, 5.0])
    assert turn_medians_us(steps_s, [100]) == pytest.approx([5.0])  # clamped to the steps


def test_the_open_engine_rows_time_a_user_constraint_on_the_compiled_step():
    from qpucm.report.bench import open_rows

    rows = open_rows(Budget(window=20, cap_s=60.0, warmup=1), chunk=7)
    assert [r["constraint"] for r in rows] == [
        "", "python half-space", "kernel half-space", "python half-space"
    ]  # fmt: skip
    assert [r["engine_used"] for r in rows] == ["compiled"] * 3 + ["reference"]
    assert all(r["steps"] == 20 and r["failures"] == 0 for r in rows)
    assert rows[1]["constraint_own_us"] > 0 and math.isnan(rows[2]["constraint_own_us"])
    assert all(0 < r["rest_us"] <= r["step_us"]["median"] * 1.5 for r in rows)
    out = _bench_out([], open_engine=rows)
    py = out["ratios"]["python_constraint_us"]
    assert py["extra"] == pytest.approx(
        py["step_with"] - py["step_without"] - py["own_rows_margin"]
    )
    md = render_markdown(out)
    assert "## The open engine" in md and "qp daqp (compiled) + kernel half-space" in md
    said = [t["target"] for t in out["ratios"]["targets"]]
    assert any("plain-Python half-space" in t for t in said)
