"""The compile helper: a second process that compiles kernels into the shared numba cache
(qpucm.kernels.precompile). Each test that compiles runs in a fresh interpreter with an
empty cache folder of its own."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from qpucm.kernels import jit, linalg, precompile

pytestmark = pytest.mark.skipif(not jit.JIT_ENABLED, reason="NUMBA_DISABLE_JIT=1: no compiling")


def _fresh(code: str, cache: Path, **env: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a new interpreter whose numba cache is ``cache``."""
    full_env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), **env}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=full_env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


_HELPED = """
import numpy as np
from qpucm.kernels import jit, linalg, precompile
args = (np.eye(3),)
print("before", precompile.is_compiled_or_cached(linalg.singular_range, args))
helper = precompile.start([(linalg.singular_range, args)], unless=(linalg.singular_range, args))
print("started", helper is not None)
if helper is not None:
    print("exit", helper.finish(wait=True))
print("cached", precompile.is_compiled_or_cached(linalg.singular_range, args))
linalg.singular_range(*args)
print("compiled here", jit._announced)
"""


def test_the_helper_compiles_into_the_cache_and_this_process_loads_it(tmp_path: Path):
    done = _fresh(_HELPED, tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.split("\n")
    assert "before False" in lines
    if "started False" in lines:  # one core: no helper (precompile.cores)
        pytest.skip("this machine gives the process one core: the helper is not started")
    assert "exit 0" in lines
    assert "cached True" in lines
    assert "compiled here False" in lines  # loaded from the cache: no compile notice
    assert not list(tmp_path.rglob("*.tmp.*"))


def test_the_switch_turns_the_helper_off(tmp_path: Path):
    done = _fresh(_HELPED, tmp_path, **{precompile.ENV_SWITCH: "0"})
    assert done.returncode == 0, done.stderr
    assert "started False" in done.stdout.split("\n")
    assert "compiled here True" in done.stdout.split("\n")


def test_no_helper_once_the_kernel_is_compiled_in_this_process():
    args = (np.eye(3),)
    linalg.singular_range(*args)
    assert precompile.is_compiled_or_cached(linalg.singular_range, args)
    job = (linalg.singular_range, args)
    assert precompile.start([job], unless=job) is None


def test_a_helper_of_other_sources_compiles_nothing():
    """A helper that imported another qpucm (another digest) would stamp the cache with
    its sources: it refuses instead (exit 2)."""
    jobs = {"digest": b"another qpucm", "kernels": [("qpucm.kernels.linalg", "singular_range", ())]}
    done = subprocess.run(
        [sys.executable, "-m", "qpucm.kernels.precompile"],
        input=pickle.dumps(jobs),
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2, done.stderr


def test_a_stopped_helper_leaves_no_temporary_file(tmp_path: Path):
    code = """
    import numpy as np
    from qpucm.kernels import control_step, precompile
    P, W, off = np.zeros(400), np.zeros(400), np.zeros(60, dtype=np.int64)
    job = (control_step.step_twist, (P, W, off))
    helper = precompile.start([job], unless=job)
    print("stopped", helper is not None and helper.finish() in (None, 0))
    """
    done = _fresh(code, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "stopped" in done.stdout
    assert not list(tmp_path.rglob("*.tmp.*"))


def test_the_helper_logs_each_kernel_when_asked(tmp_path, monkeypatch):
    """With QPUCM_COMPILE_HELPER_LOG set, the helper's log gets one line per call (a name
    and a time); without it, nothing is written."""
    import time

    from qpucm.kernels import precompile

    log = tmp_path / "helper.log"
    monkeypatch.delenv(precompile.ENV_LOG, raising=False)
    precompile._log("nothing")
    assert not log.exists()
    monkeypatch.setenv(precompile.ENV_LOG, str(log))
    before = time.time()
    precompile._log("qpucm.kernels.control_step.post")
    precompile._log("start")
    lines = log.read_text("utf-8").splitlines()
    assert [ln.split()[0] for ln in lines] == ["qpucm.kernels.control_step.post", "start"]
    assert all(before - 1.0 <= float(ln.split()[1]) <= time.time() + 1.0 for ln in lines)


def test_the_helpers_step_kernels_take_the_steps_own_argument_types(monkeypatch):
    """solve_step and summary, which the helper compiles while this process compiles step's
    first part, are sent with the types step itself passes them: each argument named as one
    of step's has step's type (else the helper would compile a specialisation no run calls,
    and this process would compile the real one itself)."""
    import inspect

    from qpucm.controllers import compiled_warmup
    from qpucm.kernels import control_step as kstep
    from qpucm.report.timing import scenario_for_steps
    from qpucm.scenarios.runner import prepare

    sc = scenario_for_steps("ucm-word-6.3", ("qp.engine=compiled",), 10)
    ctrl, _ = prepare(sc, "qp", "daqp")
    sent: dict = {}
    monkeypatch.setattr(precompile, "start", lambda jobs, unless: sent.update(jobs=jobs, at=unless))
    compiled_warmup.dry_run(ctrl.compiled)
    step_kernel, step_args = sent["at"]
    assert step_kernel is kstep.step
    step_names = inspect.signature(kstep.step.py_func).parameters
    of_step = dict(zip(step_names, precompile.signature(kstep.step, step_args), strict=True))
    jobs = dict(sent["jobs"])
    for kernel in (kstep.solve_step, kstep.summary):
        names = inspect.signature(kernel.py_func).parameters
        types = dict(zip(names, precompile.signature(kernel, jobs[kernel]), strict=True))
        shared = [n for n in types if n in of_step]
        assert len(shared) >= len(types) - 1, (kernel.__name__, shared)
        wrong = {n: (types[n], of_step[n]) for n in shared if types[n] != of_step[n]}
        assert not wrong, (kernel.__name__, wrong)
