"""Tasks: each computes an error and its interaction matrix under the body twist of R_e."""

from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import Snapshot, snapshot
from qpucm.tasks.lateral import LateralTask
from qpucm.tasks.spring import spring_stiffness

__all__ = ["AlignmentTask", "LateralTask", "Snapshot", "snapshot", "spring_stiffness"]
