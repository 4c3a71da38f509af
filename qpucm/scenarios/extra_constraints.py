"""Scenario specs (mm, degrees) of the constraints a scenario adds to its QP: a second wall
(``port``), a ``canal`` and a ``cone`` of directions.

The factory lives in the configuration layer (it reads scenario mappings with
:class:`~qpucm.scenarios.schema.Fields`); the classes it builds are plain
:mod:`qpucm.constraints` objects on the State protocol. Specs::

    {type: port,  centre_mm: [x, y, z], normal: [x, y, z], d_max_mm: 1.5, name: membrane,
                  facets: 16}
    {type: canal, stations_mm: [[x, y, z], ...], radii_mm: [r, ...], name: canal, facets: 16}
    {type: cone,  alpha_deg: 5, incision: main | {centre_mm: [x, y, z], normal: [x, y, z]},
                  name: cone, facets: 16}

``name`` and ``facets`` are optional; a canal's station normals are its centreline's
finite-difference tangents.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from qpucm.constraints.canal import Canal, centreline_tangents
from qpucm.constraints.cone import DirectionCone
from qpucm.constraints.port import UCMPort
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.scenarios.schema import DEG, MM, Fields

ExtraConstraint = UCMPort | Canal | DirectionCone
EXTRA_TYPES = ("port", "canal", "cone")


def make_extra_constraint(spec: Any, field: str, main: Incision | None = None) -> ExtraConstraint:
    """The constraint of one entry of a scenario's ``constraints:`` list.

    Args:
        spec: the entry (a mapping, lengths in mm and angles in degrees).
        field: its dotted name for errors (``"constraints[1]"``).
        main: the scenario's incision, for a cone with ``incision: main``.

    Raises:
        ConfigError: naming ``field.key`` and what is allowed, on any bad or unknown key.
    """
    f = Fields(spec, field)
    kind = f.string("type", choices=EXTRA_TYPES)
    out = _BUILDERS[kind](f, main)
    f.done()
    return out


def _facets(f: Fields) -> int:
    return f.integer("facets", 16, minimum=3)


def _port(f: Fields, _main: Incision | None) -> UCMPort:
    centre = f.vector("centre_mm") * MM
    normal = _normal(f)
    d_max = f.number("d_max_mm", positive=True) * MM
    return UCMPort.at(centre, normal, d_max, f.string("name", "port"), _facets(f))


def _normal(f: Fields) -> np.ndarray:
    n = f.vector("normal")
    if np.linalg.norm(n) < 1e-12:
        raise ConfigError(f.name("normal"), "must be a non-zero [x, y, z]")
    return n


def _canal(f: Fields, _main: Incision | None) -> Canal:
    stations = _points(f.raw("stations_mm"), f.name("stations_mm")) * MM
    radii = f.raw("radii_mm")
    if not (isinstance(radii, list) and len(radii) == len(stations)):
        raise ConfigError(f.name("radii_mm"), f"must be a list of {len(stations)} numbers > 0")
    holder = Fields({str(k): v for k, v in enumerate(radii)}, f.name("radii_mm"))
    r = np.array([holder.number(str(k), positive=True) for k in range(len(radii))])
    normals = centreline_tangents(stations, f.name("stations_mm"))
    return Canal(stations, r * MM, normals, f.string("name", "canal"), _facets(f))


def _points(value: Any, field: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) < 2:
        raise ConfigError(field, f"must be a list of at least 2 [x, y, z], got {value!r}")
    holder = Fields({str(k): v for k, v in enumerate(value)}, field)
    return np.array([holder.vector(str(k)) for k in range(len(value))])


def _cone(f: Fields, main: Incision | None) -> DirectionCone:
    alpha = f.number("alpha_deg", positive=True)
    if alpha >= 90.0:
        raise ConfigError(f.name("alpha_deg"), f"must be in (0, 90), got {alpha:g}")
    where = f.raw("incision", "main")
    if where == "main":
        if main is None:
            raise ConfigError(f.name("incision"), "'main' needs the scenario's incision")
        incision = main
    elif isinstance(where, dict):
        g = f.section("incision")
        incision = Incision(g.vector("centre_mm") * MM, _normal(g))
        g.done()
    else:
        raise ConfigError(
            f.name("incision"), f"must be main or {{centre_mm, normal}}, got {where!r}"
        )
    return DirectionCone(incision, alpha * DEG, f.string("name", "cone"), _facets(f))


_BUILDERS: dict[str, Callable[[Fields, Incision | None], ExtraConstraint]] = {
    "port": _port,
    "canal": _canal,
    "cone": _cone,
}
