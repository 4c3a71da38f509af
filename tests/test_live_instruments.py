"""``qpucm run <several instruments> --live``: every instrument, each pair's segment and the
pacing reach the viewer; a viewer that stops answering loses the view, not the run; the
whole command ends by itself and stops its server (loopback only)."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qpucm.instruments.run import MultiRun
from qpucm.scenarios.instruments import load_multi_scenario
from qpucm.viz.instruments import NEAR_FACTOR
from qpucm.viz.live_instruments import MultiLivePlayer, MultiLiveViewer

QPUCM = shutil.which("qpucm") or str(Path(sys.executable).with_name("qpucm"))
URL_LINE = re.compile(r"^qpucm: live view at http://127\.0\.0\.1:(\d+)/static/ \(Ctrl-C stops\)$")


class FakeVis:
    """A meshcat node tree that records every ``set_transform`` and ``set_property``."""

    def __init__(self, path: str = "", log: dict | None = None) -> None:
        self.path = path
        self.log = log if log is not None else {"transform": [], "property": []}

    def __getitem__(self, key: str) -> FakeVis:
        key = key.strip("/")
        return FakeVis(f"{self.path}/{key}" if self.path else key, self.log)

    def set_transform(self, M) -> None:
        self.log["transform"].append((self.path, np.array(M, float)))

    def set_property(self, name, *value) -> None:
        self.log["property"].append((self.path, name, value[-1]))

    def set_object(self, *args) -> None:
        pass

    def delete(self) -> None:
        pass

    def url(self) -> str:
        return "fake"

    def last(self, path: str) -> np.ndarray:
        return [M for p, M in self.log["transform"] if p == path][-1]


class FakeTime:
    def __init__(self) -> None:
        self.now, self.sleeps = 50.0, []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


@pytest.fixture(scope="module")
def scenario():
    return load_multi_scenario("endonasal-2", ["max_time_s=0.2"])


def test_each_update_draws_every_instrument_and_each_pair_segment(scenario):
    run = MultiRun(scenario, "coupled")
    vis = FakeVis()
    viewer = MultiLiveViewer(scenario, run, max_rate_hz=1e9)  # every update redraws
    viewer.attach(vis)
    player = MultiLivePlayer(viewer, scenario.dt, 0.0)
    for k in range(5):
        run.step(k)
        before = len(vis.log["transform"])
        player(k + 1, 0.0)
        assert len(vis.log["transform"]) > before  # this step reached the viewer
    assert viewer.draws == viewer.updates == 5
    for name in run.names:
        moved = [p for p, _ in vis.log["transform"] if p.startswith(f"qpucm/instruments/{name}/")]
        assert len(moved) >= 5, name  # its nodes, at each of the 5 updates
    (pair,) = run.pairs
    dist, a, b = run.series[0][-1]
    M = vis.last(f"qpucm/pairs/{pair.trace.name}")  # the segment: y from a to b, scaled
    np.testing.assert_allclose(M @ [0.0, -0.5, 0.0, 1.0], [*a, 1.0], atol=1e-9)
    np.testing.assert_allclose(M @ [0.0, 0.5, 0.0, 1.0], [*b, 1.0], atol=1e-9)
    near = float(dist) < NEAR_FACTOR * pair.trace.clearance_m
    shown = {p: v for p, n, v in vis.log["property"] if n == "visible" and "pairs" in p}
    assert shown[f"qpucm/pairs/{pair.trace.name}/near"] is near
    assert shown[f"qpucm/pairs/{pair.trace.name}/far"] is (not near)


def test_the_instruments_are_drawn_at_their_drives_current_pose(scenario):
    run = MultiRun(scenario, "coupled")
    viewer = MultiLiveViewer(scenario, run)
    viewer.attach(FakeVis())
    first = viewer.frame(0).transforms
    for k in range(10):
        run.step(k)
    later = viewer.frame(10).transforms
    moved = [n for n in first if n.startswith("instruments/")
             and not np.allclose(first[n], later[n])]  # fmt: skip
    assert {n.split("/")[1] for n in moved} == set(run.names)  # both tools went on


def test_redraws_are_rate_limited_and_the_last_state_is_flushed(scenario):
    run = MultiRun(scenario, "coupled")
    viewer = MultiLiveViewer(scenario, run, max_rate_hz=0.001)  # one redraw in 1000 s
    viewer.attach(FakeVis())
    for k in range(1, 50):
        viewer.update(k)
    assert viewer.updates == 49 and viewer.draws == 1
    viewer.flush()
    assert viewer.draws == 2


@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_the_player_paces_at_its_speed_and_chains_the_bar(scenario, speed):
    run = MultiRun(scenario, "coupled")
    viewer = MultiLiveViewer(scenario, run)  # closed: updates are only counted
    t, calls = FakeTime(), []
    player = MultiLivePlayer(viewer, 0.01, speed, lambda k, f: calls.append(k),
                             clock=t.clock, sleep=t.sleep)  # fmt: skip
    start = t.now
    for k in range(1, 201):
        t.now += 1e-4  # the step's computation
        player(k, 0.0)
    assert t.now - start == pytest.approx(199 * 0.01 / speed + 1e-4, abs=0.003)
    assert calls == list(range(1, 201)) and viewer.updates == 200 and viewer.draws == 0


def test_a_viewer_that_stops_answering_loses_the_view_not_the_run(scenario, monkeypatch):
    from qpucm.viz import live

    monkeypatch.setattr(live, "REPLY_TIMEOUT_S", 0.5)
    run = MultiRun(scenario, "coupled")
    viewer = MultiLiveViewer(scenario, run, open=True, max_rate_hz=1e6)
    warnings: list[str] = []
    player = MultiLivePlayer(viewer, scenario.dt, 0.0, warn=warnings.append)
    player(0, 0.0)
    assert viewer.draws == 1 and not player.lost
    viewer.server_process.kill()  # gone without a word: meshcat would wait forever
    viewer.server_process.wait(10)
    record = run.run(player)
    player.finish()
    assert not viewer.is_open and viewer.server_process is None
    assert len(warnings) == 1 and "stopped answering" in warnings[0], warnings
    assert record.runs["left"].steps == 20  # the whole 0.2 s run


def _connects(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=2.0):
            return True
    except OSError:
        return False


def test_cli_live_of_two_instruments_ends_by_itself_and_stops_its_server(tmp_path):
    env = {**os.environ, "PYTHONPATH": ""}
    cmd = [QPUCM, "run", "endonasal-2", "--live", "--speed", "0", "--json", "-"]
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    metrics = json.loads(out.stdout)  # stdout holds the JSON only (meshcat's print is hushed)
    assert set(metrics["instruments"]) == {"left", "right"}, list(metrics)
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("qpucm: live view")]
    assert len(lines) == 1, out.stderr
    found = URL_LINE.match(lines[0])
    assert found, lines[0]
    assert not _connects(int(found.group(1)))  # the server left with the run


def test_each_obstacle_is_drawn_at_the_time_of_the_step():
    """The vessel's wall pulses: its swollen shell shows at the steps whose time ``k * dt``
    puts the pulse past half its peak, and only at those."""
    ms = load_multi_scenario("anatomy-vessel", ["max_time_s=1"])
    run = MultiRun(ms, ms.coupling)
    viewer = MultiLiveViewer(ms, run)
    viewer.attach(FakeVis())
    (vessel,) = viewer.scene.obstacles
    assert vessel.shell_m > 0.0
    steps = range(0, 100, 3)
    shown = [viewer.frame(k).visible[f"obstacles/{vessel.node}/swollen"] for k in steps]
    expected = [float(vessel.obstacle.motion.offset(k * ms.dt)) >= 0.5 * vessel.shell_m
                for k in steps]  # fmt: skip
    assert shown == expected and True in shown and False in shown
