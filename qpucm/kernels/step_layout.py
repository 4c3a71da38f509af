"""The compiled step's data: the scalar slots of ``P``, and where each vector and matrix
lives in ``P`` (parameters) and ``W`` (the step's workspace) (:class:`Layout`), with the
views the kernels take of them (:func:`_v`, :func:`_m`).

:mod:`qpucm.kernels.control_step` and :mod:`qpucm.kernels.step_levels` read the step's
data through these names; units as in :mod:`qpucm.kernels.inside_qp`.
"""

from __future__ import annotations

import numpy as np

from qpucm.kernels import geometry as kg
from qpucm.kernels.jit import inline
from qpucm.kernels.paths import PROJECTION_SIZE

#: Robot kinds: kinematics from the caller (Python), the ideal robot, the SpaceFab kernels.
EXTERNAL, IDEAL, HEXAPOD = 0, 1, 2

# _NO_HEXAPOD: ``legs`` is None for every robot but the hexapod; numba prunes the branches
# under ``legs is None`` before typing them, so the other robots' specialisation does not
# compile the hexapod's kinematics (about 30 % of a first run's compiling).

# scalar slots at the start of P
(EPS_T, EPS_J, DT, LAM, RHO, BOUND, BOUND_MON, THROUGH, STROKE_M, COND_MAX, RES_TOL,
 KIND, RCM, BOX, LIMITS, NV, K, CHECK_J, RCOND, MEASURED, TOL, SEED, T_NOW, D_MIN,
 D_CRI, PLUG_CORR, LEX, KEEP_AT, DAMPER, XI, INFLUENCE) = range(31)  # fmt: skip
N_SCALARS = 31
# LEX: 1.0 for the lexicographic hierarchy (:mod:`qpucm.kernels.step_levels`), whose second
# level's rows that keep the first's optimum start at row KEEP_AT of its A. DAMPER: 1.0 for
# UCM's damper form (one row, :func:`qpucm.kernels.inside_qp.damper_row`; its xi and
# influence distance, m, in XI and INFLUENCE)


class Layout:
    """Where each quantity lives in ``P`` and ``W``, for ``nv`` joints and ``k`` lateral rows
    (``index[name]`` is its index into ``off``). ``apf`` (3, nv) is the path task's
    Jacobian ``1e3 (I, -[tip]_x) J`` (tip velocity in R_e, mm/s); ``damping`` 1.0 when the
    damper's row is the damper's (not the always-true row) this step."""

    P_FIELDS = (
        ("tool", kg.TOOL_SIZE), ("tip", 3), ("centre", 3), ("D", 6), ("law", 7),
        ("q_min", "nv"), ("q_max", "nv"), ("v_max", "nv"), ("normals", "2m"),
    )  # fmt: skip
    W_FIELDS = (
        ("R", 9), ("p", 3), ("J", "6nv"), ("truth", kg.SNAP_SIZE), ("seen", kg.SNAP_SIZE),
        ("nxt", kg.SNAP_SIZE), ("fig", 3), ("prev", 6), ("last", 4), ("pp", PROJECTION_SIZE),
        ("v_t", 3), ("c", "nv"), ("low", "nvnv"), ("L", 18), ("BL", 12), ("g", 6), ("pd", 2),
        ("v_base", "k"), ("hist", 7), ("mm", 3), ("seen_m", 4), ("dR", 9), ("dp", 3),
        ("Rn", 9), ("pn", 3), ("best", "nv"), ("Rm", 9), ("pm", 3), ("diag", 2), ("twist", 6),
        ("apf", "3nv"), ("damping", 1),
    )  # fmt: skip

    def __init__(self, nv: int, k: int, facets: int) -> None:
        sizes = {"nv": nv, "3nv": 3 * nv, "6nv": 6 * nv, "nvnv": nv * nv, "k": k, "2m": 2 * facets}
        self.P_size = self.W_size = 0
        self.names: list[str] = []
        offsets: list[int] = []
        self.sizes: dict[str, int] = {}
        for vec, fields, start in (("P", self.P_FIELDS, N_SCALARS), ("W", self.W_FIELDS, 0)):
            at = start
            for name, size in fields:
                n = sizes[size] if isinstance(size, str) else size
                self.names.append(name)
                offsets.append(at)
                self.sizes[name] = n
                at += n
            setattr(self, f"{vec}_size", at)
        self.off = np.array(offsets, dtype=np.int64)
        self.index = {n: i for i, n in enumerate(self.names)}


# indices into off, in the order of Layout.P_FIELDS then W_FIELDS
(O_TOOL, O_TIP, O_CENTRE, O_D, O_LAW, O_QMIN, O_QMAX, O_VMAX, O_NORMALS) = range(9)  # fmt: skip
(O_R, O_P, O_J, O_TRUTH, O_SEEN, O_NXT, O_FIG, O_PREV, O_LAST, O_PP, O_VT, O_C, O_LOW,
 O_L, O_BL, O_G, O_PD, O_VBASE, O_HIST, O_MM, O_SEENM, O_DR, O_DP, O_RN, O_PN, O_BEST,
 O_RM, O_PM, O_DIAG, O_TWIST, O_APF, O_DAMPING) = range(9, 41)  # fmt: skip


@inline
def _v(A: np.ndarray, off: np.ndarray, i: int, n: int) -> np.ndarray:
    return A[off[i] : off[i] + n]


@inline
def _m(A: np.ndarray, off: np.ndarray, i: int, r: int, c: int) -> np.ndarray:
    return A[off[i] : off[i] + r * c].reshape((r, c))
