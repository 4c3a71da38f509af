"""Triangle meshes and their small readers: STL (binary and ASCII) and OBJ.

The readers are bounded (:data:`MAX_MESH_BYTES`, :data:`MAX_TRIANGLES`) and refuse a broken
file with a :class:`MeshFileError` that names the file, the line or byte, and what is wrong.
A file holds numbers in its own unit; ``unit_m`` (metres per file unit, 1e-3 for a file in
mm) brings them to metres.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpucm.exceptions import ConfigError, quote
from qpucm.geometry.se3 import Array

#: Largest mesh file read, bytes (a 20,000-triangle binary STL is 1 MB).
MAX_MESH_BYTES = 128 * 1024 * 1024
#: Most triangles a mesh may hold.
MAX_TRIANGLES = 2_000_000
_STL_HEADER = 84
_STL_RECORD = 50


class MeshFileError(ConfigError):
    """A mesh file cannot be read: names the file, where, and what is wrong.

    Attributes:
        path: the file as given.
    """

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        self.path = str(path)
        super().__init__("mesh.file", f"{quote(self.path)}: {message}")


@dataclass(frozen=True)
class TriangleMesh:
    """Vertices and triangles of a mesh.

    Attributes:
        vertices: (N, 3) float, m, in the frame the mesh is given in.
        triangles: (M, 3) int, indices into ``vertices``; counter-clockwise seen from the
            outside (the outward normal is ``(b - a) x (c - a)``).
    """

    vertices: Array
    triangles: Array

    def __post_init__(self) -> None:
        check_mesh(self.vertices, self.triangles, "TriangleMesh")


def check_mesh(vertices: Array, triangles: Array, field: str) -> None:
    """A ConfigError naming ``field`` unless ``vertices`` is (N, 3) finite and ``triangles``
    (M, 3) valid indices, 1 <= M <= :data:`MAX_TRIANGLES`, some of non-zero area."""
    v, f = np.asarray(vertices), np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 1 or not np.isfinite(v).all():
        raise ConfigError(f"{field}.vertices", "must be (N, 3) finite numbers in m, N >= 1")
    if f.ndim != 2 or f.shape[1] != 3 or not 1 <= len(f) <= MAX_TRIANGLES:
        raise ConfigError(
            f"{field}.triangles", f"must be (M, 3) vertex indices, 1 <= M <= {MAX_TRIANGLES}"
        )
    if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v):
        raise ConfigError(f"{field}.triangles", f"must be integer indices 0 to {len(v) - 1}")
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    if not np.any(np.linalg.norm(np.cross(b - a, c - a), axis=1) > 0.0):
        raise ConfigError(f"{field}.triangles", "every triangle has zero area")


def read_mesh(path: str | os.PathLike[str], unit_m: float = 1.0) -> TriangleMesh:
    """The mesh of an ``.stl`` (binary or ASCII) or ``.obj`` file, in metres.

    Args:
        path: the file. unit_m: metres per file unit (1e-3 for mm), 1e-9 to 1.

    Raises:
        MeshFileError: the file is missing, too large, of another type, or broken.
        ConfigError: naming ``read_mesh.unit_m`` when it is not in (0, 1].
    """
    if isinstance(unit_m, bool) or not isinstance(unit_m, (int, float)):
        raise ConfigError("read_mesh.unit_m", f"must be metres per file unit, got {unit_m!r}")
    if not (math.isfinite(unit_m) and 1e-9 <= unit_m <= 1.0):
        raise ConfigError("read_mesh.unit_m", f"must be 1e-9 to 1 m per file unit, got {unit_m}")
    data = _read_bounded(Path(path))
    suffix = Path(path).suffix.lower()
    if suffix == ".stl":
        vertices, triangles = _parse_stl(path, data)
    elif suffix == ".obj":
        vertices, triangles = _parse_obj(path, data)
    else:
        raise MeshFileError(path, f"unknown mesh type {suffix!r}; allowed: .stl, .obj")
    try:
        return TriangleMesh(vertices * float(unit_m), triangles)
    except ConfigError as err:
        raise MeshFileError(path, str(err)) from None


def _read_bounded(path: Path) -> bytes:
    try:
        size = path.stat().st_size
        if size > MAX_MESH_BYTES:
            raise MeshFileError(path, f"{size} bytes, more than the {MAX_MESH_BYTES} allowed")
        with path.open("rb") as fh:
            return fh.read(MAX_MESH_BYTES + 1)
    except OSError as err:
        raise MeshFileError(path, f"cannot read: {err.strerror or err}") from None


def _parse_stl(path: str | os.PathLike[str], data: bytes) -> tuple[Array, Array]:
    """Binary when the size matches its triangle count (some binary files also begin with
    ``solid``), else ASCII when it begins with ``solid``."""
    if len(data) >= _STL_HEADER:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == _STL_HEADER + _STL_RECORD * count:
            return _parse_stl_binary(path, data, count)
    if data.lstrip()[:5].lower() == b"solid":
        return _parse_stl_ascii(path, data)
    if len(data) < _STL_HEADER:
        raise MeshFileError(path, f"{len(data)} bytes: too short for a binary STL (84 + 50 n)")
    raise MeshFileError(
        path,
        f"binary STL of {len(data)} bytes, but its header announces {count} triangles "
        f"({_STL_HEADER + _STL_RECORD * count} bytes): truncated or not an STL",
    )


def _parse_stl_binary(path: str | os.PathLike[str], data: bytes, count: int) -> tuple[Array, Array]:
    if not 1 <= count <= MAX_TRIANGLES:
        raise MeshFileError(path, f"holds {count} triangles; allowed: 1 to {MAX_TRIANGLES}")
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rows = np.frombuffer(data, dtype=record, count=count, offset=_STL_HEADER)
    return _soup_to_mesh(path, rows["v"].astype(float))


def _parse_stl_ascii(path: str | os.PathLike[str], data: bytes) -> tuple[Array, Array]:
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as err:
        raise MeshFileError(path, f"ASCII STL with a non-ASCII byte at {err.start}") from None
    corners: list[list[float]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words or words[0].lower() != "vertex":
            continue
        if len(words) != 4:
            raise MeshFileError(path, f"line {number}: 'vertex' needs 3 numbers: {quote(line)}")
        try:
            corners.append([float(w) for w in words[1:]])
        except ValueError:
            raise MeshFileError(path, f"line {number}: not a number: {quote(line)}") from None
        if len(corners) > 3 * MAX_TRIANGLES:
            raise MeshFileError(path, f"more than {MAX_TRIANGLES} triangles")
    if not corners or len(corners) % 3:
        raise MeshFileError(
            path, f"ASCII STL with {len(corners)} vertices: needs 3 per facet, at least one"
        )
    return _soup_to_mesh(path, np.array(corners).reshape(-1, 3, 3))


def _soup_to_mesh(path: str | os.PathLike[str], corners: Array) -> tuple[Array, Array]:
    """(M, 3, 3) triangle corners to shared vertices and (M, 3) indices."""
    if not np.isfinite(corners).all():
        raise MeshFileError(path, "holds a coordinate that is not finite (nan or inf)")
    vertices, inverse = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
    return vertices, inverse.reshape(-1, 3).astype(np.int64)


def _parse_obj(path: str | os.PathLike[str], data: bytes) -> tuple[Array, Array]:
    """``v x y z`` and ``f i j k ...`` lines (``i``, ``i/t``, ``i/t/n``, ``i//n``; negative
    indices count from the last vertex); a polygon is split into a fan of triangles. Other
    records (vt, vn, o, g, s, usemtl, mtllib, comments) are skipped."""
    text = data.decode("utf-8", errors="replace")
    vertices: list[list[float]] = []
    triangles: list[list[int]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            vertices.append(_obj_vertex(path, number, line, words))
        elif words[0] == "f":
            face = [_obj_index(path, number, line, w, len(vertices)) for w in words[1:]]
            if len(face) < 3:
                raise MeshFileError(path, f"line {number}: a face needs 3 vertices: {line!r}")
            triangles += [[face[0], face[i], face[i + 1]] for i in range(1, len(face) - 1)]
            if len(triangles) > MAX_TRIANGLES:
                raise MeshFileError(path, f"more than {MAX_TRIANGLES} triangles")
    if not triangles:
        raise MeshFileError(path, "holds no face ('f' line)")
    return np.array(vertices, dtype=float), np.array(triangles, dtype=np.int64)


def _obj_vertex(
    path: str | os.PathLike[str], number: int, line: str, words: list[str]
) -> list[float]:
    if len(words) < 4:
        raise MeshFileError(path, f"line {number}: 'v' needs 3 numbers: {quote(line)}")
    try:
        xyz = [float(w) for w in words[1:4]]
    except ValueError:
        raise MeshFileError(path, f"line {number}: not a number: {quote(line)}") from None
    if not all(math.isfinite(x) for x in xyz):
        raise MeshFileError(path, f"line {number}: a coordinate is not finite: {quote(line)}")
    return xyz


def _obj_index(path: str | os.PathLike[str], number: int, line: str, word: str, n: int) -> int:
    """0-based index of the vertex reference ``word`` given ``n`` vertices so far."""
    try:
        i = int(word.split("/")[0])
    except ValueError:
        raise MeshFileError(path, f"line {number}: bad vertex index {word!r}") from None
    k = i - 1 if i > 0 else n + i
    if i == 0 or not 0 <= k < n:
        raise MeshFileError(
            path, f"line {number}: vertex {i} does not exist ({n} vertices so far): {quote(line)}"
        )
    return k
