"""The ORCA safety shield as a pure function: thesis sections 2.6, 3.4 and 4.3.

Truncated velocity obstacles (2.22), their nearest boundary point (2.25) / (4.32)-(4.34), the
ORCA half-planes (2.26)-(2.27) shifted outward by the wind-uncertainty support (4.37)-(4.39),
the permitted set (2.28) and the new velocity (2.29), plus hard half-planes for the area
boundary and the actuator limit (thesis assumption 7). ``docs/safety.md`` states exactly when
the collision-freedom guarantee holds and how to read the per-agent report.

Conventions (those of RVO2, ``snape/RVO2`` ``src/Agent.cc``): a half-plane is a line
``point + t * direction`` with unit ``direction``; the permitted side is to the LEFT of
``direction``, i.e. ``normal . (v - point) >= 0`` with ``normal = (-direction_y, direction_x)``.
For an ORCA line ``normal`` is the outward normal n of the velocity obstacle at p.

Why a hand-written, numba-compiled LP: the new velocity (2.29) is the nearest point to
``v_A^pref`` in an intersection of half-planes and a disc. General LP/QP libraries
(``scipy.optimize``) do not handle the disc exactly, and one ``linprog`` call on a 7-line
problem takes about 1 ms here, some 500x this module's cost per agent. The incremental 2-D
LP of van den Berg et al. (RVO2's ``linearProgram1/2/3``) is exact, O(m) expected, but
sequential and branchy, which pure numpy cannot vectorise; ``numba.njit(cache=True)``
compiles it once to machine code (the first call compiles for ~20 s, later runs load the
cache).

Departures from the thesis and from RVO2 (each also marked in the code):

* Differs from the thesis: Example 3.2's printed half-planes project on a cone leg where the
  cut-off circle is nearer; this module uses the exact nearest boundary point (RVO2's rule,
  checked against brute force in the tests).
* Differs from the thesis: pairs already overlapping (``||c|| <= r_A + r_B``) use the cut-off
  disc of horizon ``time_step`` (as RVO2 does); the thesis does not treat them.
* Differs from RVO2: double precision, a much smaller parallel-line tolerance, the 1-D step
  parametrised from each line's foot point (RVO2's form loses the speed disc by up to 5e-6
  relative in the fallback when bisectors are nearly parallel), a relative radius margin, hard (never relaxed) area and actuator lines, uncertainty shifts, and an
  exact neighbour culling that returns bit-for-bit what the all-pairs loop returns.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

__all__ = [
    "SafeVelocities",
    "OrcaLines",
    "safe_velocities",
    "velocity_obstacle_boundary_point",
    "orca_half_plane",
    "in_velocity_obstacle",
    "closest_approach_time",
    "ellipse_support",
    "orca_lines",
    "area_lines",
    "actuator_lines",
    "exact_cull_radius",
    "BRANCH_NAMES",
    "LP_EPSILON",
]

#: Branch codes of an ORCA line, as in the RVO2 reference data.
BRANCH_NAMES = ("cutoff", "left_leg", "right_leg", "collision", "buffer")
_CUTOFF, _LEFT_LEG, _RIGHT_LEG, _COLLISION, _BUFFER = 0, 1, 2, 3, 4

#: Two unit line directions with ``|det| <= LP_EPSILON`` are treated as parallel by the LP
#: (RVO2 uses 1e-5 in float32; double precision allows a far smaller value).
LP_EPSILON = 1e-12

#: Share of its remaining gap that a pair inside the margin zone (R < ||c|| <= R (1 + margin))
#: may close in one step: the combined radius used for it is ||c|| - this * (||c|| - R).
_MARGIN_ZONE_CLOSING = 1e-6

#: Share of the missing buffer a pair inside it must win back per step (receding speed
#: ``rate * (R + b - ||c||) / dt``). Measured (docs/safety.md, section 7): 1 gave 0 adversarial
#: onsets at b = 2 v_max dt; 0.2 and 0.05, gentler, left 58 and 97.
_BUFFER_RESTORE_RATE = 1.0

#: Relative safety factor on culling radii, so that rounding can never turn a pair the proof
#: says is harmless into one that is not.
_CULL_SAFETY = 1e-9

# Status codes returned by the compiled validator (0: fine).
_OK = 0

_EMPTY_2 = np.zeros((0, 2), dtype=np.float64)
_EMPTY_22 = np.zeros((0, 2, 2), dtype=np.float64)
_EMPTY_1 = np.zeros(0, dtype=np.float64)


class SafeVelocities(NamedTuple):
    """Result of :func:`safe_velocities`, one row per agent.

    Attributes:
        velocities: (n, 2) float64, the new velocities v_new (2.29).
        fallback: (n,) bool, the ORCA LP was infeasible; the min-max-violation fallback
            (RVO2's LP3) was used, so the collision guarantee is void this step for that agent.
        saturated: (n,) bool, the hard lines (area, actuator) had no common point in
            D(0, v_max); the area lines were satisfied first, then the actuator lines, each as
            well as possible; the guarantee is void this step for that agent.
        max_violation: (n,) float64, the largest violation ``normal . (point - v_new)`` of the
            agent's ORCA lines (0 when the LP was feasible).
        n_neighbors: (n,) int64, the number of ORCA lines used per agent (lines whose
            half-plane contains the whole speed disc are not counted: they cannot bind).
        dropped_pairs: (p, 2) int64 rows (i, j): agent i ignored agent j because of
            ``neighbor_dist``/``max_neighbors`` although they could touch within tau; (0, 2)
            in exact mode.
    """

    velocities: np.ndarray
    fallback: np.ndarray
    saturated: np.ndarray
    max_violation: np.ndarray
    n_neighbors: np.ndarray
    dropped_pairs: np.ndarray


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


# --------------------------------------------------------------------------------------------
# Geometry of one pair (compiled)
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _support(S, i, nx, ny):
    """h_i(n) = sqrt(n^T S_i n), the support function of agent i's ellipse (4.39)."""
    q = nx * (S[i, 0, 0] * nx + S[i, 0, 1] * ny) + ny * (S[i, 1, 0] * nx + S[i, 1, 1] * ny)
    return math.sqrt(q) if q > 0.0 else 0.0


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _pair_geometry(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, tie):
    """d and n for one pair, choosing the branch by the TRUE radius (SPEC section 4).

    ``R_sep`` = R (1 + margin) is what an overlapping pair is pushed apart to; ``R_infl`` =
    R_sep + clearance is the radius the pair plans with when apart. Between R and R_infl the
    pair may not approach (the margin zone below).

    ``tie`` (+1 or -1) fixes the normal when it is undefined (coincident centres with
    v_AB = 0), antisymmetrically for the two agents of a pair.

    Returns:
        (dx, dy, nx, ny, branch).
    """
    dist_sq = cx * cx + cy * cy
    if dist_sq <= R_true * R_true:
        # Overlapping already: cut-off disc of horizon time_step (RVO2 "collision" branch).
        # Differs from the thesis: it does not treat this case.
        wx = vx - inv_dt * cx
        wy = vy - inv_dt * cy
        w_len = math.sqrt(wx * wx + wy * wy)
        if w_len > 0.0:
            nx = wx / w_len
            ny = wy / w_len
        else:
            # v_AB at the disc centre: every direction is nearest; push straight apart.
            dist = math.sqrt(dist_sq)
            if dist > 0.0:
                nx = -cx / dist
                ny = -cy / dist
            else:
                nx = tie
                ny = 0.0
        s = R_sep * inv_dt - w_len
        return s * nx, s * ny, nx, ny, _COLLISION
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
        # overlap branch (whose chord would let the pair touch mid-step). "Just below" is
        # R_ZONE_KEEP of the remaining gap: a pair pressed together (both heading for the
        # same point) may close at most that share of its gap per step, so it stays apart
        # for ~1e7 steps in floating point. (Halfway, say, halves the gap every step and
        # reaches contact in ~30 steps once rounding eats the last bits.)
        dist = math.sqrt(dist_sq)
        R = dist - _MARGIN_ZONE_CLOSING * (dist - R_true)
    return _vo_nearest(cx, cy, vx, vy, R, inv_tau)


# --------------------------------------------------------------------------------------------
# The incremental 2-D linear program (RVO2's linearProgram1/2/3, in double precision)
# lines: (cap, 4) rows (point_x, point_y, direction_x, direction_y)
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _lp1(lines, line_no, radius, opt_x, opt_y, direction_opt):
    """Optimise on line ``line_no`` subject to lines [0, line_no) and the disc.

    Returns:
        (ok, x, y): ok is False when the constraints leave no point on the line.
    """
    ex = lines[line_no, 2]
    ey = lines[line_no, 3]
    # Parametrise from the line's foot point (nearest to the origin), not from its stored
    # point: differs from RVO2, whose dot^2 + r^2 - |p|^2 cancels catastrophically for the
    # far-away points of nearly parallel bisectors in the fallback (results left the disc).
    dot = lines[line_no, 0] * ex + lines[line_no, 1] * ey
    px = lines[line_no, 0] - dot * ex
    py = lines[line_no, 1] - dot * ey
    discriminant = radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        # Max speed circle fully invalidates line line_no.
        return False, 0.0, 0.0
    sqrt_disc = math.sqrt(discriminant)
    t_left = -sqrt_disc
    t_right = sqrt_disc
    for i in range(line_no):
        fx = lines[i, 2]
        fy = lines[i, 3]
        denominator = ex * fy - ey * fx
        numerator = fx * (py - lines[i, 1]) - fy * (px - lines[i, 0])
        if abs(denominator) <= LP_EPSILON:
            # Lines line_no and i are (almost) parallel.
            if numerator < 0.0:
                return False, 0.0, 0.0
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            # Line i bounds line line_no on the right.
            if t < t_right:
                t_right = t
        else:
            # Line i bounds line line_no on the left.
            if t > t_left:
                t_left = t
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        if opt_x * ex + opt_y * ey > 0.0:
            t = t_right
        else:
            t = t_left
    else:
        t = ex * (opt_x - px) + ey * (opt_y - py)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    return True, px + t * ex, py + t * ey


@numba.njit(cache=True)
def _lp2(lines, n_lines, radius, opt_x, opt_y, direction_opt):
    """Nearest point to opt (or furthest along opt) in the lines [0, n_lines) and the disc.

    Returns:
        (fail, x, y): fail == n_lines on success; otherwise the index of the line that made
        the set empty, and (x, y) the optimum of the lines before it.
    """
    if direction_opt:
        rx = opt_x * radius
        ry = opt_y * radius
    else:
        sq = opt_x * opt_x + opt_y * opt_y
        if sq > radius * radius:
            s = radius / math.sqrt(sq)
            rx = opt_x * s
            ry = opt_y * s
        else:
            rx = opt_x
            ry = opt_y
    for i in range(n_lines):
        if lines[i, 2] * (lines[i, 1] - ry) - lines[i, 3] * (lines[i, 0] - rx) > 0.0:
            ok, x, y = _lp1(lines, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry
            rx = x
            ry = y
    return n_lines, rx, ry


@numba.njit(cache=True)
def _lp3(lines, n_lines, n_hard, begin, radius, rx, ry, proj):
    """Minimise the largest violation of lines [n_hard, n_lines) keeping [0, n_hard) hard.

    RVO2's linearProgram3; ``proj`` is a work buffer with at least n_lines rows.

    Returns:
        (x, y).
    """
    distance = 0.0
    for i in range(begin, n_lines):
        pix = lines[i, 0]
        piy = lines[i, 1]
        eix = lines[i, 2]
        eiy = lines[i, 3]
        if eix * (piy - ry) - eiy * (pix - rx) > distance:
            # Result does not satisfy constraint of line i.
            for k in range(n_hard):
                proj[k, 0] = lines[k, 0]
                proj[k, 1] = lines[k, 1]
                proj[k, 2] = lines[k, 2]
                proj[k, 3] = lines[k, 3]
            m = n_hard
            for j in range(n_hard, i):
                ejx = lines[j, 2]
                ejy = lines[j, 3]
                determinant = eix * ejy - eiy * ejx
                if abs(determinant) <= LP_EPSILON:
                    # Line i and line j are parallel.
                    if eix * ejx + eiy * ejy > 0.0:
                        # Same direction.
                        continue
                    # Opposite direction.
                    qx = 0.5 * (pix + lines[j, 0])
                    qy = 0.5 * (piy + lines[j, 1])
                else:
                    s = (ejx * (piy - lines[j, 1]) - ejy * (pix - lines[j, 0])) / determinant
                    qx = pix + s * eix
                    qy = piy + s * eiy
                dx = ejx - eix
                dy = ejy - eiy
                dl = math.sqrt(dx * dx + dy * dy)
                if dl == 0.0:
                    continue
                proj[m, 0] = qx
                proj[m, 1] = qy
                proj[m, 2] = dx / dl
                proj[m, 3] = dy / dl
                m += 1
            fail, x, y = _lp2(proj, m, radius, -eiy, eix, True)
            if fail >= m:
                # Otherwise (floating point only) the current result is kept, as in RVO2.
                rx = x
                ry = y
            distance = eix * (piy - ry) - eiy * (pix - rx)
    return rx, ry


@numba.njit(cache=True)
def _max_violation(lines, start, stop, x, y):
    """max over lines [start, stop) of normal . (point - v); -inf for no lines."""
    worst = -np.inf
    for k in range(start, stop):
        viol = lines[k, 2] * (lines[k, 1] - y) - lines[k, 3] * (lines[k, 0] - x)
        if viol > worst:
            worst = viol
    return worst


@numba.njit(cache=True)
def _relax(lines, start, stop, amount):
    """Shift lines [start, stop) by ``amount`` toward their forbidden side (widen them)."""
    for k in range(start, stop):
        # point -= amount * normal, normal = (-e_y, e_x).
        lines[k, 0] += amount * lines[k, 3]
        lines[k, 1] -= amount * lines[k, 2]


@numba.njit(cache=True)
def _solve_agent(lines, n_area, n_hard, n_total, radius, pref_x, pref_y, proj, act_cx, act_cy, act_lim):
    """New velocity (2.29) of one agent from its hard lines and ORCA lines.

    Lines [0, n_area) are area lines, [n_area, n_hard) actuator lines, [n_hard, n_total) ORCA
    lines. May relax (shift) hard lines in place when they are infeasible. ``act_lim`` is the
    actuator limit u_max around (act_cx, act_cy), or -1 without actuator lines.

    Returns:
        (x, y, fallback, saturated).
    """
    if (
        act_lim >= 0.0
        and pref_x * pref_x + pref_y * pref_y <= radius * radius
        and (pref_x - act_cx) ** 2 + (pref_y - act_cy) ** 2 <= act_lim * act_lim * (1.0 + 1e-12)
        and _max_violation(lines, 0, n_area, pref_x, pref_y) <= 0.0
        and _max_violation(lines, n_hard, n_total, pref_x, pref_y) <= 0.0
    ):
        # v_pref meets the exact actuator disc (up to the rounding of v_pref = u + v_hat) and
        # every other line: it is the optimum of the exact problem, returned as is. The
        # inscribed polygon, a conservative stand-in for the disc, only applies once the LP
        # must move v (otherwise a full-thrust proposal would always be cut by ~2%).
        return pref_x, pref_y, False, False
    fail, x, y = _lp2(lines, n_total, radius, pref_x, pref_y, False)
    if fail >= n_total:
        return x, y, False, False
    saturated = False
    if fail < n_hard:
        # The hard lines alone are empty in D(0, v_max): satisfy the area lines first, then
        # the actuator lines, each as well as possible, and report saturation.
        saturated = True
        hx = x
        hy = y
        for attempt in range(4):
            slack_rel = 1e-9 * 1000.0**attempt
            if n_area > 0:
                fa, ax, ay = _lp2(lines, n_area, radius, pref_x, pref_y, False)
                if fa < n_area:
                    ax, ay = _lp3(lines, n_area, 0, fa, radius, ax, ay, proj)
                    t = _max_violation(lines, 0, n_area, ax, ay)
                    if t > 0.0:
                        _relax(lines, 0, n_area, t + slack_rel * (t + radius))
                hx = ax
                hy = ay
            if n_hard > n_area:
                fb, bx, by = _lp2(lines, n_hard, radius, pref_x, pref_y, False)
                if fb < n_hard:
                    if fb >= n_area:
                        bx, by = _lp3(lines, n_hard, n_area, fb, radius, bx, by, proj)
                        t = _max_violation(lines, n_area, n_hard, bx, by)
                        if t > 0.0:
                            _relax(lines, n_area, n_hard, t + slack_rel * (t + radius))
                    else:
                        # Rounding left the relaxed area lines empty: widen them further.
                        _relax(lines, 0, n_area, slack_rel * radius)
                        continue
                hx = bx
                hy = by
            fail, x, y = _lp2(lines, n_total, radius, pref_x, pref_y, False)
            if fail >= n_total:
                return x, y, False, True
            if fail >= n_hard:
                break
        else:
            # Rounding only: keep the best hard point; the ORCA lines are reported violated.
            return hx, hy, True, True
    # The ORCA lines are infeasible with the hard lines: minimise the largest violation.
    x, y = _lp3(lines, n_total, n_hard, fail, radius, x, y, proj)
    return x, y, True, saturated


# --------------------------------------------------------------------------------------------
# Validation (compiled: it sits on the env's hot path)
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _first_nonfinite(a):
    """Flat index of the first NaN/inf of a C-contiguous array, or -1."""
    flat = a.reshape(a.size)
    for k in range(flat.size):
        v = flat[k]
        if v - v != 0.0:  # NaN or +-inf
            return k
    return -1


@numba.njit(cache=True)
def _validate_values(positions, radii, prefs, others, max_speeds, S, area, act_c, act_l):
    """Return (code, index) of the first bad value; code 0 when all is well."""
    k = _first_nonfinite(positions)
    if k >= 0:
        return 1, k // 2
    k = _first_nonfinite(radii)
    if k >= 0:
        return 2, k
    k = _first_nonfinite(prefs)
    if k >= 0:
        return 3, k // 2
    k = _first_nonfinite(others)
    if k >= 0:
        return 4, k // 2
    k = _first_nonfinite(max_speeds)
    if k >= 0:
        return 5, k
    k = _first_nonfinite(S)
    if k >= 0:
        return 6, k // 4
    k = _first_nonfinite(area)
    if k >= 0:
        return 7, k // 2
    k = _first_nonfinite(act_c)
    if k >= 0:
        return 8, k // 2
    k = _first_nonfinite(act_l)
    if k >= 0:
        return 9, k
    for i in range(radii.size):
        if radii[i] < 0.0:
            return 10, i
    for i in range(max_speeds.size):
        if max_speeds[i] <= 0.0:
            return 11, i
    for i in range(act_l.size):
        if act_l[i] < 0.0:
            return 12, i
    for i in range(S.shape[0]):
        a = S[i, 0, 0]
        b = S[i, 0, 1]
        c = S[i, 1, 0]
        d = S[i, 1, 1]
        scale = abs(a) + abs(b) + abs(c) + abs(d)
        if abs(b - c) > 1e-12 * scale:
            return 13, i
        tol = 1e-12 * scale
        if a < -tol or d < -tol or a * d - b * c < -tol * scale:
            return 14, i
    return _OK, -1


@numba.njit(cache=True)
def _area_check(area):
    """0: convex and counter-clockwise; 1: clockwise (convex); 2: degenerate; 3: non-convex."""
    k = area.shape[0]
    xmin = area[:, 0].min()
    xmax = area[:, 0].max()
    ymin = area[:, 1].min()
    ymax = area[:, 1].max()
    extent = max(xmax - xmin, ymax - ymin)
    twice_area = 0.0
    for a in range(k):
        b = (a + 1) % k
        twice_area += area[a, 0] * area[b, 1] - area[b, 0] * area[a, 1]
        if abs(area[b, 0] - area[a, 0]) + abs(area[b, 1] - area[a, 1]) <= 1e-12 * extent:
            return 2
    if not abs(twice_area) > 1e-12 * extent * extent:
        return 2
    sign = 1.0 if twice_area > 0.0 else -1.0
    turning = 0.0
    for a in range(k):
        b = (a + 1) % k
        c = (a + 2) % k
        e1x = area[b, 0] - area[a, 0]
        e1y = area[b, 1] - area[a, 1]
        e2x = area[c, 0] - area[b, 0]
        e2y = area[c, 1] - area[b, 1]
        cross = sign * (e1x * e2y - e1y * e2x)
        if cross < -1e-12 * extent * extent:
            return 3
        turning += math.atan2(cross, e1x * e2x + e1y * e2y)
    # A convex simple polygon turns exactly once; a star polygon turns more.
    if abs(turning - 2.0 * math.pi) > 1e-6:
        return 3
    return 0 if sign > 0.0 else 1


# --------------------------------------------------------------------------------------------
# Hard lines
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _fill_area_lines(lines, area_n, area_b, x, y, S, i, has_unc, inv_dt):
    """Area lines of agent i: m . v <= (b - m . x_A) / dt - h_A(m) for each edge."""
    for e in range(area_n.shape[0]):
        mx = area_n[e, 0]
        my = area_n[e, 1]
        h = _support(S, i, mx, my) if has_unc else 0.0
        off = (area_b[e] - (mx * x + my * y)) * inv_dt - h
        # Permitted normal is -m, so direction = (-m_y, m_x).
        lines[e, 0] = mx * off
        lines[e, 1] = my * off
        lines[e, 2] = -my
        lines[e, 3] = mx


@numba.njit(cache=True)
def _fill_actuator_lines(lines, start, cx, cy, apothem, poly_n):
    """Inscribed regular polygon around v_hat: m_k . (v - v_hat) <= apothem for each side."""
    for k in range(poly_n.shape[0]):
        mx = poly_n[k, 0]
        my = poly_n[k, 1]
        lines[start + k, 0] = cx + apothem * mx
        lines[start + k, 1] = cy + apothem * my
        lines[start + k, 2] = -my
        lines[start + k, 3] = mx


# --------------------------------------------------------------------------------------------
# The per-agent loop
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _build_grid(positions, cell):
    """Counting-sort agents into square cells of side ``cell``."""
    n = positions.shape[0]
    xmin = positions[:, 0].min()
    ymin = positions[:, 1].min()
    xmax = positions[:, 0].max()
    ymax = positions[:, 1].max()
    # Cap the cell count at about 4 n (a huge domain with a tiny reach).
    span = max(xmax - xmin, ymax - ymin)
    max_cells_side = max(1.0, 2.0 * math.sqrt(n))
    if span / cell > max_cells_side:
        cell = span / max_cells_side
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    cell_of = np.empty(n, dtype=np.int64)
    counts = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        gx = min(int((positions[i, 0] - xmin) / cell), nx - 1)
        gy = min(int((positions[i, 1] - ymin) / cell), ny - 1)
        cell_of[i] = gx * ny + gy
        counts[cell_of[i] + 1] += 1
    for c in range(nx * ny):
        counts[c + 1] += counts[c]
    order = np.empty(n, dtype=np.int64)
    fill = counts[:-1].copy()
    for i in range(n):
        order[fill[cell_of[i]]] = i
        fill[cell_of[i]] += 1
    return xmin, ymin, cell, nx, ny, counts, order


@numba.njit(cache=True)
def _sort_lines_by_other(lines, start, stop, line_j):
    """Insertion-sort lines [start, stop) by their other agent (line_j[k - start])."""
    for a in range(start + 1, stop):
        j = line_j[a - start]
        r0 = lines[a, 0]
        r1 = lines[a, 1]
        r2 = lines[a, 2]
        r3 = lines[a, 3]
        b = a
        while b > start and line_j[b - 1 - start] > j:
            line_j[b - start] = line_j[b - 1 - start]
            lines[b, 0] = lines[b - 1, 0]
            lines[b, 1] = lines[b - 1, 1]
            lines[b, 2] = lines[b - 1, 2]
            lines[b, 3] = lines[b - 1, 3]
            b -= 1
        line_j[b - start] = j
        lines[b, 0] = r0
        lines[b, 1] = r1
        lines[b, 2] = r2
        lines[b, 3] = r3


@numba.njit(cache=True)
def _insertion_sort_1d(a):
    """Sort a short 1-D int array in place."""
    for k in range(1, a.shape[0]):
        v = a[k]
        b = k
        while b > 0 and a[b - 1] > v:
            a[b] = a[b - 1]
            b -= 1
        a[b] = v


@numba.njit(cache=True)
def _dropped_sweep(
    positions, radii, max_speeds, a1, time_horizon, infl, kept, kept_n,
    xmin, ymin, cell, gnx, gny, starts, order, k_cells, out, fill,
):
    """Count (fill False) or write (fill True) the rows of :func:`_dropped_pairs`."""
    n = positions.shape[0]
    stamp = np.full(n, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        xi = positions[i, 0]
        yi = positions[i, 1]
        for idx in range(kept_n[i]):
            stamp[kept[i, idx]] = i
        stamp[i] = i
        row_start = count
        gx = min(int((xi - xmin) / cell), gnx - 1)
        gy = min(int((yi - ymin) / cell), gny - 1)
        for ux in range(max(0, gx - k_cells), min(gnx, gx + k_cells + 1)):
            for uy in range(max(0, gy - k_cells), min(gny, gy + k_cells + 1)):
                c = ux * gny + uy
                for q in range(starts[c], starts[c + 1]):
                    j = order[q]
                    if stamp[j] == i:
                        continue
                    cx = positions[j, 0] - xi
                    cy = positions[j, 1] - yi
                    lim = (radii[i] + radii[j]) * infl + time_horizon * (
                        max_speeds[i] + max_speeds[j] + a1[i] + a1[j]
                    ) * (1.0 + _CULL_SAFETY)
                    if cx * cx + cy * cy <= lim * lim:
                        if fill:
                            out[count, 0] = i
                            out[count, 1] = j
                        count += 1
        if fill:
            # Rows sorted by j: the report does not depend on the grid's visiting order.
            _insertion_sort_1d(out[row_start:count, 1])
    return count


@numba.njit(cache=True)
def _dropped_pairs(
    positions, radii, max_speeds, a1, time_horizon, infl, kept, kept_n,
    xmin, ymin, cell, gnx, gny, starts, order, k_cells,
):
    """Rows (i, j): j is not among i's kept neighbours, yet the two could touch within tau.

    Could touch: gap <= tau * (v_max_i + v_max_j + a1_i + a1_j), since an agent's ground speed
    is at most v_max + a1 (v_new minus a wind error inside its ellipse).
    """
    dummy = np.empty((0, 2), dtype=np.int64)
    total = _dropped_sweep(
        positions, radii, max_speeds, a1, time_horizon, infl, kept, kept_n,
        xmin, ymin, cell, gnx, gny, starts, order, k_cells, dummy, False,
    )
    out = np.empty((total, 2), dtype=np.int64)
    _dropped_sweep(
        positions, radii, max_speeds, a1, time_horizon, infl, kept, kept_n,
        xmin, ymin, cell, gnx, gny, starts, order, k_cells, out, True,
    )
    return out


@numba.njit(cache=True)
def _core(
    positions,
    radii,
    prefs,
    others,
    max_speeds,
    S,
    area_n,
    area_b,
    act_c,
    act_l,
    poly_n,
    apothem_factor,
    time_horizon,
    time_step,
    radius_margin,
    clearance,
    mode,
    neighbor_dist,
    max_neighbors,
    validate,
):
    """All agents' new velocities. mode 0: all pairs, 1: exact grid culling, 2: RVO2 limits.

    Every mode runs the same per-pair procedure; modes 0 and 1 visit the same non-redundant
    lines in the same (index) order, so they return identical arrays. With ``validate`` the
    values are checked first (one compiled call for both); a non-zero code means bad input
    and the arrays are empty.

    Returns:
        (code, index, velocities, fallback, saturated, max_violation, n_neighbors, dropped).
    """
    n = positions.shape[0]
    if validate:
        code, k = _validate_values(
            positions, radii, prefs, others, max_speeds, S, area_n, act_c, act_l
        )
        if code != _OK:
            return (
                code, k, np.empty((0, 2)), np.empty(0, dtype=np.bool_),
                np.empty(0, dtype=np.bool_), np.empty(0), np.empty(0, dtype=np.int64),
                np.empty((0, 2), dtype=np.int64),
            )
    has_unc = S.shape[0] > 0
    n_area = area_n.shape[0]
    has_act = act_c.shape[0] > 0
    n_act = poly_n.shape[0] if has_act else 0
    n_hard = n_area + n_act
    inv_tau = 1.0 / time_horizon
    inv_dt = 1.0 / time_step
    infl = 1.0 + radius_margin

    speeds = np.empty(n)
    other_speeds = np.empty(n)
    a1 = np.zeros(n)
    for i in range(n):
        speeds[i] = math.sqrt(prefs[i, 0] ** 2 + prefs[i, 1] ** 2)
        other_speeds[i] = math.sqrt(others[i, 0] ** 2 + others[i, 1] ** 2)
        if has_unc:
            a = S[i, 0, 0]
            d = S[i, 1, 1]
            b = 0.5 * (S[i, 0, 1] + S[i, 1, 0])
            lam = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
            a1[i] = math.sqrt(lam) if lam > 0.0 else 0.0

    velocities = np.empty((n, 2))
    fallback = np.zeros(n, dtype=np.bool_)
    saturated = np.zeros(n, dtype=np.bool_)
    max_violation = np.zeros(n)
    n_neighbors = np.zeros(n, dtype=np.int64)

    cap = n_hard + n
    lines = np.empty((cap, 4))
    proj = np.empty((cap, 4))
    line_j = np.empty(n, dtype=np.int64)
    cand = np.empty(n, dtype=np.int64)
    nb_j = np.empty(max(1, max_neighbors), dtype=np.int64)
    nb_d = np.empty(max(1, max_neighbors))
    kept = np.empty((n if mode == 2 else 0, max(1, max_neighbors)), dtype=np.int64)
    kept_n = np.zeros(n, dtype=np.int64)
    stamp = np.full(n, -1, dtype=np.int64)
    cand_d = np.empty(n)
    drop_cap = min(64 * n, 1 << 21) if mode == 2 else 0  # overflow: exact two-pass redo
    drop_buf = np.empty((drop_cap, 2), dtype=np.int64)
    n_dropped = 0

    r_max = radii.max() if n > 0 else 0.0
    v_max_all = max_speeds.max() if n > 0 else 0.0
    p_max = 0.0
    a1_max = 0.0
    for i in range(n):
        p_max = max(p_max, speeds[i], other_speeds[i])
        a1_max = max(a1_max, a1[i])
    # Exact culling radius (SPEC section 4): see exact_cull_radius for the proof.
    rho = time_horizon * (2.0 * v_max_all + 4.0 * p_max + 2.0 * a1_max)
    if mode == 1:
        reach = (2.0 * r_max * infl + clearance + rho) * (1.0 + _CULL_SAFETY) + 1e-300
    elif mode == 2:
        # Candidates for neighbours, and every pair that could touch within tau (reported
        # when dropped): gap <= tau * (v_max_i + v_max_j + a1_i + a1_j).
        touch = 2.0 * r_max * infl + time_horizon * (2.0 * v_max_all + 2.0 * a1_max)
        reach = max(neighbor_dist, touch) * (1.0 + _CULL_SAFETY) + 1e-300
    else:
        reach = 1.0
    use_grid = mode != 0 and n > 1
    if use_grid:
        # Every pair lies within the bounding box's diagonal: never search farther (this also
        # keeps neighbor_dist = inf finite).
        diag = math.hypot(
            positions[:, 0].max() - positions[:, 0].min(),
            positions[:, 1].max() - positions[:, 1].min(),
        )
        reach = min(reach, diag * (1.0 + _CULL_SAFETY) + 1e-9)
        xmin, ymin, cell, gnx, gny, starts, order = _build_grid(positions, 0.5 * reach)
        k_cells = int(math.ceil(reach / cell))
    else:
        xmin, ymin, cell, gnx, gny = 0.0, 0.0, 1.0, 1, 1
        starts = np.zeros(2, dtype=np.int64)
        order = np.zeros(0, dtype=np.int64)
        k_cells = 0

    nd_sq = neighbor_dist * neighbor_dist
    for i in range(n):
        xi = positions[i, 0]
        yi = positions[i, 1]
        vax = prefs[i, 0]
        vay = prefs[i, 1]
        vmax = max_speeds[i]

        if n_area > 0:
            _fill_area_lines(lines, area_n, area_b, xi, yi, S, i, has_unc, inv_dt)
        if has_act:
            _fill_actuator_lines(
                lines, n_area, act_c[i, 0], act_c[i, 1], act_l[i] * apothem_factor, poly_n
            )

        # ---- candidate others, in the order their lines enter the LP -------------------
        n_cand = 0
        n_nb = 0
        if not use_grid:
            for j in range(n):
                if j != i:
                    cand[n_cand] = j
                    n_cand += 1
        else:
            gx = min(int((xi - xmin) / cell), gnx - 1)
            gy = min(int((yi - ymin) / cell), gny - 1)
            for ux in range(max(0, gx - k_cells), min(gnx, gx + k_cells + 1)):
                for uy in range(max(0, gy - k_cells), min(gny, gy + k_cells + 1)):
                    c = ux * gny + uy
                    for q in range(starts[c], starts[c + 1]):
                        j = order[q]
                        if j == i:
                            continue
                        cand[n_cand] = j
                        if mode == 2:
                            cx = positions[j, 0] - xi
                            cy = positions[j, 1] - yi
                            dsq = cx * cx + cy * cy
                            cand_d[n_cand] = dsq
                        n_cand += 1
                        if mode == 2 and max_neighbors > 0:
                            if not dsq < nd_sq:
                                continue
                            # Keep the max_neighbors nearest, nearest first (RVO2's
                            # insertAgentNeighbor, ties broken by index).
                            if n_nb == max_neighbors:
                                last = n_nb - 1
                                if dsq > nb_d[last] or (dsq == nb_d[last] and j > nb_j[last]):
                                    continue
                                pos = last
                            else:
                                pos = n_nb
                                n_nb += 1
                            while pos > 0 and (
                                dsq < nb_d[pos - 1] or (dsq == nb_d[pos - 1] and j < nb_j[pos - 1])
                            ):
                                nb_d[pos] = nb_d[pos - 1]
                                nb_j[pos] = nb_j[pos - 1]
                                pos -= 1
                            nb_d[pos] = dsq
                            nb_j[pos] = j

        if mode == 2 and use_grid:
            for idx in range(n_nb):
                kept[i, idx] = nb_j[idx]
                stamp[nb_j[idx]] = i
            kept_n[i] = n_nb
            # Pairs the limits dropped that could touch within tau (see _dropped_pairs).
            row_start = n_dropped
            for idx in range(n_cand):
                j = cand[idx]
                if stamp[j] == i:
                    continue
                lim = (radii[i] + radii[j]) * infl + time_horizon * (
                    vmax + max_speeds[j] + a1[i] + a1[j]
                ) * (1.0 + _CULL_SAFETY)
                if cand_d[idx] <= lim * lim:
                    if n_dropped < drop_cap:
                        drop_buf[n_dropped, 0] = i
                        drop_buf[n_dropped, 1] = j
                    n_dropped += 1
            if n_dropped <= drop_cap:
                _insertion_sort_1d(drop_buf[row_start:n_dropped, 1])
            n_lines_list = n_nb
        else:
            n_lines_list = n_cand

        m = n_hard
        for idx in range(n_lines_list):
            if mode == 2 and use_grid:
                j = nb_j[idx]
            else:
                j = cand[idx]
            cx = positions[j, 0] - xi
            cy = positions[j, 1] - yi
            dist_sq = cx * cx + cy * cy
            vbx = others[j, 0]
            vby = others[j, 1]
            R_true = radii[i] + radii[j]
            R_sep = R_true * infl
            R_infl = R_sep + clearance
            # Quick exact rejection (proof in exact_cull_radius): far enough, the half-plane
            # contains all of D(0, v_max).
            vx = vax - vbx
            vy = vay - vby
            reach_ij = time_horizon * (
                math.sqrt(vx * vx + vy * vy) + 2.0 * speeds[i] + 2.0 * vmax + a1[i] + a1[j]
            ) * (1.0 + _CULL_SAFETY)
            lim = R_infl + reach_ij
            if dist_sq >= lim * lim and dist_sq > R_infl * R_infl:
                continue
            tie = 1.0 if i > j else -1.0
            dx, dy, nx, ny, branch = _pair_geometry(
                cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, tie
            )
            if has_unc:
                # (4.37)-(4.39): w = d + (h_A(n) + h_B(n)) n.
                hsum = _support(S, i, nx, ny) + _support(S, j, nx, ny)
                dx += hsum * nx
                dy += hsum * ny
            px = vax + 0.5 * dx  # (2.26) / (4.40)
            py = vay + 0.5 * dy
            if px * nx + py * ny <= -vmax:
                # The half-plane contains the whole speed disc: it cannot bind.
                continue
            lines[m, 0] = px
            lines[m, 1] = py
            lines[m, 2] = ny
            lines[m, 3] = -nx
            line_j[m - n_hard] = j
            m += 1

        if mode == 1:
            # Same line order as the all-pairs loop (by index): bitwise-identical LP.
            _sort_lines_by_other(lines, n_hard, m, line_j)
        if has_act:
            x, y, fb, sat = _solve_agent(
                lines, n_area, n_hard, m, vmax, vax, vay, proj, act_c[i, 0], act_c[i, 1], act_l[i]
            )
        else:
            x, y, fb, sat = _solve_agent(lines, n_area, n_hard, m, vmax, vax, vay, proj, 0.0, 0.0, -1.0)
        velocities[i, 0] = x
        velocities[i, 1] = y
        fallback[i] = fb
        saturated[i] = sat
        n_neighbors[i] = m - n_hard
        if fb and m > n_hard:
            worst = _max_violation(lines, n_hard, m, x, y)
            max_violation[i] = worst if worst > 0.0 else 0.0
    if mode == 2 and use_grid:
        if n_dropped <= drop_cap:
            dropped = drop_buf[:n_dropped].copy()
        else:
            # The buffer overflowed: redo the report in two exact passes.
            dropped = _dropped_pairs(
                positions, radii, max_speeds, a1, time_horizon, infl, kept, kept_n,
                xmin, ymin, cell, gnx, gny, starts, order, k_cells,
            )
    else:
        dropped = np.empty((0, 2), dtype=np.int64)
    return _OK, -1, velocities, fallback, saturated, max_violation, n_neighbors, dropped


@numba.njit(cache=True)
def _all_lines(positions, radii, prefs, others, max_speeds, S, time_horizon, time_step, margin, clearance):
    """Every pair's line (no culling), for :func:`orca_lines`."""
    n = positions.shape[0]
    has_unc = S.shape[0] > 0
    m = max(n - 1, 0)
    out = np.empty((n, m, 4))
    js = np.empty((n, m), dtype=np.int64)
    branches = np.empty((n, m), dtype=np.int64)
    redundant = np.empty((n, m), dtype=np.bool_)
    inv_tau = 1.0 / time_horizon
    inv_dt = 1.0 / time_step
    for i in range(n):
        k = 0
        for j in range(n):
            if j == i:
                continue
            cx = positions[j, 0] - positions[i, 0]
            cy = positions[j, 1] - positions[i, 1]
            R_true = radii[i] + radii[j]
            tie = 1.0 if i > j else -1.0
            dx, dy, nx, ny, branch = _pair_geometry(
                cx, cy, prefs[i, 0] - others[j, 0], prefs[i, 1] - others[j, 1],
                R_true, R_true * (1.0 + margin), R_true * (1.0 + margin) + clearance, inv_tau, inv_dt, tie,
            )
            if has_unc:
                hsum = _support(S, i, nx, ny) + _support(S, j, nx, ny)
                dx += hsum * nx
                dy += hsum * ny
            px = prefs[i, 0] + 0.5 * dx
            py = prefs[i, 1] + 0.5 * dy
            out[i, k, 0] = px
            out[i, k, 1] = py
            out[i, k, 2] = ny
            out[i, k, 3] = -nx
            js[i, k] = j
            branches[i, k] = branch
            redundant[i, k] = px * nx + py * ny <= -max_speeds[i]
            k += 1
    return out, js, branches, redundant


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

_VALUE_MESSAGES = {
    1: ("positions", "must be finite (got NaN or inf in row {k})"),
    2: ("radii", "must be finite (got NaN or inf at index {k})"),
    3: ("pref_velocities", "must be finite (got NaN or inf in row {k})"),
    4: ("others_pref_velocities", "must be finite (got NaN or inf in row {k})"),
    5: ("max_speeds", "must be finite (got NaN or inf at index {k})"),
    6: ("uncertainty", "must be finite (got NaN or inf in matrix {k})"),
    7: ("area", "must be finite (got NaN or inf in vertex {k})"),
    8: ("actuator_centers", "must be finite (got NaN or inf in row {k})"),
    9: ("actuator_limits", "must be finite (got NaN or inf at index {k})"),
    10: ("radii", "must be >= 0 (index {k} is negative)"),
    11: ("max_speeds", "must be > 0 (index {k} is not)"),
    12: ("actuator_limits", "must be >= 0 (index {k} is negative)"),
    13: ("uncertainty", "must hold symmetric 2x2 shape matrices S (matrix {k} is not symmetric)"),
    14: (
        "uncertainty",
        "must hold positive semi-definite shape matrices S (matrix {k} has a negative eigenvalue)",
    ),
}


def _as_array(name, value, shape_tail, n=None):
    """float64 C-contiguous array with shape (n, *shape_tail); ValueError naming ``name``."""
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    expect_ndim = 1 + len(shape_tail)
    wrong_n = n is not None and arr.shape[:1] != (n,)
    if arr.ndim != expect_ndim or arr.shape[1:] != shape_tail or wrong_n:
        lead = "n" if n is None else str(n)
        want = "(" + ", ".join([lead, *map(str, shape_tail)]) + (",)" if not shape_tail else ")")
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not arr.flags.writeable:
        # Read-only input (e.g. an env's protected view): copy, so the compiled kernels see
        # one array type and are not compiled again for read-only variants.
        arr = arr.copy()
    return arr


@numba.njit(cache=True)
def _prepare_area(area):
    """(code, normals, offsets): outward unit normals m and offsets b (m . x <= b inside).

    code: 0 fine, 2 degenerate, 3 non-convex, 7 non-finite; clockwise input is re-oriented.
    """
    k = area.shape[0]
    normals = np.empty((k, 2))
    offsets = np.empty(k)
    if _first_nonfinite(area) >= 0:
        return 7, normals, offsets
    code = _area_check(area)
    if code >= 2:
        return code, normals, offsets
    for e in range(k):
        if code == 0:
            a = e
            b = (e + 1) % k
        else:
            a = k - 1 - e
            b = (2 * k - 2 - e) % k
        ex = area[b, 0] - area[a, 0]
        ey = area[b, 1] - area[a, 1]
        length = math.sqrt(ex * ex + ey * ey)
        normals[e, 0] = ey / length
        normals[e, 1] = -ex / length
        offsets[e] = normals[e, 0] * area[a, 0] + normals[e, 1] * area[a, 1]
    return 0, normals, offsets


_AREA_CACHE: tuple = (None, None, None)  # (vertex bytes, normals, offsets) of the last area


def _area_normals(area):
    """(k, 2) outward unit normals and (k,) offsets of a convex polygon, or ValueError.

    The last area's result is cached, keyed by its vertex values (the env passes the same area
    every step), so the convexity check is not repeated on the hot path.
    """
    global _AREA_CACHE
    area = _as_array("area", area, (2,))
    key = area.tobytes()
    cached = _AREA_CACHE  # one read: thread-safe against a concurrent replacement
    if key == cached[0]:
        return cached[1], cached[2]
    if area.shape[0] < 3:
        raise ValueError(f"area must have at least 3 vertices, got {area.shape[0]}")
    code, normals, offsets = _prepare_area(area)
    if code == 7:
        raise ValueError("area must be finite (got NaN or inf in a vertex)")
    if code == 2:
        raise ValueError("area is degenerate (repeated vertices or zero area)")
    if code == 3:
        raise ValueError("area must be a convex, non-self-intersecting polygon")
    _AREA_CACHE = (key, normals, offsets)  # internal only: never handed to callers
    return normals, offsets


_POLY_CACHE: dict[int, np.ndarray] = {}


def _polygon_normals(sides):
    """(sides, 2) outward unit normals of the inscribed regular polygon's edges."""
    normals = _POLY_CACHE.get(sides)
    if normals is None:
        if not isinstance(sides, (int, np.integer)) or sides < 3:
            raise ValueError(f"actuator_sides must be an integer >= 3, got {sides!r}")
        angles = (np.arange(sides) + 0.5) * (2.0 * np.pi / sides)
        normals = np.ascontiguousarray(np.column_stack((np.cos(angles), np.sin(angles))))
        _POLY_CACHE[int(sides)] = normals
    return normals


def _apothem_factor(sides):
    # Vertices at u_max (1 - 1e-12): rounding can never push a command beyond u_max.
    return math.cos(math.pi / sides) * (1.0 - 1e-12)


def safe_velocities(
    positions,
    radii,
    pref_velocities,
    max_speeds,
    *,
    time_horizon,
    time_step,
    uncertainty=None,
    area=None,
    neighbor_dist=None,
    max_neighbors=None,
    others_pref_velocities=None,
    actuator_centers=None,
    actuator_limits=None,
    actuator_sides=16,
    radius_margin=1e-8,
    candidate_search="auto",
    validate=True,
    safety_buffer=0.0,
):
    """Collision-avoiding velocities for all agents: ORCA (2.22)-(2.29) with (4.37)-(4.39).

    For every agent A and every other agent B: c = x_B - x_A, R = r_A + r_B (inflated by
    ``radius_margin`` relative), v_AB = v_A^pref - v_B^pref (2.24) with v_B^pref taken from
    ``others_pref_velocities``; p, n = the nearest point of the boundary of the truncated VO
    (2.22) to v_AB and its outward normal (2.25)/(4.32); d = p - v_AB (4.33);
    w = d + (h_A(n) + h_B(n)) n (4.37)-(4.39); A's half-plane
    {v : (v - (v_A^pref + w / 2)) . n >= 0} (2.26)/(4.40). The new velocity is the point of
    D(0, v_max) ∩ (all half-planes) ∩ (hard lines) nearest to v_A^pref (2.28)-(2.29), by the
    exact incremental 2-D LP of van den Berg et al. (RVO2's linearProgram1/2), hand-written and
    compiled with numba (no library solves this small nearest-point LP on a disc exactly and in
    microseconds; its loop is sequential, which numpy cannot vectorise). When the set is empty,
    RVO2's linearProgram3 minimises the largest violation of the ORCA lines, never relaxing the
    hard lines, and ``fallback`` is set.

    Overlapping pairs (||c|| <= r_A + r_B, TRUE radius) use the cut-off disc of horizon
    ``time_step``; a pair with r_A + r_B < ||c|| <= inflated R uses a combined radius just
    below ||c|| (``||c|| - 1e-6 (||c|| - r_A - r_B)``), so it may close at most a millionth of
    its gap per step.

    Hard lines (listed first in the LP, never relaxed by the fallback):
      * area: for each edge with outward unit normal m and offset b (m . x <= b inside),
        m . v <= (b - m . x_A) / time_step - h_A(m): the centre stays in the area after one
        step for any wind error in the ellipse;
      * actuator: ||v - v_hat|| <= u_max as an inscribed regular polygon with
        ``actuator_sides`` sides, so that u = v_new - v_hat never exceeds u_max.
    If the hard lines have no common point in D(0, v_max), the area lines are satisfied as well
    as possible first (smallest largest violation), then the actuator lines, the remaining
    violation is relaxed, ``saturated`` is set, and the ORCA LP runs on the relaxed hard set.

    Args:
        positions: (n, 2) x_A.
        radii: (n,) r_A >= 0.
        pref_velocities: (n, 2) v_A^pref (what each agent wants for itself).
        max_speeds: (n,) v_A^max > 0, the radius of the speed disc.
        time_horizon: tau > 0. The guarantee needs tau >= time_step (the velocity is held for
            one step); smaller values are accepted but only protect up to tau.
        time_step: dt > 0, the step the velocity is held for.
        uncertainty: None, or (n, 2, 2) symmetric PSD ellipse shape matrices S
            (eps = {z : z^T S^-1 z <= 1}, support h(n) = sqrt(n^T S n)).
        area: None, or (k, 2) vertices of a convex polygon (either orientation).
        neighbor_dist, max_neighbors: None (default) for exact culling, the same answer as
            all pairs. Either set: RVO2-style limits (centre distance < neighbor_dist, the
            max_neighbors nearest, lines nearest first); pairs they drop that could touch within
            tau are listed in ``dropped_pairs``.
        others_pref_velocities: (n, 2) what the others assume each agent prefers (used as
            v_B^pref); default ``pref_velocities``. A uses its own row of
            ``pref_velocities`` for itself.
        actuator_centers, actuator_limits: (n, 2) v_hat and (n,) u_max >= 0, both or neither.
        actuator_sides: sides of the inscribed polygon (>= 3, default 16).
        radius_margin: relative inflation of R, in [0, 1e-7] (default 1e-8).
        safety_buffer: b >= 0 (default 0, the thesis): pairs plan with the combined radius
            R (1 + margin) + b, so while the guarantee holds they stay b apart. A pair closer
            than that but not in contact is in the margin zone (it may not approach; it is
            not pushed apart, since the time-step disc's chord could let it touch mid-step);
            a pair in contact is pushed apart to R (1 + margin). Beyond the thesis: it leaves
            the fallback's violations room before real contact (docs/safety.md, section 7).
        candidate_search: "auto" | "grid" | "all_pairs": how exact mode finds candidate pairs.
            All give identical arrays ("all_pairs" is the reference the tests compare with);
            "auto" uses the grid above 64 agents.
        validate: False skips the value checks (NaN/inf, signs, ellipses) for internal callers
            that already validated; shapes are always checked.

    Returns:
        SafeVelocities(velocities, fallback, saturated, max_violation, n_neighbors,
        dropped_pairs).

    Raises:
        ValueError: naming the argument, for wrong shapes, NaN/inf, negative radii, non-positive
            speeds, horizons or steps, bad ellipses, a bad area or a margin outside [0, 1e-7].
    """
    positions = _as_array("positions", positions, (2,))
    n = positions.shape[0]
    radii = _as_array("radii", radii, (), n)
    pref_velocities = _as_array("pref_velocities", pref_velocities, (2,), n)
    max_speeds = _as_array("max_speeds", max_speeds, (), n)
    if others_pref_velocities is None:
        others = pref_velocities
    else:
        others = _as_array("others_pref_velocities", others_pref_velocities, (2,), n)
    S = _EMPTY_22 if uncertainty is None else _as_array("uncertainty", uncertainty, (2, 2), n)
    if (actuator_centers is None) != (actuator_limits is None):
        raise ValueError("actuator_centers and actuator_limits must be given together")
    if actuator_centers is None:
        act_c, act_l, poly_n, apothem = _EMPTY_2, _EMPTY_1, _EMPTY_2, 1.0
    else:
        act_c = _as_array("actuator_centers", actuator_centers, (2,), n)
        act_l = _as_array("actuator_limits", actuator_limits, (), n)
        poly_n = _polygon_normals(actuator_sides)
        apothem = _apothem_factor(actuator_sides)
    if area is None:
        area_n, area_b = _EMPTY_2, _EMPTY_1
    else:
        area_n, area_b = _area_normals(area)
    time_horizon = float(time_horizon)
    time_step = float(time_step)
    radius_margin = float(radius_margin)
    if not time_horizon > 0.0 or not math.isfinite(time_horizon):
        raise ValueError(f"time_horizon must be finite and > 0, got {time_horizon}")
    if not time_step > 0.0 or not math.isfinite(time_step):
        raise ValueError(f"time_step must be finite and > 0, got {time_step}")
    if not 0.0 <= radius_margin <= 1e-7:
        raise ValueError(f"radius_margin must lie in [0, 1e-7], got {radius_margin}")
    safety_buffer = float(safety_buffer)
    if not 0.0 <= safety_buffer < math.inf:
        raise ValueError(f"safety_buffer must be finite and >= 0, got {safety_buffer}")

    if neighbor_dist is None and max_neighbors is None:
        if candidate_search == "auto":
            mode = 1 if n > 64 else 0
        elif candidate_search == "grid":
            mode = 1
        elif candidate_search == "all_pairs":
            mode = 0
        else:
            raise ValueError(
                f"candidate_search must be 'auto', 'grid' or 'all_pairs', got {candidate_search!r}"
            )
        nd, mn = 0.0, 0
    else:
        mode = 2
        nd = math.inf if neighbor_dist is None else float(neighbor_dist)
        if not nd > 0.0:
            raise ValueError(f"neighbor_dist must be > 0, got {neighbor_dist}")
        if max_neighbors is None:
            mn = max(n - 1, 0)
        else:
            if int(max_neighbors) != max_neighbors or max_neighbors < 0:
                raise ValueError(f"max_neighbors must be an integer >= 0, got {max_neighbors!r}")
            mn = min(int(max_neighbors), max(n - 1, 0))
    if n == 0:
        return SafeVelocities(
            np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0, bool), np.zeros(0),
            np.zeros(0, np.int64), np.zeros((0, 2), np.int64),
        )
    code, k, *arrays = _core(
        positions, radii, pref_velocities, others, max_speeds, S, area_n, area_b,
        act_c, act_l, poly_n, apothem, time_horizon, time_step, radius_margin, safety_buffer,
        mode, nd, mn, bool(validate),
    )
    if code:
        name, what = _VALUE_MESSAGES[code]
        raise ValueError(f"{name} {what.format(k=k)}")
    return SafeVelocities(*arrays)


def _vec2(name, value):
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite vector of shape (2,), got {value!r}")
    return arr


def _positive(name, value):
    value = float(value)
    if not value > 0.0 or not math.isfinite(value):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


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
    c = _vec2("rel_position", rel_position)
    v = _vec2("rel_velocity", rel_velocity)
    R = float(combined_radius)
    if not R >= 0.0 or not math.isfinite(R):
        raise ValueError(f"combined_radius must be finite and >= 0, got {combined_radius}")
    tau = _positive("time_horizon", time_horizon)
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
):
    """Half-plane of velocities permitted to A by B: (2.26), shifted for uncertainty (4.37)-(4.39).

    Args:
        rel_position: (2,) c = x_B - x_A.
        rel_velocity: (2,) v_A^pref - v_B^pref, (2.24).
        combined_radius: r_A + r_B (the TRUE radius; ``radius_margin`` inflates it).
        time_horizon: tau > 0.
        support_sum: h_A(n) + h_B(n) >= 0, the uncertainty ellipses' support along the normal
            (use :func:`ellipse_support`; it depends on n, so compute n first with 0).
        time_step: dt, needed only for overlapping agents (cut-off disc of horizon dt).
        radius_margin: relative inflation of R, as in :func:`safe_velocities`.
    Returns:
        (w, normal): A's line passes through v_A^pref + w / 2; the permitted side is
        (v - v_A^pref - w / 2) . normal >= 0. w = d + support_sum * normal, d = p - v_AB (4.33).
    """
    c = _vec2("rel_position", rel_position)
    v = _vec2("rel_velocity", rel_velocity)
    R = float(combined_radius)
    if not R >= 0.0 or not math.isfinite(R):
        raise ValueError(f"combined_radius must be finite and >= 0, got {combined_radius}")
    tau = _positive("time_horizon", time_horizon)
    h = float(support_sum)
    if not h >= 0.0 or not math.isfinite(h):
        raise ValueError(f"support_sum must be finite and >= 0, got {support_sum}")
    if not 0.0 <= radius_margin <= 1e-7:
        raise ValueError(f"radius_margin must lie in [0, 1e-7], got {radius_margin}")
    overlapping = c[0] * c[0] + c[1] * c[1] <= R * R
    if overlapping and time_step is None:
        raise ValueError("overlapping agents (||rel_position|| <= combined_radius) need time_step")
    inv_dt = 1.0 / _positive("time_step", time_step) if time_step is not None else 1.0
    dx, dy, nx, ny, _ = _pair_geometry(
        c[0], c[1], v[0], v[1], R, R * (1.0 + radius_margin), R * (1.0 + radius_margin), 1.0 / tau, inv_dt, -1.0
    )
    return np.array([dx + h * nx, dy + h * ny]), np.array([nx, ny])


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


def ellipse_support(shape_matrix, normal):
    """h(n) = sqrt(n^T S n): support function of the ellipse {z : z^T S^-1 z <= 1} (4.39)."""
    S = np.asarray(shape_matrix, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    return float(np.sqrt(max(float(n @ S @ n), 0.0)))


def exact_cull_radius(max_speed, max_pref_speed, max_semi_axis, time_horizon):
    """Gap beyond which a pair's ORCA half-plane always contains D(0, v_max) (SPEC section 4).

    rho = tau * (2 v_max + 4 P + 2 a1), with P the largest preferred speed (own and assumed)
    and a1 the largest ellipse semi-axis.

    Proof. Let g = ||c|| - R > rho. Every point of D(c / t, R / t), t in (0, tau], has norm
    >= (||c|| - R) / t >= g / tau, so VO subset {||v|| >= g / tau}. Since
    ||v_AB|| <= 2 P < g / tau, v_AB is outside VO, d = p - v_AB = -||d|| n and
    ||d|| = dist(v_AB, VO) >= g / tau - 2 P. With H = h_A(n) + h_B(n) <= 2 a1, w = (H - ||d||) n
    and the line point q = v_A^pref + w / 2 has q . n <= P + (H - ||d||) / 2. The half-plane
    {(v - q) . n >= 0} contains D(0, v_max) iff q . n <= -v_max, which holds when
    ||d|| >= 2 v_max + 2 P + H, implied by g / tau - 2 P >= 2 v_max + 2 P + 2 a1, i.e. g >= rho.
    The kernel uses the per-pair version (||v_AB|| and the pair's own speeds and axes in place
    of the maxima), which is implied by the same argument; a grid query with radius
    2 r_max + rho therefore visits every pair whose line can bind.
    """
    return float(time_horizon) * (2.0 * max_speed + 4.0 * max_pref_speed + 2.0 * max_semi_axis)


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
):
    """Every agent's ORCA lines against every other agent (no culling), for plots and tests.

    Same arguments and geometry as :func:`safe_velocities`. Returns a list of n
    :class:`OrcaLines`, agent i's lines in the order of the other agents' indices;
    ``redundant`` marks lines that :func:`safe_velocities` drops.
    """
    positions = _as_array("positions", positions, (2,))
    n = positions.shape[0]
    radii = _as_array("radii", radii, (), n)
    prefs = _as_array("pref_velocities", pref_velocities, (2,), n)
    max_speeds = _as_array("max_speeds", max_speeds, (), n)
    others = prefs if others_pref_velocities is None else _as_array(
        "others_pref_velocities", others_pref_velocities, (2,), n
    )
    S = _EMPTY_22 if uncertainty is None else _as_array("uncertainty", uncertainty, (2, 2), n)
    tau = _positive("time_horizon", time_horizon)
    dt = _positive("time_step", time_step)
    if not 0.0 <= radius_margin <= 1e-7:
        raise ValueError(f"radius_margin must lie in [0, 1e-7], got {radius_margin}")
    code, k = _validate_values(positions, radii, prefs, others, max_speeds, S, _EMPTY_2,
                               _EMPTY_2, _EMPTY_1)
    if code:
        name, what = _VALUE_MESSAGES[code]
        raise ValueError(f"{name} {what.format(k=k)}")
    out, js, branches, redundant = _all_lines(
        positions, radii, prefs, others, max_speeds, S, tau, dt, float(radius_margin), float(safety_buffer)
    )
    result = []
    for i in range(n):
        direction = out[i, :, 2:4].copy()
        normal = np.column_stack((-direction[:, 1], direction[:, 0]))
        result.append(OrcaLines(js[i].copy(), out[i, :, 0:2].copy(), direction, normal,
                                branches[i].copy(), redundant[i].copy()))
    return result


def area_lines(area, position, time_step, shape_matrix=None):
    """Hard area lines of one agent: m . v <= (b - m . x_A) / dt - h_A(m) per edge.

    Returns:
        (point, direction): (k, 2) each, permitted side to the left of direction.
    """
    normals, offsets = _area_normals(area)
    x = _vec2("position", position)
    dt = _positive("time_step", time_step)
    h = np.zeros(len(normals))
    if shape_matrix is not None:
        h = np.array([ellipse_support(shape_matrix, m) for m in normals])
    off = (offsets - normals @ x) / dt - h
    return normals * off[:, None], np.column_stack((-normals[:, 1], normals[:, 0]))


def actuator_lines(center, limit, sides=16):
    """Hard actuator lines: the regular polygon with ``sides`` sides inscribed in D(v_hat, u_max).

    Returns:
        (point, direction): (sides, 2) each, permitted side to the left of direction.
    """
    normals = _polygon_normals(sides)
    c = _vec2("center", center)
    apothem = float(limit) * _apothem_factor(sides)
    return c + apothem * normals, np.column_stack((-normals[:, 1], normals[:, 0]))
