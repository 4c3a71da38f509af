"""Scenario files (YAML, mm and degrees) and the runner that turns one into a run."""

from qpucm.scenarios.model import (
    Scenario,
    StartSpec,
    apply_overrides,
    builtin_names,
    load_scenario,
    load_spec,
    parse_scenario,
)
from qpucm.scenarios.runner import make_controller, prepare, run_scenario, start_poses

__all__ = [
    "Scenario",
    "StartSpec",
    "apply_overrides",
    "builtin_names",
    "load_scenario",
    "load_spec",
    "make_controller",
    "parse_scenario",
    "prepare",
    "run_scenario",
    "start_poses",
]
