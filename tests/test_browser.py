"""The offline replay as a user meets it: written by ``qpucm run ... --html``, opened from disk
in headless Chromium with the network cut off, and judged by the colours of its pixels.

Needs Debian's ``chromium`` (``apt-get install chromium``); skipped, saying so, without it
(an error instead when ``QPUCM_REQUIRE_BROWSER=1``, as in CI).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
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
