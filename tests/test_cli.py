"""The command line as a user meets it: the installed console script, one-line errors."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qpucm.cli import main

QPUCM = shutil.which("qpucm") or str(Path(sys.executable).with_name("qpucm"))


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": ""}
    return subprocess.run([QPUCM, *args], cwd=cwd, capture_output=True, text=True, env=env)


def test_installed_script_runs_from_another_directory(tmp_path):
    out = _cli("scenarios", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "rcm-helix-6.2" in out.stdout and "ucm-word-6.3" in out.stdout


def test_run_json_to_stdout_has_the_stable_keys(tmp_path):
    out = _cli("run", "outside-6.1", "--set", "gains.lambda=10", "--json", "-", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout)
    assert set(m) >= {"scenario", "controller", "solver", "completed", "reason", "steps",
                      "dt_s", "inside", "step_time_us"}  # fmt: skip
    assert set(m["inside"]) == {"rcm_angle_deg", "lateral_mm", "pf_error_mm", "ucm_violations",
                                "joint_limit_violations", "path_skipped_mm"}  # fmt: skip
    assert set(m["breaches"]) == {"total", "by_constraint", "first"}
    assert set(m["step_time_us"]) == {"median", "p99"}
    assert m["completed"] is True and m["controller"] == "paper" and m["solver"] is None


BAD_INPUT = [
    (["run", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
    (["run", "ucm-word-6.3", "--set", "bogus=1"], "bogus: unknown key"),
    (
        ["run", "ucm-word-6.3", "--set", "tool.radius_mm=-1"],
        "tool.radius_mm: must be >= 1",
    ),
    (["run", "ucm-word-6.3", "--set", "incision.d_min_mm=3"], "incision.d_min_mm"),
    (["run", "ucm-word-6.3", "--set", "path.type=line", "--set", "path.length_mm=0"], "path"),
    (
        [
            "run",
            "ucm-word-6.3",
            "--set",
            "tool.shaft_length_mm=1",
            "--set",
            "tool.arc_angle_deg=10",
        ],
        "tool: too short",
    ),  # fmt: skip
    (["run", "ucm-word-6.3", "--controller", "magic"], "unknown controller 'magic'"),
    (["run", "ucm-word-6.3", "--set", "novalue"], "expected key=value"),
    (["frobnicate"], "invalid choice"),
]


@pytest.mark.parametrize("argv,message", BAD_INPUT)
def test_bad_input_prints_one_line_and_exits_non_zero(capsys, argv, message):
    with pytest.raises(SystemExit) if argv == ["frobnicate"] else _no_raise() as _:
        code = main(argv)
        assert code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("qpucm: error:") and message in err
    assert "Traceback" not in err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_run_writes_json_file_and_record(tmp_path):
    js, rec = tmp_path / "m.json", tmp_path / "run.npz"
    code = main(["run", "outside-6.1", "--set", "gains.lambda=10", "--quiet",
                 "--json", str(js), "--save", str(rec)])  # fmt: skip
    assert code == 0
    assert json.loads(js.read_text())["completed"] is True
    from qpucm.simulation import RunRecord

    back = RunRecord.load(rec)
    assert back.completed and back.steps > 10 and back.q.shape[1] == 12
    assert list(tmp_path.glob(".*tmp")) == []  # nothing half-written left behind


def test_run_writes_plots(tmp_path):
    code = main(["run", "rcm-helix-6.2", "--quiet", "--set", "max_time_s=3",
                 "--plot", str(tmp_path)])  # fmt: skip
    assert code == 1  # stopped by the time limit: a non-zero status says so
    for name in ("errors.png", "trajectory.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


# -- outputs are checked before the run (issue 10, item 8) --------------------------------

OUTPUTS = [
    ("--plot at a file", {"--plot": "F"}, "--plot: "),
    ("--json in a missing folder", {"--json": "no/m.json"}, "--json: "),
    ("--save in a missing folder", {"--save": "no/r.npz"}, "--save: "),
    ("--html at a folder", {"--html": "."}, "--html: "),
    ("--plot with a missing parent", {"--plot": "no/plots"}, "--plot: "),
    ("two outputs, one file", {"--json": "a", "--save": "a"}, "writes the same file"),
]


@pytest.mark.parametrize("what,outputs,message", OUTPUTS, ids=[o[0] for o in OUTPUTS])
def test_unwritable_outputs_are_refused_before_the_run(capsys, tmp_path, what, outputs, message):
    (tmp_path / "F").write_text("a file, not a folder")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    flags = {"--json": "out.json", "--save": "r.npz", **outputs}
    argv = [x for flag, name in flags.items() for x in (flag, str(tmp_path / name))]
    # a run of 120 s of simulated time would take seconds: the refusal must come first
    code = main(["run", "ucm-word-6.3", "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written or created


def test_plot_creates_only_the_named_folder(tmp_path):
    plots = tmp_path / "plots"
    code = main(["run", "rcm-helix-6.2", "--quiet", "--set", "max_time_s=3",
                 "--plot", str(plots)])  # fmt: skip
    assert code == 1
    assert sorted(p.name for p in plots.iterdir()) == ["errors.png", "trajectory.png"]


def test_check_validates_without_running(tmp_path, capsys):
    js = tmp_path / "m.json"
    assert main(["run", "ucm-word-6.3", "--check", "--json", str(js)]) == 0
    assert "valid" in capsys.readouterr().out and not js.exists()


def test_help_is_plain_text_and_names_every_command(capsys):
    """Issue 26 item 10: no reStructuredText markup, and the description names each
    subcommand (serve included)."""
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":class:" not in out
    description = out.split("positional arguments")[0]
    for command in ("scenarios", "run", "compare", "bench", "sweep", "serve"):
        assert f"{command} (" in " ".join(description.split()), command
