"""Reference paths for the tool tip (paper Sec. 3.2, eqs. 1-5).

A path ``S_p(s)`` is a curve parameterised by its arc length ``s`` in metres, ``0 <= s <=
length``. The path-following law needs, at every control step, the projection ``p_p`` of the
tool tip on the path, the unit tangent ``k_p`` there and, for the first-order analysis (notes
item 13), the curvature vector ``dk_p/ds``. :meth:`Path.project` gives all of them in one
:class:`PathPoint`.

Frames and units:

* Every point and vector is expressed in the **world frame = incision frame R_r**: origin at
  the incision centre, the wall is the plane ``z = 0``, the body is below (``z < 0``) and the
  insertion direction is ``-z``. Vectors have shape (3,), in metres (points), unitless
  (tangents) or 1/m (curvature vectors).
* Scenario specs (read by :mod:`qpucm.scenarios.paths_spec`) give lengths in mm and
  angles in degrees, in keys whose names carry the unit (``radius_mm``, ``rotation_deg``);
  everything inside is SI.

Projection is **local and monotone**: ``project(x, s_prev, window)`` looks for the closest
point only for ``s`` in ``[s_prev, s_prev + window]``. The progress never goes back, and it
cannot jump to another turn of a helix or another letter of the word as long as the window is
shorter than the path between them. Polylines and lines are projected exactly, segment by
segment; the helix and the spiral by sampling the window every 45 degrees of their angle,
then a safeguarded Newton iteration on each sampled local minimum (well below 1e-12 m).
The built-in shapes run this search in compiled kernels (:mod:`qpucm.kernels.paths`, on the
arrays of :meth:`Path.kernel_table`), the same operations as the generic Python code that
projects user-defined subclasses; :meth:`Path.project_into` writes the projection into an
array without allocating (for the compiled controller step).

Shapes:

* :class:`LinePath`, :class:`HelixPath`, :class:`SpiralPath` (analytic);
* :class:`PolylinePath` (sharp corners; tangent piecewise constant; curvature 0);
* :class:`CompositePath` (concatenation, continuity checked);
* :func:`word_path` (the paper's "μRoCS", a reconstruction, see :mod:`qpucm.geometry.word`);
* :func:`polyline_from_csv` (a surgeon's drawn curve).

At a corner (a polyline vertex or a joint of a composite path) the tangent and the curvature
are those of the *outgoing* piece, so that a tip projected on a corner is sent onwards.
"""

# The code lives in sibling modules, by responsibility; this module is the public entry point
# and re-exports them so that `from qpucm.geometry.paths import X` keeps working.
from qpucm.geometry.paths_base import (
    DEFAULT_END_TOLERANCE,
    PROJECTION_SIZE,
    KernelTable,
    Path,
    PathPoint,
    Vec3,
)
from qpucm.geometry.paths_composite import CONTINUITY_TOLERANCE, CompositePath
from qpucm.geometry.paths_polyline import PolylinePath, polyline_from_csv, word_path
from qpucm.geometry.paths_shapes import HelixPath, LinePath, SpiralPath

__all__ = [
    "CONTINUITY_TOLERANCE",
    "DEFAULT_END_TOLERANCE",
    "PROJECTION_SIZE",
    "CompositePath",
    "HelixPath",
    "KernelTable",
    "LinePath",
    "Path",
    "PathPoint",
    "PolylinePath",
    "SpiralPath",
    "Vec3",
    "polyline_from_csv",
    "word_path",
]
