"""Wind fields and the measurement-uncertainty model (thesis section 4.2, Example 4.1)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_cov_env import wind as W

THESIS_AREA = [(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)]
D30 = np.array([math.cos(math.pi / 6), math.sin(math.pi / 6)])


def boundary_points(S, n=4000):
    """Points on the ellipse edge via an eigendecomposition (independent of ellipse_map)."""
    lam, vec = np.linalg.eigh(S)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    return circle @ (vec * np.sqrt(np.maximum(lam, 0.0))).T


def inside_ellipse(S, z, tol=1e-9):
    """z^T S^+ z <= 1 + tol, and z has no component outside the range of a singular S."""
    lam, vec = np.linalg.eigh(S)
    coords = vec.T @ z
    lam_max = lam.max()
    if lam_max <= 0.0:
        return bool(np.all(z == 0.0))
    big = lam > 1e-14 * lam_max
    if np.any(np.abs(coords[~big]) > tol * math.sqrt(lam_max)):
        return False
    return float(np.sum((coords[big] / np.sqrt(lam[big])) ** 2)) <= 1.0 + tol  # no subnormal squares


winds = st.lists(
    st.tuples(st.floats(-3, 3, allow_nan=False), st.floats(-3, 3, allow_nan=False)), min_size=1, max_size=8
).map(lambda v: np.array(v, dtype=float))


# --- fields ------------------------------------------------------------------------------


def test_thesis_field_known_values():
    v = W.thesis_wind(np.array([(0.0, 0.0), (1.0, 1.0), (8.0, 5.0)]))
    np.testing.assert_allclose(v[0], 0.1 * D30, rtol=1e-15)
    np.testing.assert_allclose(v[1], 0.2 * D30, rtol=1e-15)
    np.testing.assert_allclose(v[2], (0.05 * 13 + 0.1) * D30, rtol=1e-15)
    assert np.degrees(np.arctan2(v[0, 1], v[0, 0])) == pytest.approx(30.0)
    np.testing.assert_array_equal(W.thesis_wind(np.zeros((1, 2)), t=5.0), W.thesis_wind(np.zeros((1, 2))))


def test_uniform_and_none_fields():
    pts = np.random.default_rng(0).uniform(0, 8, size=(5, 2))
    np.testing.assert_array_equal(W.uniform_wind(pts, 0.0, [0.3, -0.1]), np.tile([0.3, -0.1], (5, 1)))
    f = W.wind_field("uniform", velocity=(0.3, -0.1))
    np.testing.assert_array_equal(f(pts, 1.0), np.tile([0.3, -0.1], (5, 1)))
    np.testing.assert_array_equal(W.wind_field("none")(pts, 0.0), np.zeros((5, 2)))
    np.testing.assert_array_equal(W.wind_field("thesis")(pts, 0.0), W.thesis_wind(pts))


def test_user_callable_field_is_checked():
    f = W.wind_field(lambda p, t: np.column_stack([p[:, 1], -p[:, 0]]) * (1 + t))
    np.testing.assert_allclose(f(np.array([[1.0, 2.0]]), 1.0), [[4.0, -2.0]])
    with pytest.raises(ValueError, match=r"wind field output must have shape \(3, 2\), got shape \(3,\)"):
        W.wind_field(lambda p, t: p[:, 0])(np.zeros((3, 2)), 0.0)
    with pytest.raises(ValueError, match="wind field output must be finite"):
        W.wind_field(lambda p, t: p * np.nan)(np.zeros((3, 2)), 0.0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: W.wind_field("gale"), "kind must be 'none', 'uniform', 'thesis' or a callable, got 'gale'"),
        (lambda: W.wind_field(3), "got int"),
        (lambda: W.wind_field("uniform"), "needs velocity"),
        (lambda: W.wind_field("thesis", velocity=(1, 0)), "velocity is only used with kind='uniform'"),
        (lambda: W.wind_field("uniform", velocity=(1, 0, 0)), r"velocity must have shape \(2,\), got shape \(3,\)"),
        (lambda: W.thesis_wind([1.0, 2.0]), r"points must have shape \(m, 2\), got shape \(2,\)"),
        (lambda: W.thesis_wind([[np.nan, 2.0]]), "points must be finite"),
        (lambda: W.thesis_wind([[1.0, 2.0]], t=np.inf), "t must be a finite float"),
    ],
)
def test_field_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --- ellipses ----------------------------------------------------------------------------


def test_thesis_ellipse_axes_align_with_wind():
    v = W.thesis_wind(np.array([(2.0, 1.0), (5.0, 6.0)]))
    S = W.uncertainty_ellipses(v)
    for s, vd in zip(S, v):
        speed = np.linalg.norm(vd)
        lam, vec = np.linalg.eigh(s)
        np.testing.assert_allclose(np.sqrt(lam), [0.02 * speed / 2, 0.05 * speed / 2], rtol=1e-12)  # (4.71)-(4.72)
        assert abs(vec[:, 1] @ D30) == pytest.approx(1.0, abs=1e-12)  # major axis along the wind
    h_along = W.ellipse_support(S, D30)
    h_across = W.ellipse_support(S, [-D30[1], D30[0]])
    np.testing.assert_allclose(h_along, 0.025 * np.linalg.norm(v, axis=1), rtol=1e-12)
    np.testing.assert_allclose(h_across, 0.01 * np.linalg.norm(v, axis=1), rtol=1e-12)


def test_zero_wind_ellipse_and_floor():
    S = W.uncertainty_ellipses(np.zeros((2, 2)))
    np.testing.assert_array_equal(S, 0.0)
    S = W.uncertainty_ellipses(np.array([[0.0, 0.0], [2.0, 0.0]]), floor=0.03)
    np.testing.assert_allclose(S[0], 0.03**2 * np.eye(2))
    np.testing.assert_allclose(S[1], np.diag([0.05**2, 0.03**2]))  # a1 = 0.05, a2 = max(0.02, 0.03)
    assert np.all(np.isfinite(W.ellipse_map(S)))


@settings(max_examples=50, deadline=None)
@given(winds, st.integers(0, 2**31))
def test_support_matches_boundary_sweep(v, seed):
    S = W.uncertainty_ellipses(v, along=0.3, across=0.1)
    d = np.random.default_rng(seed).normal(size=v.shape)
    h = W.ellipse_support(S, d)
    for s, di, hi in zip(S, d, h):
        brute = np.max(boundary_points(s) @ di)
        assert hi >= brute - 1e-12
        assert hi == pytest.approx(brute, rel=1e-5, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(winds, st.floats(0, 0.5), st.floats(0, 0.5), st.floats(0, 0.1))
def test_ellipse_map_is_psd_square_root(v, along, across, floor):
    S = W.uncertainty_ellipses(v, along=along, across=across, floor=floor)
    E = W.ellipse_map(S)
    np.testing.assert_allclose(E @ np.swapaxes(E, 1, 2), S, atol=1e-14 + 1e-12 * np.abs(S).max())
    np.testing.assert_array_equal(E, np.swapaxes(E, 1, 2))
    for e in E:
        assert np.linalg.eigvalsh(e).min() >= -1e-12
    # Same as the eigh square root.
    for e, s in zip(E, S):
        lam, vec = np.linalg.eigh(s)
        ref = (vec * np.sqrt(np.maximum(lam, 0.0))) @ vec.T
        np.testing.assert_allclose(e, ref, atol=1e-9 * max(1.0, math.sqrt(np.abs(s).max())))


def test_tiny_wind_ellipse_is_not_lost_to_underflow():
    S = W.uncertainty_ellipses(np.array([[0.0, 1e-150], [2e-145, 0.0]]))
    E = W.ellipse_map(S)
    np.testing.assert_allclose(np.diag(E[0]), [0.01e-150, 0.025e-150], rtol=1e-12)
    np.testing.assert_allclose(np.diag(E[1]), [0.025 * 2e-145, 0.01 * 2e-145], rtol=1e-12)


def test_ellipse_map_singular_and_zero():
    S = np.array([[[4.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [[1.0, 1.0], [1.0, 1.0]]])
    E = W.ellipse_map(S)
    np.testing.assert_allclose(E[0], [[2.0, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(E[1], 0.0)
    np.testing.assert_allclose(E[2] @ E[2], S[2], atol=1e-15)
    assert np.all(np.isfinite(E))


@pytest.mark.parametrize(
    "S, match",
    [
        (np.eye(2), r"S must have shape \(n, 2, 2\), got shape \(2, 2\)"),
        (np.array([[[1.0, 0.5], [0.0, 1.0]]]), r"S\[0\] must be symmetric"),
        (np.array([[[1.0, 2.0], [2.0, 1.0]]]), r"S\[0\] must be positive semi-definite"),
        (np.array([[[-1.0, 0.0], [0.0, 1.0]]]), "positive semi-definite"),
        (np.array([[[np.nan, 0.0], [0.0, 1.0]]]), "S must be finite"),
    ],
)
def test_shape_matrix_validation(S, match):
    with pytest.raises(ValueError, match=match):
        W.ellipse_map(S)


def test_ellipses_bad_input():
    with pytest.raises(ValueError, match="along must be a finite float >= 0, got -1.0"):
        W.uncertainty_ellipses(np.ones((1, 2)), along=-1.0)
    with pytest.raises(ValueError, match=r"wind must have shape \(m, 2\)"):
        W.uncertainty_ellipses(np.ones(2))
    with pytest.raises(ValueError, match=r"directions must have shape \(1, 2\) or \(2,\), got shape \(3,\)"):
        W.ellipse_support(np.zeros((1, 2, 2)), np.ones(3))


def test_support_of_zero_ellipse_is_zero():
    np.testing.assert_array_equal(W.ellipse_support(np.zeros((3, 2, 2)), [1.0, 0.0]), 0.0)


# --- bias and errors ---------------------------------------------------------------------


def test_bias_estimate_is_one_percent():
    v = W.thesis_wind(np.array([(2.0, 1.0)]))
    np.testing.assert_allclose(W.bias_estimate(v), 0.01 * v)  # (4.70)


def test_draw_bias_directions_in_unit_disc_and_uniform():
    beta = W.draw_bias_directions(np.random.default_rng(0), 20000)
    r = np.linalg.norm(beta, axis=1)
    assert beta.shape == (20000, 2) and np.all(r <= 1.0)
    assert np.mean(r <= 0.5) == pytest.approx(0.25, abs=0.015)  # area fraction of the inner disc
    assert W.draw_bias_directions(np.random.default_rng(0), 0).shape == (0, 2)
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        W.draw_bias_directions(np.random.RandomState(0), 3)
    with pytest.raises(ValueError, match="n must be an int >= 0"):
        W.draw_bias_directions(np.random.default_rng(0), -1)


@settings(max_examples=60, deadline=None)
@given(
    winds,
    st.sampled_from(W.ERROR_MODES),
    st.floats(0.0, 1.0),
    st.integers(0, 2**31),
    st.floats(0, 0.02),
)
def test_errors_always_inside_their_ellipse(v, mode, mix, seed, floor):
    rng = np.random.default_rng(seed)
    S = W.uncertainty_ellipses(v, floor=floor)
    beta = W.draw_bias_directions(rng, len(v))
    toward = rng.normal(size=v.shape)
    toward /= np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-300)
    for _ in range(3):
        xi = W.sample_measurement_errors(rng, S, mode, bias_directions=beta, mix=mix, toward=toward)
        assert xi.shape == v.shape and np.all(np.isfinite(xi))
        for s, z in zip(S, xi):
            assert inside_ellipse(s, z)
    if mode == "boundary":
        for s, z in zip(S, xi):
            if np.linalg.eigvalsh(s).min() > 0:
                assert z @ np.linalg.solve(s, z) == pytest.approx(1.0, rel=1e-9)


def test_boundary_mode_on_edge_even_for_zero_combination():
    S = W.uncertainty_ellipses(np.array([[1.0, 0.0], [0.0, 2.0]]), along=0.5, across=0.2)
    beta = np.array([[0.0, 0.0], [0.0, 0.0]])
    xi = W.sample_measurement_errors(np.random.default_rng(1), S, "boundary", bias_directions=beta, mix=1.0)
    np.testing.assert_allclose(xi[0], [0.5, 0.0])  # (1, 0) through E
    np.testing.assert_allclose(xi[1], [0.4, 0.0])  # across-wind semi-axis of the second


@settings(max_examples=40, deadline=None)
@given(winds, st.integers(0, 2**31))
def test_adversarial_maximises_drift_toward_neighbour(v, seed):
    S = W.uncertainty_ellipses(v, along=0.4, across=0.1)
    g = np.random.default_rng(seed).normal(size=v.shape)
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    xi = W.sample_measurement_errors(None, S, "adversarial", toward=g)
    for s, z, gi in zip(S, xi, g):
        sweep = np.max(-(boundary_points(s) @ gi))
        assert -z @ gi >= sweep - 1e-12
        assert -z @ gi == pytest.approx(sweep, rel=1e-5, abs=1e-12)
        assert inside_ellipse(s, z)


def test_adversarial_zero_cases_and_rng_unused():
    S = W.uncertainty_ellipses(np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]]))
    g = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    xi = W.sample_measurement_errors(rng, S, "adversarial", toward=g)
    assert rng.bit_generator.state == state
    np.testing.assert_array_equal(xi[:2], 0.0)  # g = 0; S = 0
    np.testing.assert_allclose(xi[2], [0.0, -0.01])  # across-wind semi-axis, pointing away from g


def test_zero_wind_gives_zero_errors():
    S = W.uncertainty_ellipses(np.zeros((4, 2)))
    rng = np.random.default_rng(0)
    beta = W.draw_bias_directions(rng, 4)
    for mode in W.ERROR_MODES:
        xi = W.sample_measurement_errors(rng, S, mode, bias_directions=beta, toward=np.ones((4, 2)) / math.sqrt(2))
        np.testing.assert_array_equal(xi, 0.0)


def test_determinism_with_same_seed():
    v = W.thesis_wind(np.random.default_rng(9).uniform(0, 8, size=(8, 2)))
    S = W.uncertainty_ellipses(v)

    def run(seed):
        rng = np.random.default_rng(seed)
        beta = W.draw_bias_directions(rng, 8)
        return np.stack([W.sample_measurement_errors(rng, S, "uniform", bias_directions=beta) for _ in range(5)])

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_bias_part_is_fixed_and_noise_varies():
    S = W.uncertainty_ellipses(np.array([[1.0, 0.0]]))
    beta = np.array([[0.6, 0.0]])
    rng = np.random.default_rng(0)
    xi = np.vstack([W.sample_measurement_errors(rng, S, bias_directions=beta, mix=0.5) for _ in range(4000)])
    E = W.ellipse_map(S)[0]
    np.testing.assert_allclose(xi.mean(axis=0), E @ (0.5 * beta[0]), atol=2e-4)  # E[eta] = 0
    xi1 = W.sample_measurement_errors(rng, S, bias_directions=beta, mix=1.0)
    np.testing.assert_allclose(xi1[0], E @ beta[0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mode="gusty"), r"mode must be one of \('uniform', 'boundary', 'adversarial'\), got 'gusty'"),
        (dict(bias_directions=None), "needs bias_directions"),
        (dict(bias_directions=np.ones((2, 2))), "must lie in the unit disc"),
        (dict(bias_directions=np.zeros((3, 2))), r"bias_directions must have shape \(2, 2\), got shape \(3, 2\)"),
        (dict(mix=1.5), r"mix must be in \[0, 1\], got 1.5"),
        (dict(mode="adversarial", toward=None), "needs toward"),
        (dict(mode="adversarial", toward=np.ones((1, 2))), r"toward must have shape \(2, 2\)"),
        (dict(rng=np.random.RandomState(0)), "rng must be a numpy.random.Generator"),
    ],
)
def test_sample_bad_input(kwargs, match):
    args = dict(rng=np.random.default_rng(0), S=np.zeros((2, 2, 2)), mode="uniform", bias_directions=np.zeros((2, 2)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        W.sample_measurement_errors(args.pop("rng"), args.pop("S"), args.pop("mode"), **args)


def test_measurement_chain_keeps_xi_exact():
    rng = np.random.default_rng(2)
    v = W.thesis_wind(rng.uniform(0, 8, size=(8, 2)))
    S = W.uncertainty_ellipses(v)
    xi = W.sample_measurement_errors(rng, S, bias_directions=W.draw_bias_directions(rng, 8))
    b_hat = W.bias_estimate(v)
    v_meas = W.measured_wind(v, xi, b_hat)
    np.testing.assert_allclose(v_meas - b_hat, v + xi, atol=1e-16)  # (4.4)-(4.6)
    v_hat = W.wind_estimate(v, xi)
    np.testing.assert_array_equal(v_hat - v, (v + xi) - v)  # (4.10), formed as v + xi
    with pytest.raises(ValueError, match="xi and b_hat must have shape"):
        W.measured_wind(v, xi[:2], b_hat)


# --- nearest other agent -----------------------------------------------------------------


def test_nearest_other_directions():
    p = np.array([(0.0, 0.0), (1.0, 0.0), (0.0, 3.0), (0.0, 3.0)])
    d = W.nearest_other_directions(p)
    np.testing.assert_allclose(d[0], [1.0, 0.0])
    np.testing.assert_allclose(d[1], [-1.0, 0.0])
    np.testing.assert_array_equal(d[2:], 0.0)  # coincident pair
    np.testing.assert_array_equal(W.nearest_other_directions(np.array([[1.0, 2.0]])), [[0.0, 0.0]])


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**31))
def test_nearest_other_directions_brute_force(n, seed):
    p = np.random.default_rng(seed).uniform(0, 8, size=(n, 2))
    d = W.nearest_other_directions(p)
    for i in range(n):
        dist = [np.linalg.norm(p[j] - p[i]) if j != i else np.inf for j in range(n)]
        j = int(np.argmin(dist))
        np.testing.assert_allclose(d[i], (p[j] - p[i]) / dist[j], rtol=1e-12)
