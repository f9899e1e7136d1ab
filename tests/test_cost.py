"""The per-step safety cost (CostConfig) and the misspecified wind error (WindConfig.error_scale),
checked against what the positions and the shield's report say, independently of the step."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import CostConfig, ShieldConfig
from swarm_cov_env.policies import LloydPolicy
from swarm_cov_env.vector import VectorMultiSwarmEnv
from swarm_cov_env.wrappers import FlatInfos, OrcaShield, SafetyCost


def _smallest_clearances(start: np.ndarray, end: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(n,) each agent's smallest ``||x_A(s) - x_B(s)|| - r_A - r_B`` over the straight motion
    from ``start`` to ``end``, s in [0, 1], in closed form (the minimum of a quadratic in s)."""
    n = start.shape[0]
    out = np.full(n, np.inf)
    for a in range(n):
        for b in range(n):
            if a == b:
                continue
            d0 = start[a] - start[b]
            dd = (end[a] - end[b]) - d0
            denom = float(dd @ dd)
            s = 0.0 if denom == 0.0 else min(1.0, max(0.0, -float(d0 @ dd) / denom))
            out[a] = min(out[a], float(np.linalg.norm(d0 + s * dd)) - radii[a] - radii[b])
    return out


def _lloyd_episode(env, steps, seed=0):
    """(positions before, infos) of every step of LloydPolicy's episode."""
    policy = LloydPolicy(env)
    obs, infos = env.reset(seed=seed)
    for info in infos.values():
        assert info["cost"] == 0.0  # the cost at a reset
    agents = env.possible_agents
    before = np.array([infos[a]["position"] for a in agents])
    for _ in range(steps):
        obs, _, _, _, infos = env.step(policy(obs))
        yield before, infos
        before = np.array([infos[a]["position"] for a in agents])


@pytest.mark.parametrize("kind, margin", [("contact", None), ("near_miss", 0.4)])
def test_contact_and_near_miss_costs_are_what_the_positions_say(kind, margin):
    """Example 3.1 without the shield (its swarms collide): the cost is 1.0 exactly in the
    steps where the agent's straight motion brings it within ``margin`` of another agent (at
    contact for ``"contact"``), by brute force over every pair."""
    config = dataclasses.replace(scenarios.get("thesis"), cost=CostConfig(kind=kind, margin=margin))
    env = msc.parallel_env(config=config)
    agents = env.possible_agents
    radii = env.unwrapped.world.radii
    threshold = 0.0 if kind == "contact" else margin
    charged = 0
    for before, infos in _lloyd_episode(env, 400):
        after = np.array([infos[a]["position"] for a in agents])
        clearance = _smallest_clearances(before, after, radii)
        for i, a in enumerate(agents):
            expected = clearance[i] <= 0.0 if kind == "contact" else clearance[i] < threshold
            # Only a tie within rounding of the threshold may differ from the closed form.
            if abs(clearance[i] - threshold) > 1e-9:
                assert infos[a]["cost"] == (1.0 if expected else 0.0), (a, clearance[i])
            assert isinstance(infos[a]["cost"], float)
        charged += sum(infos[a]["cost"] for a in agents)
    assert charged > 0  # the swarms met: the check saw costs, not only zeros


@pytest.mark.parametrize("squared", [False, True])
def test_intervention_cost_is_the_shields_correction(squared):
    """Under the shield the ``"intervention"`` cost is ``||u - u_prop||`` (or its square) from
    the report; the bare env has none; with a wrapper between shield and env the same."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class Between(BaseParallelWrapper):
        def step(self, actions):
            return self.env.step(actions)

    config = dataclasses.replace(scenarios.get("thesis_wind"), cost=CostConfig(kind="intervention", squared=squared))
    direct = OrcaShield(msc.parallel_env(config=config))
    between = OrcaShield(Between(msc.parallel_env(config=config)))
    bare = msc.parallel_env(config=config)
    for env in (direct, between, bare):
        env.reset(seed=3)
    rng = np.random.default_rng(0)
    high = direct.action_space(direct.possible_agents[0]).high
    intervened = 0
    for _ in range(200):
        actions = {a: (rng.uniform(-1.2, 1.2, 2) * high).astype(np.float32) for a in direct.agents}
        for env in (direct, between):
            infos = env.step(actions)[4]
            for info in infos.values():
                c = info["shield"]["correction"]
                assert info["cost"] == (c * c if squared else c)
                intervened += info["shield"]["intervened"]
        assert all(info["cost"] == 0.0 for info in bare.step(actions)[4].values())
    assert intervened > 0


def test_batched_cost_is_the_single_envs():
    """``infos["cost"]`` (B, n) of the batch is world b's single env, seed s + b, also across an
    autoreset."""
    config = dataclasses.replace(scenarios.get("thesis"), max_cycles=60, cost=CostConfig(kind="near_miss", margin=0.6))
    B = 3
    venv = VectorMultiSwarmEnv(config=config, num_envs=B, shield=None)
    singles = [msc.parallel_env(config=config) for _ in range(B)]
    _, infos = venv.reset(seed=20)
    assert infos["cost"].shape == (B, config.n_agents) and not infos["cost"].any()
    for b, env in enumerate(singles):
        env.reset(seed=20 + b)
    rng = np.random.default_rng(1)
    agents = singles[0].possible_agents
    high = singles[0].action_space(agents[0]).high
    charged = 0.0
    for _ in range(130):
        actions = (rng.uniform(-1, 1, (B, len(agents), 2)) * high).astype(np.float32)
        _, _, _, _, infos = venv.step(actions)
        for b, env in enumerate(singles):
            if not env.agents:
                _, single = env.reset()
            else:
                single = env.step(dict(zip(agents, actions[b])))[4]
            np.testing.assert_array_equal(infos["cost"][b], [single[a]["cost"] for a in agents])
        charged += float(infos["cost"].sum())
    assert charged > 0


def test_flat_infos_and_safety_cost_carry_the_cost():
    env = SafetyCost(FlatInfos(OrcaShield(msc.parallel_env(scenario="thesis"))))
    _, infos = env.reset(seed=0)
    keys = {a: set(info) for a, info in infos.items()}
    assert all("cost" in k for k in keys.values())
    policy = LloydPolicy(env)
    obs = env.reset(seed=0)[0]
    for _ in range(5):
        step = env.step(policy(obs))
        assert len(step) == 6
        obs, rewards, costs, terminations, truncations, infos = step
        assert costs.keys() == rewards.keys() == infos.keys()
        assert all(costs[a] == infos[a]["cost"] for a in costs)
        assert {a: set(info) for a, info in infos.items()} == keys  # one key set at reset and step


def test_cost_config_rejects_what_it_cannot_mean():
    with pytest.raises(ValueError, match="kind must be one of"):
        CostConfig(kind="collisions")
    with pytest.raises(ValueError, match="needs a margin"):
        CostConfig(kind="near_miss")
    with pytest.raises(ValueError, match="margin must be finite and > 0"):
        CostConfig(kind="near_miss", margin=-1.0)
    with pytest.raises(ValueError, match="takes no margin"):
        CostConfig(kind="contact", margin=0.1)
    with pytest.raises(ValueError, match="squares the shield's correction"):
        CostConfig(kind="contact", squared=True)
    with pytest.raises(ValueError, match="EnvConfig.cost must be a CostConfig"):
        dataclasses.replace(scenarios.get("thesis"), cost="contact")


# ------------------------------------------------------------------------------ misspecified wind


def _inside(errors: np.ndarray, S: np.ndarray, scale: float) -> np.ndarray:
    """Whether each xi lies in the ellipse {E u : ||u|| <= scale}, S = E E^T (xi^T S^-1 xi <= scale^2)."""
    values = np.array([float(x @ np.linalg.solve(s, x)) for x, s in zip(errors, S)])
    return values <= scale * scale * (1 + 1e-9)


@pytest.mark.parametrize("mode", ["uniform", "boundary", "adversarial"])
def test_misspecified_errors_lie_in_the_scaled_ellipse_and_leave_the_modelled_one(mode):
    """``WindConfig(error_scale=k)``: every true error lies in the ellipse scaled by k, the
    agents and the shield keep the modelled ellipse, and with k = 2 errors leave it."""
    base = scenarios.get("thesis_wind")
    config = dataclasses.replace(base, wind=dataclasses.replace(base.wind, error=mode, error_scale=2.0))
    env = OrcaShield(msc.parallel_env(config=config))
    world = env.unwrapped.world
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=4)
    outside = 0
    for _ in range(100):
        S, xi = world.uncertainty.copy(), world.measurement_errors.copy()
        assert _inside(xi, S, 2.0).all()
        inside = _inside(xi, S, 1.0)
        outside += int((~inside).sum())
        obs, _, _, _, infos = env.step(policy(obs))
        # The premise of the step: every error the shield planned with in its modelled ellipse.
        assert all(info["shield"]["guarantee_holds"] == bool(inside.all()) for info in infos.values())
    assert outside > 0
    if mode != "uniform":  # on the scaled ellipse's edge: outside the model in every step
        assert env.shield_metrics["guarantee_violated_steps"] == 100
    # The modelled ellipse is the thesis's: the same as with k = 1 at the same readings.
    from swarm_cov_env.wind import uncertainty_ellipses

    w = config.wind
    np.testing.assert_array_equal(world.uncertainty,
                                  uncertainty_ellipses(world.wind_at_estimates, w.along, w.across, w.uncertainty_floor))


def test_observations_keep_the_wind_estimates_past_the_model():
    """The observation bounds grow with k, so a wind estimate with an error k times the model's
    is observed as it is (never clipped to the modelled bound)."""
    base = scenarios.get("thesis_wind")
    config = dataclasses.replace(base, wind=dataclasses.replace(base.wind, error="boundary", error_scale=3.0,
                                                                 along=0.5, across=0.5))
    env = msc.parallel_env(config=config)
    wind = dict(env.unwrapped.world.setup.observation_layout)["wind_estimate"]
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=1)
    space = env.observation_space(env.possible_agents[0])
    for _ in range(30):
        obs, _, _, _, _ = env.step(policy(obs))
        estimates = env.unwrapped.world.wind_estimates
        for i, a in enumerate(env.possible_agents):
            assert space.contains(obs[a])
            np.testing.assert_allclose(obs[a][wind], estimates[i], rtol=1e-6)  # float32 of the estimate


def test_error_scale_one_is_the_model_and_below_one_keeps_the_guarantee():
    base = scenarios.get("thesis_wind")
    for k in (1.0, 0.5):
        config = dataclasses.replace(base, wind=dataclasses.replace(base.wind, error_scale=k))
        env = OrcaShield(msc.parallel_env(config=config), ShieldConfig())
        policy = LloydPolicy(env)
        obs, _ = env.reset(seed=2)
        world = env.unwrapped.world
        for _ in range(50):
            assert _inside(world.measurement_errors, world.uncertainty, k).all()
            obs, _, _, _, infos = env.step(policy(obs))
            assert all(info["shield"]["guarantee_holds"] for info in infos.values())
    with pytest.raises(ValueError, match="error_scale must be finite and >= 0"):
        dataclasses.replace(base.wind, error_scale=-1.0)


def test_in_calm_air_the_error_scale_changes_nothing():
    """Every ellipse is the point 0 without wind: the error is 0 whatever k, the premise holds,
    and the episode is the k = 1 episode bit for bit."""
    base = scenarios.get("thesis")
    episodes = []
    for k in (1.0, 3.0):
        config = dataclasses.replace(base, wind=dataclasses.replace(base.wind, error_scale=k))
        env = OrcaShield(msc.parallel_env(config=config))
        policy = LloydPolicy(env)
        obs, _ = env.reset(seed=0)
        rows = []
        for _ in range(60):
            obs, rewards, _, _, infos = env.step(policy(obs))
            assert all(info["shield"]["guarantee_holds"] for info in infos.values())
            rows.append(np.stack([obs[a] for a in env.possible_agents]))
        episodes.append(np.stack(rows))
    np.testing.assert_array_equal(episodes[0], episodes[1])


def test_errors_in_ellipses_against_the_inverse():
    """The compiled premise check against z^T S^-1 z <= 1 on random ellipses and points."""
    from swarm_cov_env.kernels.step import errors_in_ellipses

    rng = np.random.default_rng(3)
    for _ in range(300):
        a = rng.uniform(0.01, 2.0, 2)
        theta = rng.uniform(0, np.pi)
        R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        S = R @ np.diag(a ** 2) @ R.T
        z = rng.normal(size=2) * a.max()
        expected = float(z @ np.linalg.solve(S, z)) <= 1.0
        if abs(float(z @ np.linalg.solve(S, z)) - 1.0) > 1e-6:
            assert errors_in_ellipses(z[None], S[None]) == expected
    zero = np.zeros((1, 2, 2))
    assert errors_in_ellipses(np.zeros((1, 2)), zero) and not errors_in_ellipses(np.array([[1e-300, 0.0]]), zero)
    segment = np.array([[[1.0, 0.0], [0.0, 0.0]]])  # singular, not zero: counted as outside
    assert not errors_in_ellipses(np.array([[0.1, 0.0]]), segment)
