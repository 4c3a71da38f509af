"""Issue 25 item 1: the finite-difference tests check what production runs.

The compiled step's lateral rows, as its kernels write them into the QP
(``CompiledStep.solver.A``, the rows ``M qdot <= v`` or ``==``, mm of motion over one step),
against central finite differences of the quantity they bound: ``N B d`` (mm), with ``d``
the R_e coordinates of the tool's lateral vector at the pose each joint step reaches,
computed by the reference objects' snapshot from ``robot.forward`` (not by the kernels),
``B`` the plane basis at the step's pose and ``N`` the facet normals (RCM: ``N = I``). Each
joint's column: ``(r(q + h e_j) - r(q - h e_j)) / 2h``, ``q +- h e_j`` by the robot's own
``integrate``; times ``Te``.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.scenarios import load_scenario, prepare
from qpucm.tasks.geometry import snapshot
from qpucm.units import MM_PER_M

CASES = [
    ("ucm-word-6.3", "ideal"),
    ("ucm-spiral-curved-7.3", "spacefab"),  # an arc tool on the hexapod
    ("rcm-spiral-7.2", "spacefab"),
    ("rcm-helix-6.2", "panda"),
]
H = 1e-6  # the joint step, m or rad per unit of qdot
#: |kernel rows - finite differences| allowed, relative to the rows' largest entry.
RELATIVE = 1e-6


def _inside_rows(name: str, robot: str, inside_steps: int = 25):
    """(controller, q, the kernels' lateral rows A[:k] built at q) after ``inside_steps``
    compiled steps inside the incision."""
    sc = load_scenario(name, [f"robot={robot}", "qp.engine=compiled"])
    ctrl, drive = prepare(sc, "qp")
    inside = 0
    for _ in range(5000):
        q = drive.q.copy()
        rec = ctrl.step(q)
        assert not rec.stop, rec.reason
        if ctrl.phase == "inside" and ctrl.engine == "compiled":
            inside += 1
            if inside == inside_steps:
                k = ctrl.compiled.solver.n_rows
                return ctrl, q, ctrl.compiled.solver.A[:k].copy()
        drive.command(rec.qdot, sc.dt)
    raise AssertionError(f"{name}: not {inside_steps} compiled steps inside")


def _row_quantity(ctrl, q, B, N):
    """``N B d`` (k,), mm, at the pose ``q`` reaches (d in its R_e coordinates)."""
    d = snapshot(ctrl.robot.forward(q), ctrl.tool, ctrl.incision).d
    return MM_PER_M * (N @ (B @ d))


def finite_difference_rows(ctrl, q) -> np.ndarray:
    """The rows (k, nv) the kernels should write at ``q``, by central differences."""
    snap = snapshot(ctrl.robot.forward(q), ctrl.tool, ctrl.incision)
    B = snap.plane_basis
    N = np.eye(2) if ctrl.incision.mode == "rcm" else np.asarray(ctrl.lateral.normals)
    nv = ctrl.robot.nv
    cols = []
    for j in range(nv):
        e = np.zeros(nv)
        e[j] = 1.0
        up = _row_quantity(ctrl, ctrl.robot.integrate(q, e, H), B, N)
        down = _row_quantity(ctrl, ctrl.robot.integrate(q, -e, H), B, N)
        cols.append((up - down) / (2 * H))
    return ctrl.dt * np.column_stack(cols)


def worst_relative(kernel_rows: np.ndarray, fd_rows: np.ndarray) -> float:
    return float(np.abs(kernel_rows - fd_rows).max() / np.abs(fd_rows).max())


@pytest.mark.parametrize("name,robot", CASES)
def test_the_kernels_lateral_rows_are_the_finite_differences_of_what_they_bound(name, robot):
    ctrl, q, rows = _inside_rows(name, robot)
    fd = finite_difference_rows(ctrl, q)
    worst = worst_relative(rows, fd)
    print(f"\nFIGURE {name} on {robot}: {rows.shape[0]} rows x {rows.shape[1]} joints, kernel "
          f"rows against finite differences: worst {worst:.2e} relative")  # fmt: skip
    assert rows.shape == fd.shape and worst < RELATIVE


@pytest.mark.parametrize("name,robot", CASES)
def test_the_kernels_row_bounds_are_the_objects_distances(name, robot):
    """The rows' right-hand side before any correction, ``v = rho - N B d`` (UCM) or
    ``-lambda Te B d`` (RCM: the lateral error decays at the rate lambda), mm, against the
    objects' snapshot at the same ``q`` (a check against the twin formula, not an
    independent one: ``tests/test_oracles.py`` samples the tool for the distances)."""
    ctrl, q, _ = _inside_rows(name, robot)
    snap = snapshot(ctrl.robot.forward(q), ctrl.tool, ctrl.incision)
    v = ctrl.compiled.view("v_base")
    if ctrl.incision.mode == "rcm":
        expected = -MM_PER_M * ctrl.lateral.lam * ctrl.dt * snap.plane_d
    else:
        expected = MM_PER_M * (ctrl.lateral.rho - np.asarray(ctrl.lateral.normals) @ snap.plane_d)
    print(f"\nFIGURE {name} on {robot}: row bounds within "
          f"{np.abs(v - expected).max():.2e} mm of the objects'")  # fmt: skip
    np.testing.assert_allclose(v, expected, rtol=0, atol=1e-9)


def test_a_rows_fault_of_five_percent_is_caught():
    """The check can fail: the same rows 5 % off in one joint's column."""
    ctrl, q, rows = _inside_rows("ucm-spiral-curved-7.3", "spacefab")
    fd = finite_difference_rows(ctrl, q)
    wrong = rows.copy()
    j = int(np.argmax(np.abs(fd).max(axis=0)))
    wrong[:, j] *= 1.05
    assert worst_relative(rows, fd) < RELATIVE < worst_relative(wrong, fd)
