"""Controllers: the paper's null-space scheme and the per-step QP, behind one interface."""

from qpucm.controllers.base import Controller, Gains, StepRecord
from qpucm.controllers.paper import PaperController

CONTROLLER_NAMES = ("paper", "qp")

__all__ = ["CONTROLLER_NAMES", "Controller", "Gains", "PaperController", "StepRecord"]
