"""``qpucm bench``'s rows of several instruments and of the anatomy (issue 27): the rows are
produced with their keys for a tiny budget, the coupled rows step as ``MultiRun.run`` does,
the timed obstacle constraint is the plain one, and the figures and targets follow the rows.
Nothing here asserts a timing (timings are the bench's business, never the tests')."""

from __future__ import annotations

import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import qpucm.report.bench as bench
from qpucm.anatomy import SphereObstacle
from qpucm.constraints.clearance import ObstacleClearance
from qpucm.geometry.se3 import Pose
from qpucm.geometry.tools import StraightTool
from qpucm.instruments.run import MultiRun
from qpucm.report.bench_instruments import (
    MESH_ROWS,
    QUERY_CALLS,
    TWO_ROWS,
    TimedObstacleClearance,
    _Periods,
    instrument_figures,
    instrument_rows,
)
from qpucm.report.bench_report import instrument_targets, ratios, render_markdown
from qpucm.report.bench_rows import Budget
from qpucm.scenarios.instruments import load_multi_scenario
from qpucm.tasks.state import State

WINDOW = 12


@pytest.fixture(scope="module")
def rows():
    return instrument_rows(Budget(window=WINDOW, cap_s=60.0, warmup=1), chunk=5)


def test_every_row_runs_its_window_and_says_its_engine(rows):
    assert [r["label"] for r in rows] == [s.label for s in (*TWO_ROWS, *MESH_ROWS)]
    assert [r["group"] for r in rows] == ["two_instruments"] * 5 + ["mesh"] * 2
    for r in rows:
        assert r["steps"] == WINDOW and r["outcome"] == "window", r["run"]
        assert r["step_us"]["median"] > 0 and len(r["turn_medians_us"]) == 3  # 5 + 5 + 2
        assert 0 < r["solve_us"] < r["step_us"]["median"] * 1.5
    coupled, coupled_ref, ref, auto, fast, mesh, bare = rows
    for c in (coupled, coupled_ref):
        assert c["instruments"] == 2 and c["periods"] == WINDOW and c["pair_grading_us"] > 0
    # the coupled QP on both engines; the cone canal is a plug-in: auto runs the compiled step
    assert [r["engine_used"] for r in rows] == ["compiled", "reference", "reference"] + [
        "compiled"
    ] * 4
    assert not auto.get("engine_note") and auto["constraints"] == ["cone"]
    assert fast["constraints"] == [] and bare["constraints"] == []
    assert mesh["constraints"] == ["vessel"] and mesh["triangles"] == 20000


def test_the_mesh_row_times_its_constraint_and_coal_alone(rows):
    mesh = rows[5]
    assert 0 < mesh["distance_us"] <= mesh["constraint_own_us"] < mesh["step_us"]["median"] * 2
    assert mesh["queries_per_step"] >= 1  # at least the grading's query each step
    query = mesh["coal_query"]
    assert query["calls"] == QUERY_CALLS and 0 < query["median_us"] <= query["p90_us"]
    assert "coal_query" not in rows[6] and "constraint_own_us" not in rows[6]


def test_the_figures_are_the_rows_medians(rows):
    figs = instrument_figures(rows)
    two, mesh = figs["two_instruments"], figs["mesh"]
    med = [r["step_us"]["median"] for r in rows]
    assert two["coupled_over_one_reference"] == pytest.approx(med[1] / med[2])
    assert two["coupled_compiled_over_reference"] == pytest.approx(med[0] / med[1])
    assert two["one_fast_with_canal"]  # auto compiled the instrument with its canal
    assert two["coupled_over_one_fast"] == pytest.approx(med[0] / med[3])
    assert two["coupled_engine"] == "compiled" and two["one_compiled_engine"] == "compiled"
    assert mesh["adds_us"] == pytest.approx(med[5] - med[6])
    assert mesh["engine_plumbing_us"] == pytest.approx(
        mesh["adds_us"] - rows[5]["constraint_own_us"]
    )
    assert mesh["coal_query_median_us"] == rows[5]["coal_query"]["median_us"]


def _fake(group, step_us, **keys):
    return {"group": group, "steps": 10, "step_us": {"median": step_us}, "coupled": False,
            "canals": True, "obstacles": True, "engine_used": "compiled", **keys}  # fmt: skip


@pytest.mark.parametrize(("coupled_us", "met"), [(120.0, True), (130.0, False)])
def test_the_two_instrument_target_is_met_at_2_5_times_the_fast_single_step(coupled_us, met):
    got = [
        _fake("two_instruments", coupled_us, coupled=True, engine="compiled"),
        _fake("two_instruments", 700.0, coupled=True, engine="reference"),
        _fake("two_instruments", 900.0, engine="reference"),
        _fake("two_instruments", 50.0, engine="compiled", canals=False),
        _fake("mesh", 40.0 + (90.0 if met else 110.0), triangles=20000),
        _fake("mesh", 40.0, obstacles=False),
    ]
    two, mesh = instrument_targets({"instruments": instrument_figures(got)})
    assert two["figure"] == pytest.approx(coupled_us / 50.0) and two["met"] is met
    assert mesh["figure"] == pytest.approx(90.0 if met else 110.0) and mesh["met"] is met
    assert "coupled QP on the compiled step" in two["target"]
    assert "20,000 triangles" in mesh["target"]


def test_targets_not_measured_without_the_rows():
    said = instrument_targets({})
    assert [t["met"] for t in said] == [None, None]
    assert all("not measured" in t["text"] for t in said)


def test_the_coupled_rows_periods_step_as_multirun_run_does():
    ms = load_multi_scenario("endonasal-2")
    ms = dataclasses.replace(ms, max_time=WINDOW * ms.dt)
    whole = MultiRun(ms, "coupled").run()
    periods = _Periods(MultiRun(ms, "coupled"))
    assert periods.advance(5, math.inf) == 5 and periods.advance(100, math.inf) == WINDOW - 5
    assert periods.ended()
    for name, loop in zip(periods.run.names, periods.run.loops, strict=True):
        got, want = loop.finish(), whole.runs[name]
        assert got.steps == want.steps == WINDOW
        np.testing.assert_array_equal(got.q, want.q)
    distances = [[d for d, _, _ in s] for s in periods.run.series]
    for trace, mine in zip(whole.pairs, distances, strict=True):
        np.testing.assert_array_equal(trace.distance_m, mine)


def _state(z_m: float, t: float = 0.0) -> State:
    """A 10 mm straight tool along world -z from (0, 0, z_m); the ideal robot's J = I6."""
    R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # R_e's +y along world -z
    pose = Pose(R, np.array([0.0, 0.0, z_m]))
    return State.single(StraightTool(0.01, 1e-3), np.zeros(6), pose, np.eye(6), 0.01, t=t)


def test_the_timed_obstacle_clearance_is_the_plain_one_and_counts_coal_queries():
    sphere = SphereObstacle("ball", np.array([0.004, 0.0, -0.005]), 0.002, 0.0003)
    plain, timed = ObstacleClearance(sphere, eta=5.0), TimedObstacleClearance(sphere, eta=5.0)
    state = _state(0.0)
    a, b = plain.rows(state), timed.rows(state)
    np.testing.assert_array_equal(a.M, b.M)
    np.testing.assert_array_equal(a.v, b.v)
    assert plain.margin(state).margin == timed.margin(state).margin
    assert timed.queries == 1 and timed.own_s > 0 and 0 < timed.distance_s <= timed.own_s
    timed.margin(_state(-0.001))  # another state: coal again
    assert timed.queries == 2


def test_bench_instruments_writes_its_markdown_and_json(rows, tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "instrument_rows", lambda budget, chunk: rows)
    args = SimpleNamespace(quick=True, out=str(tmp_path / "b.md"), json=str(tmp_path / "b.json"),
                           instruments=True, cap_s=None)  # fmt: skip
    assert bench.bench_main(args) == 0
    md = (tmp_path / "b.md").read_text()
    assert md.startswith("# qpucm bench --instruments") and "Machine: " in md
    assert "Start-up" not in md  # no start-up section here, so no word of one
    assert "## Several instruments and the anatomy" in md and "| mesh | obstacle removed |" in md
    got = json.loads((tmp_path / "b.json").read_text())
    assert len(got["instruments"]) == 7 and got["window_steps"] == bench.QUICK_WINDOW
    assert [t["target"].split(",")[0] for t in got["ratios"]["targets"]] == [
        "a step with two instruments / a step with one",
        "what a mesh obstacle adds to a step: median with it minus without (us)",
    ]  # fmt: skip


def test_the_full_bench_carries_the_group(rows, monkeypatch):
    monkeypatch.setattr(bench, "instrument_rows", lambda budget, chunk: rows)
    out = bench.bench_all(True, False, only=["instrument"], startup=False, extras=False)
    assert out["per_step"] == [] and out["instruments"] is rows
    assert out["ratios"]["instruments"] == instrument_figures(rows)
    said = ratios(out)["targets"]
    assert all(t in said for t in instrument_targets(out["ratios"]))
    assert "## Several instruments and the anatomy" in render_markdown(out)
