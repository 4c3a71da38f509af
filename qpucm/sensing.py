"""Sensing realism: a camera that measures the tool's pose at its own rate, noisy and late.

The paper measured the pose with a camera at 20 Hz while the controller ran at Te. A
:class:`Camera` is a :data:`qpucm.simulation.simulator.Sensor`: the simulator calls
``camera(step, true_pose)`` once per control step (at ``t = step * Te``) and gives the
controller what it returns; the run's metrics stay on the true pose.

Model (all SI):

* frames are captured at ``t_i = i / rate`` (s) for every integer ``i``. The robot rests at
  its start pose before ``t = 0``, so frames captured before the run show the start pose;
* frame ``i`` shows the true pose at ``t_i``, interpolated between the two control steps
  that bracket it (linear in position, geodesic in rotation), plus noise:
  ``p_meas = p + n_p`` with ``n_p ~ N(0, sigma_p^2 I_3)`` (m, world frame), and
  ``R_meas = exp([n_w]_x) R`` with ``n_w ~ N(0, sigma_w^2 I_3)`` (rad, world axes, about the
  frame's own origin O_e);
* frame ``i`` becomes available at ``t_i + latency``; the controller sees the latest
  available frame (zero-order hold, the same frame for every step until the next one).

Draws come from a numpy Generator seeded from the scenario's seed, so a run is
reproducible; a camera whose step goes backwards (a new run) starts again from its seed.

Scenario keys (``sensing:`` section, units at the edge)::

    sensing: {rate_hz: 20, noise_position_mm: 0.05, noise_angle_deg: 0.0, latency_ms: 0}
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.fields import Fields
from qpucm.geometry.se3 import Pose, so3_exp, so3_log
from qpucm.simulation.simulator import Sensor
from qpucm.units import M_PER_MM, RAD_PER_DEG, S_PER_MS

#: Tolerance on times (s) when a capture or an arrival falls on a control step.
TIME_EPS = 1e-9
#: Bounds of the edge values (beyond them a scenario is surely a typo).
MAX_RATE_HZ = 1e5
MAX_LATENCY_MS = 1e4
MAX_NOISE_POSITION_MM = 100.0
MAX_NOISE_ANGLE_DEG = 45.0
#: Tag mixed into the scenario seed so the camera's stream is its own.
_SEED_TAG = 0x5E115


@dataclass(frozen=True)
class CameraSpec:
    """Camera parameters, SI.

    Attributes:
        rate: frame rate, Hz (> 0).
        noise_position: standard deviation of the position noise per world axis, m (>= 0).
        noise_angle: standard deviation of the rotation noise per world axis, rad (>= 0).
        latency: delay from capture to availability, s (>= 0).
    """

    rate: float = 20.0
    noise_position: float = 0.0
    noise_angle: float = 0.0
    latency: float = 0.0

    def __post_init__(self) -> None:
        _check_range("sensing.rate_hz", self.rate, 0.0, MAX_RATE_HZ, open_low=True)
        _check_range(
            "sensing.noise_position_mm", self.noise_position, 0.0, MAX_NOISE_POSITION_MM * M_PER_MM
        )
        _check_range(
            "sensing.noise_angle_deg", self.noise_angle, 0.0, MAX_NOISE_ANGLE_DEG * RAD_PER_DEG
        )
        _check_range("sensing.latency_ms", self.latency, 0.0, MAX_LATENCY_MS * S_PER_MS)


def _check_range(field: str, v: float, lo: float, hi: float, open_low: bool = False) -> None:
    """ConfigError naming ``field`` unless ``lo <= v <= hi`` (``lo < v`` if ``open_low``)."""
    bad_low = v <= lo if open_low else v < lo
    if not math.isfinite(v) or bad_low or v > hi:
        raise ConfigError(field, f"must be in {'(' if open_low else '['}{lo:g}, {hi:g}] (SI)")


class Camera:
    """A pose sensor with its own frame rate, Gaussian noise and latency (see the module).

    Args:
        spec: the camera parameters.
        dt: the control period Te, s (> 0): step ``k`` is at ``t = k * dt``.
        seed: seed of the noise (the scenario's seed, an integer >= 0).
    """

    def __init__(self, spec: CameraSpec, dt: float, seed: int) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError("Te_s", f"must be > 0, got {dt!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError("seed", f"must be an integer >= 0, got {seed!r}")
        self.spec = spec
        self.dt = float(dt)
        self.seed = seed
        # Steps of history needed to interpolate a frame captured up to latency + 1/rate ago.
        self._keep = int(math.ceil((spec.latency + 1.0 / spec.rate) / self.dt)) + 3
        self.reset()

    def reset(self) -> None:
        """Forget the history and restart the noise from the seed."""
        self.rng = np.random.default_rng([self.seed, _SEED_TAG])
        self._history: deque[tuple[float, Pose]] = deque(maxlen=self._keep)
        self._frame_index: int | None = None
        self._frame: Pose | None = None
        self._last_step = -1
        self.frames = 0  #: frames delivered so far (distinct measurements)

    def __call__(self, step: int, true_pose: Pose) -> Pose:
        """The measured pose (world <- R_e) the controller sees at step ``step``."""
        if step < self._last_step:
            self.reset()
        self._last_step = step
        t = step * self.dt
        self._history.append((t, true_pose))
        i = self.latest_frame(t)
        if i != self._frame_index or self._frame is None:
            self._frame_index = i
            self._frame = self._noisy(self._true_at(i / self.spec.rate))
            self.frames += 1
        return self._frame

    def latest_frame(self, t: float) -> int:
        """Index of the latest frame available at time ``t`` (s)."""
        return math.floor((t - self.spec.latency) * self.spec.rate + TIME_EPS)

    def _true_at(self, t: float) -> Pose:
        """The true pose at ``t`` (s), interpolated in the recorded history."""
        hist = list(self._history)
        if t <= hist[0][0] + TIME_EPS:
            return hist[0][1]  # at rest before the run (or older than the history kept)
        for j in range(len(hist) - 1, 0, -1):  # newest first: t is at most one frame old
            (t0, p0), (t1, p1) = hist[j - 1], hist[j]
            if t0 - TIME_EPS <= t:
                return interpolate(p0, p1, (t - t0) / (t1 - t0))
        return hist[-1][1]  # pragma: no cover - unreachable: t <= now by construction

    def _noisy(self, pose: Pose) -> Pose:
        s = self.spec
        if s.noise_position == 0.0 and s.noise_angle == 0.0:
            return pose
        n_p = s.noise_position * self.rng.standard_normal(3)
        n_w = s.noise_angle * self.rng.standard_normal(3)
        return Pose(so3_exp(n_w) @ pose.R, pose.p + n_p)


def interpolate(a: Pose, b: Pose, s: float) -> Pose:
    """Pose a fraction ``s`` in [0, 1] of the way from ``a`` to ``b`` (both world <- R_e):
    linear in position, geodesic ``R_a exp(s log(R_a^T R_b))`` in rotation."""
    s = min(1.0, max(0.0, s))
    R = a.R @ so3_exp(s * so3_log(a.R.T @ b.R))
    return Pose(R, a.p + s * (b.p - a.p))


def camera_spec(spec: Mapping[str, Any]) -> CameraSpec | None:
    """Validate a scenario's ``sensing:`` mapping (mm, deg, ms, Hz); None for ``{}``.

    Raises:
        ConfigError: naming the field (``sensing.noise_position_mm``, ...).
    """
    f = Fields(spec, "sensing")
    if not f.spec:
        return None
    d = CameraSpec()
    out = CameraSpec(
        rate=f.number("rate_hz", d.rate, positive=True, maximum=MAX_RATE_HZ, unit="Hz"),
        noise_position=f.number(
            "noise_position_mm", 0.0, minimum=0.0, maximum=MAX_NOISE_POSITION_MM, unit="mm"
        )
        * M_PER_MM,
        noise_angle=f.number(
            "noise_angle_deg", 0.0, minimum=0.0, maximum=MAX_NOISE_ANGLE_DEG, unit="deg"
        )
        * RAD_PER_DEG,
        latency=f.number("latency_ms", 0.0, minimum=0.0, maximum=MAX_LATENCY_MS, unit="ms")
        * S_PER_MS,
    )
    f.done()
    return out


def make_sensor(spec: Mapping[str, Any], dt: float, seed: int) -> Sensor | None:
    """The scenario's sensor: a :class:`Camera`, or None (ideal sensing) for ``{}``.

    Args:
        spec: the ``sensing:`` section as loaded (``Scenario.sensing``).
        dt: the control period Te, s.
        seed: the scenario's seed.

    Raises:
        ConfigError: a bad key or value, named (``sensing.latency_ms: must be >= 0``).
    """
    cam = camera_spec(spec)
    return None if cam is None else Camera(cam, dt, seed)
