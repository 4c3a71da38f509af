"""The camera model: rate, latency, noise, determinism, scenario keys; UCM under noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose, so3_exp, so3_log
from qpucm.scenarios import load_scenario
from qpucm.scenarios.runner import run_scenario
from qpucm.sensing import Camera, CameraSpec, camera_spec, interpolate, make_sensor


def _moving(t: float) -> Pose:
    """A pose moving at 1 m/s along x and 1 rad/s about z (exactly interpolable)."""
    return Pose(so3_exp(np.array([0.0, 0.0, t])), np.array([t, 0.0, 0.0]))


def _run(cam: Camera, n: int, dt: float) -> list[Pose]:
    return [cam(k, _moving(k * dt)) for k in range(n)]


def test_empty_section_is_ideal_sensing():
    assert make_sensor({}, 0.01, 0) is None


def test_frames_change_at_the_camera_rate_and_hold_in_between():
    dt = 0.01
    cam = make_sensor({"rate_hz": 20}, dt, 0)
    assert isinstance(cam, Camera)
    seen = _run(cam, 100, dt)
    xs = np.array([p.p[0] for p in seen])
    # a new frame every 5 steps (50 ms), showing the pose of its capture time
    np.testing.assert_allclose(xs, 0.05 * (np.arange(100) // 5), atol=1e-12)
    assert cam.frames == 20


def test_latency_delays_the_pose_and_frames_before_the_start_show_the_start_pose():
    dt = 0.01
    cam = Camera(CameraSpec(rate=100.0, latency=0.035), dt, 0)
    seen = _run(cam, 50, dt)
    xs = np.array([p.p[0] for p in seen])
    t = dt * np.arange(50)
    expected = np.maximum(0.0, np.floor((t - 0.035) * 100 + 1e-9) / 100)
    np.testing.assert_allclose(xs, expected, atol=1e-12)
    assert xs[0] == 0.0 and xs[3] == 0.0 and xs[4] == pytest.approx(0.0)


def test_frames_between_control_steps_are_interpolated():
    cam = Camera(CameraSpec(rate=30.0), 0.05, 0)  # frames at 33.3 ms, steps at 50 ms
    seen = _run(cam, 40, 0.05)
    for k, pose in enumerate(seen):
        t_frame = math.floor(k * 0.05 * 30 + 1e-9) / 30
        np.testing.assert_allclose(pose.p, [t_frame, 0, 0], atol=1e-12)
        np.testing.assert_allclose(so3_log(pose.R), [0, 0, t_frame], atol=1e-12)


def test_noise_has_the_given_standard_deviations():
    spec = {"rate_hz": 1000, "noise_position_mm": 0.05, "noise_angle_deg": 0.1}
    cam = make_sensor(spec, 1e-3, 7)
    assert cam is not None
    still = Pose.identity()
    seen = [cam(k, still) for k in range(4000)]
    dp = np.array([p.p for p in seen])
    dw = np.array([so3_log(p.R) for p in seen])
    np.testing.assert_allclose(dp.std(axis=0), 0.05e-3, rtol=0.08)
    np.testing.assert_allclose(dw.std(axis=0), math.radians(0.1), rtol=0.08)
    assert abs(dp.mean()) < 0.05e-3 * 0.1


def test_noise_is_deterministic_per_seed_and_restarts_with_a_new_run():
    spec = {"noise_position_mm": 0.05}
    a, b, c = (make_sensor(spec, 0.05, s) for s in (3, 3, 4))
    assert a is not None and b is not None and c is not None
    pa = [a(k, Pose.identity()).p for k in range(10)]
    pb = [b(k, Pose.identity()).p for k in range(10)]
    pc = [c(k, Pose.identity()).p for k in range(10)]
    np.testing.assert_array_equal(pa, pb)
    assert not np.allclose(pa, pc)
    again = [a(k, Pose.identity()).p for k in range(10)]  # step went back: a new run
    np.testing.assert_array_equal(pa, again)


def test_interpolate_ends_and_middle():
    a, b = _moving(0.0), _moving(0.4)
    np.testing.assert_allclose(interpolate(a, b, 0.0).p, a.p)
    np.testing.assert_allclose(interpolate(a, b, 1.0).R, b.R, atol=1e-12)
    np.testing.assert_allclose(so3_log(interpolate(a, b, 0.25).R), [0, 0, 0.1], atol=1e-12)


BAD = [
    ({"rate": 20}, "sensing.rate: unknown key"),
    ({"rate_hz": 0}, "sensing.rate_hz: must be > 0"),
    ({"rate_hz": "fast"}, "sensing.rate_hz: must be a number"),
    ({"rate_hz": 1e9}, "sensing.rate_hz: must be in"),
    ({"noise_position_mm": -0.1}, "sensing.noise_position_mm: must be >= 0"),
    ({"noise_position_mm": float("nan")}, "sensing.noise_position_mm: must be finite"),
    ({"noise_angle_deg": 90}, "sensing.noise_angle_deg: must be in"),
    ({"latency_ms": -1}, "sensing.latency_ms: must be >= 0"),
    ({"latency_ms": 1e6}, "sensing.latency_ms: must be in"),
    ({"latency_ms": True}, "sensing.latency_ms: must be a number"),
]


@pytest.mark.parametrize("spec,message", BAD)
def test_bad_sensing_sections_name_the_field(spec, message):
    with pytest.raises(ConfigError) as err:
        make_sensor(spec, 0.01, 0)
    assert message in str(err.value)


def test_bad_period_and_seed_are_config_errors():
    spec = camera_spec({"rate_hz": 20})
    assert spec is not None
    with pytest.raises(ConfigError, match="Te_s"):
        Camera(spec, 0.0, 0)
    with pytest.raises(ConfigError, match="seed"):
        Camera(spec, 0.01, -1)
    with pytest.raises(ConfigError, match="sensing: must be a mapping"):
        make_sensor([1, 2], 0.01, 0)  # type: ignore[arg-type]


# -- UCM under noise, on the hexapod ------------------------------------------------------

NOISE = {"rate_hz": 20, "noise_position_mm": 0.05}


def _noisy_run(margin_mm: float, seed: int, corrections: int | None = None):
    over = [f"qp.margin_mm={margin_mm}", f"seed={seed}"]
    if corrections is not None:
        over.append(f"qp.corrections={corrections}")
    sc = load_scenario("ucm-spiral-straight-7.3", over)
    return run_scenario(sc, "qp", sensor=make_sensor(NOISE, sc.dt, sc.seed)).metrics()


@pytest.mark.parametrize("seed", range(5))
def test_qp_with_its_margin_has_no_ucm_violation_under_camera_noise(seed):
    """0.05 mm at 20 Hz on ucm-spiral-straight-7.3 (hexapod), measured on the true pose."""
    m = _noisy_run(0.15, seed, corrections=0)  # the camera alone: no encoder-based correction
    assert m["completed"], m["reason"]
    assert m["inside"]["ucm_violations"] == 0
    m = _noisy_run(0.15, seed)  # the QP as configured by default
    assert m["completed"], m["reason"]
    assert m["inside"]["ucm_violations"] == 0


def test_without_a_margin_the_noise_does_cause_violations():
    """The test above can fail: with no margin, the camera's noise pushes the tool out."""
    m = _noisy_run(0.0, 0, corrections=0)
    assert m["inside"]["ucm_violations"] > 0
    assert m["inside"]["lateral_mm"]["max"] > 0.76
