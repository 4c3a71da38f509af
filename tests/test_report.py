"""The comparison report and the bench, as functions (their figures live in benchmarks/)."""

from __future__ import annotations

import json
from types import SimpleNamespace

from qpucm.report.bench import _timed_run, ratios, render_markdown
from qpucm.report.compare import Job, compare_main, run_job


def test_compare_writes_report_metrics_and_plots(tmp_path):
    args = SimpleNamespace(scenario=["outside-6.1"], quick=True, out=str(tmp_path), jobs=1)
    assert compare_main(args) == 0
    report = (tmp_path / "report.md").read_text()
    assert "## outside-6.1" in report and "Machine:" in report
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics and all(m["metrics"]["completed"] for m in metrics)
    png = (tmp_path / "plots" / "outside-6.1.png").read_bytes()
    assert png[:4] == b"\x89PNG"


def test_a_job_that_cannot_start_is_reported_not_raised():
    res = run_job(Job("ucm-word-6.3", "qp", "qp", 1.0, ("qp.ucm_form=cube",)))
    assert res.error and "qp.ucm_form" in res.error


def test_bench_rows_and_markdown():
    row = _timed_run("ucm-word-6.3", (), "qp", "daqp", 20)
    assert row["steps"] == 20 and row["failures"] == 0
    assert row["step_us"]["median"] > 0 and len(row["samples_us"]) == 20
    per = [
        {"robot": r, "scenario": "s", "controller": c, "solver": s, **row}
        for r in ("ideal", "spacefab", "panda")
        for c, s in (("paper", None), ("qp", "daqp"), ("qp", "qpsolvers:daqp"))
    ]
    out = {"machine": "m", "steps_per_row": 20, "per_step": per, "scaling": [],
           "wall_6000_steps": [{"controller": "paper", "solver": None, "steps": 1, "wall_s": 1.0}],
           "pink": [{"name": "pink.solve_ik", "note": "not installed"}]}  # fmt: skip
    out["ratios"] = ratios(out)
    assert out["ratios"]["ideal"]["best_native"] == "daqp"
    md = render_markdown(out)
    assert "| ideal | qp | daqp |" in md and "not measured" in md


def test_the_qp_keeps_its_margin_in_the_camera_variant():
    from qpucm.report.variants import CAMERA, CAMERA_MARGIN, extra_jobs

    cam = [j for j in extra_jobs(["ucm-word-6.3"], quick=False) if j.variant == "camera 20 Hz"]
    assert {j.label for j in cam} == {"paper", "qp", "qp soc"}
    for j in cam:
        assert CAMERA in j.overrides
        assert (CAMERA_MARGIN in j.overrides) == (j.controller == "qp")
