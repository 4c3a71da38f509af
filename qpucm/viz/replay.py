"""Replay a finished run as a meshcat animation in one self-contained HTML file.

The page embeds meshcat's viewer script and the whole scene (no server, no network): open it
from disk in any browser with WebGL. The animation plays in real time (one second of the run
per second) and loops; the tip's trace grows as the tool moves, and the collar at the wall
takes the colour of the UCM region.

The text box at the bottom left charts every constraint's margin over the run (the zero
line is the bound; its data, in mm or degrees, are in the page as JSON, ``#qpucm-margins``),
and a constraint that offers a shape (``drawing()``: a plane, a sphere) is in the scene.

URL fragments select a still frame, for screenshots and tests::

    replay.html#end          the last frame, paused
    replay.html#t=12.5       the frame at 12.5 s of the run, paused
    replay.html#end&nolegend the same, without the text box at the bottom left
    replay.html#t=9&clean    without the text box and meshcat's control panel
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose
from qpucm.io import atomic_write_bytes, atomic_write_text
from qpucm.viz.scene import REGIONS, ROOT, Scene, SceneParts, SceneRecorder, Style, region_name

if TYPE_CHECKING:
    from qpucm.robots.base import Robot
    from qpucm.scenarios.model import Scenario
    from qpucm.simulation.record import RunRecord

#: Frames a second of the animation; the run is sampled at this rate.
FPS = 30
#: At most this many frames (a longer run is sampled more sparsely, still in real time).
MAX_FRAMES = 3600
#: The trace is cut into at most this many chunks, each shown when the tip has drawn it.
TRACE_CHUNKS = 240
#: Opacity of the robot's bodies in the task view (they would hide the incision otherwise).
TASK_ROBOT_OPACITY = 0.3
#: Seconds the last frame is held before the animation loops.
HOLD_S = 1.0

FRAGMENT_SCRIPT = """
(function () {
  var h = decodeURIComponent(window.location.hash.replace(/^#/, ""));
  var parts = h.split("&");
  var box = document.getElementById("qpucm-overlay");
  var clean = parts.indexOf("clean") >= 0;
  if (box && (clean || parts.indexOf("nolegend") >= 0)) box.style.display = "none";
  if (clean) {
    var gui = document.querySelectorAll(".dg.main");
    for (var g = 0; g < gui.length; g++) gui[g].style.display = "none";
  }
  var t = null;
  for (var i = 0; i < parts.length; i++) {
    if (parts[i] === "end") t = Infinity;
    else if (parts[i].indexOf("t=") === 0) t = parseFloat(parts[i].slice(2));
  }
  if (t !== null && !isNaN(t)) {
    var a = viewer.animator;
    a.pause();
    a.seek(Math.min(t, %(last)r));
    viewer.set_dirty();
  }
})();
"""


def frame_indices(
    t_s: np.ndarray, fps: float = FPS, max_frames: int = MAX_FRAMES
) -> tuple[np.ndarray, float]:
    """Record rows (F,) shown by the frames of a real-time replay, and the frame rate.

    Frame ``f`` is at ``f / rate`` s of the run and shows the last step at or before it (the
    last frame shows the last step). ``rate`` is ``fps``, or less when the run is longer than
    ``max_frames / fps`` seconds, so that the replay always lasts as long as the run.

    Raises:
        ConfigError: the record has no steps.
    """
    t = np.asarray(t_s, float)
    if t.size == 0:
        raise ConfigError("record", "has no steps to replay")
    duration = float(t[-1] - t[0])
    n = int(math.floor(duration * fps + 1e-9)) + 1
    if n <= 1 or duration <= 0.0:
        return np.array([len(t) - 1]), float(fps)
    rate = float(fps)
    if n > max_frames:
        n, rate = max_frames, (max_frames - 1) / duration
    times = t[0] + np.arange(n) / rate
    rows = np.clip(np.searchsorted(t, times + 1e-9, side="right") - 1, 0, len(t) - 1)
    rows[-1] = len(t) - 1
    return rows, rate


def build_replay(
    record: RunRecord,
    scenario: Scenario | None = None,
    *,
    parts: SceneParts | None = None,
    robot: Robot | None = None,
    style: Style | None = None,
    fps: float = FPS,
    meshes: str = "visual",
    view: str = "task",
    constraints: Sequence[Any] = (),
) -> tuple[SceneRecorder, Scene, float]:
    """The recorded scene of a run, with its animation.

    Args:
        record: the run (its ``pose`` (N, 4, 4) world <- R_e, ``q`` (N, nq), ``tip_world_m``
            (N, 3), ``region`` (N,) and ``t_s`` (N,) are used).
        scenario: the scenario it ran (tool, incision, path, robot); or give ``parts``.
        parts: the scene parts, when there is no scenario.
        robot: a placed robot for the drawing (default: built from the scenario).
        style: colours and sizes.
        fps: frames a second.
        meshes: ``"visual"`` or ``"collision"`` meshes for an arm.
        view: ``"task"`` frames the incision and the path (the robot drawn see-through);
            ``"robot"`` frames the whole robot too.
        constraints: constraints of your own (the scenario's are in its parts); those that
            offer a shape (``drawing()``: a plane, a sphere) are drawn.

    Returns:
        ``(recorder, scene, duration_s)``: the scene tree, the scene, and the length of the
        animation in seconds (the run plus :data:`HOLD_S`).

    Raises:
        ConfigError: no scenario nor parts, an empty record, or a pose array of a bad shape.
    """
    import meshcat
    import meshcat.animation as ma
    from meshcat.commands import SetAnimation

    if parts is None:
        if scenario is None:
            raise ConfigError("replay", "needs a scenario or the scene parts")
        parts = SceneParts.from_scenario(scenario, robot, constraints)
    elif constraints:
        parts = dataclasses.replace(parts, constraints=[*parts.constraints, *constraints])
    poses = np.asarray(record.pose, float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) != record.steps:
        raise ConfigError("record.pose", f"expected ({record.steps}, 4, 4), got {poses.shape}")
    if view not in ("task", "robot"):
        raise ConfigError("view", f"{view!r}; allowed: task, robot")
    q = np.asarray(record.q, float)
    has_q = q.ndim == 2 and len(q) == record.steps and q.shape[1] > 0
    style = style or Style()
    if view == "task" and style.robot_opacity == 1.0:
        style = dataclasses.replace(style, robot_opacity=TASK_ROBOT_OPACITY)
    scene = Scene(parts, style, meshes)
    first = Pose(poses[0, :3, :3], poses[0, :3, 3])
    if view == "robot":
        scene.include_robot(q[0] if has_q else None, first)
    rec = SceneRecorder()
    vis = meshcat.Visualizer(window=rec)
    scene.draw(vis)

    rows, fps = frame_indices(record.t_s, fps)
    nf = len(rows)
    hold = max(1, int(round(HOLD_S * fps)))
    anim = ma.Animation(default_framerate=fps)
    root = vis[ROOT]
    regions = [region_name(r) for r in np.asarray(record.region)[rows]]
    for f, k in enumerate(rows):
        pose = Pose(poses[k, :3, :3], poses[k, :3, 3])
        moving = scene.transforms(q[k] if has_q else None, pose)
        with anim.at_frame(root, f) as frame:
            for node, M in moving.items():
                frame[node].set_transform(M)
    # Hold the last frame, then loop.
    with anim.at_frame(root, nf - 1 + hold) as frame:
        for node, M in moving.items():
            frame[node].set_transform(M)
    _region_tracks(anim, root, regions, nf - 1 + hold)
    _trace(anim, vis, root, scene, record, rows, nf - 1 + hold)
    # Still frame before the animation starts: the first pose.
    for node, M in scene.transforms(q[0] if has_q else None, first).items():
        root[node].set_transform(M)
    rec.apply(SetAnimation(anim, play=True, repetitions=1).lower() | LOOP_OPTIONS)
    return rec, scene, (nf - 1 + hold) / fps


#: Options merged into the set_animation command: repeat until the page is closed.
LOOP_OPTIONS: dict[str, Any] = {"options": {"play": True, "repetitions": math.inf}}


def _region_tracks(anim: Any, root: Any, regions: list[str], last: int) -> None:
    """Boolean ``visible`` tracks: the collar of the current region only."""
    for name in REGIONS:
        shown = [r == name for r in regions]
        if not any(shown):
            continue
        clip = anim.at_frame(root["cue"][name], 0).get_clip()
        prev = None
        for f, s in enumerate(shown):
            if s != prev:
                clip.set_property(f, "visible", "boolean", s)
                prev = s
        clip.set_property(last, "visible", "boolean", shown[-1])


def _trace(
    anim: Any, vis: Any, root: Any, scene: Scene, record: RunRecord, rows: np.ndarray, last: int
) -> None:
    """Cut the tip's trace into chunks (frames) and show each when the tip has drawn it."""
    tip = np.asarray(record.tip_world_m, float)
    if len(tip) < 2:
        return
    nf = len(rows)
    cuts = np.unique(np.linspace(0, nf - 1, min(TRACE_CHUNKS, nf - 1) + 1).round().astype(int))
    for j in range(len(cuts) - 1):
        f0, f1 = int(cuts[j]), int(cuts[j + 1])
        a, b = int(rows[f0]), int(rows[f1])
        pts = tip[a : b + 1]
        if len(pts) < 2 or np.ptp(pts, axis=0).max() < 1e-9:
            continue
        step = max(1, len(pts) // 64)
        pts = np.vstack([pts[::step], pts[-1:]])
        scene.trace_chunk(vis, j, pts)
        clip = anim.at_frame(root["trace"][f"{j:05d}"], 0).get_clip()
        clip.set_property(0, "visible", "boolean", False)
        clip.set_property(f1, "visible", "boolean", True)
        clip.set_property(last, "visible", "boolean", True)


def replay_html(record: RunRecord, scenario: Scenario | None = None, **kwargs: Any) -> str:
    """The replay page of a run as a string (see :func:`build_replay` for the arguments)."""
    rec, _scene, duration = build_replay(record, scenario, **kwargs)
    title = f"{record.scenario} · {record.controller}" + (
        f" ({record.solver})" if record.solver else ""
    )
    m = record.metrics()["inside"]
    lat = m["lateral_mm"]["max"]
    pf = m["pf_error_mm"]["median"]
    legend = (
        f"<b>{html.escape(title)}</b><br>"
        f"{record.steps} steps of {record.dt_s * 1e3:g} ms, {record.t_s[-1]:.1f} s"
        + (f"; max ||d_rcm|| {lat:.3f} mm" if lat is not None else "")
        + (f"; median ||d_pf|| {pf * 1e3:.1f} µm" if pf is not None else "")
        + "<br>tool blue, wall orange, path magenta, tip trace dark grey; "
        "collar at the wall: free green, safe yellow, critical orange, dangerous red"
    )
    script = FRAGMENT_SCRIPT % {"last": max(0.0, duration - 1e-3)}
    return rec.static_html(title=title, overlay=legend + margin_chart(record), script=script)


#: Points of each line of the margins chart (the run is sampled evenly).
CHART_POINTS = 400
#: The chart's size in pixels, and its lines' colours (one a constraint, in turn: those of
#: matplotlib's cycle, so that a constraint has the colour of its line in ``errors.png``).
CHART_SIZE = (320, 110)
CHART_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#17becf")


def margin_data(record: RunRecord, points: int = CHART_POINTS) -> dict[str, Any]:
    """Every constraint's margin, sampled at ``points`` steps at most, at the edge units:
    ``{"t_s": [...], "margins": {name: [...]}, "units": {name: "mm" | "deg"}}`` (None
    where the monitor did not grade it)."""
    rows = np.unique(np.linspace(0, record.steps - 1, min(points, record.steps)).astype(int))
    out: dict[str, Any] = {"t_s": [round(float(t), 4) for t in record.t_s[rows]]}
    out["margins"], out["units"] = {}, {}
    for j, name in enumerate(record.margin_names):
        rad = j < len(record.margin_units) and record.margin_units[j] == "rad"
        scale, unit = (180.0 / math.pi, "deg") if rad else (1e3, "mm")
        values = scale * np.asarray(record.constraint_margins[rows, j], float)
        out["margins"][name] = [None if math.isnan(v) else round(v, 6) for v in values.tolist()]
        out["units"][name] = unit
    return out


def margin_chart(record: RunRecord) -> str:
    """The overlay's chart of every constraint's margin over time (inline SVG, each line a
    constraint, the dashed red zero line its bound), its legend with each one's minimum,
    and its data as JSON (``#qpucm-margins``); ``""`` when the record holds no margin."""
    if not record.margin_names or record.steps == 0:
        return ""
    data = margin_data(record)
    series = {n: np.array([np.nan if v is None else v for v in vs], float)
              for n, vs in data["margins"].items()}  # fmt: skip
    legend, lows = [], record.margin_summary()
    for j, name in enumerate(series):
        unit = data["units"][name]
        low = lows[name]["min_deg" if unit == "deg" else "min_mm"]
        shown = "not graded" if low is None else f"min {low:.4f} {unit}"
        colour = CHART_COLOURS[j % len(CHART_COLOURS)]
        legend.append(f'<span style="color:{colour}">&#9632;</span> {html.escape(name)} {shown}')
    text = json.dumps(data).replace("</", "<\\/")  # no early end of the script
    return (
        "<br><b>constraint margins</b> (0 = the bound)<br>"
        + _chart_svg(np.asarray(data["t_s"], float), list(series.values()))
        + "<br>" + "; ".join(legend)
        + f'<script type="application/json" id="qpucm-margins">{text}</script>'
    )  # fmt: skip


def _symlog(v: np.ndarray) -> np.ndarray:
    """The chart's y: linear within 0.01 (mm or deg) of the bound, logarithmic beyond, as
    the plots' margins panel (:data:`qpucm.viz.plots.MARGIN_LINEAR_MM`)."""
    return np.sign(v) * np.log10(1.0 + np.abs(v) / 0.01)


def _chart_svg(t: np.ndarray, series: list[np.ndarray]) -> str:
    """An SVG of :data:`CHART_SIZE` with one polyline a series (NaN: not drawn) against
    ``t`` (s), and the dashed zero line."""
    w, h = CHART_SIZE
    ys = np.concatenate([_symlog(v[~np.isnan(v)]) for v in series] + [np.zeros(1)])
    lo, hi = float(ys.min()), float(ys.max())
    hi = hi if hi > lo else lo + 1.0
    span = max(float(t[-1] - t[0]), 1e-9)

    def row(y: float) -> float:  # pixels from the top
        return 4.0 + (h - 8.0) * (hi - y) / (hi - lo)

    parts = [f'<line x1="0" x2="{w}" y1="{row(0.0):.1f}" y2="{row(0.0):.1f}" '
             'stroke="#c00000" stroke-dasharray="4 3" stroke-width="1"/>']  # fmt: skip
    for j, v in enumerate(series):
        ok = ~np.isnan(v)
        if ok.sum() < 2:
            continue
        px = 4.0 + (w - 8.0) * (t[ok] - t[0]) / span
        pts = " ".join(f"{a:.1f},{row(b):.1f}" for a, b in zip(px, _symlog(v[ok]), strict=True))
        colour = CHART_COLOURS[j % len(CHART_COLOURS)]
        parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.2" points="{pts}"/>')
    return (
        f'<svg id="qpucm-margin-chart" width="{w}" height="{h}" style="background:#fff">'
        + "".join(parts) + "</svg>"
    )  # fmt: skip


def write_replay_html(
    record: RunRecord, scenario: Scenario | None, file: str | FsPath, **kwargs: Any
) -> FsPath:
    """Write the replay of ``record`` to ``file`` (atomically) and return its path.

    The file is self-contained: meshcat's viewer script and the scene are inlined, so it
    opens offline, with no server. Keyword arguments go to :func:`build_replay`.
    """
    file = FsPath(file)
    atomic_write_text(file, replay_html(record, scenario, **kwargs))
    return file


#: Browser executables tried by :func:`screenshot`, in order.
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_browser() -> str | None:
    """The path of a Chromium-family browser, or None."""
    for name in BROWSERS:
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot(
    html_file: str | FsPath,
    png: str | FsPath,
    fragment: str = "end&clean",
    size: tuple[int, int] = (1000, 640),
    browser: str | None = None,
    timeout_s: float = 120.0,
) -> FsPath:
    """Render a replay page in headless Chromium, offline, and write a PNG (atomically).

    The browser runs with a throw-away profile and no network: every host name resolves
    nowhere and every request goes to a closed local port, so a page that needed anything
    but itself would render incompletely. WebGL runs on the CPU (SwiftShader).

    Args:
        html_file: the page (a replay written by :func:`write_replay_html`).
        png: the PNG to write.
        fragment: the URL fragment (``end``, ``t=12.5``, with ``&clean`` or ``&nolegend``).
        size: window (width, height) in pixels.
        browser: the browser executable (default: :func:`find_browser`).
        timeout_s: give up after this long.

    Raises:
        ConfigError: no browser, or the browser failed (its last output lines are quoted).
    """
    exe = browser or find_browser()
    if exe is None:
        raise ConfigError("screenshot", "needs Chromium: apt-get install chromium")
    page = FsPath(html_file).resolve()
    if not page.is_file():
        raise ConfigError("screenshot", f"no such page: {page}")
    with tempfile.TemporaryDirectory(prefix="qpucm-chromium-") as tmp:
        out = FsPath(tmp) / "shot.png"
        cmd = [
            exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--disable-extensions", f"--user-data-dir={tmp}/profile",
            "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9",
            "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--virtual-time-budget=6000", f"--window-size={size[0]},{size[1]}",
            "--hide-scrollbars", f"--screenshot={out}", f"{page.as_uri()}#{fragment}",
        ]  # fmt: skip
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise ConfigError("screenshot", f"{exe} did not run: {exc}") from None
        if proc.returncode != 0 or not out.is_file():
            tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
            raise ConfigError("screenshot", f"{exe} failed ({proc.returncode}): {tail}")
        data = out.read_bytes()
    png = FsPath(png)
    atomic_write_bytes(png, data)
    return png


def main(argv: list[str] | None = None) -> int:
    """``python -m qpucm.viz.replay PAGE.html OUT.png [--at T|end] [--size WxH]``."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m qpucm.viz.replay", description="Screenshot a replay page, offline."
    )
    ap.add_argument("page")
    ap.add_argument("png")
    ap.add_argument("--at", default="end", help="time in s, or 'end' (default)")
    ap.add_argument("--size", default="1000x640", help="window WxH in pixels")
    ap.add_argument("--legend", action="store_true", help="keep the text box and controls")
    args = ap.parse_args(argv)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        frag = "end" if args.at == "end" else f"t={float(args.at):g}"
        out = screenshot(args.page, args.png, frag if args.legend else frag + "&clean", (w, h))
    except (ConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
