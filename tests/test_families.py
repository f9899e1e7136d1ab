"""Scenario families: deterministic draws per tier, a new world at every reset (bare, shielded,
batched, pickled), fixed spaces with observations inside them, and moving densities checked
against an independent simulation of their means and the geometry's cell moments."""

import math
import pickle

import numpy as np
import pytest

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, SwarmConfig
from swarm_cov_env.families import BOX, TEST_SEEDS, TRAIN_SEEDS, family
from swarm_cov_env.geometry import (
    GaussianMixtureDensity,
    convex_polygon_halfplanes,
    points_in_convex_polygon,
    polygon_area,
    swarm_cell_moments,
)
from swarm_cov_env.policies import LloydPolicy, RandomPolicy
from swarm_cov_env.vector import VectorMultiSwarmEnv
from swarm_cov_env.wrappers import OrcaShield

TIERS = (0, 1, 2)


def play(env, steps, policy_seed=0):
    """Random actions for ``steps`` steps; the stacked observations and rewards of every step."""
    rng = np.random.default_rng(policy_seed)
    trace = []
    agents = env.possible_agents
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        else:
            obs, rewards, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in agents})
            trace.append(np.array([rewards[a] for a in agents]))
        trace.append(np.stack([obs[a] for a in agents]).ravel())
    return trace


# ---------------------------------------------------------------------------- draws


@pytest.mark.parametrize("tier", TIERS)
def test_a_draw_is_a_function_of_its_seed(tier):
    fam = family(tier)
    assert fam.draw(7) == fam.draw(7)
    areas = {fam.draw(s).area for s in range(20)}
    assert len(areas) == 20, "twenty seeds drew fewer than twenty areas"


@pytest.mark.parametrize("tier", TIERS)
def test_every_draw_is_what_its_tier_says(tier):
    fam = family(tier)
    for s in range(40):
        c = fam.draw(s)
        area = np.asarray(c.area)
        assert 4 <= len(area) <= 8
        assert np.all(area >= BOX[0]) and np.all(area <= BOX[1])
        assert c.normalized_actions and c.n_agents == 8 and c.n_swarms == 2
        radii = [sw.radius for sw in c.swarms]
        share = sum(sw.n_agents * math.pi * sw.radius ** 2 for sw in c.swarms) / polygon_area(area)
        if tier == 0:
            assert c.wind.is_calm and c.density is None and c.position_error is None
            assert radii == [0.2, 0.2] and all(sw.max_speed == sw.max_thrust == 1.0 for sw in c.swarms)
            assert 30.0 <= polygon_area(area) <= 50.0
        else:
            assert c.wind.field == "uniform" and np.linalg.norm(c.wind.velocity) <= 0.3
            assert isinstance(c.density, GaussianMixtureDensity) and c.density.weights.shape == (2,)
            assert np.all(points_in_convex_polygon(c.density.means, area))
            assert radii[0] != radii[1]
        if tier == 1:
            assert c.wind.error == "uniform" and not c.density.moving and 15.0 <= polygon_area(area) <= 40.0
        if tier == 2:
            assert c.wind.error == "adversarial" and c.density.moving and c.position_error is not None
            assert 0.05 <= share <= 0.10 + 1e-9


def test_train_and_test_seeds_are_disjoint():
    assert set(TEST_SEEDS).isdisjoint(range(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))
    assert len(TEST_SEEDS) == 100


def test_bad_family_arguments_say_what_is_allowed():
    with pytest.raises(ValueError, match="tier must be one of"):
        family(3)
    with pytest.raises(ValueError, match="agents_per_swarm must be an int >= 1"):
        family(0, agents_per_swarm=0)
    with pytest.raises(ValueError, match="not two of them"):
        msc.parallel_env("thesis", family=family(0))
    with pytest.raises(ValueError, match="must be a ScenarioFamily"):
        msc.parallel_env(family="tier0")
    with pytest.raises(ValueError, match="seed must be an int >= 0"):
        family(0).draw(-1)


# ---------------------------------------------------------------------------- envs


@pytest.mark.parametrize("shield", [False, True], ids=["bare", "shield"])
@pytest.mark.parametrize("tier", TIERS)
def test_reset_seed_draws_the_same_world_and_episode(tier, shield):
    def make():
        env = msc.parallel_env(family=family(tier, max_cycles=25))
        return OrcaShield(env) if shield else env

    a, b = make(), make()
    a.reset(seed=11)
    b.reset(seed=12)
    assert a.unwrapped.config == family(tier).draw(11).replace(max_cycles=25)
    assert a.unwrapped.config != b.unwrapped.config
    a.reset(seed=5)
    b.reset(seed=5)
    assert a.unwrapped.config == b.unwrapped.config and np.array_equal(a.unwrapped.area, b.unwrapped.area)
    for x, y in zip(play(a, 60), play(b, 60)):  # across two resets without a seed
        assert np.array_equal(x, y)


@pytest.mark.parametrize("tier", TIERS)
def test_a_pickled_family_env_continues_bit_for_bit(tier):
    env = OrcaShield(msc.parallel_env(family=family(tier, max_cycles=40)))
    env.reset(seed=3)
    play(env, 10)
    copy = pickle.loads(pickle.dumps(env))
    for x, y in zip(play(env, 70, policy_seed=1), play(copy, 70, policy_seed=1)):
        assert np.array_equal(x, y)
    assert env.unwrapped.config == copy.unwrapped.config


@pytest.mark.parametrize("tier", TIERS)
def test_the_spaces_stay_fixed_and_hold_every_observation(tier):
    env = OrcaShield(msc.parallel_env(family=family(tier, max_cycles=20)))
    agent = env.possible_agents[0]
    space = env.observation_space(agent)
    low, high = space.low.copy(), space.high.copy()
    for s in range(30):
        obs, _ = env.reset(seed=s)
        assert np.array_equal(env.observation_space(agent).low, low) and np.array_equal(space.high, high)
        assert env.action_space(agent).high.tolist() == [1.0, 1.0]
        for _ in range(3):
            assert all(space.contains(o) for o in obs.values())
            obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert env.unwrapped.state_space.contains(env.unwrapped.state())


@pytest.mark.parametrize("tier", TIERS)
def test_the_batch_draws_world_b_as_the_single_env_with_seed_s_plus_b(tier):
    fam = family(tier, max_cycles=15)
    B = 3
    venv = VectorMultiSwarmEnv(family=fam, num_envs=B)
    obs, _ = venv.reset(seed=20)
    envs = [OrcaShield(msc.parallel_env(family=fam)) for _ in range(B)]
    for b, e in enumerate(envs):
        e.reset(seed=20 + b)
        assert venv.world_configs[b] == e.unwrapped.config
    rng = np.random.default_rng(0)
    for _ in range(40):  # two auto-resets, each drawing a new world
        actions = rng.uniform(-1, 1, (B, 8, 2))
        obs, rewards, *_ = venv.step(actions)
        for b, e in enumerate(envs):
            if not e.agents:
                o, _ = e.reset()
                r = np.zeros(8)
            else:
                o, rr, *_ = e.step({a: actions[b, i] for i, a in enumerate(e.possible_agents)})
                r = np.array([rr[a] for a in e.possible_agents])
            assert np.array_equal(np.stack([o[a] for a in e.possible_agents]), obs[b])
            assert np.array_equal(r, rewards[b])
    assert [c.name for c in venv.world_configs] == [e.unwrapped.config.name for e in envs]


def test_a_family_renders_every_world_in_the_same_frame():
    env = msc.parallel_env("tier1", render_mode="rgb_array", max_cycles=5)
    shapes = set()
    for s in range(3):
        env.reset(seed=s)
        shapes.add(env.render().shape)
    env.close()
    assert len(shapes) == 1


def test_lloyd_reads_each_drawn_worlds_gains():
    """LloydPolicy's commands follow the world of the last reset (a stale copy of the first
    world's thrusts would exceed the second's actuator disc or underuse it)."""
    env = msc.parallel_env("tier1", max_cycles=5)
    policy = LloydPolicy(env)
    for s in range(4):
        obs, _ = env.reset(seed=s)
        actions = policy(obs)
        u = np.stack([actions[a] for a in env.possible_agents]) * env.unwrapped.max_thrusts[:, None]
        expected = env.unwrapped.max_thrusts
        assert np.all(np.linalg.norm(u, axis=1) <= expected * (1 + 1e-6))
        _, _, _, _, infos = env.step(actions)
        assert not any(i["action_clipped"] for i in infos.values())


# ---------------------------------------------------------------------------- moving densities


def reflected_means(means, velocities, dt, area, steps):
    """An independent simulation of the means: small moves, each reflected at the edge crossed."""
    normals, offsets = convex_polygon_halfplanes(np.asarray(area))
    mu, v = np.array(means, float), np.array(velocities, float)
    for _ in range(steps):
        mu = mu + dt * v
        for k in range(len(mu)):
            for n, d in zip(normals, offsets):
                excess = n @ mu[k] - d
                if excess > 0:
                    mu[k] -= 2 * excess * n
                    if n @ v[k] > 0:
                        v[k] -= 2 * (n @ v[k]) * n
    return mu


def moving_config(velocities):
    density = GaussianMixtureDensity([3.0, 2.0], [[2.0, 2.0], [4.5, 3.0]], [np.eye(2) * 0.4, np.eye(2) * 0.8],
                                     base=0.1, velocities=velocities)
    return EnvConfig(area=((0, 0), (6, 0), (6, 4), (0, 4)), swarms=(SwarmConfig(3), SwarmConfig(3)), density=density,
                     max_cycles=400)


def test_moving_means_bounce_inside_the_area_and_the_cells_follow_them():
    config = moving_config([[1.5, 0.7], [-0.9, 1.2]])
    env = msc.parallel_env(config=config)
    env.reset(seed=0)
    world = env.world
    rng = np.random.default_rng(1)
    for t in range(1, 301):
        env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        if t % 50 == 0:
            expected = reflected_means(config.density.means, config.density.velocities, config.dt, config.area, t)
            assert np.allclose(world.density_means, expected, atol=1e-12)
            assert np.all(points_in_convex_polygon(world.density_means, world.area))
            moments = swarm_cell_moments(world.positions, world.swarm_ids, world.area, world.density_now)
            assert np.allclose(world.cell_masses, moments.masses, rtol=1e-9)
            assert np.allclose(world.cell_centroids, moments.centroids, rtol=1e-9)
            costs = np.bincount(world.swarm_ids, weights=moments.costs)
            assert np.allclose(world.coverage_costs, costs, rtol=1e-9)
    assert not np.allclose(world.density_means, config.density.means)  # it moved (and bounced: 300 steps)


def test_a_density_that_does_not_move_is_the_static_one_bit_for_bit():
    still, static = moving_config([[0.0, 0.0], [0.0, 0.0]]), moving_config(None)
    assert not still.density.moving
    a, b = msc.parallel_env(config=still), msc.parallel_env(config=static)
    a.reset(seed=4)
    b.reset(seed=4)
    for x, y in zip(play(a, 40), play(b, 40)):
        assert np.array_equal(x, y)


def test_lloyd_tracks_a_moving_density():
    """The means move at 0.2 for 15 time units (bouncing); Lloyd's swarms stay on them: each
    H_j(t) stays within a small multiple of its settled value, far below its start."""
    config = moving_config([[0.2, 0.1], [-0.15, 0.2]]).replace(max_cycles=1500)
    env = OrcaShield(msc.parallel_env(config=config))
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=2)
    costs = [env.unwrapped.coverage_costs.copy()]
    while env.agents:
        obs, *_ = env.step(policy(obs))
        costs.append(env.unwrapped.coverage_costs.copy())
    costs = np.array(costs)
    settled = costs[300:]
    assert np.all(settled.max(axis=0) < 0.5 * costs[0])
    assert np.all(settled.max(axis=0) < 1.6 * settled.min(axis=0))


def test_moving_density_errors_name_the_problem():
    with pytest.raises(ValueError, match=r"velocities must have shape \(2, 2\)"):
        GaussianMixtureDensity([1.0, 1.0], [[1, 1], [2, 2]], [np.eye(2)] * 2, velocities=[[1.0, 0.0]])
    with pytest.raises(ValueError, match="velocities must be finite"):
        GaussianMixtureDensity([1.0], [[1, 1]], [np.eye(2)], velocities=[[np.nan, 0.0]])
    density = GaussianMixtureDensity([1.0], [[9.0, 1.0]], [np.eye(2)], velocities=[[0.1, 0.0]])
    with pytest.raises(ValueError, match="must start inside EnvConfig.area"):
        EnvConfig(area=((0, 0), (6, 0), (6, 4), (0, 4)), swarms=(SwarmConfig(2),), density=density)


def test_the_registered_family_names_resolve():
    assert scenarios.family_names() == ["tier0", "tier1", "tier2"]
    env = msc.parallel_env("tier2", max_cycles=3)
    assert env.family == scenarios.family(2, max_cycles=3)
    env.reset(seed=9)
    assert env.unwrapped.config == scenarios.family(2).draw(9).replace(max_cycles=3)
    actions = RandomPolicy(env, seed=0)(env.reset(seed=1)[0])
    assert set(actions) == set(env.possible_agents)


def test_a_family_restricted_to_some_worlds_plays_only_those():
    fam = family(1, worlds=range(10, 15), max_cycles=2)
    env = msc.parallel_env(family=fam)
    env.reset(seed=7)
    assert env.unwrapped.config.name == "tier1-12"  # worlds[7 % 5]
    names = set()
    for _ in range(30):
        env.reset()
        names.add(env.unwrapped.config.name)
    assert names <= {f"tier1-{s}" for s in range(10, 15)} and len(names) > 1
    with pytest.raises(ValueError, match="worlds must be None or a non-empty range"):
        family(0, worlds=range(0))


def test_an_unseeded_reset_draws_a_training_world():
    env = msc.parallel_env("tier0", max_cycles=2)
    env.reset(seed=0)
    for _ in range(20):
        env.reset()
        assert int(env.unwrapped.config.name.split("-")[1]) in TRAIN_SEEDS


def test_the_sb3_adapters_train_on_a_family():
    from swarm_cov_env.integrations.vector_sb3 import make_vector_vec_env
    from swarm_cov_env.sb3 import make_vec_env

    for make in (make_vec_env, make_vector_vec_env):
        venv = make(family(1, worlds=range(3)), n_envs=2, seed=0, max_cycles=5)
        obs = venv.reset()
        assert obs.shape == (16, venv.observation_space.shape[0])
        for _ in range(7):  # past an episode's end: every copy draws another world
            obs, rewards, dones, infos = venv.step(np.zeros((16, 2), np.float32))
        assert np.all(np.isfinite(obs)) and dones.shape == (16,)
        venv.close()
    with pytest.raises(ValueError, match="keep their default reward"):
        from swarm_cov_env.config import RewardConfig

        make_vec_env("tier1", n_envs=1, reward=RewardConfig(kind="energy"))


def test_use_config_refuses_a_world_that_does_not_fit_the_spaces():
    env = msc.parallel_env("thesis")
    bigger = scenarios.get("thesis").replace(area=((0, 0), (20, 0), (20, 20), (0, 20)))
    with pytest.raises(ValueError, match="exceed the env's"):
        env.use_config(bigger)
    with pytest.raises(ValueError, match="agents"):
        env.use_config(scenarios.get("thesis").replace(swarms=scenarios.get("thesis").swarms[:1]))
    family_env = msc.parallel_env("tier1")
    with pytest.raises(ValueError, match="action limits"):
        family_env.use_config(family(1).draw(3).replace(normalized_actions=False))
    family_env.use_config(family(1).draw(3))  # a draw of its own family fits
    family_env.reset(seed=None)


def test_a_family_name_is_not_one_scenario():
    with pytest.raises(ValueError, match="'tier1' is a scenario family"):
        scenarios.get("tier1")
