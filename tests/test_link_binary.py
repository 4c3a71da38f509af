"""The link's binary commands (qpucm.link.binary): the same rules as JSON ones, the same
motion, a binary reply only when nothing but q and qdot is to be said, and every broken
frame answered, in process (no socket traffic)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpucm.link import binary as B
from qpucm.link import protocol as P
from qpucm.link.server import RobotServer
from qpucm.robots import IdealRobot

TE = 0.05


def _init(robot: str = "ideal", policy: str = "saturate") -> bytes:
    q0 = IdealRobot().neutral().tolist() if robot == "ideal" else [0.0] * 6
    msg = {"v": P.VERSION, "id": 1, "op": "init", "robot": robot, "q0": q0, "dt": TE,
           "policy": policy}  # fmt: skip
    return json.dumps(msg).encode()


def _json_command(qdot, rid: int = 2, step: int = 0) -> bytes:
    msg = {"v": P.VERSION, "id": rid, "op": "command", "qdot": list(qdot), "dt": TE, "step": step}
    return json.dumps(msg).encode()


@pytest.fixture()
def server():
    srv = RobotServer(insecure=True)
    srv.conns[1] = None  # type: ignore[assignment]  # a fake open connection
    try:
        yield srv
    finally:
        srv.conns.clear()
        srv.close()


def test_init_announces_binary_commands(server):
    reply = server.handle(1, _init())
    assert isinstance(reply, dict) and reply["binary_commands"] is True


def test_a_binary_command_moves_the_robot_as_the_json_one(server):
    qdot = np.array([1e-3, -2e-3, 5e-4, 0.01, -0.02, 0.005])
    server.handle(1, _init())
    by_json = server.handle(1, _json_command(qdot))
    server.handle(1, _init())
    raw = server.handle(1, B.encode_command(2, qdot, TE, 0))
    assert isinstance(raw, bytes) and B.is_reply(raw)
    by_binary = B.decode_reply(raw)
    assert by_binary["id"] == 2 and by_binary["ok"]
    assert np.array_equal(by_binary["q"], np.array(by_json["q"]))  # bit for bit
    assert np.array_equal(by_binary["qdot"], np.array(by_json["qdot"]))


def test_a_limit_event_is_answered_in_json(server):
    assert server.handle(1, _init("spacefab"))["ok"]
    reply = server.handle(1, B.encode_command(2, np.array([0.5, 0, 0, 0, 0, 0]), TE, 4))
    assert isinstance(reply, dict) and reply["ok"]  # the event is text: JSON
    assert reply["events"][0]["kind"] == "velocity" and reply["qdot"][0] == pytest.approx(0.01)


def test_the_owner_rules_hold_for_binary_commands(server):
    reply = server.handle(1, B.encode_command(2, np.zeros(6), TE, 0))
    assert isinstance(reply, dict) and reply["error"]["code"] == P.NOT_READY


def _frame(rid=2, step=0, dt=TE, n=6, qdot=None, tail=b"") -> bytes:
    values = np.zeros(n) if qdot is None else np.asarray(qdot, float)
    head = struct.pack("<4sQqdH", B.COMMAND_MAGIC, rid, step, dt, n)
    return head + values.astype("<f8").tobytes() + tail


@pytest.mark.parametrize(
    ("payload", "code", "words"),
    [
        (B.COMMAND_MAGIC + b"\x00" * 5, P.MALFORMED, "bytes <"),
        (_frame(n=6, qdot=np.zeros(5)), P.MALFORMED, "for n = 6"),
        (_frame(tail=b"\x00"), P.MALFORMED, "for n = 6"),
        (_frame(n=0, qdot=np.zeros(0)), P.MALFORMED, "1 to 64"),
        (_frame(qdot=[0, 0, np.nan, 0, 0, 0]), P.INVALID, "qdot[2]"),
        (_frame(qdot=[0, 0, 0, 0, 2e3, 0]), P.INVALID, "qdot[4]"),
        (_frame(dt=0.0), P.INVALID, "dt:"),
        (_frame(dt=float("inf")), P.INVALID, "dt:"),
        (_frame(step=-2), P.INVALID, "step:"),
        (_frame(rid=2**63), P.INVALID, "id:"),
    ],
    ids=["short", "n-long", "tail", "n-zero", "nan", "huge", "dt-zero", "dt-inf", "step", "id"],
)
def test_a_broken_binary_command_is_refused_naming_the_fault(server, payload, code, words):
    server.handle(1, _init())
    reply = server.handle(1, payload)
    assert isinstance(reply, dict) and not reply["ok"]
    assert reply["error"]["code"] == code and words in reply["error"]["message"]
    still = server.handle(1, B.encode_command(3, np.zeros(6), TE, 1))
    assert isinstance(still, bytes)  # the robot did not stop: the next command runs


def test_a_broken_binary_reply_is_malformed():
    good = B.encode_reply(5, np.arange(12.0), np.arange(6.0))
    assert B.decode_reply(good)["id"] == 5
    for bad in (good[:-1], good + b"\x00", good[:10]):
        with pytest.raises(P.ProtocolError, match="binary reply"):
            B.decode_reply(bad)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])  # fmt: skip
@given(tail=st.binary(max_size=600))
def test_any_frame_after_the_magic_is_answered(server, tail):
    if server.robot is None:
        server.handle(1, _init())
    reply = server.handle(1, B.COMMAND_MAGIC + tail)
    if isinstance(reply, bytes):
        assert B.decode_reply(reply)["ok"]
    else:
        P.encode(reply)  # strict JSON
        assert reply["ok"] or reply["error"]["code"] in (P.MALFORMED, P.INVALID, P.STOPPED)
    assert server.stats.get(P.INTERNAL, 0) == 0
