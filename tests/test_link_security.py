"""The link's keys and connections: key files, refused clients (each logged once), halts
served whatever else is connected, raw TCP tricklers and frozen peers dropped on time, many
connections at once. Everything on 127.0.0.1, every wait bounded."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from qpucm.exceptions import ConfigError, LinkError
from qpucm.link import transport as T
from qpucm.link.cli import keys_main, serve_cli
from qpucm.link.client import LinkClient
from qpucm.link.keys import (
    ClientKeys,
    KeyFolder,
    read_allowed_keys,
    read_key_pair,
    read_public_key,
    write_key_pair,
)
from qpucm.link.server import RobotServer, ServerProcess
from qpucm.robots import IdealRobot

TE = 0.05
#: A raw TCP connection that never completes the handshake is closed within this (s): the
#: handshake timeout plus the slack of a loaded machine.
TRICKLE_DROP_S = T.HANDSHAKE_S + 0.5


# -- key files ------------------------------------------------------------------------------


def test_qpucm_keys_writes_a_0600_pair_and_a_public_key_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / "alice.key"
    assert keys_main(argparse.Namespace(out=str(out), name=None)) == 0
    assert "alice.key.pub" in capsys.readouterr().out
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    pair = read_key_pair(out)
    assert pair.name == "alice" and len(pair.public) == len(pair.secret) == 40
    assert read_public_key(Path(f"{out}.pub")) == pair.public
    assert read_allowed_keys(Path(f"{out}.pub")) == {pair.public: "alice"}
    before = out.read_bytes()
    with pytest.raises(ConfigError, match="OUT: .* exists; key files are never overwritten"):
        keys_main(argparse.Namespace(out=str(out), name=None))
    assert out.read_bytes() == before
    Path(f"{out}.pub").unlink()  # the pair alone blocks a new pair too
    with pytest.raises(ConfigError, match="exists"):
        write_key_pair(out)
    link = tmp_path / "link.key"
    link.symlink_to(tmp_path / "elsewhere.key")  # a dangling symlink is not followed
    with pytest.raises(ConfigError, match="exists"):
        write_key_pair(link)
    assert not (tmp_path / "elsewhere.key").exists()


def test_key_files_are_checked(tmp_path):
    pair_file = tmp_path / "a.key"
    pair = write_key_pair(pair_file)
    os.chmod(pair_file, 0o644)
    with pytest.raises(ConfigError, match="mode 0644: a secret key must be 0600"):
        read_key_pair(pair_file)
    other = write_key_pair(tmp_path / "b.key")
    mixed = tmp_path / "mixed.key"
    mixed.write_text(f"public-key {pair.public.decode()}\nsecret-key {other.secret.decode()}\n")
    os.chmod(mixed, 0o600)
    with pytest.raises(ConfigError, match="does not match the public key"):
        read_key_pair(mixed)
    with pytest.raises(ConfigError, match="--clients: .* holds a secret-key"):
        read_allowed_keys(tmp_path / "b.key")
    bad = tmp_path / "bad.pub"
    for text, match in [
        ("public-key tooshort\n", "40 Z85 characters"),
        ("private-key x\n", "expected 'public-key KEY"),
        ("# only a comment\n", "lists no client key"),
    ]:
        bad.write_text(text)
        with pytest.raises(ConfigError, match=match):
            read_allowed_keys(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        read_public_key(tmp_path / "missing.pub")


def test_a_server_without_keys_is_refused_unless_told_insecure(capsys, caplog):
    with pytest.raises(ConfigError, match="keys: a robot server needs its key pair"):
        RobotServer()
    assert serve_cli(["--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs --keys FILE" in err and "--insecure-no-keys" in err
    assert serve_cli(["--insecure-no-keys", "--host", "0.0.0.0"]) == 2
    assert "binds 127.0.0.1 only" in capsys.readouterr().err
    with caplog.at_level(logging.WARNING, "qpucm.link.server"):
        RobotServer(insecure=True).close()
    assert "serving without keys: any process on this machine may" in caplog.text


# -- a keyed server in a child process --------------------------------------------------------


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("keys")
    keys = KeyFolder.create(folder / "k", ("alice", "bob"))
    write_key_pair(folder / "eve.key")  # a pair the server does not list
    with ServerProcess(log=folder / "server.log", keys=keys, client_name="alice") as proc:
        yield proc
    assert proc.proc.returncode == 0


class _LogTail:
    """The lines a server's log gains from here on."""

    def __init__(self, path: Path) -> None:
        time.sleep(0.3)  # let the lines of earlier tests' connections land first
        self.path = path
        self.start = path.stat().st_size

    def lines(
        self, settle_s: float = 0.3, want: str | tuple[str, ...] = "", within_s: float = 10.0
    ) -> list[str]:
        """The new lines, once one holds ``want`` (or any of several; waiting up to
        ``within_s``: a loaded machine delays the server's write), and ``settle_s`` later (a
        second such line, which must not come, would have landed by then)."""
        wants = (want,) if isinstance(want, str) else want
        deadline = time.monotonic() + within_s
        while want and time.monotonic() < deadline and not _holding(self._read(), wants):
            time.sleep(0.05)
        time.sleep(settle_s)
        return self._read()

    def _read(self) -> list[str]:
        with open(self.path, "rb") as f:
            f.seek(self.start)
            return f.read().decode().splitlines()


def _holding(lines: list[str], wants: tuple[str, ...]) -> list[str]:
    return [x for x in lines if any(w in x for w in wants)]


#: The server's two lines for a failed handshake: a refusal it can name, and a peer that
#: hung up first (a keyless client may, in a race of the two ends' I/O threads).
REFUSED, HUNG_UP = "refused a connection", "a connection ended during its handshake"


def _eve(keyed) -> ClientKeys:
    return ClientKeys(
        read_key_pair(keyed.keys.folder.parent / "eve.key"), keyed.client_keys.server_public
    )


@pytest.mark.parametrize(
    "who,client_says,server_says",
    [
        ("no key", "has no key", "the two ends differ in security: one has CURVE keys"),
        ("unlisted key", "refused this client's key", "is not in the allowed clients (2 keys)"),
        ("wrong server key", "a wrong server public key", "holds a wrong server public key"),
    ],
)
def test_a_client_without_a_listed_key_is_refused_and_logged_once(
    keyed, who, client_says, server_says
):
    tail = _LogTail(keyed.log)
    keys = {
        "no key": None,
        "unlisted key": _eve(keyed),
        "wrong server key": ClientKeys(keyed.keys.client_keys("bob").pair, _eve(keyed).pair.public),
    }[who]
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=f"cannot connect to the robot server .*{client_says}"):
        LinkClient(keyed.url, timeout=3.0, keys=keys)
    refused_s = time.monotonic() - t0
    wants = (REFUSED, HUNG_UP) if who == "no key" else (REFUSED,)
    lines = _holding(tail.lines(want=wants), wants)
    print(f"\nFIGURE {who}: refused in {refused_s * 1e3:.1f} ms; server: {lines}")
    assert len(lines) == 1 and " WARNING " in lines[0]
    assert server_says in lines[0] or (who == "no key" and _names_the_hang_up(lines[0]))
    with LinkClient(keyed.url, keys=keyed.client_keys) as c:  # the server serves on
        assert c.request("ping")["ok"]


def _names_the_hang_up(line: str) -> bool:
    return HUNG_UP in line and "a client without CURVE keys" in line


def test_keyless_clients_are_each_logged_once_and_the_mismatch_is_named(keyed):
    """Each keyless client gets one WARNING line: the mismatch when the server's engine read
    the client's greeting, else the hang-up that says what it may mean (the race between
    the two ends' I/O threads; 78 of 200 in one process here). Bounded: 30 clients."""
    named = hung_up = tried = 0
    while named < 3 and tried < 30:
        tried += 1
        tail = _LogTail(keyed.log)
        with pytest.raises(LinkError, match="has no key"):
            LinkClient(keyed.url, timeout=3.0, keys=None)
        lines = _holding(tail.lines(want=(REFUSED, HUNG_UP)), (REFUSED, HUNG_UP))
        assert len(lines) == 1 and " WARNING " in lines[0], lines
        named += "the two ends differ in security" in lines[0]
        hung_up += _names_the_hang_up(lines[0])
    print(f"\nFIGURE keyless clients: {named} named the mismatch, {hung_up} hung up first")
    assert named == 3 and named + hung_up == tried


def _drive(keyed, name: str = "alice") -> LinkClient:
    """A client that owns a moving robot (a long watchdog: only a halt stops it)."""
    c = LinkClient(keyed.url, keys=keyed.keys.client_keys(name))
    q0 = IdealRobot().neutral().tolist()
    assert c.request("init", robot="ideal", q0=q0, dt=TE, watchdog_s=10.0)["ok"]
    assert c.request("command", qdot=[1e-3] + [0.0] * 5, dt=TE)["ok"]
    return c


def test_with_16_idle_connections_a_17th_halts_the_robot_within_2_te(keyed):
    """The trial's defect: 16 silent connections held every slot and a 17th's halt went
    unanswered. Here 16 raw TCP sockets and 16 keyed clients sit idle; a fresh keyed
    connection's halt (its handshake included) is answered within 2 Te."""
    owner = _drive(keyed)
    port = int(keyed.url.rsplit(":", 1)[1])
    raw = [socket.create_connection(("127.0.0.1", port), 2) for _ in range(16)]
    idle = [LinkClient(keyed.url, keys=keyed.keys.client_keys("bob")) for _ in range(16)]
    try:
        t0 = time.perf_counter()
        with LinkClient(keyed.url, keys=keyed.keys.client_keys("bob")) as stopper:
            t1 = time.perf_counter()
            reply = stopper.request("halt", reason="e-stop")
            t2 = time.perf_counter()
        state = owner.request("state")
    finally:
        for s in raw:
            s.close()
        for c in idle:
            c.close()
        owner.close()
    print(
        f"\nFIGURE halt with 16 raw + 16 keyed idle connections: connect + CURVE handshake "
        f"{(t1 - t0) * 1e3:.2f} ms, halt round trip {(t2 - t1) * 1e3:.2f} ms (2 Te = "
        f"{2 * TE * 1e3:.0f} ms)"
    )
    assert reply["ok"] and reply["stopped"] and state["stopped"]
    assert state["last_stop"]["cause"] == "halt" and state["reason"] == "e-stop"
    assert t2 - t0 <= 2 * TE


def test_a_trickling_raw_tcp_client_is_dropped_within_the_handshake_timeout(keyed):
    """A raw TCP client sending one byte every 4 s never completes ZMTP's handshake: the
    server closes it after HANDSHAKE_S (2 s), before its second byte."""
    tail = _LogTail(keyed.log)
    port = int(keyed.url.rsplit(":", 1)[1])
    sent = 0
    with socket.create_connection(("127.0.0.1", port), 2) as s:
        t0 = time.monotonic()
        dropped = None
        for _ in range(3):  # bounded: three bytes at most, 4 s apart
            s.sendall(b"\xff")  # the first byte of a ZMTP greeting
            sent += 1
            dropped = _closed_within(s, 4.0)
            if dropped:
                break
        drop_s = time.monotonic() - t0
    lines = _holding(tail.lines(want=REFUSED), (REFUSED,))
    print(f"\nFIGURE trickler: dropped after {drop_s:.3f} s and {sent} byte(s); server: {lines}")
    assert dropped and sent == 1
    assert T.HANDSHAKE_S - 0.1 <= drop_s <= TRICKLE_DROP_S
    assert (
        len(lines) == 1 and "no completed handshake within 2 s (not a ZeroMQ client?)" in lines[0]
    )


def _closed_within(s: socket.socket, seconds: float) -> bool:
    """True when the peer closes ``s`` within ``seconds`` (the greeting it sends is read)."""
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        s.settimeout(left)
        try:
            if not s.recv(4096):
                return True
        except TimeoutError:
            return False
        except ConnectionResetError:
            return True
    return False


def test_fifty_connections_at_once_are_all_served(keyed):
    clients = []
    try:
        for k in range(50):
            clients.append(
                LinkClient(keyed.url, keys=keyed.keys.client_keys(("alice", "bob")[k % 2]))
            )
        for c in clients:  # all open at once; pipelined, then read
            c.send_raw(b'{"v":2,"id":7,"op":"ping"}')
        replies = [c.receive() for c in clients]
        stats = clients[0].request("stats")["stats"]
    finally:
        for c in clients:
            c.close()
    assert all(r["ok"] and r["id"] == 7 for r in replies)
    assert stats["connections"] >= 50


FROZEN = textwrap.dedent(
    """
    import sys, time
    from qpucm.link.client import LinkClient
    from qpucm.link.keys import ClientKeys
    c = LinkClient(sys.argv[1], keys=ClientKeys.from_files(sys.argv[2], sys.argv[3]))
    assert c.request("ping")["ok"]
    print("ready", flush=True)
    time.sleep(60)
    """
)


def test_an_idle_client_stays_and_a_frozen_one_is_dropped_by_the_heartbeat(keyed):
    """Heartbeats, not slots: an idle live client keeps its connection past the heartbeat
    timeout (its ZeroMQ answers the PINGs); a frozen process's connection is closed."""
    keys = keyed.keys
    args = [keyed.url, str(keys.client_key("bob")), str(keys.server_public)]
    frozen = subprocess.Popen(
        [sys.executable, "-c", FROZEN, *args], stdout=subprocess.PIPE, text=True
    )
    try:
        with LinkClient(keyed.url, keys=keyed.client_keys) as idle:
            assert frozen.stdout is not None and frozen.stdout.readline().strip() == "ready"
            before = idle.request("stats")["stats"].get("disconnects", 0)
            frozen.send_signal(signal.SIGSTOP)
            t0 = time.monotonic()
            limit = T.HEARTBEAT_IVL_S + T.HEARTBEAT_TIMEOUT_S + 1.0
            while idle.request("stats")["stats"].get("disconnects", 0) == before:
                assert time.monotonic() - t0 < limit, "the frozen client was not dropped"
                time.sleep(0.1)
            dropped_s = time.monotonic() - t0
            time.sleep(max(0.0, T.HEARTBEAT_TIMEOUT_S + 0.5 - dropped_s))
            assert idle.request("ping")["ok"]  # silent for > the heartbeat timeout, still in
    finally:
        frozen.kill()
        frozen.wait(5)
        if frozen.stdout is not None:
            frozen.stdout.close()
    print(f"\nFIGURE frozen client's connection dropped {dropped_s:.2f} s after SIGSTOP")
    assert T.HEARTBEAT_TIMEOUT_S - 0.1 <= dropped_s


def test_any_keyed_client_may_halt_but_only_the_owner_drives_or_releases(keyed):
    owner = _drive(keyed)
    try:
        with LinkClient(keyed.url, keys=keyed.keys.client_keys("bob")) as other:
            cmd = other.request("command", qdot=[0.0] * 6, dt=TE)
            rel = other.request("release")
            assert (
                other.request("init", robot="ideal", q0=[0.0] * 6, dt=TE)["error"]["code"] == "busy"
            )
            assert other.request("halt", reason="bob stops it")["ok"]
    finally:
        owner.close()
    assert cmd["error"]["code"] == rel["error"]["code"] == "not_owner"
