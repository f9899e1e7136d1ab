"""The exact Gaussian moments over polygons (geometry/gaussian.py) against independent ground
truth: scipy's Owen's T, a degree-8 quadrature of 25,600 points per triangle, scipy's adaptive
dblquad, and the whole plane's moments (mass 1, mean mu, second moment Sigma + mu mu^T)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.spatial import ConvexHull
from scipy.special import owens_t as scipy_owens_t

from swarm_cov_env.geometry import GaussianMixtureDensity, swarm_cell_moments
from swarm_cov_env.geometry.gaussian import gaussian_polygon_moments, mixture_polygon_moments, owens_t


def random_polygon(rng, scale=2.0):
    k = int(rng.integers(3, 9))
    angles = np.sort(rng.uniform(0, 2 * np.pi, k))
    radii = rng.uniform(0.3, 1.0, k) * scale
    points = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1) + rng.uniform(-1, 1, 2)
    return np.ascontiguousarray(points[ConvexHull(points).vertices])


def random_gaussian(rng):
    a = rng.normal(size=(2, 2)) * rng.uniform(0.1, 1.5)
    sigma = a @ a.T + 0.02 * np.eye(2)
    return rng.uniform(-2, 2, 2), sigma


def precision_of(sigma):
    p = np.linalg.inv(sigma)
    return p[0, 0], p[0, 1], p[1, 1]


def test_owens_t_matches_scipy():
    rng = np.random.default_rng(0)
    h = rng.uniform(-12, 12, 20000)
    a = rng.standard_cauchy(20000) * rng.choice([0.1, 1.0, 10.0], 20000)
    ours = np.array([owens_t(x, y) for x, y in zip(h, a)])
    assert np.max(np.abs(ours - scipy_owens_t(h, a))) < 5e-16


def test_moments_match_a_fine_quadrature():
    """Against the quadrature path of the same cells (25,600 points per fan triangle)."""
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(100):
        polygon = random_polygon(rng)
        mu, sigma = random_gaussian(rng)
        weights = rng.uniform(0.5, 3.0, 2)
        density = GaussianMixtureDensity(weights, np.stack([mu, mu[::-1]]), np.stack([sigma, sigma.T + 0.1 * np.eye(2)]),
                                         base=0.2)
        points = np.array([polygon.mean(axis=0), polygon.mean(axis=0) + 0.3])
        exact = swarm_cell_moments(points, [0, 0], polygon, density)
        fine = swarm_cell_moments(points, [0, 0], polygon, density, quadrature_order=40)
        scale = exact.masses.sum()
        worst = max(worst, np.max(np.abs(exact.masses - fine.masses)) / scale,
                    np.max(np.abs((exact.centroids - fine.centroids) * exact.masses[:, None])) / scale,
                    np.max(np.abs(exact.costs - fine.costs)) / max(fine.costs.sum(), 1e-300))
    assert worst < 1e-11


def test_moments_match_scipy_dblquad_on_a_triangle():
    rng = np.random.default_rng(2)
    for _ in range(5):
        mu, sigma = random_gaussian(rng)
        tri = np.array([[-1.0, -0.5], [1.5, -0.2], [0.2, 1.3]])
        P = np.linalg.inv(sigma)
        norm = 1.0 / (2 * math.pi * math.sqrt(np.linalg.det(sigma)))

        def pdf(y, x):
            d = np.array([x, y]) - mu
            return norm * math.exp(-0.5 * d @ P @ d)

        x0, x1 = tri[:, 0].min(), tri[:, 0].max()

        def y_range(x):  # the triangle's vertical extent at x (the three edges' lines)
            ys = []
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                if min(a[0], b[0]) <= x <= max(a[0], b[0]) and a[0] != b[0]:
                    ys.append(a[1] + (b[1] - a[1]) * (x - a[0]) / (b[0] - a[0]))
            return min(ys), max(ys)

        opts = dict(epsabs=1e-13, epsrel=1e-12)
        mass = integrate.dblquad(pdf, x0, x1, lambda x: y_range(x)[0], lambda x: y_range(x)[1], **opts)[0]
        fx = integrate.dblquad(lambda y, x: x * pdf(y, x), x0, x1, lambda x: y_range(x)[0], lambda x: y_range(x)[1],
                               **opts)[0]
        s2 = integrate.dblquad(lambda y, x: (x * x + y * y) * pdf(y, x), x0, x1, lambda x: y_range(x)[0],
                               lambda x: y_range(x)[1], **opts)[0]
        m0, mx, _, m2 = gaussian_polygon_moments(tri, 3, mu[0], mu[1], *precision_of(sigma))
        assert m0 == pytest.approx(mass, abs=1e-11)
        assert mx == pytest.approx(fx, abs=1e-11)
        assert m2 == pytest.approx(s2, abs=1e-10)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_a_polygon_that_holds_the_gaussian_has_the_planes_moments(seed):
    rng = np.random.default_rng(seed)
    mu, sigma = random_gaussian(rng)
    extent = 12.0 * math.sqrt(np.linalg.eigvalsh(sigma).max()) + 3.0
    k = int(rng.integers(3, 9))
    angles = 2 * np.pi * (np.arange(k) + rng.uniform(0.0, 0.5, k)) / k
    polygon = np.ascontiguousarray(extent * np.stack([np.cos(angles), np.sin(angles)], axis=1) / math.cos(math.pi / 3))
    m0, mx, my, m2 = gaussian_polygon_moments(polygon, k, mu[0], mu[1], *precision_of(sigma))
    assert m0 == pytest.approx(1.0, abs=1e-13)
    assert (mx, my) == pytest.approx(tuple(mu), abs=1e-12)
    assert m2 == pytest.approx(np.trace(sigma) + mu @ mu, rel=1e-12)


def test_the_polygons_of_a_partition_add_up():
    """The two halves of a square, cut along a line through the mean's neighbourhood, sum to the
    square's moments (the shared edge's terms cancel)."""
    rng = np.random.default_rng(3)
    square = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])
    left = np.array([[-2.0, -2.0], [0.3, -2.0], [-0.1, 2.0], [-2.0, 2.0]])
    right = np.array([[0.3, -2.0], [2.0, -2.0], [2.0, 2.0], [-0.1, 2.0]])
    for _ in range(20):
        mu, sigma = random_gaussian(rng)
        p = precision_of(sigma)
        whole = np.array(gaussian_polygon_moments(square, 4, mu[0], mu[1], *p))
        parts = np.array(gaussian_polygon_moments(left, 4, mu[0], mu[1], *p)) + np.array(
            gaussian_polygon_moments(right, 4, mu[0], mu[1], *p))
        assert np.allclose(whole, parts, rtol=1e-12, atol=1e-14)


def test_the_mixture_is_its_weighted_components_and_the_cell_adds_its_floor():
    rng = np.random.default_rng(4)
    polygon = random_polygon(rng)
    mu, sigma = random_gaussian(rng)
    density = GaussianMixtureDensity([2.5, 1.5], [mu, mu + 0.5], [sigma, 2 * sigma], base=0.7)
    got = np.array(mixture_polygon_moments(polygon - 0.1, len(polygon), 0.1, 0.1, density.means, density.precisions,
                                           density.scales))
    gauss = [np.array(gaussian_polygon_moments(polygon - 0.1, len(polygon), m[0] - 0.1, m[1] - 0.1, *precision_of(s)))
             for m, s in ((mu, sigma), (mu + 0.5, 2 * sigma))]
    assert np.allclose(got, 2.5 * gauss[0] + 1.5 * gauss[1], rtol=1e-12)
    point = np.array([[0.1, 0.1]])
    with_floor = swarm_cell_moments(point, [0], polygon, density)
    without = swarm_cell_moments(point, [0], polygon, GaussianMixtureDensity(density.weights, density.means,
                                                                             density.covariances))
    floor = swarm_cell_moments(point, [0], polygon)
    assert with_floor.masses[0] == pytest.approx(without.masses[0] + 0.7 * floor.masses[0], rel=1e-13)
    assert with_floor.costs[0] == pytest.approx(without.costs[0] + 0.7 * floor.costs[0], rel=1e-13)


def test_a_mean_on_a_vertex_or_an_edge_keeps_every_moment():
    """Edges through the mean carry no mass (their triangle is flat) but do carry first and
    second moments: a mean on the polygon's corner or side against the fine quadrature."""
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    sigma = np.array([[0.5, 0.1], [0.1, 0.3]])
    for mu in ([0.0, 0.0], [1.0, 0.0], [2.0, 1.3]):
        density = GaussianMixtureDensity([1.0], [mu], [sigma])
        point = np.array([[0.7, 0.6]])
        exact = swarm_cell_moments(point, [0], square, density)
        fine = swarm_cell_moments(point, [0], square, density, quadrature_order=40)
        assert exact.masses == pytest.approx(fine.masses, rel=1e-11)
        assert exact.centroids == pytest.approx(fine.centroids, rel=1e-11)
        assert exact.costs == pytest.approx(fine.costs, rel=1e-11)
