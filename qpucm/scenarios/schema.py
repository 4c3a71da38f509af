"""Compatibility home of the strict field reader: use :mod:`qpucm.fields` and
:mod:`qpucm.units` in new code.

``MM`` and ``DEG`` are kept as deprecated aliases of :data:`qpucm.units.M_PER_MM` and
:data:`qpucm.units.RAD_PER_DEG` (``x_mm * MM`` is metres) for code not yet moved.
"""

from __future__ import annotations

from qpucm.fields import Fields, interval, quote
from qpucm.units import M_PER_MM, RAD_PER_DEG

MM = M_PER_MM
DEG = RAD_PER_DEG

__all__ = ["DEG", "MM", "Fields", "interval", "quote"]
