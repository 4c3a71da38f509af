"""The record of a run with several instruments: one :class:`RunRecord` per instrument and
one :class:`PairTrace` per pair whose clearance is a hard constraint (two tools, or a tool and
an obstacle), on the run's common time line."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.simulation.record import EXIT_BREACH, RunRecord, exit_status, read_npz, write_npz

#: How a run's instruments are steered (``qp.coupling`` and the controller): one QP over
#: every joint, one blind QP per instrument, the paper's controller per instrument.
MODES = ("coupled", "independent", "paper")
#: A pair's margin below this, m, counts as a collision step (the monitor's breach
#: tolerance of the built-in scenarios: 1 um).
COLLISION_TOLERANCE_M = 1e-6


@dataclass
class PairTrace:
    """One clearance constraint over a run, graded at every step's reached pose.

    Attributes:
        name: ``"left~right"`` (two tools) or ``"main~vessel"`` (a tool and an obstacle).
        kind: ``"tools"`` or ``"obstacle"``.
        first: the first instrument's name. second: the other instrument's, or the
            obstacle's.
        clearance_m: the required clearance between the bodies, m.
        distance_m: (n,) the bodies' distance at each step, m (negative: they overlap).
        point_first_w, point_second_w: (n, 3) the witness points on each body, m, world.
    """

    name: str
    kind: str
    first: str
    second: str
    clearance_m: float
    distance_m: Array = field(default_factory=lambda: np.zeros(0))
    point_first_w: Array = field(default_factory=lambda: np.zeros((0, 3)))
    point_second_w: Array = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def margin_m(self) -> Array:
        """(n,) distance less the required clearance, m: ``>= 0`` holds."""
        return self.distance_m - self.clearance_m

    def summary_mm(self) -> dict[str, float | int | None]:
        """``{min, median}`` of the margin in mm, the steps in collision (margin below
        ``-1 um``) and the deepest penetration of the bodies, mm (0 when they never
        overlapped)."""
        m = self.margin_m
        if not len(m):
            return {"min": None, "median": None, "collision_steps": 0, "penetration_mm": 0.0}
        return {
            "min": float(1e3 * m.min()),
            "median": float(1e3 * np.median(m)),
            "collision_steps": int(np.count_nonzero(m < -COLLISION_TOLERANCE_M)),
            "penetration_mm": float(1e3 * max(0.0, -float(self.distance_m.min()))),
        }

    _ARRAYS = ("distance_m", "point_first_w", "point_second_w")
    _SCALARS = ("name", "kind", "first", "second", "clearance_m")


@dataclass
class MultiRunRecord:
    """A run of several instruments (or of one among obstacles).

    Attributes:
        scenario: the scenario's name. mode: one of :data:`MODES`.
        runs: each instrument's record, by name, in the scenario's order (an instrument
            that ended first holds fewer steps: it stayed at its last pose).
        pairs: the clearance constraints' traces, over the run's ``steps``.
        completed: every instrument reached the end of its path. reason: why it ended.
        meta: the scenario and versions, as :meth:`RunRecord.meta`.
    """

    scenario: str
    mode: str
    runs: dict[str, RunRecord]
    pairs: list[PairTrace] = field(default_factory=list)
    completed: bool = False
    reason: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """The run's steps (the longest instrument's)."""
        return max((r.steps for r in self.runs.values()), default=0)

    def clearance_mm(self) -> dict[str, dict[str, float | int | None]]:
        """Each pair's margin summary, mm (:meth:`PairTrace.summary_mm`), by pair name."""
        return {p.name: p.summary_mm() for p in self.pairs}

    def collisions(self) -> int:
        """Steps in collision, summed over the pairs."""
        return sum(int(p.summary_mm()["collision_steps"] or 0) for p in self.pairs)

    def breaches(self) -> int:
        """Steps in breach of an instrument's own hard constraints, summed."""
        return sum(int(r.breach_summary()["total"]) for r in self.runs.values())

    def metrics(self) -> dict[str, Any]:
        """The ``--json`` metrics: every instrument's (:meth:`RunRecord.metrics`) and the
        clearances (distance less the required clearance, mm, so ``>= 0`` holds)."""
        return {
            "scenario": self.scenario,
            "mode": self.mode,
            "completed": bool(self.completed),
            "reason": self.reason,
            "steps": self.steps,
            "instruments": {name: r.metrics() for name, r in self.runs.items()},
            "clearance_mm": self.clearance_mm(),
            "collision_steps": self.collisions(),
            "breaches": self.breaches(),
        }

    def save(self, path: str | FsPath) -> FsPath:
        """Write the record to ``path`` (``.npz``) atomically: each instrument's arrays
        under ``<name>/<array>``, each pair's under ``pair<k>/<array>``."""
        arrays: dict[str, Array] = {}
        for name, run in self.runs.items():
            arrays.update({f"{name}/{k}": a for k, a in run.arrays().items()})
        for j, p in enumerate(self.pairs):
            arrays.update({f"pair{j}/{k}": np.asarray(getattr(p, k)) for k in PairTrace._ARRAYS})
        header = {
            "multi": 1,
            "scenario": self.scenario,
            "mode": self.mode,
            "completed": self.completed,
            "reason": self.reason,
            "meta": self.meta,
            "instruments": list(self.runs),
            "runs": {name: run.header() for name, run in self.runs.items()},
            "pairs": [{k: getattr(p, k) for k in PairTrace._SCALARS} for p in self.pairs],
        }
        return write_npz(path, header, arrays)

    @classmethod
    def load(cls, path: str | FsPath) -> MultiRunRecord:
        """Read a record written by :meth:`save`."""
        header, arrays = read_npz(path)
        runs = {}
        for name in header["instruments"]:
            prefix = f"{name}/"
            mine = {k[len(prefix) :]: a for k, a in arrays.items() if k.startswith(prefix)}
            runs[name] = RunRecord.from_parts(header["runs"][name], mine)
        pairs = []
        for j, scalars in enumerate(header["pairs"]):
            own: dict[str, Any] = {k: arrays[f"pair{j}/{k}"] for k in PairTrace._ARRAYS}
            pairs.append(PairTrace(**scalars, **own))
        return cls(
            header["scenario"],
            header["mode"],
            runs,
            pairs,
            bool(header["completed"]),
            header["reason"],
            header["meta"],
        )


def is_multi_record(path: str | FsPath) -> bool:
    """Whether the ``.npz`` at ``path`` holds a :class:`MultiRunRecord`."""
    return bool(read_npz(path)[0].get("multi"))


def multi_exit_status(record: MultiRunRecord) -> int:
    """How a run of several instruments ended, for a script: ``EXIT_BREACH`` (3) when any
    instrument's record holds a breach or a pair collided, else ``EXIT_STOPPED`` (1) when
    any instrument stopped short, else 0 (every instrument done, every clearance held)."""
    statuses = [exit_status(r) for r in record.runs.values()]
    if record.collisions() or EXIT_BREACH in statuses:
        return EXIT_BREACH
    return max(statuses, default=0)
