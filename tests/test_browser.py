"""The offline replay as a user meets it: written by ``qpucm run ... --html``, opened from disk
in headless Chromium with the network cut off, and judged by the colours of its pixels; and
the live view of ``qpucm run ... --live``, photographed twice while the run goes on.

Needs Debian's ``chromium`` (``apt-get install chromium``); skipped, saying so, without it
(an error instead when ``QPUCM_REQUIRE_BROWSER=1``, as in CI).
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from qpucm.viz.replay import find_browser, screenshot
from qpucm.viz.scene import Style

CHROMIUM = find_browser()
if CHROMIUM is None and os.environ.get("QPUCM_REQUIRE_BROWSER") == "1":  # CI: never skip
    raise RuntimeError("QPUCM_REQUIRE_BROWSER=1 but no Chromium: apt-get install chromium")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not installed (apt-get install chromium)"
)
QPUCM = shutil.which("qpucm") or str(Path(sys.executable).with_name("qpucm"))
WIDTH, HEIGHT = 900, 640


def shot(html: Path, fragment: str, out: Path) -> np.ndarray:
    """Render ``html#fragment`` offline (see ``qpucm.viz.replay.screenshot``); RGB (H, W, 3)."""
    from PIL import Image

    screenshot(html, out, fragment, (WIDTH, HEIGHT), browser=CHROMIUM)
    return np.asarray(Image.open(out).convert("RGB"))


def hue_mask(img: np.ndarray, colour: int, hue_tol_deg: float = 14.0, s_min: float = 0.35):
    """Pixels (H, W) bool whose hue is within ``hue_tol_deg`` of ``colour``'s, and saturated.

    Hue survives Lambert shading and blending with the white background, so a shaded or
    semi-transparent object keeps being found; grey pixels (trace, robot, text) never match.
    """
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(img.astype(float) / 255.0)
    ref = rgb_to_hsv(np.array([[(colour >> 16) & 255, (colour >> 8) & 255, colour & 255]]) / 255.0)
    dh = np.abs(hsv[..., 0] - ref[0, 0])
    dh = np.minimum(dh, 1.0 - dh) * 360.0
    return (dh < hue_tol_deg) & (hsv[..., 1] > s_min) & (hsv[..., 2] > 0.25)


def dark_mask(img: np.ndarray) -> np.ndarray:
    """Near-black, unsaturated pixels (the tip's trace)."""
    hi = img.max(axis=2).astype(int)
    lo = img.min(axis=2).astype(int)
    return (hi < 80) & (hi - lo < 25)


def judge(img: np.ndarray, style: Style) -> dict[str, int]:
    """Pixel counts of the scene's objects, by colour."""
    return {
        "tool": int(hue_mask(img, style.tool).sum()),
        "wall": int(hue_mask(img, style.wall).sum()),
        "path": int(hue_mask(img, style.path).sum()),
        "trace": int(dark_mask(img).sum()),
        "background": int((img.min(axis=2) > 245).sum()),
    }


@pytest.fixture(scope="module")
def cli_html(tmp_path_factory) -> Path:
    """The replay written by the README's command line, as a user runs it."""
    folder = tmp_path_factory.mktemp("browser")
    env = {**os.environ, "PYTHONPATH": ""}
    cmd = [QPUCM, "run", "ucm-word-6.3", "--controller", "qp", "--html", "x.html"]
    out = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return folder / "x.html"


def test_cli_replay_renders_offline_with_its_objects(cli_html, tmp_path):
    img = shot(cli_html, "t=14&clean", tmp_path / "mid.png")
    assert img.shape[:2] == (HEIGHT, WIDTH)
    n = img.shape[0] * img.shape[1]
    counts = judge(img, Style())
    # Not blank: a white page with a scene, and the scene's objects in their colours.
    assert img.std() > 20, "the screenshot is uniform: WebGL drew nothing"
    assert 0.3 * n < counts["background"] < 0.97 * n, counts
    assert counts["wall"] > 0.03 * n, counts
    assert counts["tool"] > 0.005 * n, counts
    assert counts["path"] > 0.0008 * n, counts
    assert counts["trace"] > 0.0008 * n, counts
    # Where they are: the path and the trace (inside the body, under the wall) lie below the
    # wall's centre in the picture; the tool spans the wall.
    rows = np.arange(img.shape[0])[:, None] * np.ones(img.shape[1])
    wall_y = rows[hue_mask(img, Style().wall)].mean()
    assert rows[hue_mask(img, Style().path)].mean() > wall_y
    assert rows[dark_mask(img)].mean() > wall_y
    tool_rows = rows[hue_mask(img, Style().tool)]
    assert tool_rows.min() < wall_y < tool_rows.max()


def test_replay_at_the_end_shows_the_whole_trace(cli_html, tmp_path):
    mid = judge(shot(cli_html, "t=6&clean", tmp_path / "early.png"), Style())
    end = judge(shot(cli_html, "end&clean", tmp_path / "end.png"), Style())
    # The trace grows as the run goes on, and covers the path it has followed.
    assert end["trace"] > 1.5 * mid["trace"], (mid, end)
    assert end["path"] < mid["path"], (mid, end)


def test_the_judge_notices_a_missing_object(tmp_path):
    """The same scene with a grey tool: the blue pixels are gone, the rest stays."""
    from qpucm.scenarios.model import load_scenario
    from qpucm.scenarios.runner import run_scenario
    from qpucm.viz.replay import write_replay_html

    sc = load_scenario("ucm-word-6.3", ["max_time_s=3"])
    record = run_scenario(sc, "qp")
    grey = Style(tool=0x9AA0A8)
    html = write_replay_html(record, sc, tmp_path / "grey.html", style=grey)
    counts = judge(shot(html, "end&clean", tmp_path / "grey.png"), Style())
    assert counts["tool"] < 50, counts
    assert counts["wall"] > 0.03 * WIDTH * HEIGHT, counts


# --------------------------------------------------------------------------------------------
# qpucm run --live: the meshcat viewer, watched while the run goes on

LIVE_RUN_S = 28.0  # sim time of the scenario's whole run (2,793 steps of 10 ms), s
#: Half real time: a software-rendered (SwiftShader) page on a shared 2-core machine can
#: take 10-20 s to load and a few s a shot; the run must outlast both shots.
LIVE_SPEED = 0.5
LIVE_SIZE = (640, 456)  # (width, height), px: fewer pixels for SwiftShader to draw
URL_RE = re.compile(r"qpucm: live view at (http://127\.0\.0\.1:\d+/static/) \(Ctrl-C stops\)")


class StreamReader:
    """Everything a child writes on one pipe, gathered by a thread (a progress bar writes
    carriage returns, not lines)."""

    def __init__(self, pipe) -> None:
        self.text = ""
        self._pipe = pipe
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while chunk := os.read(self._pipe.fileno(), 4096):
            self.text += chunk.decode("utf-8", "replace")

    def wait_for(self, pattern: re.Pattern, proc: subprocess.Popen, timeout_s: float):
        """The first match of ``pattern`` once written; fails if the child exits first."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            found = pattern.search(self.text)
            if found:
                return found
            if proc.poll() is not None:
                break
            time.sleep(0.1)
        pytest.fail(f"no {pattern.pattern!r} on stderr; it says: {self.text[-1500:]!r}")


class DevToolsPage:
    """One headless Chromium tab driven over the DevTools protocol (its WebSocket, on
    127.0.0.1), so that one page can be photographed several times while a live viewer
    updates it: ``--screenshot`` photographs once, and its ``--timeout`` stops the page's
    WebSocket before the scene arrives. No traffic leaves 127.0.0.1: every host name
    resolves nowhere and everything but the loopback goes to a closed proxy port."""

    def __init__(self, folder: Path, size: tuple[int, int], timeout_s: float = 60.0) -> None:
        self.size, self.timeout_s = size, timeout_s
        self.loop = asyncio.new_event_loop()
        profile = folder / "profile"
        cmd = [
            CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--disable-extensions", f"--user-data-dir={profile}",
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
            "--proxy-server=127.0.0.1:9",
            "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--hide-scrollbars", f"--window-size={size[0]},{size[1]}",
            "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
            "--remote-allow-origins=http://127.0.0.1", "about:blank",
        ]  # fmt: skip
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self._ids = 0
        try:
            self.ws = self._run(self._connect(profile / "DevToolsActivePort"))
        except BaseException:
            self.close()
            raise

    def _run(self, coro):
        return self.loop.run_until_complete(asyncio.wait_for(coro, self.timeout_s))

    async def _connect(self, port_file: Path):
        from tornado.httpclient import AsyncHTTPClient
        from tornado.websocket import websocket_connect

        while not port_file.is_file() or len(port_file.read_text().split()) < 2:
            assert self.proc.poll() is None, "chromium exited"
            await asyncio.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        listing = await AsyncHTTPClient().fetch(f"http://127.0.0.1:{port}/json/list")
        page = next(t for t in json.loads(listing.body) if t["type"] == "page")
        assert page["webSocketDebuggerUrl"].startswith(f"ws://127.0.0.1:{port}/")
        return await websocket_connect(page["webSocketDebuggerUrl"], max_message_size=1 << 28)

    async def _call(self, method: str, wait_event: str = "", **params):
        """The result of ``method``; with ``wait_event``, once that event has come too."""
        self._ids += 1
        await self.ws.write_message(
            json.dumps({"id": self._ids, "method": method, "params": params})
        )
        result, seen = None, not wait_event
        while result is None or not seen:
            reply = await self.ws.read_message()
            assert reply is not None, f"the DevTools connection closed during {method}"
            msg = json.loads(reply)
            seen = seen or msg.get("method") == wait_event
            if msg.get("id") == self._ids:
                assert "error" not in msg, msg
                result = msg["result"]
        return result

    def call(self, method: str, wait_event: str = "", **params) -> dict:
        return self._run(self._call(method, wait_event, **params))

    def open(self, url: str) -> None:
        """Load ``url`` (back once its load event has fired)."""
        w, h = self.size
        self.call("Emulation.setDeviceMetricsOverride", width=w, height=h,
                  deviceScaleFactor=1, mobile=False)  # fmt: skip
        self.call("Page.enable")
        self.call("Page.navigate", "Page.loadEventFired", url=url)

    def shot(self, out: Path) -> np.ndarray:
        """The page as it is now, RGB (H, W, 3), also written to ``out``."""
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        out.write_bytes(data)
        return np.asarray(Image.open(out).convert("RGB"))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.loop.close()


def scene_shown(img: np.ndarray, style: Style) -> bool:
    """The qpucm scene (a white page with the wall and the tool), not meshcat's empty grid."""
    n = img.shape[0] * img.shape[1]
    counts = judge(img, style)
    return counts["background"] > 0.3 * n and counts["wall"] > 0.02 * n and counts["tool"] > 0


def latest_step(text: str) -> int:
    """The last step the progress bar has shown (0 before the first)."""
    steps = re.findall(r"step (\d+)", text)
    return int(steps[-1]) if steps else 0


def test_cli_live_view_renders_while_the_run_goes_on(tmp_path):
    env = {**os.environ, "PYTHONPATH": ""}
    cmd = [QPUCM, "run", "ucm-word-6.3", "--live", "--speed", f"{LIVE_SPEED:g}"]
    run = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    err, out = StreamReader(run.stderr), StreamReader(run.stdout)
    page = None
    try:
        page = DevToolsPage(tmp_path, LIVE_SIZE)  # starts while the command starts
        url = err.wait_for(URL_RE, run, 120.0).group(1)  # printed before the run starts
        page.open(url)
        deadline = time.monotonic() + 60.0
        while True:  # meshcat's script runs, connects, and the server sends the scene
            alive_1, step_1 = run.poll() is None, latest_step(err.text)
            first = page.shot(tmp_path / "live-1.png")
            if scene_shown(first, Style()) or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        time.sleep(2.0)
        alive_2, step_2 = run.poll() is None, latest_step(err.text)
        second = page.shot(tmp_path / "live-2.png")
    finally:
        if page is not None:
            page.close()
    # Rendered: the scene in its colours, not a blank page nor meshcat's empty grid.
    assert first.shape[:2] == (LIVE_SIZE[1], LIVE_SIZE[0])
    assert first.std() > 20 and second.std() > 20, "a uniform screenshot: WebGL drew nothing"
    assert scene_shown(first, Style()), judge(first, Style())
    assert scene_shown(second, Style()), judge(second, Style())
    # Live: both shots were asked for while the run went on, and the picture changed between
    # them (the tool moved, its trace grew) as the run advanced.
    assert alive_1 and alive_2, "the run ended before the shots: slow it down (LIVE_SPEED)"
    assert step_2 > step_1 + 50, (step_1, step_2)
    moved = np.abs(first.astype(int) - second.astype(int)).max(axis=2) > 40
    tool_1, tool_2 = hue_mask(first, Style().tool), hue_mask(second, Style().tool)
    print(f"steps {step_1} -> {step_2}; changed px {int(moved.sum())}; tool px "
          f"{int(tool_1.sum())} -> {int(tool_2.sum())}, xor {int((tool_1 ^ tool_2).sum())}; "
          f"{judge(first, Style())} -> {judge(second, Style())}")  # fmt: skip
    assert moved.sum() > 100, int(moved.sum())
    assert (tool_1 ^ tool_2).sum() > 30, int((tool_1 ^ tool_2).sum())
    # It ends by itself when the run does (completed: exit status 0), with its summary.
    assert run.wait(LIVE_RUN_S / LIVE_SPEED + 120.0) == 0, err.text[-1500:]
    assert len(URL_RE.findall(err.text)) == 1
    assert "scenario ucm-word-6.3" in out.text and "| completed" in out.text, out.text
