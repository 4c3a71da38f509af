"""``qpucm bench --loop`` runs (its figures are the bench's, never asserted here): a short
loop through a served robot reports every figure, and the CLI writes them."""

from __future__ import annotations

import json
import math

from qpucm.cli import main
from qpucm.link.loop_bench import render_loop, run_loop


def test_a_short_loop_reports_every_figure():
    loop = run_loop(duration_s=0.3, warmup_s=0.1)
    assert loop["periods"] > 0 and loop["ended"]
    for key in ("period_error_us", "step_us", "roundtrip_us"):
        assert set(loop[key]) == {"p50", "p99", "max"}
        assert all(math.isfinite(v) and v >= 0 for v in loop[key].values()), loop[key]
    assert loop["missed"] >= 0 and 0 < loop["step_share"]["p50"]
    assert loop["gc"]["collections"] >= 0
    md = render_loop(loop, "test machine")
    assert "period error (us)" in md and "Targets (issue 28)" in md


def test_the_cli_writes_the_loop_under_loop(tmp_path, capsys):
    out = tmp_path / "loop.json"
    assert main(["bench", "--loop", "--loop-s", "0.2", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["loop"]["period_s"] == 0.001 and "machine" in data
    assert "qpucm bench --loop" in capsys.readouterr().out
    assert main(["bench", "--loop", "--loop-s", "0"]) == 2
    assert "--loop-s" in capsys.readouterr().err
