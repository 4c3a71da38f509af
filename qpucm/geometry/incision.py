"""The incision (trocar) hole: its centre O_r, wall normal, mode and lateral bounds."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array

Mode = Literal["rcm", "ucm"]


@dataclass(frozen=True)
class Incision:
    """An incision hole in a wall.

    Attributes:
        centre: O_r in the world frame (3,), m.
        normal: unit insertion direction in the world frame (3,), pointing into the body.
        mode: ``"rcm"`` (bilateral: the tool body passes through O_r) or ``"ucm"``
            (unilateral: ``||d_rcm|| <= d_max``).
        d_min: end of the free region (m); the paper's virtual spring starts here.
        d_max: the boundary the tool should not pass (m); the QP's hard bound.
        d_cri: critical distance (m), where the paper's hierarchy swaps priorities.
    """

    centre: Array
    normal: Array
    mode: Mode = "rcm"
    d_min: float = 0.0
    d_max: float = 0.0
    d_cri: float = 0.0

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, float)
        if n.shape != (3,) or not np.isfinite(n).all() or np.linalg.norm(n) < 1e-12:
            raise ConfigError("incision.normal", "must be a non-zero [x, y, z]")
        object.__setattr__(self, "normal", n / np.linalg.norm(n))
        c = np.asarray(self.centre, float)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ConfigError("incision.centre_mm", "must be a finite [x, y, z]")
        object.__setattr__(self, "centre", c)
        if self.mode not in ("rcm", "ucm"):
            raise ConfigError("incision.mode", f"{self.mode!r}; allowed: rcm, ucm")
        if self.mode == "ucm":
            self._check_bounds()

    def _check_bounds(self) -> None:
        for name in ("d_min", "d_max", "d_cri"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0.0:
                raise ConfigError(f"incision.{name}_mm", f"must be >= 0, got {v!r}")
        if self.d_max <= 0.0:
            raise ConfigError("incision.d_max_mm", "must be > 0 in ucm mode")
        if not self.d_min < self.d_max:
            raise ConfigError(
                "incision.d_min_mm",
                f"d_min ({self.d_min * 1e3:g} mm) must be below d_max ({self.d_max * 1e3:g} mm)",
            )
        if not self.d_max < self.d_cri:
            raise ConfigError(
                "incision.d_cri_mm",
                f"d_cri ({self.d_cri * 1e3:g} mm) must be above d_max ({self.d_max * 1e3:g} mm)",
            )

    @staticmethod
    def from_hole(
        centre: Array,
        normal: Array,
        hole_radius: float,
        tool_radius: float,
        d_min_fraction: float = 0.8,
        d_cri_fraction: float = 1.2,
    ) -> Incision:
        """A UCM incision whose ``d_max = hole_radius - tool_radius`` (m).

        ``d_min`` and ``d_cri`` default to 0.8 and 1.2 times d_max, the ratios of Sec. 6.3.
        """
        d_max = float(hole_radius) - float(tool_radius)
        if d_max <= 0.0:
            raise ConfigError(
                "incision.hole_radius_mm",
                f"the hole ({hole_radius * 1e3:g} mm) must be wider than the tool "
                f"({tool_radius * 1e3:g} mm radius)",
            )
        return Incision(
            centre, normal, "ucm", d_min_fraction * d_max, d_max, d_cri_fraction * d_max
        )
