"""Hard constraints of the QP over joint velocities, each a small class returning its rows.

Rows act on the joint velocity ``x = qdot`` (nv,). Lateral rows are written in millimetres
of motion over one period Te, so that a solver tolerance of 1e-9 means 1e-9 mm, far below
any margin that matters (a probe with metre-scaled barrier rows let ProxQP at default
tolerances pass a 1 mm bound by 0.5 mm).
"""

from qpucm.constraints.alignment import AlignmentEquality
from qpucm.constraints.base import Bounds, Constraint, Margin, Rows
from qpucm.constraints.lateral import predicted_mismatch
from qpucm.constraints.limits import JointStrokes, joint_velocity_bounds
from qpucm.constraints.rcm import RCMEquality
from qpucm.constraints.ucm import UCM_FORMS, UCMCone, UCMDamper, UCMPolyhedral, make_ucm_constraint

__all__ = [
    "UCM_FORMS",
    "AlignmentEquality",
    "Bounds",
    "Constraint",
    "JointStrokes",
    "Margin",
    "RCMEquality",
    "Rows",
    "UCMCone",
    "UCMDamper",
    "UCMPolyhedral",
    "joint_velocity_bounds",
    "make_ucm_constraint",
    "predicted_mismatch",
]
