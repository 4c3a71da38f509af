"""qpucm: steer a robot-held straight or curved tool through an incision (RCM/UCM) while its
tip follows a 3D path, with the paper's null-space controller or a per-step QP.

The public API, importable from here (loaded on first use, so ``import qpucm`` stays cheap)::

    import qpucm

    sc = qpucm.load_scenario("ucm-word-6.3")
    ctrl, drive = qpucm.prepare(sc, controller="qp", constraints=[my_constraint])
    while not ((rec := ctrl.step(drive.q)).done or rec.stop):
        if drive.command(rec.qdot, sc.dt).stopped:  # a limit or a non-finite command
            break

and, to build and solve one QP yourself, ``qpucm.build_qp(state, tasks, constraints)`` and
``qpucm.solve(state, tasks, constraints, dt, solver="daqp")``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from qpucm.exceptions import ConfigError, GeometryError, QpucmError, SolverError
from qpucm.version import __version__

#: public name -> the module that defines it
_EXPORTS = {
    # scenarios and runs
    "load_scenario": "qpucm.scenarios.model",
    "prepare": "qpucm.scenarios.runner",
    "run_scenario": "qpucm.scenarios.runner",
    "Scenario": "qpucm.scenarios.model",
    "RunRecord": "qpucm.simulation.record",
    "simulate": "qpucm.simulation.simulator",
    # controllers
    "QPController": "qpucm.controllers.qp",
    "QPOptions": "qpucm.controllers.qp",
    "PaperController": "qpucm.controllers.paper",
    "Gains": "qpucm.controllers.base",
    "StepRecord": "qpucm.controllers.base",
    "SafetyOptions": "qpucm.constraints.monitor",
    # the QP core and its protocols
    "State": "qpucm.tasks.state",
    "Task": "qpucm.tasks.objectives",
    "Constraint": "qpucm.constraints.base",
    "Rows": "qpucm.constraints.base",
    "Bounds": "qpucm.constraints.base",
    "Margin": "qpucm.constraints.base",
    "build_qp": "qpucm.qp.builder",
    "solve": "qpucm.qp.solve",
    # constraints
    "RCMEquality": "qpucm.constraints.rcm",
    "UCMPolyhedral": "qpucm.constraints.ucm",
    "UCMDamper": "qpucm.constraints.ucm",
    "UCMCone": "qpucm.constraints.ucm",
    "UCMPort": "qpucm.constraints.port",
    "Canal": "qpucm.constraints.canal",
    "DirectionCone": "qpucm.constraints.cone",
    "JointStrokes": "qpucm.constraints.limits",
    "KernelConstraint": "qpucm.constraints.kernel",
    "ToolClearance": "qpucm.constraints.clearance",
    "ObstacleClearance": "qpucm.constraints.clearance",
    # several instruments
    "MultiScenario": "qpucm.scenarios.instruments",
    "load_multi_scenario": "qpucm.scenarios.instruments",
    "run_instruments": "qpucm.instruments.run",
    "MultiRunRecord": "qpucm.instruments.record",
    # geometry and robots
    "Incision": "qpucm.geometry.incision",
    "Pose": "qpucm.geometry.se3",
    "Drive": "qpucm.robots.base",
    "IdealRobot": "qpucm.robots.ideal",
    "PinocchioRobot": "qpucm.robots.pinocchio_robot",
}

__all__ = [
    "ConfigError",
    "GeometryError",
    "QpucmError",
    "SolverError",
    "__version__",
    "load_scenario",
    "prepare",
    "run_scenario",
    "Scenario",
    "RunRecord",
    "simulate",
    "QPController",
    "QPOptions",
    "PaperController",
    "Gains",
    "StepRecord",
    "SafetyOptions",
    "State",
    "Task",
    "Constraint",
    "Rows",
    "Bounds",
    "Margin",
    "build_qp",
    "solve",
    "RCMEquality",
    "UCMPolyhedral",
    "UCMDamper",
    "UCMCone",
    "UCMPort",
    "Canal",
    "DirectionCone",
    "JointStrokes",
    "KernelConstraint",
    "ToolClearance",
    "ObstacleClearance",
    "MultiScenario",
    "load_multi_scenario",
    "run_instruments",
    "MultiRunRecord",
    "Incision",
    "Pose",
    "Drive",
    "IdealRobot",
    "PinocchioRobot",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'qpucm' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load on first use
    from qpucm.constraints.base import Bounds, Constraint, Margin, Rows
    from qpucm.constraints.canal import Canal
    from qpucm.constraints.clearance import ObstacleClearance, ToolClearance
    from qpucm.constraints.cone import DirectionCone
    from qpucm.constraints.kernel import KernelConstraint
    from qpucm.constraints.limits import JointStrokes
    from qpucm.constraints.monitor import SafetyOptions
    from qpucm.constraints.port import UCMPort
    from qpucm.constraints.rcm import RCMEquality
    from qpucm.constraints.ucm import UCMCone, UCMDamper, UCMPolyhedral
    from qpucm.controllers.base import Gains, StepRecord
    from qpucm.controllers.paper import PaperController
    from qpucm.controllers.qp import QPController, QPOptions
    from qpucm.geometry.incision import Incision
    from qpucm.geometry.se3 import Pose
    from qpucm.instruments.record import MultiRunRecord
    from qpucm.instruments.run import run_instruments
    from qpucm.qp.builder import build_qp
    from qpucm.qp.solve import solve
    from qpucm.robots.base import Drive
    from qpucm.robots.ideal import IdealRobot
    from qpucm.robots.pinocchio_robot import PinocchioRobot
    from qpucm.scenarios.instruments import MultiScenario, load_multi_scenario
    from qpucm.scenarios.model import Scenario, load_scenario
    from qpucm.scenarios.runner import prepare, run_scenario
    from qpucm.simulation.record import RunRecord
    from qpucm.simulation.simulator import simulate
    from qpucm.tasks.objectives import Task
    from qpucm.tasks.state import State
