"""The joint repair kernel (swarm_cov_env.orca.repair): brute-force safety of repaired velocities
on random jams, a head-on jam it must repair, a wedge it must report, and small invariants."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_cov_env.geometry import as_convex_polygon, convex_polygon_halfplanes
from swarm_cov_env.orca.repair import SOLVERS, repair_jointly
from swarm_cov_env.orca import area_lines, safe_velocities

DT = 0.01


def first_pass(x, radii, prefs, vmax, *, v_hat=None, umax=None, **kw):
    if v_hat is not None:
        kw["actuator_centers"] = v_hat
        try:
            return safe_velocities(x, radii, prefs, vmax, max_thrusts=umax, **kw)
        except TypeError:  # before the actuator_limits -> max_thrusts rename
            return safe_velocities(x, radii, prefs, vmax, actuator_limits=umax, **kw)
    return safe_velocities(x, radii, prefs, vmax, **kw)


def ellipse_boundary(S, k=64):
    """k points on the boundary of {z : z^T S^-1 z <= 1}: S^(1/2) times the unit circle."""
    w, V = np.linalg.eigh(S)
    half = V @ np.diag(np.sqrt(np.maximum(w, 0.0))) @ V.T
    t = 2 * np.pi * np.arange(k) / k
    return np.column_stack((np.cos(t), np.sin(t))) @ half.T


def worst_clearance(xa, xb, va, vb, Sa, Sb, R, tau):
    """Smallest ||x_B(t) - x_A(t)|| - R over t in [0, tau], over 64 x 64 boundary wind errors.

    The realised ground velocity is v - xi (4.44)-(4.45), xi on the ellipse's boundary."""
    ea, eb = ellipse_boundary(Sa), ellipse_boundary(Sb)
    w = (va - ea)[:, None, :] - (vb - eb)[None, :, :]  # d/dt (x_A - x_B)
    c = xb - xa
    ww = np.einsum("abk,abk->ab", w, w)
    t = np.clip(np.einsum("abk,k->ab", w, c) / np.maximum(ww, 1e-300), 0.0, tau)
    gap = c[None, None, :] - t[..., None] * w
    return float(np.sqrt(np.einsum("abk,abk->ab", gap, gap)).min() - R)


def jam(seed, n, buffer_factor):
    """n agents packed around a point, walls close, prefs at full speed into the crowd."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.1, 0.3, n)
    x = np.zeros((n, 2))
    k = 1
    while k < n:
        j = rng.integers(k)
        a = rng.uniform(0, 2 * np.pi)
        p = x[j] + (radii[j] + radii[k] + rng.uniform(1e-4, 0.03)) * np.array([np.cos(a), np.sin(a)])
        d = np.linalg.norm(x[:k] - p, axis=1)
        if np.all(d > (radii[:k] + radii[k]) * (1 + 1e-6) + 1e-5):
            x[k] = p
            k += 1
    lo, hi = x.min(axis=0) - rng.uniform(0, 0.03, 2), x.max(axis=0) + rng.uniform(0, 0.03, 2)
    area = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    vmax = rng.uniform(0.5, 1.5, n)
    if rng.random() < 0.5:
        target = np.broadcast_to(x.mean(axis=0), x.shape)
    else:
        target = x[(np.arange(n) + rng.integers(1, n)) % n]
    d = target - x
    prefs = vmax[:, None] * d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    v_hat = rng.uniform(-0.4, 0.4, (n, 2))
    umax = vmax + np.linalg.norm(v_hat, axis=1) + 0.01
    tight = rng.random(n) < 0.2
    umax[tight] = rng.uniform(0.3, 1.0, tight.sum())  # some agents cannot hold every velocity
    S = np.zeros((n, 2, 2))
    for i in range(n):
        a1, a2 = rng.uniform(0, 0.02), rng.uniform(0, 0.01)
        th = rng.uniform(0, np.pi)
        Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        S[i] = Rm @ np.diag([a1 * a1, a2 * a2]) @ Rm.T
    buffer = buffer_factor * float(vmax.max()) * DT
    return x, radii, prefs, vmax, v_hat, umax, S, area, buffer


def check_result(x, radii, prefs, vmax, v_hat, umax, S, area, first, rep, tau):
    void = rep.fallback | first.saturated | (first.fallback & ~rep.repaired)
    v = rep.velocities
    n = len(x)
    for a in range(n):
        for b in range(a + 1, n):
            if void[a] or void[b] or not (rep.repaired[a] or rep.repaired[b]):
                continue
            R = radii[a] + radii[b]
            assert np.linalg.norm(x[b] - x[a]) > R
            clear = worst_clearance(x[a], x[b], v[a], v[b], S[a], S[b], R, tau)
            assert clear > 0, (a, b, clear)
    m, off = convex_polygon_halfplanes(as_convex_polygon(area))
    for i in np.flatnonzero(rep.repaired):
        assert v[i] @ v[i] <= vmax[i] ** 2
        assert np.linalg.norm(v[i] - v_hat[i]) <= umax[i]
        end = x[i] + DT * (v[i] - ellipse_boundary(S[i]))  # the Euler step under every error
        assert np.all(end @ m.T <= off + 1e-12)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 7), tau_factor=st.sampled_from([1.0, 3.0]),
       buffer_factor=st.sampled_from([0.0, 2.0]), soft=st.sampled_from(["hard_first", "penalty"]),
       solver=st.sampled_from(SOLVERS))
def test_repaired_jams_are_safe_under_every_wind_error(seed, n, tau_factor, buffer_factor, soft, solver):
    x, radii, prefs, vmax, v_hat, umax, S, area, buffer = jam(seed, n, buffer_factor)
    tau = tau_factor * DT
    kw = dict(time_horizon=tau, time_step=DT, uncertainty=S, area=area, safety_buffer=buffer)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
    rep = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated,
                         actuator_centers=v_hat, max_thrusts=umax, fixed=first.saturated, soft=soft, solver=solver,
                         **kw)
    # Agents outside every cluster keep the first pass bit for bit.
    outside = rep.cluster < 0
    np.testing.assert_array_equal(rep.velocities[outside], first.velocities[outside])
    assert not (rep.fallback & ~first.fallback).any()
    check_result(x, radii, prefs, vmax, v_hat, umax, S, area, first, rep, tau)


def head_on_pinned():
    """A is pushed toward B by a wind its thrust cannot beat; B comes head on. A's half-plane
    asks for v_A,x <= 0.1 but its actuator disc gives v_A,x >= 0.3: A's LP is infeasible. B
    can back off at 0.1, which the joint problem finds."""
    r, gap = 0.2, 0.002
    x = np.array([[0.0, 0.0], [2 * r + gap, 0.0]])
    radii = np.array([r, r])
    prefs = np.array([[0.8, 0.0], [-1.0, 0.0]])
    vmax = np.ones(2)
    v_hat = np.array([[0.8, 0.0], [0.0, 0.0]])
    umax = np.array([0.5, 2.0])
    return x, radii, prefs, vmax, v_hat, umax


@pytest.mark.parametrize("soft", ["hard_first", "penalty"])
def test_head_on_jam_is_repaired(soft):
    x, radii, prefs, vmax, v_hat, umax = head_on_pinned()
    kw = dict(time_horizon=DT, time_step=DT)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
    assert first.fallback[0] and not first.saturated.any()
    # The per-agent fallback touches: the pair closes more than its gap within the step.
    assert worst_clearance(x[0], x[1], *first.velocities, np.zeros((2, 2)), np.zeros((2, 2)), 0.4, DT) < 0
    rep = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback,
                         actuator_centers=v_hat, max_thrusts=umax, soft=soft, **kw)
    assert rep.repaired.all() and not rep.fallback.any()
    assert list(rep.cluster_sizes) == [2]
    v = rep.velocities
    assert np.linalg.norm(v[0] - v_hat[0]) <= umax[0]
    assert v[1, 0] >= 0.1 - 1e-6  # B backs off: the joint problem gave it the whole responsibility
    assert worst_clearance(x[0], x[1], v[0], v[1], np.zeros((2, 2)), np.zeros((2, 2)), 0.4, DT) > 0


def test_wedged_pair_reports_fallback():
    """Two agents in the two bottom corners of a strip just wider than their combined radius.
    The area lines force each inward by its ellipse support h = 0.01 (so they close at 0.02) and
    the wind errors may close another 0.02: 4e-4 per step against a gap of 1e-4. No velocities
    are safe, so the hard joint problem is infeasible and the fallback stays."""
    r = 0.2
    gap = 1e-4
    x = np.array([[0.0, 0.0], [2 * r + gap, 0.0]])
    area = np.array([[0.0, 0.0], [2 * r + gap, 0.0], [2 * r + gap, 3.0], [0.0, 3.0]])
    S = np.tile(np.eye(2) * 0.01**2, (2, 1, 1))
    prefs = np.array([[1.0, 0.0], [-1.0, 0.0]])
    vmax = np.ones(2)
    kw = dict(time_horizon=DT, time_step=DT, uncertainty=S, area=area)
    first = first_pass(x, np.full(2, r), prefs, vmax, **kw)
    assert first.fallback.any() and not first.saturated.any()
    rep = repair_jointly(x, np.full(2, r), prefs, vmax, first.velocities, first.fallback, **kw)
    assert not rep.repaired.any()
    np.testing.assert_array_equal(rep.fallback, first.fallback)
    np.testing.assert_array_equal(rep.velocities, first.velocities)


def test_nothing_infeasible_returns_the_first_pass():
    x, radii, prefs, vmax, v_hat, umax = head_on_pinned()
    v = np.array([[0.1, 0.2], [0.3, 0.4]])
    rep = repair_jointly(x, radii, prefs, vmax, v, np.zeros(2, bool), time_horizon=DT, time_step=DT)
    np.testing.assert_array_equal(rep.velocities, v)
    assert not rep.repaired.any() and not rep.fallback.any() and len(rep.cluster_sizes) == 0


def test_far_agents_stay_out_of_the_cluster():
    x, radii, prefs, vmax, v_hat, umax = head_on_pinned()
    x = np.vstack((x, [[5.0, 5.0], [5.0, 6.0]]))
    radii, vmax = np.r_[radii, 0.2, 0.2], np.r_[vmax, 1.0, 1.0]
    prefs = np.vstack((prefs, [[0.0, 1.0], [0.0, -1.0]]))
    v_hat, umax = np.vstack((v_hat, np.zeros((2, 2)))), np.r_[umax, 2.0, 2.0]
    kw = dict(time_horizon=DT, time_step=DT)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
    rep = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback,
                         actuator_centers=v_hat, max_thrusts=umax, **kw)
    assert list(rep.cluster) == [0, 0, -1, -1]
    np.testing.assert_array_equal(rep.velocities[2:], first.velocities[2:])


def test_area_rows_match_orca_area_lines():
    area = np.array([[1, 0], [6, 0], [8, 5], [5, 8], [0, 4]], float)
    m, off = convex_polygon_halfplanes(as_convex_polygon(area[::-1]))  # clockwise input is re-oriented
    x = np.array([2.0, 3.0])
    S = np.array([[2e-4, 5e-5], [5e-5, 1e-4]])
    h = np.sqrt(np.einsum("ki,ij,kj->k", m, S, m))
    step_speed = 1.7
    point, direction = area_lines(area, x, DT, S, step_speed=step_speed)
    normal = np.column_stack((-direction[:, 1], direction[:, 0]))  # inward: permitted side
    room = 1e-12 * (np.abs(off) + np.abs(m[:, 0] * x[0]) + np.abs(m[:, 1] * x[1]) + DT * step_speed)
    for mk, ok in zip(-normal, point):
        k = int(np.argmin(np.linalg.norm(m - mk, axis=1)))
        np.testing.assert_allclose(m[k], mk, atol=1e-12)
        np.testing.assert_allclose((off[k] - m[k] @ x - room[k]) / DT - h[k], mk @ ok, rtol=1e-14)
        assert mk @ ok < (off[k] - m[k] @ x) / DT - h[k]  # the rounding room is really there


def pinned_with_slow_backer(scale, slack):
    """head_on_pinned scaled by ``scale`` (lengths and speeds), with B's speed limit just above
    the 0.1 it needs to back off: safe velocities exist with ``slack`` (relative) to spare."""
    x, radii, prefs, vmax, v_hat, umax = head_on_pinned()
    vb = 0.1 * (1.0 + slack)
    vmax = np.array([1.0, vb])
    prefs = prefs * np.array([[1.0], [vb]])
    return x * scale, radii * scale, prefs * scale, vmax * scale, v_hat * scale, umax * scale


@pytest.mark.parametrize("scale", [1e-4, 1e-3, 1.0, 1e3])
def test_repair_is_scale_invariant(scale):
    """The joint problem is solved in units of the cluster's v_max: the same jam at any length and
    speed scale is repaired alike. With absolute margins a jam scaled by 1e-3 needed 0.3 % of
    slack (1e-4: 3 %) to be repaired, and reported a fallback where safe velocities existed."""
    kw = dict(time_horizon=DT, time_step=DT, joint_repair=True)
    x, radii, prefs, vmax, v_hat, umax = pinned_with_slow_backer(scale, 1e-4)
    res = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
    assert res.repaired.all() and not res.fallback.any()
    ref = first_pass(*pinned_with_slow_backer(1.0, 1e-4)[:4], v_hat=pinned_with_slow_backer(1.0, 1e-4)[4],
                     umax=pinned_with_slow_backer(1.0, 1e-4)[5], **kw)
    np.testing.assert_allclose(res.velocities / scale, ref.velocities, rtol=0, atol=1e-6)
    v = res.velocities
    assert worst_clearance(x[0], x[1], v[0], v[1], np.zeros((2, 2)), np.zeros((2, 2)), radii.sum(), DT) > 0


@pytest.mark.parametrize("tau_factor", [5.0, 20.0])
def test_long_horizon_jam_is_repaired_over_the_step(tau_factor):
    """The wedged pair with a gap of 1e-3: the area lines and the wind errors close it by at most
    4e-4 per step, so velocities safe for the step exist, but (J) over tau = 5 or 20 dt asks the
    pair to close by less than 1e-3 over tau, which the walls forbid. The last tier solves (J)
    over the step's own horizon dt (condition 1 is tau >= dt), so the pair is repaired, not
    reported as a fallback; before, it kept the fallback."""
    r, gap = 0.2, 1e-3
    x = np.array([[0.0, 0.0], [2 * r + gap, 0.0]])
    area = np.array([[0.0, 0.0], [2 * r + gap, 0.0], [2 * r + gap, 3.0], [0.0, 3.0]])
    S = np.tile(np.eye(2) * 0.01**2, (2, 1, 1))
    prefs = np.array([[1.0, 0.0], [-1.0, 0.0]])
    radii, vmax = np.full(2, r), np.ones(2)
    kw = dict(time_horizon=tau_factor * DT, time_step=DT, uncertainty=S, area=area)
    first = first_pass(x, radii, prefs, vmax, **kw)
    assert first.fallback.all() and not first.saturated.any()
    rep = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback, **kw)
    assert rep.repaired.all() and not rep.fallback.any()
    assert list(rep.horizon_shortened) == [True]
    v = rep.velocities
    assert worst_clearance(x[0], x[1], v[0], v[1], S[0], S[1], 2 * r, DT) > 0  # safe for the step
    m, off = convex_polygon_halfplanes(as_convex_polygon(area))
    for i in range(2):
        assert np.all((x[i] + DT * (v[i] - ellipse_boundary(S[i]))) @ m.T <= off + 1e-12)
    # Through safe_velocities: repaired, so the wrapper reports the guarantee.
    res = safe_velocities(x, radii, prefs, vmax, joint_repair=True, **kw)
    assert res.repaired.all() and not res.fallback.any()


def test_short_horizon_tier_is_not_used_when_tau_is_dt():
    """With tau = dt there is no shorter horizon: the wedged pair of gap 1e-4 stays a fallback."""
    r, gap = 0.2, 1e-4
    x = np.array([[0.0, 0.0], [2 * r + gap, 0.0]])
    area = np.array([[0.0, 0.0], [2 * r + gap, 0.0], [2 * r + gap, 3.0], [0.0, 3.0]])
    S = np.tile(np.eye(2) * 0.01**2, (2, 1, 1))
    kw = dict(time_horizon=DT, time_step=DT, uncertainty=S, area=area)
    prefs = np.array([[1.0, 0.0], [-1.0, 0.0]])
    first = first_pass(x, np.full(2, r), prefs, np.ones(2), **kw)
    rep = repair_jointly(x, np.full(2, r), prefs, np.ones(2), first.velocities, first.fallback, **kw)
    assert rep.fallback.any() and not rep.horizon_shortened.any()


@pytest.mark.parametrize("relax", [False, True])
@pytest.mark.parametrize("with_actuator", [False, True])
def test_conic_problem_data_equal_the_rows_written_out_with_scipy(relax, with_actuator):
    """The compiled assembly of the repair's conic program gives scipy's canonical CSC (from
    the triplets written out here, row by row as the repair docstring states them) and the same
    b and q, bit for bit."""
    import scipy.sparse as sp

    from swarm_cov_env.orca.repair.program import conic_program

    rng = np.random.default_rng(int(relax) + 2 * int(with_actuator))
    for _ in range(40):
        k, p, edges = int(rng.integers(1, 6)), int(rng.integers(0, 12)), int(rng.integers(0, 6))
        pair_a = rng.integers(0, k, p)
        pair_b = np.where(rng.random(p) < 0.3, -1, (pair_a + rng.integers(1, k + 1, p)) % k)
        pair_b[pair_b == pair_a] = -1
        normal, rhs, soft = rng.normal(size=(p, 2)), rng.normal(size=p), rng.random(p) < 0.5
        vmax, prefs = rng.uniform(0.5, 2.0, k), rng.normal(size=(k, 2))
        area_m, area_off = rng.normal(size=(edges, 2)), rng.uniform(-1.0, 3.0, (k, edges))
        act_c = rng.normal(size=(k, 2)) if with_actuator else np.zeros((0, 2))
        act_l = rng.uniform(0.5, 2.0, k) if with_actuator else np.zeros(0)
        inv, delta, weight = 1.0 / 1.7, 1e-7, 1e4
        data, indices, indptr, b, q, n_lin, n_soc = conic_program(
            pair_a, pair_b, normal, rhs, soft, relax, vmax, act_c, act_l, area_m, area_off, prefs, inv, delta, weight)
        rows, cols, vals, want_b = [], [], [], []
        for r in range(p):
            rows += [r, r]; cols += [2 * pair_a[r], 2 * pair_a[r] + 1]; vals += [-normal[r, 0], -normal[r, 1]]
            if pair_b[r] >= 0:
                rows += [r, r]; cols += [2 * pair_b[r], 2 * pair_b[r] + 1]; vals += [normal[r, 0], normal[r, 1]]
            want_b.append(-(rhs[r] * inv + delta))
        slacks = np.flatnonzero(soft) if relax else []
        for s_i, r in enumerate(slacks):
            rows += [r, p + s_i]; cols += [2 * k + s_i] * 2; vals += [-1.0, -1.0]
            want_b.append(0.0)
        for i in range(k):
            for e in range(edges):
                if area_off[i, e] < vmax[i]:
                    row = len(want_b)
                    rows += [row, row]; cols += [2 * i, 2 * i + 1]; vals += [area_m[e, 0], area_m[e, 1]]
                    want_b.append(area_off[i, e] * inv - delta)
        assert n_lin == len(want_b) and n_soc == (2 if with_actuator else 1)
        for i in range(k):
            row = len(want_b)
            for d in range(n_soc):
                rows += [row + 3 * d + 1, row + 3 * d + 2]; cols += [2 * i, 2 * i + 1]; vals += [-1.0, -1.0]
            want_b += [vmax[i] * inv - delta, 0.0, 0.0]
            if with_actuator:
                want_b += [act_l[i] * inv - delta, -act_c[i, 0] * inv, -act_c[i, 1] * inv]
        nx = 2 * k + len(slacks)
        want = sp.csc_matrix((vals, (rows, cols)), shape=(len(want_b), nx))
        np.testing.assert_array_equal(indptr, want.indptr)
        np.testing.assert_array_equal(indices, want.indices)
        np.testing.assert_array_equal(data, want.data)
        np.testing.assert_array_equal(b, want_b)
        np.testing.assert_array_equal(q, np.concatenate((-2.0 * inv * prefs.ravel(), np.full(len(slacks), weight))))


def test_repair_rejects_bad_values_with_a_message_naming_them():
    x = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    radii, prefs, vmax = np.full(3, 0.2), np.zeros((3, 2)), np.ones(3)
    seeds = np.array([True, False, False])
    kw = dict(time_horizon=DT, time_step=DT)
    bad_x = x.copy()
    bad_x[1, 0] = np.nan
    with pytest.raises(ValueError, match="positions"):
        repair_jointly(bad_x, radii, prefs, vmax, prefs, seeds, **kw)
    with pytest.raises(ValueError, match="radii"):
        repair_jointly(x, -radii, prefs, vmax, prefs, seeds, **kw)
    with pytest.raises(ValueError, match="time_horizon"):
        repair_jointly(x, radii, prefs, vmax, prefs, seeds, time_horizon=0.0, time_step=DT)
    with pytest.raises(ValueError, match="safety_buffer"):
        repair_jointly(x, radii, prefs, vmax, prefs, seeds, safety_buffer=-1.0, **kw)


@pytest.mark.parametrize("with_errors", [False, True])
def test_repair_rows_from_the_compiled_lines_equal_joint_pair_rows_of_orca_lines(with_errors):
    """The repair reads its (J) rows straight from the compiled all-pairs lines; the public
    joint_pair_rows(orca_lines(...)) gives the same arrays, bit for bit."""
    from swarm_cov_env.orca import orca_lines
    from swarm_cov_env.orca.repair import joint_pair_rows
    from swarm_cov_env.orca.repair.rows import pair_rows

    rng = np.random.default_rng(7)
    for m in (1, 2, 5, 12):
        x = rng.uniform(0, 2, (m, 2))
        radii, vmax = rng.uniform(0.05, 0.2, m), rng.uniform(0.5, 1.5, m)
        prefs = rng.uniform(-1, 1, (m, 2))
        a = rng.normal(0, 0.05, (m, 2, 2))
        S = np.einsum("nij,nkj->nik", a, a)
        extra = rng.uniform(0, 0.02, m) if with_errors else None
        for buffer in (0.0, 0.03):
            lines = orca_lines(x, radii, prefs, vmax, time_horizon=0.05, time_step=DT, uncertainty=S,
                               safety_buffer=buffer, extra_velocity_errors=extra)
            want = joint_pair_rows(lines, prefs, np.arange(m))
            got = pair_rows(x, radii, prefs, vmax, S, 0.05, DT, 1e-8, buffer, extra)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("with_errors", [False, True])
def test_repair_in_one_compiled_call_is_repair_jointly_bit_for_bit(with_errors):
    """repair_clusters (the shield's first pass repairs with it) against repair_jointly with
    solver="auto" on random jams of 2 to 40 agents: the same velocities, flags and clusters
    wherever it decides every cluster, and a deferral (False) wherever a cluster is too large
    for the compiled solver, which repair_jointly then gives to Clarabel."""
    from swarm_cov_env.orca.repair import COMPILED_MAX_VARIABLES, repair_clusters
    from swarm_cov_env.orca.validate import convex_area_normals

    decided = deferred = repaired = 0
    for seed in range(48):
        n = (2, 3, 5, 8, 13, 40)[seed % 6]
        x, radii, prefs, vmax, v_hat, umax, S, area, buffer = jam(seed, n, (0.0, 2.0)[seed % 2])
        tau = (1.0, 3.0)[(seed // 2) % 2] * DT
        extra = {}
        rho = delta = np.zeros(0)
        if with_errors:
            rho, delta = np.full(n, 2e-3), np.full(n, 1e-3)
            extra = dict(position_bounds=rho, extra_velocity_errors=delta)
        kw = dict(time_horizon=tau, time_step=DT, uncertainty=S, area=area, safety_buffer=buffer, **extra)
        first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
        seeds = first.fallback | first.saturated
        if not (seeds & ~first.saturated).any():
            continue
        rep = repair_jointly(x, radii, prefs, vmax, first.velocities, seeds, actuator_centers=v_hat,
                             max_thrusts=umax, fixed=first.saturated, **kw)
        out = first.velocities.copy()
        flags = np.zeros(n, bool), np.zeros(n, bool)
        cluster = np.full(n, -1, dtype=np.int64)
        area_m, area_b = convex_area_normals(area)
        done = repair_clusters(x, radii + rho if with_errors else radii, prefs, vmax, S, rho, delta, tau, DT, 1e-8,
                               float(buffer), seeds, ~first.saturated, area_m, area_b, v_hat, umax,
                               COMPILED_MAX_VARIABLES, out, *flags, cluster)
        if not done:
            deferred += 1
            assert 2 * rep.cluster_sizes.max() > COMPILED_MAX_VARIABLES  # too large: Clarabel's
            continue
        decided += 1
        repaired += int(rep.repaired.sum())
        np.testing.assert_array_equal(out, rep.velocities)
        np.testing.assert_array_equal(flags[0], rep.repaired)
        np.testing.assert_array_equal(flags[1], rep.fallback)
        np.testing.assert_array_equal(cluster, rep.cluster)
    assert decided >= 20 and repaired > 0 and deferred > 0
