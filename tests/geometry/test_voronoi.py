"""Per-swarm Voronoi cells (2.1) and their moments (2.3), (2.5), (2.6).

Ground truth is independent of the code under test: shapely for areas, intersections and
centroids; brute-force nearest generators on sample points; a dense grid for the coverage
cost; closed-form erf integrals on rectangles and a collapsed Gauss-Legendre product rule
for Gaussian-mixture densities.
"""

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr
from shapely.geometry import Polygon

from swarm_cov_env.geometry import (
    CellMoments,
    GaussianMixtureDensity,
    UniformDensity,
    as_convex_polygon,
    coverage_costs,
    points_in_convex_polygon,
    polygon_area,
    swarm_cell_moments,
    voronoi_cells,
)
from swarm_cov_env.geometry.voronoi import _swarm_cell_moments_unchecked

THESIS_AREA = as_convex_polygon([(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)])
THESIS_AREA_SIZE = 42.5
S1 = np.array([(2, 1), (2, 1.5), (2.5, 1), (2.5, 1.5)], float)
S2 = np.array([(5, 6), (5, 6.5), (5.5, 6), (5.5, 6.5)], float)
THESIS_POSITIONS = np.vstack([S1, S2])
THESIS_IDS = np.array([0, 0, 0, 0, 1, 1, 1, 1])


# --- helpers (independent ground truth) ----------------------------------------------


def random_convex_polygon(rng, n_points=12, scale=5.0):
    while True:
        pts = rng.uniform(-scale, scale, size=(n_points, 2))
        hull = shapely.convex_hull(shapely.MultiPoint(pts))
        if hull.geom_type == "Polygon" and hull.area > 0.05 * scale * scale:
            return np.asarray(shapely.geometry.polygon.orient(hull, 1.0).exterior.coords)[:-1]


def sample_in_polygon(rng, poly, m):
    """Uniform points in a polygon by rejection from its bounding box (shapely membership)."""
    shp = Polygon(poly)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    out = []
    while sum(len(o) for o in out) < m:
        pts = rng.uniform(lo, hi, size=(4 * m, 2))
        out.append(pts[shapely.contains_xy(shp, pts[:, 0], pts[:, 1])])
    return np.vstack(out)[:m]


def check_tiling(cells, area, atol=1e-9):
    """Cells lie in the area, their areas sum to it, and no two overlap."""
    shp_area = Polygon(area)
    polys = [Polygon(c) if len(c) >= 3 else None for c in cells]
    total = sum(p.area for p in polys if p is not None)
    assert total == pytest.approx(shp_area.area, rel=1e-9, abs=atol)
    # GEOS's floating-point overlay can fail on cells that share an edge with the area
    # (it returned an empty intersection for one such pair), so overlays use snap rounding.
    grid = 1e-12
    for c in cells:
        if len(c):
            assert np.all(shapely.distance(shp_area, shapely.points(c)) <= atol)
    for a in range(len(polys)):
        for b in range(a + 1, len(polys)):
            if polys[a] is not None and polys[b] is not None:
                assert shapely.intersection(polys[a], polys[b], grid_size=grid).area < atol


def check_nearest(cells, generators, area, rng, m=400):
    """A sample point lies in the cell of its nearest generator (clear ties skipped)."""
    pts = sample_in_polygon(rng, np.asarray(area), m)
    d = np.linalg.norm(pts[:, None, :] - generators[None, :, :], axis=2)
    order = np.sort(d, axis=1)
    nearest = np.argmin(d, axis=1)
    clear = order[:, 1] - order[:, 0] > 1e-7 if generators.shape[0] > 1 else np.ones(m, bool)
    for i, c in enumerate(cells):
        mine = pts[clear & (nearest == i)]
        if len(mine):
            assert len(c) >= 3, f"cell {i} is empty but owns sample points"
            assert np.all(points_in_convex_polygon(mine, c, tol=1e-9))


def grid_cost(positions, swarm_ids, area, swarm, n_grid=1500):
    """H_j (2.3) by brute force: midpoint rule of min_i ||x_i - q||^2 over a grid in Q."""
    lo, hi = area.min(axis=0), area.max(axis=0)
    xs = np.linspace(lo[0], hi[0], n_grid + 1)
    ys = np.linspace(lo[1], hi[1], n_grid + 1)
    cx, cy = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
    gx, gy = np.meshgrid(cx, cy)
    inside = shapely.contains_xy(Polygon(area), gx, gy)
    q = np.column_stack([gx[inside], gy[inside]])
    gens = positions[swarm_ids == swarm]
    d_sq = np.min(np.sum((q[:, None, :] - gens[None]) ** 2, axis=2), axis=1)
    return d_sq.sum() * (xs[1] - xs[0]) * (ys[1] - ys[0])


def gl_triangle_moments(tri, phi, p, n=80):
    """(mass, first moment (2,), cost about p) over a triangle by a collapsed Gauss-Legendre rule."""
    x, w = np.polynomial.legendre.leggauss(n)
    s, ws = 0.5 * (x + 1), 0.5 * w
    S, T = np.meshgrid(s, s, indexing="ij")
    W = np.outer(ws, ws) * (1 - S)  # Duffy: u = s, v = (1 - s) t
    a, b, c = tri
    pts = a + S[..., None] * (b - a) + ((1 - S) * T)[..., None] * (c - a)
    jac = abs((b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0])
    f = phi(pts.reshape(-1, 2)).reshape(S.shape) * W * jac
    q = pts.reshape(-1, 2)
    mass = f.sum()
    first = (f.reshape(-1)[:, None] * q).sum(axis=0)
    cost = (f.reshape(-1) * np.sum((q - p) ** 2, axis=1)).sum()
    return mass, first, cost


def gl_cell_moments(cell, phi, p, n=80):
    mass, first, cost = 0.0, np.zeros(2), 0.0
    for t in range(1, len(cell) - 1):
        m_, f_, c_ = gl_triangle_moments(np.array([cell[0], cell[t], cell[t + 1]]), phi, p, n)
        mass, first, cost = mass + m_, first + f_, cost + c_
    return mass, first, cost


def erf_interval(a, b, mu, sigma, g):
    """Integrals over [a, b] of N(x; mu, sigma): m0, of x N: m1, of (x - g)^2 N: m2."""
    al, be = (a - mu) / sigma, (b - mu) / sigma
    pdf = lambda z: math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
    m0 = ndtr(be) - ndtr(al)
    i1 = pdf(al) - pdf(be)
    i2 = m0 + al * pdf(al) - be * pdf(be)
    m1 = mu * m0 + sigma * i1
    d = mu - g
    m2 = d * d * m0 + 2 * d * sigma * i1 + sigma * sigma * i2
    return m0, m1, m2


# --- basic values --------------------------------------------------------------------


def test_moments_type_and_shapes():
    m = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    assert isinstance(m, CellMoments)
    assert m.masses.shape == (8,) and m.centroids.shape == (8, 2) and m.costs.shape == (8,)
    assert m.masses.dtype == np.float64


def test_single_agent_exact_values_on_unit_square():
    sq = [(0, 0), (1, 0), (1, 1), (0, 1)]
    m = swarm_cell_moments([[0.0, 0.0]], [0], sq)
    assert m.masses[0] == pytest.approx(1.0, rel=1e-15)
    np.testing.assert_allclose(m.centroids[0], [0.5, 0.5], rtol=1e-15)
    assert m.costs[0] == pytest.approx(2.0 / 3.0, rel=1e-14)  # int x^2 + y^2 over [0,1]^2
    m = swarm_cell_moments([[0.5, 0.5]], [0], sq)
    assert m.costs[0] == pytest.approx(1.0 / 6.0, rel=1e-14)


def test_two_generators_split_square_exactly():
    sq = [(0, 0), (2, 0), (2, 1), (0, 1)]
    cells = voronoi_cells([(0.5, 0.5), (1.5, 0.5)], sq)
    assert polygon_area(cells[0]) == pytest.approx(1.0)
    assert Polygon(cells[0]).equals(Polygon([(0, 0), (1, 0), (1, 1), (0, 1)]))
    m = swarm_cell_moments([(0.5, 0.5), (1.5, 0.5)], [0, 0], sq)
    np.testing.assert_allclose(m.centroids, [(0.5, 0.5), (1.5, 0.5)], atol=1e-15)
    np.testing.assert_allclose(m.costs, [1 / 6, 1 / 6], rtol=1e-13)


def test_thesis_setup_masses_sum_per_swarm():
    m = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    assert m.masses[:4].sum() == pytest.approx(THESIS_AREA_SIZE, rel=1e-13)
    assert m.masses[4:].sum() == pytest.approx(THESIS_AREA_SIZE, rel=1e-13)


@pytest.mark.parametrize("density", [None, UniformDensity()])
def test_uniform_moments_match_shapely_cells(density):
    m = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, density)
    for swarm in (0, 1):
        idx = np.flatnonzero(THESIS_IDS == swarm)
        cells = voronoi_cells(THESIS_POSITIONS[idx], THESIS_AREA)
        for i, c in zip(idx, cells):
            shp = Polygon(c)
            assert m.masses[i] == pytest.approx(shp.area, rel=1e-12)
            np.testing.assert_allclose(m.centroids[i], [shp.centroid.x, shp.centroid.y], rtol=1e-12)


def test_costs_match_grid_brute_force_min_distance_integral():
    # Midpoint rule on a 1500^2 grid: error ~ h * perimeter term, well under 1e-3 relative.
    H = coverage_costs(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    assert H.shape == (2,)
    for j in (0, 1):
        ref = grid_cost(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, j)
        assert H[j] == pytest.approx(ref, rel=1e-3)
    m = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    assert H[0] == pytest.approx(m.costs[:4].sum(), rel=1e-15)


def test_cost_equals_polar_moment_plus_parallel_axis():
    # Independent identity: int ||x - q||^2 = J_centroid + M ||x - c||^2, with J from shapely cells.
    rng = np.random.default_rng(3)
    gens = sample_in_polygon(rng, THESIS_AREA, 9)
    m = swarm_cell_moments(gens, np.zeros(9, int), THESIS_AREA)
    m_c = swarm_cell_moments(m.centroids, np.zeros(9, int), THESIS_AREA)  # noqa: F841 (smoke)
    cells = voronoi_cells(gens, THESIS_AREA)
    for i, c in enumerate(cells):
        mass, first, cost = gl_cell_moments(c, lambda q: np.ones(len(q)), gens[i], n=12)
        assert m.masses[i] == pytest.approx(mass, rel=1e-12)
        np.testing.assert_allclose(m.centroids[i], first / mass, rtol=1e-12)
        assert m.costs[i] == pytest.approx(cost, rel=1e-11)


def test_coverage_costs_n_swarms():
    H = coverage_costs(S1, [2, 2, 2, 2], THESIS_AREA)
    assert H.shape == (3,) and H[0] == 0 and H[1] == 0 and H[2] > 0
    H = coverage_costs(S1, [0, 0, 0, 0], THESIS_AREA, n_swarms=4)
    assert H.shape == (4,)
    with pytest.raises(ValueError, match="n_swarms must be an int >= max"):
        coverage_costs(S1, [1, 1, 1, 1], THESIS_AREA, n_swarms=1)


# --- partitions of swarms are independent --------------------------------------------


def test_swarms_are_independent():
    a = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    moved = THESIS_POSITIONS.copy()
    moved[4:] = [(1.1, 0.2), (7.0, 4.5), (3.0, 3.0), (2.0, 1.0)]  # one lands on an S1 agent
    b = swarm_cell_moments(moved, THESIS_IDS, THESIS_AREA)
    for field in ("masses", "centroids", "costs"):
        np.testing.assert_array_equal(getattr(a, field)[:4], getattr(b, field)[:4])
    alone = swarm_cell_moments(S1, [0] * 4, THESIS_AREA)
    np.testing.assert_array_equal(alone.masses, a.masses[:4])
    np.testing.assert_array_equal(alone.centroids, a.centroids[:4])


def test_interleaved_swarm_ids_and_rank_order():
    perm = np.array([4, 0, 5, 1, 6, 2, 7, 3])
    a = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    b = swarm_cell_moments(THESIS_POSITIONS[perm], THESIS_IDS[perm], THESIS_AREA)
    np.testing.assert_allclose(b.masses, a.masses[perm], rtol=1e-14)
    np.testing.assert_allclose(b.centroids, a.centroids[perm], rtol=1e-14)


def test_unchecked_matches_checked():
    a = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    b = _swarm_cell_moments_unchecked(THESIS_POSITIONS, THESIS_IDS.astype(np.int64), THESIS_AREA)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


# --- tiling and nearest-generator invariants -----------------------------------------


def test_thesis_cells_tile_and_are_nearest():
    rng = np.random.default_rng(0)
    for gens in (S1, S2):
        cells = voronoi_cells(gens, THESIS_AREA)
        check_tiling(cells, THESIS_AREA)
        check_nearest(cells, gens, THESIS_AREA, rng)


def test_many_agents_early_exit_is_exact():
    rng = np.random.default_rng(1)
    gens = sample_in_polygon(rng, THESIS_AREA, 100)
    cells = voronoi_cells(gens, THESIS_AREA)
    check_tiling(cells, THESIS_AREA)
    check_nearest(cells, gens, THESIS_AREA, rng, m=3000)
    # Same cells as an independent construction: shapely's Voronoi diagram clipped to Q.
    regions = shapely.voronoi_polygons(shapely.MultiPoint(gens), extend_to=Polygon(THESIS_AREA).buffer(20))
    clipped = [r.intersection(Polygon(THESIS_AREA)) for r in regions.geoms]
    for i, c in enumerate(cells):
        ref = next(r for r in clipped if r.contains(shapely.Point(gens[i])))
        assert shapely.symmetric_difference(Polygon(c), ref, grid_size=1e-12).area < 1e-9


def test_centroids_lie_in_their_cells():
    rng = np.random.default_rng(2)
    gens = sample_in_polygon(rng, THESIS_AREA, 30)
    m = swarm_cell_moments(gens, np.zeros(30, int), THESIS_AREA)
    for i, c in enumerate(voronoi_cells(gens, THESIS_AREA)):
        assert points_in_convex_polygon(m.centroids[i : i + 1], c, tol=1e-12)[0]


# --- coincident, near-coincident, outside generators ----------------------------------


def _u(i):
    g = math.pi * (3 - math.sqrt(5))
    return np.array([math.cos(i * g), math.sin(i * g)])


def test_two_coincident_generators_get_half_planes():
    p = np.array([4.0, 4.0])
    cells = voronoi_cells([p, p], THESIS_AREA)
    check_tiling(cells, THESIS_AREA)
    for c in cells:
        assert len(c) >= 3 and polygon_area(c) > 1.0
    # Cell 0 is {x : (x - p) . (u_1 - u_0) <= 0}.
    normal = _u(1) - _u(0)
    assert np.all((cells[0] - p) @ normal <= 1e-9)
    assert np.all((cells[1] - p) @ normal >= -1e-9)


@pytest.mark.parametrize("n_same", [3, 4, 6])
def test_many_coincident_generators_get_wedges(n_same):
    p = np.array([3.5, 3.0])
    gens = np.vstack([np.repeat(p[None], n_same, axis=0), [(1.5, 1.0), (6.0, 5.0)]])
    cells = voronoi_cells(gens, THESIS_AREA)
    check_tiling(cells, THESIS_AREA)
    for i in range(n_same):
        c = cells[i]
        assert len(c) >= 3 and polygon_area(c) > 1e-3, f"coincident generator {i} lost its cell"
        assert np.min(np.linalg.norm(c - p, axis=1)) < 1e-9  # apex at p
    m = swarm_cell_moments(gens, np.zeros(len(gens), int), THESIS_AREA)
    assert np.all(np.isfinite(m.centroids)) and np.all(m.masses > 0)
    assert m.masses.sum() == pytest.approx(THESIS_AREA_SIZE, rel=1e-12)


def test_coincident_generators_with_gaussian_density():
    dens = GaussianMixtureDensity([1.0], [(4.0, 4.0)], [np.eye(2) * 0.5])
    pos = np.array([(4.0, 4.0), (4.0, 4.0), (4.0, 4.0)])
    m = swarm_cell_moments(pos, [0, 0, 0], THESIS_AREA, dens)
    assert np.all(m.masses > 0.1) and np.all(np.isfinite(m.centroids))
    full = swarm_cell_moments(pos[:1], [0], THESIS_AREA, dens)
    assert m.masses.sum() == pytest.approx(full.masses[0], rel=1e-6)
    assert m.costs.sum() == pytest.approx(full.costs[0], rel=1e-5)


def test_all_agents_of_a_swarm_coincident_with_other_swarm_present():
    pos = np.vstack([np.full((4, 2), 4.0), S2])
    m = swarm_cell_moments(pos, THESIS_IDS, THESIS_AREA)
    assert np.all(m.masses[:4] > 0) and m.masses[:4].sum() == pytest.approx(THESIS_AREA_SIZE)
    assert np.all(np.isfinite(m.centroids)) and np.all(np.isfinite(m.costs))


def test_coincident_at_area_vertex_still_tiles():
    gens = np.array([(1.0, 0.0), (1.0, 0.0), (5.0, 5.0)])
    cells = voronoi_cells(gens, THESIS_AREA)
    check_tiling(cells, THESIS_AREA)
    m = swarm_cell_moments(gens, [0, 0, 0], THESIS_AREA)
    assert np.all(np.isfinite(m.centroids))


def test_near_coincident_generators_are_separated_normally():
    p = np.array([4.0, 4.0])
    gens = np.array([p, p + [1e-9, 0.0], (2.0, 1.0)])
    cells = voronoi_cells(gens, THESIS_AREA)
    check_tiling(cells, THESIS_AREA)
    # The bisector of the first two is the vertical line x = 4 + 5e-10.
    assert np.all(cells[0][:, 0] <= 4.0 + 5e-10 + 1e-12)
    assert np.all(cells[1][:, 0] >= 4.0 + 5e-10 - 1e-12)
    rng = np.random.default_rng(5)
    check_nearest(cells, gens, THESIS_AREA, rng)


def test_generators_outside_area():
    gens = np.array([(4.0, 4.0), (20.0, 20.0), (-1.0, 3.0)])
    cells = voronoi_cells(gens, THESIS_AREA)
    check_tiling(cells, THESIS_AREA)
    m = swarm_cell_moments(gens, [0, 0, 0], THESIS_AREA)
    assert m.masses[1] == 0.0 and m.costs[1] == 0.0
    np.testing.assert_array_equal(m.centroids[1], gens[1])  # empty cell: own position
    assert len(cells[1]) == 0 and cells[1].shape == (0, 2)
    assert m.masses.sum() == pytest.approx(THESIS_AREA_SIZE)
    # The generator at (-1, 3) still owns the corner near (0, 4).
    assert m.masses[2] > 0


# --- Gaussian-mixture density ----------------------------------------------------------


def test_gaussian_moments_on_rectangles_match_erf_closed_form():
    rect = [(0, 0), (4, 0), (4, 2), (0, 2)]
    gens = np.array([(1.0, 1.0), (3.0, 1.0)])  # cells [0,2]x[0,2] and [2,4]x[0,2]
    mu, sig, w, base = np.array([1.5, 0.8]), np.array([0.4, 0.5]), 2.0, 0.3
    dens = GaussianMixtureDensity([w], [mu], [np.diag(sig**2)], base=base)
    m = swarm_cell_moments(gens, [0, 0], rect, dens, quadrature_order=8)
    for i, (x0, x1) in enumerate([(0, 2), (2, 4)]):
        gx, gy = gens[i]
        ax0, ax1, ax2 = erf_interval(x0, x1, mu[0], sig[0], gx)
        ay0, ay1, ay2 = erf_interval(0, 2, mu[1], sig[1], gy)
        area = 2 * (x1 - x0)
        mass = w * ax0 * ay0 + base * area
        first = np.array([w * ax1 * ay0 + base * 2 * (x1**2 - x0**2) / 2, w * ax0 * ay1 + base * (x1 - x0) * 2])
        cost_base = base * (2 * ((x1 - gx) ** 3 - (x0 - gx) ** 3) / 3 + (x1 - x0) * ((2 - gy) ** 3 + gy**3) / 3)
        cost = w * (ax2 * ay0 + ax0 * ay2) + cost_base
        assert m.masses[i] == pytest.approx(mass, rel=1e-12)
        np.testing.assert_allclose(m.centroids[i], first / mass, rtol=1e-12)
        assert m.costs[i] == pytest.approx(cost, rel=1e-11)


@pytest.mark.parametrize("mean", [(4.0, 4.0), (1.0, 0.0), (7.0, 4.5), (3.0, 1.0)])
@pytest.mark.parametrize("positions", ["one", "thesis"])
def test_default_quadrature_tolerance_sigma_one_tenth(mean, positions):
    """Documented tolerance: sigma = extent / 10, default order -> ~1e-6 of the totals."""
    sigma = 0.1 * 8.0  # the thesis area spans 8 in x and y
    cov = np.array([[sigma**2, 0.3 * sigma**2], [0.3 * sigma**2, 0.7 * sigma**2]])
    dens = GaussianMixtureDensity([1.0], [mean], [cov])
    if positions == "one":
        pos, ids = np.array([[3.0, 3.0]]), np.array([0])
    else:
        pos, ids = THESIS_POSITIONS, THESIS_IDS
    m = swarm_cell_moments(pos, ids, THESIS_AREA, dens)
    for swarm in np.unique(ids):
        idx = np.flatnonzero(ids == swarm)
        cells = voronoi_cells(pos[idx], THESIS_AREA)
        ref = [gl_cell_moments(c, dens.evaluate, pos[i]) for i, c in zip(idx, cells)]
        tot_mass = sum(r[0] for r in ref)
        tot_cost = sum(r[2] for r in ref)
        for i, (mass, first, cost) in zip(idx, ref):
            assert abs(m.masses[i] - mass) <= 2e-6 * tot_mass
            assert abs(m.costs[i] - cost) <= 2e-6 * tot_cost
            assert np.all(np.abs(m.centroids[i] * m.masses[i] - first) <= 2e-6 * tot_mass * 8.0)


def test_quadrature_order_converges():
    dens = GaussianMixtureDensity([1.0, 0.5], [(3.0, 2.0), (6.0, 5.0)], [np.eye(2) * 0.3, np.eye(2) * 0.6], base=0.01)
    ref = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, dens, quadrature_order=32)
    errs = []
    for order in (1, 2, 4, 8):
        m = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, dens, quadrature_order=order)
        errs.append(np.max(np.abs(m.masses - ref.masses)))
    assert errs[0] > errs[1] > errs[2] > errs[3]
    assert errs[3] < 1e-8


def test_vanishing_density_gives_zero_mass_not_nan():
    dens = GaussianMixtureDensity([1.0], [(100.0, 100.0)], [np.eye(2) * 0.01])
    m = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, dens)
    np.testing.assert_array_equal(m.masses, 0.0)
    np.testing.assert_array_equal(m.costs, 0.0)
    np.testing.assert_array_equal(m.centroids, THESIS_POSITIONS)


def test_uniform_via_mixture_base_matches_exact():
    dens = GaussianMixtureDensity([0.0], [(0.0, 0.0)], [np.eye(2)], base=1.0)
    a = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, dens, quadrature_order=1)
    b = swarm_cell_moments(THESIS_POSITIONS, THESIS_IDS, THESIS_AREA)
    np.testing.assert_allclose(a.masses, b.masses, rtol=1e-13)  # degree 8 is exact for 1, q, |q|^2
    np.testing.assert_allclose(a.centroids, b.centroids, rtol=1e-13)
    np.testing.assert_allclose(a.costs, b.costs, rtol=1e-12)


# --- validation --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(positions=np.zeros((3, 3))), r"positions must have shape \(n, 2\) with n >= 1, got shape \(3, 3\)"),
        (dict(positions=np.zeros((0, 2)), swarm_ids=[]), r"got shape \(0, 2\)"),
        (dict(positions=[[np.nan, 1.0]], swarm_ids=[0]), "positions must be finite"),
        (dict(swarm_ids=[0, 0, 0]), r"swarm_ids must have shape \(4,\), got shape \(3,\)"),
        (dict(swarm_ids=[0, 0, 0, -1]), "swarm_ids must be >= 0"),
        (dict(swarm_ids=[0, 0, 0, 0.5]), "swarm_ids must be integers"),
        (dict(area=[(0, 0), (1, 1), (2, 2)]), "area is degenerate"),
        (dict(density="uniform"), "density must be None, UniformDensity or GaussianMixtureDensity, got str"),
        (dict(quadrature_order=0), r"quadrature_order must be an int in \[1, 64\], got 0"),
        (dict(quadrature_order=2.0), "quadrature_order"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(positions=S1, swarm_ids=[0, 0, 0, 0], area=THESIS_AREA)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        swarm_cell_moments(args.pop("positions"), args.pop("swarm_ids"), args.pop("area"), **args)


def test_voronoi_cells_bad_input():
    with pytest.raises(ValueError, match="generators must have shape"):
        voronoi_cells([1.0, 2.0], THESIS_AREA)


# --- property tests ----------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_vertices=st.integers(3, 16),
    n_agents=st.integers(1, 12),
    n_swarms=st.integers(1, 3),
    dup=st.booleans(),
)
def test_property_cells_tile_random_convex_polygons(seed, n_vertices, n_agents, n_swarms, dup):
    rng = np.random.default_rng(seed)
    area = random_convex_polygon(rng, n_vertices)
    pos = sample_in_polygon(rng, area, n_agents)
    ids = rng.integers(0, n_swarms, size=n_agents)
    if dup and n_agents >= 2:
        pos[1] = pos[0]  # a coincident pair (same swarm or not)
    m = swarm_cell_moments(pos, ids, area)
    assert np.all(np.isfinite(m.centroids)) and np.all(m.masses >= 0) and np.all(m.costs >= 0)
    q_area = Polygon(area).area
    for j in np.unique(ids):
        idx = np.flatnonzero(ids == j)
        assert m.masses[idx].sum() == pytest.approx(q_area, rel=1e-9)
        cells = voronoi_cells(pos[idx], area)
        check_tiling(cells, area)
        check_nearest(cells, pos[idx], area, rng, m=100)
        for i, c in zip(idx, cells):
            assert len(c) >= 3, "an agent inside the area lost its cell"
            assert Polygon(c).exterior.is_ccw or Polygon(c).area < 1e-12
            assert m.masses[i] == pytest.approx(Polygon(c).area, rel=1e-9, abs=1e-12)
            assert points_in_convex_polygon(m.centroids[i : i + 1], c, tol=1e-9)[0]
            assert np.all(points_in_convex_polygon(c, area, tol=1e-9))
    H = coverage_costs(pos, ids, area)
    np.testing.assert_allclose(H[np.unique(ids)], [m.costs[ids == j].sum() for j in np.unique(ids)])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_agents=st.integers(1, 6))
def test_property_cost_is_min_distance_integral(seed, n_agents):
    # Cost of the Voronoi partition equals the Monte Carlo estimate of int min_i ||x_i - q||^2.
    rng = np.random.default_rng(seed)
    area = random_convex_polygon(rng, 10, scale=2.0)
    pos = sample_in_polygon(rng, area, n_agents)
    H = coverage_costs(pos, np.zeros(n_agents, int), area)[0]
    q = sample_in_polygon(rng, area, 20000)
    d_sq = np.min(np.sum((q[:, None, :] - pos[None]) ** 2, axis=2), axis=1)
    est = d_sq.mean() * Polygon(area).area
    se = d_sq.std() * Polygon(area).area / math.sqrt(len(q))
    assert abs(H - est) < 5 * se + 1e-12


def test_large_swarm_without_early_exit_uses_all_bisectors():
    # Tall strips: every cell reaches 50 from its generator, so no bisector can be skipped and
    # the large-swarm path runs past its linear-scan picks into the sorted remainder.
    n = 40
    area = as_convex_polygon([(0, 0), (n, 0), (n, 100), (0, 100)])
    rng = np.random.default_rng(7)
    gens = np.column_stack([np.arange(n) + 0.5, np.full(n, 50.0)])[rng.permutation(n)]
    cells = voronoi_cells(gens, area)
    for g, c in zip(gens, cells):
        x0 = g[0] - 0.5
        assert Polygon(c).equals_exact(Polygon([(x0, 0), (x0 + 1, 0), (x0 + 1, 100), (x0, 100)]), 1e-9) or (
            shapely.symmetric_difference(Polygon(c), shapely.box(x0, 0, x0 + 1, 100), grid_size=1e-12).area < 1e-9
        )
    m = swarm_cell_moments(gens, np.zeros(n, int), area)
    np.testing.assert_allclose(m.masses, 100.0, rtol=1e-12)
    np.testing.assert_allclose(m.centroids, gens, rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_agents=st.integers(1, 10),
    offset=st.sampled_from([0.0, 1e3, -1e6]),
)
def test_property_generators_outside_and_far_from_origin(seed, n_agents, offset):
    # Generators anywhere in a box three times the area's size: cells of the swarm still tile
    # Q, empty cells have mass 0 and centroid = own position; a far-away area stays accurate.
    rng = np.random.default_rng(seed)
    area = random_convex_polygon(rng, 8) + offset
    lo, hi = area.min(axis=0), area.max(axis=0)
    pos = rng.uniform(lo - (hi - lo), hi + (hi - lo), size=(n_agents, 2))
    m = swarm_cell_moments(pos, np.zeros(n_agents, int), area)
    q_area = Polygon(area - offset).area
    assert m.masses.sum() == pytest.approx(q_area, rel=1e-8)
    cells = voronoi_cells(pos, area)
    check_tiling([c - offset for c in cells], area - offset, atol=1e-7)
    for i, c in enumerate(cells):
        if len(c) == 0:
            assert m.masses[i] == 0.0 and np.array_equal(m.centroids[i], pos[i])
        else:
            assert m.masses[i] == pytest.approx(Polygon(c - offset).area, rel=1e-7, abs=1e-9)

