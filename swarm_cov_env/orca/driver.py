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

from .lines import (
    fill_actuator_lines,
    fill_area_lines,
    pair_geometry,
    sort_lines_by_other,
    store_line,
    support_shift,
)
from .lp import max_line_violation, solve_agent
from .neighbors import (
    ALL_PAIRS,
    EXACT_GRID,
    RVO2_LIMITS,
    all_candidates,
    cannot_bind,
    find_dropped_pairs,
    grid_candidates,
    keep_neighbors,
    no_grid,
    report_dropped,
    search_grid,
    search_reach,
)
from .validate import STATUS_OK, validate_values

#: Pair parameters: tau, 1 / tau, 1 / dt, 1 + radius margin, safety buffer.
Horizon = namedtuple("Horizon", ["tau", "inv_tau", "inv_dt", "infl", "clearance"])


@numba.njit(cache=True)
def speeds_and_axes(prefs, others, S):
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


@numba.njit(cache=True)
def _same_rows(a, b):
    """a == b row for row (NaN differs from itself: such input takes the per-agent path)."""
    for i in range(a.shape[0]):
        if a[i, 0] != b[i, 0] or a[i, 1] != b[i, 1]:
            return False
    return True


@numba.njit(cache=True)
def _grown(pend, pend_j, pend_next, need):
    """The pending-line arrays with room for at least ``need`` rows (doubled), rows kept."""
    cap = max(2 * pend.shape[0], need)
    new = np.empty((cap, 4))
    new_j = np.empty(cap, dtype=np.int64)
    new_next = np.empty(cap, dtype=np.int64)
    for k in range(pend.shape[0]):
        for col in range(4):
            new[k, col] = pend[k, col]
        new_j[k] = pend_j[k]
        new_next[k] = pend_next[k]
    return new, new_j, new_next


@numba.njit(cache=True, inline="always")
def _pair_inputs(positions, radii, others, i, j, xi, yi, vax, vay, infl, clearance):
    """One pair's inputs: c = x_j - x_i, v_ij = v_i^pref - v_j^pref (2.24) and the combined radius
    R = r_i + r_j, R (1 + margin) and R (1 + margin) + b (the safety buffer).

    (xi, yi) = x_i and (vax, vay) = v_i^pref, read once per agent by the caller.

    Returns:
        (cx, cy, vx, vy, R_true, R_sep, R_infl).
    """
    cx = positions[j, 0] - xi
    cy = positions[j, 1] - yi
    R_true = radii[i] + radii[j]
    R_sep = R_true * infl
    R_infl = R_sep + clearance
    vx = vax - others[j, 0]
    vy = vay - others[j, 1]
    return cx, cy, vx, vy, R_true, R_sep, R_infl


@numba.njit(cache=True, inline="always")
def _append_line(lines, line_j, m, n_hard, j, px, py, nx, ny):
    """Row m of ``lines`` (cap, 4): the ORCA line through (px, py) with normal (nx, ny), against
    agent j (recorded at line_j[m - n_hard]); returns m + 1."""
    store_line(lines, m, px, py, nx, ny)
    line_j[m - n_hard] = j
    return m + 1


@numba.njit(cache=True, inline="always")
def _take_waiting_lines(lines, line_j, n_hard, k, pend, pend_j, pend_next):
    """The lines the lower indices pushed for an agent, in push (index) order, into ``lines``
    from row n_hard on and their other agents into ``line_j`` from 0; returns the row after them.

    ``k``: the agent's first waiting row of ``pend`` (w, 4), -1 for none; ``pend_j`` (w,) holds
    the agent that pushed each row, ``pend_next`` (w,) the next row of the same list (-1: last).
    """
    m = n_hard
    while k >= 0:
        for col in range(4):
            lines[m, col] = pend[k, col]
        line_j[m - n_hard] = pend_j[k]
        m += 1
        k = pend_next[k]
    return m


@numba.njit(cache=True, inline="always")
def _later_candidates(i, positions, reach_sq, xmin, ymin, cell, gnx, gny, k, starts, order, cand):
    """The agents j > i closer to agent i than sqrt(reach_sq), into ``cand`` in grid order;
    returns the count.

    The grid is the fields of a :data:`~.neighbors.Grid`, passed one by one. Branch-free, from
    the block's columns of cells (contiguous in ``order``): both per-pair tests would reject the
    agents beyond the reach.
    """
    xi = positions[i, 0]
    yi = positions[i, 1]
    count = 0
    gx = min(int((xi - xmin) / cell), gnx - 1)
    gy = min(int((yi - ymin) / cell), gny - 1)
    for ux in range(max(0, gx - k), min(gnx, gx + k + 1)):
        for q in range(starts[ux * gny + max(0, gy - k)], starts[ux * gny + min(gny, gy + k + 1)]):
            j = order[q]
            cx = positions[j, 0] - xi
            cy = positions[j, 1] - yi
            cand[count] = j
            count += 1 if (j > i and cx * cx + cy * cy < reach_sq) else 0
    return count


@numba.njit(cache=True, inline="always")
def _lines_both_ways(i, cand, count, positions, radii, prefs, others, speeds, max_speeds, a1, S, vel_err, tau,
                     inv_tau, inv_dt, infl, clearance, lines, line_j, n_hard, m, pend, pend_j, pend_next, head, tail,
                     n_pend):
    """Agent i's ORCA lines against the later agents cand[:count] and theirs against i, from one
    geometry call per pair ("proposed" mode: v_j^pref is row j of ``prefs`` on both sides).

    i's line (2.26) goes to row m on of ``lines`` (cap, 4), its other agent to ``line_j``; j's
    line, the point v_j^pref - w / 2 and the normal -n (the geometry is antisymmetric bit for
    bit: :func:`~.lines._pair_offset`), goes to row n_pend on of ``pend`` (w, 4), appended to j's
    list (``pend_j``, ``pend_next`` (w,); ``head``, ``tail`` (n,) each list's first and last
    row). A pair the exact rejection proves harmless to one side, or whose half-plane holds that
    side's speed disc, adds no line for it. ``pend`` has room for ``count`` more rows.

    Returns:
        (m, n_pend): the rows after i's lines and after the pushed ones.
    """
    xi = positions[i, 0]
    yi = positions[i, 1]
    vax = prefs[i, 0]
    vay = prefs[i, 1]
    vmax = max_speeds[i]
    for idx in range(count):
        j = cand[idx]
        cx, cy, vx, vy, R_true, R_sep, R_infl = _pair_inputs(positions, radii, others, i, j, xi, yi, vax, vay, infl,
                                                             clearance)
        dist_sq = cx * cx + cy * cy
        rel_speed = math.sqrt(vx * vx + vy * vy)
        skip_i = cannot_bind(dist_sq, R_infl, rel_speed, speeds[i], vmax, a1[i], a1[j], tau)
        # j's own test: c and v_ij negated give the same squares and norm.
        skip_j = cannot_bind(dist_sq, R_infl, rel_speed, speeds[j], max_speeds[j], a1[j], a1[i], tau)
        if skip_i and skip_j:
            continue
        wx, wy, nx, ny, _ = pair_geometry(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt, -1.0)
        wx, wy = support_shift(wx, wy, nx, ny, S, i, j, vel_err[i] + vel_err[j] if vel_err.shape[0] > 0 else 0.0)
        if not skip_i:
            px = vax + 0.5 * wx  # (2.26)
            py = vay + 0.5 * wy
            if not px * nx + py * ny <= -vmax:  # (else its half-plane holds the speed disc)
                m = _append_line(lines, line_j, m, n_hard, j, px, py, nx, ny)
        if not skip_j:
            # j's line: its point v_j^pref + (-w) / 2, its normal -n.
            px = prefs[j, 0] + 0.5 * -wx
            py = prefs[j, 1] + 0.5 * -wy
            if not px * -nx + py * -ny <= -max_speeds[j]:
                store_line(pend, n_pend, px, py, -nx, -ny)
                pend_j[n_pend] = i
                pend_next[n_pend] = -1
                if tail[j] < 0:
                    head[j] = n_pend
                else:
                    pend_next[tail[j]] = n_pend
                tail[j] = n_pend
                n_pend += 1
    return m, n_pend


@numba.njit(cache=True, inline="always")
def _record_agent(i, velocities, fallback, saturated, max_violation, n_neighbors, x, y, fb, sat, worst, n_lines):
    """Row i of the outputs: the new velocity (x, y), its fallback and saturation flags, the
    largest ORCA violation and the number of ORCA lines."""
    velocities[i, 0] = x
    velocities[i, 1] = y
    fallback[i] = fb
    saturated[i] = sat
    max_violation[i] = worst
    n_neighbors[i] = n_lines


@numba.njit(cache=True, inline="always")
def _waiting_lists(n, work_f, work_i):
    """Empty waiting lists for n agents (n = 0 outside the symmetric pass): (pend (w, 4), pend_j,
    pend_next (w,), head, tail (n,)) for w = WORK_ROWS n rows; pend, pend_j and pend_next are views
    of the caller's ``work_f`` / ``work_i`` when those are that large, else fresh arrays."""
    rows = WORK_ROWS * n
    head = np.full(n, -1, dtype=np.int64)
    tail = np.full(n, -1, dtype=np.int64)
    if work_f.shape[0] >= 4 * rows and work_i.shape[0] >= 2 * rows:
        return work_f[:4 * rows].reshape((rows, 4)), work_i[:rows], work_i[rows:2 * rows], head, tail
    return np.empty((rows, 4)), np.empty(rows, dtype=np.int64), np.empty(rows, dtype=np.int64), head, tail


@numba.njit(cache=True, inline="always")
def _limited_neighbors(positions, radii, max_speeds, a1, tau, infl, grid, neighbor_dist, max_neighbors, buffers):
    """RVO2's limits, for every agent ahead of the loop: its ``max_neighbors`` nearest candidates
    closer than ``neighbor_dist``, nearest first (``kept`` (n, max(1, max_neighbors)), ``kept_n``
    (n,) of them), and the others that could touch within tau, reported as rows (i, j) of
    ``drop_buf`` (p, 2) (rows past its end are only counted: the report is then redone exactly).
    The candidates of :func:`_solve_agents`'s ``buffers`` are its scratch.

    Returns:
        (kept, kept_n, drop_buf, n_dropped).
    """
    n = positions.shape[0]
    _, _, _, cand, cand_d = buffers
    kept = np.empty((n, max(1, max_neighbors)), dtype=np.int64)
    kept_n = np.zeros(n, dtype=np.int64)
    drop_buf = np.empty((min(64 * n, 1 << 21), 2), dtype=np.int64)
    nb_j = np.empty(max(1, max_neighbors), dtype=np.int64)
    nb_d = np.empty(max(1, max_neighbors))
    stamp = np.full(n, -1, dtype=np.int64)
    n_dropped = 0
    for i in range(n):
        count = grid_candidates(grid.xmin, grid.ymin, grid.cell, grid.nx, grid.ny, grid.starts, grid.order,
                                 grid.k_cells, positions, i, cand, cand_d, True)
        n_nb = keep_neighbors(cand, cand_d, count, neighbor_dist * neighbor_dist, max_neighbors, nb_j, nb_d)
        for idx in range(n_nb):
            kept[i, idx] = nb_j[idx]
            stamp[nb_j[idx]] = i
        kept_n[i] = n_nb
        n_dropped = report_dropped(i, cand, cand_d, count, stamp, radii, max_speeds, a1, tau, infl, drop_buf,
                                    n_dropped)
    return kept, kept_n, drop_buf, n_dropped


@numba.njit(cache=True, inline="always")
def _dropped_report(limits, n_dropped, drop_buf, positions, radii, max_speeds, a1, tau, infl, kept, kept_n, grid):
    """The dropped pairs, (p, 2) int64 rows (i, j): none without limits, else the buffer's rows,
    or, when they overflowed it, the report redone in two exact passes."""
    if not limits:
        return np.empty((0, 2), dtype=np.int64)
    if n_dropped <= drop_buf.shape[0]:
        return drop_buf[:n_dropped].copy()
    return find_dropped_pairs(positions, radii, max_speeds, a1, tau, infl, kept, kept_n, grid.xmin, grid.ymin, grid.cell,
                          grid.nx, grid.ny, grid.starts, grid.order, grid.k_cells)


@numba.njit(cache=True, inline="always")
def _solve_agents(positions, radii, prefs, others, max_speeds, S, speeds, a1, pos_err, vel_err, area_n, area_b,
                  act_c, act_l, poly_n, apothem_factor, hz, search, sym, reach_sq, grid, velocities, fallback,
                  saturated, max_violation, n_neighbors, buffers, waiting, limited):
    """The loop of thesis Algorithm 1 over the agents of :func:`_solve_all`, which builds the
    search: ``grid`` and ``reach_sq`` (the candidates' grid and squared reach), ``sym`` (the
    symmetric exact pass), ``buffers`` (lines, proj (cap, 4), line_j, cand, cand_d (n,): one
    agent's lines, the LP's scratch, each line's other agent, the candidates and their squared
    distances, reused by every agent), ``waiting`` (:func:`_waiting_lists`) and ``limited``
    (:func:`_limited_neighbors`, or empty arrays without limits). Writes the outputs as
    :func:`_solve_all` and returns its dropped pairs.

    Each agent: its hard lines (area, actuator), its ORCA lines (2.26) against the candidates, the
    LP (2.29). What reads this function's arrays on every pass is written out here, not in
    inlined helpers, wherever such a helper would call a compiled function or hold its arrays
    across the pair geometry (the hard lines, the ORCA lines against per-agent candidates, the
    LP): numba then reference-counts the helper's array arguments, atomically, on every call
    (helpers for those three cost about 1 us more per 8-agent call). The symmetric pass's helpers
    pay that once per agent, less than the per-pair count of S that
    :func:`~.lines.support_shift` saves there.
    """
    lines, proj, line_j, cand, cand_d = buffers
    pend, pend_j, pend_next, head, tail = waiting
    kept, kept_n, drop_buf, n_dropped = limited
    tau, inv_tau, inv_dt, infl, clearance = hz
    n = positions.shape[0]
    n_area = area_n.shape[0]
    n_act = act_c.shape[0]
    n_pend = 0
    for i in range(n):
        # Agent i's hard lines, area then actuator (area lines with position bounds: (max(b - m . x_hat
        # - rho, 0) - mu) / dt - h(m) - delta, mu the rounding margin, scaled by v_max + ||v_hat||).
        if n_area > 0:
            step_speed = max_speeds[i]
            if n_act > 0:
                step_speed += math.sqrt(act_c[i, 0] * act_c[i, 0] + act_c[i, 1] * act_c[i, 1])
            fill_area_lines(lines, area_n, area_b, positions[i, 0], positions[i, 1], S, i, inv_dt, pos_err,
                             vel_err, step_speed)
        if n_act > 0:
            fill_actuator_lines(lines, n_area, act_c[i, 0], act_c[i, 1], act_l[i] * apothem_factor, poly_n)
        n_hard = n_area + poly_n.shape[0] if n_act > 0 else n_area
        xi, yi, vax, vay, vmax = positions[i, 0], positions[i, 1], prefs[i, 0], prefs[i, 1], max_speeds[i]
        m = n_hard
        if sym:
            # The lines the lower indices pushed for i, then i's own against j > i.
            own = _take_waiting_lines(lines, line_j, n_hard, head[i], pend, pend_j, pend_next)
            count = _later_candidates(i, positions, reach_sq, grid.xmin, grid.ymin, grid.cell, grid.nx, grid.ny,
                                      grid.k_cells, grid.starts, grid.order, cand)
            if n_pend + count > pend.shape[0]:
                pend, pend_j, pend_next = _grown(pend, pend_j, pend_next, n_pend + count)
            m, n_pend = _lines_both_ways(i, cand, count, positions, radii, prefs, others, speeds, max_speeds, a1, S,
                                         vel_err, tau, inv_tau, inv_dt, infl, clearance, lines, line_j, n_hard, own,
                                         pend, pend_j, pend_next, head, tail, n_pend)
            sort_lines_by_other(lines, own, m, line_j[own - n_hard:])  # j > i: index order after those
            # Done with i's lines: the loop below gets no candidate. (One flat sequence: the same
            # code nested under an else ran the 8-agent call 0.25 us slower; numba's code layout.)
            count = 0
        elif search == ALL_PAIRS:
            count = all_candidates(i, n, cand)
        elif search == EXACT_GRID:
            count = grid_candidates(grid.xmin, grid.ymin, grid.cell, grid.nx, grid.ny, grid.starts, grid.order,
                                     grid.k_cells, positions, i, cand, cand_d, False)
        else:
            count = kept_n[i]
            for idx in range(count):
                cand[idx] = kept[i, idx]  # (RVO2's limits: the kept neighbours, nearest first)
        # Agent i's ORCA lines against cand[:count], from row m. A pair the exact rejection proves
        # harmless, or whose half-plane contains the whole speed disc, adds no line (it cannot bind).
        for idx in range(count):
            j = cand[idx]
            cx, cy, vx, vy, R_true, R_sep, R_infl = _pair_inputs(positions, radii, others, i, j, xi, yi, vax, vay,
                                                                 infl, clearance)
            if cannot_bind(cx * cx + cy * cy, R_infl, math.sqrt(vx * vx + vy * vy), speeds[i], vmax, a1[i], a1[j],
                            tau):
                continue
            dx, dy, nx, ny, _ = pair_geometry(cx, cy, vx, vy, R_true, R_sep, R_infl, inv_tau, inv_dt,
                                               1.0 if i > j else -1.0)
            dx, dy = support_shift(dx, dy, nx, ny, S, i, j, vel_err[i] + vel_err[j] if vel_err.shape[0] > 0 else 0.0)
            px = vax + 0.5 * dx  # (2.26)
            py = vay + 0.5 * dy
            if not px * nx + py * ny <= -vmax:
                m = _append_line(lines, line_j, m, n_hard, j, px, py, nx, ny)
        if search == EXACT_GRID and not sym:
            sort_lines_by_other(lines, n_hard, m, line_j)  # index order, as all pairs: same LP
        if m == 0 and vax * vax + vay * vay <= vmax * vmax:
            # No line at all and v_pref in the speed disc: the LP's answer, without the call.
            x, y, fb, sat, worst = vax, vay, False, False, 0.0
        else:
            if n_act > 0:
                act_x, act_y, act_lim = act_c[i, 0], act_c[i, 1], act_l[i]
            else:
                act_x, act_y, act_lim = 0.0, 0.0, -1.0
            x, y, fb, sat = solve_agent(lines, n_area, n_hard, m, vmax, vax, vay, proj, act_x, act_y, act_lim)
            worst = 0.0
            if fb and m > n_hard:
                worst = max_line_violation(lines, n_hard, m, x, y)
                worst = worst if worst > 0.0 else 0.0
        _record_agent(i, velocities, fallback, saturated, max_violation, n_neighbors, x, y, fb, sat, worst,
                      m - n_hard)
    return _dropped_report(search == RVO2_LIMITS, n_dropped, drop_buf, positions, radii, max_speeds, a1, tau, infl,
                           kept, kept_n, grid)


@numba.njit(cache=True)
def _solve_all(positions, radii, prefs, others, max_speeds, S, speeds, other_speeds, a1, pos_err, vel_err, area_n,
               area_b, act_c, act_l, poly_n, apothem_factor, hz, search, neighbor_dist, max_neighbors, velocities,
               fallback, saturated, max_violation, n_neighbors, work_f, work_i):
    """Every agent's new velocity; the loop of thesis Algorithm 1 (:func:`_solve_agents`), after
    the search it needs.

    Writes velocities (n, 2), fallback, saturated (n,) bool, max_violation (n,) and
    n_neighbors (n,) int64 (the caller owns them: a prepared solver reuses its buffers).
    ``work_f`` (4 WORK_ROWS n) and ``work_i`` (2 WORK_ROWS n), when that large, hold the exact pass's waiting
    lines (a caller that keeps them between calls spares the page faults of a fresh megabyte
    at 1000 agents); smaller ones (empty) are replaced by fresh arrays.

    Exact grid search with v_B^pref = v_B's own row ("proposed" mode, the shield's) is
    symmetric: a pair's two lines come from one geometry call (:func:`_lines_both_ways`), at the
    lower index's turn; the higher index's line waits in a linked list (pushed in index order, so
    it arrives sorted). Same lines, same order, same LP: the same answer. The work arrays have
    room for WORK_ROWS pushed lines per agent (a crowd at tau = 2 needs about 21); more grow them.

    Returns:
        dropped: (p, 2) int64 rows (i, j), empty in exact mode.
    """
    # The loop gets plain arrays, and tuples of them built here once: building or unpacking a
    # tuple of arrays on every pass reference-counts every member, atomically, which cost more
    # than the whole loop at n = 8.
    n = positions.shape[0]
    if n <= 1:
        search = ALL_PAIRS  # no pair to search for
    tau, _, _, infl, clearance = hz
    reach_sq = 0.0
    if search == ALL_PAIRS:
        grid = no_grid()
    else:
        reach = search_reach(search, positions, radii, max_speeds, speeds, other_speeds, a1, tau, infl,
                              clearance, neighbor_dist)
        grid = search_grid(positions, reach)
        reach_sq = reach * reach
    sym = search == EXACT_GRID and _same_rows(prefs, others)
    cap = area_n.shape[0] + poly_n.shape[0] + n
    buffers = (np.empty((cap, 4)), np.empty((cap, 4)), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64),
               np.empty(n))
    if search == RVO2_LIMITS:
        limited = _limited_neighbors(positions, radii, max_speeds, a1, tau, infl, grid, neighbor_dist, max_neighbors,
                                     buffers)
    else:
        limited = (np.empty((0, 1), dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, 2), dtype=np.int64), 0)
    # (Inlined, and the last use of all it is given: numba counts no reference for the call. At
    # most 30 arguments: Python passes more as *args, which numba does not inline.)
    waiting = _waiting_lists(n if sym else 0, work_f, work_i)
    return _solve_agents(positions, radii, prefs, others, max_speeds, S, speeds, a1, pos_err, vel_err, area_n, area_b,
                         act_c, act_l, poly_n, apothem_factor, hz, search, sym, reach_sq, grid, velocities, fallback,
                         saturated, max_violation, n_neighbors, buffers, waiting, limited)


@numba.njit(cache=True)
def _core_with_errors(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
                      apothem_factor, time_horizon, time_step, radius_margin, clearance, search, neighbor_dist,
                      max_neighbors, validate, pos_err, vel_err):
    """Validate (optionally) and solve, in one compiled call, with position bounds and extra
    velocity-error discs ((n,) each, or both empty for exact positions; ``radii`` already grown
    by ``pos_err``): the area lines tighten by rho / dt + delta,
    the support sums grow by delta_A + delta_B, and the culling uses a1 + delta.

    Returns:
        (code, index, velocities, fallback, saturated, max_violation, n_neighbors, dropped):
        code 0 when the values are fine, else the validator's code and the arrays are empty.
    """
    n = positions.shape[0]
    velocities = np.empty((n, 2))
    fallback = np.zeros(n, dtype=np.bool_)
    saturated = np.zeros(n, dtype=np.bool_)
    max_violation = np.zeros(n)
    n_neighbors = np.zeros(n, dtype=np.int64)
    code, k, dropped = core_into(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l,
                                  poly_n, apothem_factor, time_horizon, time_step, radius_margin, clearance, search,
                                  neighbor_dist, max_neighbors, validate, pos_err, vel_err, velocities, fallback,
                                  saturated, max_violation, n_neighbors, np.empty(0), np.empty(0, dtype=np.int64))
    if code != STATUS_OK:
        return (
            code, k, np.empty((0, 2)), np.empty(0, dtype=np.bool_), np.empty(0, dtype=np.bool_),
            np.empty(0), np.empty(0, dtype=np.int64), dropped,
        )
    return code, k, velocities, fallback, saturated, max_violation, n_neighbors, dropped


@numba.njit(cache=True)
def core_into(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
               apothem_factor, time_horizon, time_step, radius_margin, clearance, search, neighbor_dist,
               max_neighbors, validate, pos_err, vel_err, velocities, fallback, saturated, max_violation,
               n_neighbors, work_f, work_i):
    """:func:`_core_with_errors` into the caller's arrays (velocities (n, 2), fallback,
    saturated, max_violation, n_neighbors (n,)): one compiled call with nothing to box but the
    dropped pairs, which is what :func:`~swarm_cov_env.orca.safe_velocities` and
    :class:`~swarm_cov_env.orca.OrcaSolver` call.

    Returns:
        (code, index, dropped): code 0 when the values are fine, else the validator's code
        (the outputs are then left unwritten and ``dropped`` is empty).
    """
    if validate:
        code, k = validate_values(positions, radii, prefs, others, max_speeds, S, area_n, act_c, act_l)
        if code != STATUS_OK:
            return code, k, np.empty((0, 2), dtype=np.int64)
    return STATUS_OK, -1, solve_scene(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l,
                                 poly_n, apothem_factor, time_horizon, time_step, radius_margin, clearance, search,
                                 neighbor_dist, max_neighbors, pos_err, vel_err, velocities, fallback, saturated,
                                 max_violation, n_neighbors, work_f, work_i)


@numba.njit(cache=True)
def solve_scene(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
                 apothem_factor, time_horizon, time_step, radius_margin, clearance, search, neighbor_dist,
                 max_neighbors, pos_err, vel_err, velocities, fallback, saturated, max_violation, n_neighbors,
                 work_f, work_i):
    """The validated inputs as :func:`_solve_all`'s scene, then :func:`_solve_all`; returns
    the dropped pairs."""
    speeds, other_speeds, a1 = speeds_and_axes(prefs, others, S)
    if vel_err.shape[0] > 0:
        # The largest error of an agent's ground velocity is a1 + delta: the culling bound and
        # the dropped-pair reach hold with it (h_A(n) + delta_A <= a1_A + delta_A).
        a1 = a1 + vel_err
    hz = Horizon(time_horizon, 1.0 / time_horizon, 1.0 / time_step, 1.0 + radius_margin, clearance)
    return _solve_all(positions, radii, prefs, others, max_speeds, S, speeds, other_speeds, a1, pos_err, vel_err,
                      area_n, area_b, act_c, act_l, poly_n, apothem_factor, hz, search, neighbor_dist,
                      max_neighbors, velocities, fallback, saturated, max_violation, n_neighbors, work_f, work_i)


#: Waiting lines per agent that a caller's work arrays for :func:`_solve_all` should hold:
#: ``work_f`` of 4 * WORK_ROWS * n floats and ``work_i`` of 2 * WORK_ROWS * n integers.
WORK_ROWS = 24

#: Layout of :class:`~swarm_cov_env.orca.OrcaSolver`'s constants: the integer header of
#: ``fixed_i`` (counts and search settings) and the scalar tail of ``fixed_f``.
(FI_AREA, FI_ACTUATORS, FI_SIDES, FI_ERRORS, FI_SEARCH, FI_MAX_NEIGHBORS, FI_VALIDATE) = range(7)
(FF_APOTHEM, FF_HORIZON, FF_STEP, FF_MARGIN, FF_CLEARANCE, FF_NEIGHBOR_DIST) = range(6)
N_FIXED_SCALARS = 6


@numba.njit(cache=True)
def core_packed(fixed_f, fixed_i, positions, prefs, others, S, act_c, out_f, out_b, out_i, out_dropped, work_f,
                 work_i):
    """:func:`core_into` for a prepared solver: the constants packed in two flat arrays and
    the outputs in four, so that one call passes eleven arrays and returns two integers (the
    dispatch of each argument and the boxing of each returned array are fixed costs that
    dominate a handful of agents).

    ``fixed_f`` holds plan radii, max speeds, max thrusts (n_act), position bounds and extra
    velocity errors (n_err each), area normals (2 k) and offsets (k), polygon normals
    (2 s), then the :data:`N_FIXED_SCALARS` scalars (``FF_*``); ``fixed_i`` the counts and
    settings (``FI_*``). ``out_f`` = velocities (2 n) | max_violation (n); ``out_b`` =
    fallback (n) | saturated (n) | ...; ``out_i`` = n_neighbors (n); ``out_dropped`` takes
    the dropped pairs if they fit; ``work_f``, ``work_i`` as in :func:`_solve_all`. The step's
    arrays are validated (NaN/inf, ellipses) when ``fixed_i[FI_VALIDATE]``; the constants
    were, once.

    Returns:
        (code, index, n_dropped): the validator's code and index as :func:`core_into`; the
        number of dropped pairs, written to ``out_dropped`` only when they fit (otherwise the
        caller grows it and calls again).
    """
    n = positions.shape[0]
    k = fixed_i[FI_AREA]
    n_act = fixed_i[FI_ACTUATORS]
    sides = fixed_i[FI_SIDES]
    n_err = fixed_i[FI_ERRORS]
    at = 0
    radii = fixed_f[at:at + n]
    at += n
    max_speeds = fixed_f[at:at + n]
    at += n
    act_l = fixed_f[at:at + n_act]
    at += n_act
    pos_err = fixed_f[at:at + n_err]
    at += n_err
    vel_err = fixed_f[at:at + n_err]
    at += n_err
    area_n = fixed_f[at:at + 2 * k].reshape((k, 2))
    at += 2 * k
    area_b = fixed_f[at:at + k]
    at += k
    poly_n = fixed_f[at:at + 2 * sides].reshape((sides, 2))
    at += 2 * sides
    if fixed_i[FI_VALIDATE]:
        # One pass that any NaN or inf turns into NaN (x * 0 is NaN for both); the full
        # validator names the first bad entry, and checks the ellipses, when there are any.
        acc = 0.0
        for i in range(n):
            acc += (positions[i, 0] * 0.0 + positions[i, 1] * 0.0 + prefs[i, 0] * 0.0 + prefs[i, 1] * 0.0
                    + others[i, 0] * 0.0 + others[i, 1] * 0.0)
        for i in range(act_c.shape[0]):
            acc += act_c[i, 0] * 0.0 + act_c[i, 1] * 0.0
        if not acc == 0.0 or S.shape[0] > 0:
            empty = fixed_f[:0]
            code, bad = validate_values(positions, empty, prefs, others, empty, S, area_n[:0], act_c, empty)
            if code != STATUS_OK:
                return code, bad, 0
    dropped = solve_scene(positions, radii, prefs, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
                           fixed_f[at + FF_APOTHEM], fixed_f[at + FF_HORIZON], fixed_f[at + FF_STEP],
                           fixed_f[at + FF_MARGIN], fixed_f[at + FF_CLEARANCE], fixed_i[FI_SEARCH],
                           fixed_f[at + FF_NEIGHBOR_DIST], fixed_i[FI_MAX_NEIGHBORS], pos_err, vel_err,
                           out_f[:2 * n].reshape((n, 2)), out_b[:n], out_b[n:2 * n], out_f[2 * n:3 * n], out_i,
                           work_f, work_i)
    n_dropped = dropped.shape[0]
    if n_dropped <= out_dropped.shape[0]:
        for p in range(n_dropped):
            out_dropped[p, 0] = dropped[p, 0]
            out_dropped[p, 1] = dropped[p, 1]
    return STATUS_OK, -1, n_dropped
