"""One run of a sweep, as ``qpucm run`` does it, turned into one row of the result table.

Columns have three namespaces: ``cfg.*`` (the run's configuration: ``cfg.scenario``,
``cfg.controller``, ``cfg.solver``, ``cfg.seed``, ``cfg.set`` and one per axis),
``run.*`` (``run.hash``, ``run.error``, ``run.wall_s``, ``run.worker``,
``run.qpucm_version``, ``run.finished_utc``) and, at the root, the ``--json`` metrics
flattened with dots (``inside.lateral_mm.median``), whatever keys they have.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from qpucm.exceptions import QpucmError
from qpucm.sweep.runs import RunConfig

HASH = "run.hash"
ERROR = "run.error"


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted keys; lists as JSON text; non-finite floats as None."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(value, default=str)
        elif isinstance(value, float) and not math.isfinite(value):
            out[name] = None
        else:
            out[name] = value
    return out


def config_columns(rc: RunConfig) -> dict[str, Any]:
    """The ``cfg.*`` columns of a run (mappings and lists as JSON text)."""
    cols = {"cfg.seed": rc.spec.get("seed", 0), "cfg.set": " ".join(rc.overrides)}
    for key, value in rc.labels.items():
        cols[f"cfg.{key}"] = (
            json.dumps(value, sort_keys=True) if isinstance(value, (dict, list)) else value
        )
    return cols


def run_one(rc: RunConfig) -> dict[str, Any]:
    """Run ``rc`` and return its row. A qpucm error (a bad combination of values) gives a
    row with ``run.error``; anything else raises, so that the engine retries the run."""
    from qpucm.scenarios import parse_scenario, run_scenario
    from qpucm.version import __version__

    t0 = time.perf_counter()
    row: dict[str, Any] = {HASH: rc.hash, **config_columns(rc)}
    try:
        sc = parse_scenario(rc.spec, None if rc.base_dir is None else Path(rc.base_dir))
        record = run_scenario(sc, rc.controller, rc.solver or None)
        row.update(flatten(record.metrics()))
        row[ERROR] = ""
    except QpucmError as err:
        row.update({"completed": False, "reason": "error", ERROR: " ".join(str(err).split())})
    row.update(
        {
            "run.wall_s": time.perf_counter() - t0,
            "run.worker": f"{socket.gethostname()}:{os.getpid()}",
            "run.qpucm_version": __version__,
            "run.finished_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
    )
    return row
