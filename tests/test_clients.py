"""The RL clients of docs/clients.md: each recipe of that page, run as written on the shielded env.

The code blocks of docs/clients.md (each after a ``<!-- recipe: NAME -->`` line) are executed
here, and what they leave behind is checked: shapes, step counts, finite values, the shield's
report. The claims the page makes about SuperSuit and TorchRL are checked too, so that the page
has to change when those libraries do.

Clients that CI installs (extras ``rl``, ``ray``, ``clients``) are skipped only when missing
and ``SWARM_COV_REQUIRE_CLIENTS`` is unset; ``.ci/run`` sets it to 1, so that in CI a missing
client fails instead of skipping. AgileRL is not installed in CI (its pins conflict with
pettingzoo 1.28 and TorchRL's tensordict): its test skips without it. BenchMARL's test runs in
its own CI venv (``.ci/benchmarl.sh``) and skips elsewhere.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import os
import re
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from swarm_cov_env import make_env
from swarm_cov_env.wrappers.shield import SHIELD_REPORT_AT_RESET

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "clients.md"
REQUIRED = os.environ.get("SWARM_COV_REQUIRE_CLIENTS") == "1"
# module imported by each recipe -> the distribution that provides it (all installed in CI)
CI_CLIENTS = {
    "stable_baselines3": "stable-baselines3",
    "supersuit": "supersuit",
    "ray.rllib": "ray",
    "torchrl": "torchrl",
    "tensordict": "tensordict",
    "tianshou": "tianshou",
}


def need(module: str):
    """Import a CI client: skip if it is missing, unless SWARM_COV_REQUIRE_CLIENTS=1 (then fail)."""
    if REQUIRED:
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=f"{module} missing: pip install -e '.[rl,ray,clients]'")


def recipe(name: str) -> str:
    """The code block after ``<!-- recipe: name -->`` in docs/clients.md."""
    match = re.search(rf"<!-- recipe: {name} -->\n```python\n(.*?)```", DOC.read_text(), re.S)
    assert match, f"docs/clients.md has no recipe {name!r}"
    return match.group(1)


def run_recipe(name: str) -> dict:
    namespace: dict = {"__name__": f"clients_recipe_{name}"}
    exec(compile(recipe(name), f"docs/clients.md:{name}", "exec"), namespace)
    return namespace


def test_every_recipe_of_the_page_is_tested_here():
    names = re.findall(r"<!-- recipe: (\w+) -->", DOC.read_text())
    tested = {n[len("test_recipe_"):].split("_", 1)[0] for n in globals() if n.startswith("test_recipe_")}
    assert names and set(names) == tested, f"recipes {sorted(names)}, tests for {sorted(tested)}"


def _pins(extra: str) -> dict[str, str]:
    requires = metadata.requires("swarm_cov_env") or []
    pins = {}
    for line in requires:
        m = re.match(rf"([A-Za-z0-9_.\-\[\]]+)==([^;\s]+)\s*;\s*extra\s*==\s*['\"]{extra}['\"]", line)
        if m:
            pins[re.sub(r"\[.*\]", "", m.group(1)).lower()] = m.group(2)
    return pins


def test_ci_clients_are_installed_at_the_pinned_versions():
    if not REQUIRED and any(importlib.util.find_spec(m.split(".")[0]) is None for m in CI_CLIENTS):
        pytest.skip("not every client is installed (pip install -e '.[rl,ray,clients]')")
    for module in ("torch", *CI_CLIENTS):
        importlib.import_module(module)  # fails (in CI) for a client that does not import
    pins = {**_pins("clients"), **_pins("ray")}
    assert {"supersuit", "torchrl", "tensordict", "tianshou", "ray"} <= set(pins), pins
    for dist, version in pins.items():
        assert metadata.version(dist) == version, f"{dist} {metadata.version(dist)} installed, {version} pinned"


# ---------------------------------------------------------------- Stable-Baselines3


def test_recipe_sb3_trains_ppo_on_the_shielded_vec_env():
    need("stable_baselines3")
    ns = run_recipe("sb3")
    model, venv = ns["model"], ns["venv"]
    assert venv.num_envs == 2 * 8 and model.num_timesteps == 512
    assert all(np.isfinite(p.detach().numpy()).all() for p in model.policy.parameters())
    # The last rollout, flattened by SB3 for training: sub-environment-major, 32 steps each.
    obs = model.rollout_buffer.observations.reshape(16, 32, 51)
    assert np.isfinite(obs).all()
    assert not np.array_equal(obs[:8], obs[8:]), "the two env copies ran the same episode"


# ---------------------------------------------------------------- SuperSuit


def test_recipe_supersuit_trains_ppo_without_a_seed():
    need("supersuit")
    need("stable_baselines3")
    ns = run_recipe("supersuit")
    model, venv = ns["model"], ns["venv"]
    assert venv.num_envs == 16 and model.num_timesteps == 512
    obs = model.rollout_buffer.observations.reshape(16, 32, 51)
    assert np.isfinite(obs).all()
    assert all(np.isfinite(p.detach().numpy()).all() for p in model.policy.parameters())


def _supersuit_venv(max_cycles: int, copies: int = 2):
    ss = need("supersuit")
    need("stable_baselines3")  # base_class="stable_baselines3"
    venv = ss.pettingzoo_env_to_vec_env_v1(make_env("thesis", max_cycles=max_cycles))
    return ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")


def test_supersuit_pitfalls_that_the_page_names_still_hold():
    need("stable_baselines3")
    from stable_baselines3 import PPO

    venv = _supersuit_venv(max_cycles=5)
    with pytest.raises(AttributeError, match="'ConcatVecEnv' object has no attribute 'seed'"):
        PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=16)
    with pytest.raises(AttributeError, match="'ConcatVecEnv' object has no attribute 'seed'"):
        venv.reset(seed=0)
    # Copies are cloudpickles of one env: identical starts.
    obs = venv.reset()
    assert obs.shape == (16, 51)
    np.testing.assert_array_equal(obs[:8], obs[8:])
    # The time limit comes back as done without TimeLimit.truncated: SB3 will not bootstrap.
    zero = np.zeros((16, 2), dtype=np.float32)
    for step in range(1, 6):
        obs, rewards, dones, infos = venv.step(zero)
        assert dones.all() == (step == 5)
    assert all("terminal_observation" in i and "TimeLimit.truncated" not in i for i in infos)
    np.testing.assert_array_equal(obs[:8], obs[8:])  # and identical again after the auto-reset
    venv.close()


# ---------------------------------------------------------------- RLlib


def test_recipe_rllib_trains_one_iteration_without_collisions():
    ray = need("ray")
    need("ray.rllib")
    need("torch")
    if ray.is_initialized():
        ray.shutdown()
    try:
        ns = run_recipe("rllib")
    finally:
        if ray.is_initialized():
            ray.shutdown()
    result = ns["result"]
    runners = result["env_runners"]
    assert result["training_iteration"] == 1
    assert runners["num_env_steps_sampled_lifetime"] >= 200
    assert runners["shield"]["collisions"] == 0 and runners["shield"]["min_separation"] > 0
    assert set(result["learners"]) >= {"swarm0", "swarm1"}


# ---------------------------------------------------------------- TorchRL


def test_recipe_torchrl_passes_check_env_specs_and_rolls_out_200_steps():
    need("torchrl")
    ns = run_recipe("torchrl")  # check_env_specs raises if the specs and the data disagree
    env, rollout = ns["env"], ns["rollout"]
    assert env.group_map == {"swarm0": [f"swarm0_{i}" for i in range(4)], "swarm1": [f"swarm1_{i}" for i in range(4)]}
    assert tuple(rollout.batch_size) == (200,)
    done = rollout["next", "done"].reshape(-1).numpy()
    assert np.flatnonzero(done).tolist() == [99, 199]  # max_cycles=100, auto-reset in between
    for group in ("swarm0", "swarm1"):
        obs = rollout["next", group, "observation"].numpy()
        assert obs.shape == (200, 4, 51) and np.isfinite(obs).all()
        actions = rollout[group, "action"].numpy()
        assert actions.shape == (200, 4, 2) and np.abs(actions).max() <= 1.0
        assert np.isfinite(rollout["next", group, "reward"].numpy()).all()
        info = rollout["next", group, "info"]
        for key in SHIELD_REPORT_AT_RESET:
            assert info[f"shield_{key}"].shape == (200, 4), key
        assert info["shield_intervened"].sum() > 0  # random actions: the shield had work to do
        assert info["shield_guarantee_holds"].min() == 1 and info["collision"].sum() == 0


def test_torchrl_needs_flat_infos():
    need("torchrl")
    from torchrl.envs import PettingZooWrapper

    with pytest.raises(RuntimeError, match="Could not infer dtype of dict"):
        env = PettingZooWrapper(make_env("thesis", max_cycles=10), categorical_actions=False, seed=0)
        env.rollout(3)


# ---------------------------------------------------------------- Tianshou


def test_recipe_tianshou_collects_400_agent_turns():
    need("tianshou")
    ns = run_recipe("tianshou")
    stats, buffer = ns["stats"], ns["buffer"]
    assert stats.n_collected_steps == 400 and stats.n_collected_episodes == 2
    assert list(stats.lens) == [20 * 8, 20 * 8]  # AEC: one agent turn per Tianshou step
    assert len(buffer) == 400
    batch, _ = buffer.sample(0)  # everything collected
    assert batch.obs.obs.shape == (400, 51) and np.isfinite(batch.obs.obs).all()
    assert set(batch.obs.agent_id) == {f"swarm{j}_{i}" for j in range(2) for i in range(4)}
    assert batch.act.shape == (400, 2) and np.abs(batch.act).max() <= 1.0
    assert batch.rew.shape == (400, 8) and np.isfinite(batch.rew).all()
    # FlatInfos: the shield's report in every turn, also in the turns before the first env step
    # (parallel_to_aec hands out the reset infos until every agent has acted once).
    assert batch.info.shield_guarantee_holds.all() and not batch.info.collision.any()
    assert batch.info.shield_intervened.any()  # random actions: the shield had work to do


# ---------------------------------------------------------------- AgileRL (not in CI)


def test_recipe_agilerl_ippo_trains_on_the_async_vec_env():
    pytest.importorskip("agilerl", reason="AgileRL has its own venv (docs/clients.md); CI does not install it")
    ns = run_recipe("agilerl")
    population, fitnesses = ns["population"], ns["fitnesses"]
    assert len(population) == 1 and int(np.ravel(population[0].steps)[-1]) >= 128
    assert len(fitnesses) == 1 and all(math.isfinite(f) for f in np.ravel(fitnesses))


def test_recipe_benchmarl_mappo_logs_the_cost_and_the_shield():
    """One MAPPO iteration of BenchMARL on the shielded env; its CSV logs hold every swarm's cost
    and shield report. BenchMARL has its own venv: ``.ci/benchmarl.sh`` runs this test there with
    ``SWARM_COV_REQUIRE_BENCHMARL=1`` (a missing BenchMARL then fails)."""
    import csv

    if os.environ.get("SWARM_COV_REQUIRE_BENCHMARL") == "1":
        importlib.import_module("benchmarl")
    else:
        pytest.importorskip("benchmarl", reason="BenchMARL has its own venv (docs/clients.md, .ci/benchmarl.sh)")
    ns = run_recipe("benchmarl")
    assert ns["experiment"].n_iters_performed == 1
    logs = {p.stem: p for p in Path(ns["config"].save_folder).rglob("*.csv")}
    for group in ("swarm0", "swarm1"):
        for key in ("cost", "collision", "shield_intervened", "shield_correction", "shield_guarantee_holds"):
            path = logs[f"collection_{group}_info_{key}"]
            with open(path) as f:
                value = float([row for row in csv.reader(f) if row][-1][-1])
            assert math.isfinite(value) and 0.0 <= value <= (1.0 if key != "shield_correction" else math.inf), key
    assert "collection_cost" in logs and "collection_shield_intervened" in logs


# ---------------------------------------------------------------- Gymnasium, one learner


def test_recipe_gymnasium_single_agent_view_passes_check_env_and_runs_an_episode():
    ns = run_recipe("gymnasium")  # check_env raises on any API violation
    env = ns["env"]
    obs, info = env.reset(seed=0)
    assert obs.shape == (51,) and env.action_space.shape == (2,)
    for step in range(1, 101):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and math.isfinite(reward) and not terminated
        assert truncated == (step == 100)
        assert info["shield"]["guarantee_holds"] and not info["collision"]
