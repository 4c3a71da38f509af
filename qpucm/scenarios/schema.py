"""A strict reader of nested scenario mappings: typed fields, units, clear errors.

Every access names the field it reads; :meth:`Fields.done` then rejects any key that was
not read, listing the allowed ones. Errors are :class:`qpucm.exceptions.ConfigError` whose
``field`` is the dotted path (``"incision.d_max_mm"``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError

_REQUIRED: Any = object()


class Fields:
    """Typed, tracked access to one mapping of a scenario.

    Args:
        spec: the mapping (from YAML).
        field: its dotted name, used in error messages.
    """

    def __init__(self, spec: Any, field: str) -> None:
        if not isinstance(spec, Mapping):
            raise ConfigError(field, f"must be a mapping, got {type(spec).__name__}")
        for key in spec:
            if not isinstance(key, str):
                raise ConfigError(field, f"keys must be strings, got {key!r}")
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
        positive: bool = False,
        negative: bool = False,
    ) -> float:
        """A finite real number, optionally > 0, < 0 or >= ``minimum``."""
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(self.name(key), f"must be a number, got {v!r}")
        try:
            v = float(v)
        except OverflowError:
            raise ConfigError(self.name(key), "is too large to be a number") from None
        if not math.isfinite(v):
            raise ConfigError(self.name(key), f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise ConfigError(self.name(key), f"must be > 0, got {v:g}")
        if negative and v >= 0:
            raise ConfigError(self.name(key), f"must be < 0, got {v:g}")
        if minimum is not None and v < minimum:
            raise ConfigError(self.name(key), f"must be >= {minimum:g}, got {v:g}")
        return v

    def integer(self, key: str, default: Any = _REQUIRED, *, minimum: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(self.name(key), f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise ConfigError(self.name(key), f"must be >= {minimum}, got {v}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise ConfigError(self.name(key), f"must be true or false, got {v!r}")
        return v

    def string(self, key: str, default: Any = _REQUIRED, choices: Sequence[str] = ()) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise ConfigError(self.name(key), f"must be a string, got {v!r}")
        if choices and v not in choices:
            raise ConfigError(
                self.name(key), f"{v!r} is not allowed; allowed: {', '.join(choices)}"
            )
        return v

    def vector(self, key: str, default: Any = _REQUIRED, size: int = 3) -> np.ndarray:
        """A list of ``size`` finite numbers."""
        v = self.raw(key, default)
        ok = isinstance(v, (list, tuple)) and len(v) == size
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        try:
            ok = ok and bool(np.isfinite(np.asarray(v, float)).all())
        except OverflowError:
            ok = False
        if not ok:
            raise ConfigError(self.name(key), f"must be a list of {size} finite numbers, got {v!r}")
        return np.asarray(v, float)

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


MM = 1e-3
DEG = math.pi / 180.0
