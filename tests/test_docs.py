"""The API reference (``docs/``) builds with Sphinx with warnings as errors, and documents every
public name: ``qpucm.__all__`` and every module of the package areas it has a page for.

The build runs once per session (about 25 s of CPU); its inventory (``objects.inv``) is what
the other tests read.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: the package areas with an API page (docs/api/<area>.rst)
AREAS = (
    "scenarios",
    "controllers",
    "constraints",
    "tasks",
    "qp",
    "robots",
    "geometry",
    "anatomy",
    "simulation",
    "instruments",
)


def sphinx_build(source: Path, out: Path) -> subprocess.CompletedProcess[str]:
    """``sphinx-build -W --keep-going -b html source out`` in a child process."""
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    return subprocess.run(
        [*command, str(source), str(out)], capture_output=True, text=True, timeout=600
    )


def inventory(html: Path) -> dict[str, str]:
    """``{name: "domain:role"}`` of a built site's ``objects.inv`` (version 2: four header
    lines, then zlib-compressed lines ``name domain:role priority uri display-name``)."""
    raw = (html / "objects.inv").read_bytes()
    header_end = 0
    for _ in range(4):
        header_end = raw.index(b"\n", header_end) + 1
    entries: dict[str, str] = {}
    for line in zlib.decompress(raw[header_end:]).decode("utf-8").splitlines():
        match = re.match(r"(.+?)\s+(\S+:\S+)\s+-?\d+\s", line)
        if match:
            entries[match.group(1)] = match.group(2)
    return entries


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("docs") / "html"
    done = sphinx_build(DOCS, out)
    assert done.returncode == 0, f"the docs build warned or failed:\n{done.stderr[-6000:]}"
    return out


def test_the_docs_build_without_a_warning(site: Path) -> None:
    assert (site / "index.html").is_file()
    assert (site / "guides" / "own_constraint.html").is_file()
    assert (site / "units.html").is_file()


def test_every_public_name_is_documented_where_it_is_defined(site: Path) -> None:
    import qpucm

    documented = inventory(site)
    missing = []
    for name in qpucm.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(qpucm, name)
        target = f"{obj.__module__}.{obj.__qualname__}"
        if target not in documented:
            missing.append(f"qpucm.{name} ({target})")
    assert not missing, f"not in the reference: {', '.join(missing)}"


def test_every_module_of_the_areas_has_its_section(site: Path) -> None:
    import pkgutil

    documented = inventory(site)
    missing = []
    for area in AREAS:
        package = importlib.import_module(f"qpucm.{area}")
        for module in pkgutil.iter_modules(package.__path__):
            name = f"qpucm.{area}.{module.name}"
            if not module.name.startswith("_") and documented.get(name) != "py:module":
                missing.append(name)
    assert not missing, f"modules without a section: {', '.join(missing)}"


def test_the_state_and_the_rows_are_documented_with_their_units(site: Path) -> None:
    """The pages the issue asked for say what a row and the objective are measured in."""
    units = (site / "units.html").read_text("utf-8")
    assert "millimetres of motion over one" in units
    assert "(mm/s)^2" in units
    state = (site / "api" / "tasks.html").read_text("utf-8")
    assert 'id="qpucm.tasks.state.State"' in state
    assert 'id="qpucm.tasks.geometry.point_velocity_matrix"' in state
    assert "TypeAliasForwardRef" not in state  # signatures name the alias, Array


def test_a_warning_fails_the_build(tmp_path: Path) -> None:
    """The same command on a page with a broken directive: -W makes it fail, naming it."""
    source = tmp_path / "src"
    source.mkdir()
    (source / "conf.py").write_text('project = "broken"\n', "utf-8")
    (source / "index.rst").write_text("Title\n=====\n\n.. no-such-directive::\n", "utf-8")
    done = sphinx_build(source, tmp_path / "html")
    assert done.returncode != 0
    assert "no-such-directive" in done.stderr
