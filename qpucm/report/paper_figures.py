"""The paper's published figures (Tables II and III, Sec. 7 text), for side-by-side tables.

Keys: scenario -> lambda -> metric -> {"median", "mean", "std"} (degrees or mm).
"""

from __future__ import annotations

from typing import Any


def _s(median: float | None, mean: float, std: float) -> dict[str, float | None]:
    return {"median": median, "mean": mean, "std": std}


PAPER: dict[str, dict[float, dict[str, Any]]] = {
    "rcm-helix-6.2": {  # Table II
        0.1: {"rcm_angle_deg": _s(0, 0.007, 0.018), "pf_error_mm": _s(0.022, 0.027, 0.023)},
        1.0: {"rcm_angle_deg": _s(0, 0.001, 0.011), "pf_error_mm": _s(0.022, 0.027, 0.02)},
        10.0: {"rcm_angle_deg": _s(0, 0, 0.001), "pf_error_mm": _s(0.022, 0.027, 0.016)},
    },
    "ucm-word-6.3": {  # Table III
        0.1: {"lateral_mm": _s(1.254, 1.08, 0.328), "pf_error_mm": _s(0.082, 0.089, 0.023)},
        1.0: {"lateral_mm": _s(1.22, 1.077, 0.3), "pf_error_mm": _s(0.12, 0.133, 0.084)},
        10.0: {"lateral_mm": _s(1.175, 1.064, 0.289), "pf_error_mm": _s(0.148, 0.16, 0.097)},
    },
    "rcm-spiral-7.2": {  # Sec. 7.2, on the hexapod, camera at 20 Hz
        0.8: {"rcm_angle_deg": _s(0.035, 0.04, 0.02), "pf_error_mm": _s(0.068, 0.08, 0.05)},
    },
    "ucm-spiral-straight-7.3": {  # Sec. 7.3
        0.8: {"lateral_mm": _s(0.73, 0.67, 0.23), "pf_error_mm": _s(0.207, 0.208, 0.12)},
    },
    "ucm-spiral-curved-7.3": {  # Sec. 7.3
        0.5: {"lateral_mm": _s(0.92, 0.83, 0.28), "pf_error_mm": _s(0.24, 0.33, 0.24)},
    },
}


def paper_figures(scenario: str, lam: float) -> dict[str, Any] | None:
    """The paper's figures for ``scenario`` at ``lam``, or None."""
    for key, figs in PAPER.get(scenario, {}).items():
        if abs(key - lam) < 1e-9:
            return figs
    return None
