"""The fuzzer: >= 10,000 invalid messages at the robot server over keyed ZeroMQ connections,
raw TCP bytes where ZeroMQ's greeting belongs, and hypothesis on the message handler."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpucm.link import protocol as P
from qpucm.link.client import LinkClient
from qpucm.link.server import RobotServer, ServerProcess
from qpucm.robots import Drive, load_robot

TE = 0.05
N_FUZZ = 10_000


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    log = tmp_path_factory.mktemp("fuzz") / "server.log"
    with ServerProcess(log=log) as proc:
        yield proc
    assert proc.proc.returncode == 0


def _raw_tcp(url: str, data: bytes) -> None:
    """Send ``data`` over a plain TCP connection to the server and hang up."""
    port = int(url.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), 2) as s:
        s.sendall(data)


# -- the 10,000-message fuzzer ------------------------------------------------------------

VALID_CMD = {"v": 2, "id": 1, "op": "command", "qdot": [1e-4, 0, 0, 0, 0, 0], "dt": TE}


def _junk(rng: np.random.Generator) -> object:
    """A random JSON value of a wrong type for any field."""
    choices = [
        lambda: int(rng.integers(-(2**40), 2**40)),
        lambda: float(rng.standard_normal() * 10.0 ** rng.integers(-300, 300)),
        lambda: "".join(chr(int(c)) for c in rng.integers(32, 0x2FF, rng.integers(0, 12))),
        lambda: None,
        lambda: bool(rng.integers(2)),
        lambda: [float(x) for x in rng.standard_normal(rng.integers(0, 9))],
        lambda: {"R": [[1, 0, 0]], "p": "x"},
        lambda: [[0.0] * 3] * int(rng.integers(1, 4)),
    ]
    return choices[int(rng.integers(len(choices)))]()


BAD_INIT = {
    "robot": "r2d2",
    "q0": [1.0] * 6,  # beyond the strokes
    "dt": 1e3,
    "policy": "yolo",
    "home_pose": {"R": [[0] * 3] * 3, "p": [0] * 3},
    "watchdog_s": -1,
}


def _bad_message(rng: np.random.Generator) -> tuple[str, bytes]:
    """(kind, payload) of one invalid message (one frame, invalid content)."""
    kind = int(rng.integers(12))
    if kind == 0:
        return "random-bytes", rng.bytes(int(rng.integers(1, 300)))
    if kind == 1:
        junk = _junk(rng)
        kind_name = "junk-object" if isinstance(junk, dict) else "not-object"
        return kind_name, json.dumps(junk).encode()
    if kind == 2:
        v = [0, 1, 3, 99, "2", None, True, 1.5, -1][int(rng.integers(9))]
        return "version", json.dumps({**VALID_CMD, "v": v}).encode()
    if kind == 3:
        lit = ["NaN", "Infinity", "-Infinity", "1e999", "-1e400"][int(rng.integers(5))]
        body = json.dumps(VALID_CMD).replace("0.0001", lit, 1)
        return "nan-inf", body.encode()
    if kind == 4:  # out of range
        field, value = [
            ("qdot", [10.0 ** float(rng.uniform(3.1, 300))] * 6),
            ("dt", 0.0),
            ("dt", -TE),
            ("dt", 11.0),
            ("step", -7),
            ("id", -1),
            ("qdot", [0.0] * int(rng.integers(7, 80))),
        ][int(rng.integers(7))]
        return "out-of-range", json.dumps({**VALID_CMD, field: value}).encode()
    if kind == 5:  # wrong types
        field = ["qdot", "dt", "step", "id", "op"][int(rng.integers(5))]
        return "wrong-type", json.dumps({**VALID_CMD, field: _junk(rng)}).encode()
    if kind == 6:
        msg = dict(VALID_CMD)
        del msg[list(msg)[int(rng.integers(len(msg)))]]
        return "missing-field", json.dumps(msg).encode()
    if kind == 7:
        return "extra-field", json.dumps({**VALID_CMD, "x" + str(rng.integers(9)): 1}).encode()
    if kind == 8:  # init with a bad field
        init = {"v": 2, "id": 2, "op": "init", "robot": "spacefab", "q0": [0.0] * 6, "dt": TE}
        field = ["robot", "q0", "dt", "policy", "home_pose", "watchdog_s"][int(rng.integers(6))]
        init[field] = _junk(rng) if rng.integers(2) else BAD_INIT[field]
        return "bad-init", json.dumps(init).encode()
    if kind == 9:  # byte flips of a valid command
        data = bytearray(json.dumps(VALID_CMD).encode())
        for i in rng.integers(0, len(data), int(rng.integers(1, 4))):
            data[i] = int(rng.integers(256))
        return "mutated", bytes(data)
    if kind == 10:  # a valid command from a connection that does not own the robot
        return "not-owner", json.dumps(VALID_CMD).encode()
    deep = int(rng.integers(9, 2000))
    return "deep", b'{"v":2,"id":1,"op":"ping","x":' + b"[" * deep + b"]" * deep + b"}"


class _Fuzzer:
    """Sends fuzz over one keyed connection at a time, reconnecting after the server drops
    one (an oversized message)."""

    def __init__(self, served: ServerProcess) -> None:
        self.served = served
        self.conn: LinkClient | None = None
        self.counts: dict[str, int] = {}
        self.sent = 0

    def client(self) -> LinkClient:
        if self.conn is None:
            self.conn = LinkClient(self.served.url, timeout=5.0, keys=self.served.client_keys)
        return self.conn

    def hang_up(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.sent += 1

    def message(self, kind: str, *frames: bytes) -> dict:
        c = self.client()
        c.send_raw(*frames)
        reply = c.receive()
        self.count(kind)
        return reply

    def oversized(self, rng: np.random.Generator) -> None:
        """A message over MAX_FRAME: the server's ZeroMQ closes the connection (no reply)."""
        c = self.client()
        monitor = c.sock.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        try:
            c.send_raw(rng.bytes(int(rng.integers(P.MAX_FRAME + 1, 4 * P.MAX_FRAME))))
            assert monitor.poll(5000), "the server should close this connection"
        finally:
            c.sock.disable_monitor()
            monitor.close(0)
        self.hang_up()
        self.count("oversized")

    def raw(self, rng: np.random.Generator) -> None:
        """Raw TCP bytes where ZeroMQ's greeting belongs (sometimes a greeting's start)."""
        head = b"\xff" + bytes(8) + b"\x7f" if rng.integers(2) else b""
        _raw_tcp(self.served.url, head + rng.bytes(int(rng.integers(1, 200))))
        self.count("raw-tcp")


def _check_reply(kind: str, reply: dict) -> None:
    assert reply["v"] == P.VERSION and isinstance(reply["ok"], bool), reply
    if kind == "mutated":  # a flip may leave a valid command: from a non-owner, still refused
        assert reply["ok"] is False or reply.get("server") == "qpucm"
        return
    assert reply["ok"] is False, (kind, reply)
    code = reply["error"]["code"]
    expected = {
        "nan-inf": {P.MALFORMED},
        "version": {P.VERSION_MISMATCH},
        "deep": {P.MALFORMED},
        "not-owner": {P.NOT_OWNER},
        "not-object": {P.MALFORMED},
        "empty": {P.MALFORMED},
        "multipart": {P.MALFORMED},
    }.get(kind)
    assert code != P.INTERNAL, reply
    assert expected is None or code in expected, (kind, reply)


def test_ten_thousand_fuzzed_messages_are_all_rejected_or_handled(served):
    rng = np.random.default_rng(20240607)
    owner = LinkClient(served.url, keys=served.client_keys)
    init = {"robot": "spacefab", "q0": [0.0] * 6, "dt": TE, "watchdog_s": 10.0}
    assert owner.request("init", **init)["ok"]
    twin = Drive(load_robot("spacefab"), np.zeros(6))  # the same commands, locally
    kstep = _Fuzzer(served)
    t0 = time.perf_counter()
    k = 0
    try:
        while kstep.sent < N_FUZZ:
            roll = rng.random()
            if roll < 0.005:
                kstep.oversized(rng)
            elif roll < 0.01:
                kstep.raw(rng)
            elif roll < 0.02:
                _check_reply("empty", kstep.message("empty", b""))
            elif roll < 0.03:
                parts = [rng.bytes(int(rng.integers(0, 40))) for _ in range(rng.integers(2, 5))]
                _check_reply("multipart", kstep.message("multipart", *parts))
            else:
                kind, payload = _bad_message(rng)
                _check_reply(kind, kstep.message(kind, payload))
            if kstep.sent % 100 == 0:  # the owner keeps driving; only its commands move the robot
                qdot = 1e-4 * np.array([1, -1, 1, -1, 1, -1]) * (-1) ** (k // 20)
                r = owner.request("command", qdot=qdot.tolist(), dt=TE, step=k)
                ref = twin.command(qdot, TE, k)
                assert r["ok"] and not r["stopped"], r
                np.testing.assert_array_equal(r["q"], ref.q)
                k += 1
        wall = time.perf_counter() - t0
        stats = owner.request("stats")["stats"]
        final = owner.request("command", qdot=[0.0] * 6, dt=TE, step=k)
    finally:
        kstep.hang_up()
        owner.close()
    print(
        f"\nFIGURE fuzz: {kstep.sent} fuzzed messages in {wall:.2f} s "
        f"({kstep.sent / wall:.0f}/s), {k} interleaved valid commands; by kind {kstep.counts}; "
        f"server counters {stats}"
    )
    assert kstep.sent >= N_FUZZ and wall < 60.0
    assert stats.get(P.INTERNAL, 0) == 0
    replied = kstep.sent - kstep.counts["oversized"] - kstep.counts["raw-tcp"]
    assert stats["received"] >= replied + k  # every message reached the handler
    assert stats["disconnects"] >= kstep.counts["oversized"] + kstep.counts["raw-tcp"]
    assert final["ok"] and served.alive()


# -- hypothesis on the handler (in process) and over the socket ---------------------------

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.text(max_size=8)
    | st.floats(allow_nan=False, allow_infinity=False),
    lambda inner: (
        st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner, max_size=6)
    ),
    max_leaves=20,
)
near_valid = st.fixed_dictionaries(
    {
        "v": st.sampled_from([1, 1, 1, 2, "1"]),
        "id": st.integers(-2, 2**64),
        "op": st.sampled_from(list(P.OPS) + ["fly"]),
    },
    optional={
        "qdot": st.lists(st.floats(allow_nan=False), max_size=8) | json_values,
        "dt": st.floats(allow_nan=False) | json_values,
        "step": json_values,
        "robot": st.sampled_from(["ideal", "spacefab", "panda", "x"]) | json_values,
        "q0": st.lists(st.floats(-1, 1), max_size=13),
        "policy": json_values,
        "reason": json_values,
        "home_pose": json_values,
    },
)


@pytest.fixture(scope="module")
def handler():
    srv = RobotServer(insecure=True)
    srv.conns[1] = None  # type: ignore[assignment]  # a fake open connection, owner-to-be
    yield srv
    srv.conns.clear()
    srv.close()


def _encodable(reply: dict) -> None:
    assert isinstance(reply["ok"], bool) and reply["v"] == P.VERSION
    P.encode(reply)  # strict JSON, within the size limit


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=near_valid | json_values)
def test_the_handler_answers_any_json_message(handler, msg):
    try:
        payload = json.dumps(msg).encode()
    except (ValueError, OverflowError):
        return
    _encodable(handler.handle(1, payload))
    assert handler.stats.get(P.INTERNAL, 0) == 0


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400))
def test_the_handler_answers_any_bytes(handler, data):
    reply = handler.handle(1, data)
    _encodable(reply)
    assert handler.stats.get(P.INTERNAL, 0) == 0


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.binary(min_size=1, max_size=200), as_message=st.booleans())
def test_the_server_stays_alive_under_hypothesis_bytes(served, data, as_message):
    if as_message:  # bytes as one message over a keyed connection: one reply
        with LinkClient(served.url, timeout=5.0, keys=served.client_keys) as c:
            c.send_raw(data)
            _encodable(c.receive())
    else:  # raw bytes over TCP, where ZeroMQ's greeting belongs; then hang up
        _raw_tcp(served.url, data)
    with LinkClient(served.url, timeout=5.0, keys=served.client_keys) as c:
        assert c.request("ping")["ok"]
