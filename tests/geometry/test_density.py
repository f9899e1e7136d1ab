"""Densities phi (2.2) and the fixed triangle quadrature used for non-uniform phi."""

import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from swarm_cov_env.geometry import GaussianMixtureDensity, UniformDensity
from swarm_cov_env.geometry.quadrature import composite_rule, dunavant8_rule


def test_uniform_density_is_one():
    np.testing.assert_array_equal(UniformDensity().evaluate(np.zeros((3, 2))), np.ones(3))
    assert UniformDensity() == UniformDensity()
    with pytest.raises(ValueError, match=r"points must have shape \(m, 2\)"):
        UniformDensity().evaluate([1.0, 2.0])


def test_gaussian_mixture_matches_scipy():
    w = [0.7, 1.3]
    mu = [(1.0, 2.0), (4.0, 3.0)]
    cov = [[[0.5, 0.2], [0.2, 0.3]], [[1.0, -0.4], [-0.4, 2.0]]]
    d = GaussianMixtureDensity(w, mu, cov, base=0.05)
    pts = np.random.default_rng(0).uniform(-1, 6, size=(50, 2))
    ref = 0.05 + sum(wc * multivariate_normal(m, c).pdf(pts) for wc, m, c in zip(w, mu, cov))
    np.testing.assert_allclose(d.evaluate(pts), ref, rtol=1e-12)


def test_gaussian_mixture_is_frozen_comparable_hashable():
    a = GaussianMixtureDensity([1.0], [(0.0, 0.0)], [np.eye(2)])
    b = GaussianMixtureDensity(np.array([1.0]), [[0.0, 0.0]], [[[1.0, 0.0], [0.0, 1.0]]])
    assert a == b and hash(a) == hash(b)
    assert a != GaussianMixtureDensity([1.0], [(0.0, 0.0)], [np.eye(2)], base=0.1)
    with pytest.raises(AttributeError):
        a.base = 1.0
    with pytest.raises(ValueError):
        a.weights[0] = 2.0  # read-only array
    assert a.weights.dtype == np.float64 and a.covariances.shape == (1, 2, 2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(weights=[]), r"weights must have shape \(c,\) with c >= 1, got shape \(0,\)"),
        (dict(weights=[-1.0]), "weights must be >= 0"),
        (dict(weights=[np.nan]), "weights must be finite"),
        (dict(means=[(0.0, 0.0, 0.0)]), r"means must have shape \(1, 2\), got shape \(1, 3\)"),
        (dict(covariances=np.eye(2)), r"covariances must have shape \(1, 2, 2\), got shape \(2, 2\)"),
        (dict(covariances=[[[1.0, 0.5], [0.0, 1.0]]]), r"covariances\[0\] must be symmetric"),
        (dict(covariances=[[[1.0, 2.0], [2.0, 1.0]]]), r"covariances\[0\] must be positive definite"),
        (dict(covariances=[[[0.0, 0.0], [0.0, 0.0]]]), "positive definite"),
        (dict(base=-0.1), "base must be a finite float >= 0"),
        (dict(base=float("inf")), "base must be a finite float >= 0"),
        (dict(weights=[0.0], base=0.0), "all zero"),
    ],
)
def test_gaussian_mixture_validation(kwargs, match):
    args = dict(weights=[1.0], means=[(0.0, 0.0)], covariances=[np.eye(2)])
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        GaussianMixtureDensity(**args)


def _monomial_integral(a, b):
    """Exact integral of x^a y^b over the reference triangle (0,0), (1,0), (0,1)."""
    return math.factorial(a) * math.factorial(b) / math.factorial(a + b + 2)


@pytest.mark.parametrize("n_sub", [1, 2, 3])
def test_rule_is_exact_to_degree_8(n_sub):
    bary, w = composite_rule(n_sub)
    assert bary.shape == (16 * n_sub**2, 3) and w.shape == (16 * n_sub**2,)
    assert w.sum() == pytest.approx(1.0, rel=1e-15)
    assert np.all(bary >= -1e-15) and np.allclose(bary.sum(axis=1), 1.0)
    x, y = bary[:, 1], bary[:, 2]  # triangle (0,0), (1,0), (0,1)
    for deg in range(9):
        for a in range(deg + 1):
            q = 0.5 * np.sum(w * x**a * y ** (deg - a))
            assert q == pytest.approx(_monomial_integral(a, deg - a), rel=1e-12), (a, deg - a)


def test_rule_is_not_exact_at_degree_10():
    bary, w = dunavant8_rule()
    x = bary[:, 1]
    assert abs(0.5 * np.sum(w * x**10) - _monomial_integral(10, 0)) > 1e-9


def test_composite_rule_bad_input():
    with pytest.raises(ValueError, match="n_sub must be an int >= 1, got 0"):
        composite_rule(0)
