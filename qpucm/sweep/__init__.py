"""Parameter studies (``qpucm sweep``): specs, their runs, Dask execution, a Parquet table."""

from qpucm.sweep.runs import RunConfig, config_hash, expand
from qpucm.sweep.spec import SweepSpec, load_sweep_spec, parse_sweep_spec
from qpucm.sweep.store import ResultStore, read_results
from qpucm.sweep.sweep import SweepResult, run_sweep

__all__ = [
    "ResultStore",
    "RunConfig",
    "SweepResult",
    "SweepSpec",
    "config_hash",
    "expand",
    "load_sweep_spec",
    "parse_sweep_spec",
    "read_results",
    "run_sweep",
]
