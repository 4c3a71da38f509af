"""Every hard constraint's true margin, by name, for the step record and the stall reason.

The monitor (:class:`~qpucm.constraints.monitor.ConstraintMonitor`) grades its constraints
in a fixed order: in the inside phase the main incision's lateral constraint, the extra
constraints, then the strokes; outside, the strokes alone. :class:`MarginKeys` names each
of them once, so that a step's :class:`~qpucm.constraints.monitor.Verdict` becomes a
mapping ``{name: signed margin}`` (SI: m, or rad for an angle) without grading anything
again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from qpucm.constraints.base import Constraint, Rows
from qpucm.constraints.monitor import ConstraintMonitor, Verdict
from qpucm.exceptions import GeometryError

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Array
    from qpucm.tasks.state import State

#: A constraint counts as active when its margin is at most this, m (it holds the tool).
ACTIVE_MARGIN_M = 1e-5
#: The same for a constraint on an angle, rad (0.0057 degrees).
ACTIVE_MARGIN_RAD = 1e-4
#: A constraint's rows bind a command when one is within this of its bound, in the rows'
#: units (mm of motion over one step for the built-ins): 1 um, the size of a step's
#: second-order correction, which the rows graded here do not carry.
BINDING_ROW = 1e-3


def unique_names(names: Sequence[str]) -> list[str]:
    """``names`` with a repeated one numbered from its second use: ``port``, ``port#2``
    (two constraints may share a name; a record's columns may not)."""
    out: list[str] = []
    seen: dict[str, int] = {}
    for name in names:
        n = seen.get(name, 0) + 1
        seen[name] = n
        key = name if n == 1 else f"{name}#{n}"
        while key in out:  # a user's own name already ending in #n
            n += 1
            key = f"{name}#{n}"
        out.append(key)
    return out


class MarginKeys:
    """The record's name and unit of each constraint a monitor grades.

    Args:
        inside: the names of the constraints graded in the inside phase only, in the
            monitor's order (the lateral one first).
        always: the names of those graded in both phases (the strokes).
        units: the units known from the start (``"m"`` or ``"rad"``).

    Attributes:
        names: every constraint's name, inside ones first, then the strokes (unique).
        units: ``{name: "m" | "rad"}``, each filled from the constraint's first margin
            when it is not known from the start.
    """

    def __init__(
        self, inside: Sequence[str], always: Sequence[str], units: Mapping[str, str] | None = None
    ) -> None:
        self.names = unique_names([*inside, *always])
        self._inside = self.names
        self._always = self.names[len(inside) :]
        #: the names of the constraints after the lateral one (the extra ones)
        self.extra = self.names[1 : len(inside)]
        known = units or {}
        self.units: dict[str, str] = {n: known[n] for n in self.names if n in known}

    @classmethod
    def of_monitor(cls, monitor: ConstraintMonitor, mode: str) -> MarginKeys:
        """The keys of ``monitor``'s constraints: its first inside constraint, the
        incision's lateral one, is named by the incision's ``mode`` (``rcm`` or ``ucm``, as
        its :class:`~qpucm.constraints.base.Margin` is), the others by their ``name``."""
        inside: Sequence[Constraint] = monitor.inside
        always: Sequence[Constraint] = monitor.always
        names = [mode if k == 0 else c.name for k, c in enumerate(inside)]
        units = {mode: "m"} if inside else {}
        keys = cls(names, [c.name for c in always], units)
        for name, c in zip(keys._always, always, strict=True):
            keys.units[name] = str(getattr(c, "unit", "m"))
        return keys

    def of(self, verdict: Verdict) -> dict[str, float]:
        """``{name: margin}`` (SI) of a verdict: every constraint in the inside phase, the
        strokes alone outside (told apart by how many margins it holds)."""
        margins = verdict.margins
        names = self._inside if len(margins) == len(self._inside) else self._always
        if len(margins) != len(names):
            raise ValueError(f"a verdict of {len(margins)} margins for constraints {names}")
        if len(self.units) < len(self.names):
            for name, m in zip(names, margins, strict=True):
                self.units.setdefault(name, m.unit)
        return {name: m.margin for name, m in zip(names, margins, strict=True)}

    def active(self, margins: Mapping[str, float], binding: Sequence[str] = ()) -> list[str]:
        """The constraints of ``margins`` (a step's, SI) that hold the tool: margin at most
        :data:`ACTIVE_MARGIN_M` (rad: :data:`ACTIVE_MARGIN_RAD`), breached ones included,
        or named in ``binding`` (their rows bound the command: :func:`binding_rows`); each
        as ``organ (margin 0.0010 mm)``. The strokes are left to the limiters, which say
        which joint and which side."""
        out = []
        for name, margin in margins.items():
            if name in self._always or not math.isfinite(margin):
                continue
            unit = self.units.get(name, "m")
            near = margin <= (ACTIVE_MARGIN_RAD if unit == "rad" else ACTIVE_MARGIN_M)
            if near or name in binding:
                out.append(f"{name} (margin {describe_margin(margin, unit)})")
        return out


def binding_rows(
    constraints: Sequence[Constraint], names: Sequence[str], state: State, x: Array
) -> list[str]:
    """The ``names`` of the ``constraints`` whose rows at ``state`` the command ``x`` (nx,)
    meets within :data:`BINDING_ROW` of their bound (an equality always does; box bounds
    are the limiters' to tell). Rows undefined at this pose (a GeometryError) bind
    nothing."""
    out = []
    for name, c in zip(names, constraints, strict=True):
        try:
            rows = c.rows(state)
        except GeometryError:
            continue
        if not isinstance(rows, Rows):
            continue
        r = rows.M @ x
        if rows.kind == "cone":
            room = rows.radius - float(np.linalg.norm(r + rows.v))
        else:
            room = 0.0 if rows.kind == "eq" else float(np.min(rows.v - r, initial=np.inf))
        if room <= BINDING_ROW:
            out.append(name)
    return out


def describe_margin(margin: float, unit: str) -> str:
    """A margin (SI) at the edge: ``0.0010 mm`` (m) or ``0.0100 deg`` (rad)."""
    if unit == "rad":
        return f"{math.degrees(margin):.4f} deg"
    return f"{1e3 * margin:.4f} mm"
