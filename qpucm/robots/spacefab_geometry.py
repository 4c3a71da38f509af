"""The geometry of a 3-PPSR hexapod (the PI SpaceFAB SF-3000 BS) and its parameter file.

:class:`HexapodGeometry` holds every dimension per leg, in SI units, and derives the joint
positions and axes the kinematics (:mod:`qpucm.robots.spacefab`) needs. Frames: the base frame
B (z up, the stage plane is z = 0) and the platform frame P (origin at the platform centre in
the plane of the revolute points, parallel to B at home); R_e is mounted on P by ``P <- R_e``.

:meth:`HexapodGeometry.load` reads ``robots/spacefab/params.yaml`` (mm and degrees, converted
here at the edge); a missing, unknown or bad key raises :class:`~qpucm.exceptions.ConfigError`
naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from qpucm.exceptions import ConfigError
from qpucm.fields import Fields
from qpucm.geometry.se3 import Array, Pose
from qpucm.robots.data import robot_data_dir
from qpucm.units import M_PER_MM, RAD_PER_DEG

Triple = tuple[float, float, float]
Pair = tuple[float, float]


def _triple(name: str, value: Any) -> Triple:
    vals = tuple(float(v) for v in value)
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ConfigError(name, f"expected 3 finite numbers, got {value!r}")
    return (vals[0], vals[1], vals[2])


@dataclass(frozen=True)
class HexapodGeometry:
    """Geometry of a 3-PPSR hexapod, every dimension per leg (SI units).

    Attributes:
        leg_angle_rad: azimuth of each leg's platform joint about z_B (3,), rad.
        base_radius_m: radial distance of each stage centre (mid-stroke ``S_i``) from z_B.
        platform_radius_m: radial distance of each revolute point ``R_i`` in P.
        strut_length_m: strut length ``L_i`` (spherical centre to revolute point).
        strut_tilt_rad: angle of each strut from the vertical at home. Its radial part is
            ``base_radius - platform_radius``; what remains leans the strut tangentially
            (counter-clockwise about z_B). Home heights ``L_i cos(tilt_i)`` must agree.
        stage_angle_rad: direction of each leg's x actuator ``u_i`` about z_B, rad.
        stroke_m: full stroke of each leg's (x, y) actuators, m (home is mid-stroke).
        speed_m_s: speed limit of each leg's (x, y) actuators, m/s.
        branch: assembly branch per leg, +1 when ``S_i`` lies on the home side of the
            foot of ``R_i`` in the stage plane (the home assembly), -1 for the mirror one.
        mount_translation_m: origin of R_e in P (3,), m.
        mount_rotvec_rad: rotation vector of ``P <- R_e`` (3,), rad.
        workspace_translation_m: half-ranges of the platform translation along
            (x_P, y_P, z_P) at home (3,), m.
        workspace_rotation_rad: half-ranges of the rotation vector about (x_P, y_P, z_P).
    """

    leg_angle_rad: Triple
    base_radius_m: Triple
    platform_radius_m: Triple
    strut_length_m: Triple
    strut_tilt_rad: Triple
    stage_angle_rad: Triple
    stroke_m: tuple[Pair, Pair, Pair]
    speed_m_s: tuple[Pair, Pair, Pair]
    branch: tuple[int, int, int]
    mount_translation_m: Triple
    mount_rotvec_rad: Triple
    workspace_translation_m: Triple
    workspace_rotation_rad: Triple

    def __post_init__(self) -> None:
        for name in ("base_radius_m", "platform_radius_m", "strut_length_m"):
            if min(getattr(self, name)) <= 0.0:
                raise ConfigError(name, "must be > 0 for every leg")
        for name in ("stroke_m", "speed_m_s"):
            vals = getattr(self, name)
            if len(vals) != 3 or any(len(p) != 2 or min(p) <= 0.0 for p in vals):
                raise ConfigError(name, "expected 3 pairs (x, y) of numbers > 0")
        if any(b not in (1, -1) for b in self.branch) or len(self.branch) != 3:
            raise ConfigError("branch", f"expected 3 values in (+1, -1), got {self.branch}")
        for i in range(3):
            self._check_leg(i)
        heights = [self._leg_height(i) for i in range(3)]
        if max(heights) - min(heights) > 1e-6:
            raise ConfigError(
                "strut_tilt_rad", f"legs give different home heights L*cos(tilt) {heights} m"
            )

    def _leg_height(self, i: int) -> float:
        h = self.strut_offset(i)
        return math.sqrt(self.strut_length_m[i] ** 2 - float(h @ h))

    def _check_leg(self, i: int) -> None:
        tilt = self.strut_tilt_rad[i]
        if not math.radians(1.0) <= tilt <= math.radians(80.0):
            raise ConfigError(f"strut_tilt_rad[{i}]", f"{tilt} rad outside [1, 80] deg")
        radial = self.base_radius_m[i] - self.platform_radius_m[i]
        if abs(radial) > self.strut_length_m[i] * math.sin(tilt) + 1e-6:
            raise ConfigError(
                f"strut_tilt_rad[{i}]",
                f"L*sin(tilt) = {self.strut_length_m[i] * math.sin(tilt):.6g} m is shorter "
                f"than base_radius - platform_radius = {radial:.6g} m",
            )

    # ---- derived quantities ------------------------------------------------------------
    @property
    def home_height_m(self) -> float:
        """Height of P above B at home (m): ``L cos(tilt)`` (exactly ``sqrt(L^2 - |h|^2)``
        with ``h`` the horizontal strut offset, so that tilt round-off cannot open a loop)."""
        return self._leg_height(0)

    @property
    def mount(self) -> Pose:
        """The tool mount ``P <- R_e``."""
        return Pose.from_rotvec(np.array(self.mount_rotvec_rad), np.array(self.mount_translation_m))

    def strut_offset(self, i: int) -> Array:
        """Horizontal offset ``S_i - R_i`` at home, in B (3,), m (z component 0)."""
        phi = self.leg_angle_rad[i]
        radial = self.base_radius_m[i] - self.platform_radius_m[i]
        horiz = self.strut_length_m[i] * math.sin(self.strut_tilt_rad[i])
        tangential = math.sqrt(max(horiz * horiz - radial * radial, 0.0))
        c, s = math.cos(phi), math.sin(phi)
        return np.array([radial * c - tangential * s, radial * s + tangential * c, 0.0])

    def revolute_point(self, i: int) -> Array:
        """``R_i`` in P (3,), m."""
        phi, r = self.leg_angle_rad[i], self.platform_radius_m[i]
        return np.array([r * math.cos(phi), r * math.sin(phi), 0.0])

    def revolute_axis(self, i: int) -> Array:
        """Unit axis ``a_i`` of the revolute joint in P (3,): horizontal, normal to the strut."""
        h = self.strut_offset(i)
        h /= np.linalg.norm(h)
        return np.array([-h[1], h[0], 0.0])

    def stage_centre(self, i: int) -> Array:
        """Mid-stroke position of ``S_i`` in B (3,), m (z = 0)."""
        c = self.revolute_point(i) + self.strut_offset(i)
        c[2] = 0.0
        return c

    def stage_axes(self, i: int) -> tuple[Array, Array]:
        """The leg's actuator axes ``(u_i, v_i)`` in B, each (3,)."""
        t = self.stage_angle_rad[i]
        c, s = math.cos(t), math.sin(t)
        return np.array([c, s, 0.0]), np.array([-s, c, 0.0])

    # ---- loading -----------------------------------------------------------------------
    @staticmethod
    def load(path: str | Path | None = None) -> HexapodGeometry:
        """Read a parameter file (default: ``robots/spacefab/params.yaml``).

        Raises:
            ConfigError: a key is missing, unknown or has a bad value; ``field`` names it.
        """
        if path is None:
            path = robot_data_dir("spacefab") / "params.yaml"
        try:
            raw = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(str(path), f"cannot read: {exc}") from exc
        return _from_dict(raw)


#: Ranges of the parameter file (mm, degrees): a lab-scale parallel robot.
MAX_MM = 5000.0
MAX_DEG = 360.0


def _leg(f: Fields) -> dict[str, Any]:
    """One leg's parameters in SI units (m, rad, m/s)."""
    leg: dict[str, Any] = {
        "angle_deg": _angle(f, "angle_deg"),
        "base_radius_mm": _length(f, "base_radius_mm"),
        "platform_radius_mm": _length(f, "platform_radius_mm"),
        "strut_length_mm": _length(f, "strut_length_mm"),
        "strut_tilt_deg": _angle(f, "strut_tilt_deg"),
        "stage_angle_deg": _angle(f, "stage_angle_deg"),
        "stroke_mm": _pair(f, "stroke_mm", M_PER_MM),
        "speed_mm_s": _pair(f, "speed_mm_s", M_PER_MM),
        "branch": f.integer("branch", minimum=-1, maximum=1),
    }
    if leg["branch"] == 0:
        raise ConfigError(f.name("branch"), "expected 1 or -1, got 0")
    f.done()
    return leg


def _length(f: Fields, key: str) -> float:
    return f.number(key, positive=True, maximum=MAX_MM, unit="mm") * M_PER_MM


def _angle(f: Fields, key: str) -> float:
    return f.number(key, minimum=-MAX_DEG, maximum=MAX_DEG, unit="deg") * RAD_PER_DEG


def _pair(f: Fields, key: str, scale: float) -> Pair:
    x, y = f.vector(key, size=2, bound=MAX_MM, unit="mm") * scale
    return (float(x), float(y))


def _vec3(f: Fields, key: str, scale: float, unit: str) -> Triple:
    x, y, z = f.vector(key, bound=MAX_MM, unit=unit) * scale
    return (float(x), float(y), float(z))


def _from_dict(raw: Any) -> HexapodGeometry:
    top = Fields(raw, "")
    legs = top.raw("legs")
    if not isinstance(legs, list) or len(legs) != 3:
        raise ConfigError("legs", "expected a list of 3 legs")
    rows = [_leg(Fields(leg, f"legs[{i}]")) for i, leg in enumerate(legs)]
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    mount, ws = top.section("tool_mount"), top.section("workspace")
    geo = HexapodGeometry(
        leg_angle_rad=_triple("legs.angle_deg", cols["angle_deg"]),
        base_radius_m=_triple("legs.base_radius_mm", cols["base_radius_mm"]),
        platform_radius_m=_triple("legs.platform_radius_mm", cols["platform_radius_mm"]),
        strut_length_m=_triple("legs.strut_length_mm", cols["strut_length_mm"]),
        strut_tilt_rad=_triple("legs.strut_tilt_deg", cols["strut_tilt_deg"]),
        stage_angle_rad=_triple("legs.stage_angle_deg", cols["stage_angle_deg"]),
        stroke_m=(cols["stroke_mm"][0], cols["stroke_mm"][1], cols["stroke_mm"][2]),
        speed_m_s=(cols["speed_mm_s"][0], cols["speed_mm_s"][1], cols["speed_mm_s"][2]),
        branch=(cols["branch"][0], cols["branch"][1], cols["branch"][2]),
        mount_translation_m=_vec3(mount, "translation_mm", M_PER_MM, "mm"),
        mount_rotvec_rad=_vec3(mount, "rotvec_deg", RAD_PER_DEG, "deg"),
        workspace_translation_m=_vec3(ws, "translation_mm", M_PER_MM, "mm"),
        workspace_rotation_rad=_vec3(ws, "rotation_deg", RAD_PER_DEG, "deg"),
    )
    mount.done()
    ws.done()
    top.done()
    return geo
