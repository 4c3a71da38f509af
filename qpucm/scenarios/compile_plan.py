"""Compiling before a cluster starts: the first run of each kind of a batch (a compare, a
sweep) is prepared in this process (:func:`qpucm.scenarios.runner.prepare`, its dry run
included, :mod:`qpucm.scenarios.dry_run`), so that numba's cache on disk holds every kernel
the batch calls before the cluster's workers start: each worker then loads the kernels
instead of compiling the same ones side by side.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable
from typing import TYPE_CHECKING

from qpucm.exceptions import QpucmError
from qpucm.scenarios.runner import prepare

if TYPE_CHECKING:
    from qpucm.scenarios.model import Scenario

#: A run to compile for before a cluster starts: its :func:`spec_kind` and how to build it
#: (``() -> (scenario, controller name or None, solver or None)``).
PlannedRun = tuple[Hashable, Callable[[], "tuple[Scenario, str | None, str | None]"]]


def spec_kind(value: object) -> Hashable:
    """``value`` (a scenario spec, an override's value) with every number replaced by its
    sign: two runs of one kind differ in numbers only, which change no kernel's argument
    types, except where a zero turns a feature off (``pivot_weight: 0``): hence the sign."""
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, (int, float)):
        return ("number", (value > 0) - (value < 0))
    if isinstance(value, str):
        try:
            return spec_kind(float(value))
        except ValueError:
            return value
    if isinstance(value, dict):
        return tuple(sorted((str(k), spec_kind(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(spec_kind(v) for v in value)
    return repr(value)


def compile_runs(runs: Iterable[PlannedRun]) -> int:
    """Prepare (:func:`qpucm.scenarios.runner.prepare`, its dry run included) the first run
    of each kind in this process, so that numba's cache on disk holds every kernel they
    call before the workers of a cluster start: each then loads them instead of compiling
    the same kernels side by side. A run that cannot be built is left to its worker, which
    reports its error. Returns the number of runs prepared."""
    seen: set[Hashable] = set()
    for kind, build in runs:
        if kind in seen:
            continue
        seen.add(kind)
        try:
            sc, controller, solver = build()
            prepare(sc, controller, solver)
        except QpucmError:
            continue
    return len(seen)
