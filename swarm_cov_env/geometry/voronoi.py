"""Per-swarm Voronoi cells and their moments (thesis sections 2.2-2.4, (2.1)-(2.6)).

Each swarm's partition of the area Q uses only that swarm's agents (2.1), so partitions of
different swarms overlap. A cell is computed by clipping Q with the
perpendicular bisectors to the other generators of the swarm, nearest first, and stopping
once the next generator is more than twice as far as the cell's farthest vertex (the
remaining bisectors cannot cut the cell, so the early exit is exact). Swarms of up to
``GRID_CELLS_MIN`` agents scan all members for the nearest; larger swarms take them nearest
first from a uniform grid (:mod:`swarm_cov_env.geometry.grid`), whose distance bound proves
that no unvisited generator is nearer, so both clip the same bisectors in the same order and
agree to rounding (bit for bit unless two generators are at exactly the same distance); the
cost per cell is then independent of the swarm's size (about 2 us: one swarm of 1000 agents
in 2 ms).

Conventions the thesis leaves open:

* Coincident generators (one swarm, ``||p_i - p_k|| < TIE_REL_TOL * extent(Q)``) use a
  symbolic perturbation: generator i is taken as ``p_i + delta u_i`` with
  ``u_i = (cos(i g), sin(i g))``, g the golden angle, i its rank inside its swarm (order of
  appearance), and delta -> 0. Their bisector then passes through the midpoint of the two
  with normal ``u_k - u_i``; each of several coincident generators gets a wedge with apex at
  the common point (non-empty when that point is interior to the cell it shares). No cell is
  dropped and the cells still tile Q. Generators 1e-9 apart are separated normally.
* Generators outside Q work: the cell is the clipped region of Q, possibly empty. An empty
  cell (or any zero-mass cell, which a vanishing density can also produce) has mass 0, cost
  0 and, to avoid 0/0, the generator's own position as centroid, so that Lloyd's law (2.9)
  gives zero velocity for it.
* Moments are computed in coordinates relative to the generator, which keeps the cost
  integral accurate far from the origin.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .density import GaussianMixtureDensity, UniformDensity
from .polygon import as_convex_polygon
from .grid import build_grid, grid_ordered, region_bound, ring_cells, unit_cell_side
from .gaussian import mixture_polygon_moments
from .quadrature import composite_rule

__all__ = [
    "CellMoments",
    "voronoi_cells",
    "swarm_cell_moments",
    "coverage_costs",
    "TIE_REL_TOL",
]

#: Generators of one swarm closer than this times the area's extent count as coincident.
TIE_REL_TOL = 1e-12
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))

_KIND_UNIFORM = 0
_KIND_GAUSSIAN_MIXTURE = 1


class CellMoments(NamedTuple):
    """Moments of each agent's cell in its own swarm's partition.

    masses: (n,) M_V (2.5). centroids: (n, 2) CM_V (2.6). costs: (n,) the cell's term of
    (2.3), integral over V_i of ||x_i - q||^2 phi(q) dq.
    """

    masses: np.ndarray
    centroids: np.ndarray
    costs: np.ndarray


# ---------------------------------------------------------------------------------------
# Jitted core.


@njit(cache=True)
def _clip(src, n_src, dst, nx, ny, c):  # pragma: no cover - jitted
    """Sutherland-Hodgman step: dst <- src cut to {x : nx x0 + ny x1 <= c}; returns count."""
    n_dst = 0
    ax = src[n_src - 1, 0]
    ay = src[n_src - 1, 1]
    sa = nx * ax + ny * ay - c
    for j in range(n_src):
        bx = src[j, 0]
        by = src[j, 1]
        sb = nx * bx + ny * by - c
        if sb <= 0.0:
            if sa > 0.0 and sb < 0.0:  # entering: add the crossing point
                t = sa / (sa - sb)
                dst[n_dst, 0] = ax + t * (bx - ax)
                dst[n_dst, 1] = ay + t * (by - ay)
                n_dst += 1
            dst[n_dst, 0] = bx
            dst[n_dst, 1] = by
            n_dst += 1
        elif sa < 0.0:  # leaving: add the crossing point
            t = sa / (sa - sb)
            dst[n_dst, 0] = ax + t * (bx - ax)
            dst[n_dst, 1] = ay + t * (by - ay)
            n_dst += 1
        ax = bx
        ay = by
        sa = sb
    return n_dst


@njit(cache=True)
def _max_norm_sq(buf, cnt):  # pragma: no cover - jitted
    r_sq = 0.0
    for v in range(cnt):
        d_sq = buf[v, 0] * buf[v, 0] + buf[v, 1] * buf[v, 1]
        if d_sq > r_sq:
            r_sq = d_sq
    return r_sq


_SMALL_SWARM = 24
_LAZY_PICKS = 16


@njit(cache=True)
def _sorted_slots(keys, m, out):  # pragma: no cover - jitted
    """Indices 0..m-1 ordered by keys[:m] (insertion sort, for small m)."""
    for a in range(m):
        key = keys[a]
        b = a
        while b > 0 and keys[out[b - 1]] > key:
            out[b] = out[b - 1]
            b -= 1
        out[b] = a
    return out[:m]


@njit(cache=True)
def _cell(i, rank_i, members, ranks, positions, area, tie_sq, buf_a, buf_b, dist_sq, order_buf):  # pragma: no cover
    """Cell of generator i among `members`, relative to positions[i]; returns (buffer, count)."""
    px = positions[i, 0]
    py = positions[i, 1]
    k = area.shape[0]
    for v in range(k):
        buf_a[v, 0] = area[v, 0] - px
        buf_a[v, 1] = area[v, 1] - py
    cnt = k
    m = members.shape[0]
    if m == 1:
        return buf_a, cnt
    for s in range(m):
        j = members[s]
        dx = positions[j, 0] - px
        dy = positions[j, 1] - py
        dist_sq[s] = dx * dx + dy * dy if j != i else np.inf
    # Nearest first. Small swarms: insertion sort. Large swarms: the first _LAZY_PICKS by
    # linear scans (the early exit usually comes before that), then one argsort of the rest.
    small = m <= _SMALL_SWARM
    if small:
        order = _sorted_slots(dist_sq, m, order_buf)
    else:
        order = order_buf[:0]
    base = 0
    r_sq = _max_norm_sq(buf_a, cnt)
    src = buf_a
    dst = buf_b
    ui_x = math.cos(rank_i * _GOLDEN_ANGLE)
    ui_y = math.sin(rank_i * _GOLDEN_ANGLE)
    for t in range(m - 1):
        if small:
            s = order[t]
            d_sq = dist_sq[s]
        elif t < _LAZY_PICKS:
            s = 0
            d_sq = np.inf
            for q in range(m):
                if dist_sq[q] < d_sq:
                    d_sq = dist_sq[q]
                    s = q
            dist_sq[s] = np.inf  # used
        else:
            if t == _LAZY_PICKS:
                order = np.argsort(dist_sq[:m])  # used ones (inf) sort last
                base = t
            s = order[t - base]
            d_sq = dist_sq[s]
        if d_sq > 4.0 * r_sq:  # bisector at distance d/2 > every vertex: exact early exit
            break
        j = members[s]
        dx = positions[j, 0] - px
        dy = positions[j, 1] - py
        if d_sq < tie_sq:
            # Symbolic perturbation p + delta u: bisector through the midpoint, normal u_k - u_i.
            nx = math.cos(ranks[s] * _GOLDEN_ANGLE) - ui_x
            ny = math.sin(ranks[s] * _GOLDEN_ANGLE) - ui_y
            c = 0.5 * (nx * dx + ny * dy)
        else:
            nx = dx
            ny = dy
            c = 0.5 * d_sq  # (2.1): ||q - p_i||^2 <= ||q - p_k||^2, relative to p_i
        cnt = _clip(src, cnt, dst, nx, ny, c)
        src, dst = dst, src
        if cnt < 3:
            return src, 0
        r_sq = _max_norm_sq(src, cnt)
    return src, cnt


@njit(cache=True, inline="always")
def _cuts(src, n_src, nx, ny, c):  # pragma: no cover - jitted
    """Some vertex lies strictly outside {x : nx x0 + ny x1 <= c} (else :func:`_clip` would
    return the polygon unchanged)."""
    for j in range(n_src):
        if nx * src[j, 0] + ny * src[j, 1] - c > 0.0:
            return True
    return False


@njit(cache=True)
def _cell_grid(q_i, gpos, area, tie_sq, buf_a, buf_b, grid, ring, cand_d, cand_q):  # pragma: no cover
    """:func:`_cell` for the member at grid place ``q_i``, its neighbours found nearest first
    on a grid of the swarm: ``grid`` from :func:`build_grid` on the members' positions in
    slot order, ``gpos`` those positions in grid order (``grid_ordered``), so that slot
    ``order[q]`` is at ``gpos[q]``.

    The same bisectors, clipped in the same order (distance, then slot), with the same exact
    early exit: a candidate is clipped only once the grid's distance bound proves that no
    unvisited generator is nearer, and the search stops once that bound, too, is more than
    twice the cell's farthest vertex.
    """
    xmin, ymin, cell, nx, ny, starts, order = grid
    s_i = order[q_i]
    px = gpos[q_i, 0]
    py = gpos[q_i, 1]
    k = area.shape[0]
    for v in range(k):
        buf_a[v, 0] = area[v, 0] - px
        buf_a[v, 1] = area[v, 1] - py
    cnt = k
    src = buf_a
    dst = buf_b
    r_sq = _max_norm_sq(buf_a, cnt)
    ui_x = math.cos(s_i * _GOLDEN_ANGLE)
    ui_y = math.sin(s_i * _GOLDEN_ANGLE)
    gx = min(max(int((px - xmin) / cell), 0), nx - 1)
    gy = min(max(int((py - ymin) / cell), 0), ny - 1)
    n_cand = 0  # candidates used..n_cand-1 (grid places cand_q) sorted by (distance, slot)
    used = 0
    kr = 0
    while True:
        n_ring = ring_cells(gx, gy, kr, nx, ny, ring)
        for r in range(n_ring):
            c = ring[r]
            for q in range(starts[c], starts[c + 1]):
                if q == q_i:
                    continue
                s = order[q]
                dx = gpos[q, 0] - px
                dy = gpos[q, 1] - py
                d_sq = dx * dx + dy * dy
                pos = n_cand
                while pos > used and (cand_d[pos - 1] > d_sq or (cand_d[pos - 1] == d_sq and order[cand_q[pos - 1]] > s)):
                    cand_d[pos] = cand_d[pos - 1]
                    cand_q[pos] = cand_q[pos - 1]
                    pos -= 1
                cand_d[pos] = d_sq
                cand_q[pos] = q
                n_cand += 1
        bound = region_bound(px, py, gx, gy, kr, xmin, ymin, cell, nx, ny)
        bound_sq = bound * bound
        while used < n_cand and cand_d[used] < bound_sq:
            d_sq = cand_d[used]
            if d_sq > 4.0 * r_sq:  # bisector at distance d/2 > every vertex: exact early exit
                return src, cnt
            q = cand_q[used]
            s = order[q]
            used += 1
            dx = gpos[q, 0] - px
            dy = gpos[q, 1] - py
            if d_sq < tie_sq:
                # Symbolic perturbation p + delta u: bisector through the midpoint, normal u_k - u_i.
                nx_ = math.cos(s * _GOLDEN_ANGLE) - ui_x
                ny_ = math.sin(s * _GOLDEN_ANGLE) - ui_y
                c = 0.5 * (nx_ * dx + ny_ * dy)
            else:
                nx_ = dx
                ny_ = dy
                c = 0.5 * d_sq  # (2.1): ||q - p_i||^2 <= ||q - p_k||^2, relative to p_i
            if not _cuts(src, cnt, nx_, ny_, c):
                continue  # _clip would copy every vertex unchanged
            cnt = _clip(src, cnt, dst, nx_, ny_, c)
            src, dst = dst, src
            if cnt < 3:
                return src, 0
            r_sq = _max_norm_sq(src, cnt)
        # Candidates left are >= the bound, as is everything unvisited: done once that is > 2 r.
        if bound == np.inf or bound_sq > 4.0 * r_sq:
            return src, cnt
        kr += 1


@njit(cache=True)
def _uniform_moments(buf, cnt):  # pragma: no cover - jitted
    """(mass, first moment x, first moment y, second moment) of a polygon about the origin."""
    a2 = 0.0
    sx = 0.0
    sy = 0.0
    ixx = 0.0
    iyy = 0.0
    x0 = buf[cnt - 1, 0]
    y0 = buf[cnt - 1, 1]
    for v in range(cnt):
        x1 = buf[v, 0]
        y1 = buf[v, 1]
        cr = x0 * y1 - x1 * y0
        a2 += cr
        sx += (x0 + x1) * cr
        sy += (y0 + y1) * cr
        ixx += (x0 * x0 + x0 * x1 + x1 * x1) * cr
        iyy += (y0 * y0 + y0 * y1 + y1 * y1) * cr
        x0 = x1
        y0 = y1
    return 0.5 * a2, sx / 6.0, sy / 6.0, (ixx + iyy) / 12.0


@njit(cache=True)
def _phi(qx, qy, means, precisions, scales, base):  # pragma: no cover - jitted
    val = base
    for c in range(means.shape[0]):
        dx = qx - means[c, 0]
        dy = qy - means[c, 1]
        quad = precisions[c, 0] * dx * dx + 2.0 * precisions[c, 1] * dx * dy + precisions[c, 2] * dy * dy
        val += scales[c] * math.exp(-0.5 * quad)
    return val


@njit(cache=True)
def _quadrature_moments(buf, cnt, px, py, means, precisions, scales, base, bary, qw):  # pragma: no cover
    """Moments about the origin of phi(. + p) over the polygon, fan-triangulated from vertex 0."""
    mass = 0.0
    sx = 0.0
    sy = 0.0
    s2 = 0.0
    ax = buf[0, 0]
    ay = buf[0, 1]
    for t in range(1, cnt - 1):
        bx = buf[t, 0]
        by = buf[t, 1]
        cx = buf[t + 1, 0]
        cy = buf[t + 1, 1]
        area = 0.5 * ((bx - ax) * (cy - ay) - (cx - ax) * (by - ay))
        if area <= 0.0:
            continue
        tm = 0.0
        tx = 0.0
        ty = 0.0
        t2 = 0.0
        for p in range(qw.shape[0]):
            qx = bary[p, 0] * ax + bary[p, 1] * bx + bary[p, 2] * cx
            qy = bary[p, 0] * ay + bary[p, 1] * by + bary[p, 2] * cy
            f = qw[p] * _phi(qx + px, qy + py, means, precisions, scales, base)
            tm += f
            tx += f * qx
            ty += f * qy
            t2 += f * (qx * qx + qy * qy)
        mass += area * tm
        sx += area * tx
        sy += area * ty
        s2 += area * t2
    return mass, sx, sy, s2


@njit(cache=True)
def _groups(swarm_ids):  # pragma: no cover - jitted
    """Stable order by swarm, group starts (g + 1,), and each agent's rank in its swarm."""
    n = swarm_ids.shape[0]
    top = swarm_ids.max()
    if top <= 4 * n + 16:  # counting sort, stable
        counts = np.zeros(top + 2, dtype=np.int64)
        for s in range(n):
            counts[swarm_ids[s] + 1] += 1
        for b in range(top + 1):
            counts[b + 1] += counts[b]
        order = np.empty(n, dtype=np.int64)
        for s in range(n):
            order[counts[swarm_ids[s]]] = s
            counts[swarm_ids[s]] += 1
    else:
        order = np.argsort(swarm_ids, kind="mergesort")
    starts = np.empty(n + 1, dtype=np.int64)
    ranks = np.empty(n, dtype=np.int64)
    g = 0
    starts[0] = 0
    for s in range(n):
        if s > 0 and swarm_ids[order[s]] != swarm_ids[order[s - 1]]:
            g += 1
            starts[g] = s
        ranks[order[s]] = s - starts[g]
    starts[g + 1] = n
    return order, starts[: g + 2], ranks


@njit(cache=True)
def _tie_sq(area):  # pragma: no cover - jitted
    ext = max(area[:, 0].max() - area[:, 0].min(), area[:, 1].max() - area[:, 1].min())
    tol = TIE_REL_TOL * ext
    return tol * tol


@njit(cache=True)
def _cell_workspace(n, area):  # pragma: no cover - jitted
    """Work buffers of :func:`_cell` for n generators: (buf_a, buf_b, dist_sq, order_buf, tie_sq)."""
    maxv = area.shape[0] + n + 1
    return np.empty((maxv, 2)), np.empty((maxv, 2)), np.empty(n), np.empty(n, dtype=np.int64), _tie_sq(area)


_NO_MOMENTS = -1  # kind for a pass that only keeps the cells' vertices

#: Swarms of more than this many agents find each cell's neighbours on a grid
#: (:func:`_cell_grid`); smaller ones scan all members (:func:`_cell`). Both clip the same
#: bisectors in the same order, so they agree to rounding (bit for bit without distance ties).
GRID_CELLS_MIN = 48


@njit(cache=True)
def _cell_pass(positions, swarm_ids, area, kind, means, precisions, scales, base, bary, qw, keep_vertices, grid_min):  # pragma: no cover
    """Every agent's own-swarm cell, once: its moments (unless ``kind == _NO_MOMENTS``) and,
    with ``keep_vertices``, its vertices; swarms of more than ``grid_min`` agents search a grid.
    Returns (masses, centroids, costs, verts, counts)."""
    n = positions.shape[0]
    masses = np.zeros(n)
    centroids = positions.copy()
    costs = np.zeros(n)
    verts = np.zeros((n if keep_vertices else 0, area.shape[0] + n + 1, 2))
    counts = np.zeros(n, dtype=np.int64)
    order, starts, ranks = _groups(swarm_ids)
    buf_a, buf_b, dist_sq, order_buf, tie_sq = _cell_workspace(n, area)
    for g in range(starts.shape[0] - 1):
        members = order[starts[g] : starts[g + 1]]
        member_ranks = ranks[members]
        m = members.shape[0]
        big = m > grid_min
        if big:
            mpos = np.empty((m, 2))
            for s in range(m):
                mpos[s, 0] = positions[members[s], 0]
                mpos[s, 1] = positions[members[s], 1]
            grid = build_grid(mpos, unit_cell_side(mpos))
            gpos = grid_ordered(mpos, grid[6])
            ring = np.empty(8 * max(grid[3], grid[4]) + 1, dtype=np.int64)
            cand_d = np.empty(m)
            cand_q = np.empty(m, dtype=np.int64)
        for t in range(m):
            # Large swarms in grid order (neighbouring cells read neighbouring memory).
            s = grid[6][t] if big else t
            i = members[s]
            if big:
                buf, cnt = _cell_grid(t, gpos, area, tie_sq, buf_a, buf_b, grid, ring, cand_d, cand_q)
            else:
                buf, cnt = _cell(
                    i, ranks[i], members, member_ranks, positions, area, tie_sq, buf_a, buf_b, dist_sq, order_buf
                )
            counts[i] = cnt
            if keep_vertices:
                for v in range(cnt):
                    verts[i, v, 0] = buf[v, 0] + positions[i, 0]
                    verts[i, v, 1] = buf[v, 1] + positions[i, 1]
            if cnt == 0 or kind == _NO_MOMENTS:
                continue
            if kind == 0:
                mass, sx, sy, s2 = _uniform_moments(buf, cnt)
            elif qw.shape[0] == 0:  # no quadrature rule: the exact moments, the floor's and the bumps'
                mass, sx, sy, s2 = _uniform_moments(buf, cnt)
                gm, gx, gy, g2 = mixture_polygon_moments(buf, cnt, positions[i, 0], positions[i, 1], means, precisions,
                                                         scales)
                mass, sx, sy, s2 = base * mass + gm, base * sx + gx, base * sy + gy, base * s2 + g2
            else:
                mass, sx, sy, s2 = _quadrature_moments(
                    buf, cnt, positions[i, 0], positions[i, 1], means, precisions, scales, base, bary, qw
                )
            if mass > 0.0:  # zero mass keeps centroid = own position (documented)
                masses[i] = mass
                centroids[i, 0] += sx / mass
                centroids[i, 1] += sy / mass
                costs[i] = s2
    return masses, centroids, costs, verts, counts


@njit(cache=True)
def cell_moments(positions, swarm_ids, area, kind, means, precisions, scales, base, bary, qw):  # pragma: no cover
    """Each swarm's cells' masses (2.5), centroids (2.6) and cost terms (2.3), as
    :func:`swarm_cell_moments` returns them, on valid input (the world step's unit)."""
    return _moments_core_with(positions, swarm_ids, area, kind, means, precisions, scales, base, bary, qw, GRID_CELLS_MIN)


@njit(cache=True, inline="always")  # one call level less to compile under cell_moments
def _moments_core_with(positions, swarm_ids, area, kind, means, precisions, scales, base, bary, qw, grid_min):  # pragma: no cover
    """:func:`cell_moments` with the grid threshold as an argument (the tests compare both paths)."""
    masses, centroids, costs, _, _ = _cell_pass(
        positions, swarm_ids, area, kind, means, precisions, scales, base, bary, qw, False, grid_min
    )
    return masses, centroids, costs


@njit(cache=True)
def _cells_core(positions, swarm_ids, area, grid_min=GRID_CELLS_MIN):  # pragma: no cover - jitted
    empty2, empty3, empty1 = np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0)
    _, _, _, verts, counts = _cell_pass(
        positions, swarm_ids, area, _NO_MOMENTS, empty2, empty3, empty1, 0.0, empty3, empty1, True, grid_min
    )
    return verts, counts


# ---------------------------------------------------------------------------------------
# Python layer.

_EMPTY = np.zeros((0, 2))
_EMPTY.setflags(write=False)
_DUMMY_MEANS = np.zeros((0, 2))
_DUMMY_PREC = np.zeros((0, 3))
_DUMMY_SCALES = np.zeros(0)
_DUMMY_BARY = np.zeros((0, 3))
_DUMMY_W = np.zeros(0)


def _check_positions(positions, name="positions") -> np.ndarray:
    p = np.ascontiguousarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise ValueError(f"{name} must have shape (n, 2) with n >= 1, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got NaN or inf in {name}")
    return p


def _check_swarm_ids(swarm_ids, n: int) -> np.ndarray:
    s = np.asarray(swarm_ids)
    if s.shape != (n,):
        raise ValueError(f"swarm_ids must have shape ({n},), got shape {s.shape}")
    if s.dtype.kind not in "iub":
        if s.dtype.kind == "f" and np.all(np.isfinite(s)) and np.all(s == np.round(s)):
            pass
        else:
            raise ValueError(f"swarm_ids must be integers, got dtype {s.dtype}")
    s = s.astype(np.int64)
    if n and s.min() < 0:
        raise ValueError(f"swarm_ids must be >= 0, got {s.min()}")
    return s


def _check_quadrature_order(quadrature_order) -> int:
    if (
        not isinstance(quadrature_order, (int, np.integer))
        or isinstance(quadrature_order, bool)
        or not 1 <= quadrature_order <= 64
    ):
        raise ValueError(f"quadrature_order must be an int in [1, 64], got {quadrature_order!r}")
    return int(quadrature_order)


def voronoi_cells(generators, area) -> list[np.ndarray]:
    """Voronoi cells (2.1) of the generators inside the convex area.

    Args:
        generators: (m, 2), one swarm. Coincident generators are separated by the
            tie-break of the module docstring; generators may lie outside the area.
        area: (k, 2) convex polygon.
    Returns:
        m arrays, cell i as (k_i, 2) counter-clockwise vertices, or (0, 2) if empty (only
        possible for a generator outside the area). Cells may carry vertices that are
        (numerically) collinear.
    """
    p = _check_positions(generators, "generators")
    q = as_convex_polygon(area)
    verts, counts = _cells_core(p, np.zeros(p.shape[0], dtype=np.int64), q)
    return [verts[i, : counts[i]].copy() if counts[i] else _EMPTY.copy() for i in range(p.shape[0])]


def swarm_cell_moments(
    positions,
    swarm_ids,
    area,
    density=None,
    *,
    quadrature_order: int | None = None,
    validate: bool = True,
) -> CellMoments:
    """Mass (2.5), centroid (2.6) and cost (2.3) of every agent's cell in its own swarm.

    Swarm j's partition uses only the agents with ``swarm_ids == j`` (2.1), so the coverage
    cost (2.3) of swarm j is ``costs[swarm_ids == j].sum()``.

    Uniform density (``None`` or :class:`UniformDensity`, the thesis): exact polygon moment
    formulas. :class:`GaussianMixtureDensity`: exact as well by default
    (:mod:`swarm_cov_env.geometry.gaussian`: closed forms up to Owen's T function, to about
    1e-13 of the cell's moments; the env uses them). ``quadrature_order=k`` integrates it
    with a fixed, non-adaptive quadrature instead: each cell is fan-triangulated from its
    first vertex, each triangle is cut into ``k**2`` congruent sub-triangles and each of those
    is integrated with Dunavant's 16-point degree-8 rule. Tolerance: with order 5 a Gaussian
    of standard deviation 1/10 of the area's extent, centred anywhere in the area, gets every
    mass, cost and mass-weighted centroid to about 1e-6 of the swarm's total (checked in
    tests/geometry/test_voronoi.py); a higher order is more accurate until round-off. Cost:
    ``16 * k**2`` density evaluations per fan triangle.

    Args:
        positions: (n, 2), n >= 1; may lie outside the area.
        swarm_ids: (n,) non-negative ints.
        area: (k, 2) convex polygon.
        density: None, UniformDensity() or GaussianMixtureDensity(...).
        quadrature_order: None (default): a Gaussian mixture's exact moments; an int
            1..64: the quadrature's pieces per fan-triangle edge instead. Ignored for the
            uniform density.
        validate: False skips every check, for callers that validated already: positions
            must then be C-contiguous float64 (n, 2), swarm_ids int64 (n,) >= 0, area a
            polygon from :func:`as_convex_polygon`, density None, UniformDensity or
            GaussianMixtureDensity, and quadrature_order None or an int >= 1.
    Returns:
        CellMoments(masses (n,), centroids (n, 2), costs (n,)). A zero-mass cell (empty, or
        where the density vanishes) has mass 0, cost 0 and centroid = its own position.
    """
    if not validate:
        return _swarm_cell_moments_unchecked(positions, swarm_ids, area, density, quadrature_order)
    p = _check_positions(positions)
    s = _check_swarm_ids(swarm_ids, p.shape[0])
    q = as_convex_polygon(area)
    order = None if quadrature_order is None else _check_quadrature_order(quadrature_order)
    if density is not None and not isinstance(density, (UniformDensity, GaussianMixtureDensity)):
        raise ValueError(
            f"density must be None, UniformDensity or GaussianMixtureDensity, got {type(density).__name__}"
        )
    return _swarm_cell_moments_unchecked(p, s, q, density, order)


def _swarm_cell_moments_unchecked(
    positions: np.ndarray,
    swarm_ids: np.ndarray,
    area: np.ndarray,
    density=None,
    quadrature_order: int | None = None,
) -> CellMoments:
    """:func:`swarm_cell_moments` on valid input (see its ``validate`` argument)."""
    if density is None or isinstance(density, UniformDensity):
        out = cell_moments(
            positions, swarm_ids, area, _KIND_UNIFORM, _DUMMY_MEANS, _DUMMY_PREC, _DUMMY_SCALES, 0.0, _DUMMY_BARY, _DUMMY_W
        )
    else:
        bary, w = (_DUMMY_BARY, _DUMMY_W) if quadrature_order is None else composite_rule(quadrature_order)
        out = cell_moments(
            positions,
            swarm_ids,
            area,
            _KIND_GAUSSIAN_MIXTURE,
            density.means,
            density.precisions,
            density.scales,
            density.base,
            bary,
            w,
        )
    return CellMoments(*out)


def coverage_costs(positions, swarm_ids, area, density=None, *, n_swarms=None, quadrature_order=None):
    """Coverage cost H_j (2.3) of each swarm over its own partition.

    Args:
        positions, swarm_ids, area, density, quadrature_order: as :func:`swarm_cell_moments`.
        n_swarms: length of the result; default ``max(swarm_ids) + 1``. Swarms without
            agents get 0.
    Returns:
        (n_swarms,) float64, H_j = sum over swarm j's cells of the integral of
        ||x_i - q||^2 phi(q).
    """
    moments = swarm_cell_moments(positions, swarm_ids, area, density, quadrature_order=quadrature_order)
    s = np.asarray(swarm_ids).astype(np.int64)
    n_min = int(s.max()) + 1
    if n_swarms is None:
        n_swarms = n_min
    elif not isinstance(n_swarms, (int, np.integer)) or isinstance(n_swarms, bool) or n_swarms < n_min:
        raise ValueError(f"n_swarms must be an int >= max(swarm_ids) + 1 = {n_min}, got {n_swarms!r}")
    return np.bincount(s, weights=moments.costs, minlength=int(n_swarms)).astype(np.float64)
