"""The clusters of the joint repair (step 1 of :mod:`swarm_cov_env.orca.repair`).

The clusters are the connected components, through the infeasible agents, of the graph whose
edges are the pairs whose line can bind. Candidate pairs are found first with the per-pair exact
culling bound of :func:`swarm_cov_env.orca.exact_cull_radius`, so only nearby agents are ever
evaluated: A's line contains D(0, v_max,A) once ::

    gap >= tau (2 v_max,A + 2 ||v_A^pref|| + ||v_AB|| + H),   gap = ||c|| - R (1 + margin) - b,

with H = h_A + h_B <= a1_A + a1_B (a1 the largest semi-axis, plus delta with position error),
both sides with the larger speeds. Agents that are fixed (saturated) never join a cluster.
"""

from __future__ import annotations

import math
import numba
import numpy as np

from swarm_cov_env.geometry.grid import build_grid

from ..driver import speeds_and_axes
from ..validate import EMPTY_1, EMPTY_22
from .rows import COLLISION_BRANCH, pair_row_arrays

__all__ = ["CULL_SAFETY", "candidates", "candidate_mask", "components", "candidate_arrays", "cluster_graph"]

#: Relative safety factor on the candidate-pair bound (rounding must never drop a binding pair).
CULL_SAFETY = 1e-6


def candidates(positions, radii, prefs, max_speeds, S, tau, R_extra, seeds, movable, extra=None):
    """Agents that can be tied to ``seeds`` by a chain of pairs whose lines may bind.

    Per-pair exact culling bound (module docstring; proof in
    ``swarm_cov_env.orca.exact_cull_radius``), ``extra`` = delta with position error. The chains
    grow through movable agents only (a fixed agent is a boundary, never a bridge); the result
    also holds the agents next to the chains. Returns a boolean mask (n,).
    """
    S = EMPTY_22 if S is None else np.ascontiguousarray(S, dtype=np.float64)
    extra = EMPTY_1 if extra is None else np.ascontiguousarray(extra, dtype=np.float64)
    return candidate_mask(positions, radii, prefs, max_speeds, S, extra, float(tau), float(R_extra),
                          np.ascontiguousarray(seeds, dtype=np.bool_), np.ascontiguousarray(movable, dtype=np.bool_))


@numba.njit(cache=True, inline="always")
def _cull_cutoff(radii, max_speeds, speeds, a1, tau, R_extra):  # pragma: no cover - jitted
    """The largest distance at which the pair test of :func:`_may_bind` can hold: every term
    of the test at its largest (``||v_AB|| <= 2 max ||v^pref||``), widened for rounding."""
    r_top = radii.max()
    reach_top = tau * (2.0 * max_speeds.max() + 4.0 * speeds.max() + 2.0 * a1.max())
    reach_top *= (1.0 + CULL_SAFETY) * (1.0 + 1e-9)
    return 2.0 * r_top * (1.0 + 1e-7) + R_extra + reach_top + CULL_SAFETY * (2.0 * r_top + R_extra + 1e-12)


@numba.njit(cache=True, inline="always")
def _may_bind(i, j, positions, radii, prefs, max_speeds, speeds, a1, tau, R_extra):  # pragma: no cover - jitted
    """The culling bound of the module docstring for the pair (i, j): False only where neither
    line can bind (the expression of the all-pairs reference; the tests compare the two)."""
    dx = positions[j, 0] - positions[i, 0]
    dy = positions[j, 1] - positions[i, 1]
    dist = math.sqrt(dx * dx + dy * dy)
    R = radii[i] + radii[j]
    wx = prefs[i, 0] - prefs[j, 0]
    wy = prefs[i, 1] - prefs[j, 1]
    v_ab = math.sqrt(wx * wx + wy * wy)
    vm = max(max_speeds[i], max_speeds[j])
    pm = max(speeds[i], speeds[j])
    reach = tau * (2.0 * vm + 2.0 * pm + v_ab + a1[i] + a1[j]) * (1.0 + CULL_SAFETY)
    return dist - R * (1.0 + 1e-7) - R_extra <= reach + CULL_SAFETY * (R + R_extra + 1e-12)


@numba.njit(cache=True)
def candidate_mask(positions, radii, prefs, max_speeds, S, extra, tau, R_extra, seeds, movable):  # pragma: no cover
    """:func:`candidates`, compiled: breadth-first search from the movable seeds over a bucket
    grid whose cells are at least as wide as :func:`_cull_cutoff`, so only the 3 x 3 cells
    around an agent are visited."""
    n = positions.shape[0]
    speeds, _, a1 = speeds_and_axes(prefs, prefs, S)
    if extra.shape[0] > 0:
        a1 = a1 + extra  # the largest ground-velocity error: a1 + delta
    cutoff = _cull_cutoff(radii, max_speeds, speeds, a1, tau, R_extra)
    # Cells a relative 1e-9 wider than the cutoff: a pair within it is never two cells apart.
    xmin, ymin, cell, nx, ny, starts, order = build_grid(positions, cutoff * (1.0 + 1e-9) + 1e-300)
    reached = np.zeros(n, dtype=np.bool_)
    near_any = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for i in range(n):
        if seeds[i] and movable[i]:
            reached[i] = True
            queue[tail] = i
            tail += 1
    head = 0
    while head < tail:
        i = queue[head]
        head += 1
        gx = min(max(int((positions[i, 0] - xmin) / cell), 0), nx - 1)
        gy = min(max(int((positions[i, 1] - ymin) / cell), 0), ny - 1)
        for cx in range(max(gx - 1, 0), min(gx + 2, nx)):
            for cy in range(max(gy - 1, 0), min(gy + 2, ny)):
                c = cx * ny + cy
                for q in range(starts[c], starts[c + 1]):
                    j = order[q]
                    if j != i and _may_bind(i, j, positions, radii, prefs, max_speeds, speeds, a1, tau, R_extra):
                        near_any[j] = True  # i is movable, so the pair counts
                        if movable[j] and not reached[j]:
                            reached[j] = True
                            queue[tail] = j
                            tail += 1
    return reached | near_any


@numba.njit(cache=True)
def components(adjacency, seeds):  # pragma: no cover - jitted
    """Labels (m,) of the connected components that contain a seed (-1 elsewhere), numbered in
    the order of their first seed, by breadth-first search on a dense symmetric boolean
    adjacency (m, m)."""
    m = adjacency.shape[0]
    labels = np.full(m, -1, dtype=np.int64)
    queue = np.empty(m, dtype=np.int64)
    k = 0
    for s in range(m):
        if not seeds[s] or labels[s] >= 0:
            continue
        labels[s] = k
        queue[0] = s
        head, tail = 0, 1
        while head < tail:
            a = queue[head]
            head += 1
            for b in range(m):
                if adjacency[a, b] and labels[b] < 0:
                    labels[b] = k
                    queue[tail] = b
                    tail += 1
        k += 1
    return labels


@numba.njit(cache=True, inline="always")
def candidate_arrays(cand, x, radii, prefs, vmax, S, extra):  # pragma: no cover - jitted
    """(x, radii, prefs, vmax, S, extra) of the candidates ``cand`` (S and extra empty when
    absent), the arguments of :func:`~.rows.pair_row_arrays` for them."""
    m = cand.shape[0]
    sx = np.empty((m, 2))
    sp = np.empty((m, 2))
    sr = np.empty(m)
    sv = np.empty(m)
    sS = np.empty((m if S.shape[0] > 0 else 0, 2, 2))
    se = np.empty(m if extra.shape[0] > 0 else 0)
    for c in range(m):
        g = cand[c]
        sx[c, 0], sx[c, 1] = x[g, 0], x[g, 1]
        sp[c, 0], sp[c, 1] = prefs[g, 0], prefs[g, 1]
        sr[c] = radii[g]
        sv[c] = vmax[g]
        if S.shape[0] > 0:
            for r in range(2):  # element by element: a slice copy compiles numba's shape-error formatting
                for q in range(2):
                    sS[c, r, q] = S[g, r, q]
        if extra.shape[0] > 0:
            se[c] = extra[g]
    return sx, sr, sp, sv, sS, se


@numba.njit(cache=True)
def cluster_graph(x, radii, prefs, vmax, S, extra, tau, dt, margin, buffer, seeds, movable):  # pragma: no cover
    """Step 1 of the repair in one compiled call: the candidates (:func:`candidate_mask`), their
    (J) rows with the true radius and (with a buffer) the buffer radius
    (:func:`~.rows.pair_row_arrays`), and the clusters (:func:`components` over the pairs that
    can bind, through movable agents).

    Returns the graph the tier loop reads, ``(cand, exact, buffered, labels, step, step_built)``:
    the candidates' global indices (m,); their pair rows (:mod:`.rows`) with the true radius
    (soft: the pairs already in contact) and with the buffer radius R + b (every row soft;
    without a buffer ``exact`` again with no binding pair, so that it adds no row); the cluster
    of each candidate (-1 outside every cluster), numbered 0, 1, ... in the order of their first
    seed; and room for the pair rows over the step's own horizon dt, which the first cluster that
    needs them fills (``step_built`` (1,) bool)."""
    cand = np.nonzero(candidate_mask(x, radii, prefs, vmax, S, extra, tau, buffer, seeds, movable))[0]
    m = cand.shape[0]
    sx, sr, sp, sv, sS, se = candidate_arrays(cand, x, radii, prefs, vmax, S, extra)
    normal, rhs, binding, branch = pair_row_arrays(sx, sr, sp, sv, sS, tau, dt, margin, 0.0, se)
    collision = branch == COLLISION_BRANCH  # soft: pairs already in contact are outside the theorem
    if buffer > 0.0:
        b_normal, b_rhs, b_binding, _ = pair_row_arrays(sx, sr, sp, sv, sS, tau, dt, margin, buffer, se)
        b_soft = np.ones_like(b_binding)  # every buffer row is soft
    else:
        b_normal, b_rhs, b_binding, b_soft = normal, rhs, np.zeros_like(binding), collision
    mov = np.empty(m, dtype=np.bool_)
    start = np.empty(m, dtype=np.bool_)
    for c in range(m):
        mov[c] = movable[cand[c]]
        start[c] = seeds[cand[c]] and mov[c]
    adjacency = np.empty((m, m), dtype=np.bool_)
    for a in range(m):
        for b in range(m):
            adjacency[a, b] = (binding[a, b] or b_binding[a, b]) and mov[a] and mov[b]
    labels = components(adjacency, start)
    step = (np.empty((m, m, 2)), np.empty((m, m)), np.empty((m, m), dtype=np.bool_), np.empty((m, m), dtype=np.bool_))
    return (cand, (normal, rhs, binding, collision), (b_normal, b_rhs, b_binding, b_soft), labels, step,
            np.zeros(1, dtype=np.bool_))
