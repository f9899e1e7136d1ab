"""The grid-searched kernels give the all-pairs answers exactly (contacts, K nearest, start
placement, joint-repair candidates) or to rounding (Voronoi cells of large swarms).

Inputs include the hard cases for a grid: lattice points (distance ties, coincident points),
collinear points (a degenerate bounding box), points far outside the area, and very uneven
spreads.
"""

import math
import zlib

import numpy as np
import pytest

from swarm_cov_env.collisions import GRID_MIN_AGENTS, _contacts_all_pairs, contact_state, update_contacts
from swarm_cov_env.config import EnvConfig, SwarmConfig
from swarm_cov_env.geometry import GaussianMixtureDensity, as_convex_polygon
from swarm_cov_env.geometry.grid import build_grid, k_nearest
from swarm_cov_env.geometry.quadrature import composite_rule
from swarm_cov_env.geometry.voronoi import GRID_CELLS_MIN, _cells_core, _moments_core_with
from swarm_cov_env.observations import observation_offsets, observation_rows
from swarm_cov_env.orca import repair
from swarm_cov_env.world import SwarmWorld

THESIS_AREA = as_convex_polygon([(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)])


def _points(rng, n, kind, side):
    if kind == "uniform":
        return rng.uniform(0, side, (n, 2))
    if kind == "lattice":  # many equal distances and coincident points
        return np.round(rng.uniform(0, side, (n, 2)) * 2) / 2
    if kind == "collinear":
        return np.column_stack([rng.uniform(0, side, n), np.full(n, 0.37 * side)])
    if kind == "coincident":  # pairs on the same spot
        p = rng.uniform(0, side, (n, 2))
        p[n // 2 :] = p[: n - n // 2]
        return p
    if kind == "uneven":  # a long thin cloud
        return rng.normal(0, 1, (n, 2)) * np.array([side * 50, side * 1e-3])
    raise AssertionError(kind)


KINDS = ("uniform", "lattice", "collinear", "coincident", "uneven")


# ------------------------------------------------------------------------------ contacts


def _dense_reset(positions, radii):
    """What the world's reset computed before: all pairs, as numpy arrays."""
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=-1) - (radii[:, None] + radii[None])
    np.fill_diagonal(gaps, np.inf)
    return gaps.min(axis=1), gaps <= 0


@pytest.mark.parametrize("kind", KINDS)
def test_contacts_on_the_grid_equal_all_pairs_over_an_episode(kind):
    rng = np.random.default_rng(zlib.crc32(kind.encode()))
    for trial in range(6):
        n = int(rng.integers(GRID_MIN_AGENTS + 1, 260))
        side = math.sqrt(n) * (0.4, 1.0, 3.0)[trial % 3]
        x = _points(rng, n, kind, side)
        radii = rng.uniform(0.05, 0.5, n) if trial % 2 else np.full(n, 0.2)
        clearance, state = contact_state(x, radii)
        ref_clearance, ref_state = _dense_reset(x, radii)
        np.testing.assert_array_equal(clearance, ref_clearance)
        np.testing.assert_array_equal(state, ref_state)
        ref = state.copy()
        saw_onsets = 0
        for _ in range(8):  # a random walk, some steps with one agent jumping far
            step = rng.normal(0, (0.02, 0.3, 1.5)[trial % 3], (n, 2))
            if rng.random() < 0.3:
                step[rng.integers(n)] += 40.0
            end = x + step
            got = update_contacts(x, end, radii, state)
            want = _contacts_all_pairs(x, end, radii, ref)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w)
            np.testing.assert_array_equal(state, ref)
            saw_onsets += want[3]
            x = end
        assert n > GRID_MIN_AGENTS
    # the crowded cases do produce contacts, so the comparison covers them
    if kind in ("lattice", "coincident"):
        assert saw_onsets > 0 or ref.any()


def test_contact_state_of_a_lone_agent_and_of_a_small_world():
    c, s = contact_state(np.zeros((1, 2)), np.array([0.2]))
    assert c.tolist() == [math.inf] and s.shape == (1, 1) and not s.any()
    x = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    r = np.full(3, 0.2)
    c, s = contact_state(x, r)
    ref_c, ref_s = _dense_reset(x, r)
    np.testing.assert_array_equal(c, ref_c)
    np.testing.assert_array_equal(s, ref_s)
    assert s[0, 1] and s[1, 0] and not s[0, 2]


# ------------------------------------------------------------------------------ K nearest


def _nearest_by_scan(p, k):
    n = len(p)
    out = np.empty((n, k), dtype=np.int64)
    for i in range(n):
        dx = p[:, 0] - p[i, 0]
        dy = p[:, 1] - p[i, 1]
        d = dx * dx + dy * dy
        d[i] = np.inf
        out[i] = np.lexsort((np.arange(n), d))[:k]  # distance, then lower index
    return out


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("cell", [1e-9, 0.3, 1.0, 50.0])
def test_k_nearest_equals_the_full_scan_with_its_tie_order(kind, cell):
    rng = np.random.default_rng(7)
    for _ in range(4):
        n = int(rng.integers(2, 300))
        k = int(rng.integers(1, min(n - 1, 12) + 1))
        p = _points(rng, n, kind, math.sqrt(n))
        np.testing.assert_array_equal(k_nearest(p, k, cell), _nearest_by_scan(p, k))


def test_observation_neighbour_slots_of_a_large_world_are_the_nearest_in_order():
    rng = np.random.default_rng(3)
    n, k, n_sw = 150, 6, 3
    p = np.round(rng.uniform(0, 10, (n, 2)) * 4) / 4  # ties and coincident agents
    v = rng.normal(0, 1, (n, 2))
    ids = rng.integers(0, n_sw, n).astype(np.int64)
    offsets = observation_offsets(n_sw)
    d = int(offsets[5]) + 6 * k
    low, high = np.full(d, -1e9, np.float32), np.full(d, 1e9, np.float32)
    obs = observation_rows(p, v, ids, v, p, np.ones(n), k, offsets, low, high)
    nearest = _nearest_by_scan(p, k)
    for i in range(n):
        for slot in range(k):
            j = nearest[i, slot]
            c = int(offsets[5]) + 6 * slot
            want = [p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], v[j, 0] - v[i, 0], v[j, 1] - v[i, 1], float(ids[j] == ids[i]), 1.0]
            np.testing.assert_array_equal(obs[i, c : c + 6], np.array(want, dtype=np.float32))


def test_grid_cells_hold_every_point_once_in_index_order():
    rng = np.random.default_rng(0)
    p = _points(rng, 500, "uneven", 10.0)
    xmin, ymin, cell, nx, ny, starts, order = build_grid(p, 0.01)
    assert nx * ny <= 4 * 500 + 2 * math.sqrt(500) + 1  # the cell count is capped
    assert sorted(order.tolist()) == list(range(500))
    for c in range(nx * ny):
        members = order[starts[c] : starts[c + 1]]
        assert list(members) == sorted(members)


# ------------------------------------------------------------------------------ Voronoi

_E2, _E3, _E1 = np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0)


def _moments(p, ids, area, grid_min, density=None):
    if density is None:
        return _moments_core_with(p, ids, area, 0, _E2, _E3, _E1, 0.0, _E3, _E1, grid_min)
    bary, w = composite_rule(2)
    return _moments_core_with(
        p, ids, area, 1, density.means, density._precisions, density._scales, density.base, bary, w, grid_min
    )


@pytest.mark.parametrize("kind", KINDS + ("outside",))
def test_large_swarm_cells_from_the_grid_agree_with_the_full_scan(kind):
    rng = np.random.default_rng(zlib.crc32(kind.encode()))
    ext = 8.0  # the area's extent
    for trial in range(5):
        m = int(rng.integers(GRID_CELLS_MIN + 1, 400))
        if kind == "outside":
            p = rng.uniform(-4, 12, (m, 2))
        elif kind == "uneven":
            p = 4.0 + _points(rng, m, kind, 0.02)
        else:
            p = _points(rng, m, kind, ext)
        p = np.ascontiguousarray(p)
        ids = (rng.integers(0, 2, m) if trial % 2 else np.zeros(m)).astype(np.int64)
        density = GaussianMixtureDensity([1.0], [(4.0, 4.0)], [np.eye(2)]) if trial == 4 else None
        scan = _moments(p, ids, THESIS_AREA, 10**9, density)
        grid = _moments(p, ids, THESIS_AREA, 0, density)
        total = scan[0].sum()
        np.testing.assert_allclose(grid[0], scan[0], rtol=0, atol=1e-12 * total)  # masses
        np.testing.assert_allclose(grid[1], scan[1], rtol=0, atol=1e-12 * ext)  # centroids
        np.testing.assert_allclose(grid[2], scan[2], rtol=0, atol=1e-12 * scan[2].sum())  # costs
        assert abs(scan[0].sum() - grid[0].sum()) <= 1e-12 * total
        # Vertices: the same polygons. With distance ties the two may clip in another order,
        # which can leave a duplicate (zero-length edge) vertex or start the list elsewhere,
        # so each vertex must lie on (within 1e-12 of) a vertex of the other's cell.
        verts_s, counts_s = _cells_core(p, ids, THESIS_AREA, 10**9)
        verts_g, counts_g = _cells_core(p, ids, THESIS_AREA, 0)
        np.testing.assert_array_equal(counts_g > 0, counts_s > 0)
        for a in range(m):
            vs, vg = verts_s[a, : counts_s[a]], verts_g[a, : counts_g[a]]
            if len(vs):
                gap = np.linalg.norm(vs[:, None] - vg[None], axis=-1)
                assert gap.min(axis=1).max() <= 1e-12 * ext and gap.min(axis=0).max() <= 1e-12 * ext


def test_coincident_generators_of_a_large_swarm_keep_the_documented_tie_break():
    # Forty agents stacked on 2 points, among 60 spread ones: every agent keeps a cell (the
    # symbolic perturbation), identically on both paths, and the cells tile the area.
    rng = np.random.default_rng(11)
    p = np.concatenate([np.repeat([[3.0, 3.0], [5.0, 4.0]], 20, axis=0), rng.uniform(1, 6, (60, 2))])
    ids = np.zeros(len(p), dtype=np.int64)
    scan = _moments(p, ids, THESIS_AREA, 10**9)
    grid = _moments(p, ids, THESIS_AREA, 0)
    np.testing.assert_allclose(grid[0], scan[0], rtol=0, atol=1e-12 * scan[0].sum())
    assert (grid[0][:40] > 0).all()
    x, y = THESIS_AREA[:, 0], THESIS_AREA[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert grid[0].sum() == pytest.approx(area, rel=1e-12)


# ------------------------------------------------------------------------------ starts


def _old_sample(sampler, rng, others, other_radii, radii):
    """The sampler's former loop: every draw compared with every placed agent."""
    placed, placed_r = list(others), list(other_radii)
    out = []
    for r in radii:
        for _ in range(sampler.MAX_TRIES):
            t = sampler.triangles[min(int(np.searchsorted(sampler.cumulative, rng.random())), len(sampler.triangles) - 1)]
            s1, s2 = rng.random(2)
            if s1 + s2 > 1.0:
                s1, s2 = 1.0 - s1, 1.0 - s2
            p = t[0] + s1 * (t[1] - t[0]) + s2 * (t[2] - t[0])
            if not placed or np.all(np.linalg.norm(np.asarray(placed) - p, axis=1) > np.asarray(placed_r) + r):
                break
        else:
            raise RuntimeError("crowded")
        placed.append(p)
        placed_r.append(r)
        out.append(p)
    return np.asarray(out)


def test_start_placement_makes_the_same_draws_as_the_all_pairs_check():
    config = EnvConfig(
        area=((0, 0), (6, 0), (6, 6), (0, 6)),
        swarms=(
            SwarmConfig(n_agents=30, radius=(0.3,) * 10 + (0.1,) * 20),
            SwarmConfig(n_agents=12, radius=0.25, start_region=((0, 0), (3, 0), (3, 3), (0, 3))),
            SwarmConfig(n_agents=3, starts=((5.5, 5.5), (5.5, 4.5), (4.5, 5.5))),
        ),
    )
    world = SwarmWorld(config)
    for seed in range(6):
        rng_new, rng_old = np.random.default_rng(seed), np.random.default_rng(seed)
        got = world.sample_starts(rng_new)
        fixed = np.asarray(config.swarms[2].starts, float)
        r0, r1, r2 = (world.radii[world.swarm_ids == j] for j in range(3))
        s0 = _old_sample(world.start_samplers[0], rng_old, fixed, r2, r0)
        s1 = _old_sample(world.start_samplers[1], rng_old, np.concatenate([fixed, s0]), np.concatenate([r2, r0]), r1)
        np.testing.assert_array_equal(got, np.concatenate([s0, s1, fixed]))
        assert rng_new.random() == rng_old.random()  # the same number of draws


# ------------------------------------------------------------------------------ joint repair


def _all_pairs_candidates(positions, radii, prefs, max_speeds, S, tau, R_extra, seeds, movable, extra=None):
    """The repair's candidate mask by brute force: every pair's test on n x n arrays (a1 from
    numpy's eigvalsh), the chains by breadth-first search on the dense graph."""
    n = len(positions)
    c = positions[None, :, :] - positions[:, None, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", c, c))
    R = radii[:, None] + radii[None, :]
    pref_speed = np.linalg.norm(prefs, axis=1)
    v_ab = np.linalg.norm(prefs[:, None, :] - prefs[None, :, :], axis=-1)
    a1 = np.zeros(n) if S is None else np.sqrt(np.maximum(np.linalg.eigvalsh(S)[:, 1], 0.0))
    if extra is not None:
        a1 = a1 + extra
    vm = np.maximum(max_speeds[:, None], max_speeds[None, :])
    pm = np.maximum(pref_speed[:, None], pref_speed[None, :])
    safety = repair._CULL_SAFETY
    reach = tau * (2.0 * vm + 2.0 * pm + v_ab + a1[:, None] + a1[None, :]) * (1.0 + safety)
    near = dist - R * (1.0 + 1e-7) - R_extra <= reach + safety * (R + R_extra + 1e-12)
    np.fill_diagonal(near, False)
    near &= movable[:, None] | movable[None, :]
    through = near & movable[:, None] & movable[None, :]
    reached = repair._components(through, seeds & movable) >= 0
    return reached | near[reached].any(axis=0)


@pytest.mark.parametrize("with_ellipses", [False, True])
def test_repair_candidates_from_the_grid_equal_all_pairs(with_ellipses):
    rng = np.random.default_rng(int(with_ellipses))
    grown = 0
    for trial in range(12):
        n = int(rng.integers(2, 300))
        x = _points(rng, n, ("uniform", "lattice")[trial % 2], math.sqrt(n) * 0.8)
        radii = rng.uniform(0.1, 0.3, n)
        prefs = rng.uniform(-1, 1, (n, 2))
        vmax = rng.uniform(0.5, 1.5, n)
        S = None
        if with_ellipses:
            a = rng.normal(0, 0.05, (n, 2, 2))
            S = np.einsum("nij,nkj->nik", a, a)
        extra = rng.uniform(0.0, 0.05, n) if trial % 4 == 3 else None
        tau, buffer = (0.01, 0.1, 0.5)[trial % 3], (0.0, 0.02)[trial % 2]
        seeds, movable = rng.random(n) < 0.05, rng.random(n) < 0.9
        expected = _all_pairs_candidates(x, radii, prefs, vmax, S, tau, buffer, seeds, movable, extra)
        got = repair._candidates(x, radii, prefs, vmax, S, tau, buffer, seeds, movable, extra)
        np.testing.assert_array_equal(got, expected)
        grown += int((expected & ~seeds).sum())
    assert grown > 0  # the chains reach past the seeds
