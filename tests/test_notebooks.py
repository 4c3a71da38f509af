"""The notebooks in ``notebooks/`` run headless from top to bottom, as CI runs them.

Each is executed with nbclient in a fresh kernel (working directory: a temporary folder);
any cell error fails the test. The stored notebooks must carry no outputs. Without nbclient,
nbformat or ipykernel the execution tests skip, unless ``QPUCM_REQUIRE_NOTEBOOKS=1`` (CI).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = (
    "compare_controllers",
    "benchmark_solvers",
    "embed_controller",
    "sweep_noise_margin",
    "two_instruments",
)
CELL_TIMEOUT_S = 180


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_stored_without_outputs(name):
    book = json.loads((NOTEBOOKS / f"{name}.ipynb").read_text("utf-8"))
    code = [c for c in book["cells"] if c["cell_type"] == "code"]
    assert code, "a notebook without code"
    for c in code:
        assert c.get("outputs") == [] and c.get("execution_count") is None, c["source"][:80]


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes_headless(name, tmp_path, monkeypatch):
    if os.environ.get("QPUCM_REQUIRE_NOTEBOOKS") == "1":  # CI: a missing package fails
        import ipykernel  # noqa: F401
        import nbclient
        import nbformat
    else:
        nbformat = pytest.importorskip("nbformat", reason="pip install nbformat nbclient ipykernel")
        nbclient = pytest.importorskip("nbclient", reason="pip install nbclient ipykernel")
        pytest.importorskip("ipykernel", reason="pip install ipykernel")
    monkeypatch.setenv("MPLBACKEND", "Agg")  # as in .ci/run: the notebooks ask for inline
    book = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        book,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
        allow_errors=False,
    )
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError on the first failing cell
    elapsed = time.perf_counter() - t0
    errors = [
        o for c in book.cells if c.cell_type == "code" for o in c.outputs
        if o.get("output_type") == "error"
    ]  # fmt: skip
    assert not errors, errors
    # Every code cell ran, and the figures were drawn.
    code = [c for c in book.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in code)
    images = sum("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    assert images >= 1, f"{name}: no figure drawn"
    print(f"{name}: {elapsed:.1f} s")
