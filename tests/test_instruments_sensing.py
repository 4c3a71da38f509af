"""Several instruments, each with its own camera (issue 27): the QP of every mode sees each
instrument's camera pose, the grading the true poses; the cameras differ (each seeded from
the scenario's seed plus its index) and every run repeats."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpucm.instruments.run import MultiRun
from qpucm.scenarios.instruments import load_multi_scenario

CAMERA = "sensing={rate_hz: 50, latency_ms: 20, noise_position_mm: 0.005}"
SHORT = "max_time_s=2"


def _run(mode: str, *over: str) -> MultiRun:
    run = MultiRun(load_multi_scenario("endonasal-2", [SHORT, *over]), mode)
    run.record = run.run()  # type: ignore[attr-defined]
    return run


@pytest.fixture(scope="module")
def coupled() -> MultiRun:
    return _run("coupled", CAMERA)


def _joints(run: MultiRun) -> dict[str, np.ndarray]:
    return {n: np.asarray(r.q) for n, r in run.record.runs.items()}  # type: ignore[attr-defined]


def test_each_instrument_has_its_own_camera(coupled):
    seeds = [cam.seed for cam in coupled.sensors]  # type: ignore[union-attr]
    assert len(seeds) == 2 and seeds[1] == seeds[0] + 1
    assert all(cam.frames > 0 for cam in coupled.sensors)  # type: ignore[union-attr]


@pytest.mark.parametrize("mode", ["coupled", "independent", "paper"])
def test_a_run_with_cameras_repeats_and_differs_from_one_without(coupled, mode):
    first = coupled if mode == "coupled" else _run(mode, CAMERA)
    again, blind = _run(mode, CAMERA), _run(mode)
    a, b, c = _joints(first), _joints(again), _joints(blind)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])  # seeded: the same run
        n = min(len(a[name]), len(c[name]))
        assert np.abs(a[name][:n] - c[name][:n]).max() > 1e-9  # the camera changed it
    print(f"\nFIGURE {mode} with cameras: {first.record.reason}")  # type: ignore[attr-defined]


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
