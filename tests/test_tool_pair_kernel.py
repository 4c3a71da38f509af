"""The straight tools' pair row in one kernel call (:func:`qpucm.kernels.tool_pairs.
straight_pair_row`), which the compiled coupled QP takes: its distance against a sampled
brute force, its row against finite differences of the distance under joint steps, the
constraint's own rows equal to it, and the touching case left to Python."""

from __future__ import annotations

import numpy as np
import pytest
from test_tool_distance import H, brute_force, generic_cases, make_case

from qpucm.constraints.clearance import ToolClearance
from qpucm.geometry.distance import closest_pair
from qpucm.geometry.se3 import Pose
from qpucm.geometry.tools import StraightTool
from qpucm.kernels import tool_pairs as kpairs
from qpucm.tasks.state import InstrumentState, State

DT, ETA, CLEAR = 0.01, 5.0, 0.0005


def _row(ta, pa, Ja, tb, pb, Jb):
    ra, rb = np.zeros(Ja.shape[1]), np.zeros(Jb.shape[1])
    v, d = kpairs.straight_pair_row(
        np.ascontiguousarray(pa.R), pa.p.copy(), ta.length, ta.diameter, Ja,
        np.ascontiguousarray(pb.R), pb.p.copy(), tb.length, tb.diameter, Jb,
        ETA, CLEAR, DT, ra, rb,
    )  # fmt: skip
    return v, d, ra, rb


def _joints(rng, nv):
    """A body Jacobian (6, nv) of a made-up robot: a joint step dq moves R_e by J dq."""
    return rng.normal(size=(6, nv))


def test_the_kernel_distance_is_the_brute_force_one():
    for ta, pa, tb, pb, _ in generic_cases(("straight", "straight"), 7, 12):
        _, d, _, _ = _row(ta, pa, np.eye(6), tb, pb, np.eye(6))
        centre = d + 0.5 * (ta.diameter + tb.diameter)  # brute_force's: the centre lines'
        assert abs(centre - brute_force(ta, pa, tb, pb)) <= 1e-12


def test_the_row_is_the_distance_rate_under_joint_steps():
    """``row_a @ dq_a + row_b @ dq_b = -1e3 dt d(distance)/dt`` for joint velocities dq, by
    central differences of the exact distance at poses moved by each joint's twist."""
    rng = np.random.default_rng(11)
    for ta, pa, tb, pb, _ in generic_cases(("straight", "straight"), 8, 6):
        Ja, Jb = _joints(rng, 7), _joints(rng, 6)
        _, _, ra, rb = _row(ta, pa, Ja, tb, pb, Jb)
        for J, row, side in ((Ja, ra, 0), (Jb, rb, 1)):
            fd = np.zeros(J.shape[1])
            for j in range(J.shape[1]):
                d = []
                for sign in (1.0, -1.0):
                    moved = [pa, pb]
                    moved[side] = moved[side].moved(sign * J[:, j], H)
                    d.append(closest_pair(ta, moved[0], tb, moved[1]).distance_m)
                fd[j] = (d[0] - d[1]) / (2.0 * H)
            np.testing.assert_allclose(row, -1e3 * DT * fd, atol=1e-6 * 1e3 * DT * np.abs(J).max())


def _unused(q):  # the states hold their Jacobians
    raise AssertionError("the state's J was given")


def test_the_constraints_rows_are_the_kernels():
    """ToolClearance.rows (the reference engine's, on the same kernels) gives the same floats."""
    rng = np.random.default_rng(12)
    for ta, pa, tb, pb, _ in generic_cases(("straight", "straight"), 9, 6):
        Ja, Jb = _joints(rng, 7), _joints(rng, 6)
        v, _, ra, rb = _row(ta, pa, Ja, tb, pb, Jb)
        insts = (
            InstrumentState(ta, np.zeros(7), pa, _unused, slice(0, 7), "a", Ja),
            InstrumentState(tb, np.zeros(6), pb, _unused, slice(7, 13), "b", Jb),
        )
        rows = ToolClearance(0, 1, CLEAR, ETA).rows(State(insts, DT, 13, 0.0))
        assert np.array_equal(rows.M[0], np.concatenate([ra, rb]))
        assert rows.v[0] == v


def test_centre_lines_that_touch_are_left_to_python():
    tool = StraightTool(0.1, 1e-3)
    down = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # R_e's +y along world -z
    across = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])  # R_e's +y along world +x
    pa, pb = Pose(down, np.array([0.0, 0.0, 0.0])), Pose(across, np.array([-0.05, 0.0, -0.05]))
    v, d, _, _ = _row(tool, pa, np.eye(6), tool, pb, np.eye(6))
    assert np.isnan(v) and np.isnan(d)
    assert closest_pair(tool, pa, tool, pb).centre_distance_m == pytest.approx(0.0, abs=1e-15)


def _state(ta, pa, tb, pb):
    insts = (
        InstrumentState(ta, np.zeros(6), pa, _unused, slice(0, 6), "a", np.eye(6)),
        InstrumentState(tb, np.zeros(6), pb, _unused, slice(6, 12), "b", np.eye(6)),
    )
    return State(insts, DT, 12, 0.0)


@pytest.mark.parametrize("kinds", [("straight", "straight"), ("straight", "arc")])
def test_the_graded_figures_are_the_margin_and_witness_at_a_state(kinds):
    """ToolClearance.graded (the run's grading, from the poses alone: the kernel's
    straight_grade for two straight tools, closest_pair otherwise) gives the floats that
    margin and witness give at a state of the same tools and poses, near and far, and its
    distance is the brute-force one less the radii."""
    rng = np.random.default_rng(13)
    for proximity in ("near", "far"):
        for _ in range(20):
            ta, pa, tb, pb = make_case(kinds, proximity, rng)
            c = ToolClearance(0, 1, CLEAR, ETA)
            d, wa, wb = c.graded(ta, pa, tb, pb)
            state = _state(ta, pa, tb, pb)
            assert d == c.margin(state).value
            a, b = c.witness(state)
            assert np.array_equal(wa, a) and np.array_equal(wb, b)
            centre = d + 0.5 * (ta.diameter + tb.diameter)
            assert abs(centre - brute_force(ta, pa, tb, pb)) <= 1e-6


def test_touching_straight_tools_are_graded_by_python():
    tool = StraightTool(0.1, 1e-3)
    down = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    across = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    pa, pb = Pose(down, np.array([0.0, 0.0, 0.0])), Pose(across, np.array([-0.05, 0.0, -0.05]))
    out = np.full(7, 7.0)
    assert not kpairs.straight_grade(down, pa.p, 0.1, 1e-3, across, pb.p, 0.1, 1e-3, out)
    assert np.all(out == 7.0)
    c = ToolClearance(0, 1, CLEAR, ETA)
    d, wa, wb = c.graded(tool, pa, tool, pb)
    state = _state(tool, pa, tool, pb)
    assert d == c.margin(state).value and np.array_equal(wa, c.witness(state)[0])
