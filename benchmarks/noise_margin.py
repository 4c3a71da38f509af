"""The noise-margin study (issue 7) is the predefined sweep ``noise-margin`` (issue 13):
runs missing from benchmarks/results/noise_margin/ are run, then the table and the plot are
written to benchmarks/results/noise_margin.md and docs/img/noise_margin.png.

    python benchmarks/noise_margin.py     # = qpucm sweep noise-margin --out ... ; --report
"""

from pathlib import Path

from qpucm.sweep.report import write_report
from qpucm.sweep.spec import load_sweep_spec
from qpucm.sweep.sweep import run_sweep

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

if __name__ == "__main__":
    spec = load_sweep_spec("noise-margin")
    print(run_sweep(spec, RESULTS / "noise_margin"))
    md = write_report(spec, RESULTS / "noise_margin", RESULTS / "noise_margin.md",
                      ROOT / "docs" / "img" / "noise_margin.png")  # fmt: skip
    print(md.read_text())
