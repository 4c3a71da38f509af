"""Issue 24 items 3 and 4: every read is bounded, every input unambiguous, every outside start
above the skin.

* a file that is read (scenario, sweep spec, CSV path) must be a regular file once symbolic
  links are followed, checked on the opened descriptor; a FIFO, a device or a folder is
  refused in one line, and so is a file above its size bound, before it is read;
* a run's length (``max_time_s / Te_s`` steps) and a sweep's number of runs are bounded when
  they are read, so ``run --check`` and ``sweep --list`` refuse them too;
* a key given twice, and the YAML 1.1-only scalars (``010``, ``1:30``, ``yes``), are refused;
* no library warning reaches the terminal (a CSV holding ``1e308``: one line);
* a built-in name resolves only to a built-in (``../`` is a file name or nothing);
* an outside start with the tip under the skin is refused at load.

Device nodes, FIFOs and symbolic links are made in ``tmp_path`` (never ``/dev``): CI runs as
root, which may ``mknod`` a zero device there.
"""

from __future__ import annotations

import dataclasses
import os
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from qpucm.cli import main
from qpucm.exceptions import ConfigError, UnknownNameError
from qpucm.inputs import read_bounded
from qpucm.scenarios import load_scenario, load_spec
from qpucm.scenarios.model import MAX_STEPS, builtin_dir, check_steps, parse_scenario
from qpucm.scenarios.paths_spec import builtin_path_spec
from qpucm.scenarios.yaml_input import MAX_FILE_BYTES, parse_yaml
from qpucm.sweep.spec import MAX_RUNS, load_sweep_spec, specs_dir

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
needs_root = pytest.mark.skipif(not ROOT, reason="mknod needs root")

SCENARIO = """\
name: bounded
tool: {type: straight, length_mm: 50, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: rcm}
"""


def csv_scenario(file: object) -> str:
    return SCENARIO + f"path: {{type: csv, file: {file}}}\n"


SPEC = """\
name: bounded
scenario: outside-6.1
axes:
  gains.lambda: [0.5, 1.0]
"""


def _cli(capsys, argv: list[str]) -> str:
    """Run the CLI in-process; assert exit 2 and ONE line on stderr; return it."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.startswith("qpucm: error:"), err
    assert "Traceback" not in err
    return err


def _write(path: Path, text: str) -> str:
    path.write_text(text, encoding="utf-8")
    return str(path)


def _zero_device(path: Path, minor: int = 5) -> Path:
    """A character device (1, 5): a zero device; (1, 9): urandom."""
    os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, minor))
    return path


def _subprocess(argv: list[str], cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    code = "import sys; from qpucm.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,  # a hang fails the test instead of blocking the suite
    )


# -- regular files only, checked on the opened file --------------------------------------------


def test_a_fifo_as_the_csv_is_refused_at_once(tmp_path):
    os.mkfifo(tmp_path / "path.csv")  # no writer: a blocking open would wait forever
    scen = _write(tmp_path / "s.yaml", csv_scenario("path.csv"))
    t0 = time.monotonic()
    res = _subprocess(["run", scen, "--check"], tmp_path, timeout=60)
    assert time.monotonic() - t0 < 60
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1, res.stderr
    assert "qpucm: error: path.file: '" in res.stderr  # the file as resolved (full path)
    assert "path.csv' is a FIFO" in res.stderr
    assert "regular file" in res.stderr


def test_read_bounded_does_not_block_on_a_fifo(tmp_path):
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="is a FIFO"):
        read_bounded(fifo, 100, "x.file")
    assert time.monotonic() - t0 < 5


@needs_root
@pytest.mark.parametrize("minor", [5, 9], ids=["zero", "urandom"])
def test_a_device_as_the_csv_is_refused_without_reading_it(capsys, tmp_path, minor):
    dev = _zero_device(tmp_path / "dev.csv", minor)
    scen = _write(tmp_path / "s.yaml", csv_scenario(dev))
    err = _cli(capsys, ["run", scen, "--check"])
    assert "path.file:" in err and "is a character device; a regular file is required" in err


@needs_root
def test_a_device_as_the_scenario_or_the_spec_is_refused(capsys, short_tmp):
    dev = str(_zero_device(short_tmp / "zero.yaml"))
    assert "zero.yaml: the file is a character device" in _cli(capsys, ["run", dev, "--check"])
    assert "is a character device" in _cli(capsys, ["sweep", dev, "--list"])


@needs_root
def test_a_symlink_to_a_device_is_refused_and_to_a_file_accepted(capsys, tmp_path):
    (tmp_path / "link.csv").symlink_to(_zero_device(tmp_path / "zero"))
    scen = _write(tmp_path / "s.yaml", csv_scenario("link.csv"))
    assert "is a character device" in _cli(capsys, ["run", scen, "--check"])
    (tmp_path / "real.csv").write_text("0,0,0\n0,0,-5\n", encoding="utf-8")
    (tmp_path / "link.csv").unlink()
    (tmp_path / "link.csv").symlink_to(tmp_path / "real.csv")
    sc = load_scenario(scen)
    assert sc.path is not None and sc.path.length == pytest.approx(5e-3)


def test_a_folder_fifo_or_broken_link_as_the_scenario_is_refused(capsys, tmp_path):
    (tmp_path / "dir.yaml").mkdir()
    assert "is a folder" in _cli(capsys, ["run", str(tmp_path / "dir.yaml"), "--check"])
    os.mkfifo(tmp_path / "fifo.yaml")
    assert "is a FIFO" in _cli(capsys, ["sweep", str(tmp_path / "fifo.yaml"), "--list"])
    (tmp_path / "broken.yaml").symlink_to(tmp_path / "nowhere.yaml")
    assert "cannot read" in _cli(capsys, ["run", str(tmp_path / "broken.yaml"), "--check"])
    (tmp_path / "loop.yaml").symlink_to(tmp_path / "loop.yaml")
    assert "cannot read" in _cli(capsys, ["run", str(tmp_path / "loop.yaml"), "--check"])


@pytest.mark.parametrize("what", ["scenario", "spec", "csv"])
def test_a_huge_file_is_refused_by_its_size_before_it_is_read(capsys, tmp_path, what):
    big = tmp_path / "big"
    with open(big, "wb") as f:
        f.truncate(8 * 1024**3)  # sparse: 8 GiB declared, nothing on disk
    t0 = time.monotonic()
    if what == "csv":
        scen = _write(tmp_path / "s.yaml", csv_scenario("big"))
        err = _cli(capsys, ["run", scen, "--check"])
        assert "path.file: '" in err
        assert "big' is larger than 512 KiB (8589934592 bytes)" in err
    else:
        argv = ["run", str(big), "--check"] if what == "scenario" else ["sweep", str(big), "--list"]
        err = _cli(capsys, argv)
        assert "the file is larger than 256 KiB (8589934592 bytes)" in err
    assert time.monotonic() - t0 < 10


def test_read_bounded_refuses_one_byte_over_and_accepts_the_bound(tmp_path):
    f = tmp_path / "f"
    f.write_bytes(b"x" * 101)
    with pytest.raises(ConfigError, match=r"^path.file: .* is larger than 100 bytes \(101 bytes\)"):
        read_bounded(f, 100, "path.file")
    assert read_bounded(f, 101) == b"x" * 101
    with pytest.raises(ConfigError, match="cannot read"):
        read_bounded(tmp_path / "missing", 100)


def test_a_scenario_at_the_size_bound_is_read(tmp_path):
    text = SCENARIO + "#" * (MAX_FILE_BYTES - len(SCENARIO) - 1) + "\n"
    assert len(text.encode()) == MAX_FILE_BYTES
    assert load_scenario(_write(tmp_path / "s.yaml", text)).name == "bounded"
    with pytest.raises(ConfigError, match="larger than 256 KiB"):
        load_scenario(_write(tmp_path / "s.yaml", text + "#"))


# -- run length and sweep size, bounded when read --------------------------------------------


def test_the_step_count_is_bounded_under_check(capsys, tmp_path):
    scen = _write(tmp_path / "s.yaml", SCENARIO + "Te_s: 1e-9\nmax_time_s: 0.01\n")
    err = _cli(capsys, ["run", scen, "--check"])
    assert "max_time_s: 0.01 s at Te_s = 1e-09 s is 10,000,000 steps" in err
    assert f"at most {MAX_STEPS:,} steps" in err and "at most 0.001 s" in err
    err = _cli(capsys, ["run", "outside-6.1", "--set", "Te_s=1e-320", "--check"])
    assert "is too many steps" in err


def test_the_step_bound_is_inclusive():
    assert check_steps(MAX_STEPS * 0.01, 0.01) == MAX_STEPS
    assert check_steps(120.0, 0.01) == 12_000
    with pytest.raises(ConfigError, match="1,000,001 steps"):
        check_steps((MAX_STEPS + 1) * 0.01, 0.01)


def test_sweep_samples_are_bounded_under_list(capsys, tmp_path):
    spec = SPEC.replace("[0.5, 1.0]", "{uniform: [0.1, 1]}")
    spec += "combine: random\nsamples: 100000000\n"
    t0 = time.monotonic()
    err = _cli(capsys, ["sweep", _write(tmp_path / "s.yaml", spec), "--list"])
    assert f"samples: must be <= {MAX_RUNS}" in err and "got 100000000" in err
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize(
    "axes,message",
    [
        ("  seed: {range: [0, 1000]}\n  gains.lambda: {range: [1, 1000]}\n", "999,000 runs"),
        ("  seed: {range: [0, 100000000000000000000000]}\n", "must give 1 to 100,000 values"),
        ("  seed: {range: [0, 10, 0]}\n", "step must not be 0"),
    ],
    ids=["grid", "huge range", "zero step"],
)
def test_sweep_grids_and_ranges_are_bounded_when_read(tmp_path, axes, message):
    spec = "name: b\nscenario: outside-6.1\naxes:\n" + axes
    with pytest.raises(ConfigError, match=message):
        load_sweep_spec(_write(tmp_path / "s.yaml", spec))


def test_a_sweep_of_a_large_scenario_is_bounded_by_its_resolved_size(capsys, tmp_path):
    points = ", ".join(f"[0, 0, {-0.01 * (k + 1):.2f}]" for k in range(2000))
    _write(
        tmp_path / "long.yaml",
        SCENARIO + f"path: {{type: polyline, points_mm: [[0, 0, 0], {points}]}}\n",
    )
    spec = "name: b\nscenario: long.yaml\naxes:\n  seed: {range: [0, 2000]}\n"
    t0 = time.monotonic()
    err = _cli(capsys, ["sweep", _write(tmp_path / "s.yaml", spec), "--list"])
    assert "axes: 2,000 runs of a scenario of" in err and "at most 10,000,000" in err
    assert time.monotonic() - t0 < 30
    few = spec.replace("2000]", "10]")
    assert main(["sweep", _write(tmp_path / "few.yaml", few), "--list"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 10


# -- duplicate keys ----------------------------------------------------------------------------


def test_a_duplicate_key_in_a_scenario_names_the_key_and_both_lines(capsys, tmp_path):
    text = SCENARIO.replace("mode: rcm}", "mode: ucm, d_max_mm: 1.25, d_cri_mm: 1.0}")
    text += "seed: 1\nincision: {mode: ucm, d_max_mm: 1.45, d_cri_mm: 1.0}\n"
    err = _cli(capsys, ["run", _write(tmp_path / "s.yaml", text), "--check"])
    assert "key 'incision' is given twice (lines 3 and 5)" in err
    nested = SCENARIO.replace(
        "incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: rcm}",
        "incision:\n  mode: ucm\n  d_max_mm: 1.25\n  d_cri_mm: 1.0\n  d_max_mm: 1.45",
    )
    err = _cli(capsys, ["run", _write(tmp_path / "n.yaml", nested), "--check"])
    assert "key 'd_max_mm' is given twice (lines 5 and 7)" in err


def test_a_duplicate_key_in_set_is_refused(capsys):
    err = _cli(capsys, ["run", "outside-6.1", "--set", "gains={lambda: 1, lambda: 2}", "--check"])
    assert "--set gains: key 'lambda' is given twice (line 1, columns 2 and 13)" in err
    nested = "incision={centre_mm: [0, 0, 0],\n mode: rcm,\n mode: ucm}"
    err = _cli(capsys, ["run", "outside-6.1", "--set", nested, "--check"])
    assert "--set incision: key 'mode' is given twice (lines 2 and 3)" in err
    # a repeated --set flag is an override of an override (the last wins), not a duplicate
    sc = load_scenario("outside-6.1", ["seed=1", "seed=2"])
    assert sc.seed == 2


def test_a_duplicate_key_in_a_sweep_spec_is_refused(capsys, tmp_path):
    spec = SPEC + "combine: grid\ncombine: zip\n"
    err = _cli(capsys, ["sweep", _write(tmp_path / "s.yaml", spec), "--list"])
    assert "key 'combine' is given twice (lines 5 and 6)" in err
    spec = SPEC + "  gains.lambda: [2.0]\n"
    err = _cli(capsys, ["sweep", _write(tmp_path / "t.yaml", spec), "--list"])
    assert "key 'gains.lambda' is given twice (lines 4 and 5)" in err


def test_merge_keys_may_still_be_overridden():
    assert parse_yaml("a: &a {k: 1, j: 2}\nb: {<<: *a, k: 3}\n", "w")["b"] == {"k": 3, "j": 2}


# -- YAML 1.1 scalars ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text,message",
    [
        ("010", "leading zero"),
        ("-010", "leading zero"),
        ("09", "leading zero"),
        ("0o10", "octal or binary"),
        ("0b101", "octal or binary"),
        ("1:30", "sexagesimal"),
        ("1:30.5", "sexagesimal"),
        ("1_000", "digit separators"),
        ("yes", "YAML 1.1 boolean"),
        ("Off", "YAML 1.1 boolean"),
    ],
)
def test_yaml_11_only_scalars_are_refused(text, message):
    with pytest.raises(ConfigError, match=f"^w: line 2: '{text}' .*{message}"):
        parse_yaml(f"a: 1\nb: {text}\n", "w")
    assert parse_yaml(f"b: '{text}'", "w") == {"b": text}  # quoted: the string


@pytest.mark.parametrize(
    "text,value",
    [("10", 10), ("0", 0), ("-0", 0), ("0.5", 0.5), ("1e-4", 1e-4), ("0x1F", 31), ("true", True),
     ("false", False), ("null", None), ("~", None), ("12:30 pm", "12:30 pm"), ("y", "y")],
)  # fmt: skip
def test_scalars_that_both_yaml_versions_agree_on_are_read(text, value):
    assert parse_yaml(f"b: {text}", "w") == {"b": value}


def test_yaml_11_numbers_in_set_are_refused(capsys):
    err = _cli(capsys, ["run", "outside-6.1", "--set", "seed=010", "--check"])
    assert "--set seed: line 1: '010' has a leading zero" in err
    err = _cli(capsys, ["run", "outside-6.1", "--set", "max_time_s=1:30", "--check"])
    assert "sexagesimal" in err


# -- no library warning on the terminal ---------------------------------------------------------


def test_a_csv_holding_1e308_prints_exactly_one_line(tmp_path):
    (tmp_path / "p.csv").write_text("x,y,z\n0,0,0\n1e308,0,-5\n-1e308,0,-5\n", encoding="utf-8")
    scen = _write(tmp_path / "s.yaml", csv_scenario("p.csv"))
    res = _subprocess(["run", scen, "--check"], tmp_path)
    assert res.returncode == 2, res.stderr
    assert res.stderr.splitlines() == [
        "qpucm: error: path.file: must hold at most 100000 points with coordinates in "
        "[-5000, 5000] mm"
    ], res.stderr


def test_a_csv_holding_1e308_warns_nothing(tmp_path):
    (tmp_path / "p.csv").write_text("1e308,0,0\n-1e308,0,0\n", encoding="utf-8")
    for units in ("mm", "m"):
        text = SCENARIO + f"path: {{type: csv, file: p.csv, units: {units}}}\n"
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a RuntimeWarning would fail the test
            with pytest.raises(ConfigError, match="path.file: must hold"):
                load_scenario(_write(tmp_path / "s.yaml", text))


def test_a_polyline_whose_length_overflows_is_refused_without_warning():
    from qpucm.geometry.paths import PolylinePath

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError, match="length overflows"):
            PolylinePath(np.array([[-1.7e308, 0, 0], [1.7e308, 0, 0]]))


# -- built-in names ------------------------------------------------------------------------------


def test_a_builtin_name_with_dotdot_does_not_escape(tmp_path, monkeypatch):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    _write(outside / "evil.yaml", SCENARIO)
    rel = os.path.relpath(outside / "evil", builtin_dir())
    assert ".." in rel
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)  # not where rel would lead from the working folder
    with pytest.raises(UnknownNameError, match="unknown scenario"):
        load_spec(rel)
    rel_spec = os.path.relpath(outside / "evil", specs_dir())
    _write(outside / "evil.yaml", SPEC)
    with pytest.raises(UnknownNameError, match="unknown sweep spec"):
        load_sweep_spec(rel_spec)
    with pytest.raises(UnknownNameError, match="unknown built-in path"):
        builtin_path_spec("../helix-6.2")


def test_a_name_with_a_separator_is_a_file_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    _write(tmp_path / "sub" / "mine.yaml", SCENARIO)
    assert load_spec("sub/mine.yaml")["name"] == "bounded"
    assert load_spec("outside-6.1")["name"] == "outside-6.1"


# -- outside starts ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "offset,normal",
    [([5, 0, -10], [0, 0, -1]), ([0, 0, -0.01], [0, 0, -1]), ([3, 3, 3], [1, 1, 1])],
)
def test_an_outside_start_under_the_skin_is_refused(capsys, tmp_path, offset, normal):
    text = SCENARIO.replace("[0, 0, -1]", str(normal))
    text += f"start: {{phase: outside, tip_offset_mm: {offset}}}\n"
    err = _cli(capsys, ["run", _write(tmp_path / "s.yaml", text), "--check"])
    assert "start.tip_offset_mm: an outside start puts the tip" in err
    assert "mm under the skin" in err


@pytest.mark.parametrize("offset", [[5, 0, 0], [6, 4, 8], [0, 0, 0], [0, 0, -0.0005]])
def test_an_outside_start_on_or_above_the_skin_is_accepted(tmp_path, offset):
    text = SCENARIO + f"start: {{phase: outside, tip_offset_mm: {offset}}}\n"
    assert load_scenario(_write(tmp_path / "s.yaml", text)).start.phase == "outside"


def test_check_start_refuses_an_outside_start_built_in_code():
    from qpucm.scenarios.runner import prepare

    sc = load_scenario("outside-6.1")
    bad = dataclasses.replace(
        sc, start=dataclasses.replace(sc.start, tip_offset=np.array([0.005, 0.0, -0.01]))
    )
    with pytest.raises(ConfigError, match="under the skin"):
        prepare(bad)


def test_the_builtin_outside_scenario_still_loads_and_runs():
    from qpucm.scenarios import run_scenario

    sc = load_scenario("outside-6.1", ["max_time_s=0.5"])
    rec = run_scenario(sc)
    assert rec.steps > 0 and np.all(np.isfinite(rec.tip_world_m))


# -- arc angle message ---------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [180, 200, 0, -5])
def test_the_arc_angle_message_states_the_open_range(angle):
    spec = load_spec("ucm-spiral-curved-7.3")
    spec["tool"]["arc_angle_deg"] = angle
    with pytest.raises(ConfigError, match=r"tool.arc_angle_deg: must be a number in \(0, 180\)"):
        parse_scenario(spec)


def test_the_arc_tool_message_states_the_open_range():
    from qpucm.geometry.tools import ArcTool

    with pytest.raises(
        ConfigError,
        match=r"ArcTool.arc_angle: must be in \(0, pi\) rad, i.e. \(0, 180\) deg .* \(190 deg\)",
    ):
        ArcTool(0.01, 0.01, np.radians(190))
