"""The ``path:`` section of a scenario: a spec (mm, degrees) read into a
:class:`qpucm.geometry.paths.Path` (m, rad) through :class:`qpucm.fields.Fields`.

Ranges (in the key's unit; beyond them a value is surely a typo):

* lengths (``entry_mm``, ``length_mm``, ``height_mm``) in (0, 5000] mm; radii
  (``radius_mm``, ``r_max_mm``) in (0, 1000] mm, ``r0_mm`` and ``pitch_mm`` in [0, 1000] mm;
* ``turns`` in (0, 100]; ``rotation_deg`` in [-360, 360] deg; ``end_tolerance_mm`` in (0, 10];
* points and ``start_mm`` components in [-5000, 5000] mm; direction vectors non-zero;
* a CSV file of at most 512 KiB and 100,000 points (inline points are bounded by the
  scenario loader: :mod:`qpucm.scenarios.yaml_input`), and a whole path of at most 10 m.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable, Mapping
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError, UnknownNameError, quote
from qpucm.fields import REQUIRED, Fields
from qpucm.geometry import word as _word
from qpucm.geometry.paths import (
    CONTINUITY_TOLERANCE,
    CompositePath,
    HelixPath,
    LinePath,
    Path,
    PolylinePath,
    SpiralPath,
    word_path,
)
from qpucm.geometry.paths_polyline import MAX_CSV_BYTES, csv_points
from qpucm.geometry.se3 import Array
from qpucm.units import M_PER_MM, RAD_PER_DEG

Vec3 = tuple[float, float, float]

INSERTION_DIRECTION: Vec3 = (0.0, 0.0, -1.0)
"""World insertion direction (-z): the direction of the ``entry_mm`` line."""

MAX_LENGTH_MM = 5_000.0
MAX_RADIUS_MM = 1_000.0
MAX_TURNS = 100.0
MAX_END_TOLERANCE_MM = 10.0
MAX_POINTS = 100_000
MAX_PATH_LENGTH_MM = 10_000.0
MAX_DIRECTION = 1e6

BUILTIN_PATH_SPECS: dict[str, dict[str, Any]] = {
    # 6.2: 13 mm insertion line, then a helix going deeper, axis along -z.
    "helix-6.2": {"type": "helix", "entry_mm": 13.0, "radius_mm": 1.5, "pitch_mm": 1.0, "turns": 3},
    # 6.3: 13 mm insertion line, then the word in the horizontal plane z = -13 mm.
    "word-6.3": {"type": "word", "entry_mm": 13.0, "height_mm": 2.5},
    # 7.2 and 7.3 (straight tool): 10 mm insertion line, then a horizontal spiral, 2 mm max.
    "spiral-7.2": {"type": "spiral", "entry_mm": 10.0, "r_max_mm": 2.0, "turns": 3},
    # 7.3 (curved tool): the same spiral rotated by 90 degrees about z.
    "spiral-7.3-curved": {
        "type": "spiral",
        "entry_mm": 10.0,
        "r_max_mm": 2.0,
        "turns": 3,
        "rotation_deg": 90.0,
    },
}
"""Path specs of the paper's built-in scenarios (the dimensions are our choices where the paper
gives none: see the README of the scenarios and :func:`path_from_spec`)."""


def builtin_path_spec(name: str) -> dict[str, Any]:
    """A deep copy of ``BUILTIN_PATH_SPECS[name]``; raises UnknownNameError listing the names."""
    if name not in BUILTIN_PATH_SPECS:
        raise UnknownNameError("built-in path", name, sorted(BUILTIN_PATH_SPECS))
    return copy.deepcopy(BUILTIN_PATH_SPECS[name])


_TOP_LEVEL = ("entry_mm", "end_tolerance_mm")
_KEYS: dict[str, tuple[str, ...]] = {
    "line": ("start_mm", "direction", "length_mm"),
    "helix": ("start_mm", "axis", "radius_mm", "pitch_mm", "turns", "rotation_deg", "handedness"),
    "spiral": ("start_mm", "normal", "r0_mm", "r_max_mm", "turns", "rotation_deg", "direction"),
    "polyline": ("start_mm", "points_mm"),
    "word": ("start_mm", "text", "height_mm", "rotation_deg", "lead_in"),
    "csv": ("start_mm", "file", "units"),
    "composite": ("segments",),
}

BaseDir = str | os.PathLike[str] | None


def path_from_spec(
    spec: Any,
    field: str = "path",
    *,
    base_dir: BaseDir = None,
    origin: Any = (0.0, 0.0, 0.0),
) -> Path:
    """Build a path from a scenario spec (lengths in mm, angles in degrees).

    Common keys: ``type`` (required: line, helix, spiral, polyline, word, csv, composite);
    ``entry_mm`` (optional, > 0: first a straight insertion line of that length from the
    incision centre ``origin`` along -z; the shape then starts at its end, so the shape must
    not set ``start_mm``); ``end_tolerance_mm`` (default 0.001). Every shape takes
    ``start_mm`` (default ``[0, 0, 0]``; for polyline and csv, default: the points as given).

    Per type (defaults in brackets):

    * line: ``length_mm`` (required), ``direction`` [0, 0, -1].
    * helix: ``radius_mm`` [1.5], ``pitch_mm`` [1.0], ``turns`` [3], ``axis`` [0, 0, -1],
      ``rotation_deg`` [0] (of the start about the axis; 0: the start is on the +x side of
      the axis), ``handedness`` [right] (right | left).
    * spiral: ``r0_mm`` [0], ``r_max_mm`` [2.0], ``turns`` [3], ``normal`` [0, 0, 1] (plane
      normal), ``rotation_deg`` [0] (0: the spiral leaves its start along +x),
      ``direction`` [ccw] (ccw | cw about the normal). The centre is placed so that the
      spiral starts (at radius r0) at ``start_mm``.
    * polyline: ``points_mm`` (required, list of [x, y, z], >= 2 points); translated so that
      the first point is at ``start_mm`` when that (or ``entry_mm``) is given.
    * word: ``height_mm`` [2.5] (capital height), ``rotation_deg`` [0] (about z),
      ``lead_in`` [true], ``text`` [μRoCS] (the only value). The word lies in the horizontal
      plane through its start (``entry_mm`` below the incision centre with an entry).
    * csv: ``file`` (required; relative paths are taken from ``base_dir`` if given),
      ``units`` [mm] (mm | m); placed like a polyline.
    * composite: ``segments`` (required, non-empty list of specs without ``entry_mm``). A
      segment without ``start_mm`` starts where the previous one ends.

    Args:
        spec: the mapping (e.g. the ``path`` section of a scenario YAML).
        field: dotted name of ``spec`` for error messages.
        base_dir: directory for relative CSV file names.
        origin: the incision centre (3,), m, world frame: where ``entry_mm`` starts.

    Raises:
        ConfigError: naming the field (e.g. ``"path.radius_mm"``) for an unknown key or type,
            a wrong type, an out-of-range value, a discontinuous composite or a bad CSV file.
    """
    f = _fields(spec, field)
    start: Vec3 | None = None
    pieces: list[Path] = []
    if f.has("entry_mm"):
        depth = _length(f, "entry_mm", REQUIRED, MAX_LENGTH_MM)
        o = np.asarray(origin, float)
        entry_end = o + depth * np.asarray(INSERTION_DIRECTION)
        pieces.append(LinePath(_vec3(o), INSERTION_DIRECTION, depth))
        start = _vec3(entry_end)
        if f.has("start_mm"):
            raise ConfigError(
                f.name("start_mm"),
                "not allowed with entry_mm: the shape starts where the entry line ends",
            )
    tol = None
    if f.has("end_tolerance_mm"):
        tol = _length(f, "end_tolerance_mm", REQUIRED, MAX_END_TOLERANCE_MM)
    pieces.append(_build_shape(spec, field, start, _TOP_LEVEL, base_dir))
    path = pieces[0] if len(pieces) == 1 else CompositePath(pieces)
    if not path.length <= MAX_PATH_LENGTH_MM * M_PER_MM:
        raise ConfigError(
            field,
            f"is {path.length / M_PER_MM:.6g} mm long; at most {MAX_PATH_LENGTH_MM:g} mm allowed",
        )
    if tol is not None:
        path.end_tolerance = tol
    return path


def _vec3(v: Array) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _fields(spec: Any, field: str) -> Fields:
    if not isinstance(spec, Mapping):
        raise ConfigError(field, f"must be a mapping with a 'type', got {type(spec).__name__}")
    return Fields(spec, field)


def _length(f: Fields, key: str, default: Any, maximum: float) -> float:
    """A length in (0, maximum] mm, in metres."""
    return f.number(key, default, positive=True, maximum=maximum, unit="mm") * M_PER_MM


def _angle(f: Fields, key: str) -> float:
    """An angle in [-360, 360] deg (default 0), in radians."""
    return f.number(key, 0.0, minimum=-360.0, maximum=360.0, unit="deg") * RAD_PER_DEG


def _direction(f: Fields, key: str, default: Vec3) -> Vec3:
    return _vec3(f.vector(key, list(default), bound=MAX_DIRECTION, nonzero=True))


def _build_shape(
    spec: Mapping[str, Any],
    field: str,
    start: Vec3 | None,
    extra: tuple[str, ...],
    base_dir: BaseDir,
) -> Path:
    kind = spec.get("type")
    if kind is None:
        raise ConfigError(f"{field}.type", f"missing; allowed: {', '.join(sorted(_KEYS))}")
    if not isinstance(kind, str) or kind not in _KEYS:
        raise ConfigError(
            f"{field}.type", f"unknown path type {quote(kind)}; allowed: {', '.join(sorted(_KEYS))}"
        )
    allowed = ("type", *extra, *_KEYS[kind])
    for key in spec:
        if key not in allowed:
            where = "only at the top level of a path" if key in _TOP_LEVEL else ""
            raise ConfigError(
                f"{field}.{key}",
                f"unknown key for a {kind} path{'; ' + where if where else ''}; allowed: "
                f"{', '.join(sorted(allowed))}",
            )
    f = Fields(spec, field)
    if start is None and f.has("start_mm"):
        start = _vec3(f.vector("start_mm", bound=MAX_LENGTH_MM, unit="mm") * M_PER_MM)
    return _BUILDERS[kind](f, start, base_dir)


_ORIGIN: Vec3 = (0.0, 0.0, 0.0)


def _line(f: Fields, start: Vec3 | None, _b: BaseDir) -> Path:
    direction = _direction(f, "direction", INSERTION_DIRECTION)
    return LinePath(start or _ORIGIN, direction, _length(f, "length_mm", REQUIRED, MAX_LENGTH_MM))


def _helix(f: Fields, start: Vec3 | None, _b: BaseDir) -> Path:
    radius = _length(f, "radius_mm", 1.5, MAX_RADIUS_MM)
    pitch = f.number("pitch_mm", 1.0, minimum=0.0, maximum=MAX_RADIUS_MM, unit="mm") * M_PER_MM
    return HelixPath(
        start or _ORIGIN,
        _direction(f, "axis", INSERTION_DIRECTION),
        radius,
        pitch,
        f.number("turns", 3.0, positive=True, maximum=MAX_TURNS),
        rotation=_angle(f, "rotation_deg"),
        right_handed=f.choice("handedness", ("right", "left")) == "right",
    )


def _spiral(f: Fields, start: Vec3 | None, _b: BaseDir) -> Path:
    r0 = f.number("r0_mm", 0.0, minimum=0.0, maximum=MAX_RADIUS_MM, unit="mm")
    r_max = f.number("r_max_mm", 2.0, positive=True, maximum=MAX_RADIUS_MM, unit="mm")
    if not r_max > r0:
        raise ConfigError(f.name("r_max_mm"), f"must be > r0_mm = {r0:g}, got {r_max:g}")
    n = np.asarray(_direction(f, "normal", (0.0, 0.0, 1.0)))
    normal = n / np.linalg.norm(n)
    rotation = _angle(f, "rotation_deg")
    ccw = f.choice("direction", ("ccw", "cw")) == "ccw"
    turns = f.number("turns", 3.0, positive=True, maximum=MAX_TURNS)
    shape = (_vec3(normal), r0 * M_PER_MM, r_max * M_PER_MM, turns)
    # Centred at the origin first, then moved so that it starts (at radius r0) at the start.
    at_origin = SpiralPath(_ORIGIN, *shape, rotation=rotation, ccw=ccw)
    centre = np.asarray(start or _ORIGIN) - at_origin.start()
    return SpiralPath(_vec3(centre), *shape, rotation=rotation, ccw=ccw)


def _placed(points: Array, start: Vec3 | None) -> Array:
    return points if start is None else points - points[0] + np.asarray(start)


def _polyline(f: Fields, start: Vec3 | None, _b: BaseDir) -> Path:
    name = f.name("points_mm")
    if not f.has("points_mm"):
        raise ConfigError(name, "is required (a list of [x, y, z] in mm)")
    pts = f.points("points_mm", bound=MAX_LENGTH_MM, max_count=MAX_POINTS, unit="mm") * M_PER_MM
    return PolylinePath(_placed(pts, start), field=name)


def _word_shape(f: Fields, start: Vec3 | None, _b: BaseDir) -> Path:
    f.choice("text", (_word.TEXT,))
    lead_in = f.choice("lead_in", (True, False))
    return word_path(
        _length(f, "height_mm", 2.5, MAX_LENGTH_MM),
        start or _ORIGIN,
        rotation=_angle(f, "rotation_deg"),
        lead_in=lead_in,
    )


def _csv(f: Fields, start: Vec3 | None, base_dir: BaseDir) -> Path:
    name = f.raw("file", None)
    if not isinstance(name, str) or not name or "\x00" in name:
        raise ConfigError(f.name("file"), f"must be a file name, got {quote(name)}")
    units = f.choice("units", ("mm", "m"))
    file = FsPath(name)
    if base_dir is not None and not file.is_absolute():
        file = FsPath(base_dir) / file
    # a regular file of at most MAX_CSV_BYTES, checked on the opened file (never a FIFO or
    # a device); the points are bounded before any arithmetic on them (no overflow warning)
    pts = csv_points(file, units, field=f.name("file"), max_bytes=MAX_CSV_BYTES)
    if len(pts) > MAX_POINTS or not float(np.max(np.abs(pts))) <= MAX_LENGTH_MM * M_PER_MM:
        raise ConfigError(
            f.name("file"),
            f"must hold at most {MAX_POINTS} points with coordinates in "
            f"[-{MAX_LENGTH_MM:g}, {MAX_LENGTH_MM:g}] mm",
        )
    return PolylinePath(_placed(pts, start), field=f.name("file"))


def _composite(f: Fields, start: Vec3 | None, base_dir: BaseDir) -> Path:
    segs = f.raw("segments", None)
    if not isinstance(segs, (list, tuple)) or not segs:
        raise ConfigError(
            f.name("segments"), f"must be a non-empty list of specs, got {quote(segs)}"
        )
    pieces: list[Path] = []
    for i, seg in enumerate(segs):
        name = f"{f.name('segments')}[{i}]"
        seg = _fields(seg, name).spec
        seg_start = start if i == 0 else None
        if i > 0 and "start_mm" not in seg:
            seg_start = _vec3(pieces[-1].end())
        if i == 0 and start is not None and "start_mm" in seg:
            raise ConfigError(f"{name}.start_mm", "not allowed: the composite's start is set")
        pieces.append(_build_shape(seg, name, seg_start, (), base_dir))
        if i > 0:
            gap = float(np.linalg.norm(pieces[-1].start() - pieces[-2].end()))
            if gap > CONTINUITY_TOLERANCE:
                raise ConfigError(
                    f"{name}.start_mm",
                    f"segment starts {gap / M_PER_MM:.6g} mm away from the end of the previous one",
                )
    return pieces[0] if len(pieces) == 1 else CompositePath(pieces)


_BUILDERS: dict[str, Callable[[Fields, Vec3 | None, BaseDir], Path]] = {
    "line": _line,
    "helix": _helix,
    "spiral": _spiral,
    "polyline": _polyline,
    "word": _word_shape,
    "csv": _csv,
    "composite": _composite,
}
