"""Attacks: >= 10,000 fuzzed messages at the robot server; hypothesis on the message handler,
on scenario files and on random tools, incisions and paths."""

from __future__ import annotations

import copy
import json
import math
import socket
import time

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from qpucm.controllers.base import Gains
from qpucm.controllers.paper import PaperController
from qpucm.controllers.qp import QPController
from qpucm.exceptions import GeometryError, QpucmError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose, so3_exp
from qpucm.geometry.tools import ArcTool, StraightTool
from qpucm.link import protocol as P
from qpucm.link.client import LinkClient
from qpucm.link.server import RobotServer, ServerProcess
from qpucm.robots import Drive, IdealRobot, load_robot
from qpucm.scenarios import load_scenario, load_spec, parse_scenario
from qpucm.scenarios.model import TOP_KEYS
from qpucm.scenarios.runner import run_scenario
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.lateral import LateralTask

TE = 0.05
N_FUZZ = 10_000


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    log = tmp_path_factory.mktemp("fuzz") / "server.log"
    with ServerProcess(log=log) as proc:
        yield proc
    assert proc.proc.returncode == 0


# -- the 10,000-message socket fuzzer -----------------------------------------------------

VALID_CMD = {"v": 1, "id": 1, "op": "command", "qdot": [1e-4, 0, 0, 0, 0, 0], "dt": TE}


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
    """(kind, payload) of one invalid message (valid frame, invalid content)."""
    kind = int(rng.integers(12))
    if kind == 0:
        return "random-bytes", rng.bytes(int(rng.integers(1, 300)))
    if kind == 1:
        junk = _junk(rng)
        kind_name = "junk-object" if isinstance(junk, dict) else "not-object"
        return kind_name, json.dumps(junk).encode()
    if kind == 2:
        v = [0, 2, 99, "1", None, True, 1.5, -1][int(rng.integers(8))]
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
        init = {"v": 1, "id": 2, "op": "init", "robot": "spacefab", "q0": [0.0] * 6, "dt": TE}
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
    return "deep", b'{"v":1,"id":1,"op":"ping","x":' + b"[" * deep + b"]" * deep + b"}"


class _Fuzzer:
    """Sends fuzz over one connection at a time, reconnecting when the server hangs up."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.conn: LinkClient | None = None
        self.counts: dict[str, int] = {}
        self.sent = 0

    def client(self) -> LinkClient:
        if self.conn is None:
            self.conn = LinkClient(self.url, timeout=5.0)
        return self.conn

    def hang_up(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.sent += 1

    def framed(self, kind: str, payload: bytes) -> dict:
        c = self.client()
        c.send_raw(P.HEADER.pack(len(payload)) + payload)
        reply = c.receive()
        self.count(kind)
        return reply

    def oversized(self, rng: np.random.Generator) -> dict:
        c = self.client()
        n = int(rng.integers(P.MAX_FRAME + 1, 2**32))
        c.send_raw(P.HEADER.pack(n) + rng.bytes(int(rng.integers(0, 64))))
        reply = c.receive()
        self._expect_close(c)
        self.count("oversized")
        return reply

    def truncated(self, rng: np.random.Generator) -> None:
        c = self.client()
        payload = json.dumps(VALID_CMD).encode()
        cut = int(rng.integers(0, len(payload)))
        c.send_raw((P.HEADER.pack(len(payload)) + payload)[: 1 + cut])
        c.sock.shutdown(socket.SHUT_WR)
        self._expect_close(c)
        self.count("truncated")

    def _expect_close(self, c: LinkClient) -> None:
        c.sock.settimeout(5.0)
        assert c.sock.recv(1) == b"", "the server should close this connection"
        self.hang_up()


def _check_reply(kind: str, reply: dict) -> None:
    assert reply["v"] == 1 and isinstance(reply["ok"], bool), reply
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
    }.get(kind)
    assert code != P.INTERNAL, reply
    assert expected is None or code in expected, (kind, reply)


def test_ten_thousand_fuzzed_messages_are_all_rejected_or_handled(served):
    rng = np.random.default_rng(20240607)
    owner = LinkClient(served.url)
    init = {"robot": "spacefab", "q0": [0.0] * 6, "dt": TE, "watchdog_s": 10.0}
    assert owner.request("init", **init)["ok"]
    twin = Drive(load_robot("spacefab"), np.zeros(6))  # the same commands, locally
    fz = _Fuzzer(served.url)
    t0 = time.perf_counter()
    k = 0
    try:
        while fz.sent < N_FUZZ:
            roll = rng.random()
            if roll < 0.01:
                _check_reply("oversized", fz.oversized(rng))
            elif roll < 0.02:
                fz.truncated(rng)
            elif roll < 0.03:
                _check_reply("empty", fz.framed("empty", b""))
            else:
                kind, payload = _bad_message(rng)
                _check_reply(kind, fz.framed(kind, payload))
            if fz.sent % 100 == 0:  # the owner keeps driving; only its commands move the robot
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
        fz.hang_up()
        owner.close()
    print(
        f"\nFIGURE fuzz: {fz.sent} fuzzed messages in {wall:.2f} s "
        f"({fz.sent / wall:.0f}/s), {k} interleaved valid commands; by kind {fz.counts}; "
        f"server counters {stats}"
    )
    assert fz.sent >= N_FUZZ and wall < 30.0
    assert stats.get(P.INTERNAL, 0) == 0
    assert stats["truncated"] >= fz.counts["truncated"]
    assert stats[P.OVERSIZED] >= fz.counts["oversized"]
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
    srv = RobotServer()
    srv.conns[1] = None  # type: ignore[assignment]  # a fake open connection, owner-to-be
    yield srv
    srv.conns.clear()
    srv.close()


def _encodable(reply: dict) -> None:
    assert isinstance(reply["ok"], bool) and reply["v"] == 1
    P.frame(reply)  # strict JSON, within the size limit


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
@given(data=st.binary(min_size=1, max_size=200), framed=st.booleans())
def test_the_server_stays_alive_under_hypothesis_bytes(served, data, framed):
    with LinkClient(served.url, timeout=5.0) as c:
        if framed:
            c.send_raw(P.HEADER.pack(len(data)) + data)
            _encodable(c.receive())
        else:  # raw bytes: a frame, a cut frame or an oversized header; then hang up
            c.send_raw(data)
    with LinkClient(served.url, timeout=5.0) as c:
        assert c.request("ping")["ok"]


# -- random scenario files: accepted, or exactly one qpucm error --------------------------

BASE = [load_spec(n) for n in ("ucm-word-6.3", "rcm-helix-6.2", "outside-6.1")]
KEYS = [*TOP_KEYS, "bogus"]  # every top-level key, and one that is not
SUB = [
    "type",
    "length_mm",
    "radius_mm",
    "shaft_length_mm",
    "arc_angle_deg",
    "d_min_mm",
    "d_max_mm",
    "d_cri_mm",
    "mode",
    "normal",
    "centre_mm",
    "entry_mm",
    "turns",
    "pitch_mm",
    "phase",
    "lambda",
    "beta",
    "margin_mm",
    "ucm_form",
    "points_mm",
    "x",
]
values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.text(max_size=10)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from(["line", "helix", "arc", "straight", "ucm", "rcm", "inside", "qp"]),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(SUB), inner, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def scenario_texts(draw) -> str:
    if draw(st.integers(0, 9)) == 0:  # raw text: bad YAML, not a mapping, ...
        return draw(st.text(max_size=60))
    spec = copy.deepcopy(draw(st.sampled_from(BASE)))
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(KEYS))
        if isinstance(spec.get(key), dict) and draw(st.booleans()):
            spec[key][draw(st.sampled_from(SUB))] = draw(values)  # one field of a section
        elif draw(st.booleans()):
            spec[key] = draw(values)
        else:
            spec.pop(key, None)
    return yaml.safe_dump(spec, allow_unicode=True)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=scenario_texts())
def test_random_scenario_files_load_or_raise_one_qpucm_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("sc") / "random.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        load_scenario(str(path))
    except QpucmError as err:
        assert str(err).strip()  # a message, on one line once the CLI joins it


# -- random tools, incisions, paths: no NaN, hard constraints where feasible ---------------

tools = st.one_of(
    st.builds(StraightTool, st.floats(0.02, 0.1)),
    st.builds(ArcTool, st.floats(0.0, 0.06), st.floats(0.005, 0.05), st.floats(0.1, 1.5)),
)


rotvecs = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)
points = st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(tool=tools, x=points)
def test_closest_point_is_finite_and_no_farther_than_the_ends(tool, x):
    cp = tool.closest_point(x)
    assert np.all(np.isfinite(cp.point)) and np.all(np.isfinite(cp.tangent))
    dist = np.linalg.norm(x - cp.point)
    for s in np.linspace(0.0, tool.length, 41):
        assert dist <= np.linalg.norm(x - tool.point(s)) + 1e-9


@settings(max_examples=300, deadline=None)
@given(tool=tools, w=rotvecs, p=points, s=st.floats(0.0, 1.0), off=points)
def test_jacobians_are_finite_or_a_geometry_error(tool, w, p, s, off):
    pose = Pose(so3_exp(w), p)
    centre = pose.act(tool.point(s * tool.length) + 0.02 * off)  # within 2 mm of the tool
    snap = snapshot(pose, tool, Incision(centre, np.array([0.0, 0.0, -1.0]), "rcm"))
    assert math.isfinite(snap.lateral)
    for jac in (LateralTask().jacobian, AlignmentTask().jacobian):
        try:
            L = jac(snap)
        except GeometryError:
            continue
        assert np.all(np.isfinite(L))


def _controller_case(tool, s: float, offset, tilt, mode: str):
    """A pose with the incision near the tool point at ``s`` (fraction of the length; past
    1, beyond the tip along its tangent), and an incision."""
    inc = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), mode, 1e-3, 1.25e-3, 1.5e-3)
    R = so3_exp(tilt)
    L = tool.length
    x_e = tool.point(min(s, 1.0) * L) + max(0.0, s - 1.0) * L * tool.tangent(L) + offset
    return Pose(R, inc.centre - R @ x_e), inc


@settings(max_examples=200, deadline=None)
@given(
    tool=tools,
    s=st.floats(0.05, 1.2),
    off=st.lists(st.floats(-2e-3, 2e-3), min_size=3, max_size=3).map(np.array),
    tilt=rotvecs,
    mode=st.sampled_from(["rcm", "ucm"]),
    which=st.sampled_from(["paper", "qp"]),
)
def test_controllers_never_return_nan(tool, s, off, tilt, mode, which):
    from qpucm.scenarios.paths_spec import path_from_spec as build_path

    pose, inc = _controller_case(tool, s, off, tilt, mode)
    path = build_path({"type": "helix", "entry_mm": 5, "radius_mm": 1, "turns": 1})
    robot = IdealRobot()
    cls = PaperController if which == "paper" else QPController
    ctrl = cls(robot, tool, inc, path, Gains(), phase="inside")
    rec = ctrl.step(robot.configuration(pose))
    assert np.all(np.isfinite(rec.qdot)) and np.all(np.isfinite(rec.twist))
    assert not rec.stop or rec.reason  # a stop always says why


@st.composite
def random_ucm_scenarios(draw) -> dict:
    straight = draw(st.booleans())
    tool = (
        {"type": "straight", "length_mm": draw(st.floats(40, 80))}
        if straight
        else {
            "type": "arc",
            "shaft_length_mm": draw(st.floats(30, 50)),
            "radius_mm": draw(st.floats(12, 30)),
            "arc_angle_deg": draw(st.floats(10, 60)),
        }
    )
    d_max = draw(st.floats(0.5, 2.0))
    path = draw(
        st.sampled_from(
            [
                {
                    "type": "helix",
                    "entry_mm": draw(st.floats(8, 20)),
                    "radius_mm": draw(st.floats(0.5, 2)),
                    "pitch_mm": 1,
                    "turns": 1,
                },
                {
                    "type": "spiral",
                    "start_mm": [0, 0, -draw(st.floats(8, 20))],
                    "r_max_mm": draw(st.floats(0.5, 2.5)),
                    "turns": 1,
                },
                {
                    "type": "line",
                    "entry_mm": 5,
                    "length_mm": draw(st.floats(1, 5)),
                    "direction": [draw(st.floats(-1, 1)), draw(st.floats(-1, 1)), -1],
                },
            ]
        )
    )
    return {
        "name": "random",
        "robot": "ideal",
        "controller": "qp",
        "Te_s": 0.01,
        "max_time_s": 1.5,
        "tool": tool,
        "path": path,
        "start": {"phase": "inside"},
        "incision": {
            "mode": "ucm",
            "d_min_mm": 0.8 * d_max,
            "d_max_mm": d_max,
            "d_cri_mm": 1.2 * d_max,
        },
        "gains": {"lambda": draw(st.floats(0.1, 10)), "v_tis_mm_s": draw(st.floats(1, 4))},
        "qp": {"ucm_form": draw(st.sampled_from(["polyhedral", "damper", "soc"]))},
    }


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=random_ucm_scenarios())
def test_qp_keeps_ucm_on_short_random_runs(spec):
    try:
        sc = parse_scenario(spec)
    except QpucmError:
        assume(False)  # e.g. a tool too short for that path: not a feasible problem
        return
    rec = run_scenario(sc)
    m = rec.metrics()
    feasible = rec.completed or rec.reason.startswith("time limit")
    assert np.all(np.isfinite(rec.q)) and np.all(np.isfinite(rec.lateral_m))
    if feasible:
        assert m["inside"]["ucm_violations"] == 0, (spec, m)
    else:  # the QP stopped the robot: it must say why
        assert rec.reason.startswith("robot stopped: ") and len(rec.reason) > 16, rec.reason
