"""The run record: the time series of one run, its events, and the metrics computed from it.

The record is what the replay, the plots, the socket link and the benchmarks consume. It is
saved as one ``.npz`` file (arrays plus a JSON header) written atomically.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array
from qpucm.io import atomic_write_bytes

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

#: A step counts as a UCM violation when the lateral distance passes d_max by more than this.
UCM_VIOLATION_TOLERANCE_M = 1e-6

#: Exit statuses of a run (``qpucm run``; :func:`exit_status`): the task completed with no
#: breach; the run stopped short of it (a stop, the time limit) with no breach; the record
#: holds a breach (a hard constraint past the monitor's tolerance, or a UCM violation, at
#: any pose reached, the final one included), completed or not.
EXIT_COMPLETED, EXIT_STOPPED, EXIT_BREACH = 0, 1, 3

PHASES = ("outside", "inside")

#: A point of the path counts as visited when the tip's trace passes within this distance, m.
PATH_VISIT_DISTANCE_M = 5e-5

#: Spacing of the path samples that :func:`path_skipped_length` checks, m.
PATH_SAMPLE_SPACING_M = 1e-5

_BLOCK = 64  # path samples per block: one bounding sphere prunes the trace for all of them
_SEGMENT_CHUNK = 2048  # trace segments per exact distance evaluation (bounds the memory)
_PAIRS = 1 << 20  # (block, segment) pairs screened at once (bounds the memory)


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
        iterations (N,), residual (N,), slack (N,): solver data (0 for the paper);
            ``iterations`` is the step's last solve's.
        solves (N,), iterations_total (N,): the QP solves of each step and their iterations
            summed (-1: the backend does not report them; 0 for the paper).
        limit_events (N,): how many drive limit interventions happened at that step.
        margin_m (N,): true margin of the lateral constraint at the pose reached when the
            step began (RCM: ``-lateral``; UCM: ``d_max - lateral``), m; NaN outside.
        breach (N,) bool: a hard constraint (lateral or stroke) was breached at that pose by
            more than the monitor's tolerance (see :mod:`qpucm.constraints.monitor`).
        constraint_margins (N, C): every hard constraint's true signed margin at the pose
            reached when the step began, SI (the unit of column j is ``margin_units[j]``: m,
            or rad for an angle or a revolute stroke), negative when breached; NaN where the
            monitor did not grade it (an inside constraint in the outside phase). Column j
            is the constraint ``margin_names[j]`` (:meth:`margin_series` by name).
        margin_names (C,), margin_units (C,): the constraints' names (``ucm``/``rcm``, the
            extra ones, ``stroke``) and units (``"m"`` or ``"rad"``).
        events: list of dicts (limit events, stops, solver failures, the first step of each
            breach episode with ``kind == "breach"``), in order.
        meta: free-form metadata (scenario spec, versions). The simulator adds
            ``final_pose`` (the pose reached after the last command, which no row holds:
            ``step``, ``phase``, true ``lateral_m``, the constraints it ``breaches``, its
            ``margins`` ``{name: margin}`` (SI); absent
            when the robot stopped, its last row then being its final pose) and ``safety``
            (:meth:`qpucm.constraints.monitor.SafetyOptions.summary`).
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
    solves: Array = field(default_factory=lambda: np.zeros(0, np.int32))
    iterations_total: Array = field(default_factory=lambda: np.zeros(0, np.int32))
    residual: Array = field(default_factory=lambda: np.zeros(0))
    slack: Array = field(default_factory=lambda: np.zeros(0))
    limit_events: Array = field(default_factory=lambda: np.zeros(0, np.int32))
    margin_m: Array = field(default_factory=lambda: np.zeros(0))
    breach: Array = field(default_factory=lambda: np.zeros(0, bool))
    constraint_margins: Array = field(default_factory=lambda: np.zeros((0, 0)))
    margin_names: list[str] = field(default_factory=list)
    margin_units: list[str] = field(default_factory=list)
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
        "solves",
        "iterations_total",
        "residual",
        "slack",
        "limit_events",
        "margin_m",
        "breach",
        "constraint_margins",
    )
    #: Lists of the header that a record written before them does not hold (then empty).
    _LISTS = ("margin_names", "margin_units")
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

    def final_lateral_over(self) -> float | None:
        """The true lateral distance (m) of the pose reached after the last command (which
        no step's row holds) when that pose, in the inside phase, passed the lateral bound:
        a UCM violation (above d_max by more than :data:`UCM_VIOLATION_TOLERANCE_M`) or a
        breach of the incision's constraint by the monitor; None otherwise (also when the
        robot stopped, as its last row is then its final pose)."""
        fin = self.meta.get("final_pose")
        if not fin or fin.get("phase") != "inside":
            return None
        lateral = float(fin["lateral_m"])
        violation = self.mode == "ucm" and lateral > self.d_max_m + UCM_VIOLATION_TOLERANCE_M
        return lateral if violation or self.mode in fin.get("breaches", ()) else None

    def ucm_violations(self) -> int:
        """The poses reached in the inside phase with lateral > d_max + 1e-3 mm (UCM only):
        the steps of :meth:`ucm_violation_mask`, and the final pose."""
        n = int(self.ucm_violation_mask().sum())
        if self.mode != "ucm":  # an RCM breach is a breach, not a UCM violation
            return n
        fin = self.final_lateral_over()
        return n + int(fin is not None and fin > self.d_max_m + UCM_VIOLATION_TOLERANCE_M)

    def metrics(self) -> dict[str, Any]:
        """The stable ``--json`` metrics of the foundation issue (inside phase only).

        The lateral max and ``ucm_violations`` cover the same poses as ``breaches``: the
        inside steps, and the pose reached after the last command when it passed the bound
        (:meth:`final_lateral_over`); the lateral median, mean and std stay those of the
        steps, sampled at the period. ``safety``: the record's safety options and how they
        lower safety (:meth:`qpucm.constraints.monitor.SafetyOptions.summary`; None when
        the record does not say)."""
        m = self.inside
        lateral = _stats(1e3 * self.lateral_m[m])
        fin = self.final_lateral_over()
        if fin is not None:
            lateral["max"] = _num(max(1e3 * fin, lateral["max"] or -math.inf))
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
                "lateral_mm": lateral,
                "pf_error_mm": _stats(1e3 * self.pf_error_m[m]),
                "ucm_violations": self.ucm_violations(),
                "joint_limit_violations": int(self.limit_events[m].sum()),
                "path_skipped_mm": _num(1e3 * self.meta.get("path_skipped_m", math.nan)),
            },
            "step_time_us": {
                "median": _num(np.median(self.step_time_s) * 1e6 if self.steps else math.nan),
                "p99": _num(np.percentile(self.step_time_s, 99) * 1e6 if self.steps else math.nan),
            },
            "joint_limit_events_total": int(self.limit_events.sum()),
            "breaches": self.breach_summary(),
            "path_progress": _num(self.meta.get("path_progress", math.nan)),
            "safety": self.meta.get("safety"),
            "margins": self.margin_summary(),
        }

    def margin_series(self, name: str) -> Array:
        """(N,) the margin of the constraint ``name`` at every step, SI (NaN: not graded).

        Raises:
            ConfigError: naming the constraints the record holds.
        """
        if name not in self.margin_names:
            held = ", ".join(self.margin_names) or "none"
            raise ConfigError("margin", f"no constraint {name!r} in the record; it has: {held}")
        return self.constraint_margins[:, self.margin_names.index(name)]

    def margin_summary(self) -> dict[str, dict[str, float | int | None]]:
        """Each constraint's smallest margin over every pose the monitor graded (the steps
        of both phases, and the final pose, :meth:`final_lateral_over`'s): ``{name:
        {"min_mm": ..., "step": k}}``, ``min_deg`` for a constraint in rad; None when it
        was never graded. ``step`` is the first step at the minimum (the final pose's is
        :attr:`steps`)."""
        final = (self.meta.get("final_pose") or {}).get("margins", {})
        out: dict[str, dict[str, float | int | None]] = {}
        for j, name in enumerate(self.margin_names):
            series = np.asarray(self.constraint_margins[:, j], float)
            if name in final:
                series = np.append(series, float(final[name]))
            graded = ~np.isnan(series)
            k = int(np.flatnonzero(graded)[np.argmin(series[graded])]) if graded.any() else -1
            rad = self.margin_units[j] == "rad" if j < len(self.margin_units) else False
            scale, key = (180.0 / math.pi, "min_deg") if rad else (1e3, "min_mm")
            out[name] = {
                key: _num(scale * series[k]) if k >= 0 else None,
                "step": k if k >= 0 else None,
            }
        return out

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
        head = {k: getattr(self, k) for k in (*self._SCALARS, *self._LISTS)}
        head["events"] = self.events
        head["meta"] = self.meta
        return head

    def arrays(self) -> dict[str, Array]:
        """The per-step arrays, by name (what :meth:`save` writes beside the header)."""
        return {k: np.asarray(getattr(self, k)) for k in self._ARRAYS}

    def save(self, path: str | FsPath) -> FsPath:
        """Write the record to ``path`` (``.npz``) atomically; returns the path."""
        return write_npz(path, self.header(), self.arrays())

    @classmethod
    def load(cls, path: str | FsPath) -> RunRecord:
        """Read a record written by :meth:`save`."""
        header, arrays = read_npz(path)
        return cls.from_parts(header, arrays)

    @classmethod
    def from_parts(cls, header: dict[str, Any], arrays: dict[str, Array]) -> RunRecord:
        """A record from its :meth:`header` and its :meth:`arrays` (as read back)."""
        scalars = {k: header[k] for k in cls._SCALARS}
        mine: dict[str, Any] = {k: arrays[k] for k in cls._ARRAYS if k in arrays}
        if "constraint_margins" not in mine:  # a record of before the margins
            mine["constraint_margins"] = np.zeros((len(mine["t_s"]), 0))
        rec = cls(**scalars, **mine, events=header["events"], meta=header["meta"])
        for k in cls._LISTS:
            setattr(rec, k, [str(v) for v in header.get(k, [])])
        return rec


def write_npz(path: str | FsPath, header: dict[str, Any], arrays: dict[str, Array]) -> FsPath:
    """Write ``arrays`` and the JSON ``header`` into one ``.npz`` at ``path``, atomically."""
    import io

    path = FsPath(path)
    buf = io.BytesIO()
    text = json.dumps(header, default=_json_default)
    np.savez_compressed(buf, __header__=np.array(text), **arrays)  # type: ignore[arg-type]
    atomic_write_bytes(path, buf.getvalue())
    return path


def read_npz(path: str | FsPath) -> tuple[dict[str, Any], dict[str, Array]]:
    """(header, arrays) of a file written by :func:`write_npz`."""
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["__header__"]))
        arrays = {k: data[k] for k in data.files if k != "__header__"}
    return header, arrays


def exit_status(record: RunRecord) -> int:
    """How a run ended, for a script: :data:`EXIT_BREACH` (3) when its record holds any
    breach or UCM violation, at any pose reached (the final one included), whether the run
    completed or stopped; else :data:`EXIT_COMPLETED` (0) when it completed, and
    :data:`EXIT_STOPPED` (1) when it stopped short. Exit 0 so means: done, and no hard
    constraint passed."""
    if record.breach_summary()["total"] or record.ucm_violations():
        return EXIT_BREACH
    return EXIT_COMPLETED if record.completed else EXIT_STOPPED


def sample_path(path: Path, spacing: float = PATH_SAMPLE_SPACING_M) -> Array:
    """Points of ``path`` (world, m) evenly spaced in arc length, at most ``spacing`` m apart,
    both ends included: shape (n, 3)."""
    n = max(2, int(math.ceil(path.length / spacing)) + 1)
    return path.sample(n)


def path_skipped_length(
    path_points: Array, trace: Array, distance: float = PATH_VISIT_DISTANCE_M
) -> float:
    """The longest stretch of a path whose every point stays farther than ``distance`` from
    a trace (the tip's recorded positions).

    Args:
        path_points: the path sampled finely, in order (n, 3), m, world frame; the stretch is
            measured along the chords between samples, and each end of a run of unvisited
            samples is placed half-way to the next (visited) sample, so the error is at most
            one sample spacing.
        trace: the tip positions in time order (N, 3), m, world frame, taken as the polyline
            through them (N = 0: nothing is visited; N = 1: a point).
        distance: how close the trace must pass for a point to count as visited, m.

    Returns:
        The stretch's arc length, m (0 when every sample is visited).

    The distance of each sample to the polyline is exact. Samples are handled in blocks of
    64: the trace segments farther from a block's bounding sphere than ``distance`` are
    dropped first, and the rest are checked 2,048 at a time, so the memory stays bounded
    for any run length.
    """
    pts = np.asarray(path_points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return 0.0
    seg = np.diff(pts, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.sqrt(np.einsum("ij,ij->i", seg, seg)))])
    far = ~_visited(pts, np.asarray(trace, dtype=float).reshape(-1, 3), distance)
    if not far.any():
        return 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], far.astype(np.int8), [0]])))
    first, last = edges[0::2], edges[1::2] - 1
    lo = np.where(first > 0, 0.5 * (s[first] + s[np.maximum(first - 1, 0)]), 0.0)
    top = len(s) - 1
    hi = np.where(last < top, 0.5 * (s[last] + s[np.minimum(last + 1, top)]), s[-1])
    return float(np.max(hi - lo))


def _visited(pts: Array, trace: Array, distance: float) -> Array:
    """Boolean (n,): sample i lies within ``distance`` of the polyline ``trace``."""
    out = np.zeros(len(pts), bool)
    if len(trace) == 0:
        return out
    a = trace[:-1] if len(trace) > 1 else trace
    d = np.diff(trace, axis=0) if len(trace) > 1 else np.zeros((1, 3))
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    mid, half = a + 0.5 * d, 0.5 * np.sqrt(dd)  # a segment lies within `half` of its middle
    n_blocks = -(-len(pts) // _BLOCK)
    padded = np.concatenate([pts, np.repeat(pts[-1:], n_blocks * _BLOCK - len(pts), axis=0)])
    blocks = padded.reshape(n_blocks, _BLOCK, 3)
    centres = blocks.mean(axis=1)
    radii = np.sqrt(np.max(np.sum((blocks - centres[:, None]) ** 2, axis=2), axis=1))
    group = max(1, _PAIRS // len(mid))  # blocks whose candidates are found in one pass
    r2 = distance * distance
    for g in range(0, n_blocks, group):
        q = centres[g : g + group, None, :] - mid[None, :, :]
        gap = np.sqrt(np.einsum("bmk,bmk->bm", q, q)) - half
        near_all = gap <= (radii[g : g + group] + distance)[:, None]
        for b, near_row in enumerate(near_all, start=g):
            near = np.flatnonzero(near_row)
            hit = out[b * _BLOCK : (b + 1) * _BLOCK]  # a view: filled in place
            block = pts[b * _BLOCK : (b + 1) * _BLOCK]
            for j in range(0, len(near), _SEGMENT_CHUNK):
                todo = np.flatnonzero(~hit)
                if len(todo) == 0:
                    break
                k = near[j : j + _SEGMENT_CHUNK]
                hit[todo] = _segment_d2(block[todo], a[k], d[k], dd[k]).min(axis=1) <= r2
    return out


def _segment_d2(x: Array, a: Array, d: Array, dd: Array) -> Array:
    """(n, m) squared distances of points ``x`` (n, 3) to segments ``a + t d``, t in [0, 1]."""
    q = x[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmk,mk->nm", q, d) / dd, 0.0, 1.0)
    r = q - t[..., None] * d[None, :, :]
    return np.einsum("nmk,nmk->nm", r, r)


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
