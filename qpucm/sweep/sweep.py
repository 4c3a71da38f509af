"""A whole sweep: expand the spec, skip the runs already stored, run the rest on Dask and
store each row as it finishes. Running the same spec again runs only what is missing.

A sweep holds its folder's lock from start to end (a second sweep into the folder is
refused with :class:`~qpucm.sweep.store.FolderBusy`); an unreadable part file is moved
aside with a warning, and its runs are run again."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from qpucm.sweep.engine import (
    Counts,
    Outcome,
    ProgressBar,
    compile_sweep_runs,
    dask_client,
    map_completed,
)
from qpucm.sweep.execute import ERROR, HASH, run_one
from qpucm.sweep.runs import RunConfig, expand
from qpucm.sweep.spec import SweepSpec
from qpucm.sweep.store import ResultStore

#: Merge the store's files into one when a sweep starts with more than this many.
COMPACT_ABOVE = 64


@dataclass
class SweepResult:
    """What one ``qpucm sweep`` session did.

    Attributes:
        total: distinct runs of the spec. stored_before: of them, already in the store.
        submitted: runs sent to the cluster. done: rows written this session.
        failed: runs that ended in an exception (not stored; the next session retries them).
        errors: runs stored with ``run.error`` (a bad combination of values).
        duplicates: results dropped because their hash was already stored.
        interrupted: Ctrl-C (or a callback's KeyboardInterrupt) stopped the session.
        wall_s: wall time of the session, s. workers: workers of the cluster at its start.
        failures: one line per failed run.
        moved_aside: unreadable part files moved to ``runs/corrupt/`` (their runs re-run).
    """

    total: int
    stored_before: int
    submitted: int = 0
    done: int = 0
    failed: int = 0
    errors: int = 0
    duplicates: int = 0
    interrupted: bool = False
    wall_s: float = 0.0
    workers: int = 0
    failures: list[str] = field(default_factory=list)
    moved_aside: list[str] = field(default_factory=list)

    @property
    def missing(self) -> int:
        return self.total - self.stored_before - self.done


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    scheduler: str | None = None,
    workers: int = 0,
    progress: bool = True,
    on_result: Callable[[Counts], None] | None = None,
    client: Any = None,
    dashboard: bool = False,
) -> SweepResult:
    """Run the runs of ``spec`` missing from the store in ``out``.

    The runs go to ``client`` (a ``distributed.Client``) when given, else to ``scheduler``
    or to an embedded cluster of ``workers`` processes (0: one per core; with its dashboard
    on 127.0.0.1 if ``dashboard``).
    ``on_result`` is called after each finished run (a test may raise KeyboardInterrupt
    from it). Ctrl-C cancels the runs in flight and keeps every row already written.
    Raises :class:`~qpucm.sweep.store.FolderBusy` if another sweep is writing ``out``.
    """
    runs = expand(spec)
    store = ResultStore(out)
    with store.lock():
        return _run_locked(
            spec, runs, store, scheduler, workers, progress, on_result, client, dashboard
        )


def _run_locked(
    spec: SweepSpec,
    runs: list[RunConfig],
    store: ResultStore,
    scheduler: str | None,
    workers: int,
    progress: bool,
    on_result: Callable[[Counts], None] | None,
    client: Any,
    dashboard: bool,
) -> SweepResult:
    t0 = time.perf_counter()
    if len(store.parts()) > COMPACT_ABOVE:
        store.compact()
    stored = store.hashes()
    todo = [r for r in runs if r.hash not in stored]
    result = SweepResult(total=len(runs), stored_before=len(runs) - len(todo))
    result.moved_aside = [str(p) for p in store.moved_aside]
    if not todo:
        return result
    counts = Counts(total=len(todo), started_at=time.perf_counter())
    bar = ProgressBar(len(todo), spec.name, enabled=progress)
    try:
        with _client(client, scheduler, workers, dashboard, todo) as client:
            result.submitted = len(todo)
            result.workers = len(client.scheduler_info()["workers"])
            if dashboard and scheduler is None:
                print(f"qpucm: dashboard: {client.dashboard_link}", file=sys.stderr, flush=True)
            outcomes = map_completed(client, run_one, todo, [f"qpucm-run-{r.hash}" for r in todo])
            try:
                for batch in outcomes:
                    _record(batch, spec, store, stored, result, counts)
                    bar.update(counts)
                    if on_result is not None:
                        on_result(counts)
            except KeyboardInterrupt:
                result.interrupted = True
            finally:
                outcomes.close()
    except KeyboardInterrupt:  # during the cluster's start or shutdown
        result.interrupted = True
    finally:
        bar.close()
    if not result.interrupted:
        store.compact()
    result.moved_aside = [str(p) for p in store.moved_aside]
    result.wall_s = time.perf_counter() - t0
    store.log_session(_session(spec, result, scheduler))
    return result


def _session(spec: SweepSpec, result: SweepResult, scheduler: str | None) -> dict[str, Any]:
    from datetime import datetime, timezone

    from qpucm.report.markdown import machine_line

    info = {k: v for k, v in asdict(result).items() if k != "failures"}
    info.update(
        sweep=spec.name,
        finished_utc=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        scheduler=scheduler or "embedded LocalCluster",
        machine=machine_line(),
    )
    return info


@contextmanager
def _client(
    client: Any, scheduler: str | None, workers: int, dashboard: bool, todo: list[RunConfig]
) -> Iterator[Any]:
    if client is not None:
        yield client
        return
    # the kernels compiled once here, before the workers start (they load the cache)
    with dask_client(scheduler, workers, dashboard, lambda: compile_sweep_runs(todo)) as own:
        yield own


def _record(
    batch: list[Outcome],
    spec: SweepSpec,
    store: ResultStore,
    stored: set[str],
    result: SweepResult,
    counts: Counts,
) -> None:
    """Store a batch of outcomes as one file (once per hash) before waiting for more."""
    rows = []
    for oc in batch:
        row = oc.result
        if row is None:
            counts.failed += 1
            result.failed += 1
            result.failures.append(f"{oc.item.command()}: {type(oc.error).__name__}: {oc.error}")
        elif row[HASH] in stored:
            result.duplicates += 1
        else:
            row["run.sweep"] = spec.name
            stored.add(row[HASH])
            rows.append(row)
    store.append(rows)
    counts.done += len(rows)
    result.done += len(rows)
    result.errors += sum(bool(r.get(ERROR)) for r in rows)
