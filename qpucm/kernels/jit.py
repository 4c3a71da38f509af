"""The one decorator of qpucm's kernels, and where their compiled code is cached.

``njit`` is numba's ``njit(cache=True, nogil=True)``. The cache directory is, in order:

1. ``NUMBA_CACHE_DIR`` when set (numba's own variable);
2. ``QPUCM_CACHE_DIR`` when set;
3. numba's default: ``__pycache__`` beside the source, or, when the package folder is
   read-only (a system-wide install), the user's cache directory
   (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``).

The first process that needs a kernel compiles it and says so, once, in one line on
stderr (``qpucm: compiling kernels ...``: a numba compile event, not a cache load, prints
it); later processes load the cache. On this project's 2-core machine the first process
of a hexapod QP run compiles for about a minute; a later one loads in under a second
(``qpucm bench`` measures both).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])

if not os.environ.get("NUMBA_CACHE_DIR") and os.environ.get("QPUCM_CACHE_DIR"):
    setattr(numba.config, "CACHE_DIR", os.environ["QPUCM_CACHE_DIR"])  # noqa: B010

#: True when numba compiles (False under ``NUMBA_DISABLE_JIT=1``).
JIT_ENABLED = not getattr(numba.config, "DISABLE_JIT", False)

_announced = False


class _CompileNotice(numba.core.event.Listener):  # type: ignore[misc]
    """Prints the one-line notice when numba starts compiling one of qpucm's kernels."""

    def on_start(self, event: Any) -> None:
        global _announced
        dispatcher = (event.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if not _announced and module.startswith("qpucm."):
            _announced = True
            announce_compile()

    def on_end(self, event: Any) -> None:
        pass


numba.core.event.register("numba:compile", _CompileNotice())


def njit(func: F) -> F:
    """Compile ``func`` with numba (nopython, cached, releasing the GIL)."""
    compiled: Any = numba.njit(cache=True, nogil=True)(func)
    return cast(F, compiled)


def inline(func: F) -> F:
    """A helper inlined into its callers at numba's IR level: no specialisation of its own
    (an accessor called with many constant offsets would otherwise compile once per
    constant)."""
    compiled: Any = numba.njit(inline="always")(func)
    return cast(F, compiled)


def cache_dir() -> str:
    """Where numba caches the kernels (see the module docstring)."""
    configured = getattr(numba.config, "CACHE_DIR", "")
    if configured:
        return str(configured)
    here = os.path.dirname(os.path.abspath(__file__))
    if os.access(here, os.W_OK):
        return os.path.join(here, "__pycache__")
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "numba")


def announce_compile(what: str = "kernels") -> None:
    """Print the one-line notice that the first run compiles (stderr)."""
    print(f"qpucm: compiling {what} (first run; cached in {cache_dir()})", file=sys.stderr)
