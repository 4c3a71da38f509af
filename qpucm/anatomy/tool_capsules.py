"""A tool's body as a chain of capsules in R_e, with a stated approximation error.

The true body of a tool is every point within ``r = diameter / 2`` of its centre curve
``S(s)`` (:mod:`qpucm.geometry.tools`). The chain replaces the curve by a polyline of chords
``S(s_k) -> S(s_k+1)`` and the body by the capsules of radius ``r_chain`` around them.

Error, for a chord of a circular arc of radius ``R`` spanning ``dphi`` rad: the chord and the
arc are within the sagitta ``e = R (1 - cos(dphi / 2))`` of each other (both ways: Hausdorff
distance), so the distance from any set to the chord differs from its distance to the arc by
at most ``e``. The chain keeps the radius widened by ``e_max`` (the largest sagitta):
``r_chain = r + e_max``. Then the chain contains the true body (it never reports a distance
larger than the true one) and lies within ``r + 2 e_max`` of the curve:

    d_true - 2 e_max <= d_chain <= d_true.

:func:`capsule_chain` picks the chords so that ``2 e_max <= tolerance_m`` (1 um by default):
conservative, and exact to the tolerance. A straight tool, or an arc's straight shaft, is one
chord with ``e = 0``. For a spline the sagitta bound uses the largest curvature ``kappa``
sampled on the piece: a curve of curvature <= kappa deviates from its chord of arc length
``l`` by at most ``(1 - cos(kappa l / 2)) / kappa``; the samples may miss a sharp peak, so
the sampled curvature is raised by :data:`SPLINE_CURVATURE_MARGIN`.

All the capsules share one radius, so the chain's distance to an obstacle is the distance of
its polyline less ``r_chain``: :attr:`CapsuleChain.bvh` holds the polyline as a coal BVH of
degenerate triangles ``(a, b, b)``, which coal measures against a mesh in one call (a loop
over capsules costs one BVH traversal per capsule).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from functools import cached_property

import coal
import numpy as np
from numpy.typing import ArrayLike

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool, Tool, si_number

#: Default bound on ``|d_chain - d_true|``, m (issue 27: 1 um or below).
CHAIN_TOLERANCE_M = 1e-6
#: The spline's sampled curvature is multiplied by this before it bounds a sagitta.
SPLINE_CURVATURE_MARGIN = 1.25
#: Most chords a chain may hold (a tolerance far below 1 um on a long arc would exceed it).
MAX_CHORDS = 4096
_SPLINE_SAMPLES_PER_PIECE = 17


@dataclass(frozen=True)
class Capsule:
    """One capsule of a chain, in R_e.

    Attributes:
        a: start of its axis (3,), m, R_e. b: end of its axis (3,), m, R_e.
        radius: m (the chain's ``r_chain``).
        s0, s1: arc lengths of ``a`` and ``b`` on the tool's centre curve, m.
    """

    a: Array
    b: Array
    radius: float
    s0: float
    s1: float


class CapsuleChain:
    """A tool's body as capsules along a polyline in R_e (see the module docstring).

    Attributes:
        nodes: (n + 1, 3) polyline vertices in R_e, m (on the tool's centre curve).
        s_nodes: (n + 1,) their arc lengths, m.
        radius: shared capsule radius ``r_chain = r + sagitta``, m.
        tool_radius: the tool's own radius ``diameter / 2``, m.
        sagitta: largest chord-to-curve deviation ``e_max``, m.
        error_bound: ``2 * sagitta``, m: ``d_true - error_bound <= d_chain <= d_true``.
    """

    def __init__(
        self, nodes: ArrayLike, s_nodes: ArrayLike, tool_radius: float, sagitta: float
    ) -> None:
        self.nodes = np.array(nodes, dtype=float)
        self.s_nodes = np.array(s_nodes, dtype=float)
        self.tool_radius = float(tool_radius)
        self.sagitta = float(sagitta)
        self.radius = self.tool_radius + self.sagitta
        self.error_bound = 2.0 * self.sagitta
        self.nodes.flags.writeable = False
        self.s_nodes.flags.writeable = False

    def __len__(self) -> int:
        return len(self.nodes) - 1

    @property
    def capsules(self) -> tuple[Capsule, ...]:
        """The capsules, in order from O_e to the tip."""
        n, s = self.nodes, self.s_nodes
        return tuple(
            Capsule(n[k], n[k + 1], self.radius, float(s[k]), float(s[k + 1]))
            for k in range(len(self))
        )

    def arc_length(self, index: int, point_e: Array | tuple[float, float, float]) -> float:
        """Arc length (m) of the axis point of capsule ``index`` nearest ``point_e`` (R_e,
        (3,)): its chord parameter in [0, 1], mapped linearly onto ``[s_k, s_k+1]``."""
        ax, ay, az = self._node_list[index]
        bx, by, bz = self._node_list[index + 1]
        qx, qy, qz = (float(x) for x in point_e)
        ux, uy, uz = bx - ax, by - ay, bz - az
        # on plain floats: numpy's per-call cost on 3-vectors is larger than the arithmetic
        u = ((qx - ax) * ux + (qy - ay) * uy + (qz - az) * uz) / (ux * ux + uy * uy + uz * uz)
        u = min(1.0, max(0.0, u))
        s0, s1 = self._s_list[index], self._s_list[index + 1]
        return s0 + u * (s1 - s0)

    @cached_property
    def _node_list(self) -> list[list[float]]:
        return self.nodes.tolist()

    @cached_property
    def _s_list(self) -> list[float]:
        return self.s_nodes.tolist()

    @cached_property
    def bvh(self) -> coal.BVHModelOBBRSS:
        """The polyline as a coal BVH in R_e: chord ``k`` is triangle ``k``, ``(a, b, b)``."""
        k = np.arange(len(self))
        triangles = np.stack([k, k + 1, k + 1], axis=1)
        model = coal.BVHModelOBBRSS()
        model.beginModel(len(triangles), len(self.nodes))
        model.addVertices(self.nodes)
        model.addTriangles(triangles)
        model.endModel()
        return model

    @cached_property
    def capsule_shapes(self) -> tuple[tuple[coal.Capsule, Array, Array], ...]:
        """Each capsule as a coal ``Capsule`` with its pose R_e <- capsule ``(R (3, 3), p
        (3,))`` (coal's capsule lies along its local z, centred): the exact per-capsule
        measure, used where a solid obstacle holds the axis (coal's BVH-to-shape traversal
        then stops at the first overlap instead of the deepest)."""
        out = []
        for a, b in zip(self.nodes[:-1], self.nodes[1:], strict=True):
            length = float(np.linalg.norm(b - a))
            out.append(
                (coal.Capsule(self.radius, length), rotation_to_z((b - a) / length), (a + b) / 2)
            )
        return tuple(out)


def rotation_to_z(axis: Array) -> Array:
    """A rotation matrix (3, 3) whose z column is the unit vector ``axis``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(axis, x), axis])


def capsule_chain(tool: Tool, tolerance_m: float = CHAIN_TOLERANCE_M) -> CapsuleChain:
    """The chain of capsules of ``tool`` whose distances are within ``tolerance_m`` of the
    true body's, never larger (module docstring).

    Args:
        tool: a :class:`StraightTool`, :class:`ArcTool` or :class:`SplineTool`.
        tolerance_m: bound on ``d_true - d_chain``, m, 1 nm to 1 mm.

    Raises:
        ConfigError: naming ``capsule_chain.tolerance_m`` (out of range, or needing more than
            :data:`MAX_CHORDS` chords) or ``capsule_chain.tool`` (an unknown tool type).
    """
    tol = si_number("capsule_chain.tolerance_m", tolerance_m, 1e-9, 1e-3, "chain tolerance")
    if isinstance(tool, StraightTool):
        return CapsuleChain(
            [tool.point(0.0), tool.point(tool.length)], [0.0, tool.length], tool.diameter / 2, 0.0
        )
    if isinstance(tool, ArcTool):
        return _arc_chain(tool, tol)
    if isinstance(tool, SplineTool):
        return _spline_chain(tool, tol)
    raise ConfigError(
        "capsule_chain.tool",
        f"must be a StraightTool, ArcTool or SplineTool, got {type(tool).__name__}",
    )


def arc_chord_count(radius_m: float, angle_rad: float, sagitta_m: float) -> int:
    """Fewest equal chords of an arc (radius ``radius_m``, ``angle_rad``) whose sagitta
    ``R (1 - cos(dphi / 2))`` is at most ``sagitta_m``."""
    if sagitta_m >= radius_m:
        return 1
    dphi_max = 2.0 * math.acos(1.0 - sagitta_m / radius_m)
    return max(1, math.ceil(angle_rad / dphi_max - 1e-12))


def _check_count(n: int) -> None:
    if n > MAX_CHORDS:
        raise ConfigError(
            "capsule_chain.tolerance_m",
            f"needs {n} chords, more than {MAX_CHORDS}: use a larger tolerance",
        )


def _arc_chain(tool: ArcTool, tol: float) -> CapsuleChain:
    n = arc_chord_count(tool.radius, tool.arc_angle, tol / 2.0)
    _check_count(n)
    dphi = tool.arc_angle / n
    sagitta = tool.radius * (1.0 - math.cos(dphi / 2.0))
    s_arc = tool.shaft_length + tool.radius * dphi * np.arange(n + 1)
    s_nodes = np.concatenate([[0.0], s_arc]) if tool.shaft_length > 0.0 else s_arc
    s_nodes[-1] = tool.length  # the tip exactly, not the sum of rounded steps
    nodes = np.array([tool.point(float(s)) for s in s_nodes])
    return CapsuleChain(nodes, s_nodes, tool.diameter / 2, sagitta)


def _piece_sagitta(tool: SplineTool, s0: float, s1: float) -> float:
    """Bound on the deviation of the spline from its chord on ``[s0, s1]`` (module doc)."""
    samples = np.linspace(s0, s1, _SPLINE_SAMPLES_PER_PIECE)
    kappa = max(float(np.linalg.norm(tool.curvature(float(s)))) for s in samples)
    kappa *= SPLINE_CURVATURE_MARGIN
    length = s1 - s0
    if kappa * length < 1e-12:
        return 0.0
    half = min(kappa * length / 2.0, math.pi / 2.0)  # beyond a half turn the bound is 1/kappa
    return (1.0 - math.cos(half)) / kappa


def _spline_chain(tool: SplineTool, tol: float) -> CapsuleChain:
    """Bisect pieces until each piece's sagitta bound is at most ``tol / 2``."""
    pending = [(0.0, tool.length)]
    done: list[tuple[float, float, float]] = []
    while pending:  # bounded: each split halves a piece and MAX_CHORDS caps the total
        s0, s1 = pending.pop()
        e = _piece_sagitta(tool, s0, s1)
        if e <= tol / 2.0:
            done.append((s0, s1, e))
            continue
        _check_count(len(done) + len(pending) + 2)
        mid = 0.5 * (s0 + s1)
        pending += [(mid, s1), (s0, mid)]
    done.sort()
    s_nodes = np.array([p[0] for p in done] + [tool.length])
    nodes = np.array([tool.point(float(s)) for s in s_nodes])
    return CapsuleChain(nodes, s_nodes, tool.diameter / 2, max(p[2] for p in done))


_CHAINS: weakref.WeakKeyDictionary[Tool, CapsuleChain] = weakref.WeakKeyDictionary()


def chain_of(tool: Tool) -> CapsuleChain:
    """The default chain of ``tool`` (1 um), built once per tool object (a tool is rigid)."""
    chain = _CHAINS.get(tool)
    if chain is None:
        chain = _CHAINS[tool] = capsule_chain(tool)
    return chain
