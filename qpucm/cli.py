"""The ``qpucm`` command line: scenarios, run, compare, bench, sweep.

Errors print one line on stderr and exit with status 2; ``qpucm run`` exits 0 only when the
task completed with no breach, 1 when it stopped short, 3 when its record holds a breach of
a hard constraint or a UCM violation at any pose reached (the final one included), 130
after Ctrl-C; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from qpucm.exceptions import ConfigError, QpucmError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        print(f"qpucm: error: {message} (see 'qpucm --help')", file=sys.stderr)
        raise SystemExit(2)


DESCRIPTION = (
    "Steer a robot-held surgical tool through an incision (RCM or UCM) while its tip follows "
    "a 3D path: the paper's null-space controller and a per-step QP. Commands: scenarios "
    "(list the built-in scenarios), run (one scenario), compare (every controller on the "
    "built-in scenarios), bench (steps and QP solvers), sweep (parameter studies on Dask), "
    "serve (a simulated robot over TCP)."
)
"""``qpucm --help``'s text: plain words, no reStructuredText markup, every command named."""


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="qpucm", description=DESCRIPTION)
    from qpucm.version import __version__

    p.add_argument("--version", action="version", version=f"qpucm {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("scenarios", help="list the built-in scenarios")
    _add_run(sub.add_parser("run", help="run one scenario and print its summary"))
    _add_compare(sub.add_parser("compare", help="compare controllers on the built-in scenarios"))
    _add_bench(sub.add_parser("bench", help="benchmark controller steps and QP solvers"))
    from qpucm.sweep.cli import add_sweep_parser

    add_sweep_parser(sub)
    from qpucm.link.cli import add_keys_parser, add_serve_parser

    add_serve_parser(sub)
    add_keys_parser(sub)
    return p


def _add_run(r: argparse.ArgumentParser) -> None:
    r.add_argument("scenario", help="a built-in scenario name or a YAML file")
    r.add_argument("--controller", help="paper or qp (default: the scenario's)")
    r.add_argument("--solver", help="QP backend for --controller qp (see 'qpucm bench')")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field, e.g. gains.lambda=10 (repeatable)",
    )
    r.add_argument("--json", metavar="FILE|-", help="write the metrics as JSON ('-': stdout)")
    r.add_argument("--save", metavar="FILE.npz", help="save the whole run record")
    r.add_argument("--plot", metavar="DIR", help="write PNG plots of the run into DIR")
    r.add_argument("--html", metavar="FILE", help="write a self-contained replay HTML file")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary table")
    r.add_argument(
        "--check",
        action="store_true",
        help="only validate: load the scenario, build the robot, start pose and controller, "
        "check the outputs can be written, then exit without running",
    )
    r.add_argument(
        "--link",
        metavar="tcp://127.0.0.1:PORT",
        help="drive a robot served by 'qpucm serve' instead of a local one",
    )
    r.add_argument(
        "--live",
        action="store_true",
        help="show the run in a meshcat viewer on 127.0.0.1 as it is computed (its URL on "
        "stderr); the command still exits when the run ends",
    )
    r.add_argument(
        "--speed",
        type=float,
        metavar="X",
        help="with --live: play at X times real time (default 1; 0: as fast as it computes)",
    )
    r.add_argument(
        "--live-hold",
        type=float,
        metavar="S",
        help="with --live: keep the viewer open S seconds after the run (default 0)",
    )


def _add_compare(c: argparse.ArgumentParser) -> None:
    c.add_argument("--out", default="qpucm-report", metavar="DIR", help="report folder")
    c.add_argument("--quick", action="store_true", help="a short subset (under 2 minutes)")
    c.add_argument(
        "--scenario",
        action="append",
        default=[],
        metavar="PATTERN",
        help="only scenarios whose name contains PATTERN (repeatable)",
    )
    c.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")


def _add_bench(b: argparse.ArgumentParser) -> None:
    b.add_argument("--json", metavar="FILE|-", help="also write the results as JSON")
    b.add_argument(
        "--quick",
        action="store_true",
        help="a window of the first 300 steps of each row instead of whole runs (said so)",
    )
    b.add_argument("--out", metavar="FILE.md", help="write the markdown table to a file")
    b.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="PATTERN",
        help="only the per-step rows whose 'robot scenario controller' text contains "
        "PATTERN (repeatable; leaves out scaling, the 6,000-step runs and pink; a pattern "
        "holding 'open', 'instrument' or 'pink' brings that group back)",
    )
    b.add_argument(
        "--cap-s",
        type=float,
        metavar="S",
        help="wall-clock cap of a row, s (default 60; 10 with --quick)",
    )
    b.add_argument(
        "--no-startup", action="store_true", help="skip the cold/warm start-up processes"
    )
    b.add_argument(
        "--instruments",
        action="store_true",
        help="instead: only the rows of several instruments and the anatomy (endonasal-2's "
        "coupled step against one instrument's, anatomy-vessel with and without its mesh, "
        "coal's distance query), with issue 27's speed targets",
    )
    b.add_argument(
        "--loop",
        action="store_true",
        help="instead: the QP at 1 kHz against a robot served by another process, through "
        "the link on loopback (period error, missed deadlines, step share, GC pauses)",
    )
    b.add_argument(
        "--loop-s", type=float, default=60.0, metavar="S", help="with --loop: seconds (60)"
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(_dispatch(args))
    except QpucmError as err:
        _print_error(str(err))
        return 2
    except BrokenPipeError:  # e.g. `qpucm run ... --json - | head`: the reader left
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as err:
        _print_error(f"{err.strerror or err}: {err.filename or ''}".rstrip())
        return 2
    except KeyboardInterrupt:
        print("qpucm: interrupted", file=sys.stderr)
        return 130


MAX_ERROR_CHARS = 300
"""Longest error line the command prints (a last guard: messages quote at most 80
characters of a bad value already)."""


def _one_line(text: str) -> str:
    line = " ".join(text.split())
    return line if len(line) <= MAX_ERROR_CHARS else line[: MAX_ERROR_CHARS - 3] + "..."


def _print_error(message: str) -> None:
    print(_one_line(f"qpucm: error: {message}"), file=sys.stderr)


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "scenarios":
        return _scenarios()
    if args.command == "run":
        return _run(args)
    if args.command == "keys":
        from qpucm.link.cli import keys_main

        return keys_main(args)
    if args.command == "serve":
        from qpucm.link.cli import serve_main

        return serve_main(args)
    if args.command == "sweep":
        from qpucm.sweep.cli import sweep_main

        return sweep_main(args)
    if args.command == "compare":
        from qpucm.report.compare import compare_main
        from qpucm.viz.plots import plot_comparison  # report and viz meet here, in the CLI

        return compare_main(args, plot=plot_comparison)
    if args.loop:
        return _bench_loop(args)
    from qpucm.report.bench import bench_main

    return bench_main(args)


def _bench_loop(args: argparse.Namespace) -> int:
    """``qpucm bench --loop``: the 1 kHz loop through the link (:mod:`qpucm.link.loop_bench`);
    report and link meet here, in the CLI."""
    import json

    from qpucm.io import check_output_file, write_output
    from qpucm.link.loop_bench import render_loop, run_loop
    from qpucm.report.markdown import machine_line

    for flag, value in (("--out", args.out), ("--json", args.json)):
        if value is not None:
            check_output_file(value, flag, stdout=flag == "--json")
    if not 0.0 < args.loop_s <= 3600.0:
        raise ConfigError("--loop-s", f"must be in (0, 3600] s, got {args.loop_s:g}")
    machine = machine_line()
    loop = run_loop(duration_s=args.loop_s)
    md = render_loop(loop, machine)
    if args.out is not None:
        write_output(args.out, md, "--out")
    if args.json is not None:
        write_output(args.json, json.dumps({"machine": machine, "loop": loop}, indent=2) + "\n",
                     "--json")  # fmt: skip
    if args.json != "-":
        print(md)
    return 0


def _scenarios() -> int:
    from qpucm.scenarios import builtin_names, load_scenario

    for name in builtin_names():
        sc = load_scenario(name)
        first = sc.description.strip().splitlines()[0] if sc.description.strip() else ""
        print(f"{name:26s} {sc.robot:9s} {sc.incision.mode:4s} {first}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from qpucm.scenarios import load_scenario
    from qpucm.scenarios.runner import prepare, run_prepared

    _check_run_outputs(args)  # before any work: a run's results are never lost to a typo
    _check_live_options(args)
    if _several_instruments(args.scenario):
        return _run_instruments(args)
    sc = load_scenario(args.scenario, args.set)
    ctrl, drive = prepare(sc, args.controller, args.solver)  # every check before the bar
    warning = sc.safety.warning()  # lowering safety is said aloud, before anything runs
    if warning:
        print(f"qpucm: warning: {warning}", file=sys.stderr)
    gcs = sc.robot_spec.gcs if sc.robot_spec is not None else None
    if args.check:
        print(f"{sc.name}: valid ({ctrl.__class__.__name__}, robot {sc.robot}); not run")
        return 0
    if gcs is not None and args.link:
        raise ConfigError("--link", "a robot of type pi-gcs is driven by its own controller")
    if gcs is not None:  # a PI controller over GCS, through PIPython
        from qpucm.gcs.backend import scenario_drive

        drive = scenario_drive(sc, drive, gcs)  # type: ignore[assignment]
    if args.link:
        from qpucm.link.cli import link_drive
        from qpucm.scenarios.runner import start_poses

        home, _ = start_poses(sc)
        policy: Any = sc.limit_policy
        drive = link_drive(args.link, drive.robot, drive.q, home, sc.dt, policy)  # type: ignore[assignment]
    viewer = _open_live(sc, drive) if args.live else None  # its URL before the bar
    progress = None if args.quiet or args.json == "-" else _Bar()
    try:
        live = None if viewer is None else _live_player(viewer, sc, drive, args.speed, progress)
        record = run_prepared(sc, ctrl, drive, progress=live or progress)
        if live is not None:
            live.finish()
            _hold_live(args.live_hold)
    finally:
        if viewer is not None:
            viewer.close()
        if progress is not None:
            progress.close()
        if args.link or gcs is not None:
            drive.close()  # type: ignore[attr-defined]
    metrics = record.metrics()
    _write_outputs(args, record, metrics, sc)
    if not args.quiet and args.json != "-":
        from qpucm.report.tables import run_summary

        print(run_summary(metrics))
    if record.reason.startswith("interrupted"):
        return 130
    from qpucm.simulation.record import exit_status

    return exit_status(record)  # 0 completed, 1 stopped short, 3 any breach


def _several_instruments(name: str) -> bool:
    """Whether the scenario ``name`` (a built-in or a file) has ``instruments:`` or
    ``obstacles:`` (:mod:`qpucm.scenarios.instruments`)."""
    from qpucm.scenarios import builtin_names
    from qpucm.scenarios.instruments import instrument_scenario_names, is_multi
    from qpucm.scenarios.model import load_spec

    if name in instrument_scenario_names():
        return True
    return name not in builtin_names() and is_multi(load_spec(name))


#: ``qpucm run`` options that a run of several instruments does not take (yet).
_SINGLE_ONLY = (("--link", "link"),)


def _run_instruments(args: argparse.Namespace) -> int:
    """``qpucm run`` of a scenario with several instruments, or one among obstacles."""
    from qpucm.instruments.record import multi_exit_status
    from qpucm.instruments.run import MultiRun, resolved_mode
    from qpucm.report.tables import multi_summary
    from qpucm.scenarios.instruments import load_multi_scenario

    for flag, attr in _SINGLE_ONLY:
        if getattr(args, attr):
            raise ConfigError(flag, "is not available for a scenario with several instruments")
    ms = load_multi_scenario(args.scenario, args.set)
    mode = "paper" if args.controller == "paper" else None
    if args.controller not in (None, "paper", "qp"):
        raise ConfigError("--controller", f"{args.controller!r}; allowed: paper, qp")
    if args.check:
        names = ", ".join(i.name for i in ms.instruments)
        print(f"{ms.name}: valid ({len(ms.instruments)} instruments: {names}); not run")
        return 0
    run = MultiRun(ms, resolved_mode(ms, mode), args.solver)  # every check before the bar
    viewer = _open_multi_live(ms, run) if args.live else None  # its URL before the bar
    progress = None if args.quiet or args.json == "-" else _Bar()
    try:
        if viewer is not None:
            from qpucm.viz.live_instruments import MultiLivePlayer

            live = MultiLivePlayer(viewer, ms.dt, args.speed, progress, warn=_warn_live_lost)
            record = run.run(live)
            live.finish()
            _hold_live(args.live_hold)
        else:
            record = run.run(progress)
    finally:
        if viewer is not None:
            viewer.close()
        if progress is not None:
            progress.close()
    metrics = record.metrics()
    _write_outputs(args, record, metrics, ms)
    if not args.quiet and args.json != "-":
        print(multi_summary(metrics))
    return multi_exit_status(record)


def _check_live_options(args: argparse.Namespace) -> None:
    """--speed and --live-hold: finite numbers >= 0, and only with --live."""
    from qpucm.viz.live import check_speed

    if not args.live:
        for flag, value in (("--speed", args.speed), ("--live-hold", args.live_hold)):
            if value is not None:
                raise ConfigError(flag, "needs --live")
        return
    args.speed = check_speed(1.0 if args.speed is None else args.speed, "--speed")
    hold = 0.0 if args.live_hold is None else args.live_hold
    if not (math.isfinite(hold) and hold >= 0.0):
        raise ConfigError("--live-hold", f"must be a finite number of seconds >= 0, got {hold!r}")
    args.live_hold = hold


def _open_live(sc: Any, drive: Any) -> Any:
    """Open the live viewer (:class:`~qpucm.viz.live.LiveViewer`) of ``drive``'s robot and
    say its URL on stderr, in one line."""
    from qpucm.viz.live import LiveViewer

    return _say_url(LiveViewer(sc, robot=drive.robot))


def _open_multi_live(ms: Any, run: Any) -> Any:
    """The live viewer of a run of several instruments
    (:class:`~qpucm.viz.live_instruments.MultiLiveViewer`), its URL said on stderr."""
    from qpucm.viz.live_instruments import MultiLiveViewer

    return _say_url(MultiLiveViewer(ms, run))


def _say_url(viewer: Any) -> Any:
    url = viewer.start()
    print(f"qpucm: live view at {url} (Ctrl-C stops)", file=sys.stderr, flush=True)
    return viewer


def _live_player(viewer: Any, sc: Any, drive: Any, speed: float, bar: Any) -> Any:
    """The simulator's progress callback that calls ``bar`` (or None), then shows the pose
    reached in ``viewer`` and paces the run at ``speed`` times real time."""
    from qpucm.viz.live import LivePlayer

    return LivePlayer(viewer, drive, sc.dt, speed, bar, warn=_warn_live_lost)


def _warn_live_lost(reason: str) -> None:
    print(_one_line(f"qpucm: warning: {reason}; the run goes on"), file=sys.stderr)


def _hold_live(seconds: float) -> None:
    """Keep the viewer open ``seconds`` after the run; Ctrl-C ends the wait, not the run."""
    if seconds <= 0.0:
        return
    import time

    print(f"qpucm: live view held {seconds:g} s (Ctrl-C ends it)", file=sys.stderr, flush=True)
    try:
        time.sleep(seconds)
    except KeyboardInterrupt:
        pass


def _check_run_outputs(args: argparse.Namespace) -> None:
    from qpucm.io import check_output_file, check_output_folder

    files = {"--json": args.json, "--save": args.save, "--html": args.html}
    for flag, file in files.items():
        if file is not None:  # "" is a name too, and refused
            check_output_file(file, flag, stdout=flag == "--json")
    if args.plot is not None:
        check_output_folder(args.plot, "--plot")
    _check_distinct(files)


def _write_outputs(args: argparse.Namespace, record: Any, metrics: dict, sc: Any) -> None:
    """Write every output asked for; a failed one does not stop the others."""
    from qpucm.io import write_each

    write_each(_output_writers(args, record, metrics, sc))


def _output_writers(
    args: argparse.Namespace, record: Any, metrics: dict, sc: Any
) -> list[tuple[str, str, Callable[[], object]]]:
    """(option, path, write()) of each output asked for, in the order they are written."""
    from qpucm.io import write_output

    writers: list[tuple[str, str, Callable[[], object]]] = []
    if args.json is not None:
        text = json.dumps(metrics, indent=2) + "\n"
        writers.append(("--json", args.json, lambda: write_output(args.json, text, "--json")))
    if args.save is not None:
        writers.append(("--save", args.save, lambda: record.save(args.save)))
    if args.plot is not None:
        writers.append(("--plot", args.plot, lambda: _write_plots(args.plot, record, sc)))
    if args.html is not None:
        writers.append(("--html", args.html, lambda: _write_html(args.html, record, sc)))
    return writers


def _write_html(path: str, record: Any, sc: Any) -> None:
    """The replay page of a run, of one instrument or of several."""
    if hasattr(record, "pairs"):  # a MultiRunRecord
        from qpucm.viz.instruments import write_multi_replay_html

        scenarios = [inst.scenario for inst in sc.instruments]
        write_multi_replay_html(record, scenarios, sc.obstacles, path)
        return
    from qpucm.viz.replay import write_replay_html

    write_replay_html(record, sc, path)


def _write_plots(folder: str, record: Any, sc: Any) -> None:
    os.makedirs(folder, exist_ok=True)  # the named folder only: its parent was checked
    if hasattr(record, "pairs"):  # a MultiRunRecord: the tips in plan, the clearances
        from qpucm.viz.instrument_plots import plot_instruments

        plot_instruments(record, os.path.join(folder, f"{record.scenario}.png"), sc)
        return
    from qpucm.viz.plots import plot_run

    plot_run(record, folder, path=sc.path, scenario=sc)


def _check_distinct(files: dict[str, str | None]) -> None:
    """Two outputs into one file would overwrite each other: refuse. A device, a FIFO or
    stdout takes several outputs one after the other."""
    from qpucm.io import is_regular_output

    seen: dict[str, str] = {}
    for flag, file in files.items():
        if not file or not is_regular_output(file):
            continue
        key = os.path.realpath(file)
        if key in seen:
            raise ConfigError(flag, f"writes the same file as {seen[key]}")
        seen[key] = flag


class _Bar:
    """A tqdm bar on stderr showing the fraction of the path reached, in per cent, driven by
    the simulator's ``progress(step, path_fraction)`` callback; the step count beside it."""

    def __init__(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=100,
            file=sys.stderr,
            leave=False,
            bar_format="path {percentage:3.0f}%|{bar}| {elapsed}{postfix}",
        )

    def __call__(self, step: int, fraction: float) -> None:
        pct = min(100, int(100.0 * fraction))  # floor: 100 % only at the end of the path
        self.bar.set_postfix_str(f"step {step}", refresh=False)
        if pct > self.bar.n:
            self.bar.update(pct - self.bar.n)
            if pct == 100:
                self.bar.refresh()  # tqdm throttles redraws: show the finished bar

    def close(self) -> None:
        self.bar.close()


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
