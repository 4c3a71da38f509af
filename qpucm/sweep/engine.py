"""Running many independent tasks on Dask: an embedded ``LocalCluster`` (one
single-threaded worker process per core) or an existing cluster (``tcp://HOST:PORT``,
started with ``dask scheduler`` and ``dask worker``).

The embedded cluster is private to its client: the scheduler, the nannies and the workers
listen on 127.0.0.1 only and speak TLS with credentials made for this cluster alone
(``Security.temporary()``, mutual certificates), so another local process cannot connect to
it and run code in the workers. It serves no HTTP at all unless a dashboard is asked for
(distributed starts the scheduler's HTTP server, on 8787, and one per worker even without a
dashboard: they are stopped as the cluster starts).

Results come back in completion order (``as_completed``), so the caller stores each one as
it finishes. A task that raises is retried (``RETRIES``); the scheduler resubmits the
tasks of a worker that dies. Ctrl-C cancels the futures and closes the cluster.
"""

from __future__ import annotations

import functools
import logging
import time
import uuid
from collections.abc import Callable, Generator, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from qpucm.exceptions import ConfigError

#: Retries of a task that raised (a crashed worker's tasks are rescheduled by Dask itself).
RETRIES = 2
#: Resubmissions of a task whose result was lost with its worker.
RESUBMITS = 3
#: Seconds to wait for a cluster to answer or to start.
CONNECT_TIMEOUT_S = 30


#: Where the embedded cluster listens, and its dashboard's port when one is asked for.
LOOPBACK = "127.0.0.1"
DASHBOARD_PORT = 8787


@contextmanager
def dask_client(
    scheduler: str | None = None,
    workers: int = 0,
    dashboard: bool = False,
    compile_first: Callable[[], object] | None = None,
) -> Iterator[Any]:
    """A ``distributed.Client`` on ``scheduler``, or on an embedded ``LocalCluster`` of
    ``workers`` processes (default: one per core); closed (cluster included) on exit.

    The embedded cluster accepts only this client (TLS, temporary credentials) and serves
    no HTTP unless ``dashboard`` (then its dashboard is on 127.0.0.1:8787, or the next free
    port). ``compile_first`` (e.g. :func:`qpucm.scenarios.compile_plan.compile_runs` of the
    tasks) runs in this process before the embedded cluster's workers start: they share
    numba's cache on disk, and so load the kernels it compiled instead of each compiling
    them side by side (another scheduler's workers may not share this cache: not run)."""
    from distributed import Client, LocalCluster

    if scheduler:
        if not scheduler.startswith(("tcp://", "tls://", "inproc://")):
            raise ConfigError("--scheduler", f"must look like tcp://HOST:PORT, got {scheduler!r}")
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except OSError as err:
            raise ConfigError("--scheduler", f"cannot reach {scheduler}: {err}") from None
        try:
            yield client
        finally:
            client.close()
        return
    if workers < 0:
        raise ConfigError("--workers", f"must be >= 0 (0: one per core), got {workers}")
    from distributed.security import Security

    from qpucm.kernels.precompile import ENV_SWITCH, cores

    if compile_first is not None:
        compile_first()
    n_workers = workers or cores()
    security = Security.temporary()  # in memory only; sent to the workers with their spec
    cluster = LocalCluster(
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        host=LOOPBACK,
        protocol="tls://",
        security=security,
        # distributed starts the scheduler's HTTP server even with dashboard=False, on 8787
        # unless told otherwise: a free loopback port, and the server is stopped below
        scheduler_kwargs={
            "dashboard": dashboard,
            "dashboard_address": f"{LOOPBACK}:{DASHBOARD_PORT if dashboard else 0}",
        },
        silence_logs=logging.ERROR,
        # several workers use the cores already: no compile helper beside each of them
        env={ENV_SWITCH: "0"} if n_workers > 1 else {},
    )
    try:
        client = Client(cluster, security=security, timeout=CONNECT_TIMEOUT_S)
    except BaseException:
        cluster.close()
        raise
    try:
        client.register_plugin(_no_http_server_plugin())  # workers, restarted ones too
        if not dashboard:
            client.run_on_scheduler(_stop_http_server)
        yield client
    finally:
        client.close()
        cluster.close()


def compile_sweep_runs(runs: Sequence[Any]) -> int:
    """``compile_first`` of a sweep's :class:`qpucm.sweep.runs.RunConfig` list: the first
    run of each kind prepared here (:func:`qpucm.scenarios.compile_plan.compile_runs`)."""
    from pathlib import Path

    from qpucm.scenarios import parse_scenario
    from qpucm.scenarios.compile_plan import compile_runs, spec_kind

    def planned(rc: Any) -> Any:
        kind = (rc.controller, rc.solver, rc.base_dir, spec_kind(rc.spec))
        base = None if rc.base_dir is None else Path(rc.base_dir)
        return kind, lambda: (parse_scenario(rc.spec, base), rc.controller, rc.solver or None)

    return compile_runs(planned(rc) for rc in runs)


def _stop_http_server(dask_scheduler: Any = None, dask_worker: Any = None) -> None:
    """Stop the HTTP server (dashboard, /metrics, /health, /json) of a scheduler or a worker;
    run in its event loop (``run_on_scheduler``, a worker plugin's ``setup``)."""
    server = dask_scheduler if dask_scheduler is not None else dask_worker
    http = getattr(server, "http_server", None)
    if http is not None:
        http.stop()
        server.services.pop("dashboard", None)


@functools.cache
def _no_http_server_class() -> type:
    # defined on first use, so that importing this module does not import distributed;
    # Dask sends it to the workers by value (cloudpickle)
    from distributed.diagnostics.plugin import WorkerPlugin

    class NoHttpServer(WorkerPlugin):
        """Stop the worker's HTTP server (a worker has one even without a dashboard)."""

        name = "qpucm-no-http-server"
        idempotent = True

        def setup(self, worker: Any) -> None:
            _stop_http_server(dask_worker=worker)

    return NoHttpServer


def _no_http_server_plugin() -> Any:
    return _no_http_server_class()()


@dataclass
class Outcome:
    """One finished task: its item (``index`` in the items), and its result or the
    exception it ended with."""

    item: Any
    index: int
    result: Any = None
    error: BaseException | None = None


def map_completed(
    client: Any,
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    keys: Sequence[str] | None = None,
    retries: int = RETRIES,
) -> Generator[list[Outcome], None, None]:
    """Submit ``fn(item)`` for every item and yield the outcomes as they complete, in
    batches: each batch holds every task that had completed when it was taken.

    ``keys`` name the tasks (unique per item; Dask runs a key once, so a duplicate key is
    one task). Closing the generator early (an exception, Ctrl-C) cancels what is left.
    """
    from distributed import as_completed

    if keys is None:
        tag = uuid.uuid4().hex[:8]
        keys = [f"qpucm-{tag}-{i}" for i in range(len(items))]
    by_key = dict(zip(keys, items, strict=True))
    index = {k: i for i, k in enumerate(keys)}

    def submit(key: str) -> Any:
        return client.submit(fn, by_key[key], key=key, retries=retries, pure=False)

    futures = {k: submit(k) for k in by_key}
    resubmitted = dict.fromkeys(by_key, 0)
    pending = as_completed(list(futures.values()))
    try:
        for batch in pending.batches():
            out = []
            for fut in batch:
                key = fut.key
                if fut.status == "lost" and resubmitted[key] < RESUBMITS:
                    # Its result was on a worker that died before we fetched it: run it again.
                    resubmitted[key] += 1
                    fut.release()
                    futures[key] = submit(key)
                    pending.add(futures[key])
                    continue
                out.append(_outcome(fut, by_key[key], index[key]))
                fut.release()
            if out:
                yield out
    finally:
        client.cancel([f for f in futures.values() if not f.done()])


def _outcome(fut: Any, item: Any, index: int) -> Outcome:
    if fut.status == "finished":
        return Outcome(item, index, result=fut.result())
    error = fut.exception() if fut.status == "error" else None
    return Outcome(item, index, error=error or RuntimeError(f"task {fut.status} ({fut.key})"))


@dataclass
class Counts:
    """Progress of a batch: what is done, what failed, out of how many (this session)."""

    total: int
    done: int = 0
    failed: int = 0
    started_at: float = 0.0

    def eta_s(self) -> float | None:
        finished = self.done + self.failed
        if not finished:
            return None
        return (time.perf_counter() - self.started_at) / finished * (self.total - finished)


class ProgressBar:
    """A tqdm bar on stderr: runs done, runs failed, ETA (tqdm's own estimate)."""

    def __init__(self, total: int, label: str, enabled: bool = True) -> None:
        import sys

        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="run", desc=label, file=sys.stderr, disable=not enabled)
        self.bar.set_postfix_str("failed 0")

    def update(self, counts: Counts) -> None:
        self.bar.set_postfix_str(f"failed {counts.failed}", refresh=False)
        self.bar.update(counts.done + counts.failed - self.bar.n)

    def close(self) -> None:
        self.bar.close()
