"""The controller-robot link: protocol, server rules, remote runs, the watchdog, shutdown.

Keys, refusals, idle and trickling connections: tests/test_link_security.py; the fuzzer:
tests/test_link_fuzz.py. Everything talks to 127.0.0.1 only.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from qpucm.exceptions import ConfigError, LinkError
from qpucm.link import protocol as P
from qpucm.link.cli import link_drive, serve_cli
from qpucm.link.client import KEY_ENV, SERVER_KEY_ENV, LinkClient, RemoteDrive, parse_url
from qpucm.link.server import (
    RELEASE_GRACE_S,
    WATCHDOG_GUARD_FRACTION,
    RobotServer,
    ServerProcess,
)
from qpucm.robots import IdealRobot
from qpucm.scenarios import load_scenario
from qpucm.scenarios.runner import prepare, run_prepared, run_scenario, start_poses
from qpucm.simulation.simulator import simulate

TE = 0.05


def _req(op: str, rid: int = 1, **fields) -> bytes:
    return json.dumps({"v": P.VERSION, "id": rid, "op": op, **fields}).encode()


def _ideal_init(**extra) -> dict:
    return {"robot": "ideal", "q0": IdealRobot().neutral().tolist(), "dt": TE, **extra}


# -- protocol -----------------------------------------------------------------------------


def test_messages_round_trip_and_reject_nan_and_oversize():
    msg = {"v": 2, "id": 3, "op": "ping", "x": [0.1, 1e-300, -2.5]}
    assert P.decode(P.encode(msg)) == msg
    with pytest.raises(ValueError):
        P.encode({"x": float("nan")})
    with pytest.raises(P.ProtocolError, match="at most 65536"):
        P.encode({"x": "a" * P.MAX_FRAME})


@pytest.mark.parametrize(
    "payload,code",
    [
        (b"", P.MALFORMED),
        (b"\xff\xfe", P.MALFORMED),
        (b"{", P.MALFORMED),
        (b"[1, 2]", P.MALFORMED),
        (b'{"v": NaN}', P.MALFORMED),
        (b'{"v": Infinity}', P.MALFORMED),
        (b'{"v": 1e999}', P.MALFORMED),
        (b'{"v": 1, "v": 1}', P.MALFORMED),
        (b'{"v": ' + b"9" * 5000 + b"}", P.MALFORMED),
        (b'{"a":' * 20 + b"1" + b"}" * 20, P.MALFORMED),
        (b"[" * 100000 + b"]" * 100000, P.MALFORMED),
    ],
)
def test_decode_is_strict(payload, code):
    with pytest.raises(P.ProtocolError) as err:
        P.decode(payload)
    assert err.value.code == code


@pytest.mark.parametrize(
    "msg,code,text",
    [
        ({"id": 1, "op": "ping"}, P.VERSION_MISMATCH, "version 2 expected"),
        ({"v": 1, "id": 1, "op": "ping"}, P.VERSION_MISMATCH, "got 1"),
        ({"v": True, "id": 1, "op": "ping"}, P.VERSION_MISMATCH, ""),
        ({"v": 2, "id": 1, "op": "fly"}, P.BAD_OP, "unknown op 'fly'"),
        ({"v": 2, "op": "ping"}, P.INVALID, "id: is required"),
        ({"v": 2, "id": -4, "op": "ping"}, P.INVALID, "id: must be >= 0"),
        ({"v": 2, "id": 1, "op": "ping", "extra": 0}, P.INVALID, "extra: unknown key"),
        ({"v": 2, "id": 1, "op": "command", "qdot": [0.0], "dt": -1}, P.INVALID, "dt"),
        ({"v": 2, "id": 1, "op": "command", "qdot": [1e4], "dt": 0.1}, P.INVALID, "qdot[0]"),
        ({"v": 2, "id": 1, "op": "command", "qdot": "fast", "dt": 0.1}, P.INVALID, "qdot"),
        ({"v": 2, "id": 1, "op": "command", "qdot": [True], "dt": 0.1}, P.INVALID, "qdot"),
        ({"v": 2, "id": 1, "op": "command", "qdot": [0], "dt": 0.1, "step": -2}, P.INVALID, "step"),
        (
            {"v": 2, "id": 1, "op": "init", "robot": "ideal", "q0": [0], "dt": 99},
            P.INVALID,
            "dt: must be <= 10",
        ),
        (
            {
                "v": 2,
                "id": 1,
                "op": "init",
                "robot": "ideal",
                "q0": [0],
                "dt": 0.1,
                "policy": "pray",
            },
            P.INVALID,
            "policy",
        ),
        (
            {
                "v": 2,
                "id": 1,
                "op": "init",
                "robot": "ideal",
                "q0": [0],
                "dt": 0.1,
                "home_pose": {"R": [[2, 0, 0], [0, 1, 0], [0, 0, 1]], "p": [0, 0, 0]},
            },
            P.INVALID,
            "home_pose.R: must be a rotation",
        ),
    ],
)
def test_requests_are_validated_with_named_fields(msg, code, text):
    with pytest.raises(P.ProtocolError) as err:
        P.parse_request(msg)
    assert err.value.code == code and text in str(err.value)


def test_parse_url():
    assert parse_url("tcp://127.0.0.1:7373") == ("127.0.0.1", 7373)
    for bad in ("http://x:1", "tcp://127.0.0.1", "tcp://:80", "tcp://h:99999", "tcp://h:x"):
        with pytest.raises(ConfigError, match="--link"):
            parse_url(bad)


# -- server rules (in process, no socket traffic) -----------------------------------------


@pytest.fixture()
def server():
    srv = RobotServer(insecure=True)
    try:
        yield srv
    finally:
        srv.conns = {k: c for k, c in srv.conns.items() if c is not None}  # drop the fakes
        srv.close()


def _reply(srv: RobotServer, cid: int, payload: bytes) -> dict:
    srv.conns.setdefault(cid, None)  # type: ignore[arg-type]  # mark the connection as open
    return srv.handle(cid, payload)


def test_server_binds_loopback_by_default(server):
    assert server.host == "127.0.0.1" and server.url.startswith("tcp://127.0.0.1:")


def test_owner_rules_and_stopped_latch(server):
    srv = server
    assert _reply(srv, 1, _req("command", qdot=[0.0] * 6, dt=TE))["error"]["code"] == P.NOT_READY
    assert _reply(srv, 1, _req("init", **_ideal_init()))["ok"]
    assert _reply(srv, 2, _req("command", qdot=[0.0] * 6, dt=TE))["error"]["code"] == P.NOT_OWNER
    assert _reply(srv, 2, _req("init", **_ideal_init()))["error"]["code"] == P.BUSY
    bad = _reply(srv, 1, _req("command", qdot=[0.0] * 5, dt=TE))
    assert bad["error"]["code"] == P.INVALID and "6 numbers" in bad["error"]["message"]
    ok = _reply(srv, 1, _req("command", qdot=[1e-3, 0, 0, 0, 0, 0], dt=TE, step=0))
    assert ok["ok"] and ok["q"][0] == pytest.approx(5e-5) and not ok["stopped"]
    assert _reply(srv, 2, _req("halt", reason="e-stop"))["ok"]  # anyone may halt
    st = _reply(srv, 1, _req("command", qdot=[0.0] * 6, dt=TE))
    assert st["error"]["code"] == P.STOPPED and "e-stop" in st["error"]["message"]
    assert _reply(srv, 2, _req("init", **_ideal_init()))["ok"]  # stopped: another may init


def test_init_rejects_unknown_robots_and_q0_beyond_the_strokes(server):
    r = _reply(server, 1, _req("init", robot="scara", q0=[0.0], dt=TE))
    assert r["error"]["code"] == P.INVALID and "unknown robot 'scara'" in r["error"]["message"]
    r = _reply(server, 1, _req("init", robot="spacefab", q0=[0.0] * 5 + [0.2], dt=TE))
    assert r["error"]["code"] == P.INVALID and "q0[5]" in r["error"]["message"]
    r = _reply(server, 1, _req("init", robot="ideal", q0=[0.0] * 12, dt=TE))
    assert r["error"]["code"] == P.INVALID and "not orthonormal" in r["error"]["message"]
    assert server.robot is None


def test_limits_are_enforced_on_every_command(server):
    assert _reply(server, 1, _req("init", robot="spacefab", q0=[0.0] * 6, dt=TE))["ok"]
    fast = [0.5, 0, 0, 0, 0, 0]  # 50x the 10 mm/s speed limit
    r = _reply(server, 1, _req("command", qdot=fast, dt=TE, step=4))
    assert r["ok"] and r["qdot"][0] == pytest.approx(0.01) and r["q"][0] == pytest.approx(5e-4)
    assert r["events"][0]["kind"] == "velocity" and r["events"][0]["step"] == 4
    assert _reply(server, 1, _req("init", robot="spacefab", q0=[0.0] * 6, dt=TE, policy="stop"))[
        "ok"
    ]
    r = _reply(server, 1, _req("command", qdot=fast, dt=TE))
    assert r["ok"] and r["stopped"] and "velocity limit" in r["reason"]
    assert server.last_stop is not None and server.last_stop["cause"] == "limit"


def test_handler_bugs_are_answered_internal_and_logged(server, monkeypatch, caplog):
    assert _reply(server, 1, _req("init", **_ideal_init()))["ok"]

    def broken(*a, **k):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(server.robot.drive, "command", broken)
    r = _reply(server, 1, _req("command", qdot=[0.0] * 6, dt=TE))
    assert r["error"]["code"] == P.INTERNAL and "boom" in r["error"]["message"]
    assert "internal error" in caplog.text
    assert _reply(server, 1, _req("ping"))["ok"]


def test_watchdog_fires_in_process_when_only_invalid_messages_arrive(server):
    """Invalid traffic does not feed the watchdog; the stop lands within the timeout."""
    srv = server
    with LinkClient(srv.url) as c:
        stop = threading.Event()
        t = threading.Thread(
            target=lambda: [
                srv.poll(min(0.01, srv.next_timeout())) for _ in iter(stop.is_set, True)
            ]
        )
        t.start()
        try:
            assert c.request("init", **_ideal_init())["ok"]
            assert c.request("command", qdot=[0.0] * 6, dt=TE)["ok"]
            t_end = time.monotonic() + 4 * TE
            while time.monotonic() < t_end:
                assert c.request("command", qdot=[float("1e9")] * 6, dt=TE)["ok"] is False
                time.sleep(0.002)
        finally:
            stop.set()
            t.join(5)
    last = srv.last_stop
    assert last is not None and last["cause"] == "watchdog"
    assert (1 - WATCHDOG_GUARD_FRACTION) * 2 * TE <= last["latency_s"] <= 2 * TE


# -- over a socket, in another process ---------------------------------------------------


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    log = tmp_path_factory.mktemp("link") / "server.log"
    with ServerProcess(log=log) as proc:
        yield proc
    assert proc.proc.returncode == 0  # SIGTERM: a clean exit


def _scenario(name: str, *over: str):
    sc = load_scenario(name, list(over))
    ctrl, drive = prepare(sc, "qp")
    home, _ = start_poses(sc)
    return sc, ctrl, drive, home


@pytest.mark.parametrize(
    "name,over",
    [("ucm-spiral-straight-7.3", ()), ("ucm-word-6.3", ("robot=ideal", "max_time_s=2"))],
)
def test_a_remote_run_reproduces_the_local_one_bit_for_bit(served, name, over):
    sc, ctrl, local_drive, home = _scenario(name, *over)
    local = run_prepared(sc, ctrl, local_drive)
    sc, ctrl, drive, home = _scenario(name, *over)
    # Unpaced (faster than real time): a long watchdog, so that a scheduling pause of the
    # loaded test machine cannot stop the run; the watchdog has tests of its own.
    with link_drive(
        served.url,
        drive.robot,
        drive.q,
        home,
        sc.dt,
        "saturate",
        watchdog_s=5.0,
        keys=served.client_keys,
    ) as remote:
        rec = run_prepared(sc, ctrl, remote)
        state = remote.state()
        remote.release()
        released = remote.state()
    assert rec.steps == local.steps > 10
    np.testing.assert_array_equal(rec.q, local.q)
    assert rec.metrics()["inside"] == local.metrics()["inside"]
    np.testing.assert_array_equal(state["q"], local_drive.q)
    assert released["stopped"] and released["last_stop"]["cause"] == "release"


def test_interrupted_remote_run_stops_the_remote_robot_and_keeps_the_data(served):
    sc, ctrl, drive, home = _scenario("ucm-spiral-straight-7.3")

    def ctrl_c(step: int, pose):
        if step == 30:
            raise KeyboardInterrupt
        return pose

    with link_drive(
        served.url, drive.robot, drive.q, home, sc.dt, watchdog_s=5.0, keys=served.client_keys
    ) as remote:
        rec = simulate(ctrl, remote, sc.dt, sc.max_time, sc.name, sensor=ctrl_c)
        state = remote.state()
    assert rec.steps == 30 and not rec.completed and rec.reason.startswith("interrupted")
    assert state["stopped"] and state["reason"] == "interrupted"


def _free_port() -> int:
    with socket.socket() as s:  # bind one and close it: nothing listens there
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_refused_init_and_missing_server_are_link_errors(served):
    with pytest.raises(LinkError, match="refused init: invalid: q0"):
        RemoteDrive(served.url, IdealRobot(), np.zeros(3), None, TE, keys=served.client_keys)
    url = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="cannot connect .* connection refused"):
        RemoteDrive(url, IdealRobot(), IdealRobot().neutral(), None, TE, keys=served.client_keys)
    assert time.monotonic() - t0 < 1.0  # refused at once, not after the reply timeout


def test_a_server_that_dies_ends_the_run_with_the_reason(tmp_path):
    sc, ctrl, drive, home = _scenario("ucm-spiral-straight-7.3")
    with ServerProcess(log=tmp_path / "s.log") as proc:
        remote = RemoteDrive(
            proc.url,
            drive.robot,
            drive.q,
            home,
            sc.dt,
            timeout_s=1.0,
            watchdog_s=5.0,
            keys=proc.client_keys,
        )

        def kill_server(step: int, pose):
            if step == 20:
                proc.proc.kill()
                proc.proc.wait(5)
            return pose

        rec = simulate(ctrl, remote, sc.dt, sc.max_time, sc.name, sensor=kill_server)
        remote.close()
    assert rec.steps == 21 and "link lost" in rec.reason


CLIENT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from qpucm.link.client import RemoteDrive
    from qpucm.link.keys import ClientKeys
    from qpucm.robots import load_robot
    robot = load_robot("spacefab")
    keys = ClientKeys.from_files(sys.argv[3], sys.argv[4])
    dt = float(sys.argv[2])
    d = RemoteDrive(sys.argv[1], robot, np.zeros(6), None, dt, realtime=True, keys=keys)
    print("ready", flush=True)
    for k in range(100000):
        d.command(np.full(6, 1e-4 * (-1) ** (k // 50)), d.dt, k)
    """
)


def _kill_test(served, sig: int) -> dict:
    """Start a real-time client process, stop it with ``sig``, return the server's last_stop."""
    keys = served.keys
    args = [CLIENT, served.url, str(TE), str(keys.client_key()), str(keys.server_public)]
    client = subprocess.Popen([sys.executable, "-c", *args], stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout is not None and client.stdout.readline().strip() == "ready"
        with LinkClient(served.url, keys=served.client_keys) as mon:
            t_end = time.monotonic() + 10
            while not mon.request("state")["armed"] and time.monotonic() < t_end:
                time.sleep(0.01)
            time.sleep(5 * TE)  # a few commands at Te
            client.send_signal(sig)
            t_end = time.monotonic() + 10 * TE
            while not (st := mon.request("state"))["stopped"] and time.monotonic() < t_end:
                time.sleep(0.005)
    finally:
        client.kill()
        client.wait(5)
        if client.stdout is not None:
            client.stdout.close()
    assert st["stopped"], st
    return st["last_stop"]


def test_a_killed_client_stops_the_robot_within_2_te(served):
    """SIGKILL: the kernel closes the client's socket; the server stops the robot at once."""
    last = _kill_test(served, signal.SIGKILL)
    print(
        f"\nFIGURE kill -9 client: stop {last['latency_s'] * 1e3:.2f} ms after the last "
        f"command (Te {TE * 1e3:.0f} ms), cause {last['cause']}"
    )
    assert last["cause"] == "connection"
    assert 0.0 <= last["latency_s"] <= 2 * TE


def test_a_frozen_client_is_stopped_by_the_watchdog_within_2_te(served):
    """SIGSTOP: the socket stays open but commands stop; the watchdog stops the robot."""
    last = _kill_test(served, signal.SIGSTOP)
    print(
        f"\nFIGURE frozen client: watchdog stop {last['latency_s'] * 1e3:.2f} ms after the "
        f"last command (timeout 2 Te = {2 * TE * 1e3:.0f} ms)"
    )
    assert last["cause"] == "watchdog"
    assert (1 - WATCHDOG_GUARD_FRACTION) * 2 * TE <= last["latency_s"] <= 2 * TE
    # no release follows: the stop is warned once the grace is over
    t_end = time.monotonic() + RELEASE_GRACE_S + 2.0
    while "WARNING robot stopped (watchdog)" not in served.log.read_text():
        assert time.monotonic() < t_end, served.log.read_text()
        time.sleep(0.05)


def test_serve_cli_rejects_bad_options_in_one_line(capsys):
    assert serve_cli(["--port", "70000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--port: must be in 0..65535" in err


def test_a_server_whose_parent_dies_shuts_down(tmp_path):
    proc = ServerProcess(log=tmp_path / "s.log")
    try:
        assert proc.proc.stdin is not None
        proc.proc.stdin.close()  # what the kernel does when the parent dies
        assert proc.proc.wait(10) == 0
        assert "parent process gone" in (tmp_path / "s.log").read_text()
    finally:
        proc.stop()


# -- the clean end of a run: release ---------------------------------------------------------


def test_release_is_the_owners_and_stops_the_robot_quietly(server, caplog):
    srv = server
    caplog.set_level(logging.INFO, "qpucm.link.server")
    assert _reply(srv, 1, _req("release"))["error"]["code"] == P.NOT_READY
    assert _reply(srv, 1, _req("init", **_ideal_init()))["ok"]
    assert _reply(srv, 1, _req("command", qdot=[0.0] * 6, dt=TE))["ok"]
    assert _reply(srv, 2, _req("release"))["error"]["code"] == P.NOT_OWNER
    r = _reply(srv, 1, _req("release", reason="end of path"))
    assert r["ok"] and r["stopped"] and "end of path" in r["reason"]
    assert srv.last_stop is not None and srv.last_stop["cause"] == "release"
    assert not [x for x in caplog.records if x.levelno >= logging.WARNING], caplog.text
    st = _reply(srv, 1, _req("command", qdot=[0.0] * 6, dt=TE))
    assert st["error"]["code"] == P.STOPPED  # a released robot waits for the next init


def _trip(srv: RobotServer) -> None:
    """Init and command from connection 1, then let the watchdog stop the robot."""
    assert _reply(srv, 1, _req("init", **_ideal_init()))["ok"]
    assert _reply(srv, 1, _req("command", qdot=[0.0] * 6, dt=TE))["ok"]
    t_end = time.monotonic() + 10 * TE
    while not srv.robot.drive.stopped:
        assert time.monotonic() < t_end
        srv.poll(srv.next_timeout())
    assert srv.last_stop["cause"] == "watchdog"


def _warnings(caplog) -> list[str]:
    return [x.getMessage() for x in caplog.records if x.levelno >= logging.WARNING]


def test_a_release_after_a_watchdog_stop_is_the_end_of_a_run_not_a_warning(server, caplog):
    """The simulator's bookkeeping after its last step can outlast 2 Te: the watchdog stops
    the robot on time, and the release that follows says the run ended."""
    srv = server
    _trip(srv)
    assert _reply(srv, 1, _req("release"))["ok"]
    t_end = time.monotonic() + RELEASE_GRACE_S + 0.2
    while time.monotonic() < t_end:
        srv.poll(0.05)
    assert _warnings(caplog) == [] and srv.stats["released_after_watchdog"] == 1


@pytest.mark.parametrize("then", ["command", "nothing", "halt"])
def test_a_watchdog_stop_without_a_release_is_warned(server, caplog, then):
    srv = server
    _trip(srv)
    t0 = time.monotonic()
    if then != "nothing":
        _reply(srv, 1, _req(then, qdot=[0.0] * 6, dt=TE) if then == "command" else _req(then))
    while not _warnings(caplog):
        assert time.monotonic() < t0 + RELEASE_GRACE_S + 0.5
        srv.poll(srv.next_timeout())
    waited = time.monotonic() - t0
    assert _warnings(caplog)[0].startswith("robot stopped (watchdog): watchdog: no valid command")
    # at once after a command or a halt (the run was not over); after the grace otherwise
    assert waited < 0.05 if then != "nothing" else waited >= RELEASE_GRACE_S - 0.05


def test_a_clean_qpucm_run_over_the_link_ends_with_no_watchdog_warning(tmp_path):
    """``qpucm run --link`` as a user runs it (keys from the environment): it completes and
    the server logs its release, and no warning."""
    # The same run in process first: a cold kernel cache compiles here, not in the middle
    # of the linked run (where the watchdog would rightly stop the robot).
    assert run_scenario(load_scenario("ucm-cone", ["Te_s=0.05"])).completed
    log = tmp_path / "server.log"
    with ServerProcess(log=log, extra=("--verbose",)) as proc:
        keys = proc.keys
        env = {
            **os.environ,
            KEY_ENV: str(keys.client_key()),
            SERVER_KEY_ENV: str(keys.server_public),
        }
        run = subprocess.run(
            [sys.executable, "-c", "import sys; from qpucm.cli import main; sys.exit(main())"]
            + ["run", "ucm-cone", "--set", "Te_s=0.05", "--link", proc.url, "--quiet"],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
    text = log.read_text()
    assert run.returncode == 0, (run.stdout, run.stderr, text)
    assert "released" in text, text
    assert " WARNING " not in text, text
