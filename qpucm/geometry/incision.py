"""The incision (trocar) hole: its centre O_r, wall normal, mode and lateral bounds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import TOOL_DIAMETER_M, si_number

Mode = Literal["rcm", "ucm"]

#: Plausible UCM bound d_max, m: 10 um to 20 mm.
D_MAX_M = (1e-5, 2e-2)
#: Plausible critical distance d_cri (and d_min), m: at most 50 mm.
D_CRI_MAX_M = 5e-2
#: Plausible hole radius of :meth:`Incision.from_hole`, m: at most 25 mm.
HOLE_RADIUS_MAX_M = 2.5e-2
#: Plausible distance of the incision centre from the world origin, m: at most 10 m.
CENTRE_MAX_M = 10.0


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

    In ``ucm`` mode the bounds must be plausible lengths in metres: ``d_max`` from 10 um to
    20 mm (:data:`D_MAX_M`), ``0 <= d_min < d_max < d_cri <= 50 mm``. The centre must be
    within 10 m of the world origin.

    Raises:
        ConfigError: naming the argument (``Incision.d_max``...) and its SI unit; the
            scenario loader checks its own keys (``incision.d_max_mm``...) first.
    """

    centre: Array
    normal: Array
    mode: Mode = "rcm"
    d_min: float = 0.0
    d_max: float = 0.0
    d_cri: float = 0.0

    def __post_init__(self) -> None:
        n = _vector("Incision.normal", self.normal)
        if np.linalg.norm(n) < 1e-12:
            raise ConfigError("Incision.normal", "must be a non-zero [x, y, z]")
        object.__setattr__(self, "normal", n / np.linalg.norm(n))
        c = _vector("Incision.centre", self.centre)
        if np.linalg.norm(c) > CENTRE_MAX_M:
            raise ConfigError(
                "Incision.centre",
                f"{np.round(c, 6).tolist()} m is {np.linalg.norm(c):g} m from the world "
                f"origin, not a plausible position (at most {CENTRE_MAX_M:g} m; the Python "
                "API takes metres, not mm)",
            )
        object.__setattr__(self, "centre", c)
        if self.mode not in ("rcm", "ucm"):
            raise ConfigError("Incision.mode", f"{self.mode!r}; allowed: 'rcm', 'ucm'")
        if self.mode == "ucm":
            self._check_bounds()

    def _check_bounds(self) -> None:
        d_min = si_number("Incision.d_min", self.d_min, 0.0, D_CRI_MAX_M, "bound d_min")
        d_max = si_number("Incision.d_max", self.d_max, *D_MAX_M, "UCM bound d_max")
        d_cri = si_number("Incision.d_cri", self.d_cri, 0.0, D_CRI_MAX_M, "critical distance")
        object.__setattr__(self, "d_min", d_min)
        object.__setattr__(self, "d_max", d_max)
        object.__setattr__(self, "d_cri", d_cri)
        why = ucm_order_problem(d_min, d_max, d_cri)
        if why:
            raise ConfigError(f"Incision.{why[0]}", why[1])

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

        ``hole_radius`` is at most 25 mm and ``tool_radius`` at most 25 mm (in metres).
        ``d_min`` and ``d_cri`` default to 0.8 and 1.2 times d_max, the ratios of Sec. 6.3.
        """
        hole = si_number(
            "Incision.from_hole.hole_radius", hole_radius, 0.0, HOLE_RADIUS_MAX_M,
            "hole radius", lo_open=True,
        )  # fmt: skip
        tool_r = si_number(
            "Incision.from_hole.tool_radius", tool_radius, 0.0, TOOL_DIAMETER_M[1] / 2,
            "tool radius", lo_open=True,
        )  # fmt: skip
        d_max = hole - tool_r
        if d_max <= 0.0:
            raise ConfigError(
                "Incision.from_hole.hole_radius",
                f"the hole ({hole * 1e3:g} mm) must be wider than the tool "
                f"({tool_r * 1e3:g} mm radius)",
            )
        return Incision(
            centre, normal, "ucm", d_min_fraction * d_max, d_max, d_cri_fraction * d_max
        )


def ucm_order_problem(d_min: float, d_max: float, d_cri: float) -> tuple[str, str] | None:
    """``None`` when ``d_min < d_max < d_cri`` (m), else ``(name, why)``: the bound at fault
    (``"d_min"`` or ``"d_cri"``) and a message in mm. The scenario loader calls it with its
    own key names before it builds the :class:`Incision`."""
    if not d_min < d_max:
        return "d_min", f"d_min ({d_min * 1e3:g} mm) must be below d_max ({d_max * 1e3:g} mm)"
    if not d_max < d_cri:
        return "d_cri", f"d_cri ({d_cri * 1e3:g} mm) must be above d_max ({d_max * 1e3:g} mm)"
    return None


def _vector(field: str, value: object) -> Array:
    """``value`` as a finite (3,) float array, or a ConfigError naming ``field``."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = np.empty(0)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ConfigError(field, "must be a finite [x, y, z]")
    return v
