"""Prescribed obstacle motions: a pulsing vessel, a breathing surface (SI, world frame).

A motion moves an obstacle in two ways, both at time ``t`` (s):

* a rigid translation ``translation(t)`` (3,), m, world frame, with its velocity;
* a normal offset ``offset(t)``, m: the obstacle's surface moves outwards by ``offset(t)``
  along its own normal (a vessel whose wall swells). The swollen obstacle is the rest one
  grown by a ball of that radius (a Minkowski sum), so an outside point's distance to it is
  exactly its distance to the rest obstacle less the offset. Offsets are never negative here:
  shrinking a polyhedron is not exact at its edges.

The velocity of the obstacle's point nearest the tool is then
``translation_velocity(t) + offset_rate(t) * n`` (``n`` the unit normal from the obstacle
to the tool), the term of dynamic vector-field inequalities.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import si_number

#: Plausible motion amplitudes, m: up to 100 mm.
AMPLITUDE_M = (0.0, 0.1)
#: Plausible periods, s: 50 ms (a fast heartbeat is 0.3 s) to 1 min.
PERIOD_S = (0.05, 60.0)


class Motion:
    """No motion; the base of every prescribed motion (override what moves)."""

    @property
    def translates(self) -> bool:
        """False when ``translation`` is always zero: the obstacle's pose is then its rest
        pose, built once (by default: whether the subclass overrides ``translation``)."""
        return type(self).translation is not Motion.translation

    def translation(self, t_s: float) -> Array:
        """Rigid displacement of the obstacle from its rest pose at ``t_s`` (3,), m, world."""
        return np.zeros(3)

    def velocity(self, t_s: float) -> Array:
        """d translation / dt at ``t_s`` (3,), m/s, world."""
        return np.zeros(3)

    def offset(self, t_s: float) -> float:
        """Outward normal offset of the surface at ``t_s``, m (>= 0)."""
        return 0.0

    def offset_rate(self, t_s: float) -> float:
        """d offset / dt at ``t_s``, m/s."""
        return 0.0


def _unit(field: str, value: Any) -> Array:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = np.full(1, np.nan)
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) < 1e-12:
        raise ConfigError(field, "must be 3 finite numbers, not all zero (a direction)")
    return v / np.linalg.norm(v)


def _time(field: str, t_s: Any) -> float:
    if isinstance(t_s, bool) or not isinstance(t_s, (int, float, np.floating)):
        raise ConfigError(field, f"must be a time in s, got {type(t_s).__name__}")
    if not math.isfinite(float(t_s)):
        raise ConfigError(field, f"must be a finite time in s, got {t_s!r}")
    return float(t_s)


class Pulse(Motion):
    """A sinusoidal pulse of angular frequency ``w = 2 pi / period_s``.

    * ``mode="radial"``: the surface swells, ``offset(t) = A (1 - cos(w t + phase)) / 2``, from
      0 (rest, diastole) to ``A`` (systole): a vessel's wall moving out along its normal.
    * ``mode="translation"``: the obstacle moves rigidly, ``translation(t) = A sin(w t +
      phase) * direction`` (world).

    Args:
        amplitude_m: ``A``, m, 0 to 100 mm. period_s: s, 50 ms to 60 s.
        mode: ``"radial"`` or ``"translation"``. direction: unit direction (world; needed for
            a translation). phase_rad: rad.

    Raises:
        ConfigError: naming ``Pulse.<argument>`` and what is allowed.
    """

    def __init__(
        self,
        amplitude_m: float,
        period_s: float,
        mode: str = "radial",
        direction: Array | None = None,
        phase_rad: float = 0.0,
    ) -> None:
        self.amplitude = si_number("Pulse.amplitude_m", amplitude_m, *AMPLITUDE_M, "amplitude")
        period = si_number("Pulse.period_s", period_s, *PERIOD_S, "period", "s")
        self.omega = 2.0 * math.pi / period
        self.phase = si_number("Pulse.phase_rad", phase_rad, -math.tau, math.tau, "phase", "rad")
        if mode not in ("radial", "translation"):
            raise ConfigError("Pulse.mode", f"must be 'radial' or 'translation', got {mode!r}")
        self.mode = mode
        if mode == "translation":
            if direction is None:
                raise ConfigError("Pulse.direction", "a translation pulse needs a direction")
            self.direction = _unit("Pulse.direction", direction)

    @property
    def translates(self) -> bool:
        return self.mode == "translation"

    def _angle(self, t_s: float) -> float:
        return self.omega * _time("Pulse.t_s", t_s) + self.phase

    def translation(self, t_s: float) -> Array:
        if self.mode != "translation":
            return np.zeros(3)
        return self.amplitude * math.sin(self._angle(t_s)) * self.direction

    def velocity(self, t_s: float) -> Array:
        if self.mode != "translation":
            return np.zeros(3)
        return self.amplitude * self.omega * math.cos(self._angle(t_s)) * self.direction

    def offset(self, t_s: float) -> float:
        if self.mode != "radial":
            return 0.0
        return 0.5 * self.amplitude * (1.0 - math.cos(self._angle(t_s)))

    def offset_rate(self, t_s: float) -> float:
        if self.mode != "radial":
            return 0.0
        return 0.5 * self.amplitude * self.omega * math.sin(self._angle(t_s))


class Breathing(Motion):
    """A breathing translation (the Lujan et al. 1999 respiratory model):
    ``translation(t) = A (1 - cos^(2 n)(pi t / T - phase)) * direction``, from 0 at
    end-exhale (``t = 0``) to ``A`` at end-inhale (``t = T / 2``); the exhale rests longer
    than the inhale for ``n > 1``.

    Args:
        amplitude_m: ``A``, m, 0 to 100 mm. period_s: ``T``, s, 50 ms to 60 s.
        direction: unit direction (world). exponent: ``n``, an integer 1 to 4. phase_rad: rad.

    Raises:
        ConfigError: naming ``Breathing.<argument>`` and what is allowed.
    """

    def __init__(
        self,
        amplitude_m: float,
        period_s: float,
        direction: Array,
        exponent: int = 2,
        phase_rad: float = 0.0,
    ) -> None:
        self.amplitude = si_number("Breathing.amplitude_m", amplitude_m, *AMPLITUDE_M, "amplitude")
        self.period = si_number("Breathing.period_s", period_s, *PERIOD_S, "period", "s")
        self.direction = _unit("Breathing.direction", direction)
        if isinstance(exponent, bool) or not isinstance(exponent, int) or not 1 <= exponent <= 4:
            raise ConfigError("Breathing.exponent", f"must be an integer 1 to 4, got {exponent!r}")
        self.exponent = exponent
        self.phase = si_number(
            "Breathing.phase_rad", phase_rad, -math.tau, math.tau, "phase", "rad"
        )

    def _angle(self, t_s: float) -> float:
        return math.pi * _time("Breathing.t_s", t_s) / self.period - self.phase

    def translation(self, t_s: float) -> Array:
        c = math.cos(self._angle(t_s))
        return self.amplitude * (1.0 - c ** (2 * self.exponent)) * self.direction

    def velocity(self, t_s: float) -> Array:
        theta = self._angle(t_s)
        n2 = 2 * self.exponent
        rate = n2 * math.cos(theta) ** (n2 - 1) * math.sin(theta) * math.pi / self.period
        return self.amplitude * rate * self.direction
