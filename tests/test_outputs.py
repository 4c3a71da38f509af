"""Outputs never replace what is not a regular file, and are checked before any work
(issue 24, item 1).

Every node is made inside pytest's tmp_path: CI runs as root, and a test that wrote to
/dev/null would turn the machine's /dev/null into a file when it fails. The one system
path used is a name under /proc that cannot be created (an attempt changes nothing).
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from qpucm import io as qio
from qpucm.cli import main
from qpucm.exceptions import ConfigError
from qpucm.io import OutputError, check_output_file, check_output_folder, write_output

root_only = pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() != 0, reason="mknod needs root"
)

#: A short run of a scenario that completes (status 0) in about a second.
RUN = ["run", "outside-6.1", "--set", "gains.lambda=10", "--quiet"]
#: A name under /proc: no file can be created there, even by root.
PROC_FILE = "/proc/qpucm-test-output.json"


def _device(path: Path, minor: int) -> Path:
    """A character device with the major/minor of /dev/null (3) or /dev/full (7)."""
    os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
    return path


def _is_char_device(path: Path) -> bool:
    return stat.S_ISCHR(os.lstat(path).st_mode)


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("qpucm: error: "), err
    return err


class _FifoReader(threading.Thread):
    """Reads a FIFO to its end in the background, as ``cat fifo &`` would."""

    def __init__(self, path: Path) -> None:
        super().__init__(daemon=True)
        self.path, self.data = path, b""

    def run(self) -> None:
        with open(self.path, "rb") as f:
            self.data = f.read()


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


# -- a device is written in place ------------------------------------------------------------


@root_only
def test_a_null_device_stays_a_device(tmp_path):
    null = _device(tmp_path / "null", 3)
    # two outputs into one device are fine: it is not a file they would both replace
    assert main([*RUN, "--json", str(null), "--save", str(null)]) == 0
    assert _is_char_device(null)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]  # no temporary left


@root_only
def test_a_full_device_fails_naming_the_option_and_the_path(tmp_path, capsys):
    full = _device(tmp_path / "full", 7)
    rec = tmp_path / "r.npz"
    assert main([*RUN, "--json", str(full), "--save", str(rec)]) == 2
    err = _one_line_error(capsys)
    assert f"--json: cannot write '{full}': No space left on device" in err
    assert _is_char_device(full)
    assert rec.stat().st_size > 1000  # the other output is still written


@root_only
def test_write_output_into_a_full_device_raises_an_output_error(tmp_path):
    full = _device(tmp_path / "full", 7)
    with pytest.raises(OutputError, match="--out: cannot write .*No space left") as info:
        write_output(full, "x" * 10, "--out")
    assert info.value.option == "--out" and info.value.path == str(full)
    assert _is_char_device(full)


# -- a FIFO is written in place --------------------------------------------------------------


def test_a_fifo_is_written_in_place(tmp_path):
    fifo = _fifo(tmp_path / "metrics.fifo")
    reader = _FifoReader(fifo)
    reader.start()
    assert main([*RUN, "--json", str(fifo)]) == 0
    reader.join(10)
    assert json.loads(reader.data)["completed"] is True
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_a_fifo_nobody_reads_fails_after_a_bounded_wait(tmp_path, monkeypatch):
    monkeypatch.setattr(qio, "FIFO_WAIT_S", 0.2)
    fifo = _fifo(tmp_path / "f")
    with pytest.raises(OutputError, match="--json: cannot write .*no reader opened the FIFO"):
        write_output(fifo, "{}", "--json")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


# -- a symlink is written through to its target ------------------------------------------------


def test_a_symlink_to_a_file_is_written_through(tmp_path):
    target = tmp_path / "data" / "m.json"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_output(link, '{"new": 1}\n', "--json")
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert json.loads(target.read_text()) == {"new": 1}
    assert sorted(p.name for p in target.parent.iterdir()) == ["m.json"]


def test_a_symlink_to_a_new_file_makes_the_target(tmp_path):
    link = tmp_path / "link.json"
    link.symlink_to("made.json")  # relative, dangling: the target is made beside it
    check_output_file(link, "--json")
    write_output(link, "{}\n", "--json")
    assert link.is_symlink() and (tmp_path / "made.json").read_text() == "{}\n"


def test_a_symlink_to_a_fifo_is_written_into_the_fifo(tmp_path):
    fifo = _fifo(tmp_path / "f")
    link = tmp_path / "link"
    link.symlink_to(fifo)
    reader = _FifoReader(fifo)
    reader.start()
    write_output(link, b"through the link", "--save")
    reader.join(10)
    assert reader.data == b"through the link"
    assert link.is_symlink() and stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.parametrize(
    "what,make,message",
    [
        ("a loop", lambda d: (d / "a").symlink_to(d / "a"), "is a symlink loop"),
        ("into a missing folder", lambda d: (d / "a").symlink_to(d / "no" / "x"), "not created"),
    ],
    ids=["loop", "missing folder"],
)
def test_a_symlink_that_cannot_be_written_through_is_refused(tmp_path, capsys, what, make, message):
    make(tmp_path)
    assert main([*RUN, "--json", str(tmp_path / "a")]) == 2
    err = _one_line_error(capsys)
    assert "--json: " in err and message in err, err
    assert (tmp_path / "a").is_symlink() and not (tmp_path / "no").exists()


# -- /dev/stdout: a descriptor of this process ---------------------------------------------------


def _write_through_fd_link(tmp_path: Path, stdout: int, text: str) -> Path:
    """A symlink to /proc/self/fd/1 (what /dev/stdout is) written by a fresh process."""
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")
    code = f"from qpucm.io import write_output; write_output({str(link)!r}, {text!r}, '--save')"
    subprocess.run([sys.executable, "-c", code], stdout=stdout, check=True, timeout=60)
    return link


def test_a_stdout_link_writes_into_the_pipe_and_stays_a_link(tmp_path):
    r, w = os.pipe()
    with os.fdopen(r, "rb") as pipe:
        link = _write_through_fd_link(tmp_path, w, "to the pipe\n")
        os.close(w)
        assert pipe.read() == b"to the pipe\n"
    assert link.is_symlink()


def test_a_stdout_link_appends_to_a_file_opened_for_appending(tmp_path):
    log = tmp_path / "log"
    log.write_text("kept\n")
    with open(log, "ab") as f:
        link = _write_through_fd_link(tmp_path, f.fileno(), "added\n")
    assert log.read_text() == "kept\nadded\n"  # `>> log`: neither truncated nor replaced
    assert link.is_symlink()


def test_run_save_to_a_stdout_link_streams_the_record(tmp_path):
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")  # what /dev/stdout is, made where a test may write
    qpucm = str(Path(sys.executable).with_name("qpucm"))
    out = subprocess.run([qpucm, *RUN, "--save", str(link)], capture_output=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout[:2] == b"PK" and len(out.stdout) > 10_000  # the .npz (a zip) itself
    assert link.is_symlink() and sorted(p.name for p in tmp_path.iterdir()) == ["stdout"]


# -- every output is checked before the work -------------------------------------------------------


def _closed_stdout() -> None:
    os.close(1)


def test_json_to_a_closed_stdout_is_refused_at_once(tmp_path):
    qpucm = str(Path(sys.executable).with_name("qpucm"))
    out = subprocess.run(
        [qpucm, *RUN, "--json", "-"],
        cwd=tmp_path,
        preexec_fn=_closed_stdout,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    assert out.stderr == "qpucm: error: --json: '-' is stdout, and stdout is closed\n"


def test_json_to_a_read_only_stdout_is_refused(tmp_path):
    src = tmp_path / "in"
    src.write_text("")
    with open(src, "rb") as f:
        code = "from qpucm.cli import main; raise SystemExit(main(['bench', '--json', '-']))"
        out = subprocess.run(
            [sys.executable, "-c", code], stdout=f, stderr=subprocess.PIPE, text=True, timeout=60
        )
    assert out.returncode == 2 and "open for reading only" in out.stderr, out.stderr


@pytest.mark.parametrize(
    "argv,message",
    [
        (["run", "outside-6.1", "--json", ""], "--json: an empty name"),
        (["run", "outside-6.1", "--save", ""], "--save: an empty name"),
        (["run", "outside-6.1", "--html", ""], "--html: an empty name"),
        (["run", "outside-6.1", "--plot", ""], "--plot: an empty name"),
        (["run", "outside-6.1", "--json", PROC_FILE], "--json: the folder of"),
        (["run", "outside-6.1", "--save", "/proc/qpucm-test.npz"], "not writable"),
        (["compare", "--out", ""], "--out: an empty name"),
        (["compare", "--out", "/proc/qpucm-test-report"], "--out: the parent of"),
        (["compare", "--out", "F"], "--out: 'F' exists and is not a folder"),
        (["compare", "--out", "F/report"], "--out: the parent of 'F/report' is not a folder"),
        (["compare", "--out", "D"], "--out: 'D/plots' exists and is not a folder"),
        (["sweep", "noise-margin", "--out", ""], "--out: an empty name"),
        (["sweep", "noise-margin", "--out", "F"], "--out: 'F' exists and is not a folder"),
        (["sweep", "noise-margin", "--out", "/proc/qpucm-test-sweep"], "not writable"),
        (["sweep", "noise-margin", "--report", "--out", "F"], "--out: 'F' exists"),
        (["bench", "--out", ""], "--out: an empty name"),
        (["bench", "--out", "/proc/qpucm-test.md"], "--out: the folder of"),
        (["bench", "--json", PROC_FILE], "--json: the folder of"),
        (["bench", "--json", "D"], "--json: 'D' is a folder"),
        (["bench", "--out", "m", "--json", "m"], "--json: writes the same file as --out"),
    ],
    ids=lambda x: " ".join(x) if isinstance(x, list) else None,
)
def test_bad_outputs_are_refused_before_any_work(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "F").write_text("a file, not a folder")
    (tmp_path / "D").mkdir()
    (tmp_path / "D" / "plots").write_text("a file where the plots folder goes")
    _no_work(monkeypatch)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(argv) == 2
    assert message in _one_line_error(capsys)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing made
    assert not os.path.lexists(PROC_FILE)


def _no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every command's work fail loudly: a refusal must come before it."""
    import qpucm.report.bench as bench
    import qpucm.report.compare as compare
    import qpucm.scenarios as scenarios
    import qpucm.sweep.sweep as sweep

    def work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the work started before the outputs were checked")

    monkeypatch.setattr(scenarios, "load_scenario", work)
    monkeypatch.setattr(compare, "run_jobs", work)
    monkeypatch.setattr(bench, "bench_all", work)
    monkeypatch.setattr(sweep, "run_sweep", work)


def test_check_output_folder_with_parents_accepts_a_new_tree(tmp_path):
    check_output_folder(tmp_path / "a" / "b" / "c", "--out", parents=True)
    with pytest.raises(ConfigError, match="does not exist"):
        check_output_folder(tmp_path / "a" / "b" / "c", "--out")
    assert list(tmp_path.iterdir()) == []  # the probe file is removed


def test_a_socket_is_refused(tmp_path):
    import socket

    path = tmp_path / "s"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        with pytest.raises(ConfigError, match="--json: .* is a socket"):
            check_output_file(path, "--json")


# -- a write error after the work names the option and the path ---------------------------------


@root_only
def test_compare_into_a_full_device_names_out_and_the_file(short_tmp, monkeypatch):
    import qpucm.report.compare as compare
    from qpucm.report.results import JobResult

    def not_run(jobs: list, n_jobs: int = 0, progress: bool = True) -> list:
        return [JobResult(job, {}, error="not run") for job in jobs]

    monkeypatch.setattr(compare, "run_jobs", not_run)
    full = _device(short_tmp / "metrics.json", 7)
    args = SimpleNamespace(scenario=["ucm-word-6.3"], quick=True, out=str(short_tmp), jobs=1)
    with pytest.raises(OutputError) as info:
        compare.compare_main(args)
    assert str(info.value) == f"--out: cannot write '{full}': No space left on device"
    assert _is_char_device(full)
    assert "ucm-word-6.3" in (short_tmp / "report.md").read_text()  # the rest is written


def test_regular_files_are_still_replaced_atomically(tmp_path):
    out = tmp_path / "m.json"
    out.write_text("old")
    inode = out.stat().st_ino
    write_output(out, "new", "--json")
    assert out.read_text() == "new" and out.stat().st_ino != inode  # a rename, not a rewrite
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]
