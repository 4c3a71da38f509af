"""A second process that compiles some kernels into the cache while this one compiles the
rest: a first run uses both cores.

numba compiles in one thread. The compiled step's dry run
(:mod:`qpucm.controllers.compiled_warmup`) first calls ``control_step.step``, whose compile
walks its whole call graph in source order: ``control_step.begin`` (the kinematics, the
monitor, the problem's build) first, ``control_step.solve_step`` (the solves and their
correction rounds: ``correct``, ``group``, ``post``) and ``control_step.summary`` last. A
helper started just before it compiles those last kernels for the same argument types and
saves them in the same numba cache; when this process's compile reaches
them, numba loads them from the cache instead of compiling them again, so a cold first run
uses both cores (``qpucm bench``'s start-up rows hold the figures, with their machine).

The helper is started only when the first kernel of the dry run is neither compiled in
this process nor in the cache (a cold start), and only with a second core; it compiles,
saves and exits by itself (its list is fixed). Whatever happens to it, this process
compiles what it needs itself: the helper can only save work, never change a result (the
cache holds what this process would have compiled from the same source, stamped with the
same :data:`qpucm.kernels.jit.SOURCES_DIGEST`, which it checks). ``QPUCM_COMPILE_HELPER=0``
turns it off.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numba

from qpucm.kernels.jit import JIT_ENABLED, SOURCES_DIGEST

#: The environment variable that turns the helper off (``0``).
ENV_SWITCH = "QPUCM_COMPILE_HELPER"
#: The environment variable naming a file the helper appends one line to per compiled
#: kernel: its name and the wall-clock time (``time.time()``, s) it was done
#: (``benchmarks/cold_start_profile.py`` reads it).
ENV_LOG = "QPUCM_COMPILE_HELPER_LOG"

#: The helper's command: the parent's sys.path (the first pickle on stdin), then :func:`main`.
_BOOT = (
    "import pickle, sys; sys.path[:] = pickle.load(sys.stdin.buffer); "
    "from qpucm.kernels.precompile import main; sys.exit(main())"
)

#: The helper's exit code when it was stopped (SIGTERM) mid-compile.
_STOPPED = 3

#: A kernel and the arguments of one of its calls from Python.
Call = tuple[Callable[..., Any], tuple[Any, ...]]


def signature(kernel: Any, args: tuple[Any, ...]) -> tuple[Any, ...]:
    """The argument types numba compiles ``kernel`` for when Python calls it with ``args``."""
    return tuple(kernel.typeof_pyval(a) for a in args)


def is_compiled_or_cached(kernel: Any, args: tuple[Any, ...]) -> bool:
    """Whether ``kernel`` for the types of ``args`` is compiled in this process or in numba's
    cache (True too when that cannot be told: then no helper is started)."""
    try:
        sig = signature(kernel, args)
        if sig in kernel.overloads:
            return True
        cache = kernel._cache
        key = cache._index_key(sig, kernel.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # numba's private cache API changed: behave as before the helper
        return True


def cores() -> int:
    """The cores this process may use (the helper's condition, and the default number of
    workers of :func:`qpucm.sweep.engine.dask_client`)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Helper:
    """The helper process (see the module); :meth:`finish` ends it."""

    def __init__(self, process: subprocess.Popen[bytes]) -> None:
        self.process = process

    def finish(self, wait: bool = False, timeout_s: float = 120.0) -> int | None:
        """Wait for the helper (``wait``), or stop it if it is still compiling (this process
        then compiled its kernels already). Its exit code: 0 when it compiled them all;
        None when it was stopped."""
        if not wait and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)  # it removes a half-written file
        try:
            code = self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return None
        return None if code in (_STOPPED, -signal.SIGTERM) else code


def start(jobs: Sequence[Call], unless: Call) -> Helper | None:
    """Start a helper that compiles each kernel of ``jobs`` for its arguments' types, unless
    the kernel of ``unless`` is compiled or cached for its arguments (a warm start), the
    JIT is off, ``QPUCM_COMPILE_HELPER=0``, this process has one core or is a frozen
    application."""
    if not JIT_ENABLED or os.environ.get(ENV_SWITCH, "1") == "0" or cores() < 2:
        return None
    if getattr(sys, "frozen", False):  # sys.executable is the application, not Python
        return None
    if is_compiled_or_cached(*unless):
        return None
    kernels = [(k.__module__, k.__name__, signature(k, a)) for k, a in jobs]
    env = dict(os.environ)
    configured = getattr(numba.config, "CACHE_DIR", "")
    if configured:
        env["NUMBA_CACHE_DIR"] = str(configured)
    process = subprocess.Popen(
        [sys.executable, "-c", _BOOT],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    assert process.stdin is not None
    with contextlib.suppress(BrokenPipeError):
        # this process's sys.path first: the helper imports the same qpucm and numba
        process.stdin.write(pickle.dumps(list(sys.path)))
        process.stdin.write(pickle.dumps({"digest": SOURCES_DIGEST, "kernels": kernels}))
        process.stdin.close()
    return Helper(process)


class _Stop(Exception):
    """Raised in the helper by SIGTERM: an ``Exception``, so that numba's cache writer
    removes its temporary file before it propagates."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Stop


def _log(done: str) -> None:
    """One line to :data:`ENV_LOG`'s file, when it is set: ``done`` and the time."""
    path = os.environ.get(ENV_LOG, "")
    if path:
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(f"{done} {time.time():.3f}\n")


def main() -> int:
    """The helper: compile the kernels it was sent (the next pickle on stdin) into the
    cache."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        jobs = pickle.load(sys.stdin.buffer)
        if jobs["digest"] != SOURCES_DIGEST:  # another qpucm's sources: its cache differs
            return 2
        _log("start")
        for module, name, sig in jobs["kernels"]:
            getattr(importlib.import_module(module), name).compile(sig)
            _log(f"{module}.{name}")
    except _Stop:
        return _STOPPED
    return 0


if __name__ == "__main__":
    sys.exit(main())
