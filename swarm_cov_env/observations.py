"""The flat observation vector of every agent (SPEC section 6), as one pure kernel.

Layout for N swarms and K neighbour slots (``observation_layout`` names the slices):

    position (2) | swarm one-hot (N) | wind estimate v_hat (2) | centroid offset CM_V - x (2) |
    cell mass M_V (1) | K x [relative position (2), relative velocity (2), same swarm, present]

Neighbours are the K nearest other agents by centre distance, nearest first (ties: lower
index first); empty slots are all zero, with ``present = 0``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["NEIGHBOR_FEATURES", "observation_layout", "observation_size", "observation_rows"]

NEIGHBOR_FEATURES = ("rel_x", "rel_y", "rel_vx", "rel_vy", "same_swarm", "present")
_OWN = (("position", 2), ("wind_estimate", 2), ("centroid_offset", 2), ("cell_mass", 1))


def observation_size(n_swarms: int, n_neighbors: int) -> int:
    return 7 + n_swarms + len(NEIGHBOR_FEATURES) * n_neighbors


def observation_layout(n_swarms: int, n_neighbors: int) -> list[tuple[str, slice]]:
    """Names and slices of the flat observation vector, in order."""
    sizes = [("position", 2), ("swarm_one_hot", n_swarms), ("wind_estimate", 2), ("centroid_offset", 2), ("cell_mass", 1)]
    sizes += [(f"neighbor{k}", len(NEIGHBOR_FEATURES)) for k in range(n_neighbors)]
    layout, start = [], 0
    for name, size in sizes:
        layout.append((name, slice(start, start + size)))
        start += size
    return layout


@njit(cache=True)
def observation_rows(positions, velocities, swarm_ids, n_swarms, wind_estimates, centroids, masses, n_neighbors, low, high):
    """All agents' observations, clipped to the space bounds.

    Args:
        positions, velocities, wind_estimates, centroids: (n, 2) float64.
        swarm_ids: (n,) int64; n_swarms: N.
        masses: (n,) cell masses.
        n_neighbors: K slots.
        low, high: (d,) float32 bounds of the observation space.
    Returns:
        (n, d) float32, d = 7 + N + 6 K.
    """
    n = positions.shape[0]
    d = 7 + n_swarms + 6 * n_neighbors
    out = np.zeros((n, d), dtype=np.float64)
    k_used = min(n_neighbors, n - 1)
    chosen = np.empty(max(k_used, 1), dtype=np.int64)
    dist_sq = np.empty(n)
    base = 2 + n_swarms
    for i in range(n):
        out[i, 0] = positions[i, 0]
        out[i, 1] = positions[i, 1]
        out[i, 2 + swarm_ids[i]] = 1.0
        out[i, base] = wind_estimates[i, 0]
        out[i, base + 1] = wind_estimates[i, 1]
        out[i, base + 2] = centroids[i, 0] - positions[i, 0]
        out[i, base + 3] = centroids[i, 1] - positions[i, 1]
        out[i, base + 4] = masses[i]
        if k_used == 0:
            continue
        for j in range(n):
            dx = positions[j, 0] - positions[i, 0]
            dy = positions[j, 1] - positions[i, 1]
            dist_sq[j] = dx * dx + dy * dy
        dist_sq[i] = np.inf
        # K smallest by repeated selection (K is small); strict '<' keeps the lower index on ties.
        for k in range(k_used):
            best = -1
            best_d = np.inf
            for j in range(n):
                if j != i and dist_sq[j] < best_d:
                    best_d = dist_sq[j]
                    best = j
            if best < 0:  # only possible with non-finite positions; never in the env
                best = (i + 1 + k) % n
            chosen[k] = best
            dist_sq[best] = np.inf
        for k in range(k_used):
            j = chosen[k]
            c = base + 5 + 6 * k
            out[i, c] = positions[j, 0] - positions[i, 0]
            out[i, c + 1] = positions[j, 1] - positions[i, 1]
            out[i, c + 2] = velocities[j, 0] - velocities[i, 0]
            out[i, c + 3] = velocities[j, 1] - velocities[i, 1]
            out[i, c + 4] = 1.0 if swarm_ids[j] == swarm_ids[i] else 0.0
            out[i, c + 5] = 1.0
    result = np.empty((n, d), dtype=np.float32)
    for i in range(n):
        for c in range(d):
            v = out[i, c]
            if v < low[c]:
                v = low[c]
            elif v > high[c]:
                v = high[c]
            result[i, c] = v
    return result
