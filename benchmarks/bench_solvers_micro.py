"""Micro-benchmark of the QP solver adapters on a control-loop-like sequence.

Every available solver (native and ``qpsolvers:*``) solves the same sequence of slowly
varying QPs (``qpucm.solvers.problems.control_sequence_n6_e2_i16``: n = 6, 2 equalities,
16 inequalities, a box; the active set changes every few hundred steps), in order, with
one solver instance, as a controller would. Reported per solver:

* ``setup+solve`` (us): ``QPSolution.setup_time_s + solve_time_s``, median and p90;
* ``call`` (us): wall time of ``solver.solve(problem)``, i.e. including the adapter's
  overhead and the residual computation, median and p90;
* iterations (median, max), failures, worst |x - x*| and worst residual;
* the native-versus-qpsolvers ratio of the median call time, for each backend that has both.

Each sequence is run ``--repeat`` times with a fresh solver and the per-step minimum is
kept, which filters out the noise of other processes on the machine.

Usage::

    python benchmarks/bench_solvers_micro.py [--steps 2000] [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from importlib import metadata
from typing import Any

import numpy as np

from qpucm.solvers import available_solvers, make_solver
from qpucm.solvers.problems import Reference, control_sequence_n6_e2_i16

PACKAGES = ("numpy", "scipy", "proxsuite", "osqp", "daqp", "clarabel", "qpsolvers")


def run_once(name: str, sequence: list[Reference]) -> dict[str, Any]:
    """One pass of a fresh solver over the sequence: per-step arrays."""
    solver = make_solver(name)
    n = len(sequence)
    call, inner = np.empty(n), np.empty(n)
    iterations, error, residual = np.empty(n), np.full(n, np.inf), np.full(n, np.inf)
    found = np.zeros(n, dtype=bool)
    for k, (problem, x_star) in enumerate(sequence):
        t0 = time.perf_counter()
        solution = solver.solve(problem)
        call[k] = time.perf_counter() - t0
        inner[k] = solution.setup_time_s + solution.solve_time_s
        iterations[k] = solution.iterations
        found[k] = solution.found
        if solution.x is not None:
            error[k] = float(np.max(np.abs(solution.x - x_star)))
            residual[k] = solution.residual
    return dict(call=call, inner=inner, it=iterations, err=error, res=residual, ok=found)


def summarise(name: str, sequence: list[Reference], repeat: int) -> dict[str, Any]:
    """Per-step minimum times over ``repeat`` passes, and the statistics of the table."""
    runs = [run_once(name, sequence) for _ in range(repeat)]
    call = np.min([r["call"] for r in runs], axis=0) * 1e6
    inner = np.min([r["inner"] for r in runs], axis=0) * 1e6
    last = runs[-1]
    ok = last["ok"]
    return {
        "solver": name,
        "setup_solve_us_median": float(np.median(inner)),
        "setup_solve_us_p90": float(np.percentile(inner, 90)),
        "call_us_median": float(np.median(call)),
        "call_us_p90": float(np.percentile(call, 90)),
        "iterations_median": float(np.median(last["it"])),
        "iterations_max": int(np.max(last["it"])),
        "failures": int(np.count_nonzero(~ok)),
        "max_error": float(np.max(last["err"][ok])) if ok.any() else float("inf"),
        "max_residual": float(np.max(last["res"][ok])) if ok.any() else float("inf"),
    }


def ratios(rows: list[dict[str, Any]]) -> dict[str, float]:
    """qpsolvers-over-native ratio of the median call time, per backend with both paths."""
    by_name = {r["solver"]: r for r in rows}
    out = {}
    for name, row in by_name.items():
        other = by_name.get(f"qpsolvers:{name}")
        if other is not None:
            out[name] = other["call_us_median"] / row["call_us_median"]
    return out


def environment() -> dict[str, str]:
    """Machine, Python and package versions, for the record."""
    env = {"python": sys.version.split()[0], "platform": platform.platform()}
    env["cpu"] = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        if names:
            env["cpu"] = f"{names[0]} x{len(names)}"
    except OSError:
        pass
    for package in PACKAGES:
        try:
            env[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            env[package] = "not installed"
    return env


def markdown(rows: list[dict[str, Any]], speedups: dict[str, float], steps: int) -> str:
    """The result table, with the ratios below it."""
    lines = [
        f"n = 6, 2 eq, 16 ineq, box; {steps} slowly varying steps; times in us",
        "",
        "| solver | setup+solve med | p90 | call med | p90 | iter med | max | fail "
        "| max err | max res |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['solver']} | {r['setup_solve_us_median']:.1f} | {r['setup_solve_us_p90']:.1f} "
            f"| {r['call_us_median']:.1f} | {r['call_us_p90']:.1f} | {r['iterations_median']:.0f} "
            f"| {r['iterations_max']} | {r['failures']} | {r['max_error']:.1e} "
            f"| {r['max_residual']:.1e} |"
        )
    lines.append("")
    for name, ratio in speedups.items():
        lines.append(f"- qpsolvers:{name} / native {name} (median call): {ratio:.1f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--solvers", nargs="*", default=None, help="default: all available")
    parser.add_argument("--json", default=None, help="also write the results to this file")
    args = parser.parse_args(argv)
    sequence = control_sequence_n6_e2_i16(args.steps, args.seed)
    names = args.solvers or available_solvers()
    rows = [summarise(name, sequence, args.repeat) for name in names]
    speedups = ratios(rows)
    env = environment()
    print(markdown(rows, speedups, args.steps))
    print("\n" + ", ".join(f"{k} {v}" for k, v in env.items()))
    if args.json:
        payload = {"date": time.strftime("%Y-%m-%d"), "environment": env, "steps": args.steps}
        payload |= {"results": rows, "qpsolvers_over_native": speedups}
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(payload, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
