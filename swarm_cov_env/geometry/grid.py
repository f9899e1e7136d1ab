"""A uniform bucket grid over points, searched ring by ring with exact distance bounds.

The kernels that used to compare every pair of agents (contacts, the K nearest neighbours of
the observations, large swarms' Voronoi cells) search this grid instead. A search around a
point visits square rings of cells, k = 0, 1, 2, ...; :func:`region_bound` gives a lower
bound of the distance from the point to every point not yet visited, so a search can stop
exactly when nothing unvisited can matter. The bound is taken a relative 1e-9 short of the
geometric one, so that rounding in the cell assignment can never make it too large: results
are the same as those of the all-pairs loops, not approximations of them.

Pure numba functions on arrays; a grid is the tuple ``(xmin, ymin, cell, nx, ny, starts,
order)`` of :func:`build_grid` (cell c = gx * ny + gy holds ``order[starts[c]:starts[c+1]]``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["build_grid", "grid_ordered", "cell_of", "ring_cells", "region_bound", "k_nearest"]

#: Relative shortfall of :func:`region_bound` (and absolute, times the coordinates' size).
BOUND_SLACK = 1e-9


@njit(cache=True)
def unit_cell_side(points):  # pragma: no cover - jitted
    """A grid cell side for about one point per cell at the points' mean spacing: the square
    root of their bounding box's area per point (of its longer side squared when the points are
    collinear). Measured fastest for the contacts and the Voronoi neighbour search (cells:
    1.6 us per cell, against 1.85 with two points per cell and 2.2 with five)."""
    n = points.shape[0]
    wx = points[:, 0].max() - points[:, 0].min()
    wy = points[:, 1].max() - points[:, 1].min()
    box = wx * wy
    if not box > 0.0:
        box = max(wx, wy) ** 2
    return math.sqrt(box / n)


@njit(cache=True)
def build_grid(points, cell):  # pragma: no cover - jitted
    """Counting-sort ``points`` (n, 2), n >= 1, into square cells of side about ``cell``.

    The side is widened where the bounding box would need more than about 4 n cells (or
    where ``cell`` is not a positive finite number). Returns ``(xmin, ymin, cell, nx, ny,
    starts, order)``; the points of cell ``c`` are ``order[starts[c]:starts[c + 1]]`` in
    increasing index order.
    """
    n = points.shape[0]
    xmin = points[:, 0].min()
    ymin = points[:, 1].min()
    span_x = points[:, 0].max() - xmin
    span_y = points[:, 1].max() - ymin
    span = max(span_x, span_y)
    side_cap = max(1.0, 2.0 * math.sqrt(n))
    if not (cell > 0.0) or not math.isfinite(cell) or span / cell > side_cap:
        cell = span / side_cap
    if not (cell > 0.0):  # all points on one spot
        cell = 1.0
    nx = int(span_x / cell) + 1
    ny = int(span_y / cell) + 1
    ids = np.empty(n, dtype=np.int64)
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        c = cell_of(points[i, 0], points[i, 1], xmin, ymin, cell, nx, ny)
        ids[i] = c
        starts[c + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    order = np.empty(n, dtype=np.int64)
    fill = starts[:-1].copy()
    for i in range(n):
        order[fill[ids[i]]] = i
        fill[ids[i]] += 1
    return xmin, ymin, cell, nx, ny, starts, order


@njit(cache=True)
def grid_ordered(values, order):  # pragma: no cover - jitted
    """``values[order]`` for an (n, 2) array: the rows in grid order, contiguous cell by cell."""
    out = np.empty((order.shape[0], 2))
    for q in range(order.shape[0]):
        out[q, 0] = values[order[q], 0]
        out[q, 1] = values[order[q], 1]
    return out


@njit(cache=True, inline="always")
def cell_of(x, y, xmin, ymin, cell, nx, ny):  # pragma: no cover - jitted
    """The cell id ``gx * ny + gy`` of a point of the grid's bounding box."""
    gx = min(max(int((x - xmin) / cell), 0), nx - 1)
    gy = min(max(int((y - ymin) / cell), 0), ny - 1)
    return gx * ny + gy


@njit(cache=True, inline="always")
def ring_cells(gx, gy, k, nx, ny, out):  # pragma: no cover - jitted
    """The cells at Chebyshev distance exactly ``k`` from cell (gx, gy), inside the grid, into
    ``out`` (room for 8 k + 1); returns their count."""
    if k == 0:
        out[0] = gx * ny + gy
        return 1
    cnt = 0
    x0 = max(gx - k, 0)
    x1 = min(gx + k, nx - 1)
    for uy in (gy - k, gy + k):  # bottom and top rows, corners included
        if 0 <= uy < ny:
            for ux in range(x0, x1 + 1):
                out[cnt] = ux * ny + uy
                cnt += 1
    y0 = max(gy - k + 1, 0)
    y1 = min(gy + k - 1, ny - 1)
    for ux in (gx - k, gx + k):  # left and right columns, corners excluded
        if 0 <= ux < nx:
            for uy in range(y0, y1 + 1):
                out[cnt] = ux * ny + uy
                cnt += 1
    return cnt


@njit(cache=True, inline="always")
def region_bound(x, y, gx, gy, k, xmin, ymin, cell, nx, ny):  # pragma: no cover - jitted
    """A lower bound of the distance from (x, y), in cell (gx, gy), to every grid point
    outside the cells within Chebyshev distance k; ``inf`` once those cover the whole grid."""
    b = np.inf
    if gx - k > 0:
        b = min(b, x - (xmin + (gx - k) * cell))
    if gx + k < nx - 1:
        b = min(b, xmin + (gx + k + 1) * cell - x)
    if gy - k > 0:
        b = min(b, y - (ymin + (gy - k) * cell))
    if gy + k < ny - 1:
        b = min(b, ymin + (gy + k + 1) * cell - y)
    if b == np.inf:
        return b
    slack = BOUND_SLACK * (cell * (k + 1) + abs(x) + abs(y) + abs(xmin) + abs(ymin))
    return max(b - slack, 0.0)


@njit(cache=True)
def k_nearest(positions, k_used, cell):  # pragma: no cover - jitted
    """The ``k_used`` nearest other points of every point, (n, k_used) int64, nearest first,
    ties by lower index: the order of a full scan with ``dx * dx + dy * dy`` distances.

    ``positions`` must be finite, with ``k_used <= n - 1``; ``cell`` is the grid's cell side.
    """
    n = positions.shape[0]
    chosen = np.empty((n, max(k_used, 0)), dtype=np.int64)
    if k_used <= 0:
        return chosen
    xmin, ymin, cell, nx, ny, starts, order = build_grid(positions, cell)
    ring = np.empty(8 * max(nx, ny) + 1, dtype=np.int64)
    gpos = grid_ordered(positions, order)
    cand_j = np.empty(n, dtype=np.int64)
    cand_d = np.empty(n)
    best_j = np.empty(k_used, dtype=np.int64)
    best_d = np.empty(k_used)
    for qi in range(n):  # in grid order: neighbouring queries read neighbouring memory
        i = order[qi]
        xi = gpos[qi, 0]
        yi = gpos[qi, 1]
        gx = min(max(int((xi - xmin) / cell), 0), nx - 1)
        gy = min(max(int((yi - ymin) / cell), 0), ny - 1)
        n_cand = 0
        kr = 0
        while True:
            n_ring = ring_cells(gx, gy, kr, nx, ny, ring)
            for r in range(n_ring):
                c = ring[r]
                for q in range(starts[c], starts[c + 1]):
                    if q == qi:
                        continue
                    dx = gpos[q, 0] - xi
                    dy = gpos[q, 1] - yi
                    cand_j[n_cand] = order[q]
                    cand_d[n_cand] = dx * dx + dy * dy
                    n_cand += 1
            bound = region_bound(xi, yi, gx, gy, kr, xmin, ymin, cell, nx, ny)
            if bound == np.inf:
                break
            bound_sq = bound * bound
            inside = 0
            for t in range(n_cand):
                if cand_d[t] < bound_sq:
                    inside += 1
            if inside >= k_used:  # every unvisited point is strictly farther than these
                break
            kr += 1
        # The k_used smallest (distance, index) among the candidates, by insertion.
        n_best = 0
        for t in range(n_cand):
            d = cand_d[t]
            j = cand_j[t]
            if n_best == k_used:
                last = n_best - 1
                if d > best_d[last] or (d == best_d[last] and j > best_j[last]):
                    continue
                pos = last
            else:
                pos = n_best
                n_best += 1
            while pos > 0 and (d < best_d[pos - 1] or (d == best_d[pos - 1] and j < best_j[pos - 1])):
                best_d[pos] = best_d[pos - 1]
                best_j[pos] = best_j[pos - 1]
                pos -= 1
            best_d[pos] = d
            best_j[pos] = j
        for t in range(k_used):
            chosen[i, t] = best_j[t]
    return chosen
