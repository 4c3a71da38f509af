"""A scenario's parts as objects: its robot, its extra constraints and its start poses.

What a run (:mod:`qpucm.scenarios.runner`) and a scene (:mod:`qpucm.viz.scene`) both build
from a scenario, without the controllers and the simulation that the runner brings: the
scene imports this module, not the runner.
"""

from __future__ import annotations

from qpucm.constraints.base import Constraint
from qpucm.geometry import start as geometry_start
from qpucm.geometry.se3 import Pose
from qpucm.robots import Robot, load_robot
from qpucm.scenarios.model import Scenario


def scenario_robot(sc: Scenario) -> Robot:
    """A new robot of the scenario's ``robot:`` entry (unplaced)."""
    return sc.robot_spec.build() if sc.robot_spec is not None else load_robot(sc.robot)


def extra_constraints(sc: Scenario) -> list[Constraint]:
    """The scenario's ``constraints:`` entries as constraint objects (new ones per call)."""
    from qpucm.scenarios.extra_constraints import make_extra_constraint

    return [
        make_extra_constraint(spec, f"constraints[{k}]", sc.incision)
        for k, spec in enumerate(sc.constraints)
    ]


def start_poses(sc: Scenario) -> tuple[Pose, Pose]:
    """(home pose, start pose) of the scenario's ``start:`` section, both world <- R_e
    (:func:`qpucm.geometry.start.start_poses`): an inside start puts the tip at the path's
    start (offset), an outside one at the incision centre (offset)."""
    st = sc.start
    inside = st.phase == "inside" and sc.path is not None
    path_start = sc.path.start() if inside and sc.path is not None else None
    return geometry_start.start_poses(
        sc.tool, sc.incision, st.tip_offset, st.tilt, st.roll, path_start
    )


def robot_constraints(sc: Scenario, robot: Robot) -> list[Constraint]:
    """The hard constraints that the scenario's robot brings (new ones per call): a PI
    hexapod driven over GCS (``robot: {type: pi-gcs}``) refuses a target beyond its travel
    ranges, so the controller holds them (:func:`qpucm.constraints.travel.spacefab_travel`,
    about the incision centre, where the backend puts the pivot); ``robot`` is placed."""
    if sc.robot_spec is None or sc.robot_spec.gcs is None:
        return []
    from qpucm.constraints.travel import spacefab_travel
    from qpucm.robots.spacefab import SpaceFab

    assert isinstance(robot, SpaceFab)  # a pi-gcs robot is the SpaceFAB model
    return list(spacefab_travel(robot, sc.incision.centre))
