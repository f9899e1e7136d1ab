"""FlatInfos (scalar keys, one key set per episode) and SingleAgentEnv (a checked gymnasium.Env)."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.policies import LloydPolicy, RandomPolicy
from swarm_cov_env.wrappers import FlatInfos, OrcaShield, SingleAgentEnv
from swarm_cov_env.wrappers.shield import SHIELD_REPORT_AT_RESET


@pytest.mark.parametrize("shielded", [False, True])
def test_flat_infos_are_scalars_with_one_key_set(shielded):
    env = msc.parallel_env("thesis_wind", max_cycles=30)
    env = FlatInfos(OrcaShield(env) if shielded else env)
    _, infos = env.reset(seed=0)
    keys = {a: set(i) for a, i in infos.items()}
    assert all(("shield_repaired" in k) == shielded for k in keys.values())
    policy = RandomPolicy(env, seed=0)
    obs = None
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs or {a: None for a in env.agents}))
        for a, info in infos.items():
            assert set(info) == keys[a]
            for key, value in info.items():
                assert isinstance(value, (bool, int, float)), (key, type(value))
        types = {k: type(v) for k, v in infos["swarm0_0"].items()}
    _, reset_infos = env.reset(seed=1)
    assert {k: type(v) for k, v in reset_infos["swarm0_0"].items()} == types  # same dtype per key


def test_shield_report_keys_are_the_documented_defaults():
    env = OrcaShield(msc.parallel_env("thesis"))
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert list(infos["swarm0_0"]["shield"]) == list(SHIELD_REPORT_AT_RESET)


@pytest.mark.parametrize("shielded", [False, True])
def test_single_agent_view_passes_gymnasium_check_env(shielded):
    env = msc.parallel_env("thesis", max_cycles=50)
    single = SingleAgentEnv(OrcaShield(env) if shielded else env, agent="swarm1_2")
    check_env(single, skip_render_check=True)


@pytest.mark.parametrize("shielded", [False, True])
def test_single_agent_view_with_random_others_passes_check_env(shielded):
    """Gymnasium's determinism check resets twice with one seed: the others' random policy is
    reseeded with the env, so the two steps agree."""
    env = msc.parallel_env("thesis", max_cycles=50)
    single = SingleAgentEnv(OrcaShield(env) if shielded else env, agent="swarm0_1", others=RandomPolicy)
    check_env(single, skip_render_check=True)
    first = [single.reset(seed=9)[0]] + [single.step(np.zeros(2, np.float32))[0] for _ in range(5)]
    again = [single.reset(seed=9)[0]] + [single.step(np.zeros(2, np.float32))[0] for _ in range(5)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    other = [single.reset(seed=10)[0]] + [single.step(np.zeros(2, np.float32))[0] for _ in range(5)]
    assert not np.array_equal(np.array(first)[1:], np.array(other)[1:])


def test_single_agent_view_passes_sb3_check_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(SingleAgentEnv(OrcaShield(msc.parallel_env("thesis", max_cycles=50))), warn=True)


def test_single_agent_view_steps_the_others_by_their_policy():
    base = msc.parallel_env("thesis", max_cycles=20)
    single = SingleAgentEnv(base, agent="swarm0_0", others=LloydPolicy)
    twin = msc.parallel_env("thesis", max_cycles=20)
    lloyd = LloydPolicy(twin)
    obs, _ = single.reset(seed=3)
    twin_obs, _ = twin.reset(seed=3)
    np.testing.assert_array_equal(obs, twin_obs["swarm0_0"])
    for _ in range(20):
        action = np.array([0.3, -0.2], np.float32)
        obs, reward, terminated, truncated, info = single.step(action)
        joint = lloyd({a: o for a, o in twin_obs.items() if a != "swarm0_0"})
        joint["swarm0_0"] = action
        twin_obs, rewards, _, truncs, _ = twin.step(joint)
        np.testing.assert_array_equal(obs, twin_obs["swarm0_0"])
        assert reward == rewards["swarm0_0"] and truncated == truncs["swarm0_0"] and not terminated
    assert truncated


def test_single_agent_view_rejects_unknown_agents():
    with pytest.raises(ValueError, match="unknown agent"):
        SingleAgentEnv(msc.parallel_env("thesis"), agent="swarm9_0")
