"""Compile (or load from the cache) the kernels of the compiled step once per process,
before the first step, so that no step pays for a compilation (the notice that kernels
are being compiled comes from :mod:`qpucm.kernels.jit`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from qpucm.kernels.jit import JIT_ENABLED

_done = False


def warm_up(dry_run: Callable[[], None]) -> float:
    """Run ``dry_run`` (a caller's call of each of its kernels, on copies of its data) once
    per process: the kernels' argument types are the same for every controller. Returns
    the seconds it took (0 after the first call, or under ``NUMBA_DISABLE_JIT=1``)."""
    global _done
    if _done or not JIT_ENABLED:
        return 0.0
    t0 = time.perf_counter()
    dry_run()
    _done = True
    return time.perf_counter() - t0
