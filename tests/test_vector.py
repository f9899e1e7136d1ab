"""swarm_cov_env.vector: world b of a batch is the single env's episode with seed s + b, bit for bit.

Every comparison runs B single envs (``msc.parallel_env``, under ``OrcaShield`` when shielded)
beside one :class:`VectorMultiSwarmEnv` on the same actions, across auto-reset boundaries, and
compares observations, rewards, truncations, positions, every info entry and the episode
counters with exact equality.
"""

import dataclasses

import numpy as np
import pytest

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, ShieldConfig, SwarmConfig, WindConfig
from swarm_cov_env.geometry import GaussianMixtureDensity
from swarm_cov_env.vector import VectorMultiSwarmEnv
from swarm_cov_env.wrappers import OrcaShield

from conftest import three_swarm_config
from jamming import jamming_world


def single_envs(config, shield, num_envs):
    envs = []
    for _ in range(num_envs):
        env = msc.parallel_env(config=config)
        envs.append(env if shield is None else OrcaShield(env, shield))
    return envs


def toward_points(venv, targets, gain=1.0):
    """Commands at full speed toward one target per world (jams and walls), clipped into u_max."""
    base = venv.setup
    d = targets[:, None, :] - venv.positions
    v_des = gain * d / np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-12) * base.max_speeds[None, :, None]
    u = v_des - venv.wind_estimates
    lim = 0.999 * base.max_thrusts[None, :]
    norm = np.linalg.norm(u, axis=2)
    u *= np.minimum(1.0, lim / np.maximum(norm, 1e-300))[..., None]
    return u.astype(np.float32)


def assert_world_equal(venv, b, env, obs, rewards, truncations, infos, ref):
    """World b of the batch's step results against one single env's (obs, rewards, truncations, infos)."""
    agents = env.possible_agents
    ref_obs, ref_rewards, ref_truncations, ref_infos = ref
    assert np.array_equal(np.stack([ref_obs[a] for a in agents]), obs[b]), f"observations of world {b}"
    assert obs.dtype == np.float32
    assert np.array_equal(np.array([ref_rewards[a] for a in agents]), rewards[b]), f"rewards of world {b}"
    assert [ref_truncations[a] for a in agents] == truncations[b].tolist()
    assert np.array_equal(env.unwrapped.world.positions, venv.positions[b])
    for i, a in enumerate(agents):
        for key, value in ref_infos[a].items():
            if key == "shield":
                for k, v in value.items():
                    assert infos["shield"][k][b, i] == v, f"infos['shield'][{k!r}] of world {b}, {a}"
            else:
                assert np.array_equal(np.asarray(value), infos[key][b, i]), f"infos[{key!r}] of world {b}, {a}"


def run_beside(config, shield, *, num_envs=3, steps=14, seed=10, policy="random", action_seed=1):
    """Step the batch and the single envs together; returns counts of what happened."""
    venv = VectorMultiSwarmEnv(config=config, num_envs=num_envs, shield=shield)
    envs = single_envs(config, shield, num_envs)
    obs, infos = venv.reset(seed=seed)
    for b, env in enumerate(envs):
        ref_obs, ref_infos = env.reset(seed=seed + b)
        no_trunc = dict.fromkeys(env.possible_agents, False)
        assert_world_equal(venv, b, env, obs, np.zeros_like(obs[..., 0], dtype=float), np.zeros(obs.shape[:2], bool),
                           infos, (ref_obs, dict.fromkeys(env.possible_agents, 0.0), no_trunc, ref_infos))
    rng = np.random.default_rng(action_seed)
    lim = venv.setup.max_thrusts
    corners = np.asarray(config.area)
    if policy == "jam":  # one common point per world: agents squeeze together
        targets = rng.dirichlet(np.ones(len(corners)), num_envs) @ corners
    else:  # a corner per world: agents press on the walls
        targets = corners[rng.integers(0, len(corners), num_envs)]
    counts = dict(boundary=0, intervened=0, repaired=0, clipped=0, autoresets=0, wall_gap=np.inf)
    normals, offsets = venv.setup.area_normals, venv.setup.area_offsets
    for t in range(steps):
        if policy == "random" or t % 3 == 0:
            actions = (rng.uniform(-1.5, 1.5, (num_envs, venv.n_agents, 2)) * lim[None, :, None]).astype(np.float32)
        else:
            actions = toward_points(venv, targets)
        if config.normalized_actions:  # the action is u / u_max
            actions = (actions / lim[None, :, None]).astype(np.float32)
        obs, rewards, terminations, truncations, infos = venv.step(actions)
        assert not terminations.any()
        for b, env in enumerate(envs):
            agents = env.possible_agents
            if not env.agents:  # the single env's reset is the batch's auto-reset step
                assert infos["autoreset"][b]
                counts["autoresets"] += 1
                ref_obs, ref_infos = env.reset()
                ref = (ref_obs, dict.fromkeys(agents, 0.0), dict.fromkeys(agents, False), ref_infos)
            else:
                assert not infos["autoreset"][b]
                ref_obs, ref_rewards, _, ref_truncations, ref_infos = env.step(
                    {a: actions[b, i] for i, a in enumerate(agents)})
                ref = (ref_obs, ref_rewards, ref_truncations, ref_infos)
                if all(ref_truncations.values()):  # episode counters at the end of the episode
                    assert venv.metrics["steps"][b] == env.unwrapped.metrics["steps"]
                    for key, value in env.unwrapped.metrics.items():
                        assert venv.metrics[key][b] == value, f"metrics[{key!r}] of world {b}"
                    for key, value in getattr(env, "shield_metrics", {}).items():
                        assert venv.shield_metrics[key][b] == value, f"shield_metrics[{key!r}] of world {b}"
            assert_world_equal(venv, b, env, obs, rewards, truncations, infos, ref)
        counts["boundary"] += int(infos["boundary_contact"].sum())
        gaps = offsets[None, None, :] - venv.positions @ normals.T  # (B, n, k) distance to each edge line
        counts["wall_gap"] = min(counts["wall_gap"], float(gaps.min()))
        counts["clipped"] += int(infos["action_clipped"].sum())
        if shield is not None:
            counts["clipped"] += int(infos["shield"]["proposal_clipped"].sum())
            counts["intervened"] += int(infos["shield"]["intervened"].sum())
            counts["repaired"] += int(infos["shield"]["repaired"].sum())
    return counts


def short(name, max_cycles=6):
    return dataclasses.replace(scenarios.get(name), max_cycles=max_cycles)


# ---------------------------------------------------------------------- bit for bit


@pytest.mark.parametrize("shielded", [False, True], ids=["bare", "shielded"])
@pytest.mark.parametrize("name", ["thesis", "thesis_wind", "thesis_montecarlo"])
def test_world_b_is_the_single_env_with_seed_s_plus_b(name, shielded):
    shield = ShieldConfig() if shielded else None
    counts = run_beside(short(name), shield, steps=20, policy="walls")
    assert counts["autoresets"] == 2 * 3  # truncations at steps 6 and 13: two boundaries per world
    assert counts["clipped"] > 0
    if shielded:
        assert counts["intervened"] > 0


@pytest.mark.parametrize("shielded", [False, True], ids=["bare", "shielded"])
@pytest.mark.parametrize("name", ["thesis", "thesis_wind", "thesis_montecarlo"])
def test_walls_at_long_steps(name, shielded):
    """dt = 0.3: agents reach the walls within an episode (the wall test, the projection, the
    shield's area lines) and cross auto-resets there."""
    config = dataclasses.replace(scenarios.get(name), dt=0.3, max_cycles=12)
    counts = run_beside(config, ShieldConfig() if shielded else None, steps=30, policy="walls")
    if shielded:  # the area lines kept every centre inside, pressed against the wall
        assert counts["wall_gap"] < 0.02
    else:  # centres carried beyond the wall and put back on it
        assert counts["boundary"] > 0


def test_three_swarms_boundary_errors_and_fixed_plus_drawn_starts():
    config = three_swarm_config(max_cycles=7)
    counts = run_beside(config, ShieldConfig(), steps=16, policy="walls", seed=3)
    assert counts["intervened"] > 0 and counts["autoresets"] == 2 * 3
    run_beside(config, None, steps=9, seed=4)


def test_neighbour_limits_and_longer_horizon():
    """RVO2-style limits drop pairs (reported per agent, the guarantee void) and tau = 10 dt."""
    config = short("thesis_wind", 6)
    limited = ShieldConfig(neighbor_dist=0.6, max_neighbors=1, time_horizon=0.1)
    venv = VectorMultiSwarmEnv(config=config, num_envs=3, shield=limited)
    venv.reset(seed=9)
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 8, 2)).astype(np.float32)
    _, _, _, _, infos = venv.step(actions)
    assert infos["shield"]["dropped_pairs"].sum() > 0 and not infos["shield"]["guarantee_holds"].all()
    run_beside(config, limited, steps=13, seed=9)


def test_more_dropped_pairs_than_the_first_buffer_holds():
    """Every agent ignores all but one of the others within a long horizon: more dropped pairs
    in one call than the batch's first buffer holds (4 n rows a world). The worlds that do not
    fit stop after their shield pass and run again into a larger buffer; each world is still its
    single env, bit for bit."""
    config = short("thesis_montecarlo", 6)
    crowded = ShieldConfig(time_horizon=5.0, neighbor_dist=20.0, max_neighbors=1)
    venv = VectorMultiSwarmEnv(config=config, num_envs=3, shield=crowded)
    venv.reset(seed=2)
    n = venv.n_agents
    _, _, _, _, infos = venv.step(np.random.default_rng(1).uniform(-1, 1, (3, n, 2)).astype(np.float32))
    assert infos["shield"]["dropped_pairs"].sum() > 4 * 3 * n
    run_beside(config, crowded, steps=9, seed=2)


@pytest.mark.parametrize("shielded", [False, True], ids=["bare", "shielded"])
def test_normalized_actions(shielded):
    """Actions u / u_max with unequal u_max (1.2, 1.0, 0.8): the batch scales them as the env does,
    and the shield hands the env u_new / u_max, which the env multiplies back."""
    config = three_swarm_config(max_cycles=6, normalized_actions=True)
    venv = VectorMultiSwarmEnv(config=config, num_envs=1, shield=None)
    assert np.all(venv.single_action_space.high == 1.0)
    counts = run_beside(config, ShieldConfig() if shielded else None, steps=14, policy="walls", seed=8)
    assert counts["clipped"] > 0 and counts["autoresets"] == 2 * 3


@pytest.mark.parametrize("shielded", [False, True], ids=["bare", "shielded"])
@pytest.mark.parametrize("mode", ["uniform", "boundary", "adversarial"])
def test_position_estimates(mode, shielded):
    """EnvConfig.position_error: estimates drawn after the cells and before the wind, observations
    and the wind reading at the estimates, the shield planning from them with R + rho."""
    from swarm_cov_env.config import PositionErrorConfig

    base = dataclasses.replace(scenarios.get("thesis_wind_gnss"), max_cycles=6)
    config = base if mode == "uniform" else base.replace(position_error=PositionErrorConfig(radius=0.05, error=mode))
    counts = run_beside(config, ShieldConfig() if shielded else None, steps=14, policy="jam", seed=12)
    assert counts["autoresets"] == 2 * 3


@pytest.mark.parametrize("error", ["adversarial", "uniform"])
def test_gaussian_density_and_error_modes(error):
    density = GaussianMixtureDensity(means=((3.0, 3.0),), covariances=(((1.0, 0.0), (0.0, 1.0)),), weights=(1.0,))
    config = dataclasses.replace(short("thesis_montecarlo_wind", 5), density=density,
                                 wind=WindConfig(field="uniform", velocity=(0.1, 0.05), error=error))
    run_beside(config, ShieldConfig.thesis(), num_envs=2, steps=8, seed=2)


def test_reward_kinds_and_scales():
    for reward in [dict(kind="energy"), dict(kind="swarm_cost", scale=2.0, collision_penalty=0.5)]:
        base = short("thesis_montecarlo", 5)
        config = dataclasses.replace(base, reward=dataclasses.replace(base.reward, **reward))
        run_beside(config, None, num_envs=2, steps=7, seed=5)


def test_joint_repair_runs_per_affected_world():
    config = jamming_world(np.random.default_rng(20241), "thesis", "uniform", max_cycles=60)
    counts = run_beside(config, ShieldConfig(), num_envs=2, steps=45, seed=7, policy="jam", action_seed=3)
    assert counts["repaired"] > 0, "the jam never needed the joint repair: the test would not test it"


def test_batch_prefix_does_not_depend_on_batch_size():
    config = short("thesis_montecarlo_wind", 4)
    small = VectorMultiSwarmEnv(config=config, num_envs=2)
    large = VectorMultiSwarmEnv(config=config, num_envs=5)
    a, _ = small.reset(seed=0)
    b, _ = large.reset(seed=0)
    assert np.array_equal(a, b[:2])
    rng = np.random.default_rng(0)
    for _ in range(6):
        actions = rng.uniform(-1, 1, (5, 8, 2)).astype(np.float32)
        a, ra, *_ = small.step(actions[:2])
        b, rb, *_ = large.step(actions)
        assert np.array_equal(a, b[:2]) and np.array_equal(ra, rb[:2])
    assert not np.array_equal(b[0], b[1])  # worlds with different seeds differ


# ---------------------------------------------------------------------- auto-reset


def test_next_step_autoreset_ignores_the_action_and_resets_that_world_only():
    config = short("thesis_wind", 3)
    venv = VectorMultiSwarmEnv(config=config, num_envs=2, seed=4)
    first, _ = venv.reset()
    again = VectorMultiSwarmEnv(config=config, num_envs=2)
    assert np.array_equal(again.reset(seed=4)[0], first)  # the constructor's seed is reset(seed=)'s
    zeros = np.zeros((2, 8, 2), np.float32)
    for t in range(3):
        obs, rewards, _, truncations, infos = venv.step(zeros)
        assert truncations.all() == (t == 2)
    assert venv.num_steps.tolist() == [3, 3]
    wild = np.full((2, 8, 2), 0.7, np.float32)
    obs, rewards, terminations, truncations, infos = venv.step(wild)
    assert infos["autoreset"].tolist() == [True, True]
    assert venv.num_steps.tolist() == [0, 0] and (rewards == 0).all() and not truncations.any()
    assert not infos["collision"].any() and not infos["shield"]["intervened"].any()
    assert np.array_equal(infos["min_separation"], venv._start_clearance)
    # fixed starts: the new episode starts where the first did; the wind draws went on
    assert np.array_equal(obs[..., :2], first[..., :2]) and not np.array_equal(obs, first)
    obs, *_, infos = venv.step(wild)
    assert not infos["autoreset"].any() and venv.num_steps.tolist() == [1, 1]


def test_reset_worlds_resets_only_those():
    venv = VectorMultiSwarmEnv("thesis_montecarlo", num_envs=3, shield=None)
    start, _ = venv.reset(seed=1)
    venv.step(np.zeros((3, 8, 2), np.float32))
    obs = venv.reset_worlds([1], seeds=[2])
    ref, _ = msc.parallel_env("thesis_montecarlo").reset(seed=2)
    assert np.array_equal(obs[0], np.stack(list(ref.values())))
    assert venv.num_steps.tolist() == [1, 0, 1]


# ---------------------------------------------------------------------- kernels


@pytest.mark.parametrize("seed", [0, 1, 2**40 + 17])
def test_compiled_draws_are_what_numpy_draws(seed):
    """The compiled step's draws (kernels.draws: the bit generator's next_double through its
    address) are Generator.random's doubles, and leave the generator where random leaves it."""
    from swarm_cov_env.kernels.draws import bit_generator_addresses, draw_uniforms

    generator, twin = np.random.default_rng(seed), np.random.default_rng(seed)
    generator.random(3)
    twin.random(3)
    out = np.empty((500, 2))
    draw_uniforms(np.array(bit_generator_addresses(generator), dtype=np.int64), out)
    assert np.array_equal(out, twin.random((500, 2)))
    assert generator.bit_generator.state == twin.bit_generator.state


def test_block_draws_equal_sequential_draws():
    """The property the single env relies on (rng.random((n, 2)) per step): a (T, n, 2) block
    is T draws of (n, 2), so draw order, not call shape, fixes the stream."""
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    assert np.array_equal(a.random((40, 8, 2)), np.stack([b.random((8, 2)) for _ in range(40)]))


def test_wall_test_is_one_fused_multiply_add():
    """The compiled wall test evaluates n . x as fma(n_y, y, n_x x) on every machine (compared
    with exact rational arithmetic)."""
    from reference import fma

    from swarm_cov_env.kernels.physics import edge_value

    normals = VectorMultiSwarmEnv("thesis", num_envs=1, shield=None).setup.area_normals
    rng = np.random.default_rng(123)
    for _ in range(50):
        x, y = rng.uniform(-1, 9, 2)
        for e in range(normals.shape[0]):
            assert edge_value(normals, e, x, y) == fma(normals[e, 1], y, normals[e, 0] * x)


# ---------------------------------------------------------------------- errors


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="not both"):
        VectorMultiSwarmEnv("thesis", config=scenarios.get("thesis"))
    with pytest.raises(ValueError, match="num_envs"):
        VectorMultiSwarmEnv("thesis", num_envs=0)
    with pytest.raises(ValueError, match="others='proposed'"):
        VectorMultiSwarmEnv("thesis", shield=ShieldConfig(others="model"))
    still = WindConfig(field=lambda p, t: 0 * p, max_speed=0.0)
    callable_wind = dataclasses.replace(scenarios.get("thesis"), wind=still)
    with pytest.raises(ValueError, match="callable"):
        VectorMultiSwarmEnv(config=callable_wind)
    with pytest.raises(ValueError, match="needs the shield"):
        VectorMultiSwarmEnv("thesis", shield=None, correction_penalty=1.0)
    venv = VectorMultiSwarmEnv("thesis", num_envs=2)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 8, 2)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 8, 2\)"):
        venv.step(np.zeros((2, 7, 2)))
    bad = np.zeros((2, 8, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="world 1, swarm0_3 must be finite"):
        venv.step(bad)
    with pytest.raises(ValueError, match="sequence of 2 ints"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown options"):
        venv.reset(options={"colour": 1})


def test_default_shield_is_shield_config_default_and_false_is_bare():
    assert VectorMultiSwarmEnv("thesis").shield == ShieldConfig()
    assert VectorMultiSwarmEnv("thesis", shield=False).shield is None
    assert VectorMultiSwarmEnv().config.name == "thesis"


def test_reset_positions_option():
    venv = VectorMultiSwarmEnv("thesis", num_envs=2, shield=None)
    env = msc.parallel_env("thesis")
    starts = np.stack([np.asarray(env.reset(seed=0)[1][a]["position"]) for a in env.possible_agents])
    positions = np.stack([starts, starts + 0.5])
    obs, infos = venv.reset(seed=0, options={"positions": positions})
    assert np.array_equal(infos["position"], positions)
    with pytest.raises(ValueError, match="outside the area"):
        venv.reset(options={"positions": np.stack([starts, starts - 10.0])})


# ---------------------------------------------------------------------- the SB3 view

sb3 = pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("world", ["thesis_montecarlo_wind", "three_swarms_normalized", "three_swarms", "thesis_wind_gnss"])
def test_sb3_view_is_make_vec_env_bit_for_bit_across_truncations(world):
    from swarm_cov_env.sb3 import make_vec_env
    from swarm_cov_env.vector_sb3 import make_vector_vec_env

    if world == "three_swarms_normalized":  # unequal u_max share one Box(-1, 1) when normalised
        world = three_swarm_config(normalized_actions=True)
    elif world == "three_swarms":  # both adapters normalise the actions by default
        world = three_swarm_config()
    kwargs = dict(n_envs=3, shield=True, seed=11, max_cycles=5, monitor=False, correction_penalty=0.5)
    reference = make_vec_env(world, **kwargs)
    batched = make_vector_vec_env(world, **kwargs)
    n = batched.n_agents
    assert batched.num_envs == reference.num_envs == 3 * n
    assert batched.observation_space == reference.observation_space
    assert batched.action_space == reference.action_space
    assert np.array_equal(batched.reset(), reference.reset())
    for a, b in zip(batched.reset_infos, reference.reset_infos):
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    rng = np.random.default_rng(0)
    finished = 0
    for t in range(12):
        actions = rng.uniform(-1.2, 1.2, (3 * n, 2)).astype(np.float32)
        obs, rewards, dones, infos = batched.step(actions)
        ref_obs, ref_rewards, ref_dones, ref_infos = reference.step(actions)
        assert obs.dtype == ref_obs.dtype and np.array_equal(obs, ref_obs)
        assert rewards.dtype == np.float32 and np.array_equal(rewards, ref_rewards)
        assert np.array_equal(dones, ref_dones)
        finished += int(dones.sum())
        for a, b in zip(infos, ref_infos):
            assert a.keys() == b.keys()
            for key in a:
                if isinstance(b[key], np.ndarray):
                    assert np.array_equal(a[key], b[key]), key
                else:
                    assert a[key] == b[key] and type(a[key]) is type(b[key]), key
    assert finished == 2 * 3 * n  # truncations at steps 5 and 10


def test_sb3_view_passes_the_vec_env_checks_and_ppo_learns_as_on_single_envs():
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv
    from swarm_cov_env.sb3 import make_vec_env
    from swarm_cov_env.vector_sb3 import VectorSwarmVecEnv, make_vector_vec_env

    torch.set_num_threads(1)
    venv = make_vector_vec_env("thesis", n_envs=2, seed=0, max_cycles=16)
    assert isinstance(venv, VecEnv) and venv.num_envs == 16
    obs = venv.reset()
    assert obs.shape == (16, *venv.observation_space.shape) and obs.dtype == venv.observation_space.dtype
    assert all(venv.observation_space.contains(o) for o in obs)
    obs, rewards, dones, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(16)]))
    assert rewards.shape == (16,) and dones.shape == (16,) and len(infos) == 16
    assert venv.get_attr("n_agents") == [8] * 16 and venv.env_is_wrapped(VectorSwarmVecEnv) == [False] * 16
    with pytest.raises(ValueError, match=r"shape \(16, 2\)"):
        venv.step(np.zeros((8, 2), np.float32))

    def learn(make):
        model = PPO("MlpPolicy", make("thesis", n_envs=2, seed=123, max_cycles=16), n_steps=16, batch_size=64,
                    n_epochs=2, policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
        before = np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
        model.learn(2048)
        after = np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
        return model, before, after

    model, before, after = learn(make_vector_vec_env)
    assert model.num_timesteps >= 2048 and not np.allclose(before, after)
    _, _, reference = learn(make_vec_env)
    assert np.array_equal(after, reference)  # the same experience, so the same network


def test_state_views_are_the_single_envs_arrays_and_read_only():
    config = short("thesis_montecarlo_wind", 10)
    venv = VectorMultiSwarmEnv(config=config, num_envs=2)
    env = OrcaShield(msc.parallel_env(config=config))
    venv.reset(seed=3)
    env.reset(seed=4)
    actions = np.full((2, 8, 2), 0.5, np.float32)
    venv.step(actions)
    env.step({a: actions[1, i] for i, a in enumerate(env.possible_agents)})
    world = env.unwrapped.world
    for name in ("positions", "velocities", "commands", "cell_centroids", "cell_masses", "wind_estimates",
                 "coverage_costs"):
        view = getattr(venv, name)
        assert np.array_equal(view[1], getattr(world, name)), name
        with pytest.raises(ValueError):
            view[...] = 0


def test_generators_copies_and_pickles_continue_the_episode():
    import copy
    import pickle

    config = short("thesis_montecarlo_wind", 6)
    venv = VectorMultiSwarmEnv(config=config, num_envs=2)
    env = OrcaShield(msc.parallel_env(config=config))
    venv.reset(seed=5)
    env.reset(seed=6)
    rng = np.random.default_rng(2)
    for _ in range(3):
        actions = rng.uniform(-1, 1, (2, 8, 2)).astype(np.float32)
        venv.step(actions)
        env.step({a: actions[1, i] for i, a in enumerate(env.possible_agents)})
    assert venv.np_random[1].bit_generator.state == env.unwrapped.np_random.bit_generator.state
    twins = [copy.deepcopy(venv), pickle.loads(pickle.dumps(venv))]
    for _ in range(6):  # across the auto-reset at step 6
        actions = rng.uniform(-1, 1, (2, 8, 2)).astype(np.float32)
        out = venv.step(actions)
        for twin in twins:
            again = twin.step(actions)
            assert np.array_equal(out[0], again[0]) and np.array_equal(out[1], again[1])


@pytest.mark.parametrize("shielded", [False, True], ids=["bare", "shielded"])
def test_one_agent_and_seventy_agents(shielded):
    """A lone agent (no neighbours, no pairs) and 70 agents (the grid searches of the contact
    check and the shield's exact culling, above 32 and 64 agents)."""
    shield = ShieldConfig() if shielded else None
    square = ((0.0, 0.0), (12.0, 0.0), (12.0, 12.0), (0.0, 12.0))
    one = EnvConfig(area=square, swarms=(SwarmConfig(1, radius=0.3),), wind=WindConfig(field="thesis"), max_cycles=4)
    run_beside(one, shield, num_envs=2, steps=9)
    crowd = EnvConfig(area=square, swarms=(SwarmConfig(40, radius=0.15), SwarmConfig(30, radius=0.1)),
                      wind=WindConfig(field="thesis", error="boundary"), max_cycles=4)
    counts = run_beside(crowd, shield, num_envs=2, steps=9, policy="jam")
    assert counts["intervened"] > 0 if shielded else counts["clipped"] > 0


def test_sb3_view_without_agent_infos_keeps_what_sb3_reads():
    from swarm_cov_env.vector_sb3 import make_vector_vec_env

    full = make_vector_vec_env("thesis_montecarlo", n_envs=2, seed=1, max_cycles=3)
    lean = make_vector_vec_env("thesis_montecarlo", n_envs=2, seed=1, max_cycles=3, agent_infos=False)
    assert np.array_equal(full.reset(), lean.reset()) and lean.reset_infos == [{}] * 16
    zeros = np.zeros((16, 2), np.float32)
    for t in range(3):
        a, b = full.step(zeros), lean.step(zeros)
        assert all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3]))
    assert all(info.keys() == {"TimeLimit.truncated", "terminal_observation", "episode_metrics",
                               "episode_shield_metrics", "episode"} for info in b[3])
    assert all(np.array_equal(x["terminal_observation"], y["terminal_observation"]) for x, y in zip(a[3], b[3]))
    returns = [(info["episode"]["r"], info["episode"]["l"]) for info in a[3]]
    assert returns == [(info["episode"]["r"], info["episode"]["l"]) for info in b[3]]
