"""pink against qpucm with one extra constraint, the tool tip's half-space (issue 25).

The half-space's three forms (qpucm's plain Python rows, its KernelConstraint, pink's Limit)
are checked against finite differences of the true margin and against each other; the bench
rows are run on a short window of the Panda's helix (all seven loops in turns), the plane
binds in both libraries and holds at every pose reached; a planted fault (the sign of the
rows' rate flipped) fails the same hold check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpucm.constraints.base import Rows
from qpucm.exceptions import ConfigError
from qpucm.report import bench
from qpucm.report.bench_report import pink_constraint_ratios, render_markdown
from qpucm.report.pink_constraint import (
    CUT_M,
    HOLD_TOLERANCE_M,
    HoldLog,
    TipHalfSpace,
    helix_cut,
    kernel_tip_half_space,
    pink_tip_limit,
)
from qpucm.report.pink_ref import PINK_OVERRIDES, PINK_SCENARIO, hold_run, pink_rows
from qpucm.report.timing import scenario_for
from qpucm.scenarios import prepare

#: Steps of the short window: the tip first meets the plane near step 820 (2 mm/s; the
#: 13 mm insertion line, then two thirds of the helix's first turn).
WINDOW = 900
PLAIN_NAMES = (
    "pink.solve_ik",
    "qpucm QP (daqp, reference engine) on the same loop",
    "qpucm QP (daqp, compiled engine) on the same loop",
)


@pytest.fixture(scope="module")
def panda() -> tuple:
    """The Panda's helix (a few steps), its plane, the controller and a perturbed q's state."""
    sc = scenario_for(PINK_SCENARIO, PINK_OVERRIDES, 5)
    plane = helix_cut(sc)
    ctrl, drive = prepare(sc, "qp", "daqp", constraints=[plane])
    rng = np.random.default_rng(25)
    q = drive.q + 0.05 * rng.standard_normal(drive.q.shape)
    return sc, plane, ctrl, q


@pytest.fixture(scope="module")
def rows() -> dict:
    pytest.importorskip("pink")
    return pink_rows(WINDOW, chunk=100, cap_s=30.0)


def _state(ctrl, q):
    return ctrl.state(q, ctrl.robot.forward(q))


def test_rate_is_the_finite_difference_of_the_margin(panda):
    sc, plane, ctrl, q = panda
    rate = plane.rate(ctrl.robot.forward(q), ctrl.robot.jacobian(q))
    eps, fd = 1e-6, np.zeros_like(rate)
    for j in range(q.size):
        e = np.zeros_like(q)
        e[j] = eps
        up = plane.margin_at(ctrl.robot.forward(q + e))
        down = plane.margin_at(ctrl.robot.forward(q - e))
        fd[j] = -(up - down) / (2 * eps)  # the margin falls as n . O_t rises
    assert np.abs(rate).max() > 1e-3  # not a vacuous comparison
    np.testing.assert_allclose(rate, fd, rtol=0, atol=1e-8)


def test_the_row_is_the_margin_linearised_over_one_step(panda):
    sc, plane, ctrl, q = panda
    row = plane.rows(_state(ctrl, q))
    x = 0.02 * np.random.default_rng(3).standard_normal(q.size)  # a joint velocity, rad/s
    before = plane.margin_at(ctrl.robot.forward(q))
    after = plane.margin_at(ctrl.robot.forward(q + sc.dt * x))
    predicted = float(row.v[0] - row.M[0] @ x) / 1e3  # the row's v - M x is mm
    assert row.kind == "ineq" and row.M.shape == (1, q.size)
    assert abs(after - before) > 1e-6
    assert abs(after - predicted) < 1e-3 * abs(after - before)


def test_the_three_forms_write_the_same_row(panda):
    sc, plane, ctrl, q = panda
    state = _state(ctrl, q)
    python, kernel = plane.rows(state), kernel_tip_half_space(plane).rows(state)
    np.testing.assert_allclose(kernel.M, python.M, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(kernel.v, python.v, rtol=1e-12, atol=1e-15)
    got = kernel_tip_half_space(plane).margin(state).margin
    assert got == pytest.approx(plane.margin(state).margin, abs=1e-15)
    pytest.importorskip("pink")
    limit = pink_tip_limit(plane, lambda: (state.main.pose, state.main.J))
    G, h = limit.compute_qp_inequalities(None, sc.dt)
    # pink's variable is dq = dt qdot: its row is qpucm's divided by dt
    np.testing.assert_allclose(G * sc.dt, python.M, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(h, python.v, rtol=1e-12)


def test_the_plane_cuts_into_the_helix():
    sc = scenario_for(PINK_SCENARIO, PINK_OVERRIDES, 5)
    plane = helix_cut(sc)
    assert sc.path is not None
    heights = sc.path.sample(4000) @ plane.normal - plane.offset  # > 0: beyond the plane
    assert heights.max() == pytest.approx(CUT_M, rel=1e-6)
    assert 0.0 < (heights > 0).mean() < 0.5  # part of the path only


@pytest.mark.parametrize(
    ("normal", "offset", "field"),
    [
        ((0, 0, 0), 0.0, "normal"),
        ((1, 0), 0.0, "normal"),
        ((1, 0, 0), math.nan, "offset_m"),
        ((1, 0, 0), 0.0, "tip"),
    ],
)
def test_a_bad_half_space_is_refused_naming_its_field(normal, offset, field):
    tip = np.zeros(2) if field == "tip" else np.zeros(3)
    with pytest.raises(ConfigError, match=f"TipHalfSpace.{field}"):
        TipHalfSpace(normal, offset, tip)


def test_the_hold_check():
    on = HoldLog()
    for m in (1e-3, 5e-7, 0.0, -0.5 * HOLD_TOLERANCE_M):
        on.add(m)
    assert on.held and on.active_steps == 3
    beyond = HoldLog()
    for m in (1e-3, -2 * HOLD_TOLERANCE_M):
        beyond.add(m)
    assert not beyond.held and not HoldLog().held  # no pose reached: nothing held


def test_the_rows_exist_and_are_well_formed(rows):
    plain, extra = rows["pink"], rows["pink_constraint"]
    assert plain[0]["name"].startswith(PLAIN_NAMES[0]) and plain[0]["name"].endswith("(daqp)")
    assert [r["name"] for r in plain[1:]] == list(PLAIN_NAMES[1:])  # the names of before
    assert [(r["library"], r["engine"], r["constraint"]) for r in extra] == [
        ("pink", None, "pink Limit"),
        ("qpucm", "compiled", "python"),
        ("qpucm", "compiled", "kernel"),
        ("qpucm", "reference", "python"),
    ]
    for r in plain + extra:
        s = r["step_us"]
        assert r["steps"] == WINDOW and r["run"] == f"{WINDOW} steps", r["note"]
        assert 0 < s["median"] <= s["p90"] <= s["p99"] and math.isfinite(s["p99"])
        assert r["half_space"]["poses"] == WINDOW
    own = [r["constraint_own_us"] for r in extra]  # pink's Limit, python, kernel, python
    assert all(0 < own[i] < extra[i]["step_us"]["median"] for i in (0, 1, 3))
    assert math.isnan(own[2]) and all(math.isnan(r["constraint_own_us"]) for r in plain)


def test_the_plane_binds_and_holds_in_both_libraries(rows):
    for r in rows["pink"]:  # without it, the tip goes through the plane
        hs = r["half_space"]
        assert not hs["held"] and hs["worst_margin_mm"] < -0.1, r["name"]
    for r in rows["pink_constraint"]:
        hs = r["half_space"]
        assert hs["held"] and hs["worst_margin_mm"] >= -1e3 * HOLD_TOLERANCE_M, r["name"]
        assert hs["active_steps"] > 20, r["name"]  # it rode on the plane
    qpucm = [r["half_space"]["active_steps"] for r in rows["pink_constraint"][1:]]
    assert max(qpucm) - min(qpucm) <= 2  # the same rows in each of qpucm's forms


def test_a_flipped_sign_fails_the_hold_check(rows):
    sc = scenario_for(PINK_SCENARIO, PINK_OVERRIDES, WINDOW)
    good = helix_cut(sc)

    class RateFlipped(TipHalfSpace):
        """The planted fault: the rows' rate with the wrong sign (the margin stays right)."""

        def rows(self, state):
            r = super().rows(state)
            return Rows("ineq", -r.M, r.v, name=self.name)

    faulty = hold_run(WINDOW, "compiled", RateFlipped(good.normal, good.offset, good.tip))
    assert not faulty["half_space"]["held"]
    assert faulty["half_space"]["worst_margin_mm"] < -1e3 * HOLD_TOLERANCE_M
    # the same check passes the right rows on the same window (the bench's row)
    assert rows["pink_constraint"][1]["half_space"]["held"]


def test_the_ratios_and_the_markdown(rows, monkeypatch):
    monkeypatch.setattr(bench, "pink_rows", lambda *a, **k: rows)
    out = bench.bench_all(True, progress=False, only=["pink"], startup=False, extras=False)
    assert out["per_step"] == [] and out["pink"] == rows["pink"]
    got = out["ratios"]["pink_constraint_panda"]
    pink_with = rows["pink_constraint"][0]["step_us"]["median"]
    kernel = rows["pink_constraint"][2]["step_us"]["median"]
    assert got["pink_over_qp"]["qpucm compiled, kernel"] == pytest.approx(pink_with / kernel)
    assert set(got["with_over_without"]) == {
        "pink", "qpucm compiled, python", "qpucm compiled, kernel", "qpucm reference, python"
    }  # fmt: skip
    assert got == pink_constraint_ratios(out)["pink_constraint_panda"]
    assert "pink_over_qp_panda" in out["ratios"]  # the three rows without it, as before
    md = render_markdown(out)
    section = md.split("## pink and qpucm with one extra constraint")[1].split("\n## ")[0]
    assert section.count("| yes |") == 4 and section.count("| no |") == 3
    assert f"{pink_with / kernel:.2f}" in section


def test_no_pink_says_so(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pink(name, *args, **kwargs):
        if name == "pink" or name.startswith("pink."):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pink)
    got = pink_rows(5)
    assert set(got) == {"pink", "pink_constraint"}
    assert all("not installed" in rs[0]["note"] for rs in got.values())
    out = {"pink": got["pink"], "pink_constraint": got["pink_constraint"]}
    assert pink_constraint_ratios(out) == {}
