"""SwarmWorld: the physics without the PettingZoo API, and the env as a thin view of it."""

import numpy as np
import pytest

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import CostConfig
from swarm_cov_env.world import StepResult, SwarmWorld


def test_world_steps_exactly_as_the_env(three_swarms):
    env = msc.parallel_env(config=three_swarms)
    env.reset(seed=3)
    world = SwarmWorld(three_swarms)
    rng = np.random.default_rng(0)
    env.np_random = np.random.default_rng(0)  # both consume the same stream from here on
    env.reset(options={"positions": env.unwrapped.positions.copy()})
    world.reset(env.unwrapped.positions.copy(), rng)
    commands = np.random.default_rng(1).uniform(-2, 2, size=(world.n_agents, 2))
    for _ in range(20):
        result = world.step(commands.copy(), rng)
        env.step({a: commands[i] for i, a in enumerate(env.possible_agents)})
        assert isinstance(result, StepResult)
        np.testing.assert_array_equal(world.positions, env.unwrapped.positions)
        np.testing.assert_array_equal(world.wind_estimates, env.unwrapped.wind_estimates)
        np.testing.assert_array_equal(world.coverage_costs, env.unwrapped.coverage_costs)
    assert world.metrics == env.unwrapped.metrics


def test_step_clips_walls_and_reports_per_agent():
    world = SwarmWorld(scenarios.get("thesis"))
    rng = np.random.default_rng(0)
    world.reset(world.sample_starts(rng), rng)
    u = np.zeros((8, 2))
    u[0] = [0.0, -50.0]  # beyond u_max = 1: clipped; and toward the wall y = 0
    result = world.step(u, rng)
    assert result.clipped.tolist() == [True] + [False] * 7
    np.testing.assert_allclose(np.linalg.norm(result.commands[0]), 1.0)
    for _ in range(200):
        result = world.step(u, rng)
    assert result.boundary_contact[0] and not result.boundary_contact[1:].any()
    assert np.all(world.area_normals @ world.positions[0] <= world.area_offsets + 1e-12)
    assert result.min_separation.shape == (8,) and result.collision.dtype == bool


def test_env_arrays_are_read_only_views_of_the_world():
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    assert env.unwrapped.positions is env.unwrapped.world.positions
    with pytest.raises(AttributeError, match="read-only"):
        env.unwrapped.positions = np.zeros((8, 2))


def test_check_positions_names_the_agent_outside():
    world = SwarmWorld(scenarios.get("thesis"))
    p = world.sample_starts(np.random.default_rng(0))
    p[3] = [100.0, 100.0]
    with pytest.raises(ValueError, match="swarm0_3 lies outside the area"):
        world.check_positions(p)
    with pytest.raises(ValueError, match=r"finite \(8, 2\)"):
        world.check_positions(np.zeros((7, 2)))


def test_world_rejects_what_is_not_a_config():
    with pytest.raises(ValueError, match="EnvConfig"):
        SwarmWorld("thesis")


def test_non_finite_reset_positions_name_the_agent_and_a_crowded_region_is_a_value_error():
    import dataclasses

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.config import EnvConfig, SwarmConfig

    square = ((0, 0), (4, 0), (4, 3), (0, 3))
    env = msc.parallel_env(config=EnvConfig(area=square, swarms=(SwarmConfig(2, radius=0.2, max_speed=1.0),)))
    with pytest.raises(ValueError, match=r"must be finite; swarm0_1 has \[1.0, inf\]"):
        env.reset(options={"positions": np.array([[1.0, 1.0], [1.0, np.inf]])})
    crowded = EnvConfig(area=square, swarms=(SwarmConfig(40, radius=0.2, max_speed=1.0, start_region=((0, 0), (1, 0), (1, 1), (0, 1))),))
    with pytest.raises(ValueError, match="too crowded .enlarge start_region"):
        msc.parallel_env(config=dataclasses.replace(crowded))


def _variant(scenario):
    """A scenario, or one with another wind error mode, field or density."""
    import dataclasses

    from swarm_cov_env.geometry import GaussianMixtureDensity

    name, _, change = scenario.partition(":")
    config = scenarios.get(name)
    if change in ("boundary", "adversarial"):
        return dataclasses.replace(config, wind=dataclasses.replace(config.wind, error=change))
    if change == "misspecified":  # the true error in the ellipse scaled by 1.7
        return dataclasses.replace(config, wind=dataclasses.replace(config.wind, error_scale=1.7),
                                   cost=CostConfig(kind="near_miss", margin=0.3))
    if change == "uniform_field":
        return dataclasses.replace(config, wind=dataclasses.replace(config.wind, field="uniform", velocity=(0.3, -0.2)))
    if change == "gaussian":
        density = GaussianMixtureDensity(means=[[1.0, 1.0], [3.0, 2.5]], covariances=[np.eye(2) * 0.4, np.eye(2) * 0.8],
                                         weights=[1.0, 2.0])
        return dataclasses.replace(config, density=density)
    return config


@pytest.mark.parametrize("scenario", ["thesis", "thesis_wind", "thesis_montecarlo", "thesis_wind:boundary",
                                      "thesis_wind:adversarial", "thesis:uniform_field", "thesis_wind:gaussian",
                                      "thesis_wind_gnss", "thesis_wind_gnss:adversarial", "thesis_wind:misspecified"])
def test_compiled_step_is_the_numpy_reference_bit_for_bit(scenario):
    """SwarmWorld.step (the one compiled step) against the numpy reference of tests/reference.py,
    on walls pressed hard (straight runs at 3 u_max and more, clipped, so that centres are carried
    out and projected back), in every wind error mode and field, with a non-uniform density and
    with position errors: every state array, result, counter and the generator's state."""
    from reference import ReferenceWorld

    config = _variant(scenario)
    compiled, reference = SwarmWorld(config), ReferenceWorld(config)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    starts = compiled.sample_starts(np.random.default_rng(4))
    np.testing.assert_array_equal(compiled.reset(starts.copy(), rng_a), reference.reset(starts.copy(), rng_b))
    draw = np.random.default_rng(6)
    walls = 0
    for k in range(600):
        if k % 150 == 0:  # a new heading per agent: straight runs reach the walls and slide on them
            heading = draw.normal(size=(compiled.n_agents, 2))
        u = (3 * heading + draw.uniform(-1, 1, size=heading.shape)) * compiled.max_thrusts[:, None]
        a, b = compiled.step(u.copy(), rng_a), reference.step(u.copy(), rng_b)
        for name, x, y in zip(("commands", "clipped", "boundary_contact", "collision", "collision_onsets",
                               "min_separation"), a, b):
            np.testing.assert_array_equal(x, y, err_msg=name)
        np.testing.assert_array_equal(compiled.in_contact, reference.in_contact)
        for name in ("positions", "velocities", "commands", "cell_masses", "cell_centroids", "coverage_costs",
                     "true_wind", "uncertainty", "measurement_errors", "wind_estimates", "position_estimates",
                     "estimate_cell_masses", "estimate_cell_centroids", "wind_at_estimates"):
            x, y = getattr(compiled, name), getattr(reference, name)
            assert x.dtype == y.dtype and x.shape == y.shape, name
            np.testing.assert_array_equal(x, y, err_msg=name)
        assert (compiled.num_steps, compiled.time) == (reference.num_steps, reference.time)
        walls += int(a.boundary_contact.sum())
    assert compiled.metrics == reference.metrics
    assert rng_a.bit_generator.state == rng_b.bit_generator.state  # the same draws
    assert walls > 0  # the wall branch ran


def test_state_arrays_are_replaced_not_written_in_place():
    """An array read before a step keeps its values: the world replaces its state."""
    world = SwarmWorld(scenarios.get("thesis_wind"))
    rng = np.random.default_rng(0)
    world.reset(world.sample_starts(rng), rng)
    before, kept = world.positions, world.positions.copy()
    world.step(np.ones((world.n_agents, 2)), rng)
    np.testing.assert_array_equal(before, kept)
    assert not np.array_equal(world.positions, kept)
