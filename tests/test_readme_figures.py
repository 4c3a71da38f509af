"""README.md's Results figures and benchmarks/results/paper_vs_qpucm.md agree with the
committed results (compare's metrics.json and report.md, bench.json): issue 26 item 8."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from qpucm.report import readme_figures as rf
from qpucm.report.figures_data import BENCH_INSTRUMENTS_JSON, BENCH_JSON, COMPARE_DIR, repo_root
from qpucm.report.paper_vs import PAPER_VS

ROOT = repo_root()
FILES = (
    rf.README,
    PAPER_VS,
    BENCH_JSON,
    BENCH_INSTRUMENTS_JSON,
    COMPARE_DIR / "metrics.json",
    COMPARE_DIR / "report.md",
)


def _copy(tmp_path: Path) -> Path:
    for rel in FILES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / rel, tmp_path / rel)
    return tmp_path


def _block(text: str, name: str) -> tuple[int, int]:
    begin = text.index(f"<!-- figures:{name}:begin -->")
    return begin, text.index(f"<!-- figures:{name}:end -->", begin)


def test_readme_and_paper_table_match_the_committed_results(capsys):
    diffs = rf.check(ROOT)
    assert not diffs, (
        "README.md or paper_vs_qpucm.md disagree with the results; run "
        "`python -m qpucm.report.readme_figures`:\n" + "\n".join(diffs)
    )
    assert rf.main(["--check", "--root", str(ROOT)]) == 0


def test_an_altered_readme_figure_is_reported(tmp_path, capsys):
    root = _copy(tmp_path)
    readme = root / rf.README
    text = readme.read_text("utf-8")
    lo, hi = _block(text, "accuracy")
    m = re.search(r"(\d+) runs in", text[lo:hi])
    assert m, "the accuracy block names its run count"
    start, end = lo + m.start(1), lo + m.end(1)
    readme.write_text(text[:start] + str(int(m[1]) + 1) + text[end:], "utf-8")
    diffs = rf.check(root)
    assert len(diffs) == 1 and "README.md" in diffs[0]
    assert f"-**Accuracy** (`qpucm compare`, {int(m[1]) + 1} runs" in diffs[0]
    assert rf.main(["--check", "--root", str(root)]) == 1
    assert "README.md (from the results)" in capsys.readouterr().out
    assert rf.main(["--root", str(root)]) == 0  # rewrites the block
    assert readme.read_text("utf-8") == text
    assert rf.check(root) == []


def test_an_altered_speed_figure_and_paper_table_are_reported(tmp_path):
    root = _copy(tmp_path)
    readme = root / rf.README
    text = readme.read_text("utf-8")
    lo, hi = _block(text, "speed")
    m = re.search(r"\d+\.\d µs", text[lo:hi])
    assert m
    readme.write_text(text[: lo + m.start()] + "9" + text[lo + m.start() :], "utf-8")
    table = root / PAPER_VS
    table.write_text(table.read_text("utf-8").replace("| yes |", "| no |", 1), "utf-8")
    assert len(rf.check(root)) == 2


def test_text_outside_the_blocks_is_left_alone(tmp_path):
    root = _copy(tmp_path)
    readme = root / rf.README
    text = readme.read_text("utf-8").replace("## Results", "## Results\n\nAnother line.", 1)
    readme.write_text(text, "utf-8")
    assert rf.check(root) == []


def test_changed_results_change_the_expected_text(tmp_path):
    root = _copy(tmp_path)
    report = root / COMPARE_DIR / "report.md"
    text = report.read_text("utf-8")
    report.write_text(re.sub(r"runs in [\d.]+ s\.", "runs in 1234.5 s.", text, count=1), "utf-8")
    diffs = rf.check(root)
    assert len(diffs) == 1 and "+**Accuracy** (`qpucm compare`" in diffs[0]
    assert "runs in 1234.5 s" in diffs[0]


def test_a_missing_block_is_an_error(tmp_path):
    root = _copy(tmp_path)
    readme = root / rf.README
    readme.write_text(readme.read_text("utf-8").replace("<!-- figures:speed:end -->", ""))
    with pytest.raises(rf.FiguresError, match="figures:speed"):
        rf.check(root)
    assert rf.main(["--check", "--root", str(root)]) == 2


def test_formatting_rules():
    from qpucm.report.figures_data import sci, sig, span, trend, um, upto, us

    assert sci(1.16e-6) == "1.2e-6" and sci(0.0) == "0"
    assert sig(1.0285) == "1.03" and sig(4.1e-5, 2) == "4.1e-5"
    assert um(0.0013609) == "1.36" and us(22.42) == "22.4" and us(502.5) == "502"
    assert span([8113, 337], lambda x: f"{int(x):,}") == "337–8,113"
    assert span([3.0, 3.0], str) == "3.0"
    assert trend([3, 2, 1]) == "falls" and trend([1, 2, 3]) == "rises"
    assert trend([1, 3, 2]) == "changes"
    assert upto(0, "step", " past d_max") == "0 steps past d_max"
    assert upto(1, "step", " past d_max") == "up to 1 step past d_max"


def test_issue_27s_targets_come_from_their_own_bench_when_it_holds_them():
    from qpucm.report.readme_figures import _targets

    bench = [
        {"target": "a step with two instruments / one, endonasal-2: x", "met": False, "text": "9"},
        {"target": "cold start, compiled engine, wall (s)", "met": False, "text": "46"},
    ]
    own = [{"target": "a step with two instruments / one, endonasal-2: y", "met": False,
            "text": "3.8"}]  # fmt: skip
    got = _targets(bench, own)
    assert [t["text"] for t in got] == ["3.8", "46"]
    assert got[0]["source"] == "benchmarks/results/bench_instruments.json"
    assert "source" not in got[1]
    assert _targets(bench, []) == bench
