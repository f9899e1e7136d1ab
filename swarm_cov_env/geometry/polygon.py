"""Convex polygons: validation, moments, half-planes, membership and projection.

The area Q of the thesis (section 2.2) is a convex polygon stored counter-clockwise;
clockwise input is re-oriented, and non-convex, self-intersecting or degenerate input is
rejected with a ``ValueError``. Everything here is a pure function on numpy arrays; a public
function validates its input, then calls a jitted core, and ``validate=False`` skips the checks
for callers that validated already (the env's hot path).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "as_points",
    "as_convex_polygon",
    "polygon_area",
    "polygon_centroid",
    "convex_polygon_halfplanes",
    "points_in_convex_polygon",
    "onto_convex_polygon",
    "project_onto_convex_polygon",
]

#: Relative tolerance (sine of the turning angle) under which a vertex counts as collinear
#: with its neighbours and is removed by :func:`as_convex_polygon`.
COLLINEAR_TOL = 1e-12
#: A polygon whose area is at most this times the square of its bounding-box extent is
#: rejected as degenerate.
DEGENERATE_AREA_TOL = 1e-12
#: Total turning of a simple convex polygon is 2 pi; a star polygon turns 4 pi or more.
TURNING_TOL = 1e-6


def as_points(points, name: str = "points", expected: str = "(m, 2)") -> np.ndarray:
    """Float64 (m, 2) array of finite values, or a ValueError naming ``name``.

    Args:
        points: (m, 2) array-like.
        name: what the points are, used in error messages.
        expected: the shape to print in the error message.
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape {expected}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got NaN or inf in {name}")
    return arr


@njit(cache=True)
def _signed_area(v):  # pragma: no cover - jitted
    """Shoelace signed area (positive for counter-clockwise), computed about v[0]."""
    k = v.shape[0]
    a2 = 0.0
    for i in range(k):
        j = (i + 1) % k
        a2 += (v[i, 0] - v[0, 0]) * (v[j, 1] - v[0, 1]) - (v[j, 0] - v[0, 0]) * (v[i, 1] - v[0, 1])
    return 0.5 * a2


@njit(cache=True)
def _corners(v):  # pragma: no cover - jitted
    """Per vertex: cross and dot of the incoming and outgoing edges, and |e_in| |e_out|."""
    k = v.shape[0]
    cross = np.empty(k)
    dot = np.empty(k)
    scale = np.empty(k)
    for i in range(k):
        a = v[(i - 1) % k]
        b = v[i]
        c = v[(i + 1) % k]
        ix, iy = b[0] - a[0], b[1] - a[1]
        ox, oy = c[0] - b[0], c[1] - b[1]
        cross[i] = ix * oy - iy * ox
        dot[i] = ix * ox + iy * oy
        scale[i] = math.sqrt(ix * ix + iy * iy) * math.sqrt(ox * ox + oy * oy)
    return cross, dot, scale


def as_convex_polygon(vertices, name: str = "area") -> np.ndarray:
    """Validate a convex polygon and return it counter-clockwise.

    Normalisation, in this order:

    1. exactly repeated consecutive vertices, and a closing vertex equal to the first, are
       removed;
    2. clockwise input is reversed to counter-clockwise;
    3. collinear vertices (sine of the turning angle at the vertex below ``COLLINEAR_TOL``,
       going straight on) are removed, so every returned vertex is a strict corner.

    Args:
        vertices: (k, 2) array-like, k >= 3.
        name: what the polygon is, used in error messages.
    Returns:
        (k', 2) float64 array, counter-clockwise, k' >= 3 strict corners (a new array).
    Raises:
        ValueError: wrong shape, NaN or inf, fewer than 3 distinct vertices, degenerate
            (area <= ``DEGENERATE_AREA_TOL`` * bbox extent^2), non-convex, or
            self-intersecting (total turning is not 2 pi, e.g. a pentagram).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"{name} must have shape (k, 2) with k >= 3, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite, got NaN or inf in its vertices")
    v = np.ascontiguousarray(v)
    code, out, index, value, extent = _normalise(v)
    if code == _OK:
        return out
    if code == _TOO_FEW:
        raise ValueError(
            f"{name} must have at least 3 distinct, non-collinear vertices, got {index} after removing repeats"
        )
    if code == _DEGENERATE:
        raise ValueError(
            f"{name} is degenerate: area {value:.3g} is ~0 relative to its bounding box "
            f"extent {extent:.3g}, expected a polygon with positive area"
        )
    if code == _NOT_CONVEX:
        raise ValueError(
            f"{name} is not convex: vertex {index} at {out[index].tolist()} turns clockwise or folds back, "
            "expected a convex polygon"
        )
    raise ValueError(
        f"{name} is self-intersecting: its total turning is {value / math.pi:.3f} pi, "
        "expected 2 pi for a simple convex polygon (a star polygon turns 4 pi)"
    )


_OK, _TOO_FEW, _DEGENERATE, _NOT_CONVEX, _SELF_INTERSECTING = 0, 1, 2, 3, 4


@njit(cache=True)
def _normalise(v):  # pragma: no cover - jitted
    """Steps 1-3 of as_convex_polygon; returns (code, polygon, index, value, extent)."""
    k = v.shape[0]
    # 1. Exact repeats: keep the first of each run, then drop closing copies of v[0].
    keep = np.empty((k, 2))
    m = 0
    for i in range(k):
        if m == 0 or v[i, 0] != keep[m - 1, 0] or v[i, 1] != keep[m - 1, 1]:
            keep[m, 0] = v[i, 0]  # element by element: a row copy compiles numba's shape-error text
            keep[m, 1] = v[i, 1]
            m += 1
    while m > 1 and keep[m - 1, 0] == keep[0, 0] and keep[m - 1, 1] == keep[0, 1]:
        m -= 1
    w = keep[:m].copy()
    if m < 3:
        return _TOO_FEW, w, m, 0.0, 0.0
    extent = max(w[:, 0].max() - w[:, 0].min(), w[:, 1].max() - w[:, 1].min())
    area = _signed_area(w)
    if abs(area) <= DEGENERATE_AREA_TOL * extent * extent:
        return _DEGENERATE, w, 0, abs(area), extent
    # 2. Orientation.
    if area < 0.0:
        w = w[::-1].copy()
    # 3. Collinear vertices (going straight on): remove one at a time.
    while True:
        cross, dot, scale = _corners(w)
        victim = -1
        for i in range(w.shape[0]):
            if abs(cross[i]) <= COLLINEAR_TOL * scale[i] and dot[i] > 0.0:
                victim = i
                break
        if victim < 0 or w.shape[0] <= 3:
            break
        nw = np.empty((w.shape[0] - 1, 2))
        for i in range(nw.shape[0]):
            src = i if i < victim else i + 1
            nw[i, 0] = w[src, 0]
            nw[i, 1] = w[src, 1]
        w = nw
    turning = 0.0
    for i in range(w.shape[0]):
        if cross[i] <= COLLINEAR_TOL * scale[i]:
            return _NOT_CONVEX, w, i, 0.0, extent
        turning += math.atan2(cross[i], dot[i])
    if abs(turning - 2.0 * math.pi) > TURNING_TOL:
        return _SELF_INTERSECTING, w, 0, turning, extent
    return _OK, w, 0, 0.0, extent


def polygon_area(vertices) -> float:
    """Area (unsigned) of a simple polygon by the shoelace formula, (2.5) with phi = 1.

    Args:
        vertices: (k, 2), k >= 3, either orientation.
    """
    v = as_points(vertices, "vertices", "(k, 2)")
    if v.shape[0] < 3:
        raise ValueError(f"vertices must have shape (k, 2) with k >= 3, got shape {v.shape}")
    return abs(_signed_area(v))


def polygon_centroid(vertices) -> np.ndarray:
    """Centroid of a simple polygon, (2.6) with phi = 1.

    Args:
        vertices: (k, 2), k >= 3, either orientation, non-zero area.
    Returns:
        (2,) float64.
    """
    v = as_points(vertices, "vertices", "(k, 2)")
    if v.shape[0] < 3:
        raise ValueError(f"vertices must have shape (k, 2) with k >= 3, got shape {v.shape}")
    o = v[0]
    d = v - o
    x0, y0 = d[:, 0], d[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    a2 = float(np.sum(cross))  # twice the signed area
    if a2 == 0.0:
        raise ValueError("vertices have zero area, expected a polygon with positive area")
    cx = float(np.sum((x0 + x1) * cross)) / (3.0 * a2)
    cy = float(np.sum((y0 + y1) * cross)) / (3.0 * a2)
    return np.array([o[0] + cx, o[1] + cy])


def convex_polygon_halfplanes(vertices, *, validate: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Half-plane form of a convex polygon: x in Q iff ``normals @ x <= offsets``.

    The polygon is first normalised by :func:`as_convex_polygon` (idempotent for an
    already-normalised area), so row i belongs to the edge from vertex i to vertex i + 1 of
    the normalised polygon.

    Args:
        vertices: (k, 2) convex polygon.
        validate: False skips the normalisation; ``vertices`` must then already be a
            counter-clockwise float64 polygon from :func:`as_convex_polygon`.
    Returns:
        (normals, offsets): (k, 2) outward unit normals, (k,) offsets n_i . v_i.
    """
    v = as_convex_polygon(vertices, name="vertices") if validate else vertices
    return _halfplanes_unchecked(v)


def _halfplanes_unchecked(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes of a CCW convex polygon (no validation)."""
    e = np.roll(v, -1, axis=0) - v
    normals = np.stack([e[:, 1], -e[:, 0]], axis=1)  # right of a CCW edge is outside
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    offsets = np.sum(normals * v, axis=1)
    return normals, offsets


def points_in_convex_polygon(points, vertices, tol: float = 0.0) -> np.ndarray:
    """Which points lie in the closed convex polygon, grown by ``tol``.

    Args:
        points: (m, 2).
        vertices: (k, 2) convex polygon (either orientation).
        tol: absolute distance; a point counts as inside when it is at most ``tol`` outside
            every edge line (``normals @ x - offsets <= tol``). Negative tol shrinks.
    Returns:
        (m,) bool.
    """
    p = as_points(points, "points")
    v = as_convex_polygon(vertices, name="vertices")
    tol = float(tol)
    if not math.isfinite(tol):
        raise ValueError(f"tol must be finite, got {tol}")
    return _points_in_unchecked(p, v, tol)


@njit(cache=True)
def _points_in_unchecked(points, area, tol):  # pragma: no cover - jitted
    m = points.shape[0]
    k = area.shape[0]
    out = np.ones(m, dtype=np.bool_)
    for e in range(k):
        ax, ay = area[e, 0], area[e, 1]
        bx, by = area[(e + 1) % k, 0], area[(e + 1) % k, 1]
        nx, ny = by - ay, ax - bx
        inv_len = 1.0 / math.sqrt(nx * nx + ny * ny)
        nx *= inv_len
        ny *= inv_len
        off = nx * ax + ny * ay
        for i in range(m):
            if nx * points[i, 0] + ny * points[i, 1] - off > tol:
                out[i] = False
    return out


def onto_convex_polygon(points: np.ndarray, vertices: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Put the rows of (n, 2) float64 ``points`` outside the convex polygon (counter-clockwise
    ``vertices``, half-planes ``normals @ p <= offsets``) onto its boundary, in place: the
    world's wall and the projection of position estimates. Returns the (n,) bool mask of the
    rows moved; rows inside are unchanged, bit for bit. No checks (the caller's arrays)."""
    outside = np.any(normals @ points.T > offsets[:, None], axis=0)
    if outside.any():
        points[outside] = project_onto_convex_polygon(np.ascontiguousarray(points[outside]), vertices, validate=False)
    return outside


def project_onto_convex_polygon(points, vertices, *, validate: bool = True) -> np.ndarray:
    """Nearest point of the closed convex polygon to each point.

    Points inside the closed polygon (on no edge's strict outer side, judged by the exact
    sign of the edge cross product) are returned bit-identical; others go to the nearest
    point of the nearest edge segment.

    Args:
        points: (m, 2).
        vertices: (k, 2) convex polygon (either orientation).
        validate: False skips every check: ``points`` must then be a C-contiguous float64
            (m, 2) array and ``vertices`` a polygon from :func:`as_convex_polygon`.
    Returns:
        (m, 2) float64, a new array.
    """
    if not validate:
        return project_unchecked(points, vertices)
    p = as_points(points, "points")
    v = as_convex_polygon(vertices, name="vertices")
    return project_unchecked(p, v)


@njit(cache=True)
def project_unchecked(points, area):  # pragma: no cover - jitted
    """Projection onto a CCW convex polygon (no validation)."""
    m = points.shape[0]
    k = area.shape[0]
    out = points.copy()
    for i in range(m):
        px, py = points[i, 0], points[i, 1]
        inside = True
        for e in range(k):
            ax, ay = area[e, 0], area[e, 1]
            bx, by = area[(e + 1) % k, 0], area[(e + 1) % k, 1]
            # Outside edge e iff p is strictly right of the CCW edge a -> b.
            if (bx - ax) * (py - ay) - (by - ay) * (px - ax) < 0.0:
                inside = False
                break
        if inside:
            continue
        best = np.inf
        qx, qy = px, py
        for e in range(k):
            ax, ay = area[e, 0], area[e, 1]
            dx, dy = area[(e + 1) % k, 0] - ax, area[(e + 1) % k, 1] - ay
            t = ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            cx, cy = ax + t * dx, ay + t * dy
            d_sq = (px - cx) * (px - cx) + (py - cy) * (py - cy)
            if d_sq < best:
                best = d_sq
                qx, qy = cx, cy
        out[i, 0] = qx
        out[i, 1] = qy
    return out
