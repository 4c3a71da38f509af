"""The simulator, the run record and its metrics."""

from qpucm.simulation.record import RunRecord
from qpucm.simulation.simulator import Probe, simulate

__all__ = ["Probe", "RunRecord", "simulate"]
