"""The compiled per-agent loop of :func:`swarm_cov_env.orca.safe_velocities`.

For each agent, in the order of thesis Algorithm 1: its hard lines (area, actuator), the
candidate others (:mod:`.neighbors`), their ORCA lines (:mod:`.lines`), the LP (:mod:`.lp`).
Every candidate search runs the same per-pair procedure; ``ALL_PAIRS`` and ``EXACT_GRID``
visit the same non-redundant lines and the grid's are sorted back to index order, so both
return identical arrays.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np

from .lines import _fill_actuator_lines, _fill_area_lines, _pair_line, _sort_lines_by_other, _store_line
from .lp import _max_violation, _solve_agent
from .neighbors import (
    ALL_PAIRS,
    EXACT_GRID,
    RVO2_LIMITS,
    _all_candidates,
    _cannot_bind,
    _dropped_pairs,
    _grid_candidates,
    _keep_neighbors,
    _no_grid,
    _report_dropped,
    _search_grid,
    _search_reach,
)
from .validate import _OK, _validate_values

#: The agents: inputs of safe_velocities plus each one's preferred speed, the speed the others
#: assume it prefers, and its largest ellipse semi-axis a1.
Scene = namedtuple(
    "Scene", ["positions", "radii", "prefs", "others", "max_speeds", "S", "speeds", "other_speeds", "a1", "pos_err",
              "vel_err"]
)
#: The hard lines' data: area normals and offsets, actuator centres, limits, polygon normals.
Hard = namedtuple("Hard", ["area_n", "area_b", "act_c", "act_l", "poly_n", "apothem_factor"])
#: Pair parameters: tau, 1 / tau, 1 / dt, 1 + radius margin, safety buffer.
Horizon = namedtuple("Horizon", ["tau", "inv_tau", "inv_dt", "infl", "clearance"])


@numba.njit(cache=True)
def _speeds_and_axes(prefs, others, S):
    """||v_pref||, ||v_other_pref|| and the largest ellipse semi-axis a1 of each agent."""
    n = prefs.shape[0]
    speeds = np.empty(n)
    other_speeds = np.empty(n)
    a1 = np.zeros(n)
    for i in range(n):
        speeds[i] = math.sqrt(prefs[i, 0] ** 2 + prefs[i, 1] ** 2)
        other_speeds[i] = math.sqrt(others[i, 0] ** 2 + others[i, 1] ** 2)
        if S.shape[0] > 0:
            a = S[i, 0, 0]
            d = S[i, 1, 1]
            b = 0.5 * (S[i, 0, 1] + S[i, 1, 0])
            lam = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
            a1[i] = math.sqrt(lam) if lam > 0.0 else 0.0
    return speeds, other_speeds, a1


@numba.njit(cache=True, inline="always")
def _fill_hard_lines(lines, area_n, area_b, act_c, act_l, poly_n, apothem_factor, positions, S, i, inv_dt, pos_err,
                     vel_err, max_speed):
    """Agent i's area lines, then its actuator lines; returns their count.

    (numba's cache keys on this file's text only: a change to a kernel of :mod:`.lines` that
    this loop calls needs a change here too, or stale machine code is loaded. Area lines with
    position bounds: ``(max(b - m . x_hat - rho, 0) - mu) / dt - h(m) - delta``, mu the
    rounding margin, which scales with v_max + ||v_hat||.)
    """
    n_area = area_n.shape[0]
    if n_area > 0:
        step_speed = max_speed
        if act_c.shape[0] > 0:
            step_speed += math.sqrt(act_c[i, 0] * act_c[i, 0] + act_c[i, 1] * act_c[i, 1])
        _fill_area_lines(lines, area_n, area_b, positions[i, 0], positions[i, 1], S, i, inv_dt, pos_err, vel_err,
                         step_speed)
    if act_c.shape[0] == 0:
        return n_area
    _fill_actuator_lines(lines, n_area, act_c[i, 0], act_c[i, 1], act_l[i] * apothem_factor, poly_n)
    return n_area + poly_n.shape[0]


@numba.njit(cache=True, inline="always")
def _add_orca_lines(lines, m, line_j, i, others_j, count, positions, radii, prefs, others, max_speeds, S, speeds, a1,
                    hz, vel_err):
    """Append agent i's ORCA lines against others_j[:count] from row m; returns the new end.

    A pair the exact rejection proves harmless, or whose half-plane contains the whole speed
    disc, adds no line (it cannot bind). ``line_j`` records each line's other agent.
    """
    tau, inv_tau, inv_dt, infl, clearance = hz
    start = m
    xi = positions[i, 0]
    yi = positions[i, 1]
    vax = prefs[i, 0]
    vay = prefs[i, 1]
    vmax = max_speeds[i]
    pref_speed = speeds[i]
    for idx in range(count):
        j = others_j[idx]
        cx = positions[j, 0] - xi
        cy = positions[j, 1] - yi
        R_true = radii[i] + radii[j]
        R_sep = R_true * infl
        R_infl = R_sep + clearance
        vx = vax - others[j, 0]
        vy = vay - others[j, 1]
        if _cannot_bind(cx * cx + cy * cy, R_infl, math.sqrt(vx * vx + vy * vy), pref_speed, vmax, a1[i], a1[j], tau):
            continue
        extra = vel_err[i] + vel_err[j] if vel_err.shape[0] > 0 else 0.0
        px, py, nx, ny, _ = _pair_line(cx, cy, vx, vy, vax, vay, R_true, R_sep, R_infl, inv_tau, inv_dt,
                                       1.0 if i > j else -1.0, S, i, j, extra)
        if px * nx + py * ny <= -vmax:
            continue  # the half-plane contains the whole speed disc
        _store_line(lines, m, px, py, nx, ny)
        line_j[m - start] = j
        m += 1
    return m


@numba.njit(cache=True, inline="always")
def _solve_lines(lines, n_area, n_hard, m, act_c, act_l, max_speeds, prefs, i, proj):
    """The LP of agent i on rows [0, m): (x, y, fallback, saturated, max_violation)."""
    if act_c.shape[0] > 0:
        act_x, act_y, act_lim = act_c[i, 0], act_c[i, 1], act_l[i]
    else:
        act_x, act_y, act_lim = 0.0, 0.0, -1.0
    x, y, fb, sat = _solve_agent(lines, n_area, n_hard, m, max_speeds[i], prefs[i, 0], prefs[i, 1], proj,
                                 act_x, act_y, act_lim)
    worst = 0.0
    if fb and m > n_hard:
        worst = _max_violation(lines, n_hard, m, x, y)
    return x, y, fb, sat, worst if worst > 0.0 else 0.0


@numba.njit(cache=True)
def _solve_all(scene, hard, hz, search, neighbor_dist, max_neighbors):
    """Every agent's new velocity; the loop of thesis Algorithm 1.

    Returns:
        (velocities, fallback, saturated, max_violation, n_neighbors, dropped).
    """
    # Plain arrays from here on: a tuple handed to a helper would reference-count every member.
    positions, radii, prefs, others, max_speeds, S, speeds, other_speeds, a1, pos_err, vel_err = scene
    area_n, area_b, act_c, act_l, poly_n, apothem_factor = hard
    n = positions.shape[0]
    if n <= 1:
        search = ALL_PAIRS  # no pair to search for
    limits = search == RVO2_LIMITS
    velocities = np.empty((n, 2))
    fallback = np.zeros(n, dtype=np.bool_)
    saturated = np.zeros(n, dtype=np.bool_)
    max_violation = np.zeros(n)
    n_neighbors = np.zeros(n, dtype=np.int64)
    n_area = area_n.shape[0]
    cap = n_area + poly_n.shape[0] + n
    lines = np.empty((cap, 4))
    proj = np.empty((cap, 4))
    line_j = np.empty(n, dtype=np.int64)
    cand = np.empty(n, dtype=np.int64)
    cand_d = np.empty(n)
    nb_j = np.empty(max(1, max_neighbors), dtype=np.int64)
    nb_d = np.empty(max(1, max_neighbors))
    kept = np.empty((n if limits else 0, max(1, max_neighbors)), dtype=np.int64)
    kept_n = np.zeros(n, dtype=np.int64)
    stamp = np.full(n, -1, dtype=np.int64)
    drop_buf = np.empty((min(64 * n, 1 << 21) if limits else 0, 2), dtype=np.int64)  # overflow: exact redo
    n_dropped = 0
    infl = hz.infl
    if search == ALL_PAIRS:
        grid = _no_grid()
    else:
        reach = _search_reach(search, positions, radii, max_speeds, speeds, other_speeds, a1, hz.tau, infl,
                              hz.clearance, neighbor_dist)
        grid = _search_grid(positions, reach)
    starts, order = grid.starts, grid.order
    for i in range(n):
        n_hard = _fill_hard_lines(lines, area_n, area_b, act_c, act_l, poly_n, apothem_factor, positions, S, i,
                                  hz.inv_dt, pos_err, vel_err, max_speeds[i])
        if search == ALL_PAIRS:
            count = _all_candidates(i, n, cand)
        else:
            count = _grid_candidates(grid.xmin, grid.ymin, grid.cell, grid.nx, grid.ny, starts, order,
                                     grid.k_cells, positions, i, cand, cand_d, limits)
        others_j = cand
        if limits:
            n_nb = _keep_neighbors(cand, cand_d, count, neighbor_dist * neighbor_dist, max_neighbors, nb_j, nb_d)
            for idx in range(n_nb):
                kept[i, idx] = nb_j[idx]
                stamp[nb_j[idx]] = i
            kept_n[i] = n_nb
            n_dropped = _report_dropped(i, cand, cand_d, count, stamp, radii, max_speeds, a1, hz.tau, infl,
                                        drop_buf, n_dropped)
            others_j = nb_j
            count = n_nb
        m = _add_orca_lines(lines, n_hard, line_j, i, others_j, count, positions, radii, prefs, others, max_speeds,
                            S, speeds, a1, hz, vel_err)
        if search == EXACT_GRID:
            _sort_lines_by_other(lines, n_hard, m, line_j)  # index order, as all pairs: same LP
        x, y, fb, sat, worst = _solve_lines(lines, n_area, n_hard, m, act_c, act_l, max_speeds, prefs, i, proj)
        velocities[i, 0] = x
        velocities[i, 1] = y
        fallback[i] = fb
        saturated[i] = sat
        max_violation[i] = worst
        n_neighbors[i] = m - n_hard
    if not limits:
        dropped = np.empty((0, 2), dtype=np.int64)
    elif n_dropped <= drop_buf.shape[0]:
        dropped = drop_buf[:n_dropped].copy()
    else:
        # The buffer overflowed: redo the report in two exact passes.
        dropped = _dropped_pairs(positions, radii, max_speeds, a1, hz.tau, infl, kept, kept_n, grid.xmin,
                                 grid.ymin, grid.cell, grid.nx, grid.ny, starts, order, grid.k_cells)
    return velocities, fallback, saturated, max_violation, n_neighbors, dropped


@numba.njit(cache=True)
def _core(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n, apothem_factor,
          time_horizon, time_step, radius_margin, clearance, search, neighbor_dist, max_neighbors, validate):
    """Validate (optionally) and solve, in one compiled call (exact positions)."""
    empty = np.empty(0)
    return _core_with_errors(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
                             apothem_factor, time_horizon, time_step, radius_margin, clearance, search, neighbor_dist,
                             max_neighbors, validate, empty, empty)


@numba.njit(cache=True)
def _core_with_errors(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
                      apothem_factor, time_horizon, time_step, radius_margin, clearance, search, neighbor_dist,
                      max_neighbors, validate, pos_err, vel_err):
    """:func:`_core` with position bounds and extra velocity-error discs ((n,) each, or both
    empty; ``radii`` already grown by ``pos_err``): the area lines tighten by rho / dt + delta,
    the support sums grow by delta_A + delta_B, and the culling uses a1 + delta.

    Returns:
        (code, index, velocities, fallback, saturated, max_violation, n_neighbors, dropped):
        code 0 when the values are fine, else the validator's code and the arrays are empty.
    """
    if validate:
        code, k = _validate_values(positions, radii, prefs, others, max_speeds, S, area_n, act_c, act_l)
        if code != _OK:
            return (
                code, k, np.empty((0, 2)), np.empty(0, dtype=np.bool_), np.empty(0, dtype=np.bool_),
                np.empty(0), np.empty(0, dtype=np.int64), np.empty((0, 2), dtype=np.int64),
            )
    speeds, other_speeds, a1 = _speeds_and_axes(prefs, others, S)
    if vel_err.shape[0] > 0:
        # The largest error of an agent's ground velocity is a1 + delta: the culling bound and
        # the dropped-pair reach hold with it (h_A(n) + delta_A <= a1_A + delta_A).
        a1 = a1 + vel_err
    scene = Scene(positions, radii, prefs, others, max_speeds, S, speeds, other_speeds, a1, pos_err, vel_err)
    hard = Hard(area_n, area_b, act_c, act_l, poly_n, apothem_factor)
    hz = Horizon(time_horizon, 1.0 / time_horizon, 1.0 / time_step, 1.0 + radius_margin, clearance)
    v, fb, sat, viol, nn, dropped = _solve_all(scene, hard, hz, search, neighbor_dist, max_neighbors)
    return _OK, -1, v, fb, sat, viol, nn, dropped
