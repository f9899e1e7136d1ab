"""PettingZoo conformance: the official test functions on every scenario and a custom world,
bare and under OrcaShield (pitfalls: see issue notes in docs/development.md)."""

import functools
import types

import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.wrappers import OrcaShield

from conftest import three_swarm_config

SCENARIOS = ["thesis", "thesis_wind", "thesis_montecarlo", "custom3", "tier0", "tier1", "tier2"]


def make_parallel(name, shield=False, **kwargs):
    if name == "custom3":
        env = msc.parallel_env(config=three_swarm_config(), **kwargs)
    else:
        env = msc.parallel_env(name, **kwargs)
    return OrcaShield(env) if shield else env


@pytest.mark.parametrize("shield", [False, True], ids=["bare", "shield"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_parallel_api(name, shield):
    parallel_api_test(make_parallel(name, shield), num_cycles=1000)


@pytest.mark.parametrize("shield", [False, True], ids=["bare", "shield"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_aec_api(name, shield):
    # parallel_api_test does not check observation dtypes; api_test on the AEC conversion does.
    api_test(parallel_to_aec(make_parallel(name, shield)), num_cycles=200)


@pytest.mark.parametrize("shield", [False, True], ids=["bare", "shield"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_seeds(name, shield):
    parallel_seed_test(functools.partial(make_parallel, name, shield))
    # parallel_seed_test stops after one step; seed_test on the AEC conversion runs longer.
    seed_test(lambda: parallel_to_aec(make_parallel(name, shield)), num_cycles=50)


@pytest.mark.parametrize("shield", [False, True], ids=["bare", "shield"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_max_cycles(name, shield):
    mod = types.SimpleNamespace(
        parallel_env=lambda max_cycles: make_parallel(name, shield, max_cycles=max_cycles),
        env=lambda max_cycles: parallel_to_aec(make_parallel(name, shield, max_cycles=max_cycles)),
    )
    max_cycles_test(mod)


def test_module_level_max_cycles():
    max_cycles_test(msc)


@pytest.mark.parametrize("shield", [False, True], ids=["bare", "shield"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_render(name, shield):
    render_test(lambda render_mode: parallel_to_aec(make_parallel(name, shield, render_mode=render_mode)))


def test_observation_space_is_the_same_object():
    env = msc.parallel_env("thesis")
    a = env.possible_agents[0]
    assert env.observation_space(a) is env.observation_space(a)
    assert env.action_space(a) is env.action_space(a)
    obs, infos = env.reset(seed=1)
    assert set(infos) == set(env.possible_agents)
    assert all(o.dtype == np.float32 for o in obs.values())
