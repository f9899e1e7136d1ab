"""The flat observation vector of every agent, as one table and one pure kernel.

One table, :data:`OWN_FEATURES` and :data:`NEIGHBOR_FEATURES`, drives the layout
(:func:`observation_layout`), the size (:func:`observation_size`), the space bounds
(:func:`observation_bounds`) and where the kernel (:func:`observation_rows`) writes each entry.
For N swarms and K neighbour slots:

    position (2) | swarm one-hot (N) | wind estimate v_hat (2) | centroid offset CM_V - x (2) |
    cell mass M_V (1) | K x [relative position (2), relative velocity (2), same swarm, present]

Neighbours are the K nearest other agents by centre distance, nearest first (ties: lower
index first); empty slots are all zero, with ``present = 0``.
"""

from __future__ import annotations

import math

from typing import NamedTuple

import numpy as np
from numba import njit

from swarm_cov_env.geometry.grid import k_nearest, unit_cell_side

__all__ = [
    "ObservationScale",
    "OWN_FEATURES",
    "NEIGHBOR_FEATURES",
    "observation_layout",
    "observation_size",
    "observation_bounds",
    "observation_offsets",
    "observation_rows",
]

#: The agent's own entries, in order: (name, size, bound). A size of None means N (one per
#: swarm). Bounds: "area" the bounding box of Q; "unit" [0, 1]; "wind" +-(largest ||v_hat||);
#: "extent" +-(size of Q's bounding box); "mass" [0, mass of Q].
OWN_FEATURES = (
    ("position", 2, "area"),
    ("swarm_one_hot", None, "unit"),
    ("wind_estimate", 2, "wind"),
    ("centroid_offset", 2, "extent"),
    ("cell_mass", 1, "mass"),
)

#: One neighbour slot's entries, in order: (name, bound). "extent_x"/"extent_y": +-the
#: bounding box's width/height; "relative_speed": +-2 (u_max + wind bound).
NEIGHBOR_FEATURES_TABLE = (
    ("rel_x", "extent_x"),
    ("rel_y", "extent_y"),
    ("rel_vx", "relative_speed"),
    ("rel_vy", "relative_speed"),
    ("same_swarm", "unit"),
    ("present", "unit"),
)
NEIGHBOR_FEATURES = tuple(name for name, _ in NEIGHBOR_FEATURES_TABLE)


def _own_sizes(n_swarms: int):
    return [(name, n_swarms if size is None else size, bound) for name, size, bound in OWN_FEATURES]


def observation_size(n_swarms: int, n_neighbors: int) -> int:
    """Length d of the observation vector for N swarms and K neighbour slots."""
    return sum(size for _, size, _ in _own_sizes(n_swarms)) + len(NEIGHBOR_FEATURES) * n_neighbors


def observation_layout(n_swarms: int, n_neighbors: int) -> list[tuple[str, slice]]:
    """Names and slices of the flat observation vector, in order."""
    sizes = [(name, size) for name, size, _ in _own_sizes(n_swarms)]
    sizes += [(f"neighbor{k}", len(NEIGHBOR_FEATURES)) for k in range(n_neighbors)]
    layout, start = [], 0
    for name, size in sizes:
        layout.append((name, slice(start, start + size)))
        start += size
    return layout


class ObservationScale(NamedTuple):
    """The five numbers the observation's bounds are built from (:func:`observation_bounds`):
    a world's own (its area's bounding box, its wind bound, its mass, its relative speeds), or
    a scenario family's, fixed for every world the family draws so that the spaces stay fixed."""

    area_low: tuple
    area_high: tuple
    wind_bound: float
    total_mass: float
    relative_speed: float


def observation_bounds(
    n_swarms: int,
    n_neighbors: int,
    *,
    area_low,
    area_high,
    wind_bound: float,
    total_mass: float,
    relative_speed: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of the observation space, entry by entry as the table says.

    Args:
        area_low, area_high: (2,) corners of Q's bounding box.
        wind_bound: an upper bound of ``||v_hat||`` over Q.
        total_mass: the mass of Q (bounds M_V; a relative 1e-9 is added for rounding).
        relative_speed: bound of each relative-velocity component.
    """
    lo, hi = np.asarray(area_low, float), np.asarray(area_high, float)
    extent = hi - lo
    ranges = {
        "area": (lo, hi),
        "unit": (0.0, 1.0),
        "wind": (-wind_bound, wind_bound),
        "extent": (-extent, extent),
        "mass": (0.0, total_mass * (1 + 1e-9)),
        "extent_x": (-extent[0], extent[0]),
        "extent_y": (-extent[1], extent[1]),
        "relative_speed": (-relative_speed, relative_speed),
    }
    low, high = [], []
    for _, size, bound in _own_sizes(n_swarms):
        a, b = ranges[bound]
        low.append(np.broadcast_to(a, (size,)))
        high.append(np.broadcast_to(b, (size,)))
    slot = [ranges[bound] for _, bound in NEIGHBOR_FEATURES_TABLE]
    low.append(np.tile([a for a, _ in slot], n_neighbors))
    high.append(np.tile([b for _, b in slot], n_neighbors))
    return np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32)


def observation_offsets(n_swarms: int) -> np.ndarray:
    """Start index of each own entry and of the first neighbour slot, (6,) int64, for the kernel."""
    layout = dict(observation_layout(n_swarms, 1))
    names = [name for name, _, _ in OWN_FEATURES] + ["neighbor0"]
    return np.array([layout[name].start for name in names], dtype=np.int64)


#: Above this many agents :func:`observation_rows` finds the K nearest with a grid search.
_GRID_MIN_AGENTS = 32


@njit(cache=True)
def _knn_cell(positions, k):  # pragma: no cover - jitted
    """Grid cell side for K-nearest queries: about k / 2 points per cell (the one-point cell of
    :func:`~swarm_cov_env.geometry.grid.unit_cell_side`, widened by sqrt(k / 2))."""
    return unit_cell_side(positions) * math.sqrt(max(k, 1) / 2.0)


@njit(cache=True)
def observation_rows(positions, velocities, swarm_ids, wind_estimates, centroids, masses, n_neighbors, offsets, low, high):
    """All agents' observations, clipped to the space bounds.

    Args:
        positions, velocities, wind_estimates, centroids: (n, 2) float64.
        swarm_ids: (n,) int64.
        masses: (n,) cell masses.
        n_neighbors: K slots.
        offsets: (6,) int64 from :func:`observation_offsets`: where position, swarm one-hot,
            wind estimate, centroid offset, cell mass and the first neighbour slot start.
        low, high: (d,) float32 bounds of the observation space.
    Returns:
        (n, d) float32.
    """
    n = positions.shape[0]
    d = low.shape[0]
    at_pos, at_swarm, at_wind, at_centroid, at_mass, at_neighbors = (
        offsets[0], offsets[1], offsets[2], offsets[3], offsets[4], offsets[5]
    )
    slot = (d - at_neighbors) // max(n_neighbors, 1)
    out = np.zeros((n, d), dtype=np.float64)
    k_used = min(n_neighbors, n - 1)
    chosen = np.empty(max(k_used, 1), dtype=np.int64)
    dist_sq = np.empty(n)
    # Above a few dozen agents the K nearest come from a grid search (the same neighbours in
    # the same order as the full scan below); non-finite positions keep the full scan.
    use_grid = k_used > 0 and n > _GRID_MIN_AGENTS and np.all(np.isfinite(positions))
    table = k_nearest(positions, k_used, _knn_cell(positions, k_used)) if use_grid else np.empty((0, 1), dtype=np.int64)
    for i in range(n):
        out[i, at_pos] = positions[i, 0]
        out[i, at_pos + 1] = positions[i, 1]
        out[i, at_swarm + swarm_ids[i]] = 1.0
        out[i, at_wind] = wind_estimates[i, 0]
        out[i, at_wind + 1] = wind_estimates[i, 1]
        out[i, at_centroid] = centroids[i, 0] - positions[i, 0]
        out[i, at_centroid + 1] = centroids[i, 1] - positions[i, 1]
        out[i, at_mass] = masses[i]
        if k_used == 0:
            continue
        if use_grid:
            for k in range(k_used):
                chosen[k] = table[i, k]
        else:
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
            c = at_neighbors + slot * k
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
