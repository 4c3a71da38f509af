"""``qpucm sweep``: spec validation, expansion and hashes, the Parquet store, and sweeps on
an embedded Dask cluster and on a real ``dask scheduler`` + ``dask worker`` processes
(started here on 127.0.0.1, stopped afterwards): same rows, a killed worker, a resume."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="pip install dask distributed")
pytest.importorskip("pyarrow", reason="pip install pyarrow")

from qpucm.exceptions import ConfigError  # noqa: E402
from qpucm.sweep.execute import flatten  # noqa: E402
from qpucm.sweep.runs import (
    config_hash,  # noqa: E402
    expand,  # noqa: E402
)
from qpucm.sweep.spec import parse_sweep_spec  # noqa: E402
from qpucm.sweep.store import ResultStore  # noqa: E402
from qpucm.sweep.sweep import run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: A tiny study: 8 runs of 0.1-0.5 s on the ideal robot.
TINY = {
    "name": "tiny",
    "scenario": "rcm-helix-6.2",
    "set": {"max_time_s": 0.6},
    "axes": {
        "controller": ["paper", "qp"],
        "gains.lambda": [0.5, 1.0],
        "seed": {"range": [0, 2]},
    },
}
#: Columns that depend on the machine or the moment, not on the configuration.
VOLATILE = ("run.", "step_time_us.")
WAIT_S = 60


def tiny(**changes):
    spec = copy.deepcopy(TINY)
    spec.update(changes)
    return parse_sweep_spec(spec)


def _stable_rows(folder):
    df = ResultStore(folder).read().to_pandas()
    cols = sorted(c for c in df.columns if not c.startswith(VOLATILE))
    return df.sort_values("run.hash")[["run.hash", *cols]].reset_index(drop=True)


# ---------------------------------------------------------------- spec validation


BAD_SPECS = [
    ({"name": None}, "name: must be a string"),
    ({"name": "a b"}, "name: must match"),
    ({"scenario": "no-such"}, "unknown scenario 'no-such'"),
    ({"combine": "cartesian"}, "combine: 'cartesian' is not allowed"),
    ({"axes": {"gains.lambda": []}}, "axes.gains.lambda: must list at least one value"),
    ({"axes": {"gains.lambda": [1, 1]}}, "axes.gains.lambda: has repeated values"),
    ({"axes": {"gain.lambda": [1]}}, "axes.gain.lambda: is not a scenario key"),
    ({"axes": {"gains.lambda": [-1]}}, "axes.gains.lambda: value -1: gains.lambda: must be > 0"),
    ({"axes": {"gains.lambda": 3}}, "axes.gains.lambda: must be a list"),
    ({"axes": {"seed": {"range": [0, "9"]}}}, "axes.seed.range: must be [stop]"),
    ({"axes": {"seed": {"range": [5, 5]}}}, "axes.seed.range: must give 1 to"),
    ({"axes": {"seed": {"range": [0, 3], "step": 1}}}, "axes.seed.step: unknown key"),
    ({"axes": {"gains.lambda": {"uniform": [0.1, 1]}}}, "uniform: is only allowed with combine"),
    (
        {"axes": {"gains.lambda": {"uniform": [1, 0.1]}}, "combine": "random", "samples": 3},
        "axes.gains.lambda.uniform: needs lo < hi",
    ),
    ({"combine": "random"}, "samples: combine: random needs samples >= 1"),
    ({"axes": {"controller": ["paper", "pid"]}}, "axes.controller: value 'pid': controller:"),
    ({"solver": "nope"}, "solver: unknown solver 'nope'"),
    ({"set": {"Te_s": 0}}, "set: Te_s: must be > 0"),
    ({"set": {"tool.colour": 1}}, "set: tool.colour: unknown key"),
    (
        {"axes": {"a": [1, 2], "b": [1]}, "combine": "zip"},
        "axes.a: is not a scenario key",
    ),
    (
        {"axes": {"gains.lambda": [1, 2], "seed": [1]}, "combine": "zip"},
        "axes: combine: zip needs axes of equal length",
    ),
    ({"axes": {"variant": {"cases": {}}}}, "axes.variant.cases: must give at least one case"),
    ({"axes": {"gains": {"cases": {"a": {}}}}}, "axes.gains: a cases axis needs a free name"),
    ({"axes": {"v": {"cases": {"a": {"qp.size": 1}}}}}, "axes.v: value 'a': qp.size: unknown key"),
    ({"report": {"x": "Te_s"}}, "report.x: 'Te_s' is not an axis"),
    ({"report": {"colour": 1}}, "report.colour: unknown key"),
    ({"repeat": 2}, "repeat: unknown key"),
]


@pytest.mark.parametrize(("change", "message"), BAD_SPECS)
def test_bad_spec_is_one_line_config_error_naming_the_key(change, message):
    raw = {**copy.deepcopy(TINY), **change}
    with pytest.raises((ConfigError, LookupError)) as err:
        expand(parse_sweep_spec(raw))
    text = str(err.value)
    assert "\n" not in text
    assert message in text, text


# ---------------------------------------------------------------- expansion, hash, store


def test_grid_zip_and_random_expansion():
    assert len(expand(tiny())) == 8
    zipped = tiny(axes={"gains.lambda": [0.5, 1.0], "seed": [3, 4]}, combine="zip")
    assert [rc.labels["seed"] for rc in expand(zipped)] == [3, 4]
    rnd = dict(axes={"gains.lambda": {"uniform": [0.1, 2.0]}}, combine="random", samples=5)
    a, b = expand(tiny(**rnd)), expand(tiny(**rnd))
    assert [r.hash for r in a] == [r.hash for r in b] and len(a) == 5  # seeded
    other = expand(tiny(**rnd, sample_seed=1))
    assert {r.hash for r in other}.isdisjoint(r.hash for r in a)
    assert all(0.1 <= r.labels["gains.lambda"] <= 2.0 for r in a)


def test_seed_reaches_the_camera_noise():
    cam = {"sensing.rate_hz": 20, "sensing.noise_position_mm": 0.05, "max_time_s": 0.6}
    from qpucm.sweep.execute import run_one

    rows = [run_one(rc) for rc in expand(tiny(set=cam, axes={"seed": [0, 1]}))]
    assert rows[0]["inside.pf_error_mm.mean"] != rows[1]["inside.pf_error_mm.mean"]
    again = run_one(expand(tiny(set=cam, axes={"seed": [0]}))[0])
    assert again["inside.pf_error_mm.mean"] == rows[0]["inside.pf_error_mm.mean"]


def test_hash_ignores_spelling_and_cases_axis_gives_its_label():
    spec = {"a": 1, "b": {"c": 2}}
    assert config_hash(spec, "qp", "") == config_hash({"b": {"c": 2}, "a": 1}, "qp", "")
    assert config_hash(spec, "qp", "") != config_hash(spec, "paper", "")
    cases = {"variant": {"cases": {"slow": {"gains.lambda": 0.5}, "fast": {"gains.lambda": 2}}}}
    runs = expand(tiny(axes=cases))
    assert [r.labels["variant"] for r in runs] == ["slow", "fast"]
    # The same configuration spelt twice is one run.
    same = {"v": {"cases": {"x": {"gains.lambda": 1.0}, "y": {"gains.lambda": 1}}}}
    assert len(expand(tiny(axes=same))) == 1


def test_flatten_is_generic():
    m = {"a": 1, "inside": {"x": {"median": 2.0}, "new_key": 3}, "l": [1, 2], "n": float("nan")}
    assert flatten(m) == {"a": 1, "inside.x.median": 2.0, "inside.new_key": 3, "l": "[1, 2]",
                          "n": None}  # fmt: skip


def test_store_appends_atomically_dedupes_and_compacts(tmp_path):
    store = ResultStore(tmp_path)
    store.append([{"run.hash": "a", "x": 1}])
    store.append([{"run.hash": "b", "x": 2.5, "y": "new column"}])
    store.append([{"run.hash": "a", "x": 99}])  # a duplicate (e.g. a crash mid-compaction)
    assert store.hashes() == {"a", "b"}
    assert not list(tmp_path.rglob("*.tmp"))
    rows = store.read().to_pylist()
    assert [(r["run.hash"], r["x"]) for r in rows] == [("a", 1.0), ("b", 2.5)]
    store.compact()
    assert len(store.parts()) == 1 and store.read().to_pylist() == rows


def test_cli_bad_spec_prints_one_line_and_exits_2(tmp_path, capsys):
    from qpucm.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nscenario: rcm-helix-6.2\naxes: {gains.lambda: [0]}\n")
    assert main(["sweep", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "axes.gains.lambda: value 0" in err


# ---------------------------------------------------------------- Dask clusters


@pytest.fixture(scope="module")
def embedded_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("embedded")
    res = run_sweep(tiny(), out, workers=2, progress=False)
    assert (res.total, res.done, res.failed, res.errors) == (8, 8, 0, 0), res
    return out


def test_small_sweep_on_the_embedded_cluster(embedded_rows):
    df = ResultStore(embedded_rows).read().to_pandas()
    assert len(df) == 8 and df["run.hash"].is_unique
    assert df["completed"].notna().all() and (df["run.error"] == "").all()
    assert set(df["cfg.controller"]) == {"paper", "qp"} and set(df["cfg.seed"]) == {0, 1}
    assert df["run.worker"].nunique() == 2  # both workers ran something
    assert (df["run.sweep"] == "tiny").all()


class DaskCluster:
    """``dask scheduler`` and ``dask worker`` subprocesses on 127.0.0.1 (free ports)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.procs: list[subprocess.Popen] = []
        file = folder / "scheduler.json"
        self.scheduler = self._start(
            ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(file)]
        )  # fmt: skip
        deadline = time.monotonic() + WAIT_S
        while not file.exists() or not file.read_text().strip():
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(file.read_text())["address"]
        assert self.address.startswith("tcp://127.0.0.1:")
        self.workers = [self.add_worker(), self.add_worker()]
        self.wait_for_workers(2)

    def _start(self, args: list[str]) -> subprocess.Popen:
        log = open(self.folder / f"dask-{len(self.procs)}.log", "wb")  # noqa: SIM115
        cmd = [sys.executable, "-m", "distributed.cli.dask_" + args[0], *args[1:]]
        p = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def add_worker(self, name: str = "") -> subprocess.Popen:
        return self._start(
            ["worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
             "--host", "127.0.0.1", "--memory-limit", "0", "--name", name or f"w{len(self.procs)}"]
        )  # fmt: skip

    def client(self):
        from distributed import Client

        return Client(self.address, timeout=WAIT_S)

    def wait_for_workers(self, n: int) -> None:
        """Wait for ``n`` workers, then import qpucm on each (runs then take their own time)."""
        import importlib

        with self.client() as c:
            c.wait_for_workers(n, timeout=WAIT_S)
            c.run(importlib.import_module, "qpucm.sweep.execute")
            c.run(importlib.import_module, "qpucm.controllers.qp")

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskCluster(tmp_path_factory.mktemp("dask"))
    try:
        yield c
    finally:
        c.stop()


def test_same_sweep_on_a_dask_scheduler_and_workers_gives_the_same_rows(
    cluster, embedded_rows, tmp_path
):
    res = run_sweep(tiny(), tmp_path, scheduler=cluster.address, progress=False)
    assert (res.done, res.failed) == (8, 0)
    ours, theirs = _stable_rows(tmp_path), _stable_rows(embedded_rows)
    assert list(ours.columns) == list(theirs.columns)
    assert ours.equals(theirs)


def test_a_killed_worker_loses_no_run_and_repeats_none(cluster, tmp_path):
    # 12 runs of about 0.4 s on 3 workers: the victim has one in flight for most of the sweep.
    spec = tiny(set={"max_time_s": 6}, axes={**TINY["axes"], "seed": {"range": [0, 3]}})
    victim = cluster.add_worker("victim")
    cluster.wait_for_workers(3)
    killed = {}

    def kill_while_busy(counts):
        if killed:
            return
        with cluster.client() as c:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                info = c.scheduler_info()["workers"]
                mine = [a for a, w in info.items() if w["name"] == "victim"]
                busy = mine and c.processing(workers=mine).get(mine[0])
                if busy:
                    killed["in_flight"] = list(busy)
                    victim.send_signal(signal.SIGKILL)
                    victim.wait(timeout=10)
                    return
                time.sleep(0.02)
        killed["in_flight"] = []

    res = run_sweep(spec, tmp_path, scheduler=cluster.address, progress=False,
                    on_result=kill_while_busy)  # fmt: skip
    assert killed["in_flight"], "the worker had no run in flight when killed"
    assert victim.returncode == -signal.SIGKILL
    df = ResultStore(tmp_path).read().to_pandas()
    assert (res.total, res.done, res.failed) == (12, 12, 0), res.failures
    assert len(df) == 12 and df["run.hash"].is_unique
    assert sum(len(pq) for pq in map(_rows_in, ResultStore(tmp_path).parts())) == 12
    assert {f"qpucm-run-{h}" for h in df["run.hash"]} >= set(killed["in_flight"])


def _rows_in(part):
    import pyarrow.parquet as pq

    return pq.read_table(part).column("run.hash").to_pylist()


def test_an_interrupted_sweep_resumes_without_repeating_or_losing_a_run(cluster, tmp_path):
    # 24 runs of about 0.2 s; Ctrl-C (a KeyboardInterrupt) after the first stored batch.
    axes = {**TINY["axes"], "seed": {"range": [0, 6]}}
    spec = tiny(set={"max_time_s": 3}, axes=axes)
    n = len(expand(spec))

    def interrupt(counts):
        raise KeyboardInterrupt

    first = run_sweep(spec, tmp_path, scheduler=cluster.address, progress=False,
                      on_result=interrupt)  # fmt: skip
    k = first.done
    assert first.interrupted and 1 <= k < n, first
    store = ResultStore(tmp_path)
    kept = store.read().to_pandas()
    assert len(kept) == k
    second = run_sweep(spec, tmp_path, scheduler=cluster.address, progress=False)
    assert (second.stored_before, second.submitted, second.done) == (k, n - k, n - k)
    assert second.duplicates == 0 and not second.interrupted
    df = store.read().to_pandas()
    assert len(df) == n and df["run.hash"].is_unique
    assert set(df["run.hash"]) == {rc.hash for rc in expand(spec)}
    before = kept.set_index("run.hash")["run.finished_utc"]
    assert (df.set_index("run.hash").loc[before.index, "run.finished_utc"] == before).all()
    # A changed spec (one more lambda) adds its runs and keeps the others as they were.
    grown = tiny(set={"max_time_s": 3}, axes={**axes, "gains.lambda": [0.5, 1.0, 2.0]})
    third = run_sweep(grown, tmp_path, scheduler=cluster.address, progress=False)
    assert (third.stored_before, third.done) == (n, n // 2)
    assert len(store.read()) == n + n // 2


def test_ctrl_c_keeps_the_rows_written_and_exits_130_with_one_line(tmp_path):
    spec = tmp_path / "long.yaml"
    raw = {**TINY, "set": {"max_time_s": 6}, "axes": {"seed": {"range": [0, 40]}}}
    spec.write_text(json.dumps(raw))  # JSON is YAML
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "qpucm.cli", "sweep", str(spec), "--out", str(out),
           "--workers", "1", "--quiet"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while not ResultStore(out).parts():
            assert time.monotonic() < deadline and proc.poll() is None, "no row written"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    lines = [ln for ln in err.decode().splitlines() if ln.startswith("qpucm:")]
    assert proc.returncode == 130, err.decode()[-2000:]
    assert len(lines) == 1 and "interrupted" in lines[0], err.decode()[-2000:]
    kept = ResultStore(out).hashes()
    assert 1 <= len(kept) < 40


def test_report_renders_tables_and_a_plot_of_the_stored_rows(embedded_rows, tmp_path, capsys):
    from qpucm.cli import main

    spec = tmp_path / "tiny.yaml"
    report = {"x": "gains.lambda", "group": "controller", "metrics": ["inside.pf_error_mm.mean"]}
    spec.write_text(json.dumps({**TINY, "report": report}))
    assert main(["sweep", str(spec), "--out", str(embedded_rows), "--report"]) == 0
    md = (embedded_rows / "report" / "report.md").read_text()
    rows = [ln for ln in md.splitlines() if ln.startswith("| paper") or ln.startswith("| qp")]
    assert len(rows) == 4  # 2 controllers x 2 lambdas, the 2 seeds aggregated
    assert all("| 2 |" in r for r in rows)  # runs per cell
    assert (embedded_rows / "report" / "plot.png").read_bytes()[:4] == b"\x89PNG"
    assert "8 of 8 runs stored" in md
    capsys.readouterr()
    assert main(["sweep", str(spec), "--list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert len(listed) == 8 and all("qpucm run rcm-helix-6.2" in ln for ln in listed)
