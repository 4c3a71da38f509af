"""Parameter studies (``qpucm sweep``) on Dask, with their results in a Parquet table.

The modules, from the spec to the report (nothing is imported here, so that importing the
engine alone, as ``qpucm compare`` does, pulls in nothing else):

* :mod:`qpucm.sweep.spec`: the YAML spec, validated (``load_sweep_spec``, ``parse_sweep_spec``);
* :mod:`qpucm.sweep.runs`: its runs, their resolved configuration and hash (``expand``);
* :mod:`qpucm.sweep.execute`: one run as ``qpucm run`` does it, as one row (``run_one``);
* :mod:`qpucm.sweep.engine`: Dask clusters and completion-order execution (``map_completed``);
* :mod:`qpucm.sweep.store`: the Parquet dataset (``ResultStore``, ``read_results``);
* :mod:`qpucm.sweep.sweep`: a whole resumable sweep (``run_sweep``);
* :mod:`qpucm.sweep.report`: tables and plots (``write_report``); :mod:`qpucm.sweep.cli`.
"""
