"""The path-following law (eqs. 1-5) and the approach task (eq. 45)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.kernels import path_law as kpl
from qpucm.kernels.linalg import kernel_array
from qpucm.kernels.paths import PROJECTION_SIZE
from qpucm.tasks.geometry import Snapshot, point_velocity_matrix

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path, PathPoint

TRAVEL_FACTOR = 2.0
"""Per projection, the progress may advance at most this many times the tip's travel since
the previous projection (plus :data:`MIN_ADVANCE`). Off corners the closest point moves no
faster than ``1 / (1 - kappa ||d_pf||)`` times the tip, which is ~1 here; 2 leaves room for
corners, where it jumps by about the PF error."""

MIN_ADVANCE = 10e-6
"""m: the progress may always advance this far per projection, so it catches up with a tip
that stands still next to a corner."""


@dataclass(frozen=True)
class PathTarget:
    """The path-following target at one step.

    Attributes:
        projection: the tip's projection p_p on the path (world).
        d_pf_world: ``O_t - p_p`` in the world (3,), m (eq. 1).
        v_t_world: desired tip velocity in the world (3,), m/s (eq. 2).
        v_t: the same in R_e (3,), m/s (the paper's ``^e v_t``).
        alpha: the advance gain of eq. 4 (m/s).
    """

    projection: PathPoint
    d_pf_world: Array
    v_t_world: Array
    v_t: Array
    alpha: float

    @property
    def error(self) -> float:
        """``||d_pf||``, m."""
        return math.sqrt(float(self.d_pf_world @ self.d_pf_world))


class PathFollowingTask:
    """Time-independent path following of the tool tip at the constant speed ``v_tis``.

    ``v_t = alpha k_p + beta d_pf`` with ``alpha = sqrt(v_tis^2 - ||beta d_pf||^2)`` while
    ``||beta d_pf|| < v_tis`` and 0 beyond (eq. 4 as corrected in notes item 1: the printed
    ``sqrt(||v_ret||^2 + v_tis^2)`` contradicts eq. 3). The projection is local: it follows
    the progress ``s`` monotonically within ``window`` m, so it never jumps to another turn.
    It is also continuous: after the first projection the window is cut to
    ``TRAVEL_FACTOR * travel + MIN_ADVANCE``, ``travel`` being how far the tip moved since the
    previous projection, so it cannot jump across a near-reversal (an out-and-back stroke,
    whose return leg is as close to the tip as the outgoing one) and skip the stroke.

    Args:
        path: the reference path (world).
        v_tis: tip speed, m/s (> 0).
        beta: return gain, 1/s (negative: the return term points back to the path).
        window: projection search window ahead of the current progress, m.
    """

    def __init__(self, path: Path, v_tis: float, beta: float, window: float = 1e-3) -> None:
        self.path = path
        self.v_tis = v_tis
        self.beta = beta
        self.window = window
        self.s = 0.0
        self.last_tip: tuple[float, float, float] | None = None  # world, m: the window's anchor

    def reset(self) -> None:
        self.s = 0.0
        self.last_tip = None

    def project(self, snap: Snapshot) -> PathPoint:
        """Project the tip on the path and advance the progress (by at most the step window)."""
        return self.project_tip(snap.tip_world)

    def project_tip(self, tip: Array) -> PathPoint:
        """:meth:`project` for the tip (3,) in the world (m)."""
        x = kernel_array(tip)
        last = self.last_tip
        anchor = np.array([0.0, 0.0, 0.0, 0.0] if last is None else [1.0, *last])
        window = kpl.projection_window(x, anchor, self.window, TRAVEL_FACTOR, MIN_ADVANCE)
        pp = self.path.project(tip, self.s, window)
        self.s = pp.s
        x0, x1, x2 = x.tolist()
        self.last_tip = (x0, x1, x2)
        return pp

    def target(self, snap: Snapshot) -> PathTarget:
        """Project the tip, advance the progress and return the tip velocity target (the
        compiled step's law, :func:`qpucm.kernels.path_law.tip_law`)."""
        pp = self.project(snap)
        proj = np.zeros(PROJECTION_SIZE)
        proj[0], proj[1:4], proj[4:7] = pp.s, pp.point, pp.tangent
        d_pf, v_world, v_t = np.empty(3), np.empty(3), np.empty(3)
        x, R = kernel_array(snap.tip_world), kernel_array(snap.pose.R)
        alpha = kpl.tip_law(x, proj, self.beta, self.v_tis, R, d_pf, v_world, v_t)
        return PathTarget(pp, d_pf, v_world, v_t, alpha)

    @staticmethod
    def jacobian(snap: Snapshot) -> Array:
        """(3, 6) ``L_pf = (I, -[^e V_et]_x)``: tip velocity in R_e from the body twist (eq. 5)."""
        return point_velocity_matrix(snap.tip)


class ApproachTask:
    """Outside phase: bring the tip O_t onto the incision centre O_r (eq. 45).

    Error ``e_app = R^T (O_r - O_t)`` (R_e, (3,), m): the world tip-to-trocar vector expressed
    in R_e. Its rate is ``-(I, -[^e V_et]_x) xi``: the tip's lever arm, not the trocar's
    printed in eq. 45 (notes item 6), confirmed by finite differences.
    """

    def error(self, snap: Snapshot) -> Array:
        return snap.r - snap.tip

    @staticmethod
    def jacobian(snap: Snapshot) -> Array:
        return -point_velocity_matrix(snap.tip)
