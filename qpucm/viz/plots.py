"""Matplotlib figures like the paper's: error time series with the UCM region bands, and the
trajectories in 3D, the tip from above, and the wall from above with its d_min/d_max/d_cri
circles. Every figure is written atomically as a PNG."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.io import atomic_write_bytes

if TYPE_CHECKING:
    from qpucm.geometry.incision import Incision
    from qpucm.geometry.paths import Path
    from qpucm.geometry.tools import Tool
    from qpucm.scenarios.model import Scenario
    from qpucm.simulation.record import RunRecord

#: Colours of the regions, shared by the bands, the region strip and the wall view.
REGION_COLOURS = {
    "free": "#2ecc40",
    "safe": "#ffc800",
    "critical": "#ff6a00",
    "dangerous": "#c00000",
    "rcm": "#2ecc40",
    "outside": "#9e9e9e",
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, file: FsPath) -> FsPath:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(file, buf.getvalue())
    _pyplot().close(fig)
    return file


def _bands(ax: Any, bounds_mm: list[float] | tuple[float, ...]) -> None:
    """Shade the UCM regions: free (green), safe (yellow), critical (orange), dangerous (red)."""
    d_min, d_max, d_cri = bounds_mm
    if d_max <= 0:
        return
    top = max(d_cri * 1.3, ax.get_ylim()[1])
    for lo, hi, colour in (
        (0, d_min, "#d9f2d9"),
        (d_min, d_max, "#fff3c4"),
        (d_max, d_cri, "#ffd9b3"),
        (d_cri, top, "#ffc2c2"),
    ):
        ax.axhspan(lo, hi, color=colour, zorder=0)
    for y, name in ((d_min, "d_min"), (d_max, "d_max"), (d_cri, "d_cri")):
        ax.axhline(y, color="grey", lw=0.6, ls="--")
        ax.text(
            0.995, y, name, transform=ax.get_yaxis_transform(), ha="right", va="bottom", fontsize=7
        )
    ax.set_ylim(0, top)


def plot_comparison(
    name: str,
    runs: Sequence[tuple[str, Mapping[str, Sequence[float]]]],
    file: FsPath,
    d_bounds_mm: Sequence[float] | None = None,
) -> FsPath:
    """e_rcm, ||d_rcm|| (with the region bands) and ||d_pf|| against time, one line a run.

    Args:
        name: the figure's title (the scenario).
        runs: (legend label, series) per run; a series maps ``t_s``, ``rcm_angle_deg``,
            ``lateral_mm`` and ``pf_error_mm`` to equally long lists.
        file: the PNG to write.
        d_bounds_mm: (d_min, d_max, d_cri) in mm to draw the UCM bands; none under RCM.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for label, s in runs:
        t = np.asarray(s["t_s"])
        axes[0].plot(t, s["rcm_angle_deg"], lw=0.9, label=label)
        axes[1].plot(t, s["lateral_mm"], lw=0.9, label=label)
        axes[2].plot(t, s["pf_error_mm"], lw=0.9, label=label)
    axes[0].set_ylabel("e_rcm (deg)")
    axes[1].set_ylabel("||d_rcm|| (mm)")
    axes[2].set_ylabel("||d_pf|| (mm)")
    axes[2].set_xlabel("time (s)")
    if d_bounds_mm is not None:  # _bands draws nothing under RCM (d_max = 0)
        _bands(axes[1], tuple(d_bounds_mm))
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[0].set_title(name)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, file)


def plot_run(
    record: RunRecord,
    folder: str | FsPath,
    path: Path | None = None,
    *,
    scenario: Scenario | None = None,
    tool: Tool | None = None,
    incision: Incision | None = None,
) -> list[FsPath]:
    """Write ``errors.png`` (time series) and ``trajectory.png`` (3D, from above, the wall).

    Args:
        record: the run.
        folder: output folder (created).
        path: the reference path (world); default the scenario's.
        scenario: gives the path, the tool and the incision; without it (and without
            ``tool``/``incision``) they are rebuilt from ``record.meta["spec"]`` when possible.
        tool, incision: the tool (R_e) and incision (world), for the wall view.

    Returns:
        The files written.
    """
    folder = FsPath(folder)
    if scenario is None and (tool is None or incision is None or path is None):
        scenario = _scenario_of(record)
    if scenario is not None:
        path = path if path is not None else scenario.path
        tool = tool if tool is not None else scenario.tool
        incision = incision if incision is not None else scenario.incision
    return [
        _errors(record, folder / "errors.png"),
        _trajectory(record, folder / "trajectory.png", path, tool, incision),
    ]


def _scenario_of(record: RunRecord) -> Scenario | None:
    """The scenario rebuilt from the record's metadata, or None when it cannot be."""
    spec = record.meta.get("spec")
    if not isinstance(spec, dict):
        return None
    from qpucm.exceptions import QpucmError
    from qpucm.scenarios.model import parse_scenario

    try:
        return parse_scenario(spec)
    except (QpucmError, OSError, ValueError, TypeError):
        return None


def _region_strip(ax: Any, t: np.ndarray, region: np.ndarray) -> None:
    """A strip of the region at each time: one coloured span per run of equal regions."""
    if len(t) == 0:
        return
    region = np.asarray(region).astype(str)
    change = np.flatnonzero(region[1:] != region[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(t) - 1]])
    seen: dict[str, bool] = {}
    for a, b in zip(starts, ends, strict=True):
        name = region[a] if region[a] in REGION_COLOURS else "outside"
        ax.axvspan(t[a], t[b], color=REGION_COLOURS[name], lw=0,
                   label=None if name in seen else name)  # fmt: skip
        seen[name] = True
    ax.set_yticks([])
    ax.set_ylabel("region", rotation=0, ha="right", va="center", fontsize=8)
    ax.legend(fontsize=7, ncol=len(seen), loc="lower left", bbox_to_anchor=(0.0, 1.0),
              frameon=False)  # fmt: skip


def _errors(record: RunRecord, file: FsPath) -> FsPath:
    return _save(errors_figure(record), file)


#: The margins panel's y axis is linear within this distance of the bound (mm or deg) and
#: logarithmic beyond: the approach to 0 stays readable next to a stroke's metres of room.
MARGIN_LINEAR_MM = 0.01


def errors_figure(record: RunRecord) -> Any:
    """The figure of ``errors.png`` (not written): the region strip, e_rcm, ||d_rcm||,
    ||d_pf|| and, when the record holds any, every constraint's margin (one panel, titled
    ``constraint margins``, one line a constraint, labelled by its name; 0 is its bound)."""
    plt = _pyplot()
    panels = 5 if record.margin_names else 4
    fig, axes = plt.subplots(
        panels, 1, figsize=(8, 1.9 * panels), sharex=True,
        gridspec_kw={"height_ratios": [0.18, *([1] * (panels - 1))]},
    )  # fmt: skip
    t = record.t_s
    _region_strip(axes[0], t, record.region)
    axes[1].plot(t, record.rcm_angle_deg, lw=0.9)
    axes[2].plot(t, 1e3 * record.lateral_m, lw=0.9)
    axes[3].plot(t, 1e3 * record.pf_error_m, lw=0.9)
    labels = ("e_rcm (deg)", "||d_rcm|| (mm)", "||d_pf|| (mm)")
    for ax, label in zip(axes[1:4], labels, strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if record.mode == "ucm":
        _bands(axes[2], [1e3 * record.d_min_m, 1e3 * record.d_max_m, 1e3 * record.d_cri_m])
    if record.margin_names:
        _margins(axes[4], record)
    if record.steps and np.any(record.phase == 0) and np.any(record.phase == 1):
        t_in = float(t[np.argmax(record.phase == 1)])
        for ax in axes[1:]:
            ax.axvline(t_in, color="k", lw=0.6, ls=":")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(
        f"{record.scenario} · {record.controller}"
        + (f" ({record.solver})" if record.solver else ""),
        y=0.995,
    )
    return fig


def _margins(ax: Any, record: RunRecord) -> None:
    """Every constraint's margin over time: mm, or degrees for one in rad (the unit in its
    label); the zero line is the bound, below it a breach."""
    t = record.t_s
    for j, name in enumerate(record.margin_names):
        rad = j < len(record.margin_units) and record.margin_units[j] == "rad"
        scale, unit = (180.0 / np.pi, "deg") if rad else (1e3, "mm")
        ax.plot(t, scale * record.constraint_margins[:, j], lw=0.9, label=f"{name} ({unit})")
    ax.axhline(0.0, color="#c00000", lw=0.8, ls="--")
    ax.text(0.995, 0.0, "bound", transform=ax.get_yaxis_transform(), ha="right",
            va="bottom", fontsize=7, color="#c00000")  # fmt: skip
    ax.set_yscale("symlog", linthresh=MARGIN_LINEAR_MM)
    ax.set_ylabel("margin (mm | deg)")
    ax.set_title("constraint margins (0 = the bound)", fontsize=9)
    ax.legend(fontsize=7, ncol=min(4, len(record.margin_names)), loc="upper right")
    ax.grid(alpha=0.3)


def wall_points(record: RunRecord, tool: Tool, incision: Incision) -> np.ndarray:
    """The tool's point nearest O_r at every step, in the wall frame W (N, 3), m.

    W is :func:`qpucm.viz.scene.incision_frame`: origin O_r, z out of the body, so (x, y) is
    the view from above. The norm of each point is the lateral distance ||d_rcm||; its z is
    small when the tool crosses the wall nearly square.
    """
    from qpucm.geometry.se3 import Pose
    from qpucm.viz.scene import incision_frame

    W = incision_frame(incision)
    c = np.asarray(incision.centre, float)
    out = np.empty((record.steps, 3))
    for k, M in enumerate(np.asarray(record.pose, float)):
        pose = Pose(M[:3, :3], M[:3, 3])
        out[k] = W.inverse_act(pose.act(tool.closest_point(pose.inverse_act(c)).point))
    return out


def _trajectory(
    record: RunRecord,
    file: FsPath,
    path: Path | None,
    tool: Tool | None = None,
    incision: Incision | None = None,
) -> FsPath:
    from qpucm.viz.scene import incision_frame

    plt = _pyplot()
    wall = tool is not None and incision is not None and record.steps > 0
    fig = plt.figure(figsize=(16 if wall else 11, 4.8))
    ncol = 3 if wall else 2
    fig.subplots_adjust(wspace=0.35)
    ax3 = fig.add_subplot(1, ncol, 1, projection="3d")
    top = fig.add_subplot(1, ncol, 2)
    W = incision_frame(incision) if incision is not None else None

    def plane(x: np.ndarray) -> np.ndarray:  # world (n, 3) -> wall-frame (n, 3), mm
        if W is None:
            return 1e3 * x
        return 1e3 * (x - W.p) @ W.R

    tip = 1e3 * record.tip_world_m
    if path is not None:
        ref = path.sample(2000)
        r3 = 1e3 * ref
        ax3.plot(r3[:, 0], r3[:, 1], r3[:, 2], color="#e000e0", ls="--", lw=0.8, label="path")
        rp = plane(ref)
        top.plot(rp[:, 0], rp[:, 1], color="#e000e0", ls="--", lw=0.8, label="path")
    ax3.plot(tip[:, 0], tip[:, 1], tip[:, 2], color="#1e50ff", lw=1.0, label="tip")
    if W is not None and record.mode == "ucm":
        th = np.linspace(0, 2 * np.pi, 200)
        for r, style in ((record.d_max_m, "-"), (record.d_cri_m, ":")):
            ring = W.p + r * (np.outer(np.cos(th), W.R[:, 0]) + np.outer(np.sin(th), W.R[:, 1]))
            ring = 1e3 * ring
            ax3.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="#e00000", ls=style, lw=0.8)
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("3D: path, tip and the wall circles")
    ax3.legend(fontsize=7)
    tp = plane(record.tip_world_m)
    top.plot(tp[:, 0], tp[:, 1], color="#1e50ff", lw=1.0, label="tip")
    top.set_aspect("equal")
    top.set_xlabel("x_W (mm)")
    top.set_ylabel("y_W (mm)")
    top.set_title("the tip from above")
    top.legend(fontsize=7)
    top.grid(alpha=0.3)
    if tool is not None and incision is not None and wall:
        ax = fig.add_subplot(1, ncol, 3)
        pts = 1e3 * wall_points(record, tool, incision)
        th = np.linspace(0, 2 * np.pi, 200)
        if record.mode == "ucm":
            for r, name, colour in (
                (record.d_min_m, "d_min", REGION_COLOURS["free"]),
                (record.d_max_m, "d_max", REGION_COLOURS["safe"]),
                (record.d_cri_m, "d_cri", REGION_COLOURS["dangerous"]),
            ):
                ax.plot(1e3 * r * np.cos(th), 1e3 * r * np.sin(th), color=colour, lw=1.2,
                        label=f"{name} {1e3 * r:g} mm")  # fmt: skip
        regions = np.asarray(record.region).astype(str)
        for name, colour in REGION_COLOURS.items():
            m = regions == name
            if np.any(m):
                ax.scatter(pts[m, 0], pts[m, 1], s=2, color=colour, zorder=3)
        ax.plot(pts[:, 0], pts[:, 1], color="k", lw=0.4, alpha=0.5, zorder=2)
        ax.plot([0], [0], "k+", ms=8)
        ax.set_aspect("equal")
        ax.set_xlabel("x_W (mm)")
        ax.set_ylabel("y_W (mm)")
        ax.set_title("the wall from above: tool point nearest O_r")
        if record.mode == "ucm":
            ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    return _save(fig, file)
