"""Scenario specs (mm, degrees, Hz) of the anatomy's obstacles: one entry of a scenario's
``obstacles:`` list read into a :class:`qpucm.anatomy.Obstacle` (SI, world frame).

The factory lives in the configuration layer (it reads scenario mappings with
:class:`~qpucm.fields.Fields`); the obstacles it builds are plain :mod:`qpucm.anatomy`
objects. Specs (every position and direction in the world frame)::

    {type: sphere,   centre_mm: [x, y, z], radius_mm: 1.0}
    {type: plane,    point_mm: [x, y, z], normal: [x, y, z]}        # normal: to the free side
    {type: capsule,  point_a_mm: [x, y, z], point_b_mm: [x, y, z], radius_mm: 1.0}
    {type: cylinder, centre_mm: [x, y, z], axis: [x, y, z], radius_mm: 1.0, length_mm: 5}
    {type: box,      centre_mm: [x, y, z], size_mm: [sx, sy, sz], rotation_deg: [rx, ry, rz]}
    {type: mesh,     file: septum.stl, scale_mm: 1.0}               # or, generated in code:
    {type: mesh,     generate: {vessel: {centreline_radius_mm: 20, radius_mm: 1.5,
                     arc_angle_deg: 90, n_around: 100, n_along: 100,
                     position_mm: [x, y, z], rotation_deg: [rx, ry, rz]}}}

Every entry also takes ``name`` (default ``f"{type}{k}"``, ``k`` its index; letters, digits,
``_`` and ``-``, at most 32), ``clearance_mm`` (default 0, at most 100) and ``motion``::

    {type: pulse, amplitude_mm: 0.3, frequency_hz: 1.2, mode: radial | translation,
     direction: [x, y, z], phase_deg: 0}
    {type: breathing, amplitude_mm: 2, period_s: 4, direction: [x, y, z], exponent: 2,
     phase_deg: 0}

A motion's rate is ``frequency_hz`` or ``period_s`` (exactly one). ``rotation_deg`` is a
rotation vector (axis times angle, at most 360 deg). A mesh ``file`` is STL or OBJ, relative
to the scenario file's folder; ``scale_mm`` is the file's unit in mm (1: a file in mm, 1000:
in m). A ``vessel`` is :func:`qpucm.anatomy.vessel_mesh` placed by ``position_mm`` and
``rotation_deg`` (world <- vessel): ``2 * n_around * n_along`` triangles.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.anatomy import (
    BoxObstacle,
    Breathing,
    CapsuleObstacle,
    CylinderObstacle,
    MeshObstacle,
    Motion,
    Obstacle,
    PlaneObstacle,
    Pulse,
    SphereObstacle,
    read_mesh,
    vessel_mesh,
)
from qpucm.anatomy.mesh_io import MAX_TRIANGLES, MeshFileError, TriangleMesh
from qpucm.anatomy.motion import AMPLITUDE_M, PERIOD_S
from qpucm.anatomy.obstacles import CLEARANCE_M, REACH_M, SIZE_M
from qpucm.exceptions import ConfigError, quote
from qpucm.fields import Fields
from qpucm.geometry.se3 import Pose
from qpucm.units import M_PER_MM, MM_PER_M, RAD_PER_DEG

OBSTACLE_TYPES = ("sphere", "plane", "capsule", "cylinder", "box", "mesh")
MOTION_TYPES = ("pulse", "breathing")
MAX_OBSTACLES = 32
"""Most entries of an ``obstacles:`` list."""
NAME_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,32}")
"""Names of obstacles and instruments: they make the keys of a pair (``"main~vessel"``)."""

# The ranges in the files' units, from the anatomy's plausible SI ranges.
REACH_MM = REACH_M * MM_PER_M
"""Coordinates: within 10,000 mm of the world origin."""
SIZE_MM = (SIZE_M[0] * MM_PER_M, SIZE_M[1] * MM_PER_M)
"""Radii, lengths and sides: 0.001 to 2000 mm."""
CLEARANCE_MM = CLEARANCE_M[1] * MM_PER_M
"""``clearance_mm`` in [0, 100] mm."""
AMPLITUDE_MM = AMPLITUDE_M[1] * MM_PER_M
"""A motion's ``amplitude_mm`` in [0, 100] mm."""
MAX_ROTATION_DEG = 360.0
"""The angle of a ``rotation_deg`` rotation vector."""
MAX_DIRECTION = 1e6
SCALE_MM = (1e-6, 1000.0)
"""A mesh file's unit, ``scale_mm``: 1 nm to 1 m."""

BaseDir = FsPath | None


def make_obstacles(
    specs: Any, field: str = "obstacles", base_dir: BaseDir = None
) -> tuple[Obstacle, ...]:
    """The obstacles of a scenario's ``obstacles:`` list (at most :data:`MAX_OBSTACLES`),
    their names unique.

    Raises:
        ConfigError: naming ``obstacles[k].key`` and what is allowed.
    """
    if not isinstance(specs, list) or len(specs) > MAX_OBSTACLES:
        raise ConfigError(
            field, f"must be a list of at most {MAX_OBSTACLES} obstacles, got {quote(specs)}"
        )
    out: list[Obstacle] = []
    for k, spec in enumerate(specs):
        obstacle = make_obstacle(spec, f"{field}[{k}]", base_dir, index=k)
        if any(o.name == obstacle.name for o in out):
            raise ConfigError(
                f"{field}[{k}].name", f"{quote(obstacle.name)} is already an obstacle's name"
            )
        out.append(obstacle)
    return tuple(out)


def make_obstacle(spec: Any, field: str, base_dir: BaseDir = None, *, index: int = 0) -> Obstacle:
    """The obstacle of one entry of a scenario's ``obstacles:`` list (module docstring).

    Args:
        spec: the entry (a mapping; lengths in mm, angles in degrees).
        field: its dotted name for errors (``"obstacles[1]"``).
        base_dir: the scenario file's folder, for a relative mesh ``file``.
        index: the entry's index, for the default name ``f"{type}{index}"``.

    Raises:
        ConfigError: naming ``field.key`` and what is allowed, on any bad or unknown key.
    """
    f = Fields(spec, field)
    kind = f.string("type", choices=OBSTACLE_TYPES)
    name = f.string("name", f"{kind}{index}")
    if not NAME_PATTERN.fullmatch(name):
        raise ConfigError(
            f.name("name"), f"{quote(name)}: allowed: 1 to 32 letters, digits, '_' or '-'"
        )
    clearance = f.number("clearance_mm", 0.0, minimum=0.0, maximum=CLEARANCE_MM, unit="mm")
    motion_spec = f.raw("motion", None)
    motion = None if motion_spec is None else make_motion(motion_spec, f.name("motion"))
    build = _BUILDERS[kind](f, base_dir)
    f.done()
    try:  # the ranges were checked above in mm: the constructors' own checks are a backstop
        return build(name, clearance * M_PER_MM, motion)
    except ConfigError as err:
        raise ConfigError(field, str(err)) from err


def make_motion(spec: Any, field: str) -> Motion:
    """The prescribed motion of an obstacle's ``motion:`` entry (module docstring)."""
    f = Fields(spec, field)
    kind = f.string("type", choices=MOTION_TYPES)
    amplitude = f.number("amplitude_mm", minimum=0.0, maximum=AMPLITUDE_MM, unit="mm") * M_PER_MM
    period = _period(f)
    phase = f.number("phase_deg", 0.0, minimum=-360.0, maximum=360.0, unit="deg") * RAD_PER_DEG
    motion: Motion
    if kind == "pulse":
        mode = f.string("mode", "radial", ("radial", "translation"))
        direction = _direction(f) if mode == "translation" else None
        motion = Pulse(amplitude, period, mode, direction, phase)
    else:
        exponent = f.integer("exponent", 2, minimum=1, maximum=4)
        motion = Breathing(amplitude, period, _direction(f), exponent, phase)
    f.done()
    return motion


def _period(f: Fields) -> float:
    """The period, s, of ``period_s`` or ``frequency_hz`` (exactly one)."""
    lo, hi = PERIOD_S
    if f.has("period_s") == f.has("frequency_hz"):
        raise ConfigError(f.name("period_s"), "give exactly one of period_s and frequency_hz")
    if f.has("period_s"):
        return f.number("period_s", minimum=lo, maximum=hi, unit="s")
    return 1.0 / f.number("frequency_hz", minimum=1.0 / hi, maximum=1.0 / lo, unit="Hz")


def _direction(f: Fields, key: str = "direction") -> np.ndarray:
    return f.vector(key, bound=MAX_DIRECTION, nonzero=True)


def _point(f: Fields, key: str) -> np.ndarray:
    """A point, world, m, of a key in mm."""
    return f.vector(key, bound=REACH_MM, unit="mm") * M_PER_MM


def _size(f: Fields, key: str) -> float:
    """A radius or a length, m, of a key in mm."""
    return f.number(key, minimum=SIZE_MM[0], maximum=SIZE_MM[1], unit="mm") * M_PER_MM


def _rotation(f: Fields) -> np.ndarray:
    """The rotation vector, rad, of ``rotation_deg`` (default none)."""
    w = f.vector("rotation_deg", [0.0, 0.0, 0.0], bound=MAX_ROTATION_DEG, unit="deg")
    if float(np.linalg.norm(w)) > MAX_ROTATION_DEG:
        raise ConfigError(
            f.name("rotation_deg"),
            f"a rotation vector (axis times angle) of at most {MAX_ROTATION_DEG:g} deg, "
            f"got {float(np.linalg.norm(w)):.6g} deg",
        )
    return w * RAD_PER_DEG


#: What a builder returns: the obstacle, given its name, clearance (m) and motion.
Build = Callable[[str, float, Motion | None], Obstacle]


def _sphere(f: Fields, _base: BaseDir) -> Build:
    centre, radius = _point(f, "centre_mm"), _size(f, "radius_mm")
    return lambda name, clearance, motion: SphereObstacle(name, centre, radius, clearance, motion)


def _plane(f: Fields, _base: BaseDir) -> Build:
    point, normal = _point(f, "point_mm"), _direction(f, "normal")
    return lambda name, clearance, motion: PlaneObstacle(name, point, normal, clearance, motion)


def _capsule(f: Fields, _base: BaseDir) -> Build:
    a, b, radius = _point(f, "point_a_mm"), _point(f, "point_b_mm"), _size(f, "radius_mm")
    if float(np.linalg.norm(b - a)) < SIZE_M[0]:
        raise ConfigError(f.name("point_b_mm"), "must differ from point_a_mm by 0.001 mm or more")
    return lambda name, clearance, motion: CapsuleObstacle(name, a, b, radius, clearance, motion)


def _cylinder(f: Fields, _base: BaseDir) -> Build:
    centre, axis = _point(f, "centre_mm"), _direction(f, "axis")
    radius, length = _size(f, "radius_mm"), _size(f, "length_mm")
    return lambda name, clearance, motion: CylinderObstacle(
        name, centre, axis, radius, length, clearance, motion
    )


def _box(f: Fields, _base: BaseDir) -> Build:
    centre = _point(f, "centre_mm")
    sides = f.vector("size_mm", bound=SIZE_MM[1], unit="mm")
    if float(sides.min()) < SIZE_MM[0]:
        raise ConfigError(
            f.name("size_mm"), f"full sides in [{SIZE_MM[0]:g}, {SIZE_MM[1]:g}] mm, got {sides}"
        )
    rotvec = _rotation(f)
    return lambda name, clearance, motion: BoxObstacle(
        name, centre, sides * M_PER_MM, rotvec, clearance, motion
    )


def _mesh(f: Fields, base_dir: BaseDir) -> Build:
    given = f.raw("file", None) is not None, f.raw("generate", None) is not None
    if given[0] == given[1]:
        raise ConfigError(f.name("file"), "give exactly one of file (STL or OBJ) and generate")
    mesh = _mesh_file(f, base_dir) if given[0] else _generated(f.section("generate"))
    return lambda name, clearance, motion: MeshObstacle(name, mesh, clearance, motion)


def _mesh_file(f: Fields, base_dir: BaseDir) -> TriangleMesh:
    """The mesh of ``file`` (relative to ``base_dir``) in file units of ``scale_mm``."""
    name = f.raw("file")
    if not isinstance(name, str) or not name or "\x00" in name:
        raise ConfigError(f.name("file"), f"must be a file name, got {quote(name)}")
    scale = f.number("scale_mm", 1.0, minimum=SCALE_MM[0], maximum=SCALE_MM[1], unit="mm")
    path = FsPath(name)
    if base_dir is not None and not path.is_absolute():
        path = FsPath(base_dir) / path
    try:
        return read_mesh(path, scale * M_PER_MM)
    except MeshFileError as err:  # it names "mesh.file": name the scenario's key instead
        raise ConfigError(f.name("file"), str(err).removeprefix(f"{err.field}: ")) from err


GENERATORS = ("vessel",)


def _generated(g: Fields) -> TriangleMesh:
    """The mesh of ``generate: {vessel: {...}}``, placed in the world frame."""
    if len(g.spec) != 1 or next(iter(g.spec)) not in GENERATORS:
        raise ConfigError(g.field, f"must hold one generator; allowed: {', '.join(GENERATORS)}")
    v = g.section("vessel")
    big = v.number("centreline_radius_mm", 20.0, minimum=1.0, maximum=SIZE_MM[1], unit="mm")
    small = v.number("radius_mm", 1.5, minimum=0.01, maximum=100.0, unit="mm")
    if small >= big:
        raise ConfigError(v.name("radius_mm"), f"must be below centreline_radius_mm ({big:g} mm)")
    angle = v.number("arc_angle_deg", 90.0, positive=True, maximum=360.0, unit="deg")
    around = v.integer("n_around", 100, minimum=3, maximum=2000)
    along = v.integer("n_along", 100, minimum=1, maximum=2000)
    if 2 * around * along > MAX_TRIANGLES:
        raise ConfigError(
            v.name("n_along"),
            f"2 * n_around * n_along = {2 * around * along:,} triangles; at most {MAX_TRIANGLES:,}",
        )
    pose = Pose.from_rotvec(_rotation(v), _point_or_origin(v))
    v.done()
    return vessel_mesh(big * M_PER_MM, small * M_PER_MM, angle * RAD_PER_DEG, around, along, pose)


def _point_or_origin(f: Fields) -> np.ndarray:
    return f.vector("position_mm", [0.0, 0.0, 0.0], bound=REACH_MM, unit="mm") * M_PER_MM


_BUILDERS: dict[str, Callable[[Fields, BaseDir], Build]] = {
    "sphere": _sphere,
    "plane": _plane,
    "capsule": _capsule,
    "cylinder": _cylinder,
    "box": _box,
    "mesh": _mesh,
}
