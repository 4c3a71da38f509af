"""Tests of qpucm.geometry.paths: parameterisation, derivatives, projection, specs, CSV."""

from __future__ import annotations

import io
import math
from pathlib import Path as FsPath

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry import word
from qpucm.geometry.paths import (
    CompositePath,
    HelixPath,
    LinePath,
    Path,
    PathPoint,
    PolylinePath,
    SpiralPath,
    polyline_from_csv,
    word_path,
)
from qpucm.scenarios.paths_spec import BUILTIN_PATH_SPECS, builtin_path_spec
from qpucm.scenarios.paths_spec import path_from_spec as build_path

MM = 1e-3


# --- factories ---------------------------------------------------------------------------------


def helix() -> HelixPath:
    return HelixPath((0.0, 0.0, -13 * MM), (0, 0, -1), 1.5 * MM, 1.0 * MM, 3)


def tilted_helix() -> HelixPath:
    return HelixPath((1 * MM, 2 * MM, -5 * MM), (1, 2, -3), 2 * MM, 3 * MM, 2.5, rotation=0.7)


def spiral() -> SpiralPath:
    return SpiralPath((0.0, 0.0, -10 * MM), (0, 0, 1), 0.0, 2 * MM, 3)


def offset_spiral() -> SpiralPath:
    return SpiralPath((1 * MM, 0, -8 * MM), (0.3, -0.2, 1), 0.5 * MM, 2.5 * MM, 2, ccw=False)


def word_on_plane() -> PolylinePath:
    return word_path(2.5 * MM, (0.0, 0.0, -13 * MM))


ANALYTIC = {
    "helix": helix,
    "tilted_helix": tilted_helix,
    "spiral": spiral,
    "offset_spiral": offset_spiral,
}
ALL = {
    **ANALYTIC,
    "line": lambda: LinePath((0, 0, 0), (0, 1, -1), 10 * MM),
    "polyline": lambda: PolylinePath(
        np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, -1]]) * MM
    ),
    "word": word_on_plane,
    **{name: (lambda n=name: build_path(builtin_path_spec(n))) for name in BUILTIN_PATH_SPECS},
}


def interior_s(path: Path, n: int = 25) -> np.ndarray:
    return np.linspace(0.02, 0.98, n) * path.length


def brute_force(path: Path, x: np.ndarray, a: float, b: float, n: int = 20001) -> tuple:
    ss = np.linspace(a, b, n)
    d = [np.linalg.norm(path.point(s) - x) for s in ss]
    i = int(np.argmin(d))
    return float(ss[i]), float(d[i])


# --- arc length and derivatives ----------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_unit_speed(name: str) -> None:
    path, h = ANALYTIC[name](), 1e-7
    for s in interior_s(path):
        speed = np.linalg.norm(path.point(s + h) - path.point(s - h)) / (2 * h)
        assert speed == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", sorted(ALL))
def test_total_length_matches_sum_of_chords(name: str) -> None:
    path = ALL[name]()
    pts = path.sample(40001)
    chords = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    spacing = path.length / 40000  # each corner cuts less than a spacing off the chords
    assert path.length - 100 * spacing <= chords <= path.length * (1 + 1e-12)
    assert np.allclose(path.start(), pts[0]) and np.allclose(path.end(), pts[-1])


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_tangent_is_derivative_of_point(name: str) -> None:
    path, h = ANALYTIC[name](), 1e-7
    for s in interior_s(path):
        fd = (path.point(s + h) - path.point(s - h)) / (2 * h)
        assert np.allclose(path.tangent(s), fd, atol=1e-6)
        assert np.linalg.norm(path.tangent(s)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_curvature_is_derivative_of_tangent(name: str) -> None:
    path, h = ANALYTIC[name](), 1e-7
    for s in interior_s(path):
        fd = (path.tangent(s + h) - path.tangent(s - h)) / (2 * h)
        kappa = path.curvature(s)
        assert np.allclose(kappa, fd, atol=1e-5 * max(1.0, float(np.linalg.norm(kappa))))
        assert abs(kappa @ path.tangent(s)) < 1e-6 * np.linalg.norm(kappa)


def test_helix_curvature_norm_closed_form() -> None:
    path = helix()
    r, c = 1.5 * MM, 1.0 * MM / (2 * math.pi)
    expected = r / (r * r + c * c)
    assert path.curvature_norm == pytest.approx(expected)
    for s in interior_s(path):
        assert np.linalg.norm(path.curvature(s)) == pytest.approx(expected, rel=1e-12)
    assert path.length == pytest.approx(3 * math.hypot(2 * math.pi * r, 1.0 * MM))


def test_spiral_closed_form_length_and_radius() -> None:
    path = spiral()
    centre = np.array([0.0, 0.0, -10 * MM])
    assert np.linalg.norm(path.end() - centre) == pytest.approx(2 * MM, rel=1e-12)
    assert np.allclose(path.start(), centre)
    phi = np.linspace(0.0, 6 * np.pi, 600001)  # independent quadrature of |dp/dphi|
    b = 2 * MM / (6 * np.pi)
    speed = np.hypot(b * phi, b)
    quad = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(phi)))
    assert path.length == pytest.approx(quad, rel=1e-9)
    assert np.allclose(path.sample(1001)[:, 2], -10 * MM)  # planar, horizontal


def test_polyline_tangent_piecewise_constant_and_outgoing_at_corner() -> None:
    path = PolylinePath([[0, 0, 0], [1, 0, 0], [1, 2, 0]])
    assert np.allclose(path.tangent(0.5), [1, 0, 0])
    assert np.allclose(path.tangent(1.0), [0, 1, 0])  # the corner takes the outgoing segment
    assert np.allclose(path.tangent(2.9), [0, 1, 0])
    assert np.allclose(path.curvature(1.0), 0.0)
    assert path.length == pytest.approx(3.0)
    assert np.allclose(path.point(2.0), [1, 1, 0])


# --- projection ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ALL))
def test_projection_matches_brute_force_in_window(name: str) -> None:
    path = ALL[name]()
    rng = np.random.default_rng(1)
    for s0 in interior_s(path, 12):
        x = path.point(s0) + rng.normal(0, 0.3 * MM, 3)
        a, window = s0 - 0.4 * MM, 1.5 * MM
        b = min(path.length, a + window)
        pp = path.project(x, a, window)
        s_bf, d_bf = brute_force(path, x, a, b)
        d = float(np.linalg.norm(pp.point - x))
        assert a <= pp.s <= b
        assert d <= d_bf + 1e-12
        assert d == pytest.approx(d_bf, abs=(b - a) / 20000)
        assert np.allclose(pp.point, path.point(pp.s), atol=1e-15)
        assert np.allclose(pp.tangent, path.tangent(pp.s))
        assert np.allclose(pp.curvature, path.curvature(pp.s))


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_projection_is_orthogonal_to_1e_12_m(name: str) -> None:
    path = ANALYTIC[name]()
    rng = np.random.default_rng(2)
    for s0 in interior_s(path):
        x = path.point(s0) + rng.normal(0, 0.1 * MM, 3)
        pp = path.project(x, s0 - 0.5 * MM, 1.0 * MM)
        if 0 < pp.s - (s0 - 0.5 * MM) and pp.s < s0 + 0.5 * MM:  # interior minimum
            assert abs((x - pp.point) @ pp.tangent) < 1e-12


def test_projection_on_line_and_polyline_is_exact() -> None:
    line = LinePath((0, 0, 0), (0, 0, -1), 0.01)
    pp = line.project(np.array([0.002, 0.0, -0.004]), 0.0, 1.0)
    assert pp.s == 0.004 and np.allclose(pp.point, [0, 0, -0.004]) and not pp.at_end
    poly = PolylinePath([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    pp = poly.project(np.array([1.3, 0.25, 0.2]), 0.0, 10.0)
    assert pp.s == pytest.approx(1.25, abs=1e-15) and np.allclose(pp.tangent, [0, 1, 0])
    corner = poly.project(np.array([1.5, -0.5, 0.0]), 0.0, 10.0)  # outside the convex corner
    assert corner.s == pytest.approx(1.0) and np.allclose(corner.tangent, [0, 1, 0])


def test_projection_never_goes_back() -> None:
    line = LinePath((0, 0, 0), (1, 0, 0), 1.0)
    pp = line.project(np.array([0.1, 0.0, 0.0]), 0.5, 0.1)
    assert pp.s == 0.5
    pp = line.project(np.array([0.9, 0.0, 0.0]), 0.5, 0.1)
    assert pp.s == pytest.approx(0.6)


def test_helix_projection_does_not_jump_to_another_turn() -> None:
    path = helix()
    turn = path.length / 3
    s0 = 0.3 * turn
    k = path.curvature(s0 + turn)
    x = path.point(s0 + turn) - 1e-5 * k / np.linalg.norm(k)  # 10 um off the next turn
    local = path.project(x, s0, 0.3 * turn)
    assert s0 <= local.s <= s0 + 0.3 * turn
    assert path.project(x, s0, 1.2 * turn).s == pytest.approx(s0 + turn, abs=1e-6)


def test_word_projection_does_not_jump_to_another_letter() -> None:
    path = word_on_plane()
    s_prev, window = 0.0, 0.5 * MM
    # follow the word closely with a step of 20 um: s must advance smoothly, never jump
    for s in np.arange(0.0, path.length, 20e-6):
        x = path.point(s) + np.array([0.0, 0.0, 30e-6])
        pp = path.project(x, s_prev, window)
        assert s_prev <= pp.s < s_prev + 0.1 * MM
        s_prev = pp.s
    assert pp.s == pytest.approx(s, abs=1e-9)


def test_word_projection_ignores_a_later_letter_nearby() -> None:
    path = word_on_plane()
    ss = np.linspace(0.0, path.length, 3000)
    pts = path.sample(3000)
    pairs = [
        (i, j)
        for i in range(0, 3000, 10)
        for j in range(i, 3000, 10)
        if ss[j] - ss[i] > 3 * MM and np.linalg.norm(pts[j] - pts[i]) < 0.3 * MM
    ]
    assert len(pairs) > 5  # the word passes near itself (retraces, the C next to the o)
    for i, j in pairs:
        pp = path.project(pts[j], ss[i], 1.0 * MM)
        assert ss[i] <= pp.s <= ss[i] + 1.0 * MM


def test_word_is_one_continuous_planar_polyline_of_sensible_size() -> None:
    path = word_on_plane()
    pts = path.points
    assert np.allclose(pts[:, 2], -13 * MM)
    assert np.allclose(pts[0], [0, 0, -13 * MM])
    width = np.ptp(pts[:, 0])
    assert 8 * MM <= width <= 10 * MM
    letters = pts[pts[:, 1] > 0.4 * MM]  # above the lead-in
    assert np.ptp(letters[:, 1]) == pytest.approx(1.35 * 2.5 * MM, rel=1e-6)
    assert word.TEXT == "μRoCS" and "reconstruction" in (word.__doc__ or "").lower()


def test_end_detection() -> None:
    path = helix()
    end = path.end() + 1e-4 * path.tangent(path.length)
    pp = path.project(end, path.length - 0.5 * MM, 1.0 * MM)
    assert pp.at_end and pp.s == path.length
    before = path.project(path.point(path.length - 1e-5), path.length - 0.5 * MM, 1.0 * MM)
    assert not before.at_end
    path.end_tolerance = 2e-5
    assert path.project(path.point(path.length - 1e-5), path.length - 0.5 * MM, 1.0 * MM).at_end


def test_composite_end_and_joint_tangent() -> None:
    path = build_path(builtin_path_spec("helix-6.2"))
    assert isinstance(path, CompositePath)
    assert np.allclose(path.tangent(13 * MM), path.segments[1].tangent(0.0))
    assert np.allclose(path.tangent(13 * MM - 1e-9), [0, 0, -1])
    far = path.project(np.array([0, 0, -0.1]), path.length - 1e-3, 1.0)
    assert far.at_end and far.s == path.length


def test_composite_rejects_gaps() -> None:
    a = LinePath((0, 0, 0), (0, 0, -1), 0.01)
    with pytest.raises(GeometryError, match="segment 1 starts"):
        CompositePath([a, LinePath((0, 0, -0.011), (1, 0, 0), 0.01)])
    ok = CompositePath([a, LinePath((0, 0, -0.01), (1, 0, 0), 0.01)])
    assert ok.length == pytest.approx(0.02)


def test_project_rejects_bad_inputs() -> None:
    path = helix()
    with pytest.raises(GeometryError, match="non-finite"):
        path.project(np.array([np.nan, 0, 0]), 0.0, 1e-3)
    with pytest.raises(ConfigError, match="window"):
        path.project(np.zeros(3), 0.0, -1.0)


PATHS = {name: factory() for name, factory in ALL.items()}  # built once for hypothesis
coords = st.floats(-0.03, 0.03, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    name=st.sampled_from(sorted(ALL)),
    x=st.tuples(coords, coords, coords),
    frac=st.floats(-0.1, 1.1),
    window=st.floats(0.0, 0.05),
)
def test_project_property(name: str, x: tuple, frac: float, window: float) -> None:
    path = PATHS[name]
    s_prev = frac * path.length
    pp = path.project(np.array(x), s_prev, window)
    lo = min(max(s_prev, 0.0), path.length)
    assert isinstance(pp, PathPoint)
    assert all(np.all(np.isfinite(v)) for v in (pp.point, pp.tangent, pp.curvature))
    assert math.isfinite(pp.s)
    assert lo <= pp.s <= min(path.length, lo + window)
    assert pp.at_end == (pp.s >= path.length - path.end_tolerance)


# --- specs ---------------------------------------------------------------------------------


def test_builtin_specs_build_the_expected_shapes() -> None:
    helix_path = build_path(builtin_path_spec("helix-6.2"))
    assert np.allclose(helix_path.point(13 * MM), [0, 0, -13 * MM])
    assert helix_path.end()[2] == pytest.approx(-16 * MM)
    spiral_path = build_path(builtin_path_spec("spiral-7.2"))
    rotated = build_path(builtin_path_spec("spiral-7.3-curved"))
    assert spiral_path.length == pytest.approx(rotated.length)
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    for s in np.linspace(0, spiral_path.length, 7):
        assert np.allclose(rz @ spiral_path.point(s), rotated.point(s), atol=1e-12)
    lateral = np.linalg.norm(spiral_path.sample(2001)[:, :2], axis=1)
    assert lateral.max() == pytest.approx(2 * MM)
    word_built = build_path(builtin_path_spec("word-6.3"))
    assert np.allclose(word_built.sample(500)[-300:, 2], -13 * MM)


def test_build_line_polyline_composite() -> None:
    line = build_path({"type": "line", "length_mm": 5, "direction": [1, 0, 0]})
    assert np.allclose(line.end(), [5 * MM, 0, 0])
    poly = build_path({"type": "polyline", "entry_mm": 2, "points_mm": [[5, 5, 5], [6, 5, 5]]})
    assert np.allclose(poly.end(), [1 * MM, 0, -2 * MM])
    comp = build_path(
        {
            "type": "composite",
            "entry_mm": 1,
            "segments": [
                {"type": "line", "length_mm": 1, "direction": [1, 0, 0]},
                {"type": "helix", "turns": 1, "pitch_mm": 0.5},
            ],
        }
    )
    assert comp.length == pytest.approx(2 * MM + 2 * math.pi * math.hypot(1.5, 0.5 / 6.283) * MM)


@pytest.mark.parametrize(
    ("spec", "field", "match"),
    [
        ([1, 2], "path", "must be a mapping"),
        ({}, "path.type", "missing; allowed: composite, csv, helix"),
        ({"type": "circle"}, "path.type", "unknown path type 'circle'; allowed: composite"),
        ({"type": "helix", "radius": 1}, "path.radius", "unknown key.*allowed: .*radius_mm"),
        ({"type": "helix", "radius_mm": -1.5}, "path.radius_mm", "must be > 0"),
        ({"type": "helix", "radius_mm": 0}, "path.radius_mm", "must be > 0"),
        ({"type": "helix", "radius_mm": "big"}, "path.radius_mm", "must be a number"),
        ({"type": "helix", "turns": True}, "path.turns", "must be a number"),
        ({"type": "helix", "handedness": "up"}, "path.handedness", "allowed: right, left"),
        ({"type": "helix", "axis": [0, 0]}, "path.axis", "list of 3 finite numbers"),
        ({"type": "helix", "axis": [0, 0, 0]}, "path.axis", "non-zero"),
        ({"type": "line"}, "path.length_mm", "is required"),
        ({"type": "line", "length_mm": 0}, "path.length_mm", "must be > 0"),
        ({"type": "spiral", "r0_mm": 3}, "path.r_max_mm", "must be > r0_mm"),
        ({"type": "spiral", "direction": "left"}, "path.direction", "allowed: ccw, cw"),
        ({"type": "word", "text": "hello"}, "path.text", "allowed: μRoCS"),
        ({"type": "word", "lead_in": "yes"}, "path.lead_in", "allowed: True, False"),
        ({"type": "polyline"}, "path.points_mm", "is required"),
        ({"type": "polyline", "points_mm": [[0, 0, 0]]}, "path.points_mm", "at least 2"),
        ({"type": "polyline", "points_mm": [[1, 1, 1]] * 3}, "path.points_mm", "zero length"),
        ({"type": "polyline", "points_mm": [[0, 0], [1, 1]]}, "path.points_mm", "list of"),
        ({"type": "helix", "entry_mm": -1}, "path.entry_mm", "must be > 0"),
        ({"type": "helix", "entry_mm": 5, "start_mm": [0, 0, 0]}, "path.start_mm", "entry"),
        ({"type": "helix", "end_tolerance_mm": 0}, "path.end_tolerance_mm", "must be > 0"),
        ({"type": "csv"}, "path.file", "must be a file name"),
        ({"type": "csv", "file": "x.csv", "units": "in"}, "path.units", "allowed: mm, m"),
        ({"type": "csv", "file": "/nonexistent/x.csv"}, "path.file", "cannot read"),
        ({"type": "composite", "segments": []}, "path.segments", "non-empty list"),
        (
            {"type": "composite", "segments": [{"type": "line", "length_mm": 1}, {"type": "x"}]},
            "path.segments[1].type",
            "unknown path type",
        ),
        (
            {"type": "composite", "segments": [{"type": "helix", "entry_mm": 3}]},
            "path.segments[0].entry_mm",
            "only at the top level",
        ),
        (
            {
                "type": "composite",
                "segments": [
                    {"type": "line", "length_mm": 1},
                    {"type": "line", "length_mm": 1, "start_mm": [5, 0, 0]},
                ],
            },
            "path.segments[1].start_mm",
            "mm away from the end",
        ),
    ],
)
def test_build_path_errors(spec: object, field: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        build_path(spec)  # type: ignore[arg-type]
    assert info.value.field == field


def test_build_path_uses_the_given_field_name() -> None:
    with pytest.raises(ConfigError, match=r"scenario\.path\.radius_mm"):
        build_path({"type": "helix", "radius_mm": -1}, "scenario.path")


# --- CSV -----------------------------------------------------------------------------------


def test_csv_loader_units_header_and_comments(tmp_path: FsPath) -> None:
    f = tmp_path / "curve.csv"
    f.write_text("# drawn on the tablet\nz, x, y\n-1, 0, 0\n\n-1, 1, 0\n-1, 1, 1\n")
    path = polyline_from_csv(f)
    assert np.allclose(path.points, np.array([[0, 0, -1], [1, 0, -1], [1, 1, -1]]) * MM)
    no_header = polyline_from_csv(io.StringIO("0 0 0\n0 0 -2\n"), units="m")
    assert no_header.length == pytest.approx(2.0)
    built = build_path({"type": "csv", "file": "curve.csv", "entry_mm": 1}, base_dir=tmp_path)
    assert np.allclose(built.end(), [1 * MM, 1 * MM, -1 * MM])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "at least 2 points, got 0"),
        ("x,y,z\n1,2,3\n", "at least 2 points, got 1"),
        ("a,b,c\n1,2,3\n4,5,6\n", "must name the columns x, y, z"),
        ("1,2,3\n4,5\n", "line 2: expected 3 columns"),
        ("1,2,3\n4,five,6\n", "line 2: 'five' is not a number"),
        ("1,2,3\n4,nan,6\n", "line 2: non-finite"),
        ("1,2,3\n1,2,3\n", "zero length"),
    ],
)
def test_csv_loader_errors(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        polyline_from_csv(io.StringIO(text))


def test_csv_loader_missing_file_and_units(tmp_path: FsPath) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        polyline_from_csv(tmp_path / "missing.csv")
    with pytest.raises(ConfigError, match="unknown units 'cm'"):
        polyline_from_csv(io.StringIO("0,0,0\n1,0,0\n"), units="cm")


def test_word_outline_is_one_stroke_in_cap_heights() -> None:
    pts = np.array(word.outline(lead_in=False))
    assert np.allclose(pts[0], 0.0)
    assert np.ptp(pts[:, 0]) == pytest.approx(word.WIDTH, abs=0.05)
    assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) > 0)


# --- near-reversals: the progress stays continuous ----------------------------------------------


def _out_and_back() -> PolylinePath:
    """A stroke along x, an out-and-back tail of 0.4 mm up y whose return leg ends 5 um beside
    its start, then a stroke on along x: the shape of the "C"'s tail in the word."""
    return PolylinePath(
        np.array([[0, 0, 0], [5, 0, 0], [5, 0.4, 0], [5.005, 0, 0], [8, 0, 0]]) * MM
    )


def _tips_along(path: Path, offset: np.ndarray, step: float = 20e-6) -> list[np.ndarray]:
    """The path walked at ``step`` m a sample, each point shifted by ``offset`` (a PF error)."""
    return [path.point(float(s)) + offset for s in np.arange(0.0, path.length, step)]


def test_progress_does_not_jump_across_an_out_and_back_tail():
    from types import SimpleNamespace

    from qpucm.tasks.path_following import PathFollowingTask

    path = _out_and_back()
    tips = _tips_along(path, np.array([3e-6, 0.0, 0.0]))  # 3 um towards the return leg
    # the plain windowed projection jumps from the tail's foot to its return leg
    s_plain, plain = 0.0, []
    for x in tips:
        s_plain = path.project(x, s_plain, 1e-3).s
        plain.append(s_plain)
    assert np.max(np.diff(plain)) > 0.7e-3
    task = PathFollowingTask(path, v_tis=2e-3, beta=-3.0, window=1e-3)
    s = [task.project(SimpleNamespace(tip_world=x)).s for x in tips]  # type: ignore[arg-type]
    assert np.all(np.diff(s) >= 0.0)
    assert np.max(np.diff(s)) < 50e-6  # two steps of travel plus 10 um at most
    assert s[-1] > path.length - 30e-6
    tail_top = 5e-3 + 0.4e-3
    assert min(abs(v - tail_top) for v in s) < 20e-6  # the tail's top was reached


def test_first_projection_uses_the_whole_window_and_reset_forgets_the_tip():
    from types import SimpleNamespace

    from qpucm.tasks.path_following import PathFollowingTask

    path = LinePath((0, 0, 0), (1, 0, 0), 10 * MM)
    task = PathFollowingTask(path, v_tis=2e-3, beta=-3.0, window=1e-3)
    far = SimpleNamespace(tip_world=np.array([0.6e-3, 0.0, 0.0]))
    assert task.project(far).s == pytest.approx(0.6e-3)  # type: ignore[arg-type]
    ahead = SimpleNamespace(tip_world=np.array([1.2e-3, 0.0, 0.0]))
    # the tip moved 0.6 mm: the step window is 2 x 0.6 mm + 10 um, capped by the 1 mm window
    assert task.project(ahead).s == pytest.approx(1.2e-3)  # type: ignore[arg-type]
    still = SimpleNamespace(tip_world=np.array([1.2e-3 + 1e-9, 0.0, 0.0]))
    task.s = 0.5e-3  # behind a tip that barely moved: it catches up 10 um a step
    assert task.project(still).s == pytest.approx(0.5e-3 + 10e-6, abs=1e-8)  # type: ignore[arg-type]
    task.reset()
    assert task.project(ahead).s == pytest.approx(1.0e-3)  # type: ignore[arg-type]
