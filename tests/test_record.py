"""The run record: metrics definitions and atomic save/load."""

from __future__ import annotations

import numpy as np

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
    rec.lateral_m[rec.inside] = rec.d_max_m + 2e-6  # every inside step past the bound
    assert rec.metrics()["inside"]["ucm_violations"] == int(rec.inside.sum())


def test_save_and_load_round_trip(tmp_path):
    rec = _record()
    path = rec.save(tmp_path / "r.npz")
    back = RunRecord.load(path)
    assert back.scenario == rec.scenario and back.reason == rec.reason
    np.testing.assert_array_equal(back.lateral_m, rec.lateral_m)
    np.testing.assert_array_equal(back.region, rec.region)
    assert back.metrics() == rec.metrics()
