"""Degenerate geometry: agents on the boundary and at vertices, coincident agents of one swarm
(as kernel input and arising mid-episode), collinear generators, a swarm of one, and wind
uncertainty ellipses degenerate to a segment (rank 1) or a point (rank 0).

Where the answer is known in closed form it is asserted exactly (to rounding): the strips of
collinear generators, the whole area for a swarm of one, the documented tie-break of coincident
generators (``swarm_cov_env.geometry.voronoi``: generator i is perturbed by delta u_i,
u_i = (cos(i g), sin(i g)), g the golden angle, i its rank in its swarm), and the documented
tie-break of the shield for coincident centres with v_AB = 0 (push apart along +-x).
Expected cells are built independently of the package, with shapely half-plane intersections.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from hypothesis import example, given, settings
from hypothesis import strategies as st

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.config import EnvConfig, SwarmConfig, WindConfig
from swarm_cov_env.geometry import swarm_cell_moments, voronoi_cells
from swarm_cov_env.orca import ellipse_support, safe_velocities
from swarm_cov_env.wind import draw_bias_directions, sample_measurement_errors, uncertainty_ellipses
from swarm_cov_env.wrappers import OrcaShield

SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])  # 4 x 3 rectangle
GOLDEN = math.pi * (3.0 - math.sqrt(5.0))


# ------------------------------------------------------------------ independent references


def shoelace_moments(poly: np.ndarray, p: np.ndarray):
    """(area, centroid, integral of ||q - p||^2) of a simple CCW polygon, by the closed forms."""
    x, y = (poly - p).T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    a = cross.sum() / 2
    cx = ((x + x1) * cross).sum() / (6 * a)
    cy = ((y + y1) * cross).sum() / (6 * a)
    j = (cross * (x * x + x * x1 + x1 * x1 + y * y + y * y1 + y1 * y1)).sum() / 12
    return a, np.array([cx, cy]) + p, j


def halfplane(normal, offset, big=1e4):
    """shapely polygon of {x : normal . x <= offset}, cut to a big box."""
    normal = np.asarray(normal, float)
    offset = offset / np.linalg.norm(normal)
    normal = normal / np.linalg.norm(normal)
    t = np.array([-normal[1], normal[0]])
    base = normal * offset
    return shapely.Polygon([base + big * t, base - big * t, base - big * t - big * normal, base + big * t - big * normal])


def expected_cells(positions, swarm_ids, area):
    """Each agent's cell by the documented rule, from shapely half-planes."""
    positions = np.asarray(positions, float)
    out = []
    for i, p in enumerate(positions):
        members = [k for k in range(len(positions)) if swarm_ids[k] == swarm_ids[i]]
        rank = {k: r for r, k in enumerate(members)}
        cell = shapely.Polygon(area)
        for k in members:
            if k == i:
                continue
            q = positions[k]
            if np.array_equal(p, q):  # tie-break: (x - p) . (u_k - u_i) <= 0
                u = lambda r: np.array([math.cos(r * GOLDEN), math.sin(r * GOLDEN)])  # noqa: E731
                n = u(rank[k]) - u(rank[i])
                cell = cell.intersection(halfplane(n, n @ p))
            else:  # ||x - p||^2 <= ||x - q||^2  <=>  2 (q - p) . x <= ||q||^2 - ||p||^2
                cell = cell.intersection(halfplane(2 * (q - p), q @ q - p @ p))
        out.append(cell)
    return out


def assert_moments_match(positions, swarm_ids, area, rtol=1e-10):
    m = swarm_cell_moments(positions, swarm_ids, area)
    total = shapely.Polygon(area).area
    for i, cell in enumerate(expected_cells(positions, swarm_ids, area)):
        assert m.masses[i] == pytest.approx(cell.area, rel=rtol, abs=rtol * total), f"agent {i}"
        if cell.area > 1e-9 * total:
            np.testing.assert_allclose(m.centroids[i], [cell.centroid.x, cell.centroid.y], rtol=rtol, atol=rtol * 4)
        else:  # documented: an empty cell's centroid is the generator itself
            np.testing.assert_array_equal(m.centroids[i], positions[i])
    for j in set(swarm_ids):
        assert m.masses[np.asarray(swarm_ids) == j].sum() == pytest.approx(total, rel=1e-12)
    return m


# ------------------------------------------------------------------ agents on the boundary and at vertices


@pytest.mark.parametrize("where", ["vertex", "edge", "interior", "outside"])
@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=25, deadline=None)
def test_swarm_of_one_owns_the_whole_area(where, seed):
    """A swarm of one: mass = polygon area, centroid = polygon centroid, cost = polar moment
    about the agent, wherever the agent is (at a vertex, on an edge, inside, outside)."""
    rng = np.random.default_rng(seed)
    hull = shapely.MultiPoint(rng.uniform(-5, 5, (12, 2))).convex_hull
    area = np.asarray(hull.exterior.coords)[:-1]
    if where == "vertex":
        p = area[rng.integers(len(area))]
    elif where == "edge":
        k = rng.integers(len(area))
        t = rng.uniform()
        p = (1 - t) * area[k] + t * area[(k + 1) % len(area)]
    elif where == "interior":
        p = np.array([hull.centroid.x, hull.centroid.y])
    else:
        p = rng.uniform(6, 9, 2)
    # A second swarm elsewhere must not change swarm 0's cell.
    positions = np.vstack([p, rng.uniform(-1, 1, (3, 2))])
    m = swarm_cell_moments(positions, [0, 1, 1, 1], area)
    a, c, j = shoelace_moments(np.asarray(shapely.geometry.polygon.orient(hull).exterior.coords)[:-1], p)
    assert m.masses[0] == pytest.approx(a, rel=1e-12)
    np.testing.assert_allclose(m.centroids[0], c, rtol=1e-11, atol=1e-11)
    assert m.costs[0] == pytest.approx(j, rel=1e-11)


def test_two_agents_at_opposite_vertices_split_along_the_diagonal():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    m = swarm_cell_moments([[0.0, 0.0], [2.0, 2.0]], [0, 0], square)
    np.testing.assert_allclose(m.masses, [2.0, 2.0], rtol=1e-15)
    np.testing.assert_allclose(m.centroids, [[2 / 3, 2 / 3], [4 / 3, 4 / 3]], rtol=1e-15)
    # cost of the lower-left triangle about (0, 0): integral of x^2 + y^2 over x + y <= 2, = 8/3
    np.testing.assert_allclose(m.costs, [8 / 3, 8 / 3], rtol=1e-14)


@pytest.mark.parametrize("points", [
    [[0.0, 0.0], [4.0, 3.0], [2.0, 0.0], [0.0, 1.5]],      # two vertices, two edge midpoints
    [[4.0, 0.0], [4.0, 1.0], [4.0, 2.0], [4.0, 3.0]],      # all on one edge, two at vertices
    [[0.0, 3.0], [1.0, 1.0]],
])
def test_generators_on_the_boundary_match_the_reference(points):
    assert_moments_match(np.array(points), [0] * len(points), SQUARE)


def _boundary_config(**kw):
    return EnvConfig(
        area=tuple(map(tuple, SQUARE)),
        swarms=(SwarmConfig(n_agents=2, radius=0.1, max_speed=1.0), SwarmConfig(n_agents=2, radius=0.15, max_speed=0.5)),
        dt=0.05, max_cycles=200, **kw,
    )


BOUNDARY_STARTS = np.array([[0.0, 0.0], [4.0, 1.5], [2.0, 3.0], [4.0, 3.0]])  # vertex, edge, edge, vertex


@pytest.mark.parametrize("wind", [WindConfig(), WindConfig(field="uniform", velocity=(0.3, 0.2), error="adversarial")])
def test_unshielded_agents_pushed_outward_stay_on_the_boundary(wind):
    env = msc.parallel_env(config=_boundary_config(wind=wind))
    env.reset(seed=1, options={"positions": BOUNDARY_STARTS})
    world = env.world
    outward = BOUNDARY_STARTS - SQUARE.mean(axis=0)
    for _ in range(20):
        actions = {a: 10.0 * outward[i] for i, a in enumerate(env.possible_agents)}
        obs, rew, _, _, infos = env.step(actions)
        excess = world.area_normals @ world.positions.T - world.area_offsets[:, None]
        assert excess.max() <= 1e-12
        assert all(np.isfinite(o).all() for o in obs.values()) and all(np.isfinite(list(rew.values())))
        assert all(infos[a]["boundary_contact"] for a in env.possible_agents)
    # pushed diagonally out of a corner, an agent ends exactly at the vertex
    np.testing.assert_allclose(world.positions[[0, 3]], [[0.0, 0.0], [4.0, 3.0]], atol=1e-12)


def _shielded_boundary_run(wind, steps=60):
    """Agents start on the boundary and at vertices; odd steps push them outward at 10x the
    thrust, even steps are random. Yields (start positions, infos) per step."""
    env = OrcaShield(msc.parallel_env(config=_boundary_config(wind=wind)))
    env.reset(seed=2, options={"positions": BOUNDARY_STARTS})
    world = env.unwrapped.world
    rng = np.random.default_rng(0)
    for k in range(steps):
        start = world.positions.copy()
        outward = start - SQUARE.mean(axis=0)
        u = 10 * outward if k % 2 else rng.uniform(-1, 1, (4, 2)) * world.max_thrusts[:, None]
        _, _, _, _, infos = env.step(dict(zip(env.possible_agents, u)))
        # where the Euler step took each centre, before the env's wall
        reached = start + world.dt * (world.commands + world.wind_at(start, world.time - world.dt))
        yield env, reached, infos


@pytest.mark.parametrize("wind", [WindConfig(), WindConfig(field="thesis", error="adversarial")])
def test_shielded_agents_on_the_boundary_stay_inside(wind):
    """Under the shield the area lines keep every centre inside Q: where the env's wall acts at
    all, it corrects a rounding overshoot of at most a few ulps of the area's size."""
    for env, reached, infos in _shielded_boundary_run(wind):
        world = env.unwrapped.world
        assert (world.area_normals @ world.positions.T - world.area_offsets[:, None]).max() <= 1e-12
        overshoot = (world.area_normals @ reached.T - world.area_offsets[:, None]).max()
        assert overshoot <= 8 * np.finfo(float).eps * 4.0
        for a in env.possible_agents:
            assert infos[a]["shield"]["guarantee_holds"]
            assert infos[a]["collision_onsets"] == 0


@pytest.mark.parametrize("wind", [WindConfig(), WindConfig(field="thesis", error="adversarial")])
def test_shielded_agents_never_touch_the_wall(wind):
    """Agents pushed against the edges and corners under the shield: the area lines keep room
    for the rounding of the Euler step, so the env's wall never acts (docs/safety.md 3.2)."""
    pressed = 0
    for env, reached, infos in _shielded_boundary_run(wind, steps=200):
        world = env.unwrapped.world
        assert not any(infos[a]["boundary_contact"] for a in env.possible_agents)
        assert (world.area_normals @ reached.T - world.area_offsets[:, None]).max() <= 0.0
        pressed += int(((world.area_normals @ reached.T - world.area_offsets[:, None]).max(axis=0) > -1e-9).sum())
    assert world.metrics["boundary_contacts"] == 0
    if wind.field == "none":  # in the wind the ellipse's support keeps them h(m) dt inside
        assert pressed > 20  # agents really were on the edges, where rounding could cross


# ------------------------------------------------------------------ coincident agents of one swarm


@pytest.mark.parametrize("case", [
    dict(pos=[[1.5, 1.0], [1.5, 1.0]], ids=[0, 0]),
    dict(pos=[[1.5, 1.0], [1.5, 1.0], [1.5, 1.0], [3.0, 2.5], [0.5, 2.0]], ids=[0, 0, 0, 0, 0]),
    dict(pos=[[0.0, 0.0], [0.0, 0.0], [3.0, 2.0]], ids=[0, 0, 0]),            # coincident at a vertex
    dict(pos=[[2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 2.0]], ids=[0, 0, 0, 0]),  # on an edge
    # interleaved swarms: ranks count inside each swarm, and swarm 1's tie does not touch swarm 0
    dict(pos=[[1.0, 1.0], [2.0, 2.0], [1.0, 1.0], [2.0, 2.0], [3.0, 1.0]], ids=[0, 1, 0, 1, 1]),
])
def test_coincident_generators_follow_the_documented_tie_break(case):
    pos = np.array(case["pos"])
    m = assert_moments_match(pos, case["ids"], SQUARE)
    assert np.all(np.isfinite(m.centroids)) and np.all(np.isfinite(m.costs))


def test_coincident_tie_break_is_by_rank_not_by_value():
    """Swapping two coincident generators swaps their cells (the rank decides)."""
    pos = np.array([[1.5, 1.0], [1.5, 1.0], [3.0, 2.0]])
    a = voronoi_cells(pos, SQUARE)
    b = voronoi_cells(pos[[1, 0, 2]], SQUARE)
    for i, j in ((0, 0), (1, 1), (2, 2)):
        np.testing.assert_array_equal(a[i], b[j])
    # and the two halves differ, so the test could fail
    assert not np.allclose(shapely.Polygon(a[0]).area, 6.0)


def test_two_coincident_same_swarm_agents_mid_episode():
    """Unshielded, one agent is driven exactly onto another of its swarm (dt = 0.5 and the
    command make the arithmetic exact). The env reports the contact, the cells follow the
    tie-break, nothing is NaN. Then a shield over the same env pushes the pair apart along
    +-x (its documented tie-break for coincident centres with v_AB = 0)."""
    cfg = EnvConfig(
        area=tuple(map(tuple, SQUARE)),
        swarms=(SwarmConfig(n_agents=3, radius=0.1, max_speed=2.0),),
        dt=0.5, max_cycles=50,
    )
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0, options={"positions": [[1.0, 1.0], [1.0, 1.5], [3.0, 2.0]]})
    obs, rew, _, _, infos = env.step({"swarm0_0": [0.0, 0.0], "swarm0_1": [0.0, -1.0], "swarm0_2": [0.0, 0.0]})
    world = env.world
    assert np.array_equal(world.positions[0], world.positions[1])
    for a in ("swarm0_0", "swarm0_1"):
        assert infos[a]["collision"] and infos[a]["collision_onsets"] == 1
        assert infos[a]["min_separation"] == pytest.approx(-0.2, abs=1e-15)
    assert not infos["swarm0_2"]["collision"]
    assert all(np.isfinite(o).all() for o in obs.values()) and all(np.isfinite(list(rew.values())))
    expected = expected_cells(world.positions, [0, 0, 0], SQUARE)
    np.testing.assert_allclose(world.cell_masses, [c.area for c in expected], rtol=1e-12)
    np.testing.assert_allclose(world.cell_centroids, [[c.centroid.x, c.centroid.y] for c in expected], rtol=1e-12)
    assert world.cell_masses[0] > 0.5 and world.cell_masses[1] > 0.5  # neither tied agent lost its cell
    # Zero commands keep them together; still nothing degenerates.
    obs, *_ = env.step(dict.fromkeys(env.possible_agents, np.zeros(2)))
    assert np.array_equal(world.positions[0], world.positions[1])
    assert all(np.isfinite(o).all() for o in obs.values())

    shield = OrcaShield(env, safety_buffer=0.0)
    _, _, _, _, infos = shield.step(dict.fromkeys(env.possible_agents, np.zeros(2)))
    gap = world.positions[1] - world.positions[0]
    assert gap[1] == 0.0 and gap[0] >= 0.2  # apart along x, by at least r_A + r_B
    assert infos["swarm0_0"]["collision"]  # the step began in contact
    assert infos["swarm0_0"]["shield"]["guarantee_holds"]
    for _ in range(20):  # from now on apart and covered: no contact
        _, _, _, _, infos = shield.step(dict.fromkeys(env.possible_agents, np.zeros(2)))
        assert not any(infos[a]["collision"] for a in env.possible_agents)


def test_shield_tie_break_for_coincident_centres_is_along_x():
    """Coincident centres with v_AB = 0 and no wall: the thesis shield's first pass pushes the
    two straight apart along -x and +x, each by half of R / dt (documented in orca/lines.py)."""
    p = np.array([[2.0, 1.5], [2.0, 1.5]])
    res = safe_velocities(p, np.array([0.1, 0.1]), np.zeros((2, 2)), np.ones(2), time_horizon=0.5, time_step=0.5,
                          area=SQUARE)
    half = 0.2 * (1 + 1e-8) / 0.5 / 2
    np.testing.assert_allclose(res.velocities, [[-half, 0.0], [half, 0.0]], rtol=1e-12, atol=0)
    assert not res.fallback.any()


@pytest.mark.parametrize("where", [[2.0, 1.5], [0.0, 1.0], [0.0, 0.0], [4.0, 3.0], [2.0, 3.0]])
def test_shield_separates_coincident_agents_anywhere(where):
    """Coincident centres with v_AB = 0, inside, on an edge, at a vertex: the default shield
    (joint repair) finds velocities that end the step apart and inside the area."""
    p = np.array([where, where])
    r = np.array([0.1, 0.1])
    dt = 0.5
    res = safe_velocities(p, r, np.zeros((2, 2)), np.ones(2), time_horizon=dt, time_step=dt, area=SQUARE,
                          joint_repair=True, safety_buffer=0.0)
    assert not res.fallback.any() and not res.saturated.any()
    end = p + dt * res.velocities
    assert np.linalg.norm(end[1] - end[0]) > 0.2
    assert np.all(end >= -1e-12) and np.all(end <= [4 + 1e-12, 3 + 1e-12])


# ------------------------------------------------------------------ collinear generators


@given(
    xs=st.lists(st.floats(0.0, 4.0), min_size=2, max_size=8, unique=True),
    y0=st.sampled_from([0.0, 1.0, 3.0, 1.2345]),    # on the bottom edge, inside, on the top edge
    theta=st.floats(0.0, 2 * math.pi),
    shift=st.tuples(st.floats(-100, 100), st.floats(-100, 100)),
)
@settings(max_examples=60, deadline=None)
@example(xs=[0.0, 1e-06], y0=0.0, theta=0.0, shift=(0.0, 0.0))  # a strip 5e-7 wide, unrotated
@example(xs=[0.0, 1.4207938984226771e-05], y0=0.0, theta=1.0, shift=(0.0, 1.0))  # rotated, close pair
def test_collinear_generators_give_strips(xs, y0, theta, shift):
    """Generators on one line parallel to the long side of a 4 x 3 rectangle: the cells are
    strips between the midpoints. Mass 3 (b - a), centroid ((a + b) / 2, 1.5), cost
    3 ((b - x)^3 - (a - x)^3) / 3 + (b - a) ((3 - y0)^3 + y0^3) / 3. The whole picture is
    then rotated by theta and shifted."""
    xs = np.array(xs)
    order = np.sort(xs)
    gap = np.diff(order).min()
    if gap < 1e-6:
        return  # thinner strips than this are the near-coincident case, tested above
    if gap < 1e-2:
        theta, shift = 0.0, (0.0, 0.0)  # thin strips are compared unrotated (exact input)
    mids = np.concatenate([[0.0], (order[1:] + order[:-1]) / 2, [4.0]])
    rank = np.searchsorted(order, xs)
    a, b = mids[rank], mids[rank + 1]
    mass = 3.0 * (b - a)
    centroid = np.column_stack(((a + b) / 2, np.full_like(a, 1.5)))
    cost = 3.0 * ((b - xs) ** 3 - (a - xs) ** 3) / 3 + (b - a) * ((3 - y0) ** 3 + y0**3) / 3
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    move = lambda pts: pts @ rot.T + np.array(shift)  # noqa: E731
    gens = move(np.column_stack((xs, np.full_like(xs, y0))))
    m = swarm_cell_moments(gens, np.zeros(len(xs), int), move(SQUARE))
    # Rotating and shifting rounds the coordinates (eps of their size), so the bisector of two
    # generators `gap` apart turns by up to turn ~ eps size / gap: a strip's edge moves by 3 turn
    # along the 3-long side, and a strip of width w shifts its centroid by up to 9 turn / (12 w).
    # Zero for theta = 0, shift = 0.
    turn = 0.0 if theta == 0.0 and shift == (0.0, 0.0) else 10 * np.finfo(float).eps * (4 + np.abs(shift).max()) / gap
    width = (b - a).min()
    # The polygon centroid's shoelace sums products of coordinates of size 3 and divides by the
    # strip's area 3 w: its rounding grows like eps 3^2 / w across a strip w wide (a strip
    # 5e-7 wide put the centroid 1.9e-10 off; this bound says 4e-9).
    shoelace = np.finfo(float).eps * 9.0 / width
    np.testing.assert_allclose(m.masses, mass, rtol=1e-9, atol=9 * turn + 1e-12)
    np.testing.assert_allclose(m.centroids, move(centroid), rtol=0,
                               atol=9 * turn / (12 * width) + 3 * turn + shoelace + 1e-10 * (1 + np.abs(shift).max()))
    np.testing.assert_allclose(m.costs, cost, rtol=1e-8, atol=25 * 9 * turn + 1e-11)


def test_collinear_diagonal_generators_match_the_reference():
    """Collinear along the diagonal of the rectangle, through both vertices (not axis aligned)."""
    t = np.array([0.0, 0.2, 0.5, 0.55, 1.0])
    gens = t[:, None] * np.array([4.0, 3.0])
    assert_moments_match(gens, [0] * len(t), SQUARE)


# ------------------------------------------------------------------ a swarm of one in the env


def test_env_swarm_of_one_observes_the_whole_area():
    cfg = EnvConfig(
        area=tuple(map(tuple, SQUARE)),
        swarms=(SwarmConfig(n_agents=1, radius=0.2), SwarmConfig(n_agents=3, radius=0.1)),
        max_cycles=5,
    )
    env = OrcaShield(msc.parallel_env(config=cfg))
    obs, _ = env.reset(seed=3)
    layout = dict(env.unwrapped.observation_layout)
    for _ in range(5):
        assert env.unwrapped.cell_masses[0] == pytest.approx(12.0, rel=1e-14)
        np.testing.assert_allclose(env.unwrapped.cell_centroids[0], [2.0, 1.5], rtol=1e-14)
        assert obs["swarm0_0"][layout["cell_mass"]][0] == pytest.approx(12.0, rel=1e-6)
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})


# ------------------------------------------------------------------ degenerate uncertainty ellipses


def _random_pairs(rng, n_cases):
    """Pairs a little apart, heading at each other at up to v_max."""
    for _ in range(n_cases):
        r = rng.uniform(0.05, 0.3, 2)
        c = rng.normal(size=2)
        c *= (r.sum() + rng.uniform(0.01, 0.5)) / np.linalg.norm(c)
        p = np.array([[1.5, 1.5], [1.5, 1.5] + c])
        v = np.array([c, -c]) / np.linalg.norm(c) * rng.uniform(0.2, 1.0, (2, 1))
        v += rng.normal(scale=0.3, size=(2, 2))
        yield p, r, v


def _closest(c, w, dt):
    """Smallest ||c + t w|| over t in [0, dt]."""
    ww = w @ w
    t = 0.0 if ww == 0 else min(max(-(c @ w) / ww, 0.0), dt)
    return np.linalg.norm(c + t * w)


def test_rank_zero_uncertainty_is_plain_orca_bit_for_bit():
    """S = 0 (zero wind, no floor): the point ellipse. The answer equals uncertainty=None."""
    rng = np.random.default_rng(7)
    for p, r, v in _random_pairs(rng, 100):
        kw = dict(time_horizon=0.02, time_step=0.02, area=SQUARE, safety_buffer=0.0)
        a = safe_velocities(p, r, v, np.ones(2), uncertainty=np.zeros((2, 2, 2)), **kw)
        b = safe_velocities(p, r, v, np.ones(2), **kw)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    assert np.array_equal(ellipse_support(np.zeros((3, 2, 2)), np.eye(2)[[0, 1, 0]]), np.zeros(3))


@pytest.mark.parametrize("joint_repair", [False, True])
def test_rank_one_uncertainty_guarantee_over_the_whole_segment(joint_repair):
    """S = a^2 d d^T, an ellipse degenerate to the segment [-a d, a d] (zero wind). Where the
    shield reports no fallback and no saturation, no pair of errors on the two segments
    (an 11 x 11 grid, ends included) lets the pair touch within the step, and every centre
    stays in the area for every error."""
    rng = np.random.default_rng(11)
    dt = 0.05
    normals = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    offsets = np.array([0.0, 4.0, 3.0, 0.0])
    checked = 0
    for p, r, v in _random_pairs(rng, 150):
        d = rng.normal(size=(2, 2))
        d /= np.linalg.norm(d, axis=1)[:, None]
        semi = rng.uniform(0.0, 0.4, 2)
        S = semi[:, None, None] ** 2 * np.einsum("ni,nj->nij", d, d)
        assert np.all(np.linalg.matrix_rank(S) <= 1)
        np.testing.assert_allclose(ellipse_support(S, normals[[0, 1]]), semi * np.abs((d * normals[[0, 1]]).sum(1)),
                                   rtol=1e-12, atol=1e-15)
        res = safe_velocities(p, r, v, np.full(2, 1.5), time_horizon=dt, time_step=dt, uncertainty=S, area=SQUARE,
                              joint_repair=joint_repair, safety_buffer=0.0)
        if res.fallback.any() or res.saturated.any():
            continue
        checked += 1
        s = np.linspace(-1, 1, 11)
        xi_a = s[:, None] * semi[0] * d[0]
        xi_b = s[:, None] * semi[1] * d[1]
        c = p[1] - p[0]
        for ea in xi_a:
            for eb in xi_b:
                w = (res.velocities[1] - eb) - (res.velocities[0] - ea)  # realised v = v_new - xi
                assert _closest(c, w, dt) > r.sum(), "touched with errors inside their segments"
        for i, xi in ((0, xi_a), (1, xi_b)):
            end = p[i] + dt * (res.velocities[i] - xi)
            assert (end @ normals.T - offsets).max() <= 1e-12
    assert checked > 100  # most cases are feasible, so the test has teeth


def _needles(seed, n=200):
    """Rank-1 shape matrices a^2 d d^T: the first 20 along axes and diagonals (exactly singular
    in floating point), the rest along random d (singular up to rounding)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 2))
    d[:20] = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [math.sqrt(0.5), math.sqrt(0.5)]] * 5
    d /= np.linalg.norm(d, axis=1)[:, None]
    semi = rng.uniform(0.0, 2.0, n)
    S = semi[:, None, None] ** 2 * np.einsum("ni,nj->nij", d, d)
    toward = rng.normal(size=(n, 2))
    toward /= np.linalg.norm(toward, axis=1)[:, None]
    return rng, d, semi, S, toward


def _draw(rng, S, mode, toward):
    n = len(S)
    kw = dict(bias_directions=draw_bias_directions(rng, n), mix=0.5, toward=toward if mode == "adversarial" else None)
    return sample_measurement_errors(rng, S, mode, **kw), kw


@pytest.mark.parametrize("mode", ["uniform", "boundary", "adversarial"])
def test_degenerate_ellipses_give_errors_on_them(mode):
    """Every error model draws xi on its degenerate ellipse: exactly on the segment when S is
    exactly singular (axes, diagonals), within its ends always, and exactly 0 for S = 0."""
    rng, d, semi, S, toward = _needles(5)
    xi, kw = _draw(rng, S, mode, toward)
    perp = np.column_stack((-d[:, 1], d[:, 0]))
    assert np.all((xi[:20] * perp[:20]).sum(1) == 0.0)
    assert np.all(np.abs((xi * d).sum(1)) <= semi * (1 + 1e-12))
    xi0 = sample_measurement_errors(rng, np.zeros((len(S), 2, 2)), mode, **kw)
    assert np.array_equal(xi0, np.zeros((len(S), 2)))


@pytest.mark.parametrize("mode", ["uniform", "boundary", "adversarial"])
def test_errors_of_a_rounded_needle_stay_inside_its_stored_ellipse(mode):
    """A rank-1 S rounded to floating point is a needle of width ~1e-9 of its length (or
    exactly a segment). The sampled xi must stay inside the STORED matrix's ellipse: across the
    needle by at most the needle's own half-width (its exact support h(perp), computed in
    rationals) plus a few ulps (16 eps) of its length. Before the fix in
    wind._ellipse_map_unchecked (det of a needle recomputed without cancellation), xi left it
    by up to 3e7 ulps (z^T S^-1 z up to 114)."""
    from fractions import Fraction

    eps = np.finfo(float).eps
    for seed in range(3):
        rng, d, semi, S, toward = _needles(seed)
        xi, _ = _draw(rng, S, mode, toward)
        perp = np.column_stack((-d[:, 1], d[:, 0]))
        for i in range(len(S)):
            a, b, c = (Fraction(x) for x in (S[i, 0, 0], S[i, 0, 1], S[i, 1, 1]))
            px, py = Fraction(perp[i, 0]), Fraction(perp[i, 1])
            h = math.sqrt(max(float(px * px * a + 2 * px * py * b + py * py * c), 0.0))
            across = abs(float(Fraction(xi[i, 0]) * px + Fraction(xi[i, 1]) * py))
            assert across <= h + 16 * eps * semi[i], f"seed {seed}, needle {i}: {across:.3g} > {h:.3g}"


def test_env_zero_uniform_wind_equals_no_wind_bit_for_bit():
    """A uniform wind of (0, 0): every ellipse is the point 0 (rank 0), passed to the shield as
    zero matrices instead of None. The shielded episode equals the calm one bit for bit."""
    def episode(wind):
        cfg = _boundary_config(wind=wind).replace(max_cycles=60)
        env = OrcaShield(msc.parallel_env(config=cfg))
        env.reset(seed=4)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(60):
            u = rng.uniform(-1, 1, (4, 2)) * env.unwrapped.max_thrusts[:, None]
            env.step(dict(zip(env.possible_agents, u)))
            out.append(env.unwrapped.positions.copy())
        return np.array(out), env.unwrapped.world.uncertainty

    calm, _ = episode(WindConfig())
    zero, S = episode(WindConfig(field="uniform", velocity=(0.0, 0.0), error="adversarial", along=0.3, across=0.0))
    assert np.array_equal(S, np.zeros_like(S))
    np.testing.assert_array_equal(calm, zero)


def test_env_segment_ellipse_errors_lie_along_the_wind():
    """across = 0: each ellipse is a segment along the wind; the env's errors lie on it and the
    shielded episode under attack has no contact onset in a covered step."""
    cfg = _boundary_config(wind=WindConfig(field="uniform", velocity=(0.2, -0.1), error="boundary", along=0.5, across=0.0))
    cfg = cfg.replace(swarms=tuple(dataclasses.replace(s, max_thrust=1.5) for s in cfg.swarms))
    env = OrcaShield(msc.parallel_env(config=cfg))
    env.reset(seed=9)
    world = env.unwrapped.world
    for _ in range(100):
        xi, vd = world.measurement_errors, world.true_wind
        np.testing.assert_allclose(xi[:, 0] * vd[:, 1] - xi[:, 1] * vd[:, 0], 0.0, atol=1e-15)
        assert np.all(np.linalg.norm(xi, axis=1) <= 0.5 * np.linalg.norm(vd, axis=1) * (1 + 1e-12))
        p = world.positions
        target = p[[2, 3, 0, 1]]  # each agent at a rival
        u = (target - p) * 100 - world.wind_estimates
        _, _, _, _, infos = env.step(dict(zip(env.possible_agents, u)))
        for a in env.possible_agents:
            if infos[a]["shield"]["guarantee_holds"]:
                assert infos[a]["collision_onsets"] == 0


@pytest.mark.parametrize("tilt", [0.0, 1e-12, 1e-8, 1e-4, 1e-2])
def test_adversarial_error_toward_a_direction_across_a_needle_stays_on_it(tilt):
    """The adversarial error is the ellipse's support point -S g / h(g). With g (nearly) across
    a needle, g^T S g cancels; before the fix the point left the needle lengthwise by up to
    3.1 semi-axes (tilt 1e-8). It must stay within the segment's ends and still be the
    worst case: g . xi = -h(g) to rounding."""
    rng = np.random.default_rng(3)
    n = 2000
    d = rng.normal(size=(n, 2))
    d /= np.linalg.norm(d, axis=1)[:, None]
    semi = rng.uniform(0.1, 3.0, n)
    S = semi[:, None, None] ** 2 * np.einsum("ni,nj->nij", d, d)
    g = np.column_stack((-d[:, 1], d[:, 0])) + tilt * d
    g /= np.linalg.norm(g, axis=1)[:, None]
    xi = sample_measurement_errors(None, S, "adversarial", toward=g)
    assert np.all(np.abs((xi * d).sum(1)) <= semi * (1 + 1e-12))
    np.testing.assert_allclose((g * xi).sum(1), -semi * np.abs((g * d).sum(1)), rtol=0, atol=2e-8 * semi.max())


@pytest.mark.parametrize("speed", [1e-159, 1e-155, 1.0, 1e150])
def test_adversarial_error_of_a_tiny_or_huge_ellipse_stays_on_it(speed):
    """Ellipses of subnormal or huge entries (winds of 1e-159 give S ~ 1e-320): the error is
    computed on S / 4^k and scaled back, so it stays on the stored ellipse (checked in
    rationals; before, S g lost its digits in the subnormal range and xi left the ellipse by
    1 %). For normal entries the scaling is exact: the same bits as without it."""
    from fractions import Fraction

    rng = np.random.default_rng(8)
    v = rng.normal(size=(200, 2)) * speed
    S = uncertainty_ellipses(v, along=0.4, across=0.1)
    g = rng.normal(size=v.shape)
    g /= np.linalg.norm(g, axis=1)[:, None]
    xi = sample_measurement_errors(None, S, "adversarial", toward=g)
    for s, z in zip(S, xi):
        a, b, c = (Fraction(x) for x in (s[0, 0], s[0, 1], s[1, 1]))
        x, y = Fraction(z[0]), Fraction(z[1])
        assert float((c * x * x - 2 * b * x * y + a * y * y) / (a * c - b * b)) <= 1 + 1e-12
    scaled = sample_measurement_errors(None, S * 2.0**-40 if speed > 1 else S * 2.0**40, "adversarial", toward=g)
    if 1e-150 < speed < 1e150:
        np.testing.assert_array_equal(scaled, xi * (2.0**-20 if speed > 1 else 2.0**20))
