"""Start-up of the compiled engine: fresh processes, with an empty and a filled numba cache.

Three processes each import qpucm and run ``ucm-word-6.3`` for a hundred steps: (1) with
``qp.engine: compiled`` and ``NUMBA_CACHE_DIR`` a new empty folder (cold: compiling
included), (2) the same again (warm: the cache filled by the first), (3) with the reference
engine (the baseline), after an untimed reference process: the reference objects call a few
kernels too (the products of :mod:`qpucm.kernels.linalg`), which the first reference
process compiles; the baseline is a later one, as the warm process is. "warm minus
baseline" is what loading the compiled step's cache adds to a start.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from typing import Any

#: The scenario and steps each process runs.
STARTUP_SCENARIO, STARTUP_STEPS = "ucm-word-6.3", 100

_CODE = """
import qpucm
from qpucm.report.timing import scenario_for_steps
from qpucm.scenarios import run_scenario
sc = scenario_for_steps({scenario!r}, ("qp.engine={engine}",), {steps})
rec = run_scenario(sc, "qp", "daqp")
print(rec.steps)
"""

COMPILE_NOTICE = "compiling kernels"


def _process(engine: str, cache: str, timeout_s: float) -> dict[str, Any]:
    """Run one fresh interpreter; its wall seconds, steps and what its stderr said."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    env["NUMBA_CACHE_DIR"] = cache
    code = _CODE.format(scenario=STARTUP_SCENARIO, engine=engine, steps=STARTUP_STEPS)
    t0 = time.perf_counter()
    try:
        done = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {"engine": engine, "wall_s": time.perf_counter() - t0, "ok": False,
                "error": f"timed out after {timeout_s:g} s", "compiling_notice": False}  # fmt: skip
    wall = time.perf_counter() - t0
    err = done.stderr
    out = {
        "engine": engine,
        "wall_s": wall,
        "ok": done.returncode == 0,
        "steps": int(done.stdout.split()[-1]) if done.returncode == 0 and done.stdout else 0,
        "compiling_notice": any(COMPILE_NOTICE in line for line in err.splitlines()),
    }
    if done.returncode != 0:
        out["error"] = " ".join(err.strip().splitlines()[-1:]) or f"exit {done.returncode}"
    return out


def startup_rows(timeout_s: float = 300.0) -> dict[str, Any]:
    """Cold, warm and baseline processes (see the module docstring), and warm - baseline."""
    with tempfile.TemporaryDirectory(prefix="qpucm-numba-") as cache:
        cold = _process("compiled", cache, timeout_s)
        warm = _process("compiled", cache, timeout_s)
        _process("reference", cache, timeout_s)  # its own kernels compiled, untimed
        base = _process("reference", cache, timeout_s)
    return {
        "scenario": STARTUP_SCENARIO,
        "steps": STARTUP_STEPS,
        "cold": cold,
        "warm": warm,
        "baseline": base,
        "warm_minus_baseline_s": warm["wall_s"] - base["wall_s"],
    }
