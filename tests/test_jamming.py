"""The jamming suite (tests/jamming.py): its worlds are what they claim, the default shield
(joint repair, buffer) lets no jammed agents collide, and the thesis's per-agent shield does."""

import functools

import numpy as np
import pytest

import dataclasses

from jamming import PROFILES, POLICIES, POSITION_MODES, WINDS, position_mode, run_suite, strongest_wind, world_config
from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.wrappers import OrcaShield

PROFILE = PROFILES["test"]  # 6 worlds x 5 policies x tau in {dt, 3 dt}, 80 steps: ~86k agent-steps


def totals_of(totals):
    onsets = sum(t["onsets"] for t in totals.values())
    steps = sum(t["agent_steps"] for t in totals.values())
    void = sum(t["void"] for t in totals.values())
    return onsets, steps, void


def default_shield(env, time_horizon, config=None, account_position_error=True):
    return OrcaShield(env, config, time_horizon=time_horizon, account_position_error=account_position_error)


def test_worlds_are_what_the_suite_says():
    for index in range(12):
        cfg = world_config(PROFILE, index)
        assert (cfg.wind.field, cfg.wind.error) == WINDS[index % len(WINDS)]
        assert 3 <= len(cfg.swarms) <= 5 and all(2 <= s.n_agents <= 6 for s in cfg.swarms)
        gust = strongest_wind(cfg.area, cfg.wind)
        assert all(s.max_thrust >= s.max_speed + gust for s in cfg.swarms)  # thrust covers the wind
        env = msc.parallel_env(config=cfg)
        obs, _ = env.reset(seed=index)
        base = env.unwrapped
        assert np.all(np.linalg.norm(base.wind_estimates, axis=1) <= gust * 1.1 + 1e-9)
        for name, make in POLICIES.items():
            actions = make(base, np.random.default_rng(index))(obs)
            assert set(actions) == set(env.agents), name
            for a, u in actions.items():
                assert env.action_space(a).contains(u), (name, a, u)


def test_default_shield_survives_jamming():
    onsets, steps, void = totals_of(run_suite(default_shield, PROFILE))
    assert steps > 80_000
    assert onsets == 0
    assert void <= 1e-3 * steps


def test_thesis_shield_collides_under_jamming():
    """The suite can fail: the thesis's per-agent shield (no repair, no buffer) lets jams collide."""
    make = functools.partial(default_shield, config=ShieldConfig.thesis())
    onsets, steps, void = totals_of(run_suite(make, PROFILE))
    assert onsets > 0 and void > 1e-3 * steps


def test_repair_without_buffer_survives_jamming():
    make = functools.partial(default_shield, config=ShieldConfig(safety_buffer=0.0))
    onsets, steps, void = totals_of(run_suite(make, PROFILE))
    assert onsets == 0
    assert void <= 1e-3 * steps


POSITION_PROFILE = dataclasses.replace(PROFILE, position_error="all")  # rho_j = 0.01, 0.02, 0.03 per swarm


def test_position_error_worlds_cover_every_mode():
    modes = {(world_config(POSITION_PROFILE, i).wind.error, position_mode(POSITION_PROFILE, i)) for i in range(6)}
    assert {p for _, p in modes} == set(POSITION_MODES) and len(modes) == 6
    cfg = world_config(POSITION_PROFILE, 0)
    assert cfg.position_error.radius[:3] == (0.01, 0.02, 0.03)


def test_default_shield_keeps_true_positions_apart_with_position_errors():
    """Position errors in all three modes, default shield settings: no contact onset of the
    TRUE positions (docs/safety.md, section 8)."""
    onsets, steps, void = totals_of(run_suite(default_shield, POSITION_PROFILE))
    assert steps > 80_000
    assert onsets == 0
    assert void <= 1e-3 * steps


def test_shield_that_ignores_position_errors_collides():
    """The test above can fail: the same suite under a shield that takes the estimates as exact."""
    make = functools.partial(default_shield, account_position_error=False)
    onsets, steps, _ = totals_of(run_suite(make, POSITION_PROFILE))
    assert onsets > 0


@pytest.mark.parametrize("tier", [0, 1, 2])
def test_default_shield_survives_jamming_in_every_family_tier(tier):
    """The tiers' own worlds (their winds, errors, densities, crowding) under the suite's
    policies: no contact onset, no void step (examples/jamming_suite.py --profile tierK runs
    576k agent-steps per tier)."""
    profile = dataclasses.replace(PROFILES[f"tier{tier}"], worlds=2, steps=60)
    onsets, steps, void = totals_of(run_suite(default_shield, profile))
    assert steps == 2 * 5 * 2 * 60 * 8
    assert onsets == 0 and void <= 1e-3 * steps
