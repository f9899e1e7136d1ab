"""make_env: the one way the experiments, the RL adapters and the CLI build an env."""

import pytest

from swarm_cov_env import scenarios
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.factory import SHIELD_NAMES, make_env, resolve_shield, shield_with
from swarm_cov_env.wrappers import OrcaShield


def test_make_env_builds_the_default_shield_or_none():
    env = make_env("thesis")
    assert isinstance(env, OrcaShield) and env.config == ShieldConfig()
    assert not isinstance(make_env("thesis", None), OrcaShield)
    assert not isinstance(make_env("thesis", False), OrcaShield)
    thesis = make_env(scenarios.get("thesis_wind"), ShieldConfig.thesis(), max_cycles=7)
    assert thesis.config == ShieldConfig.thesis() and thesis.unwrapped.max_cycles == 7


def test_shields_by_name():
    assert SHIELD_NAMES == ("default", "thesis", "none")
    assert resolve_shield("default") == ShieldConfig() and resolve_shield("thesis") == ShieldConfig.thesis()
    assert resolve_shield("none") is None and not isinstance(make_env("thesis", "none"), OrcaShield)
    assert make_env("thesis", "thesis").config == ShieldConfig.thesis()
    with pytest.raises(ValueError, match=r"one of \('default', 'thesis', 'none'\), got 'orca'"):
        resolve_shield("orca")


def test_make_env_rejects_unknown_inputs():
    with pytest.raises(ValueError, match="scenario name"):
        make_env(42)
    with pytest.raises(ValueError, match="shield must be"):
        make_env("thesis", "yes")


def test_shield_settings_without_a_shield_are_an_error():
    assert shield_with(True, safety_buffer=None) == ShieldConfig()
    assert shield_with(True, safety_buffer=0.1) == ShieldConfig(safety_buffer=0.1)
    with pytest.raises(ValueError, match="without a shield"):
        shield_with(None, safety_buffer=0.1)


def test_package_exports_make_env_and_shield_config():
    import swarm_cov_env

    assert swarm_cov_env.make_env is make_env
    assert swarm_cov_env.ShieldConfig is ShieldConfig
    with pytest.raises(AttributeError):
        swarm_cov_env.no_such_name


def test_make_env_takes_the_old_shield_keywords():
    env = make_env(scenarios.get("thesis"), shield=True, others="model", time_horizon=0.02, safety_buffer=0.0)
    assert env.config == ShieldConfig(others="model", time_horizon=0.02, safety_buffer=0.0)
    with pytest.raises(ValueError, match="without a shield"):
        make_env("thesis", shield=False, safety_buffer=0.1)
