"""The run record: the time series of one run, its events, and the metrics computed from it.

The record is what the replay, the plots, the socket link and the benchmarks consume. It is
saved as one ``.npz`` file (arrays plus a JSON header) written atomically.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.io import atomic_write_bytes

#: A step counts as a UCM violation when the lateral distance passes d_max by more than this.
UCM_VIOLATION_TOLERANCE_M = 1e-6

PHASES = ("outside", "inside")


@dataclass
class RunRecord:
    """Time series of one run, sampled at the start of every control step.

    Every array has one row per step (N rows). Positions are in the world frame, m.

    Attributes:
        scenario, controller: names; ``solver`` the QP backend or None.
        dt_s: control period Te, s.
        mode: ``"rcm"`` or ``"ucm"``; ``d_min_m``, ``d_max_m``, ``d_cri_m`` its bounds (m).
        completed: True when the task finished (end of path, or approach for outside-only).
        reason: why the run ended.
        t_s (N,): time, s. phase (N,): 0 outside, 1 inside.
        tip_world_m (N, 3): tool tip. path_point_m (N, 3): its projection on the path.
        pf_error_m (N,): ||d_pf||. rcm_angle_deg (N,): misalignment of eq. 11, degrees.
        lateral_m (N,): true ||d_rcm|| (tool's closest point to O_r), m.
        s_path_m (N,): progress along the path, m.
        q (N, nq): configuration. qdot_cmd (N, nv): command; qdot (N, nv): applied.
        twist (N, 6): commanded body twist of R_e.
        pose (N, 4, 4): world <- R_e.
        alpha_obs (N,), region (N,) str: the paper's spring and UCM region.
        step_time_s, geometry_s, build_s, solve_s (N,): timings of the controller step.
        iterations (N,), residual (N,), slack (N,): solver data (0 for the paper).
        limit_events (N,): how many drive limit interventions happened at that step.
        margin_m (N,): true margin of the lateral constraint at the pose reached when the
            step began (RCM: ``-lateral``; UCM: ``d_max - lateral``), m; NaN outside.
        breach (N,) bool: a hard constraint (lateral or stroke) was breached at that pose by
            more than the monitor's tolerance (see :mod:`qpucm.constraints.monitor`).
        events: list of dicts (limit events, stops, solver failures, the first step of each
            breach episode with ``kind == "breach"``), in order.
        meta: free-form metadata (scenario spec, versions).
    """

    scenario: str
    controller: str
    solver: str | None
    dt_s: float
    mode: str
    d_min_m: float
    d_max_m: float
    d_cri_m: float
    completed: bool = False
    reason: str = ""
    t_s: Array = field(default_factory=lambda: np.zeros(0))
    phase: Array = field(default_factory=lambda: np.zeros(0, np.int8))
    tip_world_m: Array = field(default_factory=lambda: np.zeros((0, 3)))
    path_point_m: Array = field(default_factory=lambda: np.zeros((0, 3)))
    pf_error_m: Array = field(default_factory=lambda: np.zeros(0))
    rcm_angle_deg: Array = field(default_factory=lambda: np.zeros(0))
    lateral_m: Array = field(default_factory=lambda: np.zeros(0))
    s_path_m: Array = field(default_factory=lambda: np.zeros(0))
    q: Array = field(default_factory=lambda: np.zeros((0, 0)))
    qdot_cmd: Array = field(default_factory=lambda: np.zeros((0, 0)))
    qdot: Array = field(default_factory=lambda: np.zeros((0, 0)))
    twist: Array = field(default_factory=lambda: np.zeros((0, 6)))
    pose: Array = field(default_factory=lambda: np.zeros((0, 4, 4)))
    alpha_obs: Array = field(default_factory=lambda: np.zeros(0))
    region: Array = field(default_factory=lambda: np.zeros(0, dtype="<U10"))
    step_time_s: Array = field(default_factory=lambda: np.zeros(0))
    geometry_s: Array = field(default_factory=lambda: np.zeros(0))
    build_s: Array = field(default_factory=lambda: np.zeros(0))
    solve_s: Array = field(default_factory=lambda: np.zeros(0))
    iterations: Array = field(default_factory=lambda: np.zeros(0, np.int32))
    residual: Array = field(default_factory=lambda: np.zeros(0))
    slack: Array = field(default_factory=lambda: np.zeros(0))
    limit_events: Array = field(default_factory=lambda: np.zeros(0, np.int32))
    margin_m: Array = field(default_factory=lambda: np.zeros(0))
    breach: Array = field(default_factory=lambda: np.zeros(0, bool))
    events: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    _ARRAYS = (
        "t_s",
        "phase",
        "tip_world_m",
        "path_point_m",
        "pf_error_m",
        "rcm_angle_deg",
        "lateral_m",
        "s_path_m",
        "q",
        "qdot_cmd",
        "qdot",
        "twist",
        "pose",
        "alpha_obs",
        "region",
        "step_time_s",
        "geometry_s",
        "build_s",
        "solve_s",
        "iterations",
        "residual",
        "slack",
        "limit_events",
        "margin_m",
        "breach",
    )
    _SCALARS = (
        "scenario",
        "controller",
        "solver",
        "dt_s",
        "mode",
        "d_min_m",
        "d_max_m",
        "d_cri_m",
        "completed",
        "reason",
    )

    @property
    def steps(self) -> int:
        return int(len(self.t_s))

    @property
    def inside(self) -> Array:
        """Boolean mask (N,) of the inside-phase steps."""
        return self.phase == 1

    def ucm_violation_mask(self) -> Array:
        """Boolean mask (N,) of inside steps with lateral > d_max + 1e-3 mm (UCM only)."""
        if self.mode != "ucm":
            return np.zeros(self.steps, bool)
        return np.logical_and(
            self.inside, self.lateral_m > self.d_max_m + UCM_VIOLATION_TOLERANCE_M
        )

    def metrics(self) -> dict[str, Any]:
        """The stable ``--json`` metrics of the foundation issue (inside phase only)."""
        m = self.inside
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "solver": self.solver,
            "completed": bool(self.completed),
            "reason": self.reason,
            "steps": self.steps,
            "dt_s": float(self.dt_s),
            "inside": {
                "rcm_angle_deg": _stats(self.rcm_angle_deg[m]),
                "lateral_mm": _stats(1e3 * self.lateral_m[m]),
                "pf_error_mm": _stats(1e3 * self.pf_error_m[m]),
                "ucm_violations": int(self.ucm_violation_mask().sum()),
                "joint_limit_violations": int(self.limit_events[m].sum()),
            },
            "step_time_us": {
                "median": _num(np.median(self.step_time_s) * 1e6 if self.steps else math.nan),
                "p99": _num(np.percentile(self.step_time_s, 99) * 1e6 if self.steps else math.nan),
            },
            "joint_limit_events_total": int(self.limit_events.sum()),
            "breaches": self.breach_summary(),
            "path_progress": _num(self.meta.get("path_progress", math.nan)),
        }

    def breach_summary(self) -> dict[str, Any]:
        """Steps in breach of a hard constraint at the reached pose: ``total`` (steps with
        any breach, plus the final pose), per constraint, and the first one's message."""
        per: dict[str, int] = {k: int(v) for k, v in self.meta.get("breaches", {}).items()}
        first = next((e["reason"] for e in self.events if e.get("kind") == "breach"), None)
        final = any(e.get("final") for e in self.events if e.get("kind") == "breach")
        total = int(np.count_nonzero(self.breach)) + int(final)
        return {"total": total, "by_constraint": per, "first": first}

    def header(self) -> dict[str, Any]:
        """The scalar fields, events and metadata, JSON-serialisable."""
        head = {k: getattr(self, k) for k in self._SCALARS}
        head["events"] = self.events
        head["meta"] = self.meta
        return head

    def save(self, path: str | FsPath) -> FsPath:
        """Write the record to ``path`` (``.npz``) atomically; returns the path."""
        import io

        path = FsPath(path)
        buf = io.BytesIO()
        arrays = {k: np.asarray(getattr(self, k)) for k in self._ARRAYS}
        header = json.dumps(self.header(), default=_json_default)
        np.savez_compressed(buf, __header__=np.array(header), **arrays)  # type: ignore[arg-type]
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str | FsPath) -> RunRecord:
        """Read a record written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["__header__"]))
            arrays = {k: data[k] for k in cls._ARRAYS if k in data}
        scalars = {k: header[k] for k in cls._SCALARS}
        return cls(**scalars, **arrays, events=header["events"], meta=header["meta"])


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _stats(x: Array) -> dict[str, float | None]:
    if len(x) == 0:
        return {"median": None, "mean": None, "std": None, "max": None}
    return {
        "median": _num(np.median(x)),
        "mean": _num(np.mean(x)),
        "std": _num(np.std(x)),
        "max": _num(np.max(x)),
    }


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")
