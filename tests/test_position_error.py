"""Position and velocity errors together (docs/safety.md, section 8).

The property tests take the worst cases by brute force over the boundaries of both error sets
(and points inside them): every true position within rho of its estimate, every velocity error
in the ellipse grown by the wind's Lipschitz shift L rho. Ground truth for "touch during the
step" is the exact closest approach of two straight paths, computed here independently of
swarm_cov_env.orca.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, PositionErrorConfig, ShieldConfig, SwarmConfig, WindConfig
from swarm_cov_env.orca import orca_lines, safe_velocities
from swarm_cov_env.policies import LloydPolicy
from swarm_cov_env.position import THESIS_WIND_LIPSCHITZ, wind_lipschitz
from swarm_cov_env.wind import thesis_wind
from swarm_cov_env.wrappers import OrcaShield

finite = dict(allow_nan=False, allow_infinity=False)
SETTINGS = settings(max_examples=100, deadline=None)
BOX = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]])
K = 12  # boundary points per error set
ANGLES = 2 * np.pi * np.arange(K) / K
UNIT = np.column_stack((np.cos(ANGLES), np.sin(ANGLES)))
SCALES = np.array([1.0, 0.0])  # the boundary, and the centre


def error_points(S, delta):
    """Points of eps(S) + D(0, delta): the boundary (the sum of the two sets' support points for
    each outward normal, which is exactly the boundary of a Minkowski sum), scaled by SCALES."""
    h = np.sqrt(np.maximum(np.einsum("ki,ij,kj->k", UNIT, S, UNIT), 0.0))
    on_ellipse = np.where(h[:, None] > 0, (UNIT @ S) / np.where(h > 0, h, 1.0)[:, None], 0.0)
    boundary = on_ellipse + delta * UNIT
    return (SCALES[:, None, None] * boundary[None]).reshape(-1, 2)


def disc_points(rho):
    return (SCALES[:, None, None] * rho * UNIT[None]).reshape(-1, 2)


def min_gap(c, v, R, t_max):
    """min over t in [0, t_max] of ||c - v t|| - R, for arrays of c (m, 2) and v (m, 2)."""
    vv = np.einsum("ij,ij->i", v, v)
    t = np.where(vv > 0, np.clip(np.einsum("ij,ij->i", v, c) / np.where(vv > 0, vv, 1.0), 0.0, t_max), 0.0)
    return np.linalg.norm(c - v * t[:, None], axis=1) - R


def worst_pair_gap(xa, xb, va, vb, R, rho_a, rho_b, S_a, S_b, d_a, d_b, dt):
    """The smallest true gap of A and B during the step over every error combination."""
    za, zb = disc_points(rho_a), disc_points(rho_b)  # x = x_hat - zeta
    ea, eb = error_points(S_a, d_a), error_points(S_b, d_b)  # ground velocity v - e
    c = ((xb - zb)[:, None, :] - (xa - za)[None, :, :]).reshape(-1, 2)
    w = ((va - ea)[:, None, :] - (vb - eb)[None, :, :]).reshape(-1, 2)
    ci = np.repeat(np.arange(len(c)), len(w))
    wi = np.tile(np.arange(len(w)), len(c))
    return float(min_gap(c[ci], w[wi], R, dt).min())


def true_positions(x, rho, normals, offsets):
    """Candidate true positions: points of the disc D(x, rho) inside Q (the truth is in Q),
    with the extreme points of D ∩ Q: the disc's boundary points inside Q and the ends of the
    chords the edges cut from it."""
    pts = [x - disc_points(rho)]
    for m, b in zip(normals, offsets):
        s = b - m @ x  # distance of the edge line inside
        if abs(s) <= rho:
            foot = x + s * m
            half = np.sqrt(max(rho * rho - s * s, 0.0))
            t = np.array([-m[1], m[0]])
            pts.append(np.array([foot + half * t, foot - half * t]))
    pts = np.concatenate(pts)
    return pts[np.all(pts @ normals.T <= offsets + 1e-12, axis=1)]


def worst_area_excess(x, v, rho, S, delta, dt, normals, offsets):
    """max over errors of max_e (m_e . x_true_next - b_e): <= 0 means the true position stays in Q."""
    truth = true_positions(x, rho, normals, offsets)
    e = error_points(S, delta)
    nxt = truth[:, None, :] + dt * (v - e)[None, :, :]
    return float((nxt.reshape(-1, 2) @ normals.T - offsets).max())


@st.composite
def ellipse(draw, a_max=0.3):
    a1 = draw(st.floats(0, a_max, **finite))
    a2 = draw(st.floats(0, 1, **finite)) * a1
    th = draw(st.floats(0, np.pi, **finite))
    Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    S = Rm @ np.diag([a1 * a1, a2 * a2]) @ Rm.T
    return 0.5 * (S + S.T)


@st.composite
def scene(draw):
    """2-4 agents in a 3 x 3 box, close together but known to be apart, heading at each other
    half of the time."""
    n = draw(st.integers(2, 4))
    radii = np.array(draw(st.lists(st.floats(0.05, 0.3, **finite), min_size=n, max_size=n)))
    rho = np.array(draw(st.lists(st.floats(0.0, 0.1, **finite), min_size=n, max_size=n)))
    # A cluster: each agent next to an earlier one, its estimate a small gap beyond the grown
    # combined radius r_A + r_B + rho_A + rho_B, so that the lines bind.
    pts = [np.array([draw(st.floats(0.5, 2.5, **finite)), draw(st.floats(0.5, 2.5, **finite))])]
    for i in range(1, n):
        k = draw(st.integers(0, i - 1))
        a = draw(st.floats(0, 2 * np.pi, **finite))
        gap = draw(st.floats(1e-6, 0.2, **finite))
        d = radii[i] + radii[k] + rho[i] + rho[k] + gap
        pts.append(pts[k] + d * np.array([np.cos(a), np.sin(a)]))
    pts = np.array(pts)
    assume(np.all((pts > 0.05) & (pts < 2.95)))
    delta = np.array(draw(st.lists(st.floats(0.0, 0.2, **finite), min_size=n, max_size=n)))
    S = np.array([draw(ellipse()) for _ in range(n)])
    vmax = np.array(draw(st.lists(st.floats(0.5, 2.0, **finite), min_size=n, max_size=n)))
    centre = pts.mean(axis=0)
    toward = draw(st.booleans())
    prefs = []
    for i in range(n):
        if toward:
            d = centre - pts[i]
            prefs.append(d / max(np.linalg.norm(d), 1e-9) * vmax[i] * draw(st.floats(0.2, 1.0, **finite)))
        else:
            a, s = draw(st.floats(0, 2 * np.pi, **finite)), draw(st.floats(0, 1, **finite))
            prefs.append(vmax[i] * s * np.array([np.cos(a), np.sin(a)]))
    dt = draw(st.sampled_from([0.01, 0.05, 0.1, 0.3]))
    tau = dt * draw(st.sampled_from([1.0, 2.0, 5.0]))
    buffer = draw(st.sampled_from([0.0, 0.02]))
    R = radii[:, None] + radii[None] + rho[:, None] + rho[None]
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    assume(np.all(dist > R * (1 + 1e-6)))  # known apart (condition 9)
    return pts, radii, np.array(prefs), vmax, S, rho, delta, dt, tau, buffer


def check_step(pts, radii, v, S, rho, delta, dt, covered, area=BOX):
    """Every covered pair stays apart during the step and every covered agent's TRUE position
    stays in Q, over both error sets."""
    from swarm_cov_env.geometry import convex_polygon_halfplanes

    normals, offsets = convex_polygon_halfplanes(area)
    n = len(pts)
    for i in range(n):
        if covered[i]:
            assert worst_area_excess(pts[i], v[i], rho[i], S[i], delta[i], dt, normals, offsets) <= 1e-12
        for j in range(i + 1, n):
            if covered[i] and covered[j]:
                gap = worst_pair_gap(pts[i], pts[j], v[i], v[j], radii[i] + radii[j], rho[i], rho[j], S[i], S[j],
                                     delta[i], delta[j], dt)
                assert gap > 0, (i, j, gap)


@SETTINGS
@given(scene())
def test_no_true_contact_within_the_step_over_both_error_sets(sc):
    """Theorem of docs/safety.md section 8, first pass and joint repair: while the guarantee's
    conditions hold (no fallback, no saturation), no pair of TRUE positions touches during the
    step and every true position stays in Q, for every error in both sets."""
    pts, radii, prefs, vmax, S, rho, delta, dt, tau, buffer = sc
    res = safe_velocities(pts, radii, prefs, vmax, time_horizon=tau, time_step=dt, uncertainty=S, area=BOX,
                          safety_buffer=buffer, joint_repair=True, position_bounds=rho, extra_velocity_errors=delta)
    covered = ~(res.fallback | res.saturated)
    check_step(pts, radii, res.velocities, S, rho, delta, dt, covered)


@settings(max_examples=40, deadline=None)
@given(scene())
def test_joint_repair_rows_meet_the_position_aware_pair_constraint(sc):
    """Every repaired velocity pair meets (J) built with R + rho_A + rho_B and the grown support,
    the rows the theorem needs; and the brute-force check holds for it."""
    pts, radii, prefs, vmax, S, rho, delta, dt, tau, buffer = sc
    # Squeeze: everybody at full speed toward the centre, so that LPs are infeasible often.
    centre = pts.mean(axis=0)
    d = centre - pts
    prefs = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None] * vmax[:, None]
    res = safe_velocities(pts, radii, prefs, vmax, time_horizon=tau, time_step=dt, uncertainty=S, area=BOX,
                          safety_buffer=buffer, joint_repair=True, position_bounds=rho, extra_velocity_errors=delta)
    covered = ~(res.fallback | res.saturated)
    check_step(pts, radii, res.velocities, S, rho, delta, dt, covered)
    if res.repaired.any():
        lines = orca_lines(pts, radii, prefs, vmax, time_horizon=tau, time_step=dt, uncertainty=S,
                           position_bounds=rho, extra_velocity_errors=delta)
        v = res.velocities
        for i in np.flatnonzero(res.repaired):
            for k, j in enumerate(lines[i].others):
                if not covered[j] or (lines[i].redundant[k] and lines[j].redundant[list(lines[j].others).index(i)]):
                    continue
                n_ = lines[i].normal[k]
                rhs = 2 * (lines[i].point[k] - prefs[i]) @ n_ + (prefs[i] - prefs[j]) @ n_
                assert (v[i] - v[j]) @ n_ >= rhs - 1e-9 * (1 + abs(rhs))


def head_on(rho, delta=0.0, gap_over=1e-3):
    """Two agents of radius 0.2 whose estimates are R + rho_A + rho_B + gap_over apart, both
    heading at the other at full speed."""
    R = 0.4
    d = R + 2 * rho + gap_over
    pts = np.array([[1.0, 1.5], [1.0 + d, 1.5]])
    prefs = np.array([[1.0, 0.0], [-1.0, 0.0]])
    return pts, np.full(2, 0.2), prefs, np.ones(2), np.zeros((2, 2, 2)), np.full(2, rho), np.full(2, delta)


def test_a_shield_that_ignores_the_position_error_lets_the_true_pair_touch():
    """The test above can fail: without position bounds the same head-on pair gets velocities
    for which some true positions within rho of the estimates touch during the step."""
    pts, radii, prefs, vmax, S, rho, delta = head_on(rho=0.05, delta=0.0)
    dt = 0.1
    blind = safe_velocities(pts, radii, prefs, vmax, time_horizon=dt, time_step=dt, uncertainty=S)
    assert not blind.fallback.any()
    gap = worst_pair_gap(pts[0], pts[1], blind.velocities[0], blind.velocities[1], 0.4, rho[0], rho[1], S[0], S[1],
                         0.0, 0.0, dt)
    assert gap < 0
    aware = safe_velocities(pts, radii, prefs, vmax, time_horizon=dt, time_step=dt, uncertainty=S,
                            position_bounds=rho, extra_velocity_errors=delta)
    check_step(pts, radii, aware.velocities, S, rho, delta, dt, ~aware.fallback)


def test_the_wind_shift_term_is_needed():
    """Without the L rho disc a pair planned from estimates can touch under the wind read at
    the estimate (delta = 0 planned, delta > 0 real); with it it cannot."""
    pts, radii, prefs, vmax, S, rho, delta = head_on(rho=0.01, delta=0.3, gap_over=0.05)
    dt = 0.1
    short = safe_velocities(pts, radii, prefs, vmax, time_horizon=dt, time_step=dt, uncertainty=S, position_bounds=rho)
    gap = worst_pair_gap(pts[0], pts[1], short.velocities[0], short.velocities[1], 0.4, rho[0], rho[1], S[0], S[1],
                         delta[0], delta[1], dt)
    assert gap < 0
    full = safe_velocities(pts, radii, prefs, vmax, time_horizon=dt, time_step=dt, uncertainty=S, position_bounds=rho,
                           extra_velocity_errors=delta)
    check_step(pts, radii, full.velocities, S, rho, delta, dt, ~full.fallback)


def test_area_lines_keep_the_true_position_inside():
    """An agent next to the wall, driving into it: the area line with rho keeps every true
    position in Q; without rho some true position leaves Q."""
    pts = np.array([[2.95, 1.5]])
    prefs = np.array([[2.0, 0.0]])
    S = np.zeros((1, 2, 2))
    rho, delta = np.array([0.04]), np.array([0.1])
    from swarm_cov_env.geometry import convex_polygon_halfplanes

    normals, offsets = convex_polygon_halfplanes(BOX)
    blind = safe_velocities(pts, [0.05], prefs, [2.0], time_horizon=0.1, time_step=0.1, uncertainty=S, area=BOX)
    assert worst_area_excess(pts[0], blind.velocities[0], rho[0], S[0], delta[0], 0.1, normals, offsets) > 0
    aware = safe_velocities(pts, [0.05], prefs, [2.0], time_horizon=0.1, time_step=0.1, uncertainty=S, area=BOX,
                            position_bounds=rho, extra_velocity_errors=delta)
    assert not aware.saturated.any()
    assert worst_area_excess(pts[0], aware.velocities[0], rho[0], S[0], delta[0], 0.1, normals, offsets) <= 1e-12


def test_an_estimate_on_the_boundary_does_not_saturate():
    """Estimates projected onto the boundary: the truth is inside Q, so the area line asks only
    m . v <= -h - delta (not an inward speed of rho / dt), and the true position stays in Q."""
    from swarm_cov_env.geometry import convex_polygon_halfplanes

    normals, offsets = convex_polygon_halfplanes(BOX)
    pts = np.array([[3.0, 1.5], [3.0, 3.0]])  # on an edge, at a vertex
    prefs = np.array([[1.0, 0.0], [1.0, 1.0]])
    S = np.tile(np.diag([0.01, 0.0025]), (2, 1, 1))
    rho, delta = np.full(2, 0.05), np.full(2, 0.02)
    res = safe_velocities(pts, [0.05, 0.05], prefs, [1.0, 1.0], time_horizon=0.01, time_step=0.01, uncertainty=S,
                          area=BOX, position_bounds=rho, extra_velocity_errors=delta)
    assert not res.saturated.any() and not res.fallback.any()
    for i in range(2):
        assert worst_area_excess(pts[i], res.velocities[i], rho[i], S[i], delta[i], 0.01, normals, offsets) <= 1e-12


def test_zero_bounds_are_the_exact_shield_bit_for_bit():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0.3, 2.7, (6, 2))
    prefs = rng.uniform(-1, 1, (6, 2))
    kw = dict(time_horizon=0.03, time_step=0.01, area=BOX, safety_buffer=0.02, joint_repair=True)
    a = safe_velocities(pts, np.full(6, 0.05), prefs, np.ones(6), **kw)
    b = safe_velocities(pts, np.full(6, 0.05), prefs, np.ones(6), position_bounds=np.zeros(6),
                        extra_velocity_errors=np.zeros(6), **kw)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_bad_bounds_are_value_errors():
    pts = np.zeros((2, 2)) + [[0, 0], [1, 0]]
    kw = dict(time_horizon=0.1, time_step=0.1)
    with pytest.raises(ValueError, match="position_bounds must have shape"):
        safe_velocities(pts, [0.1, 0.1], np.zeros((2, 2)), [1, 1], position_bounds=[0.1], **kw)
    with pytest.raises(ValueError, match="extra_velocity_errors must be finite and >= 0"):
        safe_velocities(pts, [0.1, 0.1], np.zeros((2, 2)), [1, 1], extra_velocity_errors=[0.1, -1], **kw)


# --------------------------------------------------------------------------------------------
# The measurement model in the env
# --------------------------------------------------------------------------------------------


def gnss(radius=0.02, error="uniform", **kw):
    return scenarios.get("thesis_wind").replace(position_error=PositionErrorConfig(radius=radius, error=error, **kw),
                                                max_cycles=60)


def test_config_validation():
    with pytest.raises(ValueError, match="radius must be finite and >= 0"):
        PositionErrorConfig(radius=-0.1)
    with pytest.raises(ValueError, match="error must be one of"):
        PositionErrorConfig(radius=0.1, error="gaussian")
    with pytest.raises(ValueError, match="bias_mix must be in"):
        PositionErrorConfig(radius=0.1, bias_mix=1.5)
    with pytest.raises(ValueError, match="one per swarm"):
        scenarios.get("thesis").replace(position_error=PositionErrorConfig(radius=(0.1, 0.2, 0.3)))
    with pytest.raises(ValueError, match="must be None or a PositionErrorConfig"):
        scenarios.get("thesis").replace(position_error=0.1)
    assert EnvConfig(area=BOX, swarms=(SwarmConfig(2),)).position_error is None
    assert PositionErrorConfig(radius=[0.1, 0.2]).radius == (0.1, 0.2)


@pytest.mark.parametrize("error", ["uniform", "boundary", "adversarial"])
def test_estimates_stay_within_rho_and_inside_the_area(error):
    cfg = gnss(radius=(0.05, 0.02), error=error)
    env = msc.parallel_env(config=cfg)
    env.reset(seed=4)
    w = env.unwrapped.world
    rho = np.where(w.swarm_ids == 0, 0.05, 0.02)
    pol = LloydPolicy(env)
    obs, _ = env.reset(seed=4)
    for _ in range(30):
        err = np.linalg.norm(w.position_errors, axis=1)
        assert np.all(err <= rho * (1 + 1e-12))
        assert np.all(w.area_normals @ w.position_estimates.T <= w.area_offsets[:, None] + 1e-12)
        if error != "uniform":  # on the circle, unless the projection onto Q moved it
            inside = np.all(w.area_normals @ (w.positions + w.position_errors).T <= w.area_offsets[:, None], axis=0)
            np.testing.assert_allclose(err[inside], rho[inside], rtol=1e-12)
        if error == "adversarial":  # the true position lies toward the nearest other agent
            from swarm_cov_env.wind import nearest_other_directions

            g = nearest_other_directions(w.positions)
            np.testing.assert_allclose(-w.position_errors, rho[:, None] * g, atol=1e-12)
        obs, *_ = env.step(pol(obs))


def test_what_the_agents_know_is_estimated_and_the_state_is_true():
    env = msc.parallel_env(config=gnss(radius=0.05))
    obs, infos = env.reset(seed=2)
    obs, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    base = env.unwrapped
    w = base.world
    lay = dict(base.observation_layout)
    assert not np.array_equal(w.position_estimates, w.positions)
    for i, a in enumerate(base.possible_agents):
        o = obs[a]
        np.testing.assert_array_equal(o[lay["position"]], w.position_estimates[i].astype(np.float32))
        np.testing.assert_array_equal(
            o[lay["centroid_offset"]], (w.estimate_cell_centroids[i] - w.position_estimates[i]).astype(np.float32))
        np.testing.assert_array_equal(o[lay["cell_mass"]], np.float32(w.estimate_cell_masses[i]))
        np.testing.assert_array_equal(infos[a]["position"], w.positions[i])
        np.testing.assert_array_equal(infos[a]["position_estimate"], w.position_estimates[i])
        rel = o[lay["neighbor0"]][:2]
        others = np.delete(np.arange(len(w.positions)), i)
        diffs = (w.position_estimates[others] - w.position_estimates[i]).astype(np.float32)
        assert any(np.array_equal(rel, d) for d in diffs)
    np.testing.assert_array_equal(base.state()[: 2 * w.n_agents], w.positions.ravel().astype(np.float32))
    # The wind is read at the estimate; the physics uses the wind at the true position.
    np.testing.assert_array_equal(w.wind_at_estimates, thesis_wind(w.position_estimates))
    np.testing.assert_array_equal(w.wind_estimates, w.wind_at_estimates + w.measurement_errors)
    np.testing.assert_array_equal(w.true_wind, thesis_wind(w.positions))
    shift = np.linalg.norm(w.wind_at_estimates - w.true_wind, axis=1)
    assert np.all(shift <= THESIS_WIND_LIPSCHITZ * 0.05 * (1 + 1e-9))


def test_off_draws_nothing_and_on_is_deterministic():
    cfg = scenarios.get("thesis_wind").replace(max_cycles=20)
    a = msc.parallel_env(config=cfg)
    a.reset(seed=1)
    assert a.unwrapped.world.position_estimates is a.unwrapped.world.positions
    b1, b2 = msc.parallel_env(config=gnss()), msc.parallel_env(config=gnss())
    for e in (b1, b2):
        e.reset(seed=1)
        for _ in range(10):
            e.step({x: np.full(2, 0.3, np.float32) for x in e.agents})
    assert np.array_equal(b1.unwrapped.world.position_estimates, b2.unwrapped.world.position_estimates)


def test_thesis_wind_lipschitz_constant_is_exact():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 8, (2000, 2)), rng.uniform(0, 8, (2000, 2))
    ratio = np.linalg.norm(thesis_wind(x) - thesis_wind(y), axis=1) / np.linalg.norm(x - y, axis=1)
    assert ratio.max() <= THESIS_WIND_LIPSCHITZ * (1 + 1e-12)
    along = np.linalg.norm(thesis_wind([[1.0, 1.0]]) - thesis_wind([[2.0, 2.0]])) / math.sqrt(2)
    assert along == pytest.approx(THESIS_WIND_LIPSCHITZ, rel=1e-12)
    assert wind_lipschitz(WindConfig(field="uniform", velocity=(0.3, 0.1))) == 0.0
    assert wind_lipschitz(WindConfig(field=lambda p, t: np.zeros_like(p))) == math.inf


def test_callable_wind_without_a_lipschitz_bound_voids_the_guarantee():
    field = lambda p, t: 0.1 * np.ones_like(p)  # noqa: E731
    base = scenarios.get("thesis").replace(wind=WindConfig(field=field, max_speed=0.2), max_cycles=5)
    unknown = base.replace(position_error=PositionErrorConfig(radius=0.01))
    with pytest.warns(UserWarning, match="Lipschitz"):
        env = OrcaShield(msc.parallel_env(config=unknown))
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert not infos["swarm0_0"]["shield"]["guarantee_holds"]
    known = base.replace(position_error=PositionErrorConfig(radius=0.01, wind_lipschitz=0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = OrcaShield(msc.parallel_env(config=known))
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert infos["swarm0_0"]["shield"]["guarantee_holds"]


def test_default_buffer_grows_by_twice_the_largest_pair_bound():
    env = OrcaShield(msc.parallel_env(config=gnss(radius=(0.03, 0.01))))
    assert env.safety_buffer == pytest.approx(2 * 1.0 * 0.01 + 2 * (0.03 + 0.03))
    assert OrcaShield(msc.parallel_env(config=gnss(radius=0.03)), safety_buffer=0.01).safety_buffer == 0.01
    assert OrcaShield(msc.parallel_env(config=gnss()), account_position_error=False).safety_buffer == 0.02


@pytest.mark.parametrize("error", ["uniform", "boundary", "adversarial"])
def test_shielded_lloyd_keeps_true_positions_apart(error):
    cfg = scenarios.get("thesis_wind_gnss").replace(
        position_error=PositionErrorConfig(radius=0.01, error=error), max_cycles=400)
    env = OrcaShield(msc.parallel_env(config=cfg))
    obs, _ = env.reset(seed=5)
    pol = LloydPolicy(env.unwrapped)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
    base = env.unwrapped
    assert base.metrics["collisions"] == 0 and base.metrics["min_separation"] > 0
    assert env.shield_metrics["guarantee_violated_steps"] == 0
    blind = OrcaShield(msc.parallel_env(config=cfg), account_position_error=False)
    blind.reset(seed=5)
    _, _, _, _, infos = blind.step({a: np.zeros(2, np.float32) for a in blind.agents})
    assert not infos["swarm0_0"]["shield"]["guarantee_holds"]  # it says that it ignores them


def test_model_mode_and_thesis_shield_run_with_position_error():
    cfg = gnss(radius=0.01)
    for config in (ShieldConfig(others="model"), ShieldConfig.thesis()):
        env = OrcaShield(msc.parallel_env(config=cfg), config)
        obs, _ = env.reset(seed=1)
        pol = LloydPolicy(env.unwrapped)
        while env.agents:
            obs, *_ = env.step(pol(obs))
        assert env.unwrapped.metrics["collisions"] == 0


def test_drawn_starts_keep_the_distance_the_guarantee_needs():
    """With a position error, drawn starts are more than r_A + r_B + 2 (rho_A + rho_B) apart, so
    every pair's estimates are known to be apart and the guarantee holds from the first step
    (crowded start regions, rho = 0.03: with only r_A + r_B the first steps were often void)."""
    import dataclasses

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env import scenarios
    from swarm_cov_env.config import PositionErrorConfig
    from swarm_cov_env.policies import LloydPolicy
    from swarm_cov_env.wrappers import OrcaShield

    base = scenarios.get("thesis_montecarlo_wind")
    small = ((1.0, 0.4), (3.4, 0.4), (3.4, 2.4), (1.0, 2.4))  # both swarms crowded into one corner
    swarms = tuple(dataclasses.replace(s, start_region=small) for s in base.swarms)
    config = dataclasses.replace(base, swarms=swarms, position_error=PositionErrorConfig(radius=0.03))
    env = OrcaShield(msc.parallel_env(config=config))
    radii = env.unwrapped.world.radii
    rho = env.unwrapped.world.position_radii
    policy = LloydPolicy(env)
    closest = np.inf
    for seed in range(40):
        obs, infos = env.reset(seed=seed)
        x = np.array([infos[a]["position"] for a in env.possible_agents])
        gaps = np.linalg.norm(x[:, None] - x[None], axis=-1) - (radii + 2 * rho)[:, None] - (radii + 2 * rho)[None]
        np.fill_diagonal(gaps, np.inf)
        assert gaps.min() > 0, seed
        closest = min(closest, gaps.min() / (2 * rho.max()))
        for _ in range(3):
            obs, _, _, _, infos = env.step(policy(obs))
            assert all(info["shield"]["guarantee_holds"] for info in infos.values()), seed
    assert closest < 2.0  # the regions are crowded: some pair starts within a few rho of the bound
