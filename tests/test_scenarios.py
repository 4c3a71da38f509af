"""Scenario files: the built-ins load, bad input fails with one clear message."""

from __future__ import annotations

import pytest

from qpucm.exceptions import ConfigError, QpucmError, UnknownNameError
from qpucm.scenarios import apply_overrides, builtin_names, load_scenario, load_spec, parse_scenario

PAPER_SCENARIOS = [
    "outside-6.1",
    "rcm-helix-6.2",
    "ucm-word-6.3",
    "rcm-spiral-7.2",
    "ucm-spiral-straight-7.3",
    "ucm-spiral-curved-7.3",
]


def test_every_paper_scenario_is_built_in():
    assert set(PAPER_SCENARIOS) <= set(builtin_names())


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_builtin_scenarios_load_in_si_units(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert 0 < sc.dt <= 0.05
    assert 1e-3 < sc.tool.length < 0.2  # metres
    assert sc.description.strip()


BAD = [
    ({"unknown_key": 1}, "unknown_key: unknown key"),
    ({"tool.radius_mm": -16}, r"tool.radius_mm: must be >= 1"),
    ({"tool.radius_mm": "'big'"}, r"tool.radius_mm: must be a number"),
    ({"incision.d_min_mm": 2.0}, r"incision.d_min_mm: d_min \(2 mm\) must be below d_max"),
    ({"incision.d_cri_mm": 1.0}, r"incision.d_cri_mm"),
    ({"controller": "magic"}, r"controller: 'magic' is not allowed; allowed: paper, qp"),
    ({"robot": "r2d2"}, r"robot: 'r2d2' is not allowed; allowed: ideal, spacefab, panda"),
    ({"tool.shaft_length_mm": 1, "tool.arc_angle_deg": 20}, r"tool: too short"),
    ({"gains.beta": 3}, r"gains.beta: must be < 0"),
    ({"Te_s": 0}, r"Te_s: must be > 0"),
    ({"path.type": "zigzag"}, r"path.type"),
    ({"tool.type": "banana"}, r"tool.type: 'banana' is not allowed"),
    ({"incision.mode": "loose"}, r"incision.mode"),
    ({"paper.priority": "first"}, r"paper.priority"),
]


@pytest.mark.parametrize("changes,message", BAD)
def test_bad_scenarios_raise_one_clear_error(changes, message):
    spec = load_spec("ucm-word-6.3")
    spec = apply_overrides(spec, [f"{k}={v}" for k, v in changes.items()])
    with pytest.raises(ConfigError, match=message):
        parse_scenario(spec)


def test_zero_length_path_is_rejected():
    spec = apply_overrides(load_spec("rcm-helix-6.2"), ["path={type: line, length_mm: 0}"])
    with pytest.raises(ConfigError, match="path"):
        parse_scenario(spec)


def test_unknown_scenario_lists_the_builtins():
    with pytest.raises(UnknownNameError, match="rcm-helix-6.2"):
        load_scenario("no-such-scenario")


def test_override_of_a_scalar_as_section_is_an_error():
    with pytest.raises(ConfigError, match="is not a section"):
        apply_overrides({"Te_s": 0.01}, ["Te_s.x=1"])


def test_hole_radius_gives_d_max():
    spec = apply_overrides(
        load_spec("ucm-word-6.3"),
        ["incision={mode: ucm, hole_radius_mm: 1.75, tool_radius_mm: 0.5}"],
    )
    sc = parse_scenario(spec)
    assert sc.incision.d_max == pytest.approx(1.25e-3)
    assert sc.incision.d_min < sc.incision.d_max < sc.incision.d_cri


def test_user_file_with_csv_path(tmp_path):
    (tmp_path / "curve.csv").write_text("x,y,z\n0,0,0\n0,0,-8\n1,0.5,-9\n2,0,-9.5\n")
    (tmp_path / "mine.yaml").write_text(
        "name: mine\n"
        "tool: {type: straight, length_mm: 40}\n"
        "incision: {mode: rcm}\n"
        "path: {type: csv, file: curve.csv}\n"
    )
    sc = load_scenario(str(tmp_path / "mine.yaml"))
    assert sc.path is not None and sc.path.length > 9e-3


def test_all_loader_errors_are_qpucm_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(QpucmError, match="not valid YAML"):
        load_scenario(str(bad))
    bad.write_text("- just\n- a list\n")
    with pytest.raises(QpucmError, match="mapping"):
        load_scenario(str(bad))


def test_exponent_numbers_without_a_dot_are_numbers():
    """YAML 1.1 would read 1e-4 as a string; qpucm's loader reads it as a number."""
    sc = load_scenario("ucm-word-6.3", ["qp.eps_twist=1e-4", "gains.lambda=5E0"])
    assert sc.qp["eps_twist"] == 1e-4 and sc.gains.lam == 5.0


def test_pivot_weight_keeps_the_tool_near_the_centre_of_the_hole():
    from qpucm.scenarios import run_scenario

    free = run_scenario(load_scenario("ucm-word-6.3", ["max_time_s=12"]), "qp").metrics()
    pivot = run_scenario(
        load_scenario("ucm-word-6.3", ["max_time_s=12", "qp.pivot_weight=1"]), "qp"
    ).metrics()
    assert free["inside"]["lateral_mm"]["median"] > 1.0  # the regulariser slides to the wall
    assert pivot["inside"]["lateral_mm"]["median"] < 0.2
    assert pivot["inside"]["ucm_violations"] == 0


@pytest.mark.parametrize("centre_mm", [[0, 0, 0], [3, 0, 0], [5, -2, 1]])
def test_entry_starts_at_the_incision_centre(centre_mm):
    import numpy as np

    sc = load_scenario("ucm-word-6.3", [f"incision.centre_mm={centre_mm}"])
    centre = np.asarray(centre_mm, float) * 1e-3
    assert np.allclose(sc.path.start(), centre, atol=1e-15)
    assert np.allclose(sc.path.point(13e-3), centre + [0, 0, -13e-3], atol=1e-12)


# Modules below the configuration layer never import it (issue 11: one-way layers).
BASE_MODULES = ["qpucm/fields.py", "qpucm/units.py", "qpucm/sensing.py", "qpucm/io.py",
                "qpucm/geometry/paths.py", "qpucm/controllers/qp.py"]  # fmt: skip


@pytest.mark.parametrize("module", BASE_MODULES)
def test_lower_layers_do_not_import_the_scenarios(module):
    import ast
    from pathlib import Path

    import qpucm

    tree = ast.parse((Path(qpucm.__file__).parent.parent / module).read_text(encoding="utf-8"))
    imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m.startswith("qpucm.scenarios")], imported
