"""Start positions: uniform draws in each swarm's start region inside the area (thesis section 3.6).

Drawn starts keep the config's ``start_clearance`` (default: the agent's radius) from the
boundary and more than r_A + r_B from every agent placed before, swarm by swarm, from the
env's own generator. With a position error (rho per agent) they keep
``r_A + r_B + 2 (rho_A + rho_B)``: whatever the first estimates (``||x_hat - x|| <= rho``, the
projection onto Q included), every pair is then known to be apart, ``||x_hat_A - x_hat_B|| >
(r_A + rho_A) + (r_B + rho_B)``, so the shield's guarantee holds from the first step
(docs/safety.md, the position error's conditions).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

__all__ = ["StartSampler", "sample_starts", "start_spacing_radii"]


def sample_starts(config, samplers, radii: np.ndarray, swarm_ids: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Start positions (n, 2) of a world: each swarm's fixed starts, or draws from its sampler.

    One grid of the agents placed so far is shared by the swarms (:meth:`StartSampler.sample`
    builds its own from ``others``; the draws are the same either way).
    """
    fixed = [np.asarray(s.starts, float) if s.starts is not None else None for s in config.swarms]
    radii = start_spacing_radii(config, radii, swarm_ids)
    grid = PlacedGrid(float(radii.max()))
    for j, f in enumerate(fixed):
        if f is not None:
            grid.add_many(f, radii[swarm_ids == j])
    out = []
    for j, (sampler, f) in enumerate(zip(samplers, fixed)):
        if f is None:
            f = sampler.draw(rng, grid, radii[swarm_ids == j])
        out.append(f)
    return np.concatenate(out).astype(np.float64)


def start_spacing_radii(config, radii: np.ndarray, swarm_ids: np.ndarray) -> np.ndarray:
    """The radii drawn starts are kept apart by: r, or r + 2 rho with a position error."""
    if config.position_error is None:
        return radii
    rho = np.asarray(config.position_error.radii(config.n_swarms), dtype=np.float64)[swarm_ids]
    return radii + 2.0 * rho


class StartSampler:
    """Uniform start positions in (start region ∩ Q) shrunk by the boundary clearance.

    The feasible region is triangulated once (shapely's constrained Delaunay triangulation);
    a draw picks a triangle by area and a uniform point in it, and is rejected while it lies
    within r_A + r_B of an agent placed before.
    """

    MAX_TRIES = 20000

    def __init__(self, swarm, area: np.ndarray, clearance: float | None):
        import shapely

        self.swarm = swarm
        if swarm.starts is not None:
            self.triangles = None
            return
        q = shapely.Polygon(area)
        region = q if swarm.start_region is None else shapely.Polygon(swarm.start_region)
        if not region.is_valid:
            raise ValueError(f"start_region of {swarm.name or 'swarm'} is not a simple polygon: {swarm.start_region}")
        clearance = max(swarm.radii) if clearance is None else clearance
        feasible = region.intersection(q).buffer(-clearance) if clearance > 0 else region.intersection(q)
        if feasible.is_empty or feasible.area <= 0:
            raise ValueError(
                f"start_region of {swarm.name or 'swarm'} has no room inside the area at clearance {clearance}"
            )
        tris = shapely.get_parts(shapely.constrained_delaunay_triangles(feasible))
        self.triangles = np.array([np.asarray(t.exterior.coords)[:3] for t in tris])  # (T, 3, 2)
        a, b, c = self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]
        areas = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        self.cumulative = np.cumsum(areas) / areas.sum()

    def sample(self, rng: np.random.Generator, others: np.ndarray, other_radii: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """One start per entry of ``radii``, (m, 2), apart from ``others`` and from each other.

        A draw is rejected while ``||p - q|| <= r_p + r_q`` for an agent q placed before (the
        distance as ``sqrt(dx * dx + dy * dy)``). Placed agents are kept in a hash grid of side
        ``2 max r`` so that a draw is compared only with the agents of the 3 x 3 cells around
        it (every agent it could be too close to): the same accept/reject decisions, and the
        same draws from ``rng``, as a comparison with every placed agent, in O(m) time.
        """
        others = np.asarray(others, dtype=np.float64).reshape(-1, 2)
        other_radii = np.asarray(other_radii, dtype=np.float64).reshape(-1)
        radii = np.asarray(radii, dtype=np.float64).reshape(-1)
        grid = PlacedGrid(max(float(other_radii.max(initial=0.0)), float(radii.max(initial=0.0))))
        grid.add_many(others, other_radii)
        return self.draw(rng, grid, radii)

    def draw(self, rng: np.random.Generator, grid: "PlacedGrid", radii: np.ndarray) -> np.ndarray:
        """:meth:`sample` against the agents already in ``grid``, which the draws join."""
        if not hasattr(self, "_triangle_list"):  # plain floats: the same IEEE arithmetic, faster
            self._triangle_list = self.triangles.tolist()
            self._cumulative_list = self.cumulative.tolist()
        triangles, cumulative, last = self._triangle_list, self._cumulative_list, len(self._triangle_list) - 1
        out = []
        for r in np.asarray(radii, dtype=np.float64).reshape(-1).tolist():
            for _ in range(self.MAX_TRIES):
                # bisect_left on the sorted cumulative areas is np.searchsorted's side='left'
                (ax, ay), (bx, by), (cx, cy) = triangles[min(bisect.bisect_left(cumulative, rng.random()), last)]
                s1, s2 = rng.random(2).tolist()
                if s1 + s2 > 1.0:
                    s1, s2 = 1.0 - s1, 1.0 - s2
                px = ax + s1 * (bx - ax) + s2 * (cx - ax)
                py = ay + s1 * (by - ay) + s2 * (cy - ay)
                if grid.is_free(px, py, r):
                    break
            else:
                raise ValueError(
                    f"could not place {len(radii)} agents of {self.swarm.name or 'swarm'} in its start region "
                    f"more than r_A + r_B apart (+ 2 (rho_A + rho_B) with a position error) after "
                    f"{self.MAX_TRIES} tries; the region is too crowded "
                    "(enlarge start_region, or give fewer or smaller agents)"
                )
            grid.add(px, py, r)
            out.append((px, py))
        return np.array(out, dtype=np.float64) if out else np.asarray(out)


class PlacedGrid:
    """Placed agents in a hash grid of side ``2 r_max (1 + 1e-9)``: two agents closer than
    r_A + r_B <= 2 r_max lie in neighbouring cells (the margin keeps that true through the
    rounding of the cell index), so a candidate is checked against the 3 x 3 cells around it."""

    def __init__(self, r_max: float):
        self.side = max(2.0 * r_max * (1.0 + 1e-9), 1e-200)
        self.cells: dict[tuple[int, int], list[tuple[float, float, float]]] = {}

    def add(self, x: float, y: float, r: float) -> None:
        self.cells.setdefault((math.floor(x / self.side), math.floor(y / self.side)), []).append((x, y, r))

    def add_many(self, points: np.ndarray, radii: np.ndarray) -> None:
        for (x, y), r in zip(np.asarray(points, float).reshape(-1, 2).tolist(), np.asarray(radii, float).tolist()):
            self.add(x, y, r)

    def is_free(self, px: float, py: float, r: float) -> bool:
        """Every agent in the grid is more than r + its radius from (px, py)."""
        cx, cy = math.floor(px / self.side), math.floor(py / self.side)
        cells, sqrt = self.cells, math.sqrt
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for qx, qy, qr in cells.get((gx, gy), ()):
                    dx = qx - px
                    dy = qy - py
                    if not sqrt(dx * dx + dy * dy) > qr + r:
                        return False
        return True
