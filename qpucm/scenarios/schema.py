"""Compatibility home of the strict field reader, now :class:`qpucm.fields.Fields`; unit
factors are in :mod:`qpucm.units` (the old ``MM``/``DEG`` aliases are gone: ``MM`` meant
``1e-3`` here and ``1e3`` in the constraints)."""

from __future__ import annotations

from qpucm.fields import Fields, interval, quote

__all__ = ["Fields", "interval", "quote"]
