"""Shared fixtures: tools and incisions used by several test files."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from qpucm.geometry.incision import Incision
from qpucm.geometry.tools import Tool
from qpucm.scenes import make_tools


@pytest.fixture(scope="session")
def tools() -> dict[str, Tool]:
    return make_tools()


@pytest.fixture()
def incision() -> Incision:
    return Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3, 1.5e-3)


@pytest.fixture()
def short_tmp() -> Iterator[Path]:
    """A temporary folder with a short path, for tests that compare a message holding a
    path: messages shorten long paths, and pytest's own (``tmp_path``) grows under
    pytest-xdist (``.../popen-gw0/...``). Removed after the test."""
    import shutil
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="q"))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)
