"""Property tests of the ORCA shield: Theorems 3.1, 3.3 and 4.3 of the thesis (hypothesis).

Ground truth for "collide within tau" is the exact closest approach of two straight paths,
computed here independently of swarm_cov_env.orca.
"""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm_cov_env.orca import (
    ellipse_support,
    in_velocity_obstacle,
    orca_lines,
    safe_velocities,
    velocity_obstacle_boundary_point,
)

finite = dict(allow_nan=False, allow_infinity=False)
coord = st.floats(-5, 5, **finite)
vec = st.tuples(coord, coord).map(np.array)
taus = st.sampled_from([0.01, 0.1, 0.5, 1.0, 2.0, 5.0])
radius = st.floats(0.05, 1.0, **finite)
SETTINGS = settings(max_examples=300, deadline=None)


def min_gap_within(c, v, R, tau):
    """min over t in [0, tau] of ||c - v t|| - R: the two straight paths' closest approach."""
    vv = v @ v
    t = 0.0 if vv == 0 else min(max((v @ c) / vv, 0.0), tau)
    return np.linalg.norm(c - v * t) - R


def collide_within(c, v, R, tau):
    return min_gap_within(c, v, R, tau) <= 0


@st.composite
def pair(draw, apart=True):
    c = draw(vec)
    R = draw(radius)
    if apart:
        assume(np.linalg.norm(c) > R * (1 + 1e-6))
    return c, R, draw(taus)


@st.composite
def ellipse(draw):
    a1 = draw(st.floats(0, 0.5, **finite))
    a2 = draw(st.floats(0, 1, **finite)) * a1
    th = draw(st.floats(0, np.pi, **finite))
    Rm = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    S = Rm @ np.diag([a1 * a1, a2 * a2]) @ Rm.T
    return 0.5 * (S + S.T)


def ellipse_point(S, z):
    """Map a point z of the unit disc onto the ellipse {x : x^T S^-1 x <= 1}."""
    w, V = np.linalg.eigh(S)
    return V @ (np.sqrt(np.clip(w, 0, None)) * (V.T @ z))


@SETTINGS
@given(pair(), vec)
def test_theorem_3_1_vo_membership_iff_collision_within_tau(p, v):
    """v in VO^tau (the geometric set, from its nearest boundary point) iff the paths meet."""
    c, R, tau = p
    v = v * (np.linalg.norm(c) / tau)  # scale velocities to the VO's size
    gap = min_gap_within(c, v, R, tau)
    assume(abs(gap) > 1e-9 * (1 + np.linalg.norm(c)))
    assert in_velocity_obstacle(v, c, R, tau) == (gap <= 0)
    q, n, _ = velocity_obstacle_boundary_point(c, v, R, tau)
    d = q - v
    assume(np.linalg.norm(d) > 1e-9 * (1 + np.linalg.norm(v)))
    inside_geometric = d @ n > 0  # inside: the nearest boundary point lies outward along n
    assert inside_geometric == (gap <= 0)


def _line(lines, i):
    return lines[i].point[0], lines[i].normal[0]


def _sample_half_plane(point, normal, t_along, depth):
    """A velocity on the permitted side: point + t * direction + depth * normal, depth >= 0."""
    direction = np.array([normal[1], -normal[0]])
    return point + t_along * direction + depth * normal


@SETTINGS
@given(pair(), vec, vec, st.floats(-3, 3, **finite), st.floats(-3, 3, **finite),
       st.floats(0, 1, **finite), st.floats(0, 1, **finite), st.booleans())
def test_theorem_3_3_reciprocal_half_planes_never_collide(p, va, vb, ta, tb, da, db, on_line):
    c, R, tau = p
    scale = np.linalg.norm(c) / tau
    va, vb = va * scale / 5, vb * scale / 5
    pos = np.array([[0.0, 0.0], c])
    radii = np.array([R / 2, R / 2])
    lines = orca_lines(pos, radii, np.array([va, vb]), np.full(2, 1e9), time_horizon=tau,
                       time_step=min(tau, 0.01))
    (qa, na), (qb, nb) = _line(lines, 0), _line(lines, 1)
    np.testing.assert_allclose(na, -nb, atol=1e-12)
    if on_line:
        da = db = 0.0  # the worst case: both exactly on their lines
    new_a = _sample_half_plane(qa, na, ta * scale, da * scale)
    new_b = _sample_half_plane(qb, nb, tb * scale, db * scale)
    assert not collide_within(c, new_a - new_b, R, tau)
    assert not in_velocity_obstacle(new_a - new_b, c, R, tau)


@SETTINGS
@given(pair(), vec, vec, ellipse(), ellipse(), st.floats(-3, 3, **finite),
       st.floats(-3, 3, **finite), st.floats(0, 1, **finite), st.floats(0, 1, **finite),
       st.booleans(), vec, vec)
def test_theorem_4_3_uncertain_wind_never_collides(p, va, vb, Sa, Sb, ta, tb, da, db, on_line, za, zb):
    """Any xi_A, xi_B in their ellipses (incl. the worst case on the boundary along -/+n):
    the realised relative velocity (v_A^new - xi_A) - (v_B^new - xi_B) stays outside VO."""
    c, R, tau = p
    scale = np.linalg.norm(c) / tau
    va, vb = va * scale / 5, vb * scale / 5
    pos = np.array([[0.0, 0.0], c])
    radii = np.array([R / 2, R / 2])
    S = np.array([Sa, Sb])
    lines = orca_lines(pos, radii, np.array([va, vb]), np.full(2, 1e9), time_horizon=tau,
                       time_step=min(tau, 0.01), uncertainty=S)
    (qa, na), (qb, nb) = _line(lines, 0), _line(lines, 1)
    if on_line:
        da = db = 0.0
    new_a = _sample_half_plane(qa, na, ta * scale, da * scale)
    new_b = _sample_half_plane(qb, nb, tb * scale, db * scale)
    # worst case: xi_A maximises xi . n on its ellipse, xi_B minimises it
    ha, hb = ellipse_support(Sa, na), ellipse_support(Sb, na)
    xi_a_worst = Sa @ na / ha if ha > 0 else np.zeros(2)
    xi_b_worst = -(Sb @ na) / hb if hb > 0 else np.zeros(2)
    za = za / max(1.0, np.linalg.norm(za))
    zb = zb / max(1.0, np.linalg.norm(zb))
    for xi_a, xi_b in ((xi_a_worst, xi_b_worst), (ellipse_point(Sa, za), ellipse_point(Sb, zb))):
        realised = (new_a - xi_a) - (new_b - xi_b)
        assert not collide_within(c, realised, R, tau)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.05, 0.5, 2.0]), st.booleans())
def test_safe_velocities_keep_every_feasible_pair_apart(seed, tau, with_unc):
    """End to end: agents whose LP was feasible never meet within tau, even under the worst
    wind error of the pair (Corollary 3.1 with Theorem 4.3)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 10))
    radii = rng.uniform(0.1, 0.3, n)
    pos = []
    while len(pos) < n:
        q = rng.uniform(0, 2.5, 2)
        if all(np.linalg.norm(q - o) > radii[len(pos)] + radii[k] for k, o in enumerate(pos)):
            pos.append(q)
    pos = np.array(pos)
    prefs = rng.normal(size=(n, 2))
    speeds = rng.uniform(0.5, 2, n)
    S = None
    if with_unc:
        S = np.array([np.diag(rng.uniform(0, 0.1, 2) ** 2) for _ in range(n)])
    res = safe_velocities(pos, radii, prefs, speeds, time_horizon=tau, time_step=min(tau, 0.05),
                          uncertainty=S)
    for i in range(n):
        for j in range(i + 1, n):
            if res.fallback[i] or res.fallback[j]:
                continue
            c = pos[j] - pos[i]
            R = radii[i] + radii[j]
            v = res.velocities[i] - res.velocities[j]
            if S is None:
                assert not collide_within(c, v, R, tau)
            else:
                # the realised relative velocity lies in v + eps_A + eps_B: check its boundary
                for ang in np.linspace(0, 2 * np.pi, 64, endpoint=False):
                    m = np.array([np.cos(ang), np.sin(ang)])
                    shift = S[i] @ m / max(ellipse_support(S[i], m), 1e-300)
                    shift = shift + S[j] @ m / max(ellipse_support(S[j], m), 1e-300)
                    assert not collide_within(c, v - shift, R, tau)


# --------------------------------------------------------------------------------------------
# The antisymmetry the exact grid pass relies on: B's line is A's w and n negated, bit for bit
# --------------------------------------------------------------------------------------------


@st.composite
def pair_in_any_branch(draw):
    """c, v_AB and radii spread over every branch of the pair geometry: overlapping, in the
    buffer, in the margin zone, apart (cut-off circle or a leg), coincident centres."""
    R_true = draw(st.floats(0.05, 1.0, **finite))
    margin = draw(st.sampled_from([0.0, 1e-8, 1e-7]))
    buffer = draw(st.sampled_from([0.0, 0.01, 0.3]))
    where = draw(st.sampled_from(["overlap", "buffer", "margin", "apart", "coincident", "far"]))
    R_sep = R_true * (1 + margin)
    R_infl = R_sep + buffer
    angle = draw(st.floats(0, 2 * np.pi, **finite))
    dist = {
        "overlap": draw(st.floats(0, 1, **finite)) * R_true,
        "buffer": R_sep + draw(st.floats(0, 1, **finite)) * buffer,
        "margin": R_true + draw(st.floats(0, 1, **finite)) * (R_sep - R_true),
        "apart": R_infl * (1 + draw(st.floats(1e-9, 3, **finite))),
        "coincident": 0.0,
        "far": R_infl + draw(st.floats(1, 1e4, **finite)),
    }[where]
    c = dist * np.array([np.cos(angle), np.sin(angle)])
    v = draw(vec) * draw(st.sampled_from([0.0, 1e-6, 1.0, 100.0]))
    return c, v, R_true, R_sep, R_infl


@given(pair_in_any_branch(), taus, st.sampled_from([0.01, 0.1]), st.booleans(), st.floats(0, 0.5, **finite))
@settings(max_examples=600, deadline=None)
def test_pair_geometry_is_antisymmetric_bit_for_bit(p, tau, dt, with_ellipses, extra):
    """_pair_offset from B's side (c, v_AB and the tie negated, the ellipses' rows swapped)
    returns -w and -n exactly, so one call gives both agents' lines of a pair."""
    from swarm_cov_env.orca.lines import _pair_offset

    c, v, R_true, R_sep, R_infl = p
    rng = np.random.default_rng(abs(hash((c.tobytes(), v.tobytes()))) % 2**32)
    S = np.zeros((0, 2, 2))
    if with_ellipses:
        A = rng.normal(scale=0.1, size=(2, 2, 2))
        S = np.einsum("nij,nkj->nik", A, A)
    a = _pair_offset(c[0], c[1], v[0], v[1], R_true, R_sep, R_infl, 1.0 / tau, 1.0 / dt, -1.0, S, 0, 1, extra)
    b = _pair_offset(-c[0], -c[1], -v[0], -v[1], R_true, R_sep, R_infl, 1.0 / tau, 1.0 / dt, 1.0, S, 1, 0, extra)
    assert a[4] == b[4]  # the same branch
    for x, y in zip(a[:4], b[:4]):
        assert y == -x, (a, b)
