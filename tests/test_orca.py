"""ORCA shield (swarm_cov_env.orca): geometry, LP optimality, hard lines, culling, validation.

Ground truth is independent of the code under test: brute-force enumeration for the LP,
convex 1-D minimisation and dense boundary sampling for the velocity obstacle.
"""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from swarm_cov_env import orca
from swarm_cov_env.orca import (
    actuator_lines,
    area_lines,
    exact_cull_radius,
    in_velocity_obstacle,
    orca_half_plane,
    orca_lines,
    safe_velocities,
    velocity_obstacle_boundary_point,
)
from swarm_cov_env.orca.lp import solve_agent

# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def brute_force_nearest(points, dirs, radius, target, shift):
    """Nearest point to target in D(0, radius) ∩ {normal . (v - point) >= -shift}, or None.

    Enumerates every candidate an optimum can be: the (clipped) target, its projection on each
    line, every line-line intersection, every line-circle intersection and the radial
    projection of the target on the circle. ``shift`` > 0 loosens every line, < 0 tightens it.
    """
    points = np.asarray(points, float).reshape(-1, 2)
    dirs = np.asarray(dirs, float).reshape(-1, 2)
    normals = np.column_stack((-dirs[:, 1], dirs[:, 0]))
    points = points - shift * normals
    tol = 1e-11 * (1.0 + np.abs(points).max()) if len(points) else 0.0
    target = np.asarray(target, float)
    cands = [target]
    tn = np.linalg.norm(target)
    if tn > 0:
        cands.append(target * radius / tn)
    for p, e in zip(points, dirs):
        cands.append(p + ((target - p) @ e) * e)
        # line-circle: |p + t e|^2 = r^2
        b = p @ e
        disc = b * b - (p @ p - radius * radius)
        if disc >= 0:
            s = np.sqrt(disc)
            cands.extend([p + (-b - s) * e, p + (-b + s) * e])
    for k in range(len(points)):
        for m in range(k + 1, len(points)):
            A = np.array([dirs[k], -dirs[m]]).T
            if abs(np.linalg.det(A)) < 1e-14:
                continue
            t = np.linalg.solve(A, points[m] - points[k])
            cands.append(points[k] + t[0] * dirs[k])
    cands = np.array(cands)
    ok = np.linalg.norm(cands, axis=1) <= radius * (1 + 1e-10)
    if len(points):
        viol = np.einsum("ij,kj->ik", cands, normals) - np.sum(normals * points, axis=1)[None, :]
        ok &= (viol >= -tol).all(axis=1)
    if not ok.any():
        return None
    feas = cands[ok]
    return feas[np.argmin(np.linalg.norm(feas - target, axis=1))]


def random_psd(rng, n, max_axis):
    S = np.empty((n, 2, 2))
    for i in range(n):
        a1, a2 = rng.uniform(0, max_axis, 2)
        th = rng.uniform(0, np.pi)
        Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        S[i] = Rm @ np.diag([a1 * a1, a2 * a2]) @ Rm.T
        S[i] = 0.5 * (S[i] + S[i].T)
    return S


def random_scene(rng, n, box=3.0, overlap_ok=False):
    radii = rng.uniform(0.1, 0.4, n)
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, box, 2)
        k = len(pos)
        if overlap_ok or all(np.linalg.norm(p - q) > radii[k] + radii[m] for m, q in enumerate(pos)):
            pos.append(p)
    speeds = rng.uniform(0.5, 2.0, n)
    prefs = rng.normal(size=(n, 2)) * speeds[:, None] * rng.uniform(0.2, 1.5, (n, 1))
    return np.array(pos), radii, prefs, speeds


def vo_distance_outside(c, v, R, tau):
    """dist(v, VO) for v outside VO: VO is a union of discs D(c s, R s), s = 1/t >= 1/tau,
    and |v - c s| - R s is convex in s."""
    f = lambda s: np.linalg.norm(v - c * s) - R * s
    hi = 1.0 / tau
    # f grows linearly for large s (|c| > R); bracket generously.
    upper = hi + 10.0 * (np.linalg.norm(v) + 1.0) / max(np.linalg.norm(c) - R, 1e-9)
    res = minimize_scalar(f, bounds=(hi, upper), method="bounded", options={"xatol": 1e-13})
    return min(res.fun, f(hi))


def vo_boundary_samples(c, R, tau, n_arc=20000, n_leg=20000, leg_len=50.0):
    """Dense samples of the boundary of VO^tau: the cut-off arc facing the origin and legs."""
    c = np.asarray(c, float)
    dist = np.linalg.norm(c)
    leg = np.sqrt(dist * dist - R * R)
    centre = c / tau
    pts = []
    for s in (1.0, -1.0):
        e = np.array([c[0] * leg - s * c[1] * R, s * c[0] * R + c[1] * leg]) / dist**2
        ts = np.linspace(leg / tau, leg / tau + leg_len, n_leg)
        pts.append(ts[:, None] * e[None, :])
    # arc between the two tangent points, on the side facing the origin
    tang = [pts[0][0] - centre, pts[1][0] - centre]
    a0, a1 = (np.arctan2(t[1], t[0]) for t in tang)
    back = np.arctan2(-c[1], -c[0])
    # choose the arc from a0 to a1 that contains the direction -c
    def on_arc(a, lo, hi):
        return ((a - lo) % (2 * np.pi)) <= ((hi - lo) % (2 * np.pi))
    lo, hi = (a0, a1) if on_arc(back, a0, a1) else (a1, a0)
    span = (hi - lo) % (2 * np.pi)
    angs = lo + np.linspace(0, span, n_arc)
    pts.append(centre + (R / tau) * np.column_stack((np.cos(angs), np.sin(angs))))
    return np.vstack(pts)


# --------------------------------------------------------------------------------------------
# velocity obstacle geometry
# --------------------------------------------------------------------------------------------


def test_example_3_2_corrected_second_case():
    """Differs from the thesis: it projects on a leg (0.0553 away); the cut-off circle is nearer (0.0365)."""
    v_a = np.array([6.0, 6.0]) / np.hypot(6, 6) * 0.1
    v_b = np.array([-6.0, 5.0]) / np.hypot(6, 5) * 0.1
    c = np.array([0.8364, 0.7658])
    p, n, branch = velocity_obstacle_boundary_point(c, v_a - v_b, 1.0, 2.0)
    assert branch == "cutoff"
    assert np.linalg.norm(p - (v_a - v_b)) == pytest.approx(0.0365, abs=1e-4)
    samples = vo_boundary_samples(c, 1.0, 2.0)
    assert np.linalg.norm(samples - (v_a - v_b), axis=1).min() == pytest.approx(0.03654, abs=1e-4)


def test_boundary_point_matches_convex_distance_outside():
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(400):
        c = rng.normal(size=2) * rng.uniform(0.3, 5)
        R = rng.uniform(0.05, 0.95) * np.linalg.norm(c)
        tau = rng.choice([0.05, 0.5, 1.0, 2.0, 5.0])
        v = rng.normal(size=2) * rng.uniform(0.1, 3) * np.linalg.norm(c) / tau
        if in_velocity_obstacle(v, c, R, tau):
            continue
        p, n, _ = velocity_obstacle_boundary_point(c, v, R, tau)
        d = p - v
        truth = vo_distance_outside(c, v, R, tau)
        assert np.linalg.norm(d) == pytest.approx(truth, rel=1e-7, abs=1e-9)
        # Outside: d points into VO, against the outward normal.
        assert d @ n <= 1e-12 * max(1, np.linalg.norm(d))
        assert np.linalg.norm(n) == pytest.approx(1.0)
        # p lies on the boundary: just outside along n is free, just inside is in VO.
        eps = 1e-7 * max(1.0, np.linalg.norm(p))
        assert not in_velocity_obstacle(p + eps * n, c, R, tau)
        assert in_velocity_obstacle(p - eps * n, c, R, tau)
        checked += 1
    assert checked > 200


def test_boundary_point_matches_dense_boundary_sampling():
    rng = np.random.default_rng(2)
    for _ in range(60):
        c = rng.normal(size=2) * rng.uniform(0.5, 3)
        R = rng.uniform(0.1, 0.9) * np.linalg.norm(c)
        tau = rng.choice([0.5, 1.0, 2.0])
        # v both inside and outside VO, near it
        v = c / tau * rng.uniform(0.2, 2.0) + rng.normal(size=2) * R / tau
        p, n, branch = velocity_obstacle_boundary_point(c, v, R, tau)
        samples = vo_boundary_samples(c, R, tau)
        dists = np.linalg.norm(samples - v, axis=1)
        k = np.argmin(dists)
        # Sampling resolution: arc step ~ 2 pi R / tau / 20000, leg step 50 / 20000.
        res = max(2 * np.pi * R / tau / 20000, 50 / 20000)
        assert np.linalg.norm(p - v) == pytest.approx(dists[k], abs=res)
        assert np.linalg.norm(p - samples[k]) < 10 * res + 1e-3 * np.linalg.norm(p - v)
        inside = in_velocity_obstacle(v, c, R, tau)
        d = p - v
        if np.linalg.norm(d) > 1e-9:
            # Inside: d points outward (along n); outside: against n.
            assert (d @ n > 0) == inside


def test_overlap_branch_uses_time_step_disc():
    c = np.array([0.3, 0.0])  # R = 0.4: overlapping
    v = np.array([0.1, 0.2])
    dt = 0.1
    w, n = orca_half_plane(c, v, 0.4, 2.0, time_step=dt)
    centre = c / dt
    expected_n = (v - centre) / np.linalg.norm(v - centre)
    np.testing.assert_allclose(n, expected_n)
    np.testing.assert_allclose(v + w, centre + 0.4 / dt * expected_n)
    with pytest.raises(ValueError, match="time_step"):
        orca_half_plane(c, v, 0.4, 2.0)
    with pytest.raises(ValueError, match="overlapping"):
        velocity_obstacle_boundary_point(c, v, 0.4, 2.0)


def test_inside_inflated_radius_not_overlap_branch():
    """R_true < ||c|| <= R_inflated: a radius just below ||c||, not the time-step disc."""
    R = 0.4
    c = np.array([R * (1 + 5e-9), 0.0])
    lines = orca_lines(np.array([[0, 0], c]), np.array([0.2, 0.2]), np.zeros((2, 2)),
                       np.ones(2), time_horizon=1.0, time_step=0.01, radius_margin=1e-8)
    assert lines[0].branch[0] != 3 and lines[1].branch[0] != 3
    lines = orca_lines(np.array([[0, 0], c * 0.99]), np.array([0.2, 0.2]), np.zeros((2, 2)),
                       np.ones(2), time_horizon=1.0, time_step=0.01)
    assert lines[0].branch[0] == 3


def test_coincident_agents_are_pushed_apart_antisymmetrically():
    pos = np.array([[1.0, 1.0], [1.0, 1.0]])
    lines = orca_lines(pos, np.array([0.2, 0.2]), np.zeros((2, 2)), np.ones(2),
                       time_horizon=1.0, time_step=0.1)
    np.testing.assert_allclose(lines[0].normal[0], -lines[1].normal[0])
    res = safe_velocities(pos, np.array([0.2, 0.2]), np.zeros((2, 2)), np.ones(2),
                          time_horizon=1.0, time_step=0.1)
    assert np.all(np.isfinite(res.velocities))


def test_zero_uncertainty_is_plain_orca_exactly():
    rng = np.random.default_rng(3)
    for _ in range(20):
        pos, radii, prefs, speeds = random_scene(rng, 8)
        kw = dict(time_horizon=1.0, time_step=0.05)
        plain = safe_velocities(pos, radii, prefs, speeds, **kw)
        zero = safe_velocities(pos, radii, prefs, speeds, uncertainty=np.zeros((8, 2, 2)), **kw)
        for a, b in zip(plain, zero):
            np.testing.assert_array_equal(a, b)
    # and the half-plane: w = d = p - v_AB with support_sum 0
    c, v = np.array([2.0, 1.0]), np.array([0.5, 0.3])
    w, n = orca_half_plane(c, v, 0.5, 2.0)
    p, n2, _ = velocity_obstacle_boundary_point(c, v, 0.5, 2.0)
    np.testing.assert_array_equal(w, p - v)
    np.testing.assert_array_equal(n, n2)


def test_uncertainty_shifts_line_by_half_the_support_sum():
    c, v = np.array([2.0, 1.0]), np.array([0.5, 0.3])
    w0, n = orca_half_plane(c, v, 0.5, 2.0)
    S_a = np.array([[0.02, 0.005], [0.005, 0.01]])
    S_b = np.array([[0.01, 0.0], [0.0, 0.03]])
    h = orca.ellipse_support(S_a, n) + orca.ellipse_support(S_b, n)
    w, n1 = orca_half_plane(c, v, 0.5, 2.0, support_sum=h)
    np.testing.assert_allclose(w, w0 + h * n)  # (4.38)
    lines = orca_lines(np.array([[0, 0], c]), np.array([0.25, 0.25]),
                       np.array([v, [0, 0]]), np.ones(2), time_horizon=2.0, time_step=0.1,
                       uncertainty=np.array([S_a, S_b]), radius_margin=0.0)
    np.testing.assert_allclose(lines[0].point[0], v + w / 2, atol=1e-15)


# --------------------------------------------------------------------------------------------
# the LP against brute force
# --------------------------------------------------------------------------------------------


def _agent_lines(i, pos, radii, prefs, speeds, kw, S=None, area=None, act=None):
    lines = orca_lines(pos, radii, prefs, speeds, uncertainty=S, **kw)[i]
    P, E = [lines.point], [lines.direction]
    hard_P, hard_E = [], []
    if area is not None:
        ap, ae = area_lines(area, pos[i], kw["time_step"], None if S is None else S[i])
        hard_P.append(ap)
        hard_E.append(ae)
    if act is not None:
        cp, ce = actuator_lines(act[0][i], act[1][i], 16)
        hard_P.append(cp)
        hard_E.append(ce)
    hp = np.vstack(hard_P) if hard_P else np.zeros((0, 2))
    he = np.vstack(hard_E) if hard_E else np.zeros((0, 2))
    return np.vstack(P), np.vstack(E), hp, he


@pytest.mark.parametrize("with_unc", [False, True])
@pytest.mark.parametrize("with_hard", [False, True])
def test_lp_matches_brute_force(with_unc, with_hard):
    rng = np.random.default_rng(10 + 2 * with_unc + with_hard)
    n_feasible = n_infeasible = 0
    for trial in range(60):
        n = int(rng.integers(2, 8))
        pos, radii, prefs, speeds = random_scene(rng, n, box=2.5)
        kw = dict(time_horizon=float(rng.choice([0.1, 1.0, 3.0])), time_step=0.05)
        S = random_psd(rng, n, 0.15) if with_unc else None
        area = act = None
        if with_hard:
            lo, hi = pos.min(0) - 0.3, pos.max(0) + 0.3
            area = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
            act = (rng.normal(size=(n, 2)) * 0.3, rng.uniform(0.8, 2.5, n))
        res = safe_velocities(pos, radii, prefs, speeds, uncertainty=S, area=area,
                              actuator_centers=None if act is None else act[0],
                              max_thrusts=None if act is None else act[1], **kw)
        for i in range(n):
            P, E, hp, he = _agent_lines(i, pos, radii, prefs, speeds, kw, S, area, act)
            allP, allE = np.vstack([hp, P]), np.vstack([he, E])
            if len(hp):
                hard_ok = brute_force_nearest(hp, he, speeds[i], prefs[i], 1e-9)
                if hard_ok is None:
                    assert res.saturated[i]
                    continue
            pref_kept = False
            if act is not None:
                # v_pref inside the EXACT actuator disc and every other line is returned as is;
                # the inscribed polygon (16 actuator lines, last among the hard lines) only
                # applies once the LP must move v.
                keeps = brute_force_nearest(np.vstack([hp[:-16], P]), np.vstack([he[:-16], E]),
                                            speeds[i], prefs[i], 0.0)
                pref_kept = (np.linalg.norm(prefs[i] - act[0][i]) <= act[1][i] and keeps is not None
                             and np.array_equal(keeps, prefs[i]))
            tight = brute_force_nearest(allP, allE, speeds[i], prefs[i], -1e-8)
            loose = brute_force_nearest(allP, allE, speeds[i], prefs[i], 1e-8)
            if pref_kept:
                assert not res.fallback[i] and not res.saturated[i]
                np.testing.assert_array_equal(res.velocities[i], prefs[i])
                n_feasible += 1
            elif tight is not None:
                assert not res.fallback[i] and not res.saturated[i]
                assert res.max_violation[i] == 0.0
                exact = brute_force_nearest(allP, allE, speeds[i], prefs[i], 0.0)
                np.testing.assert_allclose(res.velocities[i], exact, atol=1e-9)
                n_feasible += 1
            elif loose is None:
                assert res.fallback[i]
                assert res.max_violation[i] > 0
                n_infeasible += 1
            assert np.hypot(*res.velocities[i]) <= speeds[i] * (1 + 1e-12)
    assert n_feasible > 50
    assert n_infeasible > 5 or not with_unc


def test_lp_on_random_lines_matches_brute_force():
    """Private LP on arbitrary random lines (not only ORCA-shaped ones)."""
    rng = np.random.default_rng(5)
    buf = np.empty((64, 4))
    proj = np.empty((64, 4))
    n_feas = n_infeas = 0
    for _ in range(3000):
        m = int(rng.integers(0, 7))
        radius = rng.uniform(0.5, 2)
        ang = rng.uniform(0, 2 * np.pi, m)
        E = np.column_stack((np.cos(ang), np.sin(ang)))
        P = rng.normal(size=(m, 2)) * rng.uniform(0.1, 2.0)
        target = rng.normal(size=2) * 1.5
        lines = np.hstack([P, E])
        buf[:m] = lines
        x, y, fb, sat = solve_agent(buf, 0, 0, m, radius, target[0], target[1], proj, 0.0, 0.0, -1.0)
        assert not sat
        tight = brute_force_nearest(P, E, radius, target, -1e-9)
        loose = brute_force_nearest(P, E, radius, target, 1e-9)
        if tight is not None:
            assert not fb
            exact = brute_force_nearest(P, E, radius, target, 0.0)
            np.testing.assert_allclose([x, y], exact, atol=1e-9)
            n_feas += 1
        elif loose is None:
            assert fb
            n_infeas += 1
    assert n_feas > 1000 and n_infeas > 300


def test_no_constraints_returns_preferred_velocity():
    pos = np.array([[0.0, 0.0], [100.0, 0.0]])
    prefs = np.array([[0.3, 0.1], [-0.2, 0.4]])
    res = safe_velocities(pos, np.full(2, 0.2), prefs, np.ones(2), time_horizon=1.0, time_step=0.1)
    np.testing.assert_array_equal(res.velocities, prefs)
    assert (res.n_neighbors == 0).all()
    # too fast: clipped to the speed disc
    res = safe_velocities(pos, np.full(2, 0.2), prefs * 10, np.ones(2), time_horizon=1.0, time_step=0.1)
    np.testing.assert_allclose(np.hypot(*res.velocities.T), 1.0)


def test_fallback_never_relaxes_area_or_actuator_lines():
    rng = np.random.default_rng(7)
    area = np.array([[0, 0], [4, 0], [4, 4], [0, 4.0]])
    n_fb = 0
    for _ in range(40):
        n = 12
        pos, radii, prefs, speeds = random_scene(rng, n, box=3.0)
        pos += 0.5
        # everyone rushes to the centre: many infeasible LPs
        prefs = (2.0 - pos) * rng.uniform(1, 3, (n, 1))
        S = random_psd(rng, n, 0.05)
        centers = rng.normal(size=(n, 2)) * 0.1
        limits = np.full(n, 2.5)
        dt = 0.05
        res = safe_velocities(pos, radii, prefs, speeds, time_horizon=2.0, time_step=dt,
                              uncertainty=S, area=area, actuator_centers=centers,
                              max_thrusts=limits)
        assert np.all(np.isfinite(res.velocities))
        for i in np.flatnonzero(res.fallback & ~res.saturated):
            n_fb += 1
            ap, ae = area_lines(area, pos[i], dt, S[i])
            cp, ce = actuator_lines(centers[i], limits[i])
            for P, E in ((ap, ae), (cp, ce)):
                normals = np.column_stack((-E[:, 1], E[:, 0]))
                slack = np.einsum("ij,ij->i", normals, res.velocities[i] - P)
                assert slack.min() >= -1e-9
            assert np.linalg.norm(res.velocities[i] - centers[i]) <= limits[i] * (1 + 1e-12)
    assert n_fb > 10


# --------------------------------------------------------------------------------------------
# area lines and saturation
# --------------------------------------------------------------------------------------------

THESIS_AREA = np.array([(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)], float)


def _edges(area):
    e1, e2 = area[1] - area[0], area[2] - area[1]
    ccw = area if e1[0] * e2[1] - e1[1] * e2[0] > 0 else area[::-1]
    e = np.roll(ccw, -1, axis=0) - ccw
    m = np.column_stack((e[:, 1], -e[:, 0])) / np.linalg.norm(e, axis=1)[:, None]
    return m, np.einsum("ij,ij->i", m, ccw)


@pytest.mark.parametrize("area", [THESIS_AREA, THESIS_AREA[::-1]])
def test_area_lines_keep_centre_inside_for_worst_wind_error(area):
    rng = np.random.default_rng(11)
    m, b = _edges(area)
    dt = 0.1
    for _ in range(30):
        n = 10
        # agents near the boundary, heading outward fast
        pos = []
        while len(pos) < n:
            p = rng.uniform(0, 8, 2)
            slack = b - m @ p
            if slack.min() > 0.25 and slack.min() < 0.6:
                if all(np.linalg.norm(p - q) > 0.3 for q in pos):
                    pos.append(p)
        pos = np.array(pos)
        prefs = rng.normal(size=(n, 2)) * 5
        speeds = np.full(n, 5.0)
        S = random_psd(rng, n, 0.5)
        res = safe_velocities(pos, np.full(n, 0.1), prefs, speeds, time_horizon=dt,
                              time_step=dt, uncertainty=S, area=area)
        for i in range(n):
            if res.saturated[i]:
                continue
            # worst error per edge: xi = -S m / h(m), ground velocity v - xi
            for k in range(len(m)):
                h = np.sqrt(m[k] @ S[i] @ m[k])
                xi = -S[i] @ m[k] / h if h > 0 else np.zeros(2)
                x_next = pos[i] + dt * (res.velocities[i] - xi)
                assert m[k] @ x_next <= b[k] + 1e-12
            for _ in range(20):
                z = rng.normal(size=2)
                z /= np.linalg.norm(z)
                xi = np.linalg.cholesky(S[i] + 1e-15 * np.eye(2)) @ z * rng.uniform(0, 1)
                x_next = pos[i] + dt * (res.velocities[i] - xi)
                assert (m @ x_next <= b + 1e-12).all()


def test_saturation_area_first_then_actuator_never_nan():
    area = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    pos = np.array([[5.0, 0.5], [0.5, 0.5], [0.5, 0.9]])  # agent 0 is far outside
    prefs = np.zeros((3, 2))
    speeds = np.ones(3)
    centers = np.array([[0, 0], [30.0, 0], [0, 0]])  # agent 1's actuator disc is unreachable
    limits = np.array([0.5, 0.5, 0.5])
    res = safe_velocities(pos, np.full(3, 0.05), prefs, speeds, time_horizon=0.1,
                          time_step=0.1, area=area, actuator_centers=centers,
                          max_thrusts=limits)
    assert np.all(np.isfinite(res.velocities))
    assert res.saturated.tolist() == [True, True, False]
    # agent 0: area first: heads back inside as fast as allowed (toward -x)
    np.testing.assert_allclose(res.velocities[0], [-1.0, 0.0], atol=1e-6)
    # agent 1: the area is satisfiable, the actuator is not: stays in the area, as close to
    # the actuator disc (toward +x) as the speed disc and the area allow
    m, b = _edges(area)
    x_next = pos[1] + 0.1 * res.velocities[1]
    assert (m @ x_next <= b + 1e-12).all()
    assert res.velocities[1][0] > 0.99
    # agent 2 satisfies all hard lines
    assert np.linalg.norm(res.velocities[2] - centers[2]) <= 0.5


def test_actuator_polygon_bounds_the_command():
    rng = np.random.default_rng(12)
    for sides in (8, 16, 32):
        pos, radii, prefs, speeds = random_scene(rng, 10)
        centers = rng.normal(size=(10, 2)) * 0.2
        limits = rng.uniform(0.3, 1.0, 10)
        res = safe_velocities(pos, radii, prefs * 3, speeds, time_horizon=1.0, time_step=0.05,
                              actuator_centers=centers, max_thrusts=limits,
                              actuator_sides=sides)
        ok = ~res.saturated
        u = np.linalg.norm(res.velocities - centers, axis=1)
        assert (u[ok] <= limits[ok]).all()


# --------------------------------------------------------------------------------------------
# culling
# --------------------------------------------------------------------------------------------


def crowded(rng, n, packing=0.35, r=0.3):
    side = np.sqrt(n * np.pi * r * r / packing)
    pos = rng.uniform(0, side, (n, 2))  # overlaps allowed: all branches
    th = rng.uniform(0, 2 * np.pi, n)
    prefs = np.column_stack((np.cos(th), np.sin(th))) * rng.uniform(0, 1.2, (n, 1))
    return pos, np.full(n, r) * rng.uniform(0.7, 1.3, n), prefs, rng.uniform(0.5, 1.5, n)


@pytest.mark.parametrize("seed", range(6))
def test_exact_culling_is_bitwise_all_pairs(seed):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(70, 300))
    pos, radii, prefs, speeds = crowded(rng, n)
    kw = dict(time_horizon=float(rng.choice([0.05, 0.5, 2.0])), time_step=0.05)
    if seed % 2:
        kw["uncertainty"] = random_psd(rng, n, 0.1)
        kw["others_pref_velocities"] = prefs + rng.normal(size=(n, 2)) * 0.1
    if seed % 3 == 0:
        lo, hi = pos.min(0) - 0.1, pos.max(0) + 0.1
        kw["area"] = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
        kw["actuator_centers"] = rng.normal(size=(n, 2)) * 0.1
        kw["max_thrusts"] = np.full(n, 1.5)
    grid = safe_velocities(pos, radii, prefs, speeds, candidate_search="grid", **kw)
    allp = safe_velocities(pos, radii, prefs, speeds, candidate_search="all_pairs", **kw)
    auto = safe_velocities(pos, radii, prefs, speeds, **kw)
    for a, b, c in zip(grid, allp, auto):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    assert grid.dropped_pairs.shape == (0, 2)
    assert grid.fallback.any()  # crowded enough to exercise LP3


def test_exact_grid_beyond_its_work_arrays_is_still_all_pairs():
    """More waiting lines per agent than the exact pass's work arrays hold (they grow), and the
    per-thread scratch reused for a smaller and then a larger crowd: still all pairs, bit for
    bit."""
    from swarm_cov_env.orca.driver import WORK_ROWS

    rng = np.random.default_rng(77)
    for n, tau in ((160, 20.0), (90, 2.0), (240, 20.0)):
        pos, radii, prefs, speeds = crowded(rng, n, packing=0.5)
        kw = dict(time_horizon=tau, time_step=0.05)
        grid = safe_velocities(pos, radii, prefs, speeds, candidate_search="grid", **kw)
        allp = safe_velocities(pos, radii, prefs, speeds, candidate_search="all_pairs", **kw)
        for a, b in zip(grid, allp):
            np.testing.assert_array_equal(a, b)
        if tau > 2.0:
            assert grid.n_neighbors.mean() > 2 * WORK_ROWS  # half of them waited: the arrays grew


def test_far_pairs_give_lines_containing_the_speed_disc():
    """The proof of exact_cull_radius, checked: gap > rho => half-plane ⊇ D(0, v_max)."""
    rng = np.random.default_rng(13)
    hits = 0
    for _ in range(200):
        n = 6
        pos = rng.uniform(0, 30, (n, 2))
        radii = rng.uniform(0.1, 1.0, n)
        prefs = rng.normal(size=(n, 2))
        speeds = rng.uniform(0.2, 2, n)
        S = random_psd(rng, n, 0.3)
        tau = float(rng.uniform(0.2, 3))
        lines = orca_lines(pos, radii, prefs, speeds, time_horizon=tau, time_step=0.05,
                           uncertainty=S)
        a1 = np.sqrt(np.linalg.eigvalsh(S).max())
        P = np.linalg.norm(prefs, axis=1).max()
        rho = exact_cull_radius(speeds.max(), P, a1, tau)
        for i in range(n):
            for k, j in enumerate(lines[i].others):
                gap = np.linalg.norm(pos[j] - pos[i]) - radii[i] - radii[j]
                if gap > rho:
                    hits += 1
                    q = lines[i].point[k]
                    nrm = lines[i].normal[k]
                    assert q @ nrm <= -speeds[i]  # min over the disc of (v - q).n >= 0
                    assert lines[i].redundant[k]
    assert hits > 100


def _brute_neighbors(pos, radii, speeds, nd, mn, tau, a1):
    n = len(pos)
    dropped = set()
    kept = {}
    for i in range(n):
        d2 = np.sum((pos - pos[i]) ** 2, axis=1)
        cand = [j for j in range(n) if j != i and d2[j] < nd * nd]
        cand.sort(key=lambda j: (d2[j], j))
        kept[i] = cand[:mn]
        for j in range(n):
            if j == i or j in kept[i]:
                continue
            gap = np.sqrt(d2[j]) - radii[i] - radii[j]
            if gap <= tau * (speeds[i] + speeds[j] + a1[i] + a1[j]):
                dropped.add((i, j))
    return kept, dropped


@pytest.mark.parametrize("seed", range(4))
def test_neighbor_limits_report_dropped_pairs(seed):
    rng = np.random.default_rng(200 + seed)
    n = int(rng.integers(20, 120))
    pos, radii, prefs, speeds = crowded(rng, n)
    tau = 1.0
    S = random_psd(rng, n, 0.1) if seed % 2 else None
    a1 = np.zeros(n) if S is None else np.sqrt(np.linalg.eigvalsh(S).max(axis=1))
    nd, mn = float(rng.uniform(0.8, 3)), int(rng.integers(0, 8))
    if seed == 2:
        nd = np.inf  # only max_neighbors given
    if seed == 3:
        mn = n  # only neighbor_dist given
    res = safe_velocities(pos, radii, prefs, speeds, time_horizon=tau, time_step=0.05,
                          uncertainty=S, neighbor_dist=None if seed == 2 else nd,
                          max_neighbors=None if seed == 3 else mn)
    kept, dropped = _brute_neighbors(pos, radii, speeds, nd, mn, tau, a1)
    got = {tuple(map(int, row)) for row in res.dropped_pairs}
    assert got == dropped
    assert len(got) == len(res.dropped_pairs)  # no duplicates
    assert [tuple(r) for r in res.dropped_pairs.tolist()] == sorted(dropped)  # rows sorted
    assert (res.n_neighbors <= np.array([len(kept[i]) for i in range(n)])).all()
    # with generous limits nothing that matters is dropped and the answer is exact
    big = safe_velocities(pos, radii, prefs, speeds, time_horizon=tau, time_step=0.05,
                          uncertainty=S, neighbor_dist=1e9, max_neighbors=n)
    exact = safe_velocities(pos, radii, prefs, speeds, time_horizon=tau, time_step=0.05,
                            uncertainty=S)
    assert big.dropped_pairs.shape == (0, 2)
    ok = ~exact.fallback
    np.testing.assert_array_equal(big.fallback, exact.fallback)
    np.testing.assert_allclose(big.velocities[ok], exact.velocities[ok], atol=1e-9)


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------

GOOD = dict(
    positions=np.array([[0.0, 0.0], [1.0, 0.0]]),
    radii=np.array([0.2, 0.2]),
    pref_velocities=np.array([[0.5, 0.0], [-0.5, 0.0]]),
    max_speeds=np.array([1.0, 1.0]),
)


def _call(**over):
    args = {**GOOD, **{k: v for k, v in over.items() if k in GOOD}}
    kw = {"time_horizon": 1.0, "time_step": 0.1}
    kw.update({k: v for k, v in over.items() if k not in GOOD})
    return safe_velocities(args["positions"], args["radii"], args["pref_velocities"],
                           args["max_speeds"], **kw)


@pytest.mark.parametrize(
    "over, match",
    [
        (dict(positions=np.array([[0.0, np.nan], [1.0, 0.0]])), "positions must be finite"),
        (dict(positions=np.zeros((2, 3))), r"positions must have shape \(n, 2\)"),
        (dict(radii=np.array([0.2])), r"radii must have shape \(2,\)"),
        (dict(radii=np.array([0.2, -0.1])), "radii must be >= 0"),
        (dict(radii=np.array([0.2, np.inf])), "radii must be finite"),
        (dict(pref_velocities=np.array([[np.inf, 0], [0, 0]])), "pref_velocities must be finite"),
        (dict(pref_velocities=np.zeros((3, 2))), r"pref_velocities must have shape \(2, 2\)"),
        (dict(max_speeds=np.array([1.0, 0.0])), "max_speeds must be > 0"),
        (dict(time_horizon=0.0), "time_horizon must be finite and > 0"),
        (dict(time_horizon=-1.0), "time_horizon"),
        (dict(time_step=np.nan), "time_step must be finite and > 0"),
        (dict(radius_margin=1e-6), r"radius_margin must lie in \[0, 1e-7\]"),
        (dict(radius_margin=-1e-9), "radius_margin"),
        (dict(uncertainty=np.array([[[1, 0.1], [0, 1]]] * 2)), "symmetric"),
        (dict(uncertainty=np.array([[[1, 2], [2, 1]]] * 2, float)), "positive semi-definite"),
        (dict(uncertainty=np.array([[[-1, 0], [0, 1]]] * 2, float)), "positive semi-definite"),
        (dict(uncertainty=np.zeros((2, 3))), r"uncertainty must have shape \(2, 2, 2\)"),
        (dict(area=np.array([[0, 0], [1, 0], [2, 0.0]])), "degenerate"),
        (dict(area=np.array([[0, 0], [1, 0.0]])), "at least 3 vertices"),
        (dict(area=np.array([[0, 0], [2, 0], [1, 0.3], [2, 2], [0, 2.0]])), "convex"),
        (dict(area=np.array([[0, 0], [2, 0], [0, 2], [2, 2.0]])), "degenerate|convex"),  # bow-tie
        (dict(area=np.array([[1, 0], [0.2, 0.6], [0.7, -0.9], [0.7, 0.9], [0.2, -0.6]])), "convex"),
        (dict(area=np.array([[0, 0], [1, np.nan], [0, 1.0]])), "area must be finite"),
        (dict(actuator_centers=np.zeros((2, 2))), "given together"),
        (dict(actuator_centers=np.zeros((2, 2)), max_thrusts=np.array([1.0, -1])), "max_thrusts must be >= 0"),
        (dict(actuator_centers=np.zeros((2, 2)), max_thrusts=np.ones(2), actuator_sides=2), "actuator_sides"),
        (dict(others_pref_velocities=np.zeros((1, 2))), "others_pref_velocities must have shape"),
        (dict(neighbor_dist=-1.0), "neighbor_dist must be > 0"),
        (dict(max_neighbors=2.5), "max_neighbors must be an integer"),
        (dict(candidate_search="kdtree"), "candidate_search"),
    ],
)
def test_bad_inputs_raise_informative_value_errors(over, match):
    with pytest.raises(ValueError, match=match):
        _call(**over)


def test_actuator_limits_is_a_deprecated_alias_of_max_thrusts():
    centers = np.zeros((2, 2))
    new = _call(actuator_centers=centers, max_thrusts=np.full(2, 0.3))
    with pytest.warns(DeprecationWarning, match="max_thrusts"):
        old = _call(actuator_centers=centers, actuator_limits=np.full(2, 0.3))
    for a, b in zip(new, old):
        np.testing.assert_array_equal(a, b)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="not both"):
        _call(actuator_centers=centers, max_thrusts=np.ones(2), actuator_limits=np.ones(2))


def test_validate_false_skips_value_checks_but_not_shapes():
    res = _call(radii=np.array([0.2, -0.1]), validate=False)
    assert res.velocities.shape == (2, 2)
    with pytest.raises(ValueError, match="shape"):
        _call(positions=np.zeros((2, 3)), validate=False)


def test_time_horizon_shorter_than_step_is_allowed():
    res = _call(time_horizon=0.01, time_step=0.1)
    assert np.all(np.isfinite(res.velocities))


def test_result_types_and_shapes():
    res = _call(area=THESIS_AREA - 0.5)
    assert res.velocities.dtype == np.float64 and res.velocities.shape == (2, 2)
    assert res.fallback.dtype == bool and res.saturated.dtype == bool
    assert res.n_neighbors.dtype == np.int64
    assert res.dropped_pairs.shape == (0, 2)
    empty = safe_velocities(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0),
                            time_horizon=1.0, time_step=0.1)
    assert empty.velocities.shape == (0, 2)
    one = safe_velocities(np.zeros((1, 2)), np.ones(1), np.ones((1, 2)), np.ones(1) * 3,
                          time_horizon=1.0, time_step=0.1)
    np.testing.assert_array_equal(one.velocities, [[1.0, 1.0]])


def test_dropped_pair_report_survives_buffer_overflow():
    """More than 64 n dropped pairs: the report is redone in two exact passes."""
    rng = np.random.default_rng(300)
    n = 120
    pos = rng.uniform(0, 10, (n, 2))
    radii, speeds = np.full(n, 0.1), np.ones(n)
    res = safe_velocities(pos, radii, rng.normal(size=(n, 2)), speeds, time_horizon=100.0,
                          time_step=0.1, neighbor_dist=0.5, max_neighbors=2)
    _, dropped = _brute_neighbors(pos, radii, speeds, 0.5, 2, 100.0, np.zeros(n))
    assert len(dropped) > 64 * n
    assert [tuple(r) for r in res.dropped_pairs.tolist()] == sorted(dropped)


def test_closest_approach_and_vo_membership_edge_cases():
    c = np.array([2.0, 0.0])
    assert orca.closest_approach_time(c, np.array([1.0, 0.0]), 5.0) == 2.0
    assert orca.closest_approach_time(c, np.array([1.0, 0.0]), 1.0) == 1.0
    assert orca.closest_approach_time(c, np.array([-1.0, 0.0]), 1.0) == 0.0
    assert orca.closest_approach_time(c, np.zeros(2), 1.0) == 0.0
    # just reaching contact at t = tau counts (closed discs, t in (0, tau])
    assert in_velocity_obstacle(np.array([1.0, 0.0]), c, 1.0, 1.0)
    assert not in_velocity_obstacle(np.array([1.0, 0.0]), c, 1.0, 1.0 - 1e-9)
    # touching now and separating: t = 0 is excluded
    assert not in_velocity_obstacle(np.array([-1.0, 0.0]), np.array([1.0, 0.0]), 1.0, 1.0)
    # overlapping now: in VO whatever the velocity
    assert in_velocity_obstacle(np.array([-5.0, 0.0]), np.array([0.5, 0.0]), 1.0, 1.0)


def test_read_only_inputs_are_accepted():
    pos = GOOD["positions"].copy()
    pos.flags.writeable = False
    res = safe_velocities(pos, GOOD["radii"], GOOD["pref_velocities"], GOOD["max_speeds"],
                          time_horizon=1.0, time_step=0.1)
    ref = _call()
    np.testing.assert_array_equal(res.velocities, ref.velocities)


@pytest.mark.parametrize("seed", range(3))
def test_extreme_inputs_never_give_nan(seed):
    """Coincident agents, agents outside the area, huge/tiny horizons and steps, huge winds."""
    rng = np.random.default_rng(400 + seed)
    for _ in range(40):
        n = int(rng.integers(1, 12))
        scale = 10.0 ** rng.uniform(-3, 3)
        pos = rng.uniform(-1, 1, (n, 2)) * scale
        if n > 1:
            pos[1] = pos[0]  # coincident pair
        radii = rng.uniform(0, 0.5, n) * scale
        prefs = rng.normal(size=(n, 2)) * 10.0 ** rng.uniform(-3, 3)
        if n > 1:
            prefs[1] = prefs[0]
        speeds = 10.0 ** rng.uniform(-3, 2, n)
        kw = dict(time_horizon=10.0 ** rng.uniform(-4, 4), time_step=10.0 ** rng.uniform(-4, 1))
        area = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]) * scale * rng.uniform(0.1, 2)
        S = random_psd(rng, n, 10.0 ** rng.uniform(-3, 1))
        centers = rng.normal(size=(n, 2)) * 10.0 ** rng.uniform(-2, 2)
        limits = 10.0 ** rng.uniform(-3, 1, n)
        for extra in ({}, dict(area=area, uncertainty=S, actuator_centers=centers,
                               max_thrusts=limits),
                      dict(neighbor_dist=scale, max_neighbors=2, uncertainty=S)):
            res = safe_velocities(pos, radii, prefs, speeds, **kw, **extra)
            assert np.all(np.isfinite(res.velocities))
            assert np.all(np.isfinite(res.max_violation))
            assert (np.hypot(*res.velocities.T) <= speeds * (1 + 1e-10)).all()


def test_fallback_stays_in_speed_disc_with_nearly_parallel_bisectors():
    """Regression: RVO2's LP1 (dot^2 + r^2 - |p|^2 with far bisector points) left the disc by
    5e-6 relative here; parametrising from the foot point keeps it to rounding."""
    pos = np.array([
        [0.002888833677688742, -0.001570538125737722], [0.002888833677688742, -0.001570538125737722],
        [0.0025397289458277215, 0.0010294725638737587], [-0.00257175015258688, 0.003394716760334143],
        [-0.004311483001427296, 0.0002842475080384636], [-0.004194889859750237, 0.0058478305283553],
        [0.0010258085248492296, 0.004599144349594152], [0.003210188986898173, -0.005123970744016286],
        [0.00472662248632293, 0.003824077550262683], [0.0016578742923253384, -0.003676967169187217],
        [-0.0037740954851875103, 0.003914816389083232]])
    radii = np.array([0.0005216317242956557, 0.002364831220907885, 0.0023660194204168823,
                      0.002083027250451557, 0.002180150727407984, 0.00018053129559225214,
                      0.0005159935038252293, 0.0006390083302878126, 0.0026766722967858205,
                      0.0024081039568860374, 0.0010194088008512372])
    prefs = np.array([
        [0.021408551771220835, 0.02393107640494131], [0.021408551771220835, 0.02393107640494131],
        [0.022338028960073253, -0.05763190461508984], [-0.000788897802109355, 0.0003359312420965349],
        [0.05272345396430778, -0.031684106007647934], [0.006399184116918177, 0.024667123372599933],
        [-0.060927523596074624, 0.033837341280631233], [0.004603766928888026, -0.05194748753859361],
        [-0.015765439759797505, -0.08679585456065253], [0.007255621002563921, 0.006498454901002335],
        [0.03984246069788843, 0.02948908308778724]])
    speeds = np.array([0.9546001520133859, 0.3289677048600652, 0.4067567011025173,
                       0.3344592357596982, 0.007267844630314205, 0.048973014025046814,
                       0.4835684474364939, 0.2505205995783415, 0.0264191640590931,
                       0.00661075006743355, 0.032343552597774126])
    res = safe_velocities(pos, radii, prefs, speeds, time_horizon=79.30181333527523,
                          time_step=0.16798663797474406)
    assert res.fallback[9]
    assert (np.hypot(*res.velocities.T) <= speeds * (1 + 1e-12)).all()


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_velocities_on_the_area_lines_never_carry_a_centre_out_by_rounding(scale):
    """Agents exactly on edges and at vertices, wanting to leave at full speed: the Euler step
    x + dt v of the shield's velocity passes the world's own strict wall test (m . x > b) in
    every case: the area lines keep a rounding margin (AREA_MARGIN)."""
    from swarm_cov_env.geometry import as_convex_polygon, convex_polygon_halfplanes

    rng = np.random.default_rng(int(scale * 1000) % 997)
    crossed = checked = 0
    for _ in range(150):
        k = int(rng.integers(3, 8))
        angles = np.sort(rng.uniform(0, 2 * np.pi, k))
        area = as_convex_polygon(scale * np.column_stack((np.cos(angles), np.sin(angles))) + scale * rng.normal(size=2))
        normals, offsets = convex_polygon_halfplanes(area)
        n = 6
        edge = rng.integers(0, len(area), n)
        t = rng.choice([0.0, 1.0, rng.uniform()], size=n)
        pos = area[edge] + t[:, None] * (area[(edge + 1) % len(area)] - area[edge])
        pos[0] = area[0]  # a vertex
        outward = pos - area.mean(axis=0)
        vmax = np.full(n, scale * rng.uniform(0.5, 2.0))
        prefs = vmax[:, None] * outward / np.linalg.norm(outward, axis=1, keepdims=True)
        dt = float(rng.choice([0.01, 0.1, 0.37]))
        res = safe_velocities(pos, np.full(n, 1e-9 * scale), prefs, vmax, time_horizon=dt, time_step=dt, area=area)
        end = pos + dt * res.velocities
        checked += n
        crossed += int((normals @ end.T > offsets[:, None]).any(axis=0).sum())
    assert checked == 150 * 6 and crossed == 0
