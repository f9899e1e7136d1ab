"""Convex polygon validation, moments, half-planes, membership and projection."""

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon
from shapely.ops import nearest_points

from swarm_cov_env.geometry import (
    as_convex_polygon,
    convex_polygon_halfplanes,
    points_in_convex_polygon,
    polygon_area,
    polygon_centroid,
    project_onto_convex_polygon,
)
from swarm_cov_env.geometry.polygon import project_unchecked

THESIS_AREA = [(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)]


def random_convex_polygon(rng, n_points=12, scale=5.0):
    """Convex hull of random points, counter-clockwise, via shapely (independent of the code)."""
    while True:
        pts = rng.uniform(-scale, scale, size=(n_points, 2))
        hull = shapely.convex_hull(shapely.MultiPoint(pts))
        if hull.geom_type == "Polygon" and hull.area > 0.05 * scale * scale:
            hull = shapely.geometry.polygon.orient(hull, 1.0)
            return np.asarray(hull.exterior.coords)[:-1]


convex_polygons = st.builds(
    lambda seed, n: random_convex_polygon(np.random.default_rng(seed), n),
    st.integers(0, 2**32 - 1),
    st.integers(3, 20),
)


# --- as_convex_polygon ---------------------------------------------------------------


def test_thesis_area_is_kept_as_is():
    q = as_convex_polygon(THESIS_AREA)
    assert q.dtype == np.float64 and q.shape == (5, 2)
    np.testing.assert_array_equal(q, np.array(THESIS_AREA, float))


def test_clockwise_is_reoriented():
    q = as_convex_polygon(THESIS_AREA[::-1])
    assert Polygon(q).exterior.is_ccw
    assert polygon_area(q) == pytest.approx(42.5)
    # Same vertex set.
    assert {tuple(v) for v in q} == {tuple(map(float, v)) for v in THESIS_AREA}


def test_repeats_and_closing_vertex_removed():
    sq = [(0, 0), (1, 0), (1, 0), (1, 1), (0, 1), (0, 0)]
    q = as_convex_polygon(sq)
    np.testing.assert_array_equal(q, [(0, 0), (1, 0), (1, 1), (0, 1)])


def test_collinear_vertices_removed():
    sq = [(0, 0), (0.5, 0), (1, 0), (1, 0.25), (1, 1), (0, 1), (0, 0.5)]
    q = as_convex_polygon(sq)
    np.testing.assert_array_equal(q, [(0, 0), (1, 0), (1, 1), (0, 1)])


def test_idempotent():
    q = as_convex_polygon(THESIS_AREA[::-1])
    np.testing.assert_array_equal(as_convex_polygon(q), q)


@pytest.mark.parametrize(
    "vertices, match",
    [
        ([(0, 0), (1, 0)], r"shape \(k, 2\) with k >= 3, got shape \(2, 2\)"),
        (np.zeros((4, 3)), r"shape \(k, 2\) with k >= 3, got shape \(4, 3\)"),
        ([1, 2, 3], r"got shape \(3,\)"),
        ([(0, 0), (1, 0), (np.nan, 1)], "finite"),
        ([(0, 0), (1, 0), (np.inf, 1)], "finite"),
        ([(0, 0), (1, 0), (1, 0), (0, 0)], "at least 3 distinct"),
        ([(0, 0), (1, 1), (2, 2), (3, 3)], "degenerate"),
        ([(0, 0), (1, 0), (1, 1e-14)], "degenerate"),
        ([(0, 0), (2, 0), (1, 0.2), (2, 2), (0, 2)], "not convex"),  # dent
        ([(0, 0), (1, 1), (1, 0), (0, 1)], "mypoly"),  # bow tie
    ],
)
def test_invalid_polygons(vertices, match):
    with pytest.raises(ValueError, match=match):
        as_convex_polygon(vertices, name="mypoly" if match == "mypoly" else "area")


def test_error_names_the_polygon():
    with pytest.raises(ValueError, match="start_region"):
        as_convex_polygon([(0, 0), (1, 0)], name="start_region")


@pytest.mark.parametrize("orientation", [1, -1])
def test_pentagram_is_rejected_as_self_intersecting(orientation):
    # Every turn has the same sign, but the total turning is 4 pi.
    angles = np.pi / 2 + 4 * np.pi / 5 * np.arange(5) * orientation
    star = np.column_stack([np.cos(angles), np.sin(angles)])
    with pytest.raises(ValueError, match="self-intersecting"):
        as_convex_polygon(star)


def test_square_traversed_twice_is_self_intersecting():
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    with pytest.raises(ValueError, match="self-intersecting"):
        as_convex_polygon(sq + sq)


def test_regular_pentagon_accepted():
    angles = np.pi / 2 + 2 * np.pi / 5 * np.arange(5)
    q = as_convex_polygon(np.column_stack([np.cos(angles), np.sin(angles)]))
    assert q.shape == (5, 2)


def test_fold_back_spike_rejected():
    with pytest.raises(ValueError, match="not convex"):
        as_convex_polygon([(0, 0), (2, 0), (3, 0), (2, 0.0), (2, 2), (0, 2)])


@settings(max_examples=40, deadline=None)
@given(convex_polygons)
def test_hull_of_random_points_accepted(poly):
    q = as_convex_polygon(poly)
    assert Polygon(q).exterior.is_ccw
    assert polygon_area(q) == pytest.approx(Polygon(poly).area, rel=1e-12)


# --- area, centroid ------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(convex_polygons, st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_area_and_centroid_match_shapely(poly, dx, dy):
    poly = poly + np.array([dx, dy])
    ref = Polygon(poly)
    assert polygon_area(poly) == pytest.approx(ref.area, rel=1e-9)
    assert polygon_area(poly[::-1]) == pytest.approx(ref.area, rel=1e-9)
    c = polygon_centroid(poly)
    np.testing.assert_allclose(c, [ref.centroid.x, ref.centroid.y], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(polygon_centroid(poly[::-1]), c, atol=1e-9)


def test_centroid_of_thesis_area():
    ref = Polygon(THESIS_AREA).centroid
    np.testing.assert_allclose(polygon_centroid(THESIS_AREA), [ref.x, ref.y], rtol=1e-14)


def test_centroid_zero_area_raises():
    with pytest.raises(ValueError, match="zero area"):
        polygon_centroid([(0, 0), (1, 1), (2, 2)])


# --- half-planes ---------------------------------------------------------------------


def test_halfplanes_of_unit_square():
    n, b = convex_polygon_halfplanes([(0, 0), (1, 0), (1, 1), (0, 1)])
    np.testing.assert_allclose(n, [(0, -1), (1, 0), (0, 1), (-1, 0)], atol=1e-15)
    np.testing.assert_allclose(b, [0, 1, 1, 0], atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(convex_polygons, st.integers(0, 2**32 - 1))
def test_halfplanes_agree_with_shapely_membership(poly, seed):
    n, b = convex_polygon_halfplanes(poly)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-14)
    q = as_convex_polygon(poly)
    # Every vertex lies on its own two edges' lines and inside all others.
    slack = q @ n.T - b  # (k, k)
    assert np.all(slack <= 1e-9)
    assert np.allclose(np.diag(slack), 0.0, atol=1e-9)
    # Outward: the centroid is strictly inside.
    assert np.all(n @ polygon_centroid(q) < b)
    pts = np.random.default_rng(seed).uniform(-6, 6, size=(200, 2))
    inside = np.all(pts @ n.T <= b, axis=1)
    ref = shapely.contains_xy(Polygon(q), pts[:, 0], pts[:, 1])
    margin = np.min(np.abs(pts @ n.T - b), axis=1)
    ok = margin > 1e-9  # skip points within round-off of the boundary
    np.testing.assert_array_equal(inside[ok], ref[ok])
    np.testing.assert_array_equal(points_in_convex_polygon(pts, q)[ok], ref[ok])


def test_points_in_tolerance():
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    pts = np.array([(0.5, 0.5), (1.0, 0.5), (1.05, 0.5), (1.2, 0.5), (0.95, 0.5)])
    np.testing.assert_array_equal(points_in_convex_polygon(pts, sq), [1, 1, 0, 0, 1])
    np.testing.assert_array_equal(points_in_convex_polygon(pts, sq, tol=0.1), [1, 1, 1, 0, 1])
    np.testing.assert_array_equal(points_in_convex_polygon(pts, sq, tol=-0.1), [1, 0, 0, 0, 0])


def test_points_in_bad_input():
    with pytest.raises(ValueError, match=r"points must have shape \(m, 2\), got shape \(2,\)"):
        points_in_convex_polygon([0.5, 0.5], THESIS_AREA)
    with pytest.raises(ValueError, match="tol must be finite"):
        points_in_convex_polygon([[0.5, 0.5]], THESIS_AREA, tol=np.nan)


# --- projection ----------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(convex_polygons, st.integers(0, 2**32 - 1))
def test_projection_matches_shapely(poly, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-10, 10, size=(60, 2))
    proj = project_onto_convex_polygon(pts, poly)
    shp = Polygon(poly)
    for p, q in zip(pts, proj):
        if shp.contains(Point(p)):
            assert np.array_equal(p, q)
        else:
            ref = nearest_points(shp, Point(p))[0]
            np.testing.assert_allclose(q, [ref.x, ref.y], atol=1e-9)
    # Projected points are inside up to round-off.
    assert np.all(points_in_convex_polygon(proj, poly, tol=1e-9))


def test_projection_inside_bit_identical_and_new_array():
    pts = np.array([(3.0, 3.0), (1.0, 0.0), (4.123456789, 0.5), (5.0, 8.0)])
    out = project_onto_convex_polygon(pts, THESIS_AREA)
    assert out is not pts
    assert np.array_equal(out, pts)  # interior and boundary points stay put


def test_projection_known_values():
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    pts = np.array([(2.0, 0.5), (-1.0, -1.0), (0.5, 3.0), (2.0, 2.0)])
    np.testing.assert_allclose(project_onto_convex_polygon(pts, sq), [(1, 0.5), (0, 0), (0.5, 1), (1, 1)])


def test_projection_unchecked_equals_checked():
    pts = np.random.default_rng(0).uniform(-2, 10, size=(50, 2))
    q = as_convex_polygon(THESIS_AREA)
    np.testing.assert_array_equal(project_unchecked(pts, q), project_onto_convex_polygon(pts, q))


def test_projection_bad_input():
    with pytest.raises(ValueError, match="points must be finite"):
        project_onto_convex_polygon([[np.nan, 0.0]], THESIS_AREA)
    with pytest.raises(ValueError, match="vertices is not convex"):
        project_onto_convex_polygon([[0.0, 0.0]], [(0, 0), (2, 0), (1, 0.2), (2, 2), (0, 2)])


def test_math_sanity_of_turning_constant():
    # The tolerance for total turning must sit far below the 2 pi gap between convex and star.
    from swarm_cov_env.geometry.polygon import TURNING_TOL

    assert TURNING_TOL < 1e-3 * 2 * math.pi


def test_onto_convex_polygon_moves_only_the_rows_outside_and_reports_them():
    from swarm_cov_env.geometry import convex_polygon_halfplanes, onto_convex_polygon

    square = np.array([(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)])
    normals, offsets = convex_polygon_halfplanes(square)
    points = np.array([(0.5, 0.5), (3.0, 0.5), (-1.0, 2.0), (2.0, 1.0)])
    before = points.copy()
    moved = onto_convex_polygon(points, square, normals, offsets)
    assert moved.tolist() == [False, True, True, False]
    assert np.array_equal(points[~moved], before[~moved])  # inside (and on the edge): untouched
    np.testing.assert_allclose(points[1], (2.0, 0.5), atol=1e-15)
    np.testing.assert_allclose(points[2], (0.0, 1.0), atol=1e-15)
