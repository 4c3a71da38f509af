"""``qpucm sweep`` at its edges (issue 24 item 5): a truncated part file is moved aside with
one warning line and its runs are run again; one sweep at a time writes a folder; the
embedded Dask cluster serves no HTTP (no dashboard) and accepts only its own client.

Every connection goes to 127.0.0.1, with short timeouts; the lock holder is a subprocess
that sleeps a bounded time and is killed at the end."""

from __future__ import annotations

import json
import os
import signal
import socket
import ssl
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="pip install dask distributed")
pytest.importorskip("pyarrow", reason="pip install pyarrow")

from qpucm.cli import main  # noqa: E402
from qpucm.sweep.spec import parse_sweep_spec  # noqa: E402
from qpucm.sweep.store import CORRUPT, FolderBusy, ResultStore  # noqa: E402
from qpucm.sweep.sweep import run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: Two runs of about 0.1 s on the ideal robot.
EDGE = {
    "name": "edge",
    "scenario": "rcm-helix-6.2",
    "set": {"max_time_s": 0.3},
    "axes": {"seed": {"range": [0, 2]}},
}
WAIT_S = 60


def _spec_file(tmp_path: Path) -> Path:
    path = tmp_path / "edge.yaml"
    path.write_text(json.dumps(EDGE))  # JSON is YAML
    return path


def _qpucm_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("qpucm:")]


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    """The two rows of a real sweep (embedded cluster, one worker), oldest first."""
    out = tmp_path_factory.mktemp("edge")
    res = run_sweep(parse_sweep_spec(EDGE), out, workers=1, progress=False)
    assert (res.total, res.done, res.failed, res.errors) == (2, 2, 0, 0), res
    got = ResultStore(out).read().to_pylist()
    return sorted(got, key=lambda r: r["cfg.seed"])


def _two_parts_second_truncated(folder: Path, rows: list[dict]) -> tuple[Path, bytes]:
    """A store of one part per row, the second part cut in half; (its path, its bytes)."""
    store = ResultStore(folder)
    store.append([rows[0]])
    bad = store.append([rows[1]])
    assert bad is not None and store.parts() == sorted(store.parts())
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    return bad, bad.read_bytes()


# ---------------------------------------------------------------- unreadable part files


def test_report_skips_a_truncated_part_with_one_warning_and_moves_it_aside(rows, tmp_path, capsys):
    out = tmp_path / "out"
    bad, damaged = _two_parts_second_truncated(out, rows)
    assert main(["sweep", str(_spec_file(tmp_path)), "--out", str(out), "--report"]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = _qpucm_lines(err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"qpucm: warning: {bad} is unreadable")
    moved = out / "runs" / CORRUPT / bad.name
    assert f"moved to {moved}" in lines[0] and "run again" in lines[0]
    assert not bad.exists() and moved.read_bytes() == damaged  # moved, not deleted
    md = (out / "report" / "report.md").read_text()
    assert "1 of 2 runs stored" in md
    # the folder is clean now: a second report warns about nothing
    assert main(["sweep", str(_spec_file(tmp_path)), "--out", str(out), "--report"]) == 0
    assert _qpucm_lines(capsys.readouterr().err) == []


def test_store_reads_compacts_and_counts_around_unreadable_parts(rows, tmp_path):
    warnings: list[str] = []
    store = ResultStore(tmp_path, warn=warnings.append)
    store.append([rows[0]])
    store.append([rows[1]])
    garbage = store.runs / "part-99999999999999999999-1-000000.parquet"
    garbage.write_bytes(b"PAR1 not a parquet file")
    empty = store.runs / "part-99999999999999999999-2-000000.parquet"
    empty.write_bytes(b"")
    assert store.hashes() == {rows[0]["run.hash"], rows[1]["run.hash"]}
    assert len(warnings) == 2 and all("is unreadable" in w for w in warnings)
    assert sorted(p.name for p in (store.runs / CORRUPT).iterdir()) == sorted(
        [empty.name, garbage.name]
    )
    # an unreadable file is never deleted by a compaction: it is moved aside
    bad = store.append([{"run.hash": "zzz", "x": 1}])
    assert bad is not None
    bad.write_bytes(bad.read_bytes()[:-12])
    new = store.compact()
    assert new is not None and store.parts() == [new]
    assert len(store.read()) == 2 and (store.runs / CORRUPT / bad.name).exists()
    assert len(warnings) == 3


def test_resume_runs_again_the_runs_of_a_truncated_part(rows, tmp_path, capsys):
    out = tmp_path / "out"
    bad, damaged = _two_parts_second_truncated(out, rows)
    cmd = ["sweep", str(_spec_file(tmp_path)), "--out", str(out), "--workers", "1", "--quiet"]
    assert main(cmd) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    warning = [ln for ln in _qpucm_lines(err) if "warning" in ln]
    assert len(warning) == 1 and f"{bad} is unreadable" in warning[0], err
    assert "edge: 2 runs (1 stored before, 1 done, 0 failed" in err, err
    assert (out / "runs" / CORRUPT / bad.name).read_bytes() == damaged
    df = ResultStore(out).read().to_pandas().set_index("cfg.seed")
    assert sorted(df.index) == [0, 1] and df["run.hash"].is_unique
    assert df.loc[0, "run.finished_utc"] == rows[0]["run.finished_utc"]  # kept, not re-run
    assert df.loc[1, "run.hash"] == rows[1]["run.hash"]  # re-run
    assert len(ResultStore(out).parts()) == 1  # compacted; the corrupt file is not a part
    session = ResultStore(out).sessions()[-1]
    assert session["moved_aside"] == [str(out / "runs" / CORRUPT / bad.name)]


# ---------------------------------------------------------------- one sweep per folder

HOLD = """
import sys, time
from qpucm.sweep.store import ResultStore
with ResultStore(sys.argv[1]).lock():
    print("locked", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_a_second_sweep_into_a_locked_folder_is_refused_in_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out), str(WAIT_S)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        t0 = time.monotonic()
        assert main(["sweep", str(_spec_file(tmp_path)), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert time.monotonic() - t0 < WAIT_S / 2  # refused before any cluster starts
        assert err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith("qpucm: ") and "is being written by another sweep" in err
        assert f"(pid {holder.pid})" in err and str(out) in err
        assert not (out / "runs").exists()  # nothing was run or written
        # the lock dies with its process, however it ends
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=10)
        with ResultStore(out).lock():
            pass
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(timeout=10)


def test_run_sweep_holds_the_folder_lock(tmp_path):
    store = ResultStore(tmp_path)
    with store.lock() as path:
        assert path.read_text().strip() == str(os.getpid())
        with pytest.raises(FolderBusy, match=rf"another sweep \(pid {os.getpid()}\)"):
            run_sweep(parse_sweep_spec(EDGE), tmp_path, workers=1, progress=False)
        with pytest.raises(FolderBusy):  # a second lock in this process is refused too
            with ResultStore(tmp_path).lock():
                pass
    with store.lock():  # released
        pass


# ---------------------------------------------------------------- the embedded cluster


def _listeners() -> set[tuple[str, int]]:
    """(ip, port) of every TCP socket listening in this process and its children."""
    import psutil

    me = psutil.Process()
    out = set()
    for proc in [me, *me.children(recursive=True)]:
        try:
            conns = proc.net_connections(kind="inet")
        except psutil.Error:  # a child that ended meanwhile
            continue
        out.update((c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN)
    return out


def _host_port(address: str) -> tuple[str, int]:
    host, port = address.split("://", 1)[1].rsplit(":", 1)
    return host, int(port)


@pytest.fixture(scope="module")
def embedded():
    """(client, listening sockets the cluster opened) of an embedded 2-worker cluster."""
    pytest.importorskip("cryptography", reason="TLS needs cryptography")
    pytest.importorskip("psutil")
    from qpucm.sweep.engine import dask_client

    before = _listeners()
    with dask_client(None, 2) as client:
        client.wait_for_workers(2, timeout=WAIT_S)
        yield client, _listeners() - before


def test_embedded_cluster_serves_no_http_and_listens_on_loopback_only(embedded):
    client, opened = embedded
    info = client.scheduler_info()
    comms = {_host_port(client.scheduler.address)}
    comms |= {_host_port(a) for a in info["workers"]}
    comms |= {_host_port(w["nanny"]) for w in info["workers"].values()}
    assert len(comms) == 5  # a scheduler, 2 workers, 2 nannies
    assert all(ip == "127.0.0.1" for ip, _ in opened), opened
    assert opened == comms  # nothing else: no dashboard, no HTTP server at all
    assert ("127.0.0.1", 8787) not in opened


def _tls_probe(host: str, port: int, cert: tuple[Path, Path] | None) -> str:
    """Talk TLS to (host, port) without checking its certificate, presenting ``cert``
    (or none): "refused" if the server ends the handshake, else "accepted"."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    if cert is not None:
        ctx.load_cert_chain(str(cert[0]), str(cert[1]))
    with socket.create_connection((host, port), timeout=5) as raw:
        try:
            with ctx.wrap_socket(raw) as conn:
                conn.sendall(b"\0" * 8)
                return "accepted" if conn.recv(1) else "refused"
        except (ssl.SSLError, ConnectionError):
            return "refused"
        except TimeoutError:  # the server waits for more: it took us
            return "accepted"


#: A foreign local client in its own process: prints CONNECTED if the scheduler takes it.
FOREIGN = """
import sys
import dask
from distributed import Client
from distributed.security import Security

address, kind = sys.argv[1], sys.argv[2]
kwargs = {"security": Security.temporary()} if kind == "foreign-tls" else {}
if kind == "own":  # the cluster's own credentials, from files: the control
    ca, cert, key = sys.argv[3:6]
    kwargs = {"security": Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key,
                                   require_encryption=True)}
if kind == "tcp":
    address = address.replace("tls://", "tcp://")
with dask.config.set({"distributed.comm.timeouts.connect": "3s"}):
    try:
        with Client(address, timeout=3, **kwargs) as c:
            c.submit(print, "ran code in a worker").result(timeout=5)
            print("CONNECTED", flush=True)
    except Exception as err:
        print("refused:", type(err).__name__, flush=True)
"""


def test_embedded_cluster_refuses_a_foreign_client(embedded, tmp_path):
    from distributed import Client
    from distributed.security import Security

    client, opened = embedded
    address = client.scheduler.address
    assert address.startswith("tls://127.0.0.1:")
    foreign = Security.temporary()  # a valid certificate, from another authority
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    cert.write_text(foreign.tls_client_cert)
    key.write_text(foreign.tls_client_key)
    ours = tmp_path / "our-cert.pem", tmp_path / "our-key.pem"
    ours[0].write_text(client.security.tls_client_cert)
    ours[1].write_text(client.security.tls_client_key)
    ca = tmp_path / "our-ca.pem"
    ca.write_text(client.security.tls_ca_file)
    # a client without the cluster's credentials: plain (tls:// without them), tcp://, and
    # TLS with a valid certificate from another authority; the control has ours. Each runs
    # in its own process, killed after 30 s: distributed's handshake read has no timeout
    # of its own, and a client stuck there has not got in.
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for kind in ("own", "plain", "tcp", "foreign-tls"):
        cmd = [sys.executable, "-c", FOREIGN, address, kind, str(ca), *map(str, ours)]
        try:
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=30)
            said = done.stdout
            assert said.startswith(("CONNECTED", "refused:")), (kind, said, done.stderr[-2000:])
        except subprocess.TimeoutExpired as err:
            out = err.stdout or ""
            said = out.decode() if isinstance(out, bytes) else out
            assert kind != "own", "the control did not connect"
        if kind == "own":
            assert said.startswith("CONNECTED"), said
        else:
            assert "CONNECTED" not in said, (kind, said)
    # every port of the cluster (scheduler, nannies, workers) demands its own certificate
    for host, port in sorted(opened):
        assert _tls_probe(host, port, None) == "refused", port
        assert _tls_probe(host, port, (cert, key)) == "refused", port
        assert _tls_probe(host, port, ours) == "accepted", port  # the probe can tell
    # ... and the sweep's own credentials work
    with Client(address, security=client.security, timeout=10) as own:
        assert own.submit(sum, [1, 2], pure=False).result(timeout=10) == 3


def test_dashboard_only_when_asked_for_on_loopback(tmp_path):
    pytest.importorskip("cryptography", reason="TLS needs cryptography")
    from urllib.request import urlopen

    from qpucm.sweep.engine import dask_client

    with dask_client(None, 1, dashboard=True) as client:
        host, port = client.run_on_scheduler(
            lambda dask_scheduler: (
                dask_scheduler.http_server.address,
                dask_scheduler.http_server.port,
            )
        )
        assert host == "127.0.0.1" and port > 0
        with urlopen(f"http://127.0.0.1:{port}/health", timeout=5) as resp:  # noqa: S310
            assert resp.read() == b"ok"


def test_cli_dashboard_flag_prints_a_loopback_link(tmp_path, capsys):
    pytest.importorskip("cryptography", reason="TLS needs cryptography")
    cmd = ["sweep", str(_spec_file(tmp_path)), "--out", str(tmp_path / "out"), "--workers", "1"]
    assert main([*cmd, "--quiet", "--dashboard"]) == 0
    links = [ln for ln in capsys.readouterr().err.splitlines() if "qpucm: dashboard" in ln]
    assert len(links) == 1 and links[0].startswith("qpucm: dashboard: http://127.0.0.1:"), links
