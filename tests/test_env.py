"""The env: dynamics (4.1), walls, continuous collisions, rewards, starts, bad input, determinism."""

import dataclasses
import pickle

import numpy as np
import pytest
from gymnasium import spaces

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, RewardConfig, SwarmConfig, WindConfig
from swarm_cov_env.policies import LloydPolicy
from swarm_cov_env.wrappers import OrcaShield
from swarm_cov_env.geometry import points_in_convex_polygon, swarm_cell_moments

from conftest import three_swarm_config


def zero_actions(env):
    return {a: np.zeros(2, np.float32) for a in env.agents}


def test_thesis_setup_matches_spec():
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    u = env.unwrapped
    assert env.possible_agents == [f"swarm{j}_{i}" for j in range(2) for i in range(4)]
    np.testing.assert_array_equal(u.positions[:4], [(2, 1), (2, 1.5), (2.5, 1), (2.5, 1.5)])
    np.testing.assert_array_equal(u.positions[4:], [(5, 6), (5, 6.5), (5.5, 6), (5.5, 6.5)])
    np.testing.assert_array_equal(u.radii, 0.2)
    np.testing.assert_array_equal(u.swarm_ids, [0, 0, 0, 0, 1, 1, 1, 1])
    assert u.dt == 0.01
    np.testing.assert_array_equal(u.area, [(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)])
    assert u.positions.dtype == np.float64 and u.positions.shape == (8, 2)


def test_euler_step_with_uniform_wind():
    cfg = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field="uniform", velocity=(0.3, -0.2)))
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0)
    u = env.unwrapped
    x0 = u.positions.copy()
    actions = {a: np.array([0.5, 0.25], np.float32) for a in env.agents}
    env.step(actions)
    np.testing.assert_allclose(u.positions, x0 + 0.01 * (np.array([0.5, 0.25]) + [0.3, -0.2]), rtol=0, atol=1e-15)  # (4.1)


def test_observation_layout_matches_state():
    env = msc.parallel_env("thesis_wind")
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    layout = dict(u.observation_layout)
    for i, a in enumerate(env.possible_agents):
        o = obs[a]
        np.testing.assert_allclose(o[layout["position"]], u.positions[i], rtol=1e-6)
        assert o[layout["swarm_one_hot"]].tolist() == [float(u.swarm_ids[i] == j) for j in range(2)]
        np.testing.assert_allclose(o[layout["wind_estimate"]], u.wind_estimates[i], rtol=1e-6)
        np.testing.assert_allclose(o[layout["centroid_offset"]], u.cell_centroids[i] - u.positions[i], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(o[layout["cell_mass"]], u.cell_masses[i], rtol=1e-6)
        # nearest first, with correct same-swarm flags
        d = np.linalg.norm(u.positions - u.positions[i], axis=1)
        d[i] = np.inf
        j = int(np.argmin(d))
        nb = o[layout["neighbor0"]]
        np.testing.assert_allclose(nb[:2], u.positions[j] - u.positions[i], rtol=1e-6)
        assert nb[4] == float(u.swarm_ids[j] == u.swarm_ids[i]) and nb[5] == 1.0


def test_padding_rows_are_zero_when_fewer_agents_than_slots():
    cfg = three_swarm_config(observation=dataclasses.replace(three_swarm_config().observation, n_neighbors=12))
    env = msc.parallel_env(config=cfg)
    obs, _ = env.reset(seed=0)
    layout = dict(env.unwrapped.observation_layout)
    o = obs["swarm0_0"]
    assert o[layout["neighbor8"]][5] == 1.0  # 9 others
    np.testing.assert_array_equal(o[layout["neighbor9"]], 0.0)


def test_wall_puts_agent_on_boundary_and_reports_it():
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    actions = zero_actions(env)
    actions["swarm0_0"] = np.array([0.0, -1.0], np.float32)  # (2, 1) heads for the edge y = 0
    u = env.unwrapped
    for _ in range(150):
        _, _, _, _, infos = env.step(actions)
        if infos["swarm0_0"]["boundary_contact"]:
            break
    assert infos["swarm0_0"]["boundary_contact"]
    assert u.positions[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert points_in_convex_polygon(u.positions, u.area, tol=1e-12).all()
    assert not infos["swarm0_1"]["boundary_contact"]


def test_continuous_collision_detects_pass_through():
    """Two agents that swap sides within one step touch mid-step although both ends are apart."""
    cfg = EnvConfig(
        area=((0, 0), (10, 0), (10, 10), (0, 10)),
        swarms=(SwarmConfig(1, radius=0.1, max_speed=200.0, starts=((4.0, 5.0),)),
                SwarmConfig(1, radius=0.1, max_speed=200.0, starts=((6.0, 5.0),))),
        dt=0.01, max_cycles=5,
    )
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0)
    before = env.unwrapped.world.coverage_costs.copy()
    _, rewards, _, _, infos = env.step({"swarm0_0": np.array([150.0, 0], np.float32), "swarm1_0": np.array([-150.0, 0], np.float32)})
    x = env.unwrapped.positions
    assert np.linalg.norm(x[0] - x[1]) - 0.2 > 0  # apart at both ends of the step
    assert infos["swarm0_0"]["collision"] and infos["swarm1_0"]["collision"]
    assert infos["swarm0_0"]["min_separation"] == pytest.approx(-0.2)
    assert env.unwrapped.metrics["collisions"] == 1
    # the default reward: 10 (H_j(t) - H_j(t + dt)) / J_Q, less 1 for the step in contact
    progress = 10 * (before[0] - env.unwrapped.world.coverage_costs[0]) / env.unwrapped.world.area_spread()
    assert rewards["swarm0_0"] == pytest.approx(progress - 1.0, rel=1e-12)


def test_collision_onsets_versus_contact_steps():
    cfg = EnvConfig(
        area=((0, 0), (10, 0), (10, 10), (0, 10)),
        swarms=(SwarmConfig(1, radius=0.5, starts=((4.0, 5.0),)), SwarmConfig(1, radius=0.5, starts=((5.5, 5.0),))),
        max_cycles=100,
    )
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0)
    push = {"swarm0_0": np.array([1.0, 0], np.float32), "swarm1_0": np.array([-1.0, 0], np.float32)}
    for _ in range(40):
        env.step(push)
    m = env.unwrapped.metrics
    assert m["collisions"] == 1  # one onset, then continued contact
    assert m["contact_steps"] > 10
    assert m["min_separation"] < 0


def test_actions_beyond_the_actuator_disc_are_clipped_and_reported():
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    actions = zero_actions(env)
    actions["swarm0_0"] = np.array([1.0, 1.0], np.float32)  # in the Box, outside ||u|| <= 1
    x0 = env.unwrapped.positions[0].copy()
    _, _, _, _, infos = env.step(actions)
    assert infos["swarm0_0"]["action_clipped"] and not infos["swarm0_1"]["action_clipped"]
    np.testing.assert_allclose(env.unwrapped.positions[0] - x0, 0.01 * np.array([1, 1]) / np.sqrt(2), atol=1e-12)
    assert np.linalg.norm(env.unwrapped.commands[0]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"swarm9_0": [0.0, 0.0]}, "unknown agent"),
        ({"swarm0_0": [np.nan, 0.0]}, "swarm0_0 must be finite"),
        ({"swarm0_0": [np.inf, 0.0]}, "swarm0_0 must be finite"),
        ({"swarm0_0": [0.0, 0.0, 0.0]}, "swarm0_0 must have shape"),
        ({"swarm0_0": "left"}, "swarm0_0"),
    ],
)
def test_bad_actions_raise_and_leave_state_unchanged(bad, message):
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    before = env.unwrapped.positions.copy()
    actions = zero_actions(env)
    actions.update(bad)
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    np.testing.assert_array_equal(env.unwrapped.positions, before)
    assert env.unwrapped.num_steps == 0
    env.step(zero_actions(env))  # the next valid step works
    assert env.unwrapped.num_steps == 1


def test_missing_agent_raises():
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    actions = zero_actions(env)
    del actions["swarm1_2"]
    with pytest.raises(ValueError, match="swarm1_2"):
        env.step(actions)


def test_default_reward_is_the_normalised_coverage_progress_and_telescopes():
    """Default: 10 (H_j(t) - H_j(t + dt)) / J_Q per agent of swarm j; over an episode it sums to
    10 (H_j(0) - H_j(T)) / J_Q, the decrease of the final coverage cost the evaluation reports."""
    env = OrcaShield(msc.parallel_env("thesis_wind"))  # a whole episode, 1500 steps, no contact
    _, infos = env.reset(seed=3)
    world = env.unwrapped.world
    assert env.unwrapped.config.reward.kind == "coverage_progress"
    spread = world.area_spread()
    assert env.unwrapped.reward_scale == 10 / spread and env.unwrapped.reward_collision_penalty == spread / 10
    start = world.coverage_costs.copy()
    policy = LloydPolicy(env)
    obs, returns = env.reset(seed=3)[0], dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        before = world.coverage_costs.copy()
        obs, rewards, _, _, infos = env.step(policy(obs))
        for i, a in enumerate(env.possible_agents):
            j = world.swarm_ids[i]
            assert rewards[a] == env.unwrapped.reward_scale * (before[j] - world.coverage_costs[j])  # no contact
            returns[a] += rewards[a]
    for i, a in enumerate(env.possible_agents):
        j = world.swarm_ids[i]
        assert returns[a] == pytest.approx(10 * (start[j] - world.coverage_costs[j]) / spread, rel=1e-9)
        assert 5 < returns[a] < 100  # a return of the documented order (about 14) for Lloyd


def test_area_spread_is_the_polar_moment_of_the_area():
    """J_Q of the unit square about its centre is 1/6; of the thesis pentagon, brute force."""
    square = EnvConfig(area=((0, 0), (1, 0), (1, 1), (0, 1)), swarms=(SwarmConfig(1, radius=0.1, max_speed=1.0),))
    assert msc.parallel_env(config=square).unwrapped.world.area_spread() == pytest.approx(1 / 6, rel=1e-12)
    world = msc.parallel_env("thesis").unwrapped.world
    rng = np.random.default_rng(0)
    q = rng.uniform([0, 0], [8, 8], size=(400_000, 2))
    q = q[points_in_convex_polygon(q, world.area)]
    mc = 64.0 * np.mean(np.sum((q - q.mean(axis=0)) ** 2, axis=1)) * len(q) / 400_000
    assert world.area_spread() == pytest.approx(mc, rel=0.01)


def test_reward_scale_and_penalty_resolve_per_kind():
    assert RewardConfig().resolve(200.0) == (10 / 200.0, 20.0)
    assert RewardConfig(kind="energy").resolve(200.0) == (1.0, 1.0)
    assert RewardConfig(kind="swarm_cost", scale=2.0, collision_penalty=0.5).resolve(200.0) == (2.0, 0.5)
    assert RewardConfig(scale=3.0).resolve(200.0) == (3.0, 20.0)
    with pytest.raises(ValueError, match="RewardConfig.scale"):
        RewardConfig(scale=-1.0)


def test_rewards_energy_and_swarm_cost():
    cfg = dataclasses.replace(scenarios.get("thesis"), reward=RewardConfig(kind="energy"))
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0)
    actions = {a: np.array([0.3, -0.4], np.float32) for a in env.agents}
    _, rewards, _, _, infos = env.step(actions)
    u = env.unwrapped
    i = 2
    m = u.cell_masses[i] * (u.positions[i] - u.cell_centroids[i])
    expected = -0.01 * (1.0 * m @ m + 1.0 * 0.25)  # (2.10) integrand, s = r_e = 1, ||u||^2 = 0.25
    assert rewards["swarm0_2"] == pytest.approx(expected, rel=1e-6)
    cfg = dataclasses.replace(scenarios.get("thesis"), reward=dataclasses.replace(scenarios.get("thesis").reward, kind="swarm_cost"))
    env2 = msc.parallel_env(config=cfg)
    env2.reset(seed=0)
    _, rewards2, _, _, infos2 = env2.step(actions)
    assert rewards2["swarm1_0"] == pytest.approx(-0.01 * infos2["swarm1_0"]["coverage_cost"])
    assert infos2["swarm1_0"]["coverage_cost"] == pytest.approx(env2.unwrapped.coverage_costs[1])


def test_coverage_cost_info_is_the_swarms_H():
    env = msc.parallel_env("thesis")
    _, infos = env.reset(seed=0)
    u = env.unwrapped
    cells = swarm_cell_moments(u.positions, u.swarm_ids, u.area)
    for j in range(2):
        h = cells.costs[u.swarm_ids == j].sum()
        assert infos[f"swarm{j}_0"]["coverage_cost"] == pytest.approx(h)


@pytest.mark.parametrize("shielded", [False, True], ids=["bare", "shielded"])
def test_infos_of_a_lone_agent_and_of_a_crowd_are_the_worlds_rows(shielded):
    """Every agent's position, velocity and coverage cost in its info are its own row of the
    world (and copies), also for a world of one agent, whose per-agent lookups are built apart."""
    square = ((0.0, 0.0), (12.0, 0.0), (12.0, 12.0), (0.0, 12.0))
    one = EnvConfig(area=square, swarms=(SwarmConfig(1, radius=0.3),), wind=WindConfig(field="thesis"), max_cycles=5)
    for config in (one, three_swarm_config()):
        env = msc.parallel_env(config=config)
        if shielded:
            env = OrcaShield(env)
        env.reset(seed=3)
        world = env.unwrapped.world
        rng = np.random.default_rng(0)
        for _ in range(3):
            actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            *_, infos = env.step(actions)
            assert list(infos) == env.unwrapped.possible_agents
            for i, info in enumerate(infos.values()):
                assert np.array_equal(info["position"], world.positions[i])
                assert np.array_equal(info["velocity"], world.velocities[i])
                assert info["coverage_cost"] == world.coverage_costs[world.swarm_ids[i]]
                assert not np.shares_memory(info["position"], world.positions)


def test_same_seed_same_episode_bit_for_bit():
    def episode(seed):
        env = msc.parallel_env("thesis_montecarlo")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(123)
        traj = [env.unwrapped.positions.copy()]
        for _ in range(60):
            actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            obs, rewards, *_ = env.step(actions)
            traj.append(env.unwrapped.positions.copy())
        return np.array(traj), np.stack(list(obs.values())), np.array(list(rewards.values()))

    a, b, c = episode(7), episode(7), episode(8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0][0], c[0][0])  # another seed, other starts


def test_wind_errors_follow_the_seed():
    def errors(seed):
        env = msc.parallel_env("thesis_wind")
        env.reset(seed=seed)
        out = [env.unwrapped.measurement_errors.copy()]
        for _ in range(5):
            env.step(zero_actions(env))
            out.append(env.unwrapped.measurement_errors.copy())
        return np.array(out)

    np.testing.assert_array_equal(errors(1), errors(1))
    assert not np.array_equal(errors(1), errors(2))


def test_random_starts_respect_regions_clearance_and_separation():
    env = msc.parallel_env("thesis_montecarlo")
    import shapely

    cfg = env.unwrapped.config
    q = shapely.Polygon(cfg.area)
    for seed in range(20):
        env.reset(seed=seed)
        x, r = env.unwrapped.positions, env.unwrapped.radii
        d = np.linalg.norm(x[:, None] - x[None], axis=-1) - (r[:, None] + r[None])
        np.fill_diagonal(d, np.inf)
        assert d.min() > 0
        for j, swarm in enumerate(cfg.swarms):
            region = shapely.Polygon(swarm.start_region).intersection(q)
            for p, rr in zip(x[env.unwrapped.swarm_ids == j], r[env.unwrapped.swarm_ids == j]):
                pt = shapely.Point(p)
                assert region.buffer(1e-9).contains(pt)
                assert q.exterior.distance(pt) >= rr - 1e-9


def test_reset_positions_option():
    env = msc.parallel_env("thesis")
    pos = np.array([(2, 1), (2, 2), (3, 1), (3, 2), (5, 5), (5, 6), (6, 5), (6, 6)], float)
    env.reset(seed=0, options={"positions": pos})
    np.testing.assert_array_equal(env.unwrapped.positions, pos)
    with pytest.raises(ValueError, match="outside"):
        env.reset(options={"positions": pos + 10})
    with pytest.warns(UserWarning, match="ignores unknown options"):
        env.reset(options={"speed_for_this_test": 3})


def test_unknown_reset_options_warn_once_per_process(monkeypatch):
    """PettingZoo's own API test resets with options={"options": 1}: one warning, not one per
    reset (it was 16 of the suite's 28 warnings)."""
    import warnings

    import swarm_cov_env.core.env as env_module

    monkeypatch.setattr(env_module, "_WARNED_OPTIONS", set())
    env = msc.parallel_env("thesis")
    with pytest.warns(UserWarning, match=r"ignores unknown options \['options'\]"):
        env.reset(options={"options": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second warning would raise
        env.reset(options={"options": 1})
        msc.parallel_env("thesis").reset(options={"options": 2})
    with pytest.warns(UserWarning, match="unknown options"):  # another key set: said once too
        env.reset(options={"colour": "red"})


def test_truncation_after_max_cycles_empties_agents():
    env = msc.parallel_env("thesis", max_cycles=3)
    env.reset(seed=0)
    for k in range(3):
        _, _, terms, truncs, _ = env.step(zero_actions(env))
        assert all(type(v) is bool for v in truncs.values()) and not any(terms.values())
    assert all(truncs.values()) and env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_state_space_contains_state():
    env = msc.parallel_env("thesis_wind")
    env.reset(seed=0)
    s = env.state()
    assert s.dtype == np.float32 and env.state_space.contains(s)
    np.testing.assert_allclose(s[:16], env.unwrapped.positions.ravel(), rtol=1e-6)


def test_env_pickles_for_vector_wrappers():
    env = msc.parallel_env("thesis_wind")
    clone = pickle.loads(pickle.dumps(env))
    clone.reset(seed=4)
    env.reset(seed=4)
    np.testing.assert_array_equal(clone.unwrapped.positions, env.unwrapped.positions)


def test_unknown_scenario_and_render_mode():
    with pytest.raises(ValueError, match="unknown scenario 'nope'.*thesis"):
        msc.parallel_env("nope")
    with pytest.raises(ValueError, match="render_mode"):
        msc.parallel_env("thesis", render_mode="ascii")


def test_aec_env_exposes_unwrapped_state():
    aec = msc.env(scenario="thesis")
    aec.reset(seed=0)
    assert aec.unwrapped.positions.shape == (8, 2)
    raw = msc.raw_env(scenario="thesis")
    raw.reset(seed=0)
    assert raw.unwrapped.positions.shape == (8, 2)


def test_rgb_array_frame():
    env = msc.parallel_env("thesis_wind", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(zero_actions(env))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 10  # something was drawn
    env.close()


def test_rgb_array_frame_with_uncertainty_ellipses_differs():
    def frame(ellipses):
        env = msc.parallel_env("thesis_wind", render_mode="rgb_array", render_ellipses=ellipses)
        env.reset(seed=0)
        env.step(zero_actions(env))
        out = env.render()
        env.close()
        return out

    a, b = frame(False), frame(True)
    assert a.shape == b.shape and (a != b).any()


def test_gaussian_mixture_density_drives_the_cells():
    from swarm_cov_env.geometry import GaussianMixtureDensity

    density = GaussianMixtureDensity(weights=[1.0], means=[[4.0, 4.0]], covariances=[np.eye(2) * 0.25])  # >= 5 sigma inside Q
    cfg = dataclasses.replace(scenarios.get("thesis"), density=density)
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0)
    u = env.unwrapped
    # total mass of each swarm's partition is the density's mass inside Q (~1, the Gaussian is well inside)
    for j in range(2):
        assert u.cell_masses[u.swarm_ids == j].sum() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(
        u.cell_masses, swarm_cell_moments(u.positions, u.swarm_ids, u.area, density).masses
    )


def test_user_callable_wind_field_is_used_and_checked():
    def swirl(points, t):
        return np.column_stack([-points[:, 1], points[:, 0]]) * 0.01

    cfg = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field=swirl))
    env = msc.parallel_env(config=cfg)
    env.reset(seed=0)
    x0 = env.unwrapped.positions.copy()
    env.step(zero_actions(env))
    np.testing.assert_allclose(env.unwrapped.positions, x0 + 0.01 * swirl(x0, 0.0), atol=1e-15)

    bad = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field=lambda p, t: np.full((len(p), 2), np.nan)))
    with pytest.raises(ValueError, match="finite"):
        msc.parallel_env(config=bad).reset(seed=0)


def test_scenario_and_config_together_are_an_error():
    with pytest.raises(ValueError, match="not both"):
        msc.parallel_env(scenario="thesis", config=scenarios.get("thesis_wind"))
    assert msc.parallel_env(config=scenarios.get("thesis_wind")).config.name == "thesis_wind"
    assert msc.parallel_env().config.name == "thesis"


def test_step_before_reset_says_so():
    env = msc.parallel_env("thesis", max_cycles=2)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    env.reset(seed=0)
    for _ in range(2):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step({a: np.zeros(2) for a in env.possible_agents})


def test_fixed_start_whose_disc_crosses_the_wall_is_rejected():
    square = ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0))
    with pytest.raises(ValueError, match=r"\(0.05, 2.0\) is 0.05 from the area's boundary") as error:
        EnvConfig(area=square, swarms=(SwarmConfig(1, radius=0.2, starts=((0.05, 2.0),)),))
    assert "np.float64" not in str(error.value)
    EnvConfig(area=square, swarms=(SwarmConfig(1, radius=0.2, starts=((0.2, 2.0),)),))  # touching is fine
    EnvConfig(area=square, swarms=(SwarmConfig(1, radius=0.2, starts=((0.05, 2.0),)),), start_clearance=0.0)


def test_declared_bound_of_a_wind_callable_makes_the_observation_bounds_finite(caplog):
    def swirl(points, t):
        return np.column_stack([-points[:, 1], points[:, 0]]) * 0.01  # |v| <= 0.01 * 8 on the thesis area

    undeclared = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field=swirl))
    with pytest.warns(UserWarning, match="max_speed"):
        env = msc.parallel_env(config=undeclared)
    assert not np.all(np.isfinite(env.observation_space("swarm0_0").low))
    declared = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field=swirl, max_speed=0.1))
    env = msc.parallel_env(config=declared)
    space = env.observation_space("swarm0_0")
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    obs, _ = env.reset(seed=0)
    assert all(space.contains(o) for o in obs.values())
    too_small = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field=swirl, max_speed=0.01))
    with pytest.raises(ValueError, match="declared WindConfig.max_speed"):
        msc.parallel_env(config=too_small)
    with pytest.raises(ValueError, match="user wind callable"):
        WindConfig(field="thesis", max_speed=1.0)


# ---------------------------------------------------------------------- normalised actions


def test_normalized_actions_are_u_over_each_agents_u_max():
    """Box(-1, 1) for every agent; a * u_max drives the world as the physical action u does,
    radial clipping onto the unit disc is reported as on the physical disc."""
    physical = three_swarm_config()  # max_thrust 1.2, 1.0, 0.8
    normalised = dataclasses.replace(physical, normalized_actions=True)
    env_u, env_a = msc.parallel_env(config=physical), msc.parallel_env(config=normalised)
    assert all(env_a.action_space(a) == spaces.Box(-1.0, 1.0, (2,), np.float32) for a in env_a.possible_agents)
    assert len({env_u.action_space(a).high[0] for a in env_u.possible_agents}) == 3
    env_u.reset(seed=4)
    env_a.reset(seed=4)
    u_max = env_u.unwrapped.max_thrusts
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-1.2, 1.2, size=(env_a.unwrapped.n_agents, 2))  # some outside the unit disc
        _, r_u, _, _, i_u = env_u.step(dict(zip(env_u.possible_agents, a * u_max[:, None])))
        _, r_a, _, _, i_a = env_a.step(dict(zip(env_a.possible_agents, a)))
        np.testing.assert_allclose(env_a.unwrapped.positions, env_u.unwrapped.positions, rtol=0, atol=1e-12)
        outside = np.linalg.norm(a, axis=1) > 1
        assert [i_a[x]["action_clipped"] for x in env_a.possible_agents] == outside.tolist()
        assert [i_u[x]["action_clipped"] for x in env_u.possible_agents] == outside.tolist()


def test_normalized_actions_under_the_shield_and_lloyd():
    """LloydPolicy returns u / u_max; the shield works in u and hands the env u / u_max, so the
    episode is the physical one driven by a * u_max (to the rounding of one division)."""
    physical = three_swarm_config(max_cycles=60)
    normalised = dataclasses.replace(physical, normalized_actions=True)
    env_u, env_a = OrcaShield(msc.parallel_env(config=physical)), OrcaShield(msc.parallel_env(config=normalised))
    policy = LloydPolicy(env_a)
    obs, _ = env_a.reset(seed=1)
    env_u.reset(seed=1)
    u_max = env_u.unwrapped.max_thrusts
    while env_a.agents:
        actions = policy(obs)
        assert max(np.linalg.norm(v) for v in actions.values()) <= 1 + 1e-6
        commands = {a: np.asarray(v, np.float64) * u_max[i] for i, (a, v) in enumerate(actions.items())}
        obs, _, _, _, i_a = env_a.step(actions)
        _, _, _, _, i_u = env_u.step(commands)
        np.testing.assert_allclose(env_a.unwrapped.positions, env_u.unwrapped.positions, rtol=0, atol=1e-12)
        for a in env_a.possible_agents:
            assert i_a[a]["shield"]["intervened"] == i_u[a]["shield"]["intervened"]
            assert i_a[a]["shield"]["correction"] == pytest.approx(i_u[a]["shield"]["correction"], abs=1e-12)
    assert env_a.shield_metrics["interventions"] == env_u.shield_metrics["interventions"] > 0


def test_normalized_actions_are_exact_for_the_thesis_limits():
    """u_max = 1: the normalised env is the physical one, bit for bit."""
    cfg = scenarios.get("thesis_wind")
    envs = [msc.parallel_env(config=dataclasses.replace(cfg, normalized_actions=flag, max_cycles=50)) for flag in (False, True)]
    for env in envs:
        env.reset(seed=2)
    rng = np.random.default_rng(1)
    while envs[0].agents:
        a = dict(zip(envs[0].possible_agents, rng.uniform(-1, 1, size=(8, 2))))
        out = [env.step(a) for env in envs]
        assert out[0][1] == out[1][1]
        assert np.array_equal(envs[0].unwrapped.positions, envs[1].unwrapped.positions)
    with pytest.raises(ValueError, match="normalized_actions"):
        dataclasses.replace(cfg, normalized_actions="yes")


def test_coverage_progress_reward_is_the_numpy_expression_bit_for_bit():
    """The default reward, computed in Python floats, against
    ``scale * ((H(t) - H(t + dt))[swarm_ids] - penalty * touched)`` in numpy, over steps with
    and without contact."""
    env = msc.parallel_env("thesis")
    env.reset(seed=2)
    agents = env.possible_agents
    rng = np.random.default_rng(3)
    touching = 0
    for _ in range(300):
        before = env.world.coverage_costs.copy()
        actions = dict(zip(agents, rng.uniform(-1, 1, (len(agents), 2)).astype(np.float32)))
        _, rewards, _, _, infos = env.step(actions)
        touched = np.array([infos[a]["collision"] for a in agents])
        expected = env.reward_scale * ((before - env.world.coverage_costs)[env.world.swarm_ids]
                                       - env.reward_collision_penalty * touched)
        got = [rewards[a] for a in agents]
        assert all(type(r) is float for r in got)
        np.testing.assert_array_equal(np.array(got), expected)
        touching += int(touched.any())
    assert touching > 0  # the penalty term ran


def test_huge_finite_actions_are_accepted_and_clipped():
    """The largest finite actions step, clipped onto the actuator disc and reported; a NaN
    among them is refused."""
    env = msc.parallel_env("thesis")
    env.reset(seed=0)
    big = np.finfo(np.float64).max
    actions = {a: np.array([big, big]) for a in env.possible_agents}
    _, _, _, _, infos = env.step(actions)
    assert all(info["action_clipped"] for info in infos.values())
    assert np.isfinite(env.world.positions).all()
    with pytest.raises(ValueError, match="must be finite"):
        env.step({**actions, env.possible_agents[3]: np.array([np.nan, 0.0])})


@pytest.mark.parametrize("shielded", [False, True])
def test_a_dict_subclass_that_answers_missing_keys_is_still_checked_by_name(shielded):
    """A defaultdict with a misspelt name: the name is refused, the dict is not changed (a
    lookup of the missing agent would insert it) and nothing steps."""
    import collections

    env = msc.parallel_env("thesis_wind")
    env = OrcaShield(env) if shielded else env
    env.reset(seed=0)
    actions = collections.defaultdict(lambda: np.zeros(2, np.float32))
    for a in env.possible_agents[1:]:
        actions[a] = np.full(2, 0.1, np.float32)
    actions["swarm0_O"] = np.full(2, 0.1, np.float32)  # a letter O for the zero
    with pytest.raises(ValueError, match="unknown agent name.*swarm0_O"):
        env.step(actions)
    assert len(actions) == len(env.possible_agents) and "swarm0_0" not in actions
    assert env.unwrapped.num_steps == 0


def test_a_wind_callable_faster_than_declared_mid_episode_is_named_at_that_step():
    """The construction probe reads the field at t = 0 only; a field that outgrows its declared
    max_speed later is refused at the step that reads it, with the speed, the time and the
    bound in the message, bare and under the shield alike."""
    from swarm_cov_env.wrappers import OrcaShield

    def growing(points, t):
        return np.full((points.shape[0], 2), 0.01 + 10.0 * t)

    config = dataclasses.replace(scenarios.get("thesis"), wind=WindConfig(field=growing, max_speed=0.05))
    for env in (msc.parallel_env(config=config), OrcaShield(msc.parallel_env(config=config))):
        env.reset(seed=0)
        still = {a: np.zeros(2, np.float32) for a in env.possible_agents}
        with pytest.raises(ValueError, match=r"speed of .* at t = 0\.0[0-9]*, above its declared WindConfig\.max_speed = 0\.05"):
            for _ in range(5):
                env.step(still)
