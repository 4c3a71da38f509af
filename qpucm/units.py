"""Unit conversions at the edges: one place for every factor.

qpucm computes in SI (m, rad, s). Scenario files, reports and plots speak millimetres,
degrees and milliseconds, with the unit in the key's name (``d_max_mm``). Multiply a value in
the unit on the right of ``_PER_`` by the factor to get the unit on its left::

    d_max = spec["d_max_mm"] * M_PER_MM      # mm -> m
    print(error * MM_PER_M, "mm")             # m -> mm
"""

from __future__ import annotations

import math

M_PER_MM = 1e-3
"""Metres per millimetre: ``x_m = x_mm * M_PER_MM``."""

MM_PER_M = 1e3
"""Millimetres per metre: ``x_mm = x_m * MM_PER_M``."""

RAD_PER_DEG = math.pi / 180.0
"""Radians per degree: ``a_rad = a_deg * RAD_PER_DEG``."""

DEG_PER_RAD = 180.0 / math.pi
"""Degrees per radian: ``a_deg = a_rad * DEG_PER_RAD``."""

S_PER_MS = 1e-3
"""Seconds per millisecond: ``t_s = t_ms * S_PER_MS``."""

UM_PER_M = 1e6
"""Micrometres per metre: ``x_um = x_m * UM_PER_M``."""
