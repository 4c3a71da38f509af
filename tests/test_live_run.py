"""``qpucm run ... --live``: the pacing of a run played as it is computed, the options'
errors, the meshcat server on the loopback interface only, and a whole command (the page
itself is photographed in tests/test_browser.py)."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from qpucm.cli import main
from qpucm.exceptions import ConfigError
from qpucm.viz.live import LivePlayer, check_speed
from qpucm.viz.meshcat_server import start_server, stop_process

QPUCM = shutil.which("qpucm") or str(Path(sys.executable).with_name("qpucm"))
URL_LINE = re.compile(r"^qpucm: live view at http://127\.0\.0\.1:(\d+)/static/ \(Ctrl-C stops\)$")


class FakeTime:
    """A clock that only moves when the loop computes (``compute_s`` a step) or sleeps."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


class CountingViewer:
    def __init__(self) -> None:
        self.shown: list[np.ndarray] = []
        self.flushed = 0

    def update(self, q) -> None:
        self.shown.append(np.array(q))

    def flush(self) -> None:
        self.flushed += 1


def play(speed: float, steps: int, dt: float = 0.01, compute_s: float = 1e-4, stall_at=-1):
    """Wall time (s) a fake run of ``steps`` takes when played at ``speed``; the player."""
    t = FakeTime()
    drive = SimpleNamespace(q=np.zeros(3))
    player = LivePlayer(CountingViewer(), drive, dt, speed, clock=t.clock, sleep=t.sleep)
    start = t.now
    for k in range(steps):
        t.now += compute_s + (5.0 if k == stall_at else 0.0)
        drive.q = np.full(3, float(k))
        player(k + 1, (k + 1) / steps)
    return t.now - start, player, t


@pytest.mark.parametrize("speed", [1.0, 4.0, 0.5])
def test_a_fast_run_plays_at_its_speed(speed):
    wall, player, t = play(speed, 500)
    # sim time 500 * 10 ms; the clock starts at the first step
    assert wall == pytest.approx(499 * 0.01 / speed + 1e-4, abs=0.003)
    assert player.slept_s == pytest.approx(sum(t.sleeps))
    assert min(t.sleeps) >= 0.002  # no sleeps too short to pace


def test_speed_zero_never_waits_and_a_slow_run_is_not_held_back():
    wall, player, t = play(0.0, 300)
    assert t.sleeps == [] and wall == pytest.approx(300 * 1e-4)
    wall, _, t = play(1.0, 300, compute_s=0.02)  # slower than real time
    assert t.sleeps == [] and wall == pytest.approx(300 * 0.02)


def test_a_stall_is_not_followed_by_a_rush():
    """A 5 s stall (a compile, a swap; more than MAX_LAG_S) restarts the clock: the steps
    after it keep their real-time spacing instead of running unpaced until the lost time is
    made up."""
    wall, _, t = play(1.0, 400, stall_at=100)
    assert wall == pytest.approx(399 * 0.01 + 5.0 + 1e-4, abs=0.02)


def test_the_player_shows_each_pose_reached_and_chains_the_bar():
    calls = []
    viewer = CountingViewer()
    drive = SimpleNamespace(q=np.zeros(2))
    player = LivePlayer(viewer, drive, 0.01, 0.0, progress=lambda k, f: calls.append((k, f)))
    for k in range(3):
        drive.q = np.full(2, k + 1.0)
        player(k + 1, 0.1 * (k + 1))
    player.finish()
    assert calls == [(1, 0.1), (2, 0.2), (3, pytest.approx(0.3))]
    assert [float(q[0]) for q in viewer.shown] == [1.0, 2.0, 3.0, 3.0]
    assert viewer.flushed == 1


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, "fast", None])
def test_check_speed_refuses_what_is_not_a_speed(bad):
    with pytest.raises(ConfigError, match=r"^--speed: must be a finite number >= 0"):
        check_speed(bad, "--speed")
    with pytest.raises(ConfigError, match="dt"):
        LivePlayer(CountingViewer(), SimpleNamespace(q=np.zeros(1)), 0.0)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--live", "--speed", "-1"], "--speed: must be a finite number >= 0"),
        (["--live", "--speed", "nan"], "--speed: must be a finite number >= 0"),
        (["--live", "--speed", "fast"], "argument --speed: invalid float value"),
        (["--speed", "2"], "--speed: needs --live"),
        (["--live-hold", "3"], "--live-hold: needs --live"),
        (["--live", "--live-hold", "-1"], "--live-hold: must be a finite number of seconds"),
    ],
)
def test_bad_live_options_are_one_line_errors(extra, message, capsys):
    try:
        status = main(["run", "ucm-word-6.3", *extra])
    except SystemExit as stop:  # argparse's own errors (a value that is no number)
        status = stop.code
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("qpucm: error: ") and message in err, err


def _outside_address() -> str | None:
    """An address of this machine that is not loopback (a UDP connect sends nothing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 9))
            addr = s.getsockname()[0]
        except OSError:
            return None
    return None if addr.startswith("127.") else addr


def _connects(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=2.0):
            return True
    except OSError:
        return False


def test_the_viewer_server_listens_on_loopback_only():
    proc, zmq_url, web_url = start_server()
    try:
        web_port = int(web_url.rsplit(":", 1)[1].split("/")[0])
        zmq_port = int(zmq_url.rsplit(":", 1)[1])
        assert zmq_url.startswith("tcp://127.0.0.1:") and web_url.startswith("http://127.0.0.1:")
        assert _connects("127.0.0.1", web_port) and _connects("127.0.0.1", zmq_port)
        outside = _outside_address()
        if outside is None:
            pytest.skip("this machine has no address but loopback")
        assert not _connects(outside, web_port), f"the web port answers on {outside}"
        assert not _connects(outside, zmq_port), f"the ZeroMQ port answers on {outside}"
    finally:
        stop_process(proc)
    assert proc.returncode is not None and not _connects("127.0.0.1", web_port)


def test_cli_live_with_json_to_stdout_ends_by_itself_and_stops_its_server(tmp_path):
    env = {**os.environ, "PYTHONPATH": ""}
    cmd = [QPUCM, "run", "ucm-word-6.3", "--live", "--speed", "0", "--json", "-",
           "--set", "max_time_s=1.5"]  # fmt: skip
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 1, out.stderr[-2000:]  # the time limit: stopped short
    metrics = json.loads(out.stdout)  # stdout holds the JSON only (meshcat's print is hushed)
    assert metrics["steps"] == 150
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("qpucm: live view")]
    assert len(lines) == 1, out.stderr
    found = URL_LINE.match(lines[0])
    assert found, lines[0]
    assert not _connects("127.0.0.1", int(found.group(1)))  # the server left with the run


def test_a_server_that_stops_answering_loses_the_view_not_the_run(monkeypatch):
    from qpucm.scenarios.model import load_scenario
    from qpucm.scenarios.runner import prepare
    from qpucm.viz import live

    monkeypatch.setattr(live, "REPLY_TIMEOUT_S", 0.5)
    sc = load_scenario("ucm-word-6.3")
    _, drive = prepare(sc)
    viewer = live.LiveViewer(sc, open=True, robot=drive.robot, max_rate_hz=1e6)
    warnings: list[str] = []
    player = LivePlayer(viewer, drive, sc.dt, 0.0, warn=warnings.append)
    player(1, 0.0)
    assert viewer.draws == 1 and not player.lost
    viewer.server_process.kill()  # gone without a word: meshcat would wait forever
    viewer.server_process.wait(10)
    for k in range(2, 6):
        player(k, 0.0)
    player.finish()
    assert not viewer.is_open and viewer.server_process is None
    assert len(warnings) == 1 and "stopped answering" in warnings[0], warnings
