"""OrcaShield through the env: adversarial Monte Carlo, walls, reports, modes, bad input."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import CostConfig, EnvConfig, RewardConfig, ShieldConfig, SwarmConfig, WindConfig
from swarm_cov_env.experiments import run_episode
from swarm_cov_env.geometry import points_in_convex_polygon
from swarm_cov_env.policies import LloydPolicy
from swarm_cov_env.wrappers import CorrectionPenalty, CoverageProgressReward, OrcaShield
from pettingzoo.utils.wrappers import BaseParallelWrapper


def random_convex_area(rng):
    while True:
        pts = rng.uniform(0, 10, size=(12, 2))
        hull = ConvexHull(pts)
        if hull.volume > 45:
            return tuple(map(tuple, pts[hull.vertices]))


def adversarial_world(rng, max_cycles=150):
    return EnvConfig(
        area=random_convex_area(rng),
        swarms=(
            SwarmConfig(2, radius=0.3, max_speed=1.0),
            SwarmConfig(3, radius=0.2, max_speed=1.0),
            SwarmConfig(5, radius=0.25, max_speed=1.0),
        ),
        wind=WindConfig(field="thesis", error="adversarial"),
        dt=0.01,
        max_cycles=max_cycles,
        name="adversarial",
    )


def toward_nearest_rival(env):
    """Full thrust at every agent's nearest agent of another swarm."""
    base = env.unwrapped

    def policy(observations):
        x, s = base.positions, base.swarm_ids
        out = {}
        for a in observations:
            i = base.possible_agents.index(a)
            d = np.linalg.norm(x - x[i], axis=1)
            d[s == s[i]] = np.inf
            j = int(np.argmin(d))
            g = (x[j] - x[i]) / max(d[j], 1e-12)
            out[a] = (0.999 * base.max_thrusts[i] * g).astype(np.float32)
        return out

    return policy


def uniform_random(env, seed):
    rng = np.random.default_rng(seed)
    return lambda obs: {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in obs}


def run(env, policy, seed):
    """Per step: which pairs touched (continuous check), and which agents had fallback/saturation."""
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    unguarded_collisions = collisions = agent_steps = fallback = boundary = 0
    outside = 0
    while env.agents:
        start = base.positions.copy()
        obs, _, _, _, infos = env.step(policy(obs))
        end = base.positions
        shield = [infos[a].get("shield") for a in base.possible_agents]
        void = np.array([s is not None and (s["fallback"] or s["saturated"]) for s in shield])
        fallback += int(void.sum())
        agent_steps += base.n_agents
        boundary += sum(infos[a]["boundary_contact"] for a in base.possible_agents)
        outside += int((~points_in_convex_polygon(end, base.area, tol=1e-9)).sum())
        # Continuous pair check from the recorded segments, independent of the env's metric.
        for a in range(base.n_agents):
            for b in range(a + 1, base.n_agents):
                d0, d1 = start[b] - start[a], end[b] - end[a]
                e = d1 - d0
                s = 0.0 if e @ e == 0 else float(np.clip(-(d0 @ e) / (e @ e), 0, 1))
                rsum = base.radii[a] + base.radii[b]
                if np.linalg.norm(d0 + s * e) <= rsum:
                    collisions += 1
                    # The theorems cover pairs that start the step apart (a pair still in
                    # contact from an earlier fallback step is separating, not colliding anew).
                    if np.linalg.norm(d0) > rsum and not (void[a] or void[b]):
                        unguarded_collisions += 1
    return dict(collisions=collisions, unguarded=unguarded_collisions, fallback_rate=fallback / agent_steps,
                boundary=boundary, outside=outside, metric_collisions=base.metrics["collisions"])


@pytest.mark.parametrize("area_seed", range(4))
@pytest.mark.parametrize("policy_kind", ["rival", "random"])
def test_adversarial_monte_carlo_has_no_guarded_collision(area_seed, policy_kind):
    rng = np.random.default_rng(100 + area_seed)
    cfg = adversarial_world(rng)
    env = OrcaShield(msc.parallel_env(config=cfg))
    policy = toward_nearest_rival(env) if policy_kind == "rival" else uniform_random(env, area_seed)
    report = run(env, policy, seed=area_seed)
    print(f"area {area_seed} {policy_kind}: fallback rate {report['fallback_rate']:.4f}, collisions {report['collisions']}")
    assert report["unguarded"] == 0
    assert report["boundary"] == 0 and report["outside"] == 0  # the shield keeps agents inside Q
    assert report["fallback_rate"] < 0.5


def test_same_monte_carlo_without_shield_collides():
    total = 0
    for area_seed in range(4):
        rng = np.random.default_rng(100 + area_seed)
        env = msc.parallel_env(config=adversarial_world(rng))
        report = run(env, toward_nearest_rival(env), seed=area_seed)
        assert report["metric_collisions"] <= report["collisions"]
        total += report["collisions"]
    assert total > 0


def test_lloyd_under_shield_thesis_wind_is_collision_free_and_reports():
    env = OrcaShield(msc.parallel_env("thesis_wind", max_cycles=300))
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=0)
    intervened = 0
    while env.agents:
        obs, rewards, _, _, infos = env.step(policy(obs))
        s = infos["swarm0_0"]["shield"]
        assert set(s) >= {"intervened", "correction", "fallback", "saturated", "n_neighbors", "guarantee_holds"}
        intervened += sum(infos[a]["shield"]["intervened"] for a in infos)
    assert env.unwrapped.metrics["collisions"] == 0
    assert env.unwrapped.metrics["min_separation"] > 0
    assert env.shield_metrics["steps"] == 300
    assert env.shield_metrics["interventions"] == intervened > 0


def test_shield_leaves_safe_proposals_exactly_unchanged():
    env = OrcaShield(msc.parallel_env("thesis"))
    env.reset(seed=0)
    actions = {a: np.array([0.01, 0.02], np.float32) for a in env.agents}  # far apart, slow
    x0 = env.unwrapped.positions.copy()
    _, _, _, _, infos = env.step(actions)
    assert not any(infos[a]["shield"]["intervened"] for a in infos)
    assert all(infos[a]["shield"]["correction"] == 0.0 for a in infos)
    u = np.array([0.01, 0.02], np.float32).astype(np.float64)  # the proposal, not a rounded copy
    np.testing.assert_array_equal(env.unwrapped.positions, x0 + 0.01 * u)


@pytest.mark.parametrize("deprecated", [False, True])
def test_correction_penalty_is_subtracted(deprecated):
    if deprecated:
        with pytest.warns(DeprecationWarning, match="CorrectionPenalty"):
            env = OrcaShield(msc.parallel_env("thesis"), correction_penalty=2.0)
    else:
        env = CorrectionPenalty(OrcaShield(msc.parallel_env("thesis")), 2.0)
    bare = msc.parallel_env("thesis")
    env.reset(seed=0)
    bare.reset(seed=0)
    actions = {a: np.array([1.0, 0.0], np.float32) for a in env.agents}
    actions["swarm0_0"] = np.array([0.0, -1.0], np.float32)  # toward the wall y = 0 at (2, 1): fine
    _, r, _, _, infos = env.step(actions)
    for a in env.possible_agents:
        c = infos[a]["shield"]["correction"]
        assert np.isfinite(c)
    # the same command on the bare env gives the base reward; the difference is lam * c^2
    u = {a: np.asarray(env.unwrapped.commands[i]) for i, a in enumerate(env.possible_agents)}
    _, r_bare, _, _, _ = bare.step(u)
    for a in env.possible_agents:
        assert r[a] == pytest.approx(r_bare[a] - 2.0 * infos[a]["shield"]["correction"] ** 2, rel=1e-9, abs=1e-12)


def test_bad_shield_arguments():
    env = msc.parallel_env("thesis")
    with pytest.raises(ValueError, match="others"):
        OrcaShield(env, others="telepathy")
    with pytest.raises(ValueError, match="time_horizon"):
        OrcaShield(env, time_horizon=-1)
    with pytest.raises(ValueError, match="correction_penalty"), pytest.warns(DeprecationWarning):
        OrcaShield(env, correction_penalty=-1)
    with pytest.raises(ValueError, match="penalty"):
        CorrectionPenalty(OrcaShield(env), -1.0)
    with pytest.raises(ValueError, match="wrap an OrcaShield"):
        CorrectionPenalty(env, 1.0)
    with pytest.warns(UserWarning, match="tau >= dt"):
        OrcaShield(env, time_horizon=0.001)
    with pytest.warns(DeprecationWarning, match="positional"):
        assert OrcaShield(env, 0.03).time_horizon == 0.03  # the old positional time_horizon
    with pytest.raises(ValueError, match="ShieldConfig"):
        OrcaShield(env, "thesis")
    with pytest.raises(ValueError, match="already shielded"):
        OrcaShield(OrcaShield(env))
    with pytest.raises(ValueError, match="already shielded"):
        OrcaShield(CoverageProgressReward(OrcaShield(env)))


def test_keyword_settings_override_the_config():
    env = msc.parallel_env("thesis")
    shield = OrcaShield(env, ShieldConfig(safety_buffer=0.05), time_horizon=0.03)
    assert shield.config == ShieldConfig(safety_buffer=0.05, time_horizon=0.03)
    assert shield.time_horizon == 0.03
    assert OrcaShield(env).config == ShieldConfig()
    assert OrcaShield(env).time_horizon == env.dt


@pytest.mark.parametrize("scenario", ["thesis", "thesis_wind"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_shield_rejects_bad_actions_without_stepping(scenario, bad):
    """A NaN or infinite action is named and changes nothing: not the world, not the env's
    generator (the one-call step checks the actions before it draws the wind error), so the
    next step is the step of a twin that never saw the bad one, bit for bit."""
    env, twin = OrcaShield(msc.parallel_env(scenario)), OrcaShield(msc.parallel_env(scenario))
    env.reset(seed=0)
    twin.reset(seed=0)
    actions = {a: np.full(2, 0.01, np.float32) for a in env.agents}
    bad_actions = dict(actions, swarm1_1=np.array([0.0, bad]))
    state = env.unwrapped.np_random.bit_generator.state
    with pytest.raises(ValueError, match="swarm1_1"):
        env.step(bad_actions)
    assert env.unwrapped.num_steps == 0 and env.shield_metrics["steps"] == 0
    assert env.unwrapped.np_random.bit_generator.state == state
    for step, twin_step in zip(env.step(actions), twin.step(actions)):
        for a in env.possible_agents:
            np.testing.assert_equal(step[a], twin_step[a])


def test_neighbor_limits_report_dropped_pairs():
    env = OrcaShield(msc.parallel_env("thesis_montecarlo"), time_horizon=2.0, max_neighbors=1)
    env.reset(seed=3)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    _, _, _, _, infos = env.step(actions)
    assert env.shield_metrics["dropped_pairs"] > 0
    assert not infos["swarm0_0"]["shield"]["guarantee_holds"]


def test_example_3_3_pairs_pressed_together_never_touch():
    """Example 3.3: agents of both swarms head for the same centroids and press on each other.

    Inside the radius margin the shield may let a pair close only a tiny share of its gap per
    step. Closing a fixed large share (halfway, say) compounds: the gap shrinks geometrically
    and, once rounding eats it, the pair touches (here at step ~900).
    """
    result = run_episode(scenarios.get("thesis"), shield=ShieldConfig.thesis(), seed=0)
    assert result.metrics["collisions"] == 0 and result.metrics["contact_steps"] == 0
    assert 0 < result.metrics["min_separation"] < 1e-7  # they did press together, within the margin


def test_example_3_3_under_the_default_shield_keeps_the_buffer():
    """The default shield plans with a buffer of 2 v_max dt: the pressed pairs stay that far apart."""
    result = run_episode(scenarios.get("thesis"), seed=0)
    buffer = ShieldConfig().buffer([1.0], 0.01)
    assert result.metrics["collisions"] == 0
    assert buffer <= result.metrics["min_separation"] < buffer * 1.01


def test_full_thrust_proposal_far_from_everyone_is_not_cut_by_the_actuator_polygon():
    """The actuator disc is an inscribed polygon only once the LP must move v."""
    env = OrcaShield(msc.parallel_env("thesis_wind"))
    env.reset(seed=0)
    directions = np.linspace(0, 2 * np.pi, 8, endpoint=False) + 0.1
    actions = {a: np.array([np.cos(t), np.sin(t)], np.float32) * 0.999 for a, t in zip(env.agents, directions)}
    # Against the wind (30 deg), so that |v_pref| = |u + v_hat| stays inside the speed disc.
    actions["swarm0_0"] = (-0.999 * np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)])).astype(np.float32)
    _, _, _, _, infos = env.step(actions)
    assert not infos["swarm0_0"]["shield"]["intervened"]
    assert np.linalg.norm(env.unwrapped.commands[0]) == pytest.approx(0.999, rel=1e-6)


@pytest.mark.parametrize("policy_kind", ["rival", "random"])
def test_safety_buffer_absorbs_fallback_violations(policy_kind):
    """Per-agent shield (no joint repair): with b = 2 v_max dt the adversarial runs that collide
    at b = 0 (in fallback steps) do not."""
    total_plain = total_buffered = 0
    for area_seed in range(4):
        for buffer in (0.0, 2 * 1.0 * 0.01):
            cfg = adversarial_world(np.random.default_rng(100 + area_seed), max_cycles=300)
            env = OrcaShield(msc.parallel_env(config=cfg), ShieldConfig.thesis(), safety_buffer=buffer)
            policy = toward_nearest_rival(env) if policy_kind == "rival" else uniform_random(env, area_seed)
            report = run(env, policy, seed=area_seed)
            assert report["unguarded"] == 0
            if buffer:
                total_buffered += report["collisions"]
            else:
                total_plain += report["collisions"]
    assert total_buffered == 0
    assert total_plain > 0 or policy_kind == "random"  # the attackers do collide without the buffer


@pytest.mark.parametrize("policy_kind", ["rival", "random"])
def test_default_shield_repairs_every_adversarial_jam(policy_kind):
    """OrcaShield(env) as it comes: no collision and no void step in the same adversarial runs."""
    for area_seed in range(4):
        cfg = adversarial_world(np.random.default_rng(100 + area_seed), max_cycles=300)
        env = OrcaShield(msc.parallel_env(config=cfg))
        policy = toward_nearest_rival(env) if policy_kind == "rival" else uniform_random(env, area_seed)
        report = run(env, policy, seed=area_seed)
        assert report["collisions"] == 0
        assert env.shield_metrics["guarantee_violated_steps"] == 0
        assert env.shield_metrics["fallback_steps"] == 0


def test_safety_buffer_keeps_lloyd_agents_that_far_apart():
    env = OrcaShield(msc.parallel_env("thesis", max_cycles=800), safety_buffer=0.05)
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step(policy(obs))
    assert env.shield_metrics["guarantee_violated_steps"] == 0
    assert env.unwrapped.metrics["min_separation"] > 0.05  # pairs planned with R + b never come within b
    with pytest.raises(ValueError, match="safety_buffer"):
        OrcaShield(msc.parallel_env("thesis"), safety_buffer=-0.1)


def test_coverage_progress_reward_telescopes_to_the_cost_decrease():
    from swarm_cov_env.wrappers import CoverageProgressReward

    energy = dataclasses.replace(scenarios.get("thesis"), reward=RewardConfig(kind="energy"), max_cycles=50)
    env = OrcaShield(CoverageProgressReward(msc.parallel_env(config=energy)))
    default = OrcaShield(msc.parallel_env("thesis", max_cycles=50))  # the same reward, built in
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=0)
    default.reset(seed=0)
    h0 = env.unwrapped.coverage_costs.copy()
    total = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        actions = policy(obs)
        obs, rewards, *_ = env.step(actions)
        _, built_in, *_ = default.step(actions)
        assert rewards == built_in
        for a, r in rewards.items():
            total[a] += r
    drop = h0 - env.unwrapped.coverage_costs
    scale = 10 / env.unwrapped.world.area_spread()  # the energy config's scale None resolves as for progress
    for i, a in enumerate(env.possible_agents):
        assert total[a] == pytest.approx(scale * drop[env.unwrapped.swarm_ids[i]], rel=1e-9)
    assert drop.min() > 0


def random_world(k):
    """A held-out world: random convex area, 2-4 swarms of 1-6 agents, random radii and speeds."""
    rng = np.random.default_rng(1000 + k)
    sizes = rng.integers(1, 7, size=rng.integers(2, 5))
    swarms = tuple(
        SwarmConfig(int(m), radius=float(rng.uniform(0.1, 0.35)), max_speed=float(rng.uniform(0.5, 2.0)))
        for m in sizes
    )
    wind = WindConfig(field="thesis", error=("uniform", "boundary", "adversarial")[k % 3])
    return EnvConfig(area=random_convex_area(rng), swarms=swarms, wind=wind, max_cycles=400, name=f"heldout{k}")


def test_lloyd_in_held_out_worlds_collides_only_where_the_guarantee_was_void():
    plain = buffered = 0
    for k in range(8):
        for buffer in (0.0, 0.04):  # 2 v_max dt for the fastest agents (v_max <= 2)
            env = OrcaShield(msc.parallel_env(config=random_world(k)), safety_buffer=buffer)
            report = run(env, LloydPolicy(env), seed=k)
            assert report["unguarded"] == 0
            if buffer:
                buffered += report["collisions"]
            else:
                plain += report["collisions"]
    assert buffered == 0
    print(f"held-out Lloyd collisions: {plain} without buffer, {buffered} with")


def test_proposal_beyond_the_actuator_disc_is_reported_under_the_shield():
    env = OrcaShield(msc.parallel_env("thesis"))
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    actions["swarm1_2"] = np.array([1.0, 1.0], np.float32)  # in the Box, outside ||u|| <= 1
    _, _, _, _, infos = env.step(actions)
    assert infos["swarm1_2"]["shield"]["proposal_clipped"] and not infos["swarm0_0"]["shield"]["proposal_clipped"]
    assert env.shield_metrics["clipped_proposals"] == 1
    assert np.linalg.norm(env.unwrapped.commands[6]) <= 1.0
    # One writer per key: the env reports what it received, a command inside the disc.
    assert not any(infos[a]["action_clipped"] for a in infos)


def test_render_accepts_the_arguments_rl_libraries_pass():
    env = OrcaShield(CoverageProgressReward(msc.parallel_env("thesis", render_mode="rgb_array")))
    env.reset(seed=0)
    frame = env.render("rgb_array")  # RLlib calls render with an argument
    assert frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_model_mode_never_repairs_jointly():
    from swarm_cov_env.orca import safe_velocities

    env = OrcaShield(msc.parallel_env("thesis"), others="model")
    assert not env.config.repairs_jointly
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="proposed"):
        safe_velocities(x, [0.2, 0.2], np.zeros((2, 2)), [1.0, 1.0], time_horizon=0.01, time_step=0.01,
                        others_pref_velocities=np.zeros((2, 2)), joint_repair=True)


def test_shield_hands_the_env_the_same_commands_with_or_without_a_wrapper_between():
    """Directly around the env the shield passes stacked rows to step_commands; with a wrapper
    in between it passes the action dict. Both give the same episode, bit for bit, and the
    wrapper in between sees the shielded actions."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class Recorder(BaseParallelWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.seen = []

        def step(self, actions):
            self.seen.append(dict(actions))
            return self.env.step(actions)

    direct = OrcaShield(msc.parallel_env(scenario="thesis_wind"))
    recorder = Recorder(msc.parallel_env(scenario="thesis_wind"))
    between = OrcaShield(recorder)
    rng = np.random.default_rng(3)
    out_direct, out_between = direct.reset(seed=5), between.reset(seed=5)
    agents = direct.possible_agents
    for _ in range(60):
        actions = dict(zip(agents, rng.uniform(-1.5, 1.5, (len(agents), 2)).astype(np.float32)))
        out_direct, out_between = direct.step(actions), between.step(actions)
        for part_direct, part_between in zip(out_direct, out_between):
            for a in agents:
                d, b = part_direct[a], part_between[a]
                if isinstance(d, dict):
                    assert d.keys() == b.keys()
                    for key in d:
                        np.testing.assert_array_equal(d[key], b[key])
                else:
                    np.testing.assert_array_equal(d, b)
        np.testing.assert_array_equal(direct.unwrapped.positions, between.unwrapped.positions)
        np.testing.assert_array_equal(direct.unwrapped.world.commands, between.unwrapped.world.commands)
        assert list(recorder.seen[-1]) == agents
    assert direct.shield_metrics == between.shield_metrics
    assert direct.shield_metrics["interventions"] > 0  # the shield did change actions


def _assert_steps_equal(one, other):
    for part_one, part_other in zip(one, other):
        assert part_one.keys() == part_other.keys()
        for a in part_one:
            x, y = part_one[a], part_other[a]
            if isinstance(x, dict):
                assert x.keys() == y.keys()
                for key in x:
                    if isinstance(x[key], dict):
                        assert x[key] == y[key], key
                    else:
                        np.testing.assert_array_equal(x[key], y[key], err_msg=key)
            else:
                np.testing.assert_array_equal(x, y)


class _PassThrough(BaseParallelWrapper):
    """A wrapper between the shield and the env: the shield then steps it with an action dict."""

    def step(self, actions):
        return self.env.step(actions)


def _config_with(scenario, options):
    options = dict(options)
    config = scenarios.get(scenario)
    if options.pop("normalized", False):
        config = dataclasses.replace(config, normalized_actions=True)
    if options.pop("density", False):
        from swarm_cov_env.geometry import GaussianMixtureDensity

        density = GaussianMixtureDensity(means=[[2.0, 2.0], [5.0, 5.0]],
                                         covariances=[np.eye(2) * 0.5, np.eye(2) * 1.5], weights=[1.0, 3.0])
        config = dataclasses.replace(config, density=density)
    if "wind" in options:
        config = dataclasses.replace(config, wind=dataclasses.replace(config.wind, **options.pop("wind")))
    if "reward" in options:
        config = dataclasses.replace(config, reward=options.pop("reward"))
    if "cost" in options:
        config = dataclasses.replace(config, cost=options.pop("cost"))
    return config, options


@pytest.mark.parametrize(
    "scenario, shield, options",
    [
        ("thesis_wind", ShieldConfig(), {}),  # random actions jam here: the joint repair runs
        ("thesis_wind", ShieldConfig.thesis(), {}),
        ("thesis_wind_gnss", ShieldConfig(), {}),  # position errors
        ("thesis_wind_gnss", ShieldConfig(), {"account_position_error": False}),
        ("thesis_wind", ShieldConfig(safety_buffer=0.0), {"normalized": True}),
        ("thesis", ShieldConfig(), {}),  # calm: no ellipses
        # Every part of the step's constants in use: a Gaussian density, a uniform field with
        # boundary errors, adversarial errors.
        ("thesis_wind", ShieldConfig(), {"density": True, "wind": {"field": "uniform", "velocity": (0.3, -0.2),
                                                                    "error": "boundary"}}),
        ("thesis_wind", ShieldConfig(), {"wind": {"error": "adversarial"}}),
        # The rewards of the step, every kind, with a collision penalty.
        ("thesis_wind", ShieldConfig(), {"reward": RewardConfig(kind="energy", collision_penalty=3.0, scale=0.5)}),
        ("thesis", ShieldConfig.thesis(), {"reward": RewardConfig(kind="swarm_cost", collision_penalty=2.0)}),
        # Every kind of safety cost, and a true wind error past the modelled ellipse.
        ("thesis_wind", ShieldConfig.thesis(), {"cost": CostConfig(kind="near_miss", margin=0.4)}),
        ("thesis_wind", ShieldConfig(), {"cost": CostConfig(kind="intervention")}),
        ("thesis_wind", ShieldConfig(), {"cost": CostConfig(kind="intervention", squared=True),
                                         "wind": {"error_scale": 2.0}}),
        ("thesis_wind", ShieldConfig(), {"wind": {"error": "adversarial", "error_scale": 1.5}}),
        # "model" mode and the RVO2-style neighbour limits run in the same compiled step.
        ("thesis_wind", ShieldConfig(others="model"), {}),
        ("thesis_montecarlo", ShieldConfig(time_horizon=0.5, neighbor_dist=1.5, max_neighbors=1), {}),
        # More dropped pairs in one step than the batch's first buffer holds (4 n rows): the
        # world stops after its shield pass and runs again into a larger buffer.
        ("thesis_montecarlo", ShieldConfig(time_horizon=5.0, neighbor_dist=20.0, max_neighbors=1), {}),
    ],
)
def test_shield_step_is_the_reference_shield_bit_for_bit(scenario, shield, options):
    """OrcaShield's step, directly over the env (one compiled call) and through a wrapper in
    between (the shield's stages, then the env's step), against the reference: the numpy world
    and the public safe_velocities (tests/reference.py). Every output, report, last_result and
    counter, over 250 steps of large random actions."""
    from reference import ReferenceEnv, ReferenceShield

    jams = scenario == "thesis_wind" and not options and shield.others == "proposed"
    config, options = _config_with(scenario, options)
    direct = OrcaShield(msc.parallel_env(config=config), shield, **options)
    between = OrcaShield(_PassThrough(msc.parallel_env(config=config)), shield, **options)
    reference = ReferenceShield(ReferenceEnv(config), shield, **options)
    expected = reference.reset(seed=11)
    _assert_steps_equal(direct.reset(seed=11), expected)
    _assert_steps_equal(between.reset(seed=11), expected)
    rng = np.random.default_rng(12)
    agents = direct.possible_agents
    high = direct.action_space(agents[0]).high
    repaired = dropped = most_dropped = 0
    for _ in range(250):
        actions = dict(zip(agents, (rng.uniform(-1.2, 1.2, (len(agents), 2)) * high).astype(np.float32)))
        expected = reference.step(actions)
        for env in (direct, between):
            _assert_steps_equal(env.step(actions), expected)
            for x, y in zip(env.last_result, reference.last_result):
                np.testing.assert_array_equal(x, y)
        repaired += int(direct.last_result.repaired.sum())
        dropped += len(direct.last_result.dropped_pairs)
        most_dropped = max(most_dropped, len(direct.last_result.dropped_pairs))
    assert direct.shield_metrics == between.shield_metrics == reference.shield_metrics
    assert direct.unwrapped.metrics == between.unwrapped.metrics == reference.env.world.metrics
    if shield.repairs_jointly and jams:
        assert repaired > 0  # the repair branch ran
    if shield.max_neighbors is not None:
        assert dropped > 0  # the limits dropped pairs, and the report named them
    if shield.time_horizon == 5.0:
        assert most_dropped > 4 * len(agents)  # more than the first buffer held


def test_a_cluster_too_large_for_the_compiled_repair_is_repaired_in_python(monkeypatch):
    """40 agents driven into the middle of a 4 x 4 square jam into one cluster of more than
    COMPILED_MAX_VARIABLES / 2 agents: the compiled step defers it at its shield seam, the
    shield repairs it in Python (Clarabel), the world resumes, and every step is still the
    reference shield's bit for bit."""
    from reference import ReferenceEnv, ReferenceShield

    from swarm_cov_env.shield import ShieldPlan

    swarms = tuple(SwarmConfig(n_agents=20, radius=0.15, max_speed=1.0, max_thrust=1.0, name=f"S{j}") for j in range(2))
    config = dataclasses.replace(scenarios.get("thesis_wind"), swarms=swarms, area=((0, 0), (4, 0), (4, 4), (0, 4)))
    shielded = OrcaShield(msc.parallel_env(config=config))
    reference = ReferenceShield(ReferenceEnv(config), ShieldConfig())
    deferred = []
    repair = ShieldPlan.repair
    monkeypatch.setattr(ShieldPlan, "repair", lambda self, *a: deferred.append(1) or repair(self, *a))
    _assert_steps_equal(shielded.reset(seed=3), reference.reset(seed=3))
    agents = shielded.possible_agents
    for _ in range(95):
        d = np.array([2.0, 2.0]) - shielded.unwrapped.positions
        u = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        actions = dict(zip(agents, u.astype(np.float32)))
        _assert_steps_equal(shielded.step(actions), reference.step(actions))
        for x, y in zip(shielded.last_result, reference.last_result):
            np.testing.assert_array_equal(x, y)
    assert shielded.shield_metrics == reference.shield_metrics
    assert len(deferred) >= 5 and shielded.shield_metrics["repaired_steps"] > 0


@pytest.mark.parametrize("make_rng", [
    lambda: np.random.Generator(np.random.MT19937(5)),
    lambda: np.random.Generator(np.random.Philox(5)),
    lambda: np.random.Generator(np.random.SFC64(5)),
])
def test_the_step_draws_what_the_env_generator_would_draw_whatever_its_bit_generator(make_rng):
    """The compiled step draws the wind error's uniforms through the generator's bit generator
    (its ctypes next_double): with any numpy bit generator the episode and the generator's
    state are those of the reference drawing with ``Generator.random``."""
    from reference import ReferenceEnv, ReferenceShield

    shielded = OrcaShield(msc.parallel_env("thesis_wind"))
    reference = ReferenceShield(ReferenceEnv(scenarios.get("thesis_wind")), ShieldConfig())
    _assert_steps_equal(shielded.reset(seed=4), reference.reset(seed=4))
    shielded.unwrapped.np_random, reference.env.np_random = make_rng(), make_rng()
    rng = np.random.default_rng(9)
    agents = shielded.possible_agents
    high = shielded.action_space(agents[0]).high
    for _ in range(60):
        actions = dict(zip(agents, (rng.uniform(-1, 1, (len(agents), 2)) * high).astype(np.float32)))
        _assert_steps_equal(shielded.step(actions), reference.step(actions))
    np.testing.assert_equal(shielded.unwrapped.np_random.bit_generator.state, reference.env.np_random.bit_generator.state)
    assert shielded.unwrapped.num_steps == 60


def test_a_legacy_random_state_is_refused_with_a_clear_error():
    env = OrcaShield(msc.parallel_env("thesis_wind"))
    env.reset(seed=0)
    env.unwrapped.np_random = np.random.RandomState(5)
    with pytest.raises(ValueError, match="np_random must be a numpy.random.Generator, got RandomState"):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})


def test_a_bad_action_after_the_episode_is_named_in_every_shield_path():
    """After truncation a NaN action is the ValueError naming the agent, directly over the env
    and through a wrapper in between; a good one is the RuntimeError of a finished episode."""
    config = dataclasses.replace(scenarios.get("thesis_wind"), max_cycles=2)
    for env in (OrcaShield(msc.parallel_env(config=config)), OrcaShield(_PassThrough(msc.parallel_env(config=config)))):
        env.reset(seed=0)
        good = {a: np.zeros(2, np.float32) for a in env.possible_agents}
        env.step(good)
        env.step(good)
        assert not env.agents
        with pytest.raises(ValueError, match="swarm1_2"):
            env.step(dict(good, swarm1_2=np.array([np.nan, 0.0])))
        with pytest.raises(RuntimeError, match="finished episode"):
            env.step(good)


def test_the_step_follows_a_reward_scale_set_by_hand():
    """The compiled step computes the rewards from the world's constants; setting the env's
    resolved ``reward_scale`` or ``reward_collision_penalty`` mid-episode takes effect at once,
    as in the reference."""
    from reference import ReferenceEnv, ReferenceShield

    shielded = OrcaShield(msc.parallel_env("thesis_wind"))
    reference = ReferenceShield(ReferenceEnv(scenarios.get("thesis_wind")), ShieldConfig())
    _assert_steps_equal(shielded.reset(seed=2), reference.reset(seed=2))
    actions = {a: np.full(2, 0.05, np.float32) for a in shielded.possible_agents}
    _assert_steps_equal(shielded.step(actions), reference.step(actions))
    for env in (shielded.unwrapped, reference.env):
        env.reward_scale *= 3.0
        env.reward_collision_penalty = 7.0
    _assert_steps_equal(shielded.step(actions), reference.step(actions))
    assert (shielded.unwrapped.reward_scale, shielded.unwrapped.reward_collision_penalty) == \
        (reference.env.reward_scale, 7.0)


def test_last_result_of_the_one_call_step_is_built_once_and_kept_by_its_holders():
    """The one-call step keeps its outputs and builds ``last_result`` when it is read: the
    same object on every read of a step, unchanged by later steps for whoever holds it, and
    carried by pickle and deepcopy before it was ever read."""
    import copy
    import pickle

    env = OrcaShield(msc.parallel_env("thesis_wind"))
    env.reset(seed=4)
    assert env.last_result is None
    rng = np.random.default_rng(1)
    actions = lambda: {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}  # noqa: E731
    env.step(actions())
    first = env.last_result
    assert env.last_result is first
    kept = [np.array(x, copy=True) for x in first]
    env.step(actions())
    assert env.last_result is not first
    for x, y in zip(first, kept):
        np.testing.assert_array_equal(x, y)
    twins = (pickle.loads(pickle.dumps(env)), copy.deepcopy(env))  # before this step's result is read
    for twin in twins:
        for x, y in zip(twin.last_result, env.last_result):
            assert np.asarray(x).dtype == np.asarray(y).dtype
            np.testing.assert_array_equal(x, y)
    env.reset(seed=4)
    assert env.last_result is None
