"""Matplotlib figures like the paper's: error time series with the UCM region bands."""

from __future__ import annotations

import io
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.io import atomic_write_bytes

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path
    from qpucm.report.compare import JobResult
    from qpucm.simulation.record import RunRecord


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


def plot_comparison(name: str, results: list[JobResult], file: FsPath) -> FsPath:
    """e_rcm, ||d_rcm|| (with the region bands) and ||d_pf|| against time, one line a run."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for r in results:
        s = r.series
        t = np.asarray(s["t_s"])
        label = f"{r.job.label} λ={r.job.lam:g}"
        axes[0].plot(t, s["rcm_angle_deg"], lw=0.9, label=label)
        axes[1].plot(t, s["lateral_mm"], lw=0.9, label=label)
        axes[2].plot(t, s["pf_error_mm"], lw=0.9, label=label)
    axes[0].set_ylabel("e_rcm (deg)")
    axes[1].set_ylabel("||d_rcm|| (mm)")
    axes[2].set_ylabel("||d_pf|| (mm)")
    axes[2].set_xlabel("time (s)")
    if results and results[0].metrics.get("d_bounds_mm", [0, 0, 0])[1] > 0:
        _bands(axes[1], results[0].metrics["d_bounds_mm"])
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[0].set_title(name)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, file)


def plot_run(record: RunRecord, folder: str | FsPath, path: Path | None = None) -> list[FsPath]:
    """Write ``errors.png`` (time series) and ``trajectory.png`` (3D and top view) of a run."""
    folder = FsPath(folder)
    return [
        _errors(record, folder / "errors.png"),
        _trajectory(record, folder / "trajectory.png", path),
    ]


def _errors(record: RunRecord, file: FsPath) -> FsPath:
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = record.t_s
    axes[0].plot(t, record.rcm_angle_deg, lw=0.9)
    axes[1].plot(t, 1e3 * record.lateral_m, lw=0.9)
    axes[2].plot(t, 1e3 * record.pf_error_m, lw=0.9)
    for ax, label in zip(axes, ("e_rcm (deg)", "||d_rcm|| (mm)", "||d_pf|| (mm)"), strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if record.mode == "ucm":
        _bands(axes[1], [1e3 * record.d_min_m, 1e3 * record.d_max_m, 1e3 * record.d_cri_m])
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(
        f"{record.scenario} · {record.controller}"
        + (f" ({record.solver})" if record.solver else "")
    )
    return _save(fig, file)


def _trajectory(record: RunRecord, file: FsPath, path: Path | None) -> FsPath:
    plt = _pyplot()
    fig = plt.figure(figsize=(10, 4.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    tip = 1e3 * record.tip_world_m
    if path is not None:
        ref = 1e3 * path.sample(2000)
        ax3.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.7, label="path")
        top.plot(ref[:, 0], ref[:, 1], "k--", lw=0.7, label="path")
    ax3.plot(tip[:, 0], tip[:, 1], tip[:, 2], lw=1.0, label="tip")
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    top.plot(tip[:, 0], tip[:, 1], lw=1.0, label="tip")
    if record.mode == "ucm":
        th = np.linspace(0, 2 * np.pi, 200)
        for r, style in ((record.d_max_m, "r-"), (record.d_cri_m, "r:")):
            top.plot(1e3 * r * np.cos(th), 1e3 * r * np.sin(th), style, lw=0.8)
    top.set_aspect("equal")
    top.set_xlabel("x (mm)")
    top.set_ylabel("y (mm)")
    top.set_title("from above (wall circles: d_max, d_cri)")
    top.legend(fontsize=7)
    return _save(fig, file)
