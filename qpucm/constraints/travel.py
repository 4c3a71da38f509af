"""A hexapod's travel ranges as hard constraints: its controller's coordinates X Y Z U V W
(:mod:`qpucm.geometry.hexapod_coordinates`) within ``+-half_range`` less a margin.

A PI controller refuses a target beyond its travel ranges (GCS error 7), whatever its
actuators could reach: a QP that commands one stops the robot. :class:`PlatformTravel` keeps
the commands inside, as rows, and grades the coordinates of the pose reached, as a margin.

The rate of the coordinates ``g`` (6,) under the body twist ``xi_e = (v, omega)`` of R_e:
the platform frame P is fixed to R_e (``M = P <- R_e``, the robot's mount), so P's body twist
is ``xi_P = Ad_M xi_e`` (``omega_P = R_M omega``, ``v_P = R_M v + p_M x omega_P``); the pose
``Q = P0 <- P`` moves with the same body twist; ``d(X, Y, Z)/dt = R_Q (v_P - c x omega_P)``
(the pivot point ``c`` in P) and, for ``R_Q = Rx(U) Ry(V) Rz(W)``, ``omega_P = B (U', V', W')``
with ``B = (Rz(W)' Ry(V)' e_x, Rz(W)' e_y, e_z)``. ``tests/test_travel.py`` checks the rows
against a finite difference of the coordinates under rigid twists.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.exceptions import ConfigError
from qpucm.geometry.hexapod_coordinates import AXES, coordinates
from qpucm.geometry.se3 import Array, Pose, skew

if TYPE_CHECKING:
    from qpucm.robots.spacefab import SpaceFab
    from qpucm.tasks.state import State

#: Rows in mm (X Y Z) and mrad (U V W) of motion over one step.
ROW_SCALE = 1e3
PARTS = {"translation": slice(0, 3), "rotation": slice(3, 6)}


def coordinate_rates(pose_e: Pose, mount: Pose, home_P: Pose, pivot_m: Array) -> Array:
    """``dg/dxi_e`` (6, 6): the rates of the coordinates (m/s, rad/s) per unit of R_e's body
    twist ``(v, omega)`` at ``pose_e`` (world <- R_e); ``mount`` = P <- R_e, ``home_P`` =
    world <- P0, ``pivot_m`` (3,) the pivot point in P."""
    Q = home_P.inverse() * (pose_e * mount.inverse())
    ad = np.zeros((6, 6))
    ad[:3, :3] = mount.R
    ad[:3, 3:] = skew(mount.p) @ mount.R
    ad[3:, 3:] = mount.R
    _, v, w = (float(a) for a in coordinates(Q, pivot_m)[3:])
    rates = np.zeros((6, 6))
    rates[:3, :3] = Q.R
    rates[:3, 3:] = -Q.R @ skew(np.asarray(pivot_m, dtype=float))
    cv, sv, cw, sw = math.cos(v), math.sin(v), math.cos(w), math.sin(w)
    B = np.array([[cv * cw, sw, 0.0], [-cv * sw, cw, 0.0], [sv, 0.0, 1.0]])
    rates[3:, 3:] = np.linalg.inv(B)  # never singular: |V| is a few degrees, far from 90
    return rates @ ad


class PlatformTravel:
    """Half of a hexapod's travel ranges, a hard constraint: ``|g_i| <= half_range_i -
    margin_i`` for the translations (m) or the rotations (rad) of its controller's
    coordinates.

    Args:
        part: ``"translation"`` (X Y Z, m) or ``"rotation"`` (U V W, rad).
        mount: ``P <- R_e``, the platform frame's pose in the tool frame's parent chain
            (the robot's mount).
        home_P: ``world <- P0``, the platform at its zero coordinates.
        pivot_m: the pivot point in P (3,), m.
        half_range: the three half ranges of the part (3,), m or rad.
        margin: kept inside them (m or rad), for what a step's linearisation leaves out.
    """

    def __init__(
        self,
        part: str,
        mount: Pose,
        home_P: Pose,
        pivot_m: Array,
        half_range: Array,
        margin: float,
    ) -> None:
        if part not in PARTS:
            raise ConfigError("PlatformTravel.part", f"{part!r}; allowed: {', '.join(PARTS)}")
        limits = np.asarray(half_range, dtype=float)
        if limits.shape != (3,) or not np.all(np.isfinite(limits)) or np.any(limits <= margin):
            raise ConfigError(
                "PlatformTravel.half_range", f"must be 3 finite values > margin, got {limits}"
            )
        self.part, self.rows_of = part, PARTS[part]
        self.name = f"travel {part}"
        self.mount, self.home_P = mount, home_P
        self.pivot = np.asarray(pivot_m, dtype=float)
        self.half_range, self.margin_kept = limits, float(margin)
        self.unit = "m" if part == "translation" else "rad"
        self.row_unit = "mm of motion over one step" if part == "translation" else (
            "mrad of rotation over one step"
        )  # fmt: skip

    def values(self, pose_e: Pose) -> Array:
        """The part's three coordinates at ``pose_e`` (world <- R_e), m or rad."""
        Q = self.home_P.inverse() * (pose_e * self.mount.inverse())
        return coordinates(Q, self.pivot)[self.rows_of]

    def rows(self, state: State) -> Rows:
        """``+-(g + dt G J x) <= half_range - margin``: 6 rows, mm or mrad."""
        inst = state.main
        g = self.values(inst.pose)
        G = coordinate_rates(inst.pose, self.mount, self.home_P, self.pivot)[self.rows_of]
        rate = ROW_SCALE * state.dt * (G @ inst.J)  # (3, nv)
        room = ROW_SCALE * (self.half_range - self.margin_kept)
        M = np.vstack([rate, -rate])
        v = np.concatenate([room - ROW_SCALE * g, room + ROW_SCALE * g])
        return Rows("ineq", state.widen(M) if state.nx != M.shape[1] else M, v, name=self.name)

    def margin(self, state: State) -> Margin:
        """The coordinate nearest its travel limit: ``half_range - |g|`` (m or rad)."""
        g = self.values(state.main.pose)
        left = self.half_range - np.abs(g)
        i = int(np.argmin(left))
        axis = AXES[self.rows_of][i]
        bound = float(math.copysign(self.half_range[i], g[i]))
        return Margin(self.name, axis, float(g[i]), bound, float(left[i]), self.unit, "travel")


def travel_constraints(
    mount: Pose, home_P: Pose, pivot_m: Array, half_ranges: Array, margins: tuple[float, float]
) -> list[PlatformTravel]:
    """The two travel constraints (translations, rotations) of a hexapod; ``half_ranges``
    (6,) m and rad, ``margins`` (m, rad)."""
    h = np.asarray(half_ranges, dtype=float)
    return [
        PlatformTravel("translation", mount, home_P, pivot_m, h[:3], margins[0]),
        PlatformTravel("rotation", mount, home_P, pivot_m, h[3:], margins[1]),
    ]


#: What the travel constraints keep inside a SF-3000 BS's ranges: 0.1 mm and 0.1 deg.
SPACEFAB_MARGINS = (1e-4, math.radians(0.1))


def spacefab_travel(
    robot: SpaceFab, pivot_world_m: Array, margins: tuple[float, float] = SPACEFAB_MARGINS
) -> list[PlatformTravel]:
    """The travel constraints of a (placed) SpaceFAB whose controller turns about
    ``pivot_world_m`` (3,) (world, m; the PI backend sets it at the incision centre): its
    datasheet's half ranges (``robots/spacefab/params.yaml``), its mount, its platform at
    the home configuration as the zero coordinates."""
    geo = robot.geometry
    home_P = robot.platform_pose(robot.home())
    pivot_P = home_P.inverse().act(np.asarray(pivot_world_m, dtype=float))
    half = np.array([*geo.workspace_translation_m, *geo.workspace_rotation_rad])
    return travel_constraints(geo.mount, home_P, pivot_P, half, margins)
