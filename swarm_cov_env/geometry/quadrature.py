"""Fixed-order triangle quadrature for cell moments under a non-uniform density.

Used for (2.5)-(2.6) and the cell cost of (2.3) when phi is not uniform (beyond the thesis,
its future-work item). Deterministic and non-adaptive: the same cell always gets the same
points, so moments are smooth in the generator positions.

The base rule is Dunavant's symmetric 16-point rule of polynomial degree 8 (D. A. Dunavant,
"High degree efficient symmetrical Gaussian quadrature rules for the triangle", IJNME 21,
1985). :func:`composite_rule` applies it on each of the ``n_sub**2`` congruent sub-triangles
of a uniform subdivision (each edge cut into ``n_sub`` pieces).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["DUNAVANT_DEGREE", "dunavant8_rule", "composite_rule"]

DUNAVANT_DEGREE = 8

# (weight, barycentric orbit generator); weights sum to 1 (they multiply the triangle area).
_D8_CENTROID_WEIGHT = 0.144315607677787
_D8_ORBIT3 = (  # points (a, a, 1 - 2a) and permutations
    (0.095091634267285, 0.459292588292723),
    (0.103217370534718, 0.170569307751760),
    (0.032458497623198, 0.050547228317031),
)
_D8_ORBIT6 = (  # points (a, b, 1 - a - b) and all 6 permutations
    (0.027230314174435, 0.008394777409958, 0.263112829634638),
)


@lru_cache(maxsize=None)
def dunavant8_rule() -> tuple[np.ndarray, np.ndarray]:
    """Dunavant degree-8 rule on the triangle.

    Returns:
        (barycentric (16, 3), weights (16,)): weights sum to 1; the integral of f over a
        triangle T is ``area(T) * sum_p w_p f(sum_j bary[p, j] * vertex_j)``.
    """
    bary = [(1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)]
    w = [_D8_CENTROID_WEIGHT]
    for wt, a in _D8_ORBIT3:
        c = 1.0 - 2.0 * a
        bary += [(a, a, c), (a, c, a), (c, a, a)]
        w += [wt] * 3
    for wt, a, b in _D8_ORBIT6:
        c = 1.0 - a - b
        bary += [(a, b, c), (a, c, b), (b, a, c), (b, c, a), (c, a, b), (c, b, a)]
        w += [wt] * 6
    bary_arr = np.array(bary)
    w_arr = np.array(w)
    w_arr /= w_arr.sum()  # remove the last-digit rounding of the published weights
    bary_arr.setflags(write=False)
    w_arr.setflags(write=False)
    return bary_arr, w_arr


@lru_cache(maxsize=None)
def composite_rule(n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """The degree-8 rule on each of the n_sub^2 sub-triangles of a uniform subdivision.

    Args:
        n_sub: pieces per edge, >= 1.
    Returns:
        (barycentric (16 n_sub^2, 3), weights (16 n_sub^2,)) with weights summing to 1,
        read-only.
    """
    if not isinstance(n_sub, (int, np.integer)) or isinstance(n_sub, bool) or n_sub < 1:
        raise ValueError(f"n_sub must be an int >= 1, got {n_sub!r}")
    n_sub = int(n_sub)
    base_b, base_w = dunavant8_rule()
    # Sub-triangles in (lambda_1, lambda_2) grid coordinates: "up" (i,j),(i+1,j),(i,j+1) for
    # i + j <= n - 1 and "down" (i+1,j),(i+1,j+1),(i,j+1) for i + j <= n - 2.
    tris = []
    for i in range(n_sub):
        for j in range(n_sub - i):
            tris.append(((i, j), (i + 1, j), (i, j + 1)))
            if i + j <= n_sub - 2:
                tris.append(((i + 1, j), (i + 1, j + 1), (i, j + 1)))
    corners = np.array(tris, dtype=np.float64) / n_sub  # (n^2, 3, 2) in (l1, l2)
    pts = np.einsum("pj,tjc->tpc", base_b, corners).reshape(-1, 2)
    bary = np.column_stack([pts, 1.0 - pts[:, 0] - pts[:, 1]])
    w = np.tile(base_w, len(tris)) / len(tris)
    bary.setflags(write=False)
    w.setflags(write=False)
    return bary, w
