"""Neighbour search of the ORCA shield: which pairs get a line (RVO2's ``KdTree``, exactly).

By default the culling does not change the answer: a line is dropped only when its half-plane
contains the whole speed disc D(0, v_max), and :func:`exact_cull_radius` bounds the gap beyond
which that always holds, so a grid query with that reach finds every pair whose line can bind,
in O(n) expected time for bounded density. The RVO2-style limits (``neighbor_dist``,
``max_neighbors``) are an option for speed; the pairs they drop that could touch within tau are
reported, because the collision guarantee then no longer covers them.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np

from swarm_cov_env.geometry.grid import build_grid

#: Relative safety factor on culling radii, so that rounding can never turn a pair the proof
#: says is harmless into one that is not.
_CULL_SAFETY = 1e-9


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
    """Count (fill False) or write (fill True) the rows of :func:`find_dropped_pairs`."""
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
def find_dropped_pairs(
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


def exact_cull_radius(max_speed, max_pref_speed, max_semi_axis, time_horizon):
    """Gap beyond which a pair's ORCA half-plane always contains D(0, v_max).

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


# --------------------------------------------------------------------------------------------
# Candidate search for the per-agent loop
# --------------------------------------------------------------------------------------------

#: Candidate search of :func:`swarm_cov_env.orca.safe_velocities`: every other agent by index,
#: the grid with the exact culling reach, or the grid with RVO2's neighbour limits.
ALL_PAIRS, EXACT_GRID, RVO2_LIMITS = 0, 1, 2

#: A uniform grid over the agents: origin, cell side, cell counts, the counting-sort ``starts``
#: and ``order`` of :func:`~swarm_cov_env.geometry.grid.build_grid`, and the cells searched on
#: each side (``k_cells``).
Grid = namedtuple("Grid", ["xmin", "ymin", "cell", "nx", "ny", "starts", "order", "k_cells"])


@numba.njit(cache=True)
def search_reach(search, positions, radii, max_speeds, pref_speeds, other_speeds, a1, time_horizon, infl,
                  clearance, neighbor_dist):
    """Query radius of the grid: the exact culling reach, or RVO2's neighbour distance widened
    to every pair that could touch within tau (so that dropped pairs can be reported)."""
    r_max = radii.max()
    v_max_all = max_speeds.max()
    p_max = max(pref_speeds.max(), other_speeds.max())
    a1_max = a1.max()
    if search == EXACT_GRID:
        # The proof is in exact_cull_radius.
        rho = time_horizon * (2.0 * v_max_all + 4.0 * p_max + 2.0 * a1_max)
        return (2.0 * r_max * infl + clearance + rho) * (1.0 + _CULL_SAFETY) + 1e-300
    # Could touch within tau: gap <= tau * (v_max_i + v_max_j + a1_i + a1_j).
    touch = 2.0 * r_max * infl + time_horizon * (2.0 * v_max_all + 2.0 * a1_max)
    return max(neighbor_dist, touch) * (1.0 + _CULL_SAFETY) + 1e-300


@numba.njit(cache=True)
def search_grid(positions, reach):
    """The grid for queries of radius ``reach`` (n >= 2 agents)."""
    # Every pair lies within the bounding box's diagonal: never search farther (this also
    # keeps neighbor_dist = inf finite).
    diag = math.hypot(
        positions[:, 0].max() - positions[:, 0].min(),
        positions[:, 1].max() - positions[:, 1].min(),
    )
    reach = min(reach, diag * (1.0 + _CULL_SAFETY) + 1e-9)
    xmin, ymin, cell, gnx, gny, starts, order = build_grid(positions, 0.5 * reach)
    return Grid(xmin, ymin, cell, gnx, gny, starts, order, int(math.ceil(reach / cell)))


@numba.njit(cache=True)
def no_grid():
    """A placeholder grid of the same type, for the all-pairs search."""
    return Grid(0.0, 0.0, 1.0, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64), 0)


@numba.njit(cache=True, inline="always")
def all_candidates(i, n, cand):
    """Every other agent, by index, into ``cand``; returns the count."""
    for k in range(n - 1):
        cand[k] = k + (k >= i)
    return max(n - 1, 0)


@numba.njit(cache=True, inline="always")
def grid_candidates(xmin, ymin, cell, gnx, gny, starts, order, k, positions, i, cand, cand_d, with_dist):
    """The agents in the grid cells within k of agent i's (i excluded), in grid order.

    The grid is the fields of a :data:`Grid`, passed one by one (a tuple would be
    reference-counted per call).

    Writes them to ``cand`` and, ``with_dist``, their squared distances to ``cand_d``;
    returns the count.
    """
    xi = positions[i, 0]
    yi = positions[i, 1]
    gx = min(int((xi - xmin) / cell), gnx - 1)
    gy = min(int((yi - ymin) / cell), gny - 1)
    n_cand = 0
    for ux in range(max(0, gx - k), min(gnx, gx + k + 1)):
        for uy in range(max(0, gy - k), min(gny, gy + k + 1)):
            c = ux * gny + uy
            for q in range(starts[c], starts[c + 1]):
                j = order[q]
                if j == i:
                    continue
                cand[n_cand] = j
                if with_dist:
                    cx = positions[j, 0] - xi
                    cy = positions[j, 1] - yi
                    cand_d[n_cand] = cx * cx + cy * cy
                n_cand += 1
    return n_cand


@numba.njit(cache=True, inline="always")
def keep_neighbors(cand, cand_d, n_cand, nd_sq, max_neighbors, nb_j, nb_d):
    """The ``max_neighbors`` nearest candidates closer than sqrt(nd_sq), nearest first.

    RVO2's ``insertAgentNeighbor``, ties broken by index (so the result does not depend on
    the candidates' order). Returns the count kept in ``nb_j`` / ``nb_d``.
    """
    n_nb = 0
    if max_neighbors <= 0:
        return 0
    for idx in range(n_cand):
        j = cand[idx]
        dsq = cand_d[idx]
        if not dsq < nd_sq:
            continue
        if n_nb == max_neighbors:
            last = n_nb - 1
            if dsq > nb_d[last] or (dsq == nb_d[last] and j > nb_j[last]):
                continue
            pos = last
        else:
            pos = n_nb
            n_nb += 1
        while pos > 0 and (dsq < nb_d[pos - 1] or (dsq == nb_d[pos - 1] and j < nb_j[pos - 1])):
            nb_d[pos] = nb_d[pos - 1]
            nb_j[pos] = nb_j[pos - 1]
            pos -= 1
        nb_d[pos] = dsq
        nb_j[pos] = j
    return n_nb


@numba.njit(cache=True, inline="always")
def report_dropped(i, cand, cand_d, n_cand, stamp, radii, max_speeds, a1, time_horizon, infl,
                    drop_buf, n_dropped):
    """Append rows (i, j) for candidates j not stamped as kept that could touch within tau.

    Rows beyond ``drop_buf``'s capacity are only counted (the caller redoes the report
    exactly); agent i's rows are sorted by j. Returns the new count.
    """
    row_start = n_dropped
    drop_cap = drop_buf.shape[0]
    for idx in range(n_cand):
        j = cand[idx]
        if stamp[j] == i:
            continue
        lim = (radii[i] + radii[j]) * infl + time_horizon * (
            max_speeds[i] + max_speeds[j] + a1[i] + a1[j]
        ) * (1.0 + _CULL_SAFETY)
        if cand_d[idx] <= lim * lim:
            if n_dropped < drop_cap:
                drop_buf[n_dropped, 0] = i
                drop_buf[n_dropped, 1] = j
            n_dropped += 1
    if n_dropped <= drop_cap:
        # Rows sorted by j: the report does not depend on the grid's visiting order.
        _insertion_sort_1d(drop_buf[row_start:n_dropped, 1])
    return n_dropped


@numba.njit(cache=True, inline="always")
def cannot_bind(dist_sq, R_infl, rel_speed, pref_speed, max_speed, a1_i, a1_j, time_horizon):
    """Exact rejection (proof in exact_cull_radius): far enough apart, the pair's half-plane
    contains all of D(0, v_max)."""
    reach_ij = time_horizon * (rel_speed + 2.0 * pref_speed + 2.0 * max_speed + a1_i + a1_j) * (1.0 + _CULL_SAFETY)
    lim = R_infl + reach_ij
    return dist_sq >= lim * lim and dist_sq > R_infl * R_infl
