"""The PI GCS backend and the GCS emulator (issue 28, items 2 and 3).

PIPython's own client (``GCSDevice`` over its ``PISocket``) talks to the emulator on
127.0.0.1; the emulator's motion model is checked with an injected clock; the backend runs
rcm-spiral-7.2 in closed loop and is compared with the in-process hexapod run.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from qpucm.exceptions import ConfigError, LinkError
from qpucm.gcs import backend as B
from qpucm.gcs import errors as E
from qpucm.gcs.emulator import DECIMALS, EmulatedController, HexapodModel
from qpucm.gcs.options import PIGCSOptions, parse_pi_gcs
from qpucm.gcs.server import GCSServer
from qpucm.geometry.hexapod_coordinates import (
    AXES,
    coordinates,
    from_wire,
    relative_pose,
    rotation_uvw,
    to_wire,
    uvw_of,
)
from qpucm.geometry.se3 import Pose, so3_exp

pipython = pytest.importorskip("pipython")
from pipython import GCSDevice, GCSError  # noqa: E402
from pipython.pidevice.interfaces.pisocket import PISocket  # noqa: E402

#: Simulated seconds per wall second in the tests' emulators: a 50 ms move takes 0.25 ms.
FAST = 200.0
#: The emulator replies at 1e-6 mm and 1e-6 deg; a closed loop through it stays within this
#: many of those units of the in-process run at every step (measured: ~13 for the tip).
AGREEMENT_UNITS = 30


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ---- coordinates ----------------------------------------------------------------------------
def test_rotation_is_u_then_v_then_w_about_moving_axes():
    rng = np.random.default_rng(0)
    for u, v, w in rng.uniform(-0.3, 0.3, size=(20, 3)):
        np.testing.assert_allclose(rotation_uvw(u, v, w), _rx(u) @ _ry(v) @ _rz(w), atol=1e-15)
        np.testing.assert_allclose(uvw_of(rotation_uvw(u, v, w)), (u, v, w), atol=1e-14)


def test_coordinates_and_pose_are_inverse_and_the_pivot_stays_put():
    rng = np.random.default_rng(1)
    for _ in range(20):
        pivot = rng.uniform(-0.05, 0.05, 3)
        x = np.concatenate([rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.1, 0.1, 3)])
        np.testing.assert_allclose(coordinates(relative_pose(x, pivot), pivot), x, atol=1e-15)
        turned = relative_pose(np.concatenate([np.zeros(3), x[3:]]), pivot)
        np.testing.assert_allclose(turned.act(pivot), pivot, atol=1e-15)  # a pure rotation
        moved = relative_pose(x, pivot)
        np.testing.assert_allclose(moved.act(pivot), pivot + x[:3], atol=1e-15)
    pose = Pose(so3_exp(np.array([0.01, -0.02, 0.03])), np.array([1e-3, 2e-3, -3e-3]))
    np.testing.assert_allclose(relative_pose(coordinates(pose, pivot), pivot).R, pose.R, atol=1e-15)
    np.testing.assert_allclose(from_wire(to_wire(x)), x, atol=1e-15)
    assert to_wire(np.array([1e-3, 0, 0, math.pi / 180, 0, 0])) == pytest.approx([1, 0, 0, 1, 0, 0])


# ---- PIPython against the emulator -----------------------------------------------------------
@pytest.fixture()
def server():
    srv = GCSServer(controller=EmulatedController(time_scale=FAST), idle_timeout_s=5.0).start()
    yield srv
    srv.close()


@pytest.fixture()
def device(server):
    dev = B.open_device(server.host, server.port, timeout_s=1.0)
    yield dev
    B.close_device(dev)


def _ready(dev) -> None:
    dev.SVO(list(AXES), [True] * 6)
    dev.FRF(list(AXES))
    _wait(dev)


def _wait(dev) -> None:
    deadline = time.monotonic() + 5.0
    while not all(dev.qONT(list(AXES)).values()):
        assert time.monotonic() < deadline, "not on target"


def test_pipythons_own_client_reads_the_six_axes(server):
    gateway = PISocket(server.host, server.port)
    with GCSDevice(gateway=gateway) as dev:  # exactly as PI documents it
        assert type(dev.gcsdevice).__name__ == "GCS2Device"  # CSV? 2.0
        assert "not PI firmware" in dev.qIDN()
        assert dev.qSAI() == list(AXES)
        assert dev.qPOS() == dict.fromkeys(AXES, 0.0)
        assert dev.HasSPI() and dev.HasVLS() and dev.HasqONT()  # from HLP?
    gateway.close = lambda: None  # GCSDevice.__del__ closes it again; PISocket would raise


@pytest.mark.parametrize(
    ("axis", "limit"), [("X", 25.0), ("Y", -50.0), ("Z", 6.35), ("U", 5.0), ("V", -5.0), ("W", 5.0)]
)
def test_a_move_beyond_the_travel_range_raises_pipythons_gcserror(device, axis, limit):
    _ready(device)
    device.MOV(axis, limit * 0.98)  # inside: accepted (U reaches +4.95 deg only)
    _wait(device)
    before = device.qMOV()
    with pytest.raises(GCSError) as err:
        device.MOV(axis, limit * 1.001)
    assert err.value.val == E.POS_OUT_OF_LIMITS == 7
    assert device.qMOV() == before  # no axis moved
    assert device.qERR() == 0  # PIPython's check read the error, which reset it


def test_a_pose_beyond_the_strokes_is_out_of_limits_too(device):
    _ready(device)
    with pytest.raises(GCSError) as err:  # each coordinate in range, the legs cannot follow
        device.MOV({"X": 24.0, "Y": 49.0, "U": 4.9, "V": 4.9})
    assert err.value.val == E.POS_OUT_OF_LIMITS


def test_err_returns_the_last_error_once(device):
    device.errcheck = False  # PIPython would read ERR? itself after every command
    assert device.qERR() == 0
    device.MOV("X", 1.0)  # not referenced, servo off
    device.qPOS()  # a valid command does not clear the error
    assert device.qERR() == E.MOVE_WITHOUT_REF_OR_NO_SERVO
    assert device.qERR() == 0
    device.send("NOSUCH 1")
    device.SVO("Q", 1)  # the later error replaces the earlier one
    assert device.qERR() == E.INVALID_AXIS
    assert device.qERR() == 0


def test_unknown_commands_give_pis_unknown_command_error(device):
    with pytest.raises(GCSError) as err:
        device.send("NOSUCH 1 2")
    assert err.value.val == E.UNKNOWN_COMMAND == 2
    with pytest.raises(GCSError) as err:  # an unknown query: an empty line, then the error
        device.read("NOSUCH?")
    assert err.value.val == E.UNKNOWN_COMMAND


@pytest.mark.parametrize(
    ("command", "code"),
    [
        ("MOV X", E.PARAM_SYNTAX),
        ("MOV X abc", E.PARAM_SYNTAX),
        ("MOV X nan", E.PARAM_SYNTAX),
        ("MOV Q 1", E.INVALID_AXIS),
        ("SVO X 2", E.PARAM_OUT_OF_RANGE),
        ("VLS 0", E.VEL_OUT_OF_LIMITS),
        ("VLS 1 2", E.PARAM_SYNTAX),
        ("SPI Q 1", E.INVALID_AXIS),
    ],
)
def test_bad_arguments_set_pis_codes(device, command, code):
    with pytest.raises(GCSError) as err:
        device.send(command)
    assert err.value.val == code


def test_move_needs_servo_and_reference_and_spi_needs_zero_rotation(device):
    with pytest.raises(GCSError) as err:
        device.MOV("X", 1.0)
    assert err.value.val == E.MOVE_WITHOUT_REF_OR_NO_SERVO
    _ready(device)
    device.SPI(["R", "S", "T"], [0.0, 0.0, 35.0])
    assert device.qSPI() == {"R": 0.0, "S": 0.0, "T": 35.0}
    device.MOV("U", 1.0)
    _wait(device)
    with pytest.raises(GCSError) as err:
        device.SPI("T", 0.0)
    assert err.value.val == E.SET_PIVOT_NOT_POSSIBLE == 9
    device.HLT(noraise=True)  # HLT sets error 10, which noraise masks


def test_positions_are_replied_at_the_stated_resolution(device):
    _ready(device)
    device.MOV({"X": 1.23456789, "W": -0.5})
    _wait(device)
    reply = device.read("POS? X W")
    assert reply == f"X={1.23456789:.{DECIMALS}f} \nW={-0.5:.{DECIMALS}f}\n"


# ---- the motion model, on an injected clock --------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_the_platform_moves_at_the_models_speed_limits():
    clock = FakeClock()
    emu = EmulatedController(clock=clock)
    for line in ("SVO X 1 Y 1 Z 1 U 1 V 1 W 1", "FRF", "VLS 20", "MOV X 2 U 1"):
        emu.execute(line)
    assert emu.execute("ERR?") == "0\n"
    model = emu.model
    target = from_wire([2.0, 0, 0, 1.0, 0, 0])
    dq = model.actuators(target, np.zeros(3)) - model.robot.home()
    duration = float(np.max(np.abs(dq) / model.speed))  # the slowest actuator at its limit
    assert duration > 0.05
    assert emu.execute("ONT? X") == "X=0\n"
    clock.t = 0.5 * duration
    q, _ = emu.position()
    np.testing.assert_allclose(q - model.robot.home(), 0.5 * dq, atol=1e-15)  # straight, together
    assert emu.execute("\x05") == "3F\n"  # #5: every axis moving
    clock.t = duration * (1 + 1e-9)
    assert emu.execute("ONT?") == "X=1 \nY=1 \nZ=1 \nU=1 \nV=1 \nW=1\n"
    assert emu.execute("POS? X U") == "X=2.000000 \nU=1.000000\n"


def test_the_system_velocity_limits_the_pivots_travel():
    clock = FakeClock()
    emu = EmulatedController(clock=clock)
    for line in ("SVO X 1 Y 1 Z 1 U 1 V 1 W 1", "FRF", "VLS 0.5", "MOV Z 1"):
        emu.execute(line)
    assert emu.segment.duration == pytest.approx(1.0 / 0.5)  # 1 mm at 0.5 mm/s
    clock.t = 1.0
    assert emu.execute("STP") is None and emu.error == E.STOPPED_BY_COMMAND
    clock.t = 5.0
    pos = float(emu.execute("POS? Z").split("=")[1])
    assert 0.3 < pos < 0.7  # stopped halfway, where it was


def test_time_scale_runs_the_clock_faster():
    clock = FakeClock()
    emu = EmulatedController(clock=clock, time_scale=100.0)
    clock.t = 0.01
    assert emu.now() == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="time_scale: must be > 0"):
        EmulatedController(time_scale=0.0)


# ---- the server's bounds ---------------------------------------------------------------------
def _query(sock: socket.socket, text: bytes) -> bytes:
    sock.sendall(text)
    return sock.recv(4096)


def test_connections_beyond_the_limit_are_closed():
    with GCSServer(max_connections=2).start() as srv:
        a = socket.create_connection((srv.host, srv.port), timeout=2)
        b = socket.create_connection((srv.host, srv.port), timeout=2)
        assert _query(a, b"ERR?\n") == b"0\n" and _query(b, b"CSV?\n") == b"2.0\n"
        c = socket.create_connection((srv.host, srv.port), timeout=2)
        assert c.recv(16) == b""  # closed at once
        a.close()
        deadline = time.monotonic() + 2
        while True:  # a freed slot serves a new client
            d = socket.create_connection((srv.host, srv.port), timeout=2)
            try:
                if _query(d, b"ERR?\n") == b"0\n":
                    break
            except OSError:
                pass
            d.close()
            assert time.monotonic() < deadline
        for s in (b, c, d):
            s.close()


def test_a_line_too_long_is_dropped_with_error_3():
    with GCSServer(max_line=64).start() as srv:
        s = socket.create_connection((srv.host, srv.port), timeout=2)
        s.sendall(b"POS? " + b"X " * 100 + b"\n")
        assert _query(s, b"ERR?\n") == b"3\n"
        assert _query(s, b"ERR?\n") == b"0\n"
        s.close()


def test_an_idle_client_is_disconnected():
    with GCSServer(idle_timeout_s=0.2).start() as srv:
        s = socket.create_connection((srv.host, srv.port), timeout=2)
        t0 = time.monotonic()
        assert s.recv(16) == b""
        assert 0.15 < time.monotonic() - t0 < 1.5
        s.close()


def test_single_byte_commands_need_no_line_feed(server):
    s = socket.create_connection((server.host, server.port), timeout=2)
    assert _query(s, b"\x07") == "\u00b1\n".encode("cp1252")  # #7: ready
    assert _query(s, b"\x05") == b"0\n"  # #5: nothing moving
    s.sendall(b"\x18")  # #24: stop all, which sets error 10
    assert _query(s, b"ERR?\n") == b"10\n"
    s.close()


def test_serve_gcs_listens_on_the_loopback():
    proc = subprocess.Popen(
        [sys.executable, "-m", "qpucm.gcs.cli", "--port", "0", "--gcs-time-scale", "10"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert line.startswith("qpucm serve --gcs: listening on 127.0.0.1:"), line
        port = int(line.rsplit(":", 1)[1])
        dev = B.open_device("127.0.0.1", port, 2.0)
        assert list(dev.qPOS()) == list(AXES)
        B.close_device(dev)
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--port", "70000"], "--port: must be in 0..65535"),
        (["--gcs-time-scale", "0"], "--gcs-time-scale: must be in (0, 10000]"),
        (["--gcs-rotation-range-deg", "nan"], "--gcs-rotation-range-deg: must be in (0, 45]"),
    ],
)
def test_bad_serve_options_are_one_line_errors(argv, message, capsys):
    from qpucm.gcs.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


# ---- the backend -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"type": "pi"}, "robot.type: 'pi' is not allowed; allowed: pi-gcs"),
        ({"port": 0}, "robot.port: must be >= 1"),
        ({"port": "50000"}, "robot.port: must be an integer"),
        ({"host": "a b"}, "robot.host: must be an IP address"),
        ({"velocity_mm_s": -1}, "robot.velocity_mm_s: must be > 0"),
        ({"speed": 1}, "speed"),
    ],
)
def test_bad_pi_gcs_specs_name_the_field(changes, message):
    with pytest.raises(ConfigError) as err:
        parse_pi_gcs({"type": "pi-gcs", "host": "127.0.0.1", "port": 50000, **changes})
    assert message in str(err.value)


def test_the_spec_reads_host_and_port():
    opts = parse_pi_gcs({"type": "pi-gcs", "host": "127.0.0.1", "port": 50123})
    assert (opts.host, opts.port, opts.velocity_mm_s) == ("127.0.0.1", 50123, 20.0)


def test_without_pipython_the_error_says_how_to_install_it(monkeypatch):
    B._pipython.cache_clear()
    monkeypatch.setitem(sys.modules, "pipython", None)  # import pipython -> ImportError
    try:
        with pytest.raises(ConfigError) as err:
            B.open_device("127.0.0.1", 1)
        assert str(err.value) == 'robot.type: pi-gcs needs PIPython: pip install "qpucm[pi]"'
    finally:
        B._pipython.cache_clear()


def test_no_controller_is_one_line_link_error():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(LinkError) as err:
        B.open_device("127.0.0.1", port)
    assert f"PI controller at 127.0.0.1:{port}: cannot connect" in str(err.value)
    assert "\n" not in str(err.value)


def _travel(sc):
    """The SF-3000 BS's travel ranges as constraints of the QP (what a pi-gcs robot gets)."""
    from qpucm.constraints.travel import spacefab_travel
    from qpucm.scenarios.runner import prepare

    return spacefab_travel(prepare(sc, "qp")[0].robot, sc.incision.centre)


@pytest.fixture(scope="module")
def spiral():
    """rcm-spiral-7.2 with the QP controller: the scenario and the in-process runs without
    and with the travel constraints."""
    from qpucm.scenarios import load_scenario
    from qpucm.scenarios.runner import prepare, run_prepared

    sc = load_scenario("rcm-spiral-7.2")
    free = run_prepared(sc, *prepare(sc, "qp"))
    held = run_prepared(sc, *prepare(sc, "qp", constraints=_travel(sc)))
    return sc, free, held


def _gcs_run(sc, rotation_range_deg: float | None, travel: bool = True, **options):
    from qpucm.scenarios.runner import prepare, run_prepared

    ctrl, drive = prepare(sc, "qp", constraints=_travel(sc) if travel else ())
    rot = None if rotation_range_deg is None else math.radians(rotation_range_deg)
    emu = EmulatedController(HexapodModel(rotation_range_rad=rot), time_scale=FAST)
    with GCSServer(controller=emu).start() as srv:
        opts = PIGCSOptions(port=srv.port, timeout_s=1.0, settle_timeout_s=5.0, **options)
        gcs = B.scenario_drive(sc, drive, opts)
        assert np.linalg.norm(gcs.pivot_m - np.array([0, 0, -0.035])) < 1e-9  # SPI at O_r
        try:
            record = run_prepared(sc, ctrl, gcs)  # type: ignore[arg-type]
        finally:
            gcs.close()
    return record, gcs


def _platform_rotation_deg(sc, record) -> float:
    from qpucm.scenarios.runner import prepare

    robot: Any = prepare(sc, "qp")[1].robot  # the SpaceFAB
    home = robot.platform_pose(robot.home())
    return max(
        float(
            np.max(
                np.abs(
                    to_wire(coordinates(home.inverse() * robot.platform_pose(q), np.zeros(3)))[3:]
                )
            )
        )
        for q in record.q
    )


@pytest.mark.slow
def test_the_spiral_through_the_emulator_agrees_with_the_in_process_run(spiral):
    """With the travel ranges held by the QP, the run through the emulator at the
    SF-3000 BS's +-5 deg completes as the in-process one does, with 0 breaches."""
    sc, _, local = spiral
    record, _ = _gcs_run(sc, rotation_range_deg=None)
    m, m0 = record.metrics(), local.metrics()
    assert record.completed and record.reason == local.reason == "end of path"
    assert m["breaches"]["total"] == m0["breaches"]["total"] == 0
    assert record.steps == local.steps
    assert m["joint_limit_events_total"] == m0["joint_limit_events_total"]
    bound_m = AGREEMENT_UNITS * 10.0**-DECIMALS * 1e-3  # units of 1e-6 mm, in m
    for name in ("tip_world_m", "pf_error_m", "lateral_m", "s_path_m"):
        diff = np.max(np.abs(getattr(record, name) - getattr(local, name)))
        assert diff < bound_m, (name, diff)
    for figure in ("pf_error_mm", "lateral_mm"):
        for stat in ("median", "max"):
            assert abs(m["inside"][figure][stat] - m0["inside"][figure][stat]) < bound_m * 1e3


@pytest.mark.slow
def test_the_spiral_passes_the_rotation_travel_and_the_controller_refuses_it(spiral):
    """Without the travel constraints, the QP rolls the platform about the tool axis past the
    SF-3000 BS's +-5 deg; the emulator refuses that target with error 7 and the run stops
    with one line naming it. With them, it stays inside."""
    sc, local, held = spiral
    assert _platform_rotation_deg(sc, local) > 5.0
    assert _platform_rotation_deg(sc, held) <= 5.0 - 0.1 + 1e-6
    record, gcs = _gcs_run(sc, rotation_range_deg=None, travel=False)
    assert not record.completed and record.steps < local.steps
    assert "GCS error 7 (Position out of limits) on MOV at step" in record.reason
    assert "\n" not in record.reason
    assert gcs.error is not None and gcs.error.code == 7
    n = record.steps
    np.testing.assert_allclose(record.tip_world_m, local.tip_world_m[:n], atol=1e-7)


def test_a_lost_connection_stops_the_run_with_one_line(spiral):
    sc, _, _ = spiral
    from qpucm.scenarios.runner import prepare

    _, drive = prepare(sc, "qp")
    srv = GCSServer(controller=EmulatedController(time_scale=FAST)).start()
    gcs = B.scenario_drive(sc, drive, PIGCSOptions(port=srv.port, timeout_s=0.3))
    step = gcs.command(np.zeros(6), sc.dt, 0)
    assert not step.stopped
    srv.close()
    step = gcs.command(np.full(6, 1e-4), sc.dt, 1)
    assert step.stopped and "\n" not in step.reason
    assert step.reason.startswith(f"PI controller at 127.0.0.1:{srv.port}: ")
    assert "connection lost" in step.reason
    assert gcs.command(np.zeros(6), sc.dt, 2).stopped  # latched
    gcs.close()
