"""The 2-D incremental linear program of the new velocity (2.28)-(2.29).

RVO2's ``linearProgram1/2/3`` (van den Berg et al.) in double precision, plus
:func:`solve_agent`, which orders the hard lines (area, actuator) before the ORCA lines and
handles an infeasible hard set. Lines are rows of ``lines.LINE_WIDTH`` columns (``PX, PY, DX,
DY``); the permitted side is to the left of the direction.

Why a hand-written, numba-compiled LP: the new velocity is the nearest point to v_A^pref in an
intersection of half-planes and a disc. General LP/QP libraries (``scipy.optimize``) do not
handle the disc exactly and cost far more per call than this whole module per agent. The
incremental LP is exact and O(m) expected, but sequential and branchy, which pure numpy cannot
vectorise; ``numba.njit(cache=True)`` compiles it once (the first run compiles, later runs load
the cache).

Differs from RVO2: double precision, a much smaller parallel-line tolerance
(:data:`LP_EPSILON`), the 1-D step parametrised from each line's foot point (RVO2's form loses
the speed disc in the fallback when bisectors are nearly parallel), and hard lines that the
fallback never relaxes.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .lines import DX, DY, PX, PY

#: Two unit line directions with ``|det| <= LP_EPSILON`` are treated as parallel by the LP
#: (RVO2 uses 1e-5 in float32; double precision allows a far smaller value).
LP_EPSILON = 1e-12


@numba.njit(cache=True)
def _lp1(lines, line_no, radius, opt_x, opt_y, direction_opt):
    """Optimise on line ``line_no`` subject to lines [0, line_no) and the disc.

    Returns:
        (ok, x, y): ok is False when the constraints leave no point on the line.
    """
    ex = lines[line_no, DX]
    ey = lines[line_no, DY]
    # Parametrise from the line's foot point (nearest to the origin), not from its stored
    # point: differs from RVO2, whose dot^2 + r^2 - |p|^2 cancels catastrophically for the
    # far-away points of nearly parallel bisectors in the fallback (results left the disc).
    dot = lines[line_no, PX] * ex + lines[line_no, PY] * ey
    px = lines[line_no, PX] - dot * ex
    py = lines[line_no, PY] - dot * ey
    discriminant = radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        # Max speed circle fully invalidates line line_no.
        return False, 0.0, 0.0
    sqrt_disc = math.sqrt(discriminant)
    t_left = -sqrt_disc
    t_right = sqrt_disc
    for i in range(line_no):
        fx = lines[i, DX]
        fy = lines[i, DY]
        denominator = ex * fy - ey * fx
        numerator = fx * (py - lines[i, PY]) - fy * (px - lines[i, PX])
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
        if lines[i, DX] * (lines[i, PY] - ry) - lines[i, DY] * (lines[i, PX] - rx) > 0.0:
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
        pix = lines[i, PX]
        piy = lines[i, PY]
        eix = lines[i, DX]
        eiy = lines[i, DY]
        if eix * (piy - ry) - eiy * (pix - rx) > distance:
            # Result does not satisfy constraint of line i.
            for k in range(n_hard):
                proj[k, PX] = lines[k, PX]
                proj[k, PY] = lines[k, PY]
                proj[k, DX] = lines[k, DX]
                proj[k, DY] = lines[k, DY]
            m = n_hard
            for j in range(n_hard, i):
                ejx = lines[j, DX]
                ejy = lines[j, DY]
                determinant = eix * ejy - eiy * ejx
                if abs(determinant) <= LP_EPSILON:
                    # Line i and line j are parallel.
                    if eix * ejx + eiy * ejy > 0.0:
                        # Same direction.
                        continue
                    # Opposite direction.
                    qx = 0.5 * (pix + lines[j, PX])
                    qy = 0.5 * (piy + lines[j, PY])
                else:
                    s = (ejx * (piy - lines[j, PY]) - ejy * (pix - lines[j, PX])) / determinant
                    qx = pix + s * eix
                    qy = piy + s * eiy
                dx = ejx - eix
                dy = ejy - eiy
                dl = math.sqrt(dx * dx + dy * dy)
                if dl == 0.0:
                    continue
                proj[m, PX] = qx
                proj[m, PY] = qy
                proj[m, DX] = dx / dl
                proj[m, DY] = dy / dl
                m += 1
            fail, x, y = _lp2(proj, m, radius, -eiy, eix, True)
            if fail >= m:
                # Otherwise (floating point only) the current result is kept, as in RVO2.
                rx = x
                ry = y
            distance = eix * (piy - ry) - eiy * (pix - rx)
    return rx, ry


@numba.njit(cache=True)
def max_line_violation(lines, start, stop, x, y):
    """max over lines [start, stop) of normal . (point - v); -inf for no lines."""
    worst = -np.inf
    for k in range(start, stop):
        viol = lines[k, DX] * (lines[k, PY] - y) - lines[k, DY] * (lines[k, PX] - x)
        if viol > worst:
            worst = viol
    return worst


@numba.njit(cache=True)
def _relax(lines, start, stop, amount):
    """Shift lines [start, stop) by ``amount`` toward their forbidden side (widen them)."""
    for k in range(start, stop):
        # point -= amount * normal, normal = (-e_y, e_x).
        lines[k, PX] += amount * lines[k, DY]
        lines[k, PY] -= amount * lines[k, DX]


@numba.njit(cache=True)
def _pref_is_optimal(lines, n_area, n_hard, n_total, radius, pref_x, pref_y, act_cx, act_cy, act_lim):
    """v_pref meets the speed disc, the exact actuator disc and every area and ORCA line.

    The actuator disc is tested up to the rounding of v_pref = u + v_hat. The inscribed
    polygon, a conservative stand-in for the disc, only applies once the LP must move v
    (otherwise a full-thrust proposal would always be cut by the polygon).
    """
    return (
        act_lim >= 0.0
        and pref_x * pref_x + pref_y * pref_y <= radius * radius
        and (pref_x - act_cx) ** 2 + (pref_y - act_cy) ** 2 <= act_lim * act_lim * (1.0 + 1e-12)
        and max_line_violation(lines, 0, n_area, pref_x, pref_y) <= 0.0
        and max_line_violation(lines, n_hard, n_total, pref_x, pref_y) <= 0.0
    )


@numba.njit(cache=True)
def _relax_hard_lines(lines, n_area, n_hard, n_total, radius, pref_x, pref_y, proj, x, y):
    """Widen infeasible hard lines: the area lines as little as possible first, then the actuator.

    Each pass relaxes by the smallest largest violation (LP3) plus a slack that grows with
    the pass, then retries the whole LP.

    Returns:
        (fail, x, y): fail == n_total: (x, y) solves the relaxed problem; n_hard <= fail <
        n_total: the ORCA lines are infeasible with the relaxed hard lines, (x, y) the LP's
        partial result; fail == -1: rounding kept the hard lines empty, (x, y) is the best
        hard point.
    """
    hx = x
    hy = y
    for attempt in range(4):
        slack_rel = 1e-9 * 1000.0**attempt
        if n_area > 0:
            fa, ax, ay = _lp2(lines, n_area, radius, pref_x, pref_y, False)
            if fa < n_area:
                ax, ay = _lp3(lines, n_area, 0, fa, radius, ax, ay, proj)
                t = max_line_violation(lines, 0, n_area, ax, ay)
                if t > 0.0:
                    _relax(lines, 0, n_area, t + slack_rel * (t + radius))
            hx = ax
            hy = ay
        if n_hard > n_area:
            fb, bx, by = _lp2(lines, n_hard, radius, pref_x, pref_y, False)
            if fb < n_hard:
                if fb >= n_area:
                    bx, by = _lp3(lines, n_hard, n_area, fb, radius, bx, by, proj)
                    t = max_line_violation(lines, n_area, n_hard, bx, by)
                    if t > 0.0:
                        _relax(lines, n_area, n_hard, t + slack_rel * (t + radius))
                else:
                    # Rounding left the relaxed area lines empty: widen them further.
                    _relax(lines, 0, n_area, slack_rel * radius)
                    continue
            hx = bx
            hy = by
        fail, x, y = _lp2(lines, n_total, radius, pref_x, pref_y, False)
        if fail >= n_hard:  # solved, or only the ORCA lines are infeasible
            return fail, x, y
    return -1, hx, hy


@numba.njit(cache=True)
def solve_agent(lines, n_area, n_hard, n_total, radius, pref_x, pref_y, proj, act_cx, act_cy, act_lim):
    """New velocity (2.29) of one agent from its hard lines and ORCA lines.

    Lines [0, n_area) are area lines, [n_area, n_hard) actuator lines, [n_hard, n_total) ORCA
    lines. May relax (shift) hard lines in place when they are infeasible. ``act_lim`` is the
    actuator limit u_max around (act_cx, act_cy), or -1 without actuator lines.

    Returns:
        (x, y, fallback, saturated).
    """
    if _pref_is_optimal(lines, n_area, n_hard, n_total, radius, pref_x, pref_y, act_cx, act_cy, act_lim):
        return pref_x, pref_y, False, False
    fail, x, y = _lp2(lines, n_total, radius, pref_x, pref_y, False)
    if fail >= n_total:
        return x, y, False, False
    saturated = fail < n_hard
    if saturated:
        # The hard lines alone are empty in D(0, v_max): satisfy the area lines first, then
        # the actuator lines, each as well as possible, and report saturation.
        fail, x, y = _relax_hard_lines(lines, n_area, n_hard, n_total, radius, pref_x, pref_y, proj, x, y)
        if fail >= n_total:
            return x, y, False, True
        if fail < 0:
            # Rounding only: keep the best hard point; the ORCA lines are reported violated.
            return x, y, True, True
    # The ORCA lines are infeasible with the hard lines: minimise the largest violation.
    x, y = _lp3(lines, n_total, n_hard, fail, radius, x, y, proj)
    return x, y, True, saturated
