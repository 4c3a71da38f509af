"""Time of one path projection: the generic Python code, ``Path.project`` on the kernel and
``Path.project_into`` (no PathPoint), per built-in path type, in one process.

Each of ``--calls`` calls projects a different point near the path from the progress of a
walk (as :class:`qpucm.tasks.path_following.PathFollowingTask` does: window cut to twice the
travel), so no call hits a memo. The kernels are compiled (or loaded from the cache) first.

Usage::

    python benchmarks/bench_path_projection.py [--calls 20000]
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import numpy as np

from qpucm.geometry.paths import HelixPath, LinePath, Path, PolylinePath, SpiralPath, word_path
from qpucm.geometry.paths_base import PROJECTION_SIZE
from qpucm.scenarios.paths_spec import builtin_path_spec, path_from_spec

MM = 1e-3
PATHS: dict[str, Callable[[], Path]] = {
    "line": lambda: LinePath((0, 0, 0), (0.3, 1, -1), 10 * MM),
    "helix": lambda: HelixPath((0, 0, -13 * MM), (0, 0, -1), 1.5 * MM, 1.0 * MM, 3),
    "spiral": lambda: SpiralPath((0, 0, -10 * MM), (0, 0, 1), 0.0, 2 * MM, 3),
    "polyline": lambda: PolylinePath(
        np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, -1]]) * MM
    ),
    "word": lambda: word_path(2.5 * MM, (0.0, 0.0, -13 * MM)),
    "composite helix-6.2": lambda: path_from_spec(builtin_path_spec("helix-6.2")),
    "composite word-6.3": lambda: path_from_spec(builtin_path_spec("word-6.3")),
    "composite spiral-7.2": lambda: path_from_spec(builtin_path_spec("spiral-7.2")),
}


def queries(path: Path, n: int) -> list[tuple[np.ndarray, float, float]]:
    """``n`` (tip, s_prev, window) of a noisy walk from start to end."""
    rng = np.random.default_rng(1)
    ss = np.linspace(0.0, path.length, n)
    tips = [path.point(float(s)) + rng.normal(0.0, 20e-6, 3) for s in ss]
    out, s_prev = [], 0.0
    for k, x in enumerate(tips):
        travel = float(np.linalg.norm(x - tips[k - 1])) if k else 1.0
        window = min(1e-3, 2.0 * travel + 10e-6)
        out.append((x, s_prev, window))
        s_prev = path.project(x, s_prev, window).s
    return out


def median_us(call: Callable[[np.ndarray, float, float], object], qs: list) -> float:
    times = np.empty(len(qs))
    clock = time.perf_counter_ns
    for k, (x, s_prev, window) in enumerate(qs):
        t0 = clock()
        call(x, s_prev, window)
        times[k] = clock() - t0
    return float(np.median(times)) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print(f"median of {args.calls} calls, us")
    print("| path | python (before) | project (kernel) | project_into | speed-up |")
    print("|---|---|---|---|---|")
    out = np.empty(PROJECTION_SIZE)
    for name, factory in PATHS.items():
        qs = queries(factory(), args.calls)
        old, new, into = factory(), factory(), factory()
        t_old = median_us(old._project_python, qs)
        t_new = median_us(new.project, qs)
        t_into = median_us(lambda x, s, w, p=into: p.project_into(x, s, w, out), qs)
        print(f"| {name} | {t_old:.2f} | {t_new:.2f} | {t_into:.2f} | {t_old / t_new:.1f}x |")


if __name__ == "__main__":
    main()
