"""Compile (or load from the cache) the kernels of the compiled step once per process,
before the first step, so that no step pays for a compilation (the notice that kernels
are being compiled comes from :mod:`qpucm.kernels.jit`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable

from qpucm.kernels.jit import JIT_ENABLED

_done: set[Hashable] = set()


def warm_up(dry_run: Callable[[], None], kind: Hashable) -> float:
    """Run ``dry_run`` (a caller's call of each of its kernels, on copies of its data) once
    per process and ``kind``: the kernels' argument types are the same for every controller
    of one kind (the compiled step's robot kind: the hexapod's kernels have a specialisation
    of their own, and the Panda's dry run calls its own products too). Returns the seconds
    it took (0 after the first call, or under ``NUMBA_DISABLE_JIT=1``)."""
    if kind in _done or not JIT_ENABLED:
        return 0.0
    t0 = time.perf_counter()
    dry_run()
    _done.add(kind)
    return time.perf_counter() - t0
