"""No hitch in the loop (issue 26 item 7): every kernel a run calls is compiled (or loaded
from numba's cache) in prepare(), not in the caller's first step, and a comparison on
several workers compiles its kernels once, in the main process.

The cold tests run in a fresh interpreter with an empty cache folder of their own; what
they assert is read from numba itself (its compile events and each dispatcher's compiled
signatures), never from a time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from qpucm.kernels import jit
from qpucm.scenarios import load_scenario
from qpucm.scenarios.compile_plan import compile_runs, spec_kind
from qpucm.scenarios.runner import prepare

needs_jit = pytest.mark.skipif(not jit.JIT_ENABLED, reason="NUMBA_DISABLE_JIT=1: no compiling")


def _fresh(code: str, cache: Path, timeout_s: float = 900) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a new interpreter whose numba cache is the folder ``cache``."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    env["NUMBA_CACHE_DIR"] = str(cache)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


# Prints one JSON line: the qpucm kernels that started a compile during prepare() and
# after it, and those that gained a compiled signature after it (a cache load counts: it
# is the hitch of a warm start).
_AFTER_PREPARE = """
import importlib, json, pkgutil, sys
import numba
import numba.core.event as ev
import qpucm.kernels
from qpucm.report.timing import scenario_for_steps
from qpucm.scenarios.runner import prepare, run_prepared

phase, compiled = "prepare", {"prepare": [], "step": []}

class Compiles(ev.Listener):
    def on_start(self, event):
        fn = getattr((event.data or {}).get("dispatcher"), "py_func", None)
        if fn is not None and fn.__module__.startswith("qpucm."):
            compiled[phase].append(fn.__module__ + "." + fn.__name__)
    def on_end(self, event):
        pass

ev.register("numba:compile", Compiles())

def signatures():
    out = {}
    for info in pkgutil.iter_modules(qpucm.kernels.__path__):
        mod = importlib.import_module("qpucm.kernels." + info.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, numba.core.dispatcher.Dispatcher):
                out[mod.__name__ + "." + name] = set(obj.overloads)
    return out

sc = scenario_for_steps(SCENARIO, (), 20)
ctrl, drive = prepare(sc, CONTROLLER)
before, phase = signatures(), "step"
rec = ctrl.step(drive.q)  # the README's loop: the first step and the first command
drive.command(rec.qdot, sc.dt)
ctrl, drive = prepare(sc, CONTROLLER)
run_prepared(sc, ctrl, drive)  # the simulator's steps
added = sorted(k for k, v in signatures().items() if v - before.get(k, set()))
print(json.dumps({"compiled": compiled, "added": added}))
"""


@needs_jit
@pytest.mark.slow
def test_after_prepare_the_first_step_command_and_simulator_compile_nothing(tmp_path: Path):
    code = 'SCENARIO, CONTROLLER = "rcm-helix-6.2", "paper"\n' + _AFTER_PREPARE
    done = _fresh(code, tmp_path)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen["compiled"]["prepare"], "a cold cache compiles in prepare: the probe is blind"
    assert "compiling kernels" in done.stderr
    assert seen["compiled"]["step"] == []
    assert seen["added"] == []


# Two paper jobs on two workers, with an empty cache: the notice of a compile is printed
# by the process that compiles (each worker's stderr is this interpreter's).
_TWO_WORKERS = """
from qpucm.report.compare import run_jobs
from qpucm.report.results import Job
jobs = [Job("rcm-helix-6.2", "paper", "paper", lam, ("max_time_s=0.5",)) for lam in (1.0, 10.0)]
results = run_jobs(jobs, n_jobs=2, progress=False)
print("errors", [r.error for r in results])
"""


@needs_jit
@pytest.mark.slow
def test_a_comparison_on_two_workers_compiles_its_kernels_once(tmp_path: Path):
    done = _fresh(_TWO_WORKERS, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "errors ['', '']" in done.stdout
    assert done.stderr.count("compiling kernels") == 1, done.stderr


def test_spec_kind_keeps_structure_and_signs_not_numbers():
    assert spec_kind({"a": 1.5, "b": "x"}) == spec_kind({"a": 7, "b": "x"})
    assert spec_kind({"a": 0.0}) != spec_kind({"a": 2.0})  # a zero may turn a feature off
    assert spec_kind(["qp.ucm_form=soc"]) != spec_kind(["qp.ucm_form=damper"])
    assert spec_kind("2.5") == spec_kind(3.0)
    assert spec_kind({"a": True}) != spec_kind({"a": 1.0})


def test_compile_runs_prepares_the_first_run_of_each_kind_and_skips_bad_ones():
    built: list[str] = []

    def build(name: str, controller: str):  # noqa: ANN202
        def make():  # noqa: ANN202
            built.append(name)
            return load_scenario(name), controller, None

        return make

    def broken():  # noqa: ANN202
        built.append("broken")
        return load_scenario("no-such-scenario"), "paper", None

    runs = [
        ("a", build("rcm-helix-6.2", "paper")),
        ("a", build("ucm-word-6.3", "paper")),  # same kind: not prepared
        ("b", broken),  # an unknown scenario: left to its worker
        ("c", build("ucm-word-6.3", "paper")),
    ]
    assert compile_runs(runs) == 3
    assert built == ["rcm-helix-6.2", "broken", "ucm-word-6.3"]


@pytest.mark.parametrize("name", ["ucm-word-6.3", "outside-6.1", "ucm-spiral-straight-7.3"])
def test_the_dry_run_leaves_the_real_run_as_it_was(monkeypatch, name: str):
    """The dry run works on copies: a run after one gives the same commands as a run
    without it (the path's projection warm start, the robot and the drive untouched)."""
    from qpucm.report.timing import scenario_for_steps
    from qpucm.scenarios import dry_run as dr
    from qpucm.scenarios.runner import make_controller, run_prepared, start_poses

    sc = scenario_for_steps(name, (), 40)
    ctrl, drive = prepare(sc, "paper")
    q0 = drive.q.copy()
    builders = dr.Builders(make_controller, start_poses)
    dr.dry_run(dr.RunSpec(sc, drive.robot, drive.q, "paper", None, (), builders))  # no dedup
    np.testing.assert_array_equal(drive.q, q0)
    dried = run_prepared(sc, ctrl, drive)
    monkeypatch.setattr("qpucm.scenarios.runner.warm_up_run", lambda run, ctrl: 0.0)
    plain = run_prepared(sc, *prepare(sc, "paper"))
    assert dried.steps == plain.steps == 40
    np.testing.assert_array_equal(dried.qdot, plain.qdot)
    np.testing.assert_array_equal(dried.q, plain.q)
