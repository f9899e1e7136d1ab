"""ORCA lines: one pair's half-plane (2.22)-(2.27) with the uncertainty shift (4.37)-(4.39).

The one line builder is :func:`_pair_line`; :func:`orca_lines` and :func:`orca_half_plane`
call it, the LP driver its two halves (:func:`pair_geometry`, :func:`support_shift`). Hard
lines (area, actuator) are built here too.

A line is a row of a ``(m, LINE_WIDTH)`` float64 array: a point ``(lines[k, PX], lines[k, PY])``
and a unit direction ``(lines[k, DX], lines[k, DY])``; the permitted side is to the LEFT of the
direction (RVO2's convention), i.e. ``normal . (v - point) >= 0`` with
``normal = (-direction_y, direction_x)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from swarm_cov_env.kernels.wind import ellipse_support_at

from .validate import (
    EMPTY_1,
    EMPTY_2,
    EMPTY_22,
    agent_arrays,
    convex_area_normals,
    checked_positive,
    checked_radius_margin,
    raise_for,
    checked_safety_buffer,
    validate_values,
    vec2,
)

#: Columns of a line row: point x, point y, direction x, direction y.
PX, PY, DX, DY = 0, 1, 2, 3
LINE_WIDTH = 4

#: Branch codes of an ORCA line, as in the RVO2 reference data.
BRANCH_NAMES = ("cutoff", "left_leg", "right_leg", "collision", "buffer")
_CUTOFF, _LEFT_LEG, _RIGHT_LEG, _COLLISION, _BUFFER = 0, 1, 2, 3, 4

#: Share of its remaining gap that a pair inside the margin zone (R < ||c|| <= R (1 + margin))
#: may close in one step: the combined radius used for it is ||c|| - this * (||c|| - R).
_MARGIN_ZONE_CLOSING = 1e-6

#: Share of the missing buffer a pair inside it must win back per step (receding speed
#: ``rate * (R + b - ||c||) / dt``); ``docs/safety.md`` compares gentler rates.
_BUFFER_RESTORE_RATE = 1.0


@numba.njit(cache=True, inline="always")
def store_line(lines, m, px, py, nx, ny):
    """Row m: the line through (px, py) whose permitted side has normal (nx, ny)."""
    lines[m, PX] = px
    lines[m, PY] = py
    lines[m, DX] = ny
    lines[m, DY] = -nx


@numba.njit(cache=True, inline="always")
def _vo_nearest(cx, cy, vx, vy, R, inv_tau):
    """Nearest point of the boundary of VO^tau (2.22) to v, for a non-overlapping pair.

    Implements (2.25) / (4.32)-(4.34) with RVO2's case split (``Agent::computeNewVelocity``).
    Requires ``|c| > R`` (or ``|c| == R``, the apex case, which stays finite).

    Returns:
        (dx, dy, nx, ny, branch): d = p - v (4.33) and the outward unit normal n at p.
    """
    dist_sq = cx * cx + cy * cy
    R_sq = R * R
    # Vector from the cut-off centre c / tau to v.
    wx = vx - inv_tau * cx
    wy = vy - inv_tau * cy
    w_len_sq = wx * wx + wy * wy
    dot1 = wx * cx + wy * cy
    if dot1 < 0.0 and dot1 * dot1 > R_sq * w_len_sq:
        # Project on cut-off circle.
        w_len = math.sqrt(w_len_sq)
        nx = wx / w_len
        ny = wy / w_len
        s = R * inv_tau - w_len
        return s * nx, s * ny, nx, ny, _CUTOFF
    # Project on legs.
    leg_sq = dist_sq - R_sq
    leg = math.sqrt(leg_sq) if leg_sq > 0.0 else 0.0
    if cx * wy - cy * wx > 0.0:
        # Project on left leg.
        ex = (cx * leg - cy * R) / dist_sq
        ey = (cx * R + cy * leg) / dist_sq
        branch = _LEFT_LEG
    else:
        # Project on right leg.
        ex = -(cx * leg + cy * R) / dist_sq
        ey = -(-cx * R + cy * leg) / dist_sq
        branch = _RIGHT_LEG
    dot2 = vx * ex + vy * ey
    return dot2 * ex - vx, dot2 * ey - vy, -ey, ex, branch


@numba.njit(cache=True, inline="always")
def _overlap_geometry(cx, cy, vx, vy, R_sep, inv_dt, tie):
    """d and n for a pair already in contact: the cut-off disc of horizon dt (RVO2's branch).

    Differs from the thesis: it does not treat this case.
    """
    wx = vx - inv_dt * cx
    wy = vy - inv_dt * cy
    w_len = math.sqrt(wx * wx + wy * wy)
    if w_len > 0.0:
        nx = wx / w_len
        ny = wy / w_len
    else:
        # v_AB at the disc centre: every direction is nearest; push straight apart.
        dist = math.sqrt(cx * cx + cy * cy)
        if dist > 0.0:
            nx = -cx / dist
            ny = -cy / dist
        else:
            nx = tie
            ny = 0.0
    s = R_sep * inv_dt - w_len
    return s * nx, s * ny, nx, ny, _COLLISION


@numba.njit(cache=True, inline="always")
def pair_geometry(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, tie):
    """d and n for one pair, choosing the branch by the TRUE radius.

    ``R_sep`` = R (1 + margin) is what an overlapping pair is pushed apart to; ``R_infl`` =
    R_sep + clearance is the radius the pair plans with when apart. Between R and R_infl the
    pair may not approach (the margin zone below).

    ``tie`` (+1 or -1) fixes the normal when it is undefined (coincident centres with
    v_AB = 0), antisymmetrically for the two agents of a pair.

    Returns:
        (dx, dy, nx, ny, branch).

    (This and the two branches it calls are inlined where they are used: scalars only, so
    nothing is reference-counted, and a call per pair cost about 10 ns of a 1000-agent step's
    60 per pair.)
    """
    dist_sq = cx * cx + cy * cy
    if dist_sq <= R_true * R_true:
        return _overlap_geometry(cx, cy, vx, vy, R_sep, inv_dt, tie)
    R = R_infl
    if dist_sq <= R_infl * R_infl and dist_sq > R_sep * R_sep:
        # Inside the safety buffer (only with clearance > 0), apart: forbid every relative
        # velocity that does not recede at sigma = (R_infl - ||c||) / dt, which restores the
        # buffer in one step where feasible. Receding (v . c < 0) never brings a straight
        # path closer than ||c||, so unlike the time-step disc this cannot touch mid-step.
        # The forbidden set {v : v . n < sigma}, n = -c / ||c||, is a half-plane, and (3.23)
        # holds for it as for the VO: its boundary point p, outward normal n.
        dist = math.sqrt(dist_sq)
        nx = -cx / dist
        ny = -cy / dist
        s = (R_infl - dist) * inv_dt * _BUFFER_RESTORE_RATE - (vx * nx + vy * ny)
        return s * nx, s * ny, nx, ny, _BUFFER
    if dist_sq <= R_infl * R_infl:
        # Closer than the inflated radius but apart: a radius just below the distance, not the
        # overlap branch (whose chord would let the pair touch mid-step). "Just below" keeps
        # _MARGIN_ZONE_CLOSING of the remaining gap: a pair pressed together may close at most
        # that share of its gap per step, so it stays apart in floating point. (Halfway, say,
        # would halve the gap every step and reach contact once rounding eats the last bits.)
        dist = math.sqrt(dist_sq)
        R = dist - _MARGIN_ZONE_CLOSING * (dist - R_true)
    return _vo_nearest(cx, cy, vx, vy, R, inv_tau)


@numba.njit(cache=True, inline="always")
def _pair_offset(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, tie, S, i, j, support_sum):
    """w and n of A's ORCA line against B: w = d + (h_A(n) + h_B(n)) n (4.37)-(4.39).

    Arguments as :func:`_pair_line`. Antisymmetric bit for bit: B's call, with c, v_AB and
    ``tie`` negated, returns -w and -n exactly (every branch negates both operands of each
    product and sum, and h(-n) = h(n)), which is what lets the driver build a pair's two
    lines from one call.

    Returns:
        (wx, wy, nx, ny, branch).
    """
    dx, dy, nx, ny, branch = pair_geometry(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, tie)
    dx, dy = support_shift(dx, dy, nx, ny, S, i, j, support_sum)
    return dx, dy, nx, ny, branch


@numba.njit(cache=True, inline="always")
def support_shift(dx, dy, nx, ny, S, i, j, support_sum):
    """w = d + (h_A(n) + h_B(n)) n (4.37)-(4.39): d shifted along n by the supports of rows i and
    j of S (none when S is empty) plus ``support_sum``; d itself when both are zero.

    S is last read after both branches, by the second test, so that a compiled loop inlining this
    per pair can drop the reference count of its S (a helper whose array argument dies in one
    branch keeps an atomic count on every call).

    Returns:
        (wx, wy).
    """
    hsum = support_sum
    if S.shape[0] > 0:
        hsum += ellipse_support_at(S, i, nx, ny) + ellipse_support_at(S, j, nx, ny)  # (4.39)
    if S.shape[0] > 0 or support_sum != 0.0:
        dx += hsum * nx  # (4.37)
        dy += hsum * ny
    return dx, dy


@numba.njit(cache=True, inline="always")
def _pair_line(cx, cy, vx, vy, own_x, own_y, R_true, R_sep, R_infl, inv_tau, inv_dt, tie, S, i, j, support_sum):
    """A's ORCA line against B: the point v_A^pref + w / 2 and the normal n (2.26), (4.40).

    c = (cx, cy) = x_B - x_A, v = (vx, vy) = v_AB (2.24), own = v_A^pref. With uncertainty
    (S has rows), w = d + (h_A(n) + h_B(n)) n (4.37)-(4.39), h from rows i and j of S;
    ``support_sum`` is added to that sum (a caller that knows h directly passes it, with S
    empty).

    Returns:
        (px, py, nx, ny, branch).
    """
    dx, dy, nx, ny, branch = _pair_offset(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, tie, S, i, j,
                                          support_sum)
    return own_x + 0.5 * dx, own_y + 0.5 * dy, nx, ny, branch  # (2.26) / (4.40)


@numba.njit(cache=True)
def all_lines(positions, radii, prefs, others, max_speeds, S, time_horizon, time_step, margin, clearance, extra):
    """Every pair's line (no culling), for :func:`orca_lines`. ``extra``: (n,) extra
    velocity-error discs (support added to h), or empty."""
    n = positions.shape[0]
    m = max(n - 1, 0)
    out = np.empty((n, m, LINE_WIDTH))
    js = np.empty((n, m), dtype=np.int64)
    branches = np.empty((n, m), dtype=np.int64)
    redundant = np.empty((n, m), dtype=np.bool_)
    inv_tau = 1.0 / time_horizon
    inv_dt = 1.0 / time_step
    infl = 1.0 + margin
    for i in range(n):
        for k in range(m):
            j = k + (k >= i)  # every other agent, by index
            R_true = radii[i] + radii[j]
            R_sep = R_true * infl
            px, py, nx, ny, branch = _pair_line(
                positions[j, 0] - positions[i, 0], positions[j, 1] - positions[i, 1],
                prefs[i, 0] - others[j, 0], prefs[i, 1] - others[j, 1], prefs[i, 0], prefs[i, 1],
                R_true, R_sep, R_sep + clearance, inv_tau, inv_dt, 1.0 if i > j else -1.0, S, i, j,
                extra[i] + extra[j] if extra.shape[0] > 0 else 0.0,
            )
            store_line(out[i], k, px, py, nx, ny)
            js[i, k] = j
            branches[i, k] = branch
            redundant[i, k] = px * nx + py * ny <= -max_speeds[i]
    return out, js, branches, redundant


@numba.njit(cache=True)
def sort_lines_by_other(lines, start, stop, line_j):
    """Insertion-sort lines [start, stop) by their other agent (line_j[k - start])."""
    for a in range(start + 1, stop):
        j = line_j[a - start]
        px, py, dx, dy = lines[a, PX], lines[a, PY], lines[a, DX], lines[a, DY]
        b = a
        while b > start and line_j[b - 1 - start] > j:
            line_j[b - start] = line_j[b - 1 - start]
            for col in range(LINE_WIDTH):
                lines[b, col] = lines[b - 1, col]
            b -= 1
        line_j[b - start] = j
        lines[b, PX], lines[b, PY], lines[b, DX], lines[b, DY] = px, py, dx, dy


# --------------------------------------------------------------------------------------------
# Hard lines
# --------------------------------------------------------------------------------------------


#: Rounding margin of the area lines, relative to the size of the coordinates and of one
#: step's displacement: the Euler step ``x + dt (u + v_d)`` and the wall's test ``m . x > b``
#: are rounded, so a velocity exactly on the line could leave the area by an ulp (about 1e-18
#: was seen); each line keeps this much more room. (1e-12 of the thesis area's size is 8e-12.)
AREA_MARGIN = 1e-12


@numba.njit(cache=True, inline="always")
def _area_offset(b, mx, my, x, y, h, inv_dt, rho, delta, step_speed, with_errors):  # pragma: no cover
    """The offset of one area line, ``m . v <= offset`` (docs/safety.md 3.2 and section 8):
    ``(b - m . x - mu) / dt - h``, or with position bounds ``(max(b - m . x_hat - rho, 0) - mu)
    / dt - h - delta``; mu = :data:`AREA_MARGIN` ``(|b| + |m_x x| + |m_y y| + dt step_speed)``."""
    room = AREA_MARGIN * (abs(b) + abs(mx * x) + abs(my * y) + step_speed / inv_dt)
    if with_errors:
        return (max(b - (mx * x + my * y) - rho, 0.0) - room) * inv_dt - h - delta
    return (b - (mx * x + my * y) - room) * inv_dt - h


@numba.njit(cache=True)
def fill_area_lines(lines, area_n, area_b, x, y, S, i, inv_dt, pos_err, vel_err, step_speed):
    """Area lines of agent i: ``m . v <= offset`` (:func:`_area_offset`) for each edge, the
    permitted side toward the inside. With position bounds (``pos_err``, (n,), else empty)
    the true position is within rho_A of x_hat and inside Q, so ``m . x <= min(b, m . x_hat +
    rho_A)`` (docs/safety.md, section 8); delta_A = ``vel_err[i]``.

    (The per-edge values are computed here and in :func:`area_offsets` with scalar helpers
    only: a compiled helper that takes arrays costs reference counting on every call, which
    measured 0.4 ms per 1000-agent step in this loop.)"""
    with_errors = pos_err.shape[0] > 0
    rho = pos_err[i] if with_errors else 0.0
    delta = vel_err[i] if with_errors else 0.0
    for e in range(area_n.shape[0]):
        mx = area_n[e, 0]
        my = area_n[e, 1]
        h = ellipse_support_at(S, i, mx, my) if S.shape[0] > 0 else 0.0
        off = _area_offset(area_b[e], mx, my, x, y, h, inv_dt, rho, delta, step_speed, with_errors)
        # The permitted normal is -m.
        store_line(lines, e, mx * off, my * off, -mx, -my)


@numba.njit(cache=True)
def area_offsets(positions, agents, area_n, area_b, S, inv_dt, pos_err, vel_err, step_speeds):  # pragma: no cover
    """(k, e) offsets of the area lines of the listed agents, the values :func:`fill_area_lines`
    gives them (the joint repair's area rows; ``S``, ``pos_err``, ``vel_err`` indexed by agent,
    or empty; ``step_speeds`` (k,) per listed agent)."""
    out = np.empty((agents.shape[0], area_n.shape[0]))
    with_errors = pos_err.shape[0] > 0
    for r in range(agents.shape[0]):
        i = agents[r]
        rho = pos_err[i] if with_errors else 0.0
        delta = vel_err[i] if with_errors else 0.0
        for e in range(area_n.shape[0]):
            mx = area_n[e, 0]
            my = area_n[e, 1]
            h = ellipse_support_at(S, i, mx, my) if S.shape[0] > 0 else 0.0
            out[r, e] = _area_offset(area_b[e], mx, my, positions[i, 0], positions[i, 1], h, inv_dt, rho, delta,
                                     step_speeds[r], with_errors)
    return out


@numba.njit(cache=True)
def fill_actuator_lines(lines, start, cx, cy, apothem, poly_n):
    """Inscribed regular polygon around v_hat: m_k . (v - v_hat) <= apothem for each side."""
    for k in range(poly_n.shape[0]):
        mx = poly_n[k, 0]
        my = poly_n[k, 1]
        store_line(lines, start + k, cx + apothem * mx, cy + apothem * my, -mx, -my)


_POLY_CACHE: dict[int, np.ndarray] = {}


def regular_polygon_normals(sides):
    """(sides, 2) outward unit normals of the inscribed regular polygon's edges."""
    normals = _POLY_CACHE.get(sides)
    if normals is None:
        if not isinstance(sides, (int, np.integer)) or sides < 3:
            raise ValueError(f"actuator_sides must be an integer >= 3, got {sides!r}")
        angles = (np.arange(sides) + 0.5) * (2.0 * np.pi / sides)
        normals = np.ascontiguousarray(np.column_stack((np.cos(angles), np.sin(angles))))
        _POLY_CACHE[int(sides)] = normals
    return normals


def polygon_apothem_factor(sides):
    # Vertices at u_max (1 - 1e-12): rounding can never push a command beyond u_max.
    return math.cos(math.pi / sides) * (1.0 - 1e-12)

# --------------------------------------------------------------------------------------------
# Public API: one pair's geometry and every agent's lines
# --------------------------------------------------------------------------------------------


class OrcaLines(NamedTuple):
    """One agent's ORCA lines (for plotting and tests), in the order of the other agents.

    Attributes:
        others: (m,) int64, the other agent j of each line.
        point: (m, 2) a point of the line, ``v_A^pref + w / 2``.
        direction: (m, 2) unit direction; the permitted side is to its left.
        normal: (m, 2) the outward VO normal n = permitted-side normal.
        branch: (m,) int64 codes into :data:`BRANCH_NAMES`.
        redundant: (m,) bool, the half-plane contains the whole speed disc D(0, v_max), so
            :func:`safe_velocities` drops it (it cannot change the answer).
    """

    others: np.ndarray
    point: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    branch: np.ndarray
    redundant: np.ndarray


def _pair_inputs(rel_position, rel_velocity, combined_radius, time_horizon):
    """(c, v, R, tau) of one pair, checked: finite (2,) vectors, R >= 0, tau > 0."""
    c = vec2("rel_position", rel_position)
    v = vec2("rel_velocity", rel_velocity)
    R = float(combined_radius)
    if not R >= 0.0 or not math.isfinite(R):
        raise ValueError(f"combined_radius must be finite and >= 0, got {combined_radius}")
    return c, v, R, checked_positive("time_horizon", time_horizon)


def velocity_obstacle_boundary_point(rel_position, rel_velocity, combined_radius, time_horizon):
    """Nearest point p of the boundary of VO^tau (2.22) to v_AB: (2.25) / (4.32)-(4.34).

    VO^tau = union over t in (0, tau] of D(c / t, R / t): the cone of the disc D(c, R) seen
    from the origin, cut off by the circle D(c / tau, R / tau). The nearest boundary point is
    on the cut-off circle when the direction of v_AB - c / tau points away from the cone's
    legs, otherwise on a leg (RVO2's case split, confirmed against brute force).

    Args:
        rel_position: (2,) c = x_B - x_A, with ||c|| > combined_radius (agents apart).
        rel_velocity: (2,) v_AB = v_A - v_B (2.24).
        combined_radius: R = r_A + r_B >= 0.
        time_horizon: tau > 0.
    Returns:
        (p, normal, branch): p (2,) on the boundary, the outward unit normal (2,) of VO at p,
        and the branch name "cutoff", "left_leg" or "right_leg".
    Raises:
        ValueError: for overlapping agents (||c|| <= R), whose VO contains a neighbourhood of
            the origin; :func:`orca_half_plane` treats them with the time-step disc.
    """
    c, v, R, tau = _pair_inputs(rel_position, rel_velocity, combined_radius, time_horizon)
    if c[0] * c[0] + c[1] * c[1] <= R * R:
        raise ValueError(
            "velocity_obstacle_boundary_point needs ||rel_position|| > combined_radius "
            "(overlapping agents: use orca_half_plane with time_step)"
        )
    dx, dy, nx, ny, branch = _vo_nearest(c[0], c[1], v[0], v[1], R, 1.0 / tau)
    return v + np.array([dx, dy]), np.array([nx, ny]), BRANCH_NAMES[branch]


def orca_half_plane(
    rel_position,
    rel_velocity,
    combined_radius,
    time_horizon,
    support_sum=0.0,
    *,
    time_step=None,
    radius_margin=0.0,
    safety_buffer=0.0,
):
    """Half-plane of velocities permitted to A by B: (2.26), shifted for uncertainty (4.37)-(4.39).

    Args:
        rel_position: (2,) c = x_B - x_A.
        rel_velocity: (2,) v_A^pref - v_B^pref, (2.24).
        combined_radius: r_A + r_B (the TRUE radius; ``radius_margin`` inflates it).
        time_horizon: tau > 0.
        support_sum: h_A(n) + h_B(n) >= 0, the uncertainty ellipses' support along the normal
            (use :func:`~swarm_cov_env.kernels.wind.ellipse_support`; it depends on n, so compute n first with 0).
        time_step: dt, needed only for overlapping agents (cut-off disc of horizon dt).
        radius_margin: relative inflation of R, as in :func:`safe_velocities`.
        safety_buffer: b >= 0, as in :func:`safe_velocities` (default 0, the thesis).
    Returns:
        (w, normal): A's line passes through v_A^pref + w / 2; the permitted side is
        (v - v_A^pref - w / 2) . normal >= 0. w = d + support_sum * normal, d = p - v_AB (4.33).
    """
    c, v, R, tau = _pair_inputs(rel_position, rel_velocity, combined_radius, time_horizon)
    h = float(support_sum)
    if not h >= 0.0 or not math.isfinite(h):
        raise ValueError(f"support_sum must be finite and >= 0, got {support_sum}")
    R_sep = R * (1.0 + checked_radius_margin(radius_margin))
    R_infl = R_sep + checked_safety_buffer(safety_buffer)
    dist_sq = c[0] * c[0] + c[1] * c[1]
    if time_step is None and (dist_sq <= R * R or (safety_buffer > 0.0 and dist_sq <= R_infl * R_infl)):
        raise ValueError("overlapping agents (||rel_position|| <= combined_radius) need time_step")
    inv_dt = 1.0 / checked_positive("time_step", time_step) if time_step is not None else 1.0
    px, py, nx, ny, _ = _pair_line(
        c[0], c[1], v[0], v[1], 0.0, 0.0, R, R_sep, R_infl, 1.0 / tau, inv_dt, -1.0, EMPTY_22, 0, 0, h
    )
    return np.array([2.0 * px, 2.0 * py]), np.array([nx, ny])


def closest_approach_time(rel_position, rel_velocity, time_horizon):
    """Time t* in [0, tau] minimising ||c - v t|| (the pair's closest approach, Theorem 3.1).

    Args:
        rel_position: (2,) c = x_B - x_A.
        rel_velocity: (2,) v = v_A - v_B; the gap vector at time t is c - v t.
        time_horizon: tau > 0.
    """
    c = np.asarray(rel_position, dtype=np.float64)
    v = np.asarray(rel_velocity, dtype=np.float64)
    vv = float(v @ v)
    if vv == 0.0:
        return 0.0
    return min(max(float(v @ c) / vv, 0.0), float(time_horizon))


def in_velocity_obstacle(v, rel_position, combined_radius, time_horizon):
    """Exact membership v in VO^tau (2.22), i.e. Theorem 3.1's collision test.

    v is in VO^tau iff there is t in (0, tau] with ||v - c / t|| <= R / t, i.e. with
    ||c - v t|| <= R: the two straight paths come within R during (0, tau]. Computed from the
    closest approach of the quadratic ||c - v t||^2 on (0, tau] (t = 0 itself excluded).
    """
    v = np.asarray(v, dtype=np.float64)
    c = np.asarray(rel_position, dtype=np.float64)
    R = float(combined_radius)
    tau = float(time_horizon)
    cc = float(c @ c)
    vv = float(v @ v)
    vc = float(v @ c)
    if vv == 0.0 or vc <= 0.0:
        # ||c - v t|| does not decrease: the infimum over (0, tau] is the limit t -> 0+,
        # reached only if c - v t stays within R for small t > 0.
        if cc < R * R:
            return True
        if cc == R * R:
            return vv == 0.0 or vc > 0.0
        return False
    t = min(vc / vv, tau)
    gap_sq = cc - 2.0 * vc * t + vv * t * t
    return gap_sq <= R * R


def orca_lines(
    positions,
    radii,
    pref_velocities,
    max_speeds,
    *,
    time_horizon,
    time_step,
    uncertainty=None,
    others_pref_velocities=None,
    radius_margin=1e-8,
    safety_buffer=0.0,
    position_bounds=None,
    extra_velocity_errors=None,
):
    """Every agent's ORCA lines against every other agent (no culling), for plots and tests.

    Same arguments and geometry as :func:`safe_velocities` (``position_bounds`` grows each
    pair's combined radius by rho_A + rho_B; ``extra_velocity_errors`` adds delta_A + delta_B
    to the support sum). Returns a list of n
    :class:`OrcaLines`, agent i's lines in the order of the other agents' indices;
    ``redundant`` marks lines that :func:`safe_velocities` drops.
    """
    positions, radii, prefs, max_speeds, others, S = agent_arrays(
        positions, radii, pref_velocities, max_speeds, others_pref_velocities, uncertainty
    )
    n = positions.shape[0]
    tau = checked_positive("time_horizon", time_horizon)
    dt = checked_positive("time_step", time_step)
    margin = checked_radius_margin(radius_margin)
    buffer = checked_safety_buffer(safety_buffer)
    raise_for(*validate_values(positions, radii, prefs, others, max_speeds, S, EMPTY_2, EMPTY_2, EMPTY_1))
    rho, delta = error_bounds(position_bounds, extra_velocity_errors, n)
    if rho.shape[0] > 0:
        radii = radii + rho  # the disc bound: R + rho_A + rho_B (docs/safety.md, section 8)
    out, js, branches, redundant = all_lines(positions, radii, prefs, others, max_speeds, S, tau, dt, margin, buffer,
                                              delta)
    result = []
    for i in range(n):
        direction = out[i, :, DX : DY + 1].copy()
        normal = np.column_stack((-direction[:, 1], direction[:, 0]))
        result.append(OrcaLines(js[i].copy(), out[i, :, PX : PY + 1].copy(), direction, normal,
                                branches[i].copy(), redundant[i].copy()))
    return result


def error_bounds(position_bounds, extra_velocity_errors, n):
    """(rho (n,), delta (n,)) as float64 arrays, both empty when neither is given, or a ValueError.

    rho: each agent's position-error bound (its true position is within rho of the one given);
    delta: the radius of an extra disc in its velocity-error set (with position error, the
    wind read at the estimate is off by at most L rho for an L-Lipschitz field).
    """
    if position_bounds is None and extra_velocity_errors is None:
        return EMPTY_1, EMPTY_1
    out = []
    for name, value in (("position_bounds", position_bounds), ("extra_velocity_errors", extra_velocity_errors)):
        a = np.zeros(n) if value is None else np.ascontiguousarray(np.asarray(value, dtype=np.float64)).reshape(-1)
        if a.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), one value per agent, got {np.shape(value)}")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"{name} must be finite and >= 0, got {a.tolist()}")
        out.append(a)
    return out[0], out[1]


def area_lines(area, position, time_step, shape_matrix=None, position_bound=0.0, extra_velocity_error=0.0,
               step_speed=0.0):
    """Hard area lines of one agent, as :func:`safe_velocities` builds them:
    m . v <= (b - m . x_A - mu) / dt - h_A(m) per edge.

    mu = ``AREA_MARGIN * (|b| + |m_x x| + |m_y y| + dt * step_speed)`` keeps room for the
    rounding of the Euler step (``step_speed``: a bound on the speeds it adds; the shield
    passes v_max + ||v_hat||). With a position bound rho and an extra velocity error delta
    (docs/safety.md, section 8): m . v <= (max(b - m . x_hat - rho, 0) - mu) / dt - h_A(m) - delta.

    Returns:
        (point, direction): (k, 2) each, permitted side to the left of direction.
    """
    normals, offsets = convex_area_normals(area)
    x = vec2("position", position)[None, :]
    dt = checked_positive("time_step", time_step)
    S = EMPTY_22 if shape_matrix is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(shape_matrix, dtype=np.float64), (1, 2, 2)))
    with_errors = bool(position_bound or extra_velocity_error)
    rho = np.array([float(position_bound)]) if with_errors else EMPTY_1
    delta = np.array([float(extra_velocity_error)]) if with_errors else EMPTY_1
    off = area_offsets(x, np.zeros(1, dtype=np.int64), normals, offsets, S, 1.0 / dt, rho, delta,
                       np.array([float(step_speed)]))[0]
    return normals * off[:, None], np.column_stack((-normals[:, 1], normals[:, 0]))


def actuator_lines(center, limit, sides=16):
    """Hard actuator lines: the regular polygon with ``sides`` sides inscribed in D(v_hat, u_max).

    Returns:
        (point, direction): (sides, 2) each, permitted side to the left of direction.
    """
    normals = regular_polygon_normals(sides)
    c = vec2("center", center)
    apothem = float(limit) * polygon_apothem_factor(sides)
    return c + apothem * normals, np.column_stack((-normals[:, 1], normals[:, 0]))
