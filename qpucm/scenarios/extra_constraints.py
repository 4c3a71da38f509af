"""Scenario specs (mm, degrees) of the constraints a scenario adds to its QP: a second wall
(``port``), a ``canal`` and a ``cone`` of directions.

The factory lives in the configuration layer (it reads scenario mappings with
:class:`~qpucm.fields.Fields`); the classes it builds are plain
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
from qpucm.exceptions import ConfigError, quote
from qpucm.fields import Fields
from qpucm.geometry.incision import Incision
from qpucm.units import M_PER_MM, RAD_PER_DEG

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


#: Ranges: positions within 5 m, a port's or station's radius up to 100 mm, at most 64
#: stations, a cone's half-angle in (0, 90) degrees.
MAX_POSITION_MM = 5000.0
MAX_RADIUS_MM = 100.0
MAX_STATIONS = 64


def _facets(f: Fields) -> int:
    return f.integer("facets", 16, minimum=3, maximum=256)


def _port(f: Fields, _main: Incision | None) -> UCMPort:
    centre = f.vector("centre_mm", bound=MAX_POSITION_MM, unit="mm") * M_PER_MM
    normal = f.vector("normal", nonzero=True)
    d_max = f.number("d_max_mm", positive=True, maximum=MAX_RADIUS_MM, unit="mm") * M_PER_MM
    return UCMPort.at(centre, normal, d_max, f.string("name", "port"), _facets(f))


def _canal(f: Fields, _main: Incision | None) -> Canal:
    where = f.name("stations_mm")
    stations = f.points("stations_mm", bound=MAX_POSITION_MM, max_count=MAX_STATIONS, unit="mm")
    if len(stations) < 2:
        raise ConfigError(where, f"must hold at least 2 stations, got {len(stations)}")
    stations = stations * M_PER_MM
    radii = f.raw("radii_mm")
    if not (isinstance(radii, list) and len(radii) == len(stations)):
        raise ConfigError(f.name("radii_mm"), f"must be a list of {len(stations)} numbers > 0")
    holder = Fields({str(k): v for k, v in enumerate(radii)}, f.name("radii_mm"))
    r = [
        holder.number(str(k), positive=True, maximum=MAX_RADIUS_MM, unit="mm") for k in holder.spec
    ]
    normals = centreline_tangents(stations, where)
    return Canal(stations, np.array(r) * M_PER_MM, normals, f.string("name", "canal"), _facets(f))


def _cone(f: Fields, main: Incision | None) -> DirectionCone:
    alpha = f.number("alpha_deg", positive=True, maximum=89.999, unit="deg")
    where = f.raw("incision", "main")
    if where == "main":
        if main is None:
            raise ConfigError(f.name("incision"), "'main' needs the scenario's incision")
        incision = main
    elif isinstance(where, dict):
        g = f.section("incision")
        centre = g.vector("centre_mm", bound=MAX_POSITION_MM, unit="mm") * M_PER_MM
        incision = Incision(centre, g.vector("normal", nonzero=True))
        g.done()
    else:
        raise ConfigError(
            f.name("incision"), f"must be main or {{centre_mm, normal}}, got {quote(where)}"
        )
    return DirectionCone(incision, alpha * RAD_PER_DEG, f.string("name", "cone"), _facets(f))


_BUILDERS: dict[str, Callable[[Fields, Incision | None], ExtraConstraint]] = {
    "port": _port,
    "canal": _canal,
    "cone": _cone,
}
