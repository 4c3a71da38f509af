"""The figure of a run of several instruments (issue 27, item 7): where each tip went, and
how close each pair of bodies came to its clearance.

Two panels, one above the other:

* the plan view: every instrument's tip trace and its path, projected on the world's x-y
  plane, mm (the built-in scenarios insert along world -z, so this is the view from above),
  and each obstacle's witness points, where it came nearest a tool;
* the clearance margins: each pair's distance less its required clearance, mm, against time
  (0 is the clearance: below it the bodies are too close), one line a pair, and the steps in
  collision (margin below :data:`~qpucm.instruments.record.COLLISION_TOLERANCE_M`) shaded in
  the pair's colour.

The figure is a bare :class:`matplotlib.figure.Figure`, not one of pyplot's: building it
neither switches the backend nor leaves a figure open behind it (a notebook shows it with
``display(fig)``, or as a cell's last value).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.exceptions import ConfigError, QpucmError
from qpucm.instruments.record import COLLISION_TOLERANCE_M
from qpucm.io import atomic_write_bytes
from qpucm.units import MM_PER_M

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from qpucm.geometry.paths import Path
    from qpucm.instruments.record import MultiRunRecord, PairTrace
    from qpucm.scenarios.instruments import MultiScenario
    from qpucm.simulation.record import RunRecord

#: Points of each path drawn in the plan view.
PATH_SAMPLES = 1000
#: The plan view's height over the margins panel's.
PLAN_HEIGHT_RATIO = 1.6
#: Opacity of the shaded collision spans.
COLLISION_ALPHA = 0.25
#: The zero line's colour, as :func:`qpucm.viz.plots.errors_figure` draws a bound.
BOUND_COLOUR = "#c00000"
#: The obstacles' nearest points in the plan view (the replay draws obstacles teal).
OBSTACLE_COLOUR = "#00a8b0"  # qpucm.viz.instruments.OBSTACLE_COLOUR
#: The ``gid`` of the zero line, and the prefix of each collision span's
#: (``f"{COLLISION_GID}:{pair}"``): how a test or a caller finds them among the artists.
BOUND_GID = "bound"
COLLISION_GID = "collision"


def plot_instruments(
    record: MultiRunRecord,
    path_png: str | FsPath | None = None,
    scenarios: MultiScenario | Sequence[Any] | None = None,
) -> Figure:
    """The plan view of every tip and path above every pair's clearance margin over time.

    Args:
        record: the run: each instrument's ``tip_world_m`` (n_i, 3), m, world frame, and
            each pair's ``distance_m`` (N,), m, one row per step of the run (N =
            ``record.steps``, on the time line of the longest instrument's ``t_s``).
        path_png: a PNG to write the figure to (atomically, through :mod:`qpucm.io`), or None.
        scenarios: where the paths come from: the run's :class:`MultiScenario`, or one
            object with a ``path`` (world frame, m) per instrument in the order of
            ``record.runs`` (a :class:`~qpucm.scenarios.model.Scenario` or a
            :class:`~qpucm.viz.scene.SceneParts`). None: each path is rebuilt from its
            instrument's ``meta["spec"]``, and left out when it cannot be.

    Returns:
        The figure: its first axes the plan view (x and y in mm), its second the margins
        (mm against the time in s). Each tip's line is labelled ``"<instrument> tip"``,
        each path's ``"<instrument> path"``, each pair's margin by the pair's name.

    Raises:
        ConfigError: a record without instruments, a pair trace whose length is not the
            run's steps, or a count of scenarios unlike the instruments'.
    """
    from matplotlib.figure import Figure

    runs = _checked_runs(record)
    paths = _paths(record, scenarios)
    fig = Figure(figsize=(8.0, 10.0), layout="constrained")
    plan, margins = fig.subplots(2, 1, gridspec_kw={"height_ratios": [PLAN_HEIGHT_RATIO, 1.0]})
    _plan_view(plan, record, paths)
    longest = max(runs, key=lambda r: r.steps)
    _margins_panel(margins, record.pairs, np.asarray(longest.t_s, float), longest.dt_s,
                   first_colour=len(runs))  # fmt: skip
    fig.suptitle(f"{record.scenario} · {record.mode}")
    if path_png is not None:
        _write_png(fig, FsPath(path_png))
    return fig


def collision_spans(margin_m: Any, t_s: Any, dt_s: float) -> list[tuple[float, float]]:
    """The time spans, s, of each run of consecutive steps in collision (margin below
    ``-COLLISION_TOLERANCE_M``): from the first such step's time to the last one's plus a
    period, since the pose graded at ``t_s[k]`` holds until the next step.

    Args:
        margin_m: (N,) a pair's margin, m. t_s: (N,) the steps' times, s. dt_s: the period, s.
    """
    hit = np.asarray(margin_m, float) < -COLLISION_TOLERANCE_M
    t = np.asarray(t_s, float)
    edges = np.diff(np.concatenate([[0], hit.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(t[a]), float(t[b]) + dt_s) for a, b in zip(starts, ends, strict=True)]


def _checked_runs(record: MultiRunRecord) -> list[RunRecord]:
    runs = list(record.runs.values())
    if not runs or record.steps < 1:
        raise ConfigError("record.runs", "needs at least one instrument with a step")
    for j, pair in enumerate(record.pairs):
        if len(pair.distance_m) != record.steps:
            raise ConfigError(
                f"record.pairs[{j}].distance_m",
                f"needs one row a step ({record.steps}), got {len(pair.distance_m)}",
            )
    return runs


def _paths(
    record: MultiRunRecord, scenarios: MultiScenario | Sequence[Any] | None
) -> list[Path | None]:
    """Each instrument's path (world frame), or None where it is unknown."""
    if scenarios is None:
        return [_path_of_spec(run.meta.get("spec")) for run in record.runs.values()]
    from qpucm.scenarios.instruments import MultiScenario

    if isinstance(scenarios, MultiScenario):
        items: list[Any] = [i.scenario for i in scenarios.instruments]
    else:
        items = list(scenarios)
    if len(items) != len(record.runs):
        raise ConfigError(
            "scenarios",
            f"one per instrument: {len(record.runs)} instruments, {len(items)} given",
        )
    return [getattr(item, "path", None) for item in items]


def _path_of_spec(spec: Any) -> Path | None:
    """The path of an instrument's scenario mapping as its record keeps it, or None when
    the mapping cannot be read again (a record of another version, a file since moved)."""
    if not isinstance(spec, dict):
        return None
    from qpucm.scenarios.model import parse_scenario

    try:
        return parse_scenario(spec).path
    except (QpucmError, OSError, ValueError, TypeError):
        return None


def _plan_view(ax: Axes, record: MultiRunRecord, paths: list[Path | None]) -> None:
    for i, ((name, run), path) in enumerate(zip(record.runs.items(), paths, strict=True)):
        colour = f"C{i % 10}"
        if path is not None:
            ref = MM_PER_M * path.sample(PATH_SAMPLES)
            ax.plot(ref[:, 0], ref[:, 1], color=colour, ls="--", lw=0.8, alpha=0.7,
                    label=f"{name} path")  # fmt: skip
        tip = MM_PER_M * np.asarray(run.tip_world_m, float).reshape(-1, 3)
        ax.plot(tip[:, 0], tip[:, 1], color=colour, lw=1.2, label=f"{name} tip")
        if len(tip):  # where it began: the traces cross, their ends tell them apart
            ax.plot(tip[:1, 0], tip[:1, 1], "o", color=colour, ms=4)
    labelled: set[str] = set()
    for pair in record.pairs:  # where each obstacle came nearest a tool: why a tip veers
        if pair.kind == "obstacle" and len(pair.point_second_w):
            near = MM_PER_M * np.asarray(pair.point_second_w, float).reshape(-1, 3)
            label = f"{pair.second}: nearest points"  # once an obstacle, whatever its tools
            ax.plot(near[:, 0], near[:, 1], ".", color=OBSTACLE_COLOUR, ms=2,
                    label=f"_{label}" if pair.second in labelled else label)  # fmt: skip
            labelled.add(pair.second)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("the tips from above (world x-y; o: the start)", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)


def _margins_panel(
    ax: Axes, pairs: Sequence[PairTrace], t_s: np.ndarray, dt_s: float, first_colour: int
) -> None:
    """One line a pair (mm), the zero line, and each pair's collisions shaded."""
    for j, pair in enumerate(pairs):
        colour = f"C{(first_colour + j) % 10}"  # not an instrument's colour
        ax.plot(t_s, MM_PER_M * np.asarray(pair.margin_m, float), color=colour, lw=1.0,
                label=pair.name)  # fmt: skip
        for k, (t0, t1) in enumerate(collision_spans(pair.margin_m, t_s, dt_s)):
            ax.axvspan(t0, t1, color=colour, alpha=COLLISION_ALPHA, lw=0,
                       gid=f"{COLLISION_GID}:{pair.name}",
                       label=f"{pair.name} collision" if k == 0 else None)  # fmt: skip
    ax.axhline(0.0, color=BOUND_COLOUR, lw=0.8, ls="--", gid=BOUND_GID)
    ax.text(0.995, 0.0, "clearance", transform=ax.get_yaxis_transform(), ha="right",
            va="bottom", fontsize=7, color=BOUND_COLOUR)  # fmt: skip
    if not pairs:
        ax.text(0.5, 0.5, "no clearance pair", transform=ax.transAxes, ha="center")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("margin (mm)")
    ax.set_title("clearance margins: distance less the clearance (shaded: collision)",
                 fontsize=10)  # fmt: skip
    if pairs:
        ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)


def _write_png(fig: Figure, file: FsPath) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(file, buf.getvalue())
