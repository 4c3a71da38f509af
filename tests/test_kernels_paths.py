"""The compiled path projection (qpucm.kernels.paths) against the generic Python projection.

Every comparison uses two paths built identically: one projected by the kernel
(``Path.project`` / ``project_into``), the other by the old Python code
(``Path._project_python``), so that each keeps its own caches, as the old code did.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.paths import (
    CompositePath,
    HelixPath,
    LinePath,
    Path,
    PathPoint,
    PolylinePath,
    SpiralPath,
    word_path,
)
from qpucm.geometry.paths_base import PROJECTION_SIZE
from qpucm.kernels import paths as kp
from qpucm.scenarios.paths_spec import BUILTIN_PATH_SPECS, builtin_path_spec, path_from_spec
from qpucm.tasks.path_following import PathFollowingTask

MM = 1e-3
S_TOL, P_TOL, V_TOL = 1e-12, 1e-12, 1e-10


def _composite_of_every_kind() -> CompositePath:
    line = LinePath((0.0, 0.0, 0.0), (0, 0, -1), 5 * MM)
    helix = HelixPath(line.end(), (0, 0.3, -1), 1.2 * MM, 0.8 * MM, 1.5, rotation=0.4)
    r0 = 0.3 * MM
    centre = helix.end() - np.array((r0, 0.0, 0.0))  # e1 = world x for a normal along z
    spiral = SpiralPath(centre, (0, 0, 1), r0, 1.8 * MM, 1.25)
    e = spiral.end()
    poly = PolylinePath(e + np.array([[0, 0, 0], [1, 0, 0], [1, 1, -0.5], [-1, 1, 0]]) * MM)
    tail = LinePath(poly.end(), (0.2, -1, 0.1), 2 * MM)
    return CompositePath([line, helix, spiral, poly, tail])


FACTORIES: dict[str, Any] = {
    "line": lambda: LinePath((1 * MM, 0, -2 * MM), (0.3, 1, -1), 10 * MM),
    "helix": lambda: HelixPath((0, 0, -13 * MM), (0, 0, -1), 1.5 * MM, 1.0 * MM, 3),
    "tilted_helix": lambda: HelixPath(
        (1 * MM, 2 * MM, -5 * MM), (1, 2, -3), 2 * MM, 3 * MM, 2.5, rotation=0.7
    ),
    "circle": lambda: HelixPath((0, 0, -5 * MM), (0, 0, 1), 1 * MM, 0.0, 1.0),
    "spiral": lambda: SpiralPath((0, 0, -10 * MM), (0, 0, 1), 0.0, 2 * MM, 3),
    "offset_spiral": lambda: SpiralPath(
        (1 * MM, 0, -8 * MM), (0.3, -0.2, 1), 0.5 * MM, 2.5 * MM, 2, ccw=False
    ),
    "polyline": lambda: PolylinePath(
        np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, -1], [0.2, 0, -1]]) * MM
    ),
    "word": lambda: word_path(2.5 * MM, (0.0, 0.0, -13 * MM)),
    "composite": _composite_of_every_kind,
    **{
        f"spec:{name}": (lambda n=name: path_from_spec(builtin_path_spec(n)))
        for name in BUILTIN_PATH_SPECS
    },
}
NAMES = sorted(FACTORIES)

OUT_AND_BACK: dict[str, Any] = {
    "polyline": lambda: PolylinePath(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0]]) * MM),
    "composite": lambda: CompositePath(
        [LinePath((0, 0, 0), (1, 0, 0), 1 * MM), LinePath((1 * MM, 0, 0), (-1, 0, 0), 1 * MM)]
    ),
}


class PythonOnly(Path):
    """A user-defined path (no kernel table) that wraps a built-in one."""

    def __init__(self, inner: Path) -> None:
        self.inner = inner
        self.length = inner.length

    def point(self, s: float) -> np.ndarray:
        return self.inner.point(s)

    def tangent(self, s: float) -> np.ndarray:
        return self.inner.tangent(s)

    def curvature(self, s: float) -> np.ndarray:
        return self.inner.curvature(s)

    def _frame(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.inner._frame(s)

    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        return self.inner._closest(x0, x1, x2, a, b)


def assert_same(got: PathPoint, ref: PathPoint, where: str) -> None:
    assert abs(got.s - ref.s) <= S_TOL, f"{where}: s {got.s!r} vs {ref.s!r}"
    assert np.max(np.abs(got.point - ref.point)) <= P_TOL, f"{where}: point"
    assert np.max(np.abs(got.tangent - ref.tangent)) <= V_TOL, f"{where}: tangent"
    assert np.max(np.abs(got.curvature - ref.curvature)) <= V_TOL, f"{where}: curvature"
    assert got.at_end == ref.at_end, f"{where}: at_end"


def random_queries(path: Path, n: int, seed: int) -> list[tuple[np.ndarray, float, float]]:
    """Points near the path (and a few on a helix axis / spiral centre: ties), random s_prev
    (some outside [0, length]) and windows (0, short, longer than the path)."""
    rng = np.random.default_rng(seed)
    L = path.length
    out = []
    for i in range(n):
        s = rng.uniform(0.0, L)
        x = path.point(s) + rng.normal(0.0, 0.4 * MM, 3)
        if i % 25 == 0:
            x = path.point(s).copy()  # on the path, e.g. on a vertex or joint when s is one
        s_prev = s - rng.uniform(0.0, 2 * MM) if i % 7 else rng.uniform(-0.1 * L, 1.1 * L)
        window = (0.0, rng.uniform(0, 3 * MM), rng.uniform(0, 1.2 * L))[i % 3]
        out.append((x, float(s_prev), float(window)))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_every_built_in_path_has_a_kernel_table(name: str) -> None:
    kt = FACTORIES[name]().kernel_table()
    assert kt is not None
    for arr in (kt.table, kt.data, kt.state):
        assert arr.dtype == np.float64 and arr.flags.c_contiguous
    assert kt.table.shape[1] == kp.TABLE_WIDTH


@pytest.mark.parametrize("name", NAMES)
def test_kernel_projection_equals_the_python_projection(name: str) -> None:
    fast, ref = FACTORIES[name](), FACTORIES[name]()
    out = np.empty(PROJECTION_SIZE)
    for k, (x, s_prev, window) in enumerate(random_queries(fast, 300, seed=len(name))):
        want = ref._project_python(x, s_prev, window)
        got = fast.project(x, s_prev, window)
        assert_same(got, want, f"{name} query {k}")
        fast.project_into(x, s_prev, window, out)
        assert out[0] == got.s and bool(out[10]) == got.at_end
        assert np.array_equal(out[1:10], np.concatenate([got.point, got.tangent, got.curvature]))


def test_projection_on_special_points_equals_the_python_projection() -> None:
    """Points where many path points tie: a helix's axis, a spiral's centre, a corner's
    bisector; the smallest s must win in both codes."""
    helix = FACTORIES["helix"]
    spiral = FACTORIES["spiral"]
    cases = [
        (helix, [np.array((0.0, 0.0, z)) for z in np.linspace(-12, -17, 11) * MM]),
        (spiral, [np.array((0.0, 0.0, z)) for z in (-10 * MM, -9 * MM, -12 * MM)]),
        (FACTORIES["polyline"], [np.array((0.5, 0.5, 0.0)) * MM, np.array((2, -1, 0)) * MM]),
        (FACTORIES["circle"], [np.array((0.0, 0.0, -5 * MM)), np.array((0.0, 0.0, -4 * MM))]),
        # out and back: the outgoing and the return stroke are exactly as close
        (OUT_AND_BACK["polyline"], [np.array((0.5, 0.25, 0.0)) * MM, np.array((2, 1, 0)) * MM]),
        (OUT_AND_BACK["composite"], [np.array((0.5, 0.25, 0.0)) * MM]),
    ]
    for factory, points in cases:
        fast, ref = factory(), factory()
        for x in points:
            for s_prev, window in ((0.0, fast.length), (0.3 * MM, 5 * MM), (0.0, 0.0)):
                want = ref._project_python(x, s_prev, window)
                assert_same(fast.project(x, s_prev, window), want, f"{factory} {x}")


@pytest.mark.parametrize("name", NAMES)
def test_a_walk_along_the_path_agrees_at_every_step(name: str) -> None:
    """The tip moves along the path with noise; the progress advances as in the task."""
    fast = PathFollowingTask(FACTORIES[name](), v_tis=1e-3, beta=-1.0, window=1e-3)
    ref = PathFollowingTask(PythonOnly(FACTORIES[name]()), v_tis=1e-3, beta=-1.0, window=1e-3)
    assert ref.path.kernel_table() is None
    rng = np.random.default_rng(7)
    truth = FACTORIES[name]()  # a third copy: point() touches a spiral's cache
    steps = int(truth.length / (25e-6)) + 20  # 25 um per step, and stand still at the end
    for k in range(steps):
        s_true = min(k * 25e-6, truth.length)
        snap = SimpleNamespace(tip_world=truth.point(s_true) + rng.normal(0.0, 20e-6, 3))
        got, want = fast.project(snap), ref.project(snap)  # type: ignore[arg-type]
        assert_same(got, want, f"{name} step {k}")
        assert abs(fast.s - ref.s) <= S_TOL
    assert fast.s == pytest.approx(truth.length, abs=50e-6)


@pytest.mark.parametrize("name", NAMES)
def test_frame_kernel_equals_the_python_frame(name: str) -> None:
    path = FACTORIES[name]()
    kt = path.kernel_table()
    assert kt is not None
    out = np.empty(9)
    ss = np.concatenate([np.linspace(-0.01, 1.01, 101) * path.length, [0.0, path.length]])
    if isinstance(path, PolylinePath):
        cum = np.array(path._cum)
        ss = np.concatenate([ss, cum, cum - 1e-13, cum - 5e-12])  # snapped to the next or not
    if isinstance(path, CompositePath):
        ss = np.concatenate([ss, path._off])  # joints: the outgoing segment
    for s in ss:
        kp.frame(kt.table, kt.data, kt.state, kt.composite, float(s), out)
        p, k, c = path._frame(float(min(max(s, 0.0), path.length)))
        assert np.max(np.abs(out[0:3] - p)) <= P_TOL, s
        assert np.max(np.abs(out[3:6] - k)) <= V_TOL, s
        assert np.max(np.abs(out[6:9] - c)) <= V_TOL, s


def test_spiral_arc_length_inversion_is_the_python_one() -> None:
    path = FACTORIES["offset_spiral"]()
    kt = path.kernel_table()
    assert kt is not None
    row = kt.table[0]
    for s in np.linspace(0.0, path.length, 257):
        kt.state[kp.STATE_MEMO] = math.nan  # no cache hit: the table and Newton
        phi = kp._spiral_phi_of_s(row, kt.data, kt.state, float(s))
        path._cache = (math.nan, 0.0)
        assert phi == path._phi_of_s(float(s))
        assert abs(kp._spiral_s_of_phi(row, phi) - s) < 1e-15


def test_the_kernel_memo_repeats_the_last_projection() -> None:
    path = FACTORIES["spiral"]()
    x = path.point(3 * MM) + 1e-4
    first = path.project(x, 2.5 * MM, 1 * MM)
    assert path.project(x, 2.5 * MM, 1 * MM) is first  # the Python memo
    out = np.empty(PROJECTION_SIZE)
    path.project_into(x, 2.5 * MM, 1 * MM, out)  # the kernel's memo: same floats
    assert out[0] == first.s and np.array_equal(out[1:4], first.point)
    path.project_into(x, 2.5 * MM, 2 * MM, out)  # another key: recomputed
    assert out[0] == first.s  # the closest point is well inside both windows


@pytest.mark.parametrize("name", ["line", "spiral", "word", "composite"])
def test_errors_have_the_python_messages(name: str) -> None:
    fast, ref = FACTORIES[name](), FACTORIES[name]()
    x = np.array((0.0, math.nan, 0.0))
    cases: list[tuple[Any, float, float, type[Exception]]] = [
        (x, 0.0, 1e-3, GeometryError),
        (np.zeros(3), math.inf, 1e-3, GeometryError),
        (np.zeros(3), 0.0, -1e-3, ConfigError),
    ]
    for xx, s_prev, window, exc in cases:
        with pytest.raises(exc) as want:
            ref._project_python(xx, s_prev, window)
        with pytest.raises(exc) as got:
            fast.project(xx, s_prev, window)
        assert str(got.value) == str(want.value)
        with pytest.raises(exc) as got_into:
            fast.project_into(xx, s_prev, window, np.empty(PROJECTION_SIZE))
        assert str(got_into.value) == str(want.value)
    with pytest.raises(ConfigError, match="shape"):
        fast.project_into(np.zeros(3), 0.0, 1e-3, np.empty(10))


def test_a_user_defined_path_uses_the_generic_projection() -> None:
    inner = FACTORIES["tilted_helix"]()
    user = PythonOnly(FACTORIES["tilted_helix"]())
    assert user.kernel_table() is None
    out = np.empty(PROJECTION_SIZE)
    for x, s_prev, window in random_queries(inner, 40, seed=3):
        pp = user.project(x, s_prev, window)
        assert_same(pp, inner.project(x, s_prev, window), "user path")
        user.project_into(x, s_prev, window, out)
        assert out[0] == pp.s and np.array_equal(out[1:4], pp.point)
    # a composite with a user-defined segment has no table either, and still projects
    mixed = CompositePath([LinePath((0, 0, 0), (1, 0, 0), 1 * MM), PythonOnly(inner)], tolerance=1)
    assert mixed.kernel_table() is None
    assert 0.0 <= mixed.project(np.zeros(3), 0.0, 1e-3).s <= 1e-3


def test_project_accepts_lists_and_integer_arrays_as_before() -> None:
    fast, ref = FACTORIES["line"](), FACTORIES["line"]()
    for x in ([1e-3, 2e-3, -1e-3], (0, 0, 0), np.array([0, 1, 0]), np.arange(6.0)[::2] * MM):
        assert_same(fast.project(x, 0, 1), ref._project_python(x, 0, 1), repr(x))


def test_a_subclass_that_changes_the_geometry_runs_the_python_projection():
    """A user subclass of a built-in path that overrides its geometry gets no kernel table
    (the kernels would ignore the override); one that only adds methods keeps it."""
    from qpucm.geometry.paths import LinePath

    class Shifted(LinePath):
        def _closest(self, x0, x1, x2, a, b):  # noqa: ANN001, ANN202
            return super()._closest(x0, x1, x2, a, b)

    class Named(LinePath):
        def label(self) -> str:
            return "named"

    args = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1)
    assert Shifted(*args).kernel_table() is None
    assert Named(*args).kernel_table() is not None
    assert LinePath(*args).kernel_table() is not None
