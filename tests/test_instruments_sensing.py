"""Several instruments, each with its own camera (issue 27): the QP of every mode sees each
instrument's camera pose, the grading the true poses; the cameras differ (each seeded from
the scenario's seed plus its index) and every run repeats."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpucm.instruments.record import MultiRunRecord
from qpucm.instruments.run import MultiRun
from qpucm.scenarios.instruments import load_multi_scenario
from qpucm.sensing import Camera

CAMERA = "sensing={rate_hz: 50, latency_ms: 20, noise_position_mm: 0.005}"
SHORT = "max_time_s=2"


def _run(mode: str, *over: str) -> tuple[MultiRun, MultiRunRecord]:
    run = MultiRun(load_multi_scenario("endonasal-2", [SHORT, *over]), mode)
    return run, run.run()


@pytest.fixture(scope="module")
def coupled() -> tuple[MultiRun, MultiRunRecord]:
    return _run("coupled", CAMERA)


def _joints(record: MultiRunRecord) -> dict[str, np.ndarray]:
    return {name: np.asarray(r.q) for name, r in record.runs.items()}


def test_each_instrument_has_its_own_camera(coupled):
    cameras = coupled[0].sensors
    assert len(cameras) == 2 and all(isinstance(cam, Camera) for cam in cameras)
    assert cameras[1].seed == cameras[0].seed + 1
    assert all(cam.frames > 0 for cam in cameras)


@pytest.mark.parametrize("mode", ["coupled", "independent", "paper"])
def test_a_run_with_cameras_repeats_and_differs_from_one_without(coupled, mode):
    first = coupled[1] if mode == "coupled" else _run(mode, CAMERA)[1]
    again, blind = _run(mode, CAMERA)[1], _run(mode)[1]
    a, b, c = _joints(first), _joints(again), _joints(blind)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])  # seeded: the same run
        n = min(len(a[name]), len(c[name]))
        assert np.abs(a[name][:n] - c[name][:n]).max() > 1e-9  # the camera changed it
    print(f"\nFIGURE {mode} with cameras: {first.reason}")


def test_the_coupled_qp_sees_the_cameras_and_the_grading_the_truth():
    """Each step the QP is given each camera's pose, not the truth, while the pair is graded
    at the true poses the robots reached: its recorded distance is the one at the true
    poses, and differs from the one at the poses the cameras gave."""
    run = MultiRun(load_multi_scenario("endonasal-2", [SHORT, CAMERA]), "coupled")
    pair = run.pairs[0].constraint
    apart = []
    for k in range(40):
        truth = run._reached()
        run.step(k)
        seen = [run._seen[i] for i in range(2)]
        assert all(p is not None for p in seen)
        as_seen = dataclasses.replace(
            truth,
            instruments=tuple(
                dataclasses.replace(inst, pose=seen[i]) for i, inst in enumerate(truth.instruments)
            ),
        )
        recorded = run.series[0][k][0]
        assert recorded == pair.margin(truth).value
        apart.append(abs(recorded - pair.margin(as_seen).value))
    print(f"\nFIGURE the pair at the cameras' poses is up to {max(apart) * 1e3:.4f} mm off")
    assert max(apart) > 1e-6  # m: the grading did not use the cameras' poses
