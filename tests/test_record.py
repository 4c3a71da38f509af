"""The run record: metrics definitions and atomic save/load."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpucm.scenarios import load_scenario, run_scenario
from qpucm.simulation import RunRecord


def _record() -> RunRecord:
    return run_scenario(load_scenario("ucm-word-6.3", ["max_time_s=4"]))


def test_metrics_cover_the_inside_phase_only_and_count_violations():
    rec = _record()
    m = rec.metrics()
    assert m["steps"] == rec.steps == len(rec.t_s)
    lat = 1e3 * rec.lateral_m[rec.inside]
    assert np.isclose(m["inside"]["lateral_mm"]["max"], lat.max())
    assert m["inside"]["path_skipped_mm"] > 0.05  # 4 s of a 2-minute path: the rest is unvisited
    rec.lateral_m[rec.inside] = rec.d_max_m + 2e-6  # every inside step past the bound
    assert rec.metrics()["inside"]["ucm_violations"] == int(rec.inside.sum())


def test_save_and_load_round_trip(tmp_path):
    rec = _record()
    path = rec.save(tmp_path / "r.npz")
    back = RunRecord.load(path)
    assert back.scenario == rec.scenario and back.reason == rec.reason
    np.testing.assert_array_equal(back.lateral_m, rec.lateral_m)
    np.testing.assert_array_equal(back.region, rec.region)
    np.testing.assert_array_equal(back.solves, rec.solves)
    np.testing.assert_array_equal(back.iterations_total, rec.iterations_total)
    assert back.metrics() == rec.metrics()


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_each_step_records_its_solves_and_all_their_iterations(engine):
    """A QP step solves at least once; its corrections add solves (the word's run has
    steps of 2 and more), and the iterations of all of them are at least the last one's."""
    sc = load_scenario("ucm-word-6.3", ["max_time_s=4", f"qp.engine={engine}"])
    rec = run_scenario(sc, "qp", "daqp")
    assert rec.solves.shape == (rec.steps,)
    assert (rec.solves >= 1).all()
    assert (rec.solves >= 2).any()
    assert (rec.iterations_total >= rec.iterations).all()
    assert (rec.iterations_total > rec.iterations).any()
    paper = run_scenario(load_scenario("ucm-word-6.3", ["max_time_s=1"]), "paper")
    assert not paper.solves.any() and not paper.iterations_total.any()


# --- path_skipped: the longest stretch of path the tip never came near ------------------------


def _line_samples(length: float = 10e-3, spacing: float = 10e-6) -> np.ndarray:
    x = np.linspace(0.0, length, int(round(length / spacing)) + 1)
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def test_path_skipped_measures_a_known_detour():
    """The trace follows a 10 mm line to x = 4 mm, leaves it at 45 degrees to (5, 1) mm, comes
    back to (6, 0) mm and goes on: only within 0.05 / sin(45 deg) = 0.0707 mm of x = 4 and
    x = 6 does it pass within 0.05 mm, so 2 - 2 x 0.0707 = 1.8586 mm are skipped."""
    from qpucm.simulation.record import path_skipped_length

    trace = (
        np.array(
            [[x, 0.0, 0.0] for x in np.arange(0.0, 4.0001, 0.02)]
            + [[5.0, 1.0, 0.0]]
            + [[x, 0.0, 0.0] for x in np.arange(6.0, 10.0001, 0.02)]
        )
        * 1e-3
    )
    skipped = path_skipped_length(_line_samples(), trace)
    assert skipped == pytest.approx(2e-3 - 2 * 0.05e-3 / math.sin(math.pi / 4), abs=10e-6)


def test_path_skipped_is_zero_when_the_trace_stays_near_and_the_path_when_it_is_far():
    from qpucm.simulation.record import path_skipped_length

    walk = _line_samples(spacing=20e-6)
    assert path_skipped_length(_line_samples(), walk + [0.0, 30e-6, 0.0]) == 0.0
    assert path_skipped_length(_line_samples(), walk + [0.0, 60e-6, 0.0]) == pytest.approx(10e-3)
    assert path_skipped_length(_line_samples(), np.zeros((0, 3))) == pytest.approx(10e-3)
    one = path_skipped_length(_line_samples(), np.array([[5e-3, 0.0, 0.0]]))
    assert one == pytest.approx(5e-3 - 0.05e-3, abs=10e-6)  # a single point: both halves
