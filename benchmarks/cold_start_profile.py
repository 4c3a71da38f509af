"""Where a cold first run's time goes: one fresh process with an empty numba cache runs the
start-up scenario of ``qpucm bench`` (``ucm-word-6.3``, compiled engine, 100 steps), and
reports, from numba's compile events, each kernel's own compile seconds in that process
(its compile less its callees'), the moments the run passed (import done, the compiled
step's dry run begun and ended, the run's end) and, from the compile helper's log
(:data:`qpucm.kernels.precompile.ENV_LOG`), when the helper started and finished each of
its kernels, on the same clock.

    python benchmarks/cold_start_profile.py [--top N] [--no-helper]

The figures move with the machine's load from one run to the next (here by up to half),
so compare two versions of the code in alternating runs, never one run against a figure
of another day. What the report shows: the wall is bounded by the main process's serial
part, i.e. the compile of the step's call graph, of which the step's own share (its
module's optimisation, callees linked in) cannot go to the helper; the helper idles once
its kernels are done.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

#: The child: numba's compile events into exclusive seconds, the run's moments, as JSON.
_CHILD = r"""
import json, sys, time
t0 = time.time()
from numba.core import event
stack, own, marks = [], {}, {}
class Listener(event.Listener):
    def on_start(self, ev):
        d = ev.data["dispatcher"]
        stack.append([f"{d.py_func.__module__}.{d.__name__}", time.perf_counter(), 0.0])
    def on_end(self, ev):
        name, start, children = stack.pop()
        took = time.perf_counter() - start
        own[name] = own.get(name, 0.0) + took - children
        if stack:
            stack[-1][2] += took
event.register("numba:compile", Listener())
import qpucm
import qpucm.controllers.compiled_warmup as warmup
from qpucm.report.startup import STARTUP_SCENARIO, STARTUP_STEPS
from qpucm.report.timing import scenario_for_steps
from qpucm.scenarios import run_scenario
marks["imported"] = time.time() - t0
dry_run = warmup.dry_run
def timed_dry_run(cs):
    marks["dry run begun"] = time.time() - t0
    dry_run(cs)
    marks["dry run ended"] = time.time() - t0
warmup.dry_run = timed_dry_run
import qpucm.controllers.compiled as compiled
compiled.dry_run = timed_dry_run
sc = scenario_for_steps(STARTUP_SCENARIO, ("qp.engine=compiled",), STARTUP_STEPS)
rec = run_scenario(sc, "qp", "daqp")
marks["run ended"] = time.time() - t0
json.dump({"t0": t0, "marks": marks, "own": own, "steps": rec.steps}, sys.stdout)
"""


def profile(helper: bool) -> dict[str, object]:
    """One cold process (a new empty cache), with or without the compile helper."""
    with tempfile.TemporaryDirectory(prefix="qpucm-cold-") as tmp:
        log = Path(tmp) / "helper.log"
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
        env.update(NUMBA_CACHE_DIR=str(Path(tmp) / "cache"), QPUCM_COMPILE_HELPER_LOG=str(log))
        env["QPUCM_COMPILE_HELPER"] = "1" if helper else "0"
        done = subprocess.run(
            [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=False
        )
        if done.returncode != 0:
            raise SystemExit(f"the cold process failed: {done.stderr.strip().splitlines()[-1:]}")
        out = json.loads(done.stdout)
        lines = log.read_text("utf-8").split("\n") if log.exists() else []
        out["helper"] = [(n, float(t) - out["t0"]) for n, t in (ln.split() for ln in lines if ln)]
        return out


def report(out: dict, top: int) -> list[str]:
    """The lines to print (s)."""
    lines = [f"{name:>16s} at {t:6.1f} s" for name, t in out["marks"].items()]
    lines += [f"{'helper: ' + name.split('.')[-1]:>16s} at {t:6.1f} s" for name, t in out["helper"]]
    own = sorted(out["own"].items(), key=lambda kv: -kv[1])
    lines.append(
        f"compiles in this process: {sum(out['own'].values()):.1f} s; the largest own shares:"
    )
    lines += [f"  {s:6.2f} s  {name}" for name, s in own[:top]]
    return lines


def main(argv: list[str]) -> None:
    top = int(argv[argv.index("--top") + 1]) if "--top" in argv else 15
    for line in report(profile("--no-helper" not in argv), top):
        print(line)


if __name__ == "__main__":
    main(sys.argv[1:])
