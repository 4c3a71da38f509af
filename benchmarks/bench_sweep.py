"""Figures of ``qpucm sweep`` (issue 13), written to benchmarks/results/sweep/.

1. Speed-up of 2 workers over 1 on a 40-run sweep (the QP on the hexapod's straight-tool
   spiral under a 20 Hz camera, 40 seeds): wall time of the runs on warm workers (cluster
   started and qpucm imported before the clock starts), and end to end (``qpucm sweep``
   as a user runs it, cluster start included).
2. The engine's overhead per run: 200 one-step runs through the engine (1 warm worker,
   Dask round trip, a Parquet file per row) against the same runs called directly.
3. A 1,000-run sweep of a short scenario, end to end (``qpucm sweep`` in a subprocess):
   wall time, peak RSS of the client and its workers (sampled every 0.1 s), table size.

    python benchmarks/bench_sweep.py [--out benchmarks/results/sweep]
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from qpucm.io import atomic_write_json, atomic_write_text
from qpucm.report.markdown import machine_line
from qpucm.sweep.engine import dask_client
from qpucm.sweep.execute import run_one
from qpucm.sweep.runs import expand
from qpucm.sweep.spec import parse_sweep_spec
from qpucm.sweep.store import ResultStore
from qpucm.sweep.sweep import run_sweep

ROOT = Path(__file__).resolve().parent.parent
CAMERA = {"sensing.rate_hz": 20, "sensing.noise_position_mm": 0.05}
SPEEDUP = {
    "name": "bench-speedup",
    "scenario": "ucm-spiral-straight-7.3",
    "controller": "qp",
    "set": {**CAMERA, "qp.margin_mm": 0.15},  # no breach: every run goes the whole path
    "axes": {"seed": {"range": [0, 40]}},
}
TRIVIAL = {
    "name": "bench-overhead",
    "scenario": "rcm-helix-6.2",
    "set": {"max_time_s": 0.01},
    "axes": {"seed": {"range": [0, 200]}},
}
#: 1,000 runs of a short scenario: 250 seeds x 2 controllers x 2 lambdas, 1 s of the helix.
THOUSAND = {
    "name": "bench-1000",
    "scenario": "rcm-helix-6.2",
    "set": {"max_time_s": 1.0, **CAMERA},
    "axes": {
        "controller": ["paper", "qp"],
        "gains.lambda": [1, 10],
        "seed": {"range": [0, 250]},
    },
}


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def warm_sweep(raw: dict, workers: int) -> float:
    """Wall time (s) of the runs of ``raw`` on ``workers`` warm workers."""
    spec = parse_sweep_spec(raw)
    with tempfile.TemporaryDirectory() as tmp, dask_client(None, workers) as client:
        client.run(importlib.import_module, "qpucm.sweep.execute")
        client.run(importlib.import_module, "qpucm.controllers.qp")
        t0 = time.perf_counter()
        res = run_sweep(spec, tmp, client=client, progress=False)
        wall = time.perf_counter() - t0
    assert res.done == len(expand(spec)) and not res.failed, res
    return wall


def cli_sweep(raw: dict, workers: int) -> dict:
    """``qpucm sweep`` in a subprocess: wall time, peak RSS of its process tree, table."""

    with tempfile.TemporaryDirectory() as tmp:
        spec_file = Path(tmp) / "spec.yaml"
        spec_file.write_text(yaml.safe_dump(raw))
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "qpucm.cli", "sweep", str(spec_file), "--out", str(out),
               "--workers", str(workers), "--quiet"]  # fmt: skip
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONPATH": str(ROOT)})
        peak = _peak_rss(proc.pid, lambda: proc.poll() is not None)
        proc.wait()
        wall = time.perf_counter() - t0
        assert proc.returncode == 0, proc.returncode
        store = ResultStore(out)
        t1 = time.perf_counter()
        table = store.read()
        read_s = time.perf_counter() - t1
        return {
            "wall_s": wall,
            "peak_rss_mb": peak / 1e6,
            "rows": table.num_rows,
            "columns": table.num_columns,
            "table_kb": store.size_bytes() / 1e3,
            "files": len(store.parts()),
            "read_s": read_s,
            "workers": workers,
        }


def _peak_rss(pid: int, done) -> int:
    """Peak of the summed RSS of ``pid`` and its descendants, sampled every 0.1 s."""
    import psutil

    peak = 0
    root = psutil.Process(pid)
    while not done():
        try:
            procs = [root, *root.children(recursive=True)]
            peak = max(peak, sum(_rss(p) for p in procs))
        except psutil.NoSuchProcess:
            pass
        time.sleep(0.1)
    return peak


def _rss(p) -> int:
    import psutil

    try:
        return p.memory_info().rss
    except psutil.NoSuchProcess:
        return 0


def overhead() -> dict:
    """ms per run: the same one-step runs through the engine (1 warm worker) and direct."""
    spec = parse_sweep_spec(TRIVIAL)
    runs = expand(spec)
    run_one(runs[0])  # imports
    t0 = time.perf_counter()
    for rc in runs:
        run_one(rc)
    direct = (time.perf_counter() - t0) / len(runs)
    engine = warm_sweep(TRIVIAL, 1) / len(runs)
    return {"runs": len(runs), "direct_ms": 1e3 * direct, "engine_ms": 1e3 * engine,
            "overhead_ms": 1e3 * (engine - direct)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "sweep"))
    ap.add_argument("--skip-1000", action="store_true")
    args = ap.parse_args()
    figures: dict = {"machine": machine_line()}
    figures["load_before"] = load()
    one = warm_sweep(SPEEDUP, 1)
    figures["load_1"] = load()
    two = warm_sweep(SPEEDUP, 2)
    figures["load_2"] = load()
    figures["speedup"] = {"runs": 40, "one_worker_s": one, "two_workers_s": two,
                          "speedup": one / two}  # fmt: skip
    cold1 = cli_sweep(SPEEDUP, 1)["wall_s"]
    cold2 = cli_sweep(SPEEDUP, 2)["wall_s"]
    figures["speedup_end_to_end"] = {"one_worker_s": cold1, "two_workers_s": cold2,
                                     "speedup": cold1 / cold2, "load": load()}  # fmt: skip
    figures["overhead"] = {**overhead(), "load": load()}
    if not args.skip_1000:
        figures["thousand"] = {**cli_sweep(THOUSAND, 2), "load": load()}
    out = Path(args.out)
    atomic_write_json(out / "sweep.json", figures)
    atomic_write_text(out / "sweep.md", render(figures))
    print(render(figures))


def render(f: dict) -> str:
    s, e, o = f["speedup"], f["speedup_end_to_end"], f["overhead"]
    lines = [
        "# qpucm sweep: speed-up, engine overhead, a 1,000-run sweep",
        "",
        f"Machine: {f['machine']}. Load average (1/5/15 min) before: {f['load_before']}; "
        "the machine is shared, so other people's jobs run beside these figures.",
        "Regenerate: `python benchmarks/bench_sweep.py`.",
        "",
        "## Speed-up, 2 workers over 1 (40 runs)",
        "",
        "`ucm-spiral-straight-7.3`, QP with a 0.15 mm margin (no breach: each run goes the",
        "whole path, 242 steps), 20 Hz camera with 0.05 mm noise, 40 seeds; embedded",
        "`LocalCluster`, one single-threaded worker process each.",
        "",
        "| measure | 1 worker (s) | 2 workers (s) | speed-up |",
        "|---|---|---|---|",
        f"| runs on warm workers | {s['one_worker_s']:.2f} | {s['two_workers_s']:.2f} | "
        f"{s['speedup']:.2f}x |",
        f"| `qpucm sweep` end to end (cluster start included) | {e['one_worker_s']:.2f} | "
        f"{e['two_workers_s']:.2f} | {e['speedup']:.2f}x |",
        "",
        f"Load average after the 1-worker run: {f['load_1']}; after the 2-worker run: "
        f"{f['load_2']}; after the end-to-end pair: {e['load']}. End to end, each session "
        "first starts its worker processes, which import qpucm and Pinocchio (a few "
        "seconds, paid once per session and more with 2 workers than with 1): on a sweep this "
        "short it keeps the end-to-end speed-up under the warm one; it fades as sweeps grow.",
        "",
        "## Engine overhead per run",
        "",
        f"{o['runs']} one-step runs of `rcm-helix-6.2` (`max_time_s: 0.01`): direct calls of "
        f"the run function take {o['direct_ms']:.1f} ms a run; through the engine (1 warm "
        f"worker: Dask submit and result, a Parquet file written atomically per batch of "
        f"finished runs) "
        f"{o['engine_ms']:.1f} ms a run: **{o['overhead_ms']:.1f} ms of overhead a run** "
        f"(load {o['load']}).",
        "",
    ]
    if "thousand" in f:
        t = f["thousand"]
        lines += [
            "## A 1,000-run sweep, end to end",
            "",
            "`rcm-helix-6.2` cut to 1 s (`max_time_s: 1`, 100 steps) under the 20 Hz camera: "
            "250 seeds x 2 controllers x 2 lambdas, `qpucm sweep SPEC --workers 2`.",
            "",
            "| wall time (s) | peak RSS, client + workers (MB) | rows | columns | "
            "table (kB) | files after compaction | read the table (s) |",
            "|---|---|---|---|---|---|---|",
            f"| {t['wall_s']:.1f} | {t['peak_rss_mb']:.0f} | {t['rows']} | {t['columns']} | "
            f"{t['table_kb']:.0f} | {t['files']} | {t['read_s']:.3f} |",
            "",
            f"Load average after it: {t['load']}.",
            "",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
