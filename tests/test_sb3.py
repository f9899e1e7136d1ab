"""swarm_cov_env.sb3 and the baselines: seeding, distinct copies, truncation, training, evaluation.

Skipped without the ``rl`` extra (stable-baselines3).
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

from swarm_cov_env import multiswarm_coverage_v0 as msc  # noqa: E402
from swarm_cov_env.sb3 import (  # noqa: E402
    CoverageProgressReward,
    SB3Policy,
    copy_seeds,
    make_vec_env,
)
from swarm_cov_env.wrappers import OrcaShield  # noqa: E402

from conftest import three_swarm_config  # noqa: E402

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
torch.set_num_threads(1)


def load_script(name):
    sys.path.insert(0, str(BASELINES))
    spec = importlib.util.spec_from_file_location(f"baselines_{name}", BASELINES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def tiny_ppo(seed, scenario="thesis_montecarlo"):
    venv = make_vec_env(scenario, n_envs=2, seed=123, max_cycles=16)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=2, policy_kwargs={"net_arch": [16]}, seed=seed, device="cpu")
    model.learn(2 * 16 * 16)
    return model


def parameters(model):
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


# ---------------------------------------------------------------------- seeding


def test_same_seed_same_parameters_different_seed_different():
    a, b, c = tiny_ppo(0), tiny_ppo(0), tiny_ppo(1)
    assert np.array_equal(parameters(a), parameters(b))
    assert not np.allclose(parameters(a), parameters(c))


def test_copies_start_differently_and_reproducibly():
    starts = make_vec_env("thesis_montecarlo", n_envs=3, seed=7).reset().reshape(3, 8, -1)[:, :, :2]
    for c in range(3):
        for d in range(c + 1, 3):
            assert not np.allclose(starts[c], starts[d]), f"copies {c} and {d} start alike"
    again = make_vec_env("thesis_montecarlo", n_envs=3, seed=7).reset().reshape(3, 8, -1)[:, :, :2]
    assert np.array_equal(starts, again)
    # Copy c's seed does not depend on how many copies there are.
    one = make_vec_env("thesis_montecarlo", n_envs=1, seed=7).reset()[:, :2]
    assert np.array_equal(one, starts[0])
    other_root = make_vec_env("thesis_montecarlo", n_envs=3, seed=8).reset().reshape(3, 8, -1)[:, :, :2]
    assert not np.allclose(other_root[0], starts[0])


def test_seed_method_reseeds_every_copy_at_next_reset():
    venv = make_vec_env("thesis_montecarlo", n_envs=2, seed=None, monitor=False)
    seeds = venv.seed(5)
    assert seeds == [s for s in copy_seeds(5, 2) for _ in range(8)]
    first = venv.reset()
    venv.seed(5)
    assert np.array_equal(venv.reset(), first)
    # Without a new seed, the next reset continues each copy's own stream.
    assert not np.array_equal(venv.reset(), first)


def test_copy_seeds_are_distinct_and_prefix_stable():
    seeds = copy_seeds(0, 16)
    assert len(set(seeds)) == 16
    assert copy_seeds(0, 4) == seeds[:4]


# ---------------------------------------------------------------------- truncation


def test_time_limit_is_a_truncation_with_terminal_observation():
    max_cycles = 5
    venv = make_vec_env("thesis_montecarlo", n_envs=2, seed=3, max_cycles=max_cycles)
    first = venv.reset()
    reference = OrcaShield(msc.parallel_env(scenario="thesis_montecarlo", max_cycles=max_cycles))
    ref_obs, _ = reference.reset(seed=copy_seeds(3, 2)[1])
    agents = reference.possible_agents
    assert np.array_equal(np.stack([ref_obs[a] for a in agents]), first[8:])
    rng = np.random.default_rng(0)
    for t in range(max_cycles):
        actions = rng.uniform(-1, 1, size=(16, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        ref_obs, ref_rewards, _, _, _ = reference.step({a: actions[8 + i] for i, a in enumerate(agents)})
        assert np.allclose(rewards[8:], [ref_rewards[a] for a in agents])
        if t < max_cycles - 1:
            assert not dones.any()
            assert not any("terminal_observation" in info for info in infos)
    assert dones.all()
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == max_cycles
        assert info["episode_metrics"]["steps"] == max_cycles
        assert "interventions" in info["episode_shield_metrics"]
    terminal = np.stack([infos[8 + i]["terminal_observation"] for i in range(8)])
    assert np.array_equal(terminal, np.stack([ref_obs[a] for a in agents]))
    # The returned observation starts the next episode: it is no longer the terminal one.
    assert not np.allclose(obs[8:], terminal)
    assert venv.get_attr("num_steps") == [0] * 16


def test_step_after_auto_reset_runs_a_full_new_episode():
    venv = make_vec_env("thesis", n_envs=1, seed=0, max_cycles=3)
    start = venv.reset()
    zeros = np.zeros((8, 2), np.float32)
    for _ in range(3):
        obs, _, dones, _ = venv.step(zeros)
    assert dones.all() and np.array_equal(obs, start)  # fixed starts: the new episode starts alike
    _, _, dones, _ = venv.step(zeros)
    assert not dones.any()


# ---------------------------------------------------------------------- the VecEnv API


def test_attributes_methods_wrappers_and_render():
    venv = make_vec_env("thesis", n_envs=2, seed=0, monitor=False, render_mode="rgb_array")
    venv.reset()
    assert venv.num_envs == 16
    assert venv.get_attr("dt") == [0.01] * 16
    assert venv.get_attr("n_agents", indices=[3, 9]) == [8, 8]
    calls = []
    for env in venv.envs:
        env.ping = (lambda env=env: calls.append(env) or len(calls))
    assert venv.env_method("ping", indices=[0, 1, 8]) == [1, 1, 2]  # once per copy
    assert len(calls) == 2
    venv.set_attr("marker", "x", indices=[9])
    assert [getattr(e, "marker", None) for e in venv.envs] == [None, "x"]
    assert venv.env_is_wrapped(OrcaShield) == [True] * 16
    assert venv.env_is_wrapped(CoverageProgressReward) == [False] * 16
    frame = venv.render()
    assert frame.ndim == 3 and frame.shape[2] == 3
    venv.close()


def test_parameter_sharing_needs_one_action_space():
    config = three_swarm_config()  # swarms with different max_thrust
    with pytest.raises(ValueError, match="one action space"):
        make_vec_env(config, normalized_actions=False)
    venv = make_vec_env(config, monitor=False)  # normalised actions (default): Box(-1, 1) for all
    assert venv.action_space == spaces.Box(-1.0, 1.0, (2,), np.float32)
    venv.reset()
    _, rewards, _, _ = venv.step(np.ones((venv.num_envs, 2), np.float32))
    assert np.isfinite(rewards).all()


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env("thesis", n_envs=0)
    with pytest.raises(ValueError, match="correction_penalty needs the shield"):
        make_vec_env("thesis", shield=False, correction_penalty=1.0)
    venv = make_vec_env("thesis", monitor=False)
    venv.reset()
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((4, 2), np.float32))


def test_correction_penalty_reaches_the_rewards():
    plain = make_vec_env("thesis", seed=0, max_cycles=20)
    penalised = make_vec_env("thesis", seed=0, max_cycles=20, correction_penalty=10.0)
    plain.reset(), penalised.reset()
    push = np.zeros((8, 2), np.float32)
    push[0], push[2] = (1.0, 0.0), (-1.0, 0.0)  # swarm0_0 and swarm0_2 (0.5 apart) head-on
    diffs, corrections = [], []
    for _ in range(20):
        _, r0, _, _ = plain.step(push)
        _, r1, _, infos = penalised.step(push)
        diffs.append(r0 - r1)
        corrections.append([info["shield"]["correction"] for info in infos])
    assert np.allclose(np.array(diffs), 10.0 * np.array(corrections) ** 2, atol=1e-4)
    assert np.max(corrections) > 0


def test_coverage_progress_reward_telescopes():
    venv = make_vec_env("thesis", seed=0, max_cycles=30, coverage_progress=True, monitor=False)
    venv.reset()
    env = venv.envs[0]
    h0 = env.unwrapped.coverage_costs[env.unwrapped.swarm_ids].copy()
    total = np.zeros(8)
    lloyd_like = None
    for _ in range(30):
        base = env.unwrapped
        lloyd_like = np.clip(base.cell_centroids - base.positions, -1, 1).astype(np.float32)
        _, rewards, dones, infos = venv.step(lloyd_like)
        total += rewards
    h_end = np.array([info["coverage_cost"] for info in infos])
    assert dones.all()
    scale = 10 / env.unwrapped.world.area_spread()  # the default reward's scale
    assert np.allclose(total, scale * (h0 - h_end), rtol=1e-4)
    assert (total > 0).all()  # heading for the centroids lowers every swarm's cost


# ---------------------------------------------------------------------- SB3 on the adapter


def test_evaluate_policy_matches_a_manual_rollout():
    model = tiny_ppo(0, scenario="thesis")
    venv = make_vec_env("thesis", n_envs=1, seed=0, max_cycles=12)
    episode_rewards, lengths = evaluate_policy(model, venv, n_eval_episodes=8, deterministic=True, return_episode_rewards=True)
    assert lengths == [12] * 8
    env = OrcaShield(msc.parallel_env(scenario="thesis", max_cycles=12))
    policy = SB3Policy(model)
    obs, _ = env.reset(seed=copy_seeds(0, 1)[0])
    totals = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        obs, rewards, _, _, _ = env.step(policy(obs))
        for a, r in rewards.items():
            totals[a] += r
    assert np.allclose(sorted(episode_rewards), sorted(totals.values()), rtol=1e-5)


def test_sb3_policy_is_a_dict_policy_like_lloyd():
    model = tiny_ppo(0)
    env = msc.parallel_env(scenario="thesis")
    obs, _ = env.reset(seed=0)
    policy = SB3Policy(model)
    actions = policy(obs)
    assert list(actions) == env.possible_agents
    stacked = np.stack([obs[a] for a in env.possible_agents])
    assert np.array_equal(np.stack(list(actions.values())), model.predict(stacked, deterministic=True)[0])
    assert all(a.dtype == np.float32 and a.shape == (2,) for a in actions.values())
    assert policy({}) == {}


# ---------------------------------------------------------------------- the scripts


def test_train_ppo_main_writes_valid_files(tmp_path):
    train = load_script("train_ppo")
    out = tmp_path / "run"
    report = train.main([
        "--scenario", "thesis", "--timesteps", "512", "--seed", "0", "--out", str(out), "--n-envs", "1",
        "--n-steps", "32", "--max-cycles", "32", "--eval-episodes", "2", "--eval-horizon", "20", "--no-progress",
        "--tensorboard",
    ])
    for name in ("model.zip", "vecnormalize.pkl", "eval.json", "learning_curve.png", "training.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert any((out / "tensorboard").rglob("events.out.tfevents.*"))
    data = json.loads((out / "eval.json").read_text())
    assert data == json.loads(json.dumps(report))
    for key in ("ppo_final_coverage_cost", "lloyd_final_coverage_cost", "random_final_coverage_cost",
                "ppo_collisions", "ppo_interventions", "ppo_fallback_steps"):
        assert np.isfinite(data[key]), key
    assert data["eval_episodes"] == 2 and len(data["eval_seeds"]) == 2
    assert data["lloyd_final_coverage_cost"] < data["random_final_coverage_cost"]
    expected_lloyd = sum(
        r["final_coverage_cost"] for r in data["policies"]["lloyd"]["per_episode"]
    ) / 2
    assert data["lloyd_final_coverage_cost"] == pytest.approx(expected_lloyd)
    from PIL import Image

    with Image.open(out / "learning_curve.png") as image:
        assert image.size[0] > 400
    curve = json.loads((out / "training.json").read_text())
    assert len(curve["timesteps"]) >= 1 and curve["timesteps"] == sorted(curve["timesteps"])
    policy = SB3Policy.load(out)
    assert policy.obs_normalizer is not None and not policy.obs_normalizer.training
    # the budget is rounded up to whole rollouts (32 steps x 8 agents = 256): 512 stays 512
    assert data["trained_timesteps"] == 512 and data["reward"] == "coverage_progress" and data["normalized_actions"]


def test_train_ppo_rounds_the_budget_up_and_takes_reward_kinds(tmp_path, capsys):
    train = load_script("train_ppo")
    report = train.main([
        "--scenario", "thesis", "--timesteps", "300", "--seed", "0", "--out", str(tmp_path), "--n-envs", "1",
        "--n-steps", "32", "--max-cycles", "32", "--eval-episodes", "1", "--eval-horizon", "5", "--no-progress",
        "--reward", "energy",
    ])
    assert report["timesteps"] == 300 and report["trained_timesteps"] == 512 and report["reward"] == "energy"
    assert "300 rounded up to whole rollouts of 256" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        train.parse_args(["--out", str(tmp_path), "--reward", "progress"])


def test_ppo_seeds_bootstrap_interval():
    seeds = load_script("ppo_seeds")
    values = [0.90, 0.94, 0.92, 0.93, 0.91]
    low, high = seeds.bootstrap_interval(values)
    assert min(values) <= low < np.mean(values) < high <= max(values)
    assert seeds.bootstrap_interval([0.5, 0.5, 0.5]) == (0.5, 0.5)
    assert seeds.bootstrap_interval(values) == (low, high)  # a fixed generator
    with pytest.raises(ValueError, match="at least 2"):
        seeds.bootstrap_interval([0.9])


def test_evaluate_main_runs_mixed_play(tmp_path):
    model = tiny_ppo(0, scenario="thesis")
    model.save(tmp_path / "model.zip")
    evaluate = load_script("evaluate")
    report = evaluate.main(["--model", str(tmp_path), "--scenario", "thesis", "--seeds", "1", "2", "--horizon", "15",
                            "--mixed", "--out", str(tmp_path / "eval")])
    rows = report["results"]
    assert {"PPO, shield", "PPO, no shield", "Lloyd, shield", "random, no shield"} <= set(rows)
    mixed = [k for k in rows if k.startswith("mixed")]
    assert len(mixed) == 2
    # The Lloyd-driven swarm of a mixed run must not cost what the all-PPO run's swarm costs.
    assert rows[mixed[0]]["final_coverage_cost_per_swarm"] != rows["PPO, shield"]["final_coverage_cost_per_swarm"]
    assert rows["Lloyd, no shield"]["interventions"] == 0
    assert (tmp_path / "eval" / "evaluation.png").is_file()
    assert json.loads((tmp_path / "eval" / "evaluation.json").read_text())["seeds"] == [1, 2]


# ---------------------------------------------------------------------- PPO-Lagrangian, safety evaluation

def _near_miss_config(margin):
    import dataclasses

    from swarm_cov_env import scenarios
    from swarm_cov_env.config import CostConfig

    return dataclasses.replace(scenarios.get("thesis"), cost=CostConfig(kind="near_miss", margin=margin))


def test_lagrangian_cost_shapes_the_rewards_and_sums_each_episodes_cost():
    """``r - lam c`` step by step against an unwrapped twin, and each ended episode's cost is the
    sum of its steps' ``infos["cost"]`` (a margin that every pair is within: c = 1 a step)."""
    lag = load_script("lagrangian")
    config = _near_miss_config(margin=20.0)
    raw = make_vec_env(config, n_envs=1, shield=None, seed=5, max_cycles=7)
    twin = lag.LagrangianCost(make_vec_env(config, n_envs=1, shield=None, seed=5, max_cycles=7), multiplier=2.5)
    raw.reset(), twin.reset()
    rng = np.random.default_rng(0)
    for _ in range(15):
        actions = rng.uniform(-1, 1, (raw.num_envs, 2)).astype(np.float32)
        raw.step_async(actions), twin.step_async(actions)
        _, r, _, infos = raw.step_wait()
        _, shaped, _, _ = twin.step_wait()
        costs = np.array([info["cost"] for info in infos])
        assert (costs == 1.0).all()
        np.testing.assert_array_equal(shaped, r - 2.5 * costs)
    assert twin.finished == [7.0] * (2 * raw.num_envs)  # two episodes of 7 steps ended per agent
    with pytest.raises(ValueError, match="multiplier must be finite"):
        lag.LagrangianCost(raw, multiplier=-1.0)


def test_multiplier_update_is_projected_gradient_ascent_on_the_cost():
    lag = load_script("lagrangian")

    class Holder:
        multiplier, finished = 1.0, []

    holder = Holder()
    update = lag.MultiplierUpdate(holder, cost_limit=2.0, lr=0.25)
    holder.finished = [3.0, 5.0]
    update._on_rollout_end()
    assert holder.multiplier == 1.0 + 0.25 * (4.0 - 2.0) and holder.finished == []
    update._on_rollout_end()  # no episode ended: lam stays
    assert holder.multiplier == 1.5 and len(update.rows) == 1
    holder.finished = [0.0]
    for _ in range(10):
        holder.finished = [0.0]
        update._on_rollout_end()
    assert holder.multiplier == 0.0  # projected onto lam >= 0
    record_only = lag.MultiplierUpdate(holder, cost_limit=0.0, lr=None)
    holder.multiplier, holder.finished = 0.0, [9.0]
    record_only._on_rollout_end()
    assert holder.multiplier == 0.0 and record_only.rows[0]["episode_cost"] == 9.0
    with pytest.raises(ValueError, match="learning rate"):
        lag.MultiplierUpdate(holder, cost_limit=0.0, lr=0.0)


def test_train_ppo_lagrangian_learns_its_multiplier_from_the_episode_costs(tmp_path):
    """Every step costs 1 (a near-miss margin wider than the area), so every ended episode costs
    max_cycles per agent and each update adds lr (max_cycles - d)."""
    train = load_script("train_ppo")
    out = tmp_path / "lag"
    report = train.main([
        "--scenario", "thesis", "--timesteps", "1024", "--seed", "0", "--out", str(out), "--n-envs", "1",
        "--n-steps", "32", "--max-cycles", "16", "--eval-episodes", "1", "--eval-horizon", "10", "--no-progress",
        "--no-shield", "--lagrangian", "--cost", "near_miss", "--cost-margin", "20", "--cost-limit", "4",
        "--multiplier-lr", "0.125",
    ])
    rows = json.loads((out / "training.json").read_text())["cost_updates"]
    assert len(rows) >= 3 and all(r["episode_cost"] == 16.0 for r in rows)
    assert report["lagrangian"]["final_multiplier"] == len(rows) * 0.125 * (16.0 - 4.0)
    assert report["algorithm"] == "PPO-Lagrangian" and report["ppo_episode_cost"] == 10.0  # 10 steps at 1 each
    assert (out / "cost_curve.png").stat().st_size > 0


def test_safety_eval_writes_the_table_and_marl_eval_layout(tmp_path):
    safety = load_script("safety_eval")
    out = tmp_path / "safety"
    rows = safety.main([
        "--scenario", "thesis_wind", "--shield", "default", "none", "--wind-error-scale", "1", "2", "--episodes", "2",
        "--horizon", "40", "--baselines", "lloyd", "random", "--out", str(out),
    ])
    assert len(rows) == 2 * 2 * 2
    by = {(r["policy"], r["shield"], r["wind_error_scale"]): r for r in rows}
    for policy in ("LloydPolicy", "random"):
        assert by[(policy, "default", 1.0)]["guarantee_void_share"] == 0.0
        # Past the model most steps have an error outside its modelled ellipse: no promise there.
        assert 0.5 < by[(policy, "default", 2.0)]["guarantee_void_share"] <= 1.0
        assert by[(policy, "none", 1.0)]["interventions_per_agent_step"] == 0.0
        for k in (1.0, 2.0):
            shielded = by[(policy, "default", k)]
            assert shielded["collision_free_episode_rate"] == 1.0 and shielded["contacts_per_1000_agent_steps"] == 0.0
    marl = json.loads((out / "marl_eval.json").read_text())
    run = marl["swarm_cov_env"]["thesis_wind|shield=default|k=2"]["LloydPolicy"]["seed_0"]
    assert run["step_0"]["step_count"] == 40 and len(run["absolute_metrics"]["collisions"]) == 2
    table = (out / "safety_eval.md").read_text()
    assert table.count("\n") == 2 + len(rows) and "| random | none | 2 |" in table


def test_generalize_reports_train_and_test_worlds(tmp_path):
    """The generalisation benchmark end to end on a tiny budget: every evaluated world is the
    family's (train: the first of the training set; test: TEST_SEEDS), per-world gaps from the
    three policies' costs, and the summary's numbers from those rows."""
    from swarm_cov_env.families import TEST_SEEDS

    generalize = load_script("generalize")
    out = tmp_path / "gen"
    report = generalize.main(["--tier", "1", "--timesteps", "2048", "--seeds", "0", "--train-worlds", "3",
                              "--eval-worlds", "4", "--horizon", "20", "--out", str(out)])
    train, test = report["per_world"]["train"], report["per_world"]["test"]
    assert [r["world"] for r in train] == [0, 1, 2]  # at most the training set
    assert [r["world"] for r in test] == list(TEST_SEEDS[:4])
    for row in train + test:
        c = {p: row[p]["final_coverage_cost"] for p in ("ppo", "lloyd", "random")}
        assert row["gap_closed"] == pytest.approx((c["random"] - c["ppo"]) / (c["random"] - c["lloyd"]))
        assert row["lloyd"]["collisions"] == 0 and row["random"]["collisions"] == 0  # shielded
    summary = report["summary"]["test"]
    assert summary["gap_closed_mean"] == pytest.approx(np.mean([r["gap_closed"] for r in test]))
    low, high = summary["gap_closed_ci95"]
    assert low <= summary["gap_closed_mean"] <= high
    assert json.loads((out / "generalize.json").read_text())["summary"]["train"]["worlds"] == 3
