"""A strict reader of nested input mappings: typed fields, stated ranges, clear errors.

Every access names the field it reads; :meth:`Fields.done` then rejects any key that was
not read, listing the allowed ones. Errors are :class:`qpucm.exceptions.ConfigError` whose
``field`` is the dotted path (``"incision.d_max_mm"``) and whose message states what is
allowed and quotes at most :data:`qpucm.exceptions.QUOTE_CHARS` characters of the bad value.

Every number read here is a finite ``int``/``float`` (never a string, a bool, NaN or inf),
converted to float without overflow, and checked against its range *in the unit of the key*
(the caller multiplies by a factor of :mod:`qpucm.units` afterwards, so a value within its
range stays finite after the conversion). This module is a base layer: anything may import
it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError, quote

REQUIRED: Any = object()
"""Default of a field that must be given."""
_REQUIRED = REQUIRED

__all__ = ["REQUIRED", "Fields", "interval", "quote"]


def interval(
    lo: float | None, hi: float | None, *, open_lo: bool = False, open_hi: bool = False
) -> str:
    """``"(0, 1]"``-style text of a range; ``None`` is an unbounded side."""
    left = "(-inf" if lo is None else f"{'(' if open_lo else '['}{lo:g}"
    right = "inf)" if hi is None else f"{hi:g}{')' if open_hi else ']'}"
    return f"{left}, {right}"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _as_float(v: Any) -> float | None:
    """``float(v)``, or None when it overflows or is not finite."""
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


class Fields:
    """Typed, tracked access to one mapping of an input (a scenario section, a message).

    Args:
        spec: the mapping (from YAML or JSON).
        field: its dotted name, used in error messages.
    """

    def __init__(self, spec: Any, field: str) -> None:
        if not isinstance(spec, Mapping):
            raise ConfigError(field, f"must be a mapping, got {type(spec).__name__}")
        for key in spec:
            if not isinstance(key, str):
                raise ConfigError(field, f"keys must be strings, got {quote(key)}")
        self.spec = spec
        self.field = field
        self.read: list[str] = []

    def name(self, key: str) -> str:
        return f"{self.field}.{key}" if self.field else key

    def has(self, key: str) -> bool:
        return key in self.spec

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        """The value of ``key`` as given (or ``default``); raises if required and missing."""
        self.read.append(key)
        if key in self.spec:
            return self.spec[key]
        if default is _REQUIRED:
            raise ConfigError(self.name(key), "is required")
        return default

    def number(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
        negative: bool = False,
        unit: str = "",
    ) -> float:
        """A finite real number in its range, in the key's own unit.

        The range is ``[minimum, maximum]``; ``positive`` makes the low side ``(0`` and
        ``negative`` the high side ``0)``. ``unit`` is only shown in messages.
        """
        v = self.raw(key, default)
        if not _is_number(v):
            raise ConfigError(self.name(key), f"must be a number, got {quote(v)}")
        x = _as_float(v)
        if x is None:
            what = "too large to be a number" if isinstance(v, int) else f"not finite: {v!r}"
            raise ConfigError(self.name(key), f"must be finite, got {quote(v)} ({what})")
        lo = 0.0 if positive else minimum
        hi = 0.0 if negative else maximum
        allowed = interval(lo, hi, open_lo=positive, open_hi=negative) + (
            f" {unit}" if unit else ""
        )
        suffix = f" (allowed: {allowed})" if lo is not None and hi is not None else ""
        if lo is not None and (x <= lo if positive else x < lo):
            raise ConfigError(
                self.name(key), f"must be {'>' if positive else '>='} {lo:g}{suffix}, got {x:g}"
            )
        if hi is not None and (x >= hi if negative else x > hi):
            if negative:  # the sign is the message; the range follows
                raise ConfigError(self.name(key), f"must be < 0{suffix}, got {x:g}")
            bound = f"in {allowed}" if lo is not None else f"<= {hi:g}"
            raise ConfigError(self.name(key), f"must be {bound}, got {x:g}")
        return x

    def integer(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        minimum: int | None = None,
        maximum: int | None = None,
    ) -> int:
        """An integer in ``[minimum, maximum]``."""
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(self.name(key), f"must be an integer, got {quote(v)}")
        allowed = f" (allowed: {minimum}..{maximum})" if None not in (minimum, maximum) else ""
        if minimum is not None and v < minimum:
            raise ConfigError(self.name(key), f"must be >= {minimum}{allowed}, got {quote(v)}")
        if maximum is not None and v > maximum:
            raise ConfigError(self.name(key), f"must be <= {maximum}{allowed}, got {quote(v)}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise ConfigError(self.name(key), f"must be true or false, got {quote(v)}")
        return v

    def string(self, key: str, default: Any = _REQUIRED, choices: Sequence[str] = ()) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise ConfigError(self.name(key), f"must be a string, got {quote(v)}")
        if choices and v not in choices:
            raise ConfigError(
                self.name(key), f"{quote(v)} is not allowed; allowed: {', '.join(choices)}"
            )
        return v

    def choice(self, key: str, options: Sequence[Any]) -> Any:
        """One of ``options`` (strings or booleans); the first is the default."""
        v = self.raw(key, options[0])
        same_kind = isinstance(v, bool) == isinstance(options[0], bool)
        if not same_kind or not isinstance(v, (str, bool)) or v not in options:
            raise ConfigError(
                self.name(key),
                f"got {quote(v)}; allowed: {', '.join(str(o) for o in options)}",
            )
        return v

    def vector(
        self,
        key: str,
        default: Any = _REQUIRED,
        size: int = 3,
        *,
        bound: float | None = None,
        nonzero: bool = False,
        unit: str = "",
    ) -> np.ndarray:
        """A list of ``size`` finite numbers, each with ``|x| <= bound``; ``nonzero``: a
        direction (norm > 1e-12)."""
        v = self.raw(key, default)
        ok = isinstance(v, (list, tuple)) and len(v) == size and all(_is_number(x) for x in v)
        xs = [_as_float(x) for x in v] if ok else []
        if not ok or any(x is None for x in xs):
            raise ConfigError(
                self.name(key), f"must be a list of {size} finite numbers, got {quote(v)}"
            )
        out = np.asarray(xs, float)
        if bound is not None and float(np.max(np.abs(out), initial=0.0)) > bound:
            raise ConfigError(
                self.name(key),
                f"components must be in {interval(-bound, bound)}{' ' + unit if unit else ''}, "
                f"got {quote(v)}",
            )
        if nonzero and float(np.linalg.norm(out)) < 1e-12:
            raise ConfigError(self.name(key), f"must be a non-zero vector, got {quote(v)}")
        return out

    def points(
        self, key: str, default: Any = _REQUIRED, *, bound: float, max_count: int, unit: str = ""
    ) -> np.ndarray:
        """A list of at most ``max_count`` points [x, y, z] with ``|x| <= bound``: (n, 3)."""
        v = self.raw(key, default)
        ok = isinstance(v, (list, tuple)) and len(v) <= max_count
        ok = ok and all(
            isinstance(p, (list, tuple)) and len(p) == 3 and all(_is_number(x) for x in p)
            for p in v
        )
        xs = [_as_float(x) for p in v for x in p] if ok else []
        if not ok or any(x is None for x in xs):
            raise ConfigError(
                self.name(key),
                f"must be a list of at most {max_count} [x, y, z] finite numbers, got {quote(v)}",
            )
        out = np.asarray(xs, float).reshape(-1, 3)
        if out.size and float(np.max(np.abs(out))) > bound:
            raise ConfigError(
                self.name(key),
                f"coordinates must be in {interval(-bound, bound)}{' ' + unit if unit else ''}",
            )
        return out

    def section(self, key: str, default: Any = _REQUIRED) -> Fields:
        """The nested mapping ``key`` (``{}`` when absent and ``default`` is ``{}``)."""
        return Fields(self.raw(key, default), self.name(key))

    def done(self) -> None:
        """Reject any key that was never read."""
        allowed = list(dict.fromkeys(self.read))
        for key in self.spec:
            if key not in allowed:
                raise ConfigError(
                    self.name(key), f"unknown key; allowed: {', '.join(allowed) or '(none)'}"
                )
