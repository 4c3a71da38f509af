"""``qpucm sweep SPEC``: run a parameter study on Dask, resumable; ``--report`` renders it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_sweep_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("sweep", help="run a parameter study (a sweep spec) on Dask")
    s.add_argument("spec", help="a predefined sweep name (e.g. noise-margin) or a YAML spec")
    s.add_argument("--out", metavar="DIR", help="result folder (default: sweeps/<name>)")
    s.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="an existing Dask cluster (default: an embedded one, one worker per core)",
    )
    s.add_argument("--workers", type=int, default=0, help="embedded workers (0: one per core)")
    s.add_argument(
        "--report", action="store_true", help="render tables and plots of the stored rows"
    )
    s.add_argument("--list", action="store_true", help="print the runs' commands, run nothing")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument(
        "--dashboard",
        action="store_true",
        help="serve the embedded cluster's Dask dashboard on 127.0.0.1:8787 (needs bokeh)",
    )


def sweep_main(args: argparse.Namespace) -> int:
    from qpucm.exceptions import ConfigError
    from qpucm.io import check_output_folder
    from qpucm.sweep.spec import load_sweep_spec

    if args.out == "":
        raise ConfigError("--out", "an empty name; give a folder name (default: sweeps/<name>)")
    spec = load_sweep_spec(args.spec)
    out = Path(args.out or Path("sweeps") / spec.name)
    if args.list:
        from qpucm.sweep.runs import expand

        for rc in expand(spec):
            print(f"{rc.hash}  {rc.command()}")
        return 0
    check_output_folder(out, "--out", parents=True)  # the results land there: checked first
    if args.report:
        from qpucm.sweep.report import write_report

        path = write_report(spec, out)
        print(f"report written to {path}", file=sys.stderr)
        return 0
    from qpucm.sweep.store import ResultStore
    from qpucm.sweep.sweep import run_sweep

    res = run_sweep(
        spec, out, args.scheduler, args.workers, progress=not args.quiet, dashboard=args.dashboard
    )
    for line in res.failures[:10]:
        print(f"qpucm: failed: {line}", file=sys.stderr)
    size_kb = ResultStore(out).size_bytes() / 1e3
    summary = (
        f"{spec.name}: {res.total} runs ({res.stored_before} stored before, {res.done} done, "
        f"{res.failed} failed, {res.errors} with errors) in {res.wall_s:.1f} s -> {out} "
        f"({size_kb:.0f} kB)"
    )
    if res.interrupted:
        print(
            f"qpucm: interrupted: {res.done} new runs kept in {out}, {res.missing} missing; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    print(summary, file=sys.stderr)
    return 1 if res.failed or res.errors else 0
