"""swarm_cov_env.rllib: the registered env, the multi-agent specs, PPO under the shield.

Skipped without the ``ray`` extra (RLlib) or torch. Training runs are tiny (episodes of 50
steps, 200 env steps per iteration): what is under test is the wiring, not learning.
"""

import hashlib
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="swarm_cov_env.rllib needs the ray extra: pip install -e '.[ray]'")
pytest.importorskip("torch", reason="RLlib's PPO needs torch: pip install torch==2.13.0")
import ray  # noqa: E402
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv  # noqa: E402
from ray.tune.registry import ENV_CREATOR, _global_registry  # noqa: E402

from swarm_cov_env.config import ShieldConfig  # noqa: E402
from swarm_cov_env.rllib import (  # noqa: E402
    ENV_NAME,
    SHARED_MODULE,
    env_creator,
    multi_agent_spec,
    per_swarm_policy_mapping_fn,
    ppo_config,
    register,
    shared_policy_mapping_fn,
    swarm_of,
)

from conftest import three_swarm_config  # noqa: E402

TINY = {"train_batch_size": 200, "minibatch_size": 100, "num_epochs": 1}
ENV_CONFIG = {"scenario": "thesis", "max_cycles": 50, "coverage_progress": True}


# ---------------------------------------------------------------- the env and the specs


def test_env_creator_builds_the_shielded_env_under_parallel_pettingzoo_env():
    env = env_creator({"scenario": "thesis", "max_cycles": 5, "shield": {"safety_buffer": 0.0}})
    assert isinstance(env, ParallelPettingZooEnv)
    assert env.par_env.config == ShieldConfig(safety_buffer=0.0)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.par_env.possible_agents)
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = {a: env.action_space[a].sample() for a in obs}
        obs, rewards, terms, truncs, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in actions})
    assert truncs["__all__"] and not terms["__all__"]
    assert all(env.observation_space[a].contains(o) for a, o in obs.items())
    assert env.par_env.unwrapped.metrics["collisions"] == 0


def test_env_config_choices():
    for no_shield in (False, None):
        bare = env_creator({"scenario": "thesis", "shield": no_shield}).par_env
        assert bare is bare.unwrapped
    thesis = env_creator({"config": three_swarm_config(), "shield": ShieldConfig.thesis()}).par_env
    assert thesis.config == ShieldConfig.thesis()
    progress = env_creator({"scenario": "thesis", "coverage_progress": True}).par_env
    assert type(progress).__name__ == "CoverageProgressReward"
    with pytest.raises(ValueError, match="unknown keys \\['max_cycle'\\]"):
        env_creator({"scenario": "thesis", "max_cycle": 5})
    with pytest.raises(ValueError, match="exactly one of 'scenario'"):
        env_creator({"max_cycles": 5})
    with pytest.raises(ValueError, match="unknown ShieldConfig fields \\['buffer'\\]"):
        env_creator({"scenario": "thesis", "shield": {"buffer": 0.1}})


def test_render_through_parallel_pettingzoo_env():
    # RLlib's wrapper calls par_env.render(self.render_mode): the argument must pass.
    env = env_creator({"scenario": "thesis", "max_cycles": 3, "render_mode": "rgb_array"})
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert env.par_env.render("rgb_array").shape == frame.shape
    env.close()


def test_register_and_mapping_fns():
    assert register() == ENV_NAME
    assert _global_registry.contains(ENV_CREATOR, ENV_NAME)
    assert swarm_of("swarm1_3") == 1 and swarm_of("swarm12_0") == 12
    with pytest.raises(ValueError, match="not of the form"):
        swarm_of("agent_0")
    assert shared_policy_mapping_fn("swarm1_0", None) == SHARED_MODULE
    assert per_swarm_policy_mapping_fn("swarm1_0", None, worker=None) == "swarm1"


def test_multi_agent_spec_checks_spaces():
    modules, fn = multi_agent_spec({"scenario": "thesis"}, "shared")
    assert modules == [SHARED_MODULE] and fn is shared_policy_mapping_fn
    modules, fn = multi_agent_spec({"scenario": "thesis"}, "per_swarm")
    assert modules == ["swarm0", "swarm1"] and fn is per_swarm_policy_mapping_fn
    # Swarms with different max_thrust have different physical action boxes: one module cannot
    # serve them; normalised actions (the default) make them one Box(-1, 1).
    with pytest.raises(ValueError, match="map to module 'shared' but have different action spaces"):
        multi_agent_spec({"config": three_swarm_config(), "normalized_actions": False}, "shared")
    assert multi_agent_spec({"config": three_swarm_config()}, "shared")[0] == [SHARED_MODULE]
    with pytest.raises(ValueError, match="normalized_actions"):
        multi_agent_spec({"config": three_swarm_config(), "normalized_actions": "yes"}, "shared")
    assert multi_agent_spec({"config": three_swarm_config()}, "per_swarm")[0] == ["swarm0", "swarm1", "swarm2"]
    with pytest.raises(ValueError, match="policies must be one of"):
        multi_agent_spec({"scenario": "thesis"}, "per_agent")


# ---------------------------------------------------------------- training


@pytest.fixture(scope="module")
def ray_session():
    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.parametrize("policies", ["shared", "per_swarm"])
def test_ppo_trains_two_iterations_with_one_env_runner_without_collisions(ray_session, policies):
    config = ppo_config(ENV_CONFIG, policies=policies, num_env_runners=1, seed=0, **TINY)
    algo = config.build_algo()
    try:
        for _ in range(2):
            result = algo.train()
    finally:
        algo.stop()
    runners = result["env_runners"]
    assert result["training_iteration"] == 2
    assert runners["num_env_steps_sampled_lifetime"] >= 2 * TINY["train_batch_size"]
    assert runners["shield"]["collisions"] == 0
    assert runners["shield"]["fallback_steps"] == 0
    assert runners["shield"]["min_separation"] > 0
    expected = {SHARED_MODULE} if policies == "shared" else {"swarm0", "swarm1"}
    assert expected <= set(result["learners"])


def test_train_rllib_script_writes_result_and_curve(ray_session, tmp_path):
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "baselines" / "train_rllib.py"
    spec = importlib.util.spec_from_file_location("baselines_train_rllib", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    report = module.main([
        "--iterations", "1", "--num-env-runners", "0", "--policies", "per_swarm", "--train-batch-size", "100",
        "--num-epochs", "1", "--max-cycles", "50", "--eval-episodes", "1", "--eval-horizon", "20", "--out", str(tmp_path),
    ])
    written = json.loads((tmp_path / "result.json").read_text())
    for key in ("iterations", "env_steps", "time_s", "num_env_runners", "policies", "final_coverage_cost",
                "lloyd_final_coverage_cost", "collisions"):
        assert key in written
    assert written["iterations"] == 1 and written["policies"] == "per_swarm" and written["env_steps"] >= 100
    assert written["collisions"] == 0 and report["collisions"] == 0
    assert (tmp_path / "learning_curve.png").stat().st_size > 0


REPRO_SCRIPT = textwrap.dedent(
    """
    import hashlib, json, ray
    from swarm_cov_env.rllib import ppo_config
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    algo = ppo_config(ENV_CONFIG, policies="per_swarm", num_env_runners=0, seed=7, **TINY).build_algo()
    result = algo.train()
    weights = algo.learner_group.get_weights()
    digest = hashlib.sha256()
    for module in sorted(weights):
        for name in sorted(weights[module]):
            digest.update(name.encode()); digest.update(weights[module][name].tobytes())
    print(json.dumps({"weights": digest.hexdigest(),
                      "return": float(result["env_runners"]["episode_return_mean"])}))
    algo.stop(); ray.shutdown()
    """
)


def test_one_iteration_is_reproducible_with_seed_and_pythonhashseed():
    script = f"ENV_CONFIG = {ENV_CONFIG!r}\nTINY = {TINY!r}\n" + REPRO_SCRIPT
    env = dict(os.environ, PYTHONHASHSEED="0", RAY_DEDUP_LOGS="0")
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=240)
        assert out.returncode == 0, out.stderr[-3000:]
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert runs[0] == runs[1]
    assert hashlib.sha256(b"").hexdigest() != runs[0]["weights"]
