"""Robot descriptions are found in the source tree and in the installed layout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qpucm.exceptions import UnknownNameError
from qpucm.robots import data
from qpucm.robots.data import robot_data_dir, robot_data_names

REPO = Path(__file__).resolve().parents[1]


def test_spacefab_folder_holds_params_and_readme() -> None:
    folder = robot_data_dir("spacefab")
    assert (folder / "params.yaml").is_file()
    assert (folder / "README.md").is_file()
    assert "spacefab" in robot_data_names()


@pytest.mark.parametrize("name", ["nope", "", "../robots", "spacefab/params.yaml"])
def test_unknown_name_lists_the_valid_ones(name: str) -> None:
    with pytest.raises(UnknownNameError, match="valid: .*spacefab"):
        robot_data_dir(name)


def test_installed_location_wins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = tmp_path / "qpucm"
    (pkg / "_robots" / "spacefab").mkdir(parents=True)
    monkeypatch.setattr(data, "_PACKAGE_DIR", pkg)
    assert robot_data_dir("spacefab") == pkg / "_robots" / "spacefab"
    with pytest.raises(UnknownNameError):
        robot_data_dir("panda_xyz")


def test_wheel_layout_works_from_another_directory(tmp_path: Path) -> None:
    """Mimic the wheel (pyproject: force-include robots -> qpucm/_robots) without the
    source tree on sys.path, and run from an unrelated directory."""
    site = tmp_path / "site"
    shutil.copytree(REPO / "qpucm", site / "qpucm", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "robots", site / "qpucm" / "_robots")
    deps = [p for p in sys.path if p.endswith("site-packages")]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), *deps]))
    code = (
        "import qpucm.robots.data as d, qpucm.robots.spacefab as s;"
        "print(d.robot_data_dir('spacefab')); print(s.HexapodGeometry.load().strut_length_m)"
    )
    out = subprocess.run(
        [sys.executable, "-S", "-c", code], cwd=tmp_path, env=env, capture_output=True,
        text=True, check=True, timeout=60,
    )  # fmt: skip
    lines = out.stdout.splitlines()
    assert Path(lines[0]) == site / "qpucm" / "_robots" / "spacefab"
    assert lines[1] == "(0.25, 0.25, 0.25)"
