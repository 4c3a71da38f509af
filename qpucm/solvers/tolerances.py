"""The tolerances every path to a backend uses, native adapter or qpsolvers alike.

One table, so that ``qpucm bench`` compares native and qpsolvers calls at the same accuracy.
Why each value: see the adapter modules (e.g. ProxQP's duality-gap check: without it an
active bound was reported solved 2e-5 away).
"""

from __future__ import annotations

TOLERANCES: dict[str, dict[str, object]] = {
    "proxqp": {
        "eps_abs": 1e-9,
        "eps_rel": 0.0,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-9,
        "eps_duality_gap_rel": 0.0,
    },
    "osqp": {
        "eps_abs": 1e-5,
        "eps_rel": 1e-5,
        "polishing": True,
        "polish_refine_iter": 5,
        "adaptive_rho_interval": 25,
        "max_iter": 20000,
        "check_termination": 10,
    },
    "daqp": {"primal_tol": 1e-9},
    "clarabel": {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10},
}
