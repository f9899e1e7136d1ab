"""Train PPO with Ray RLlib under the ORCA shield: one shared module or one per swarm.

    python baselines/train_rllib.py --scenario thesis --iterations 20 --seed 0 --out out/rllib
    python baselines/train_rllib.py --policies per_swarm --num-env-runners 2 --out out/rllib_ps
    python baselines/train_rllib.py --address auto --num-env-runners 8 --out out/rllib_cluster

The env is :func:`swarm_cov_env.rllib.env_creator` (``make_env`` under the default shield,
``ParallelPettingZooEnv`` over it), trained on the coverage-progress reward as
``train_ppo.py`` is. After training, the learned modules act deterministically (the mean of
their Gaussian) on the same held-out seeds as LloydPolicy and random actions, shielded, through
the same :func:`rollouts.evaluate` as ``train_ppo.py``.

Writes to ``--out``: ``result.json`` (``iterations``, ``env_steps``, ``time_s``,
``num_env_runners``, ``policies``, ``final_coverage_cost`` of the learned policy,
``lloyd_final_coverage_cost``, ``random_final_coverage_cost``, ``collisions`` in the held-out
evaluation, the training's shield counters, the per-iteration curve) and
``learning_curve.png``. How to run it on a cluster: ``docs/distributed.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rollouts  # noqa: E402  (baselines/rollouts.py, beside this script)

# Per iteration: 512 env steps = 4096 agent-steps of the thesis scenario, as one PPO update of
# train_ppo.py (docs/training.md).
HYPERPARAMETERS = {
    "max_cycles": 300,
    "train_batch_size": 512,  # env steps per iteration
    "minibatch_size": 512,
    "num_epochs": 10,
    "lr": 3e-4,
    "gamma": 0.9,  # as train_ppo.py: the progress reward is dense, Lloyd its greedy ascent (docs/training.md)
    "lambda_": 0.95,
    "fcnet_hiddens": (64, 64),
}
# The same held-out evaluation as train_ppo.py: 5 episodes of 300 steps.
EVAL_EPISODES = 5
EVAL_HORIZON = 300


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="thesis", help="scenario name (swarm_cov_env.scenarios.names())")
    p.add_argument("--policies", choices=("shared", "per_swarm"), default="shared",
                   help="one module for every agent, or one module per swarm")
    p.add_argument("--iterations", type=int, default=20, help="training iterations")
    p.add_argument("--num-env-runners", type=int, default=1, help="remote env runners (0: sample in this process)")
    p.add_argument("--seed", type=int, default=0, help="RLlib seed and root of the held-out eval seeds")
    p.add_argument("--out", required=True, type=Path, help="output folder (required)", default=argparse.SUPPRESS)
    p.add_argument("--address", default=None,
                   help="join an existing Ray cluster ('auto' or HOST:PORT; default: $RAY_ADDRESS, else a local Ray)")
    p.add_argument("--train-batch-size", type=int, default=HYPERPARAMETERS["train_batch_size"], help="env steps per iteration")
    p.add_argument("--max-cycles", type=int, default=HYPERPARAMETERS["max_cycles"], help="training episode length")
    p.add_argument("--num-epochs", type=int, default=HYPERPARAMETERS["num_epochs"], help="PPO epochs per iteration")
    p.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES, help="held-out episodes per policy")
    p.add_argument("--eval-horizon", type=int, default=EVAL_HORIZON, help="steps per evaluation episode")
    return p.parse_args(argv)


class RLlibPolicy:
    """Learned RLlib modules as a dict policy (obs dict -> action dict), like LloydPolicy.

    Each agent's module (``mapping_fn``) acts with the mean of its Gaussian, clipped to the
    action box; agents of one module are predicted in one batch.
    """

    def __init__(self, modules: dict, mapping_fn, action_low: float, action_high: float):
        self.modules = modules
        self.mapping_fn = mapping_fn
        self.low, self.high = action_low, action_high

    def __call__(self, observations: dict) -> dict:
        import torch

        groups: dict[str, list[str]] = {}
        for a in observations:
            groups.setdefault(self.mapping_fn(a), []).append(a)
        actions = {}
        for module_id, agents in groups.items():
            obs = torch.as_tensor(np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents]))
            with torch.no_grad():
                inputs = self.modules[module_id].forward_inference({"obs": obs})["action_dist_inputs"].numpy()
            mean = inputs[:, : inputs.shape[1] // 2]  # DiagGaussian: means, then log stds
            for a, u in zip(agents, np.clip(mean, self.low, self.high).astype(np.float32)):
                actions[a] = u
        return actions


def plot_learning_curve(curve: dict, references: dict, path: Path, title: str) -> None:
    """Mean training episode return per agent vs env steps, and the held-out costs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(curve["env_steps"], curve["episode_return_per_agent"], "o-", ms=3, color="C0")
    ax1.set_xlabel("env steps sampled")
    ax1.set_ylabel("episode return per agent (coverage progress)")
    ax1.set_title("training return")
    names = list(references)
    values = [references[n] for n in names]
    ax2.bar(names, values, color=["C1", "k", "0.6"][: len(names)])
    for i, v in enumerate(values):
        ax2.text(i, v, f"{v:.1f}", ha="center", va="bottom")
    ax2.set_ylabel("final coverage cost, sum_j H_j (held-out mean)")
    ax2.set_title("held-out evaluation, shielded")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    args = parse_args(argv)
    import ray
    import torch

    from swarm_cov_env import make_env, scenarios
    from swarm_cov_env.rllib import ppo_config

    torch.set_num_threads(1)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    # The env_creator normalises actions (u / u_max) by default: evaluate in the same units.
    config = dataclasses.replace(scenarios.get(args.scenario), normalized_actions=True)
    hp = dict(HYPERPARAMETERS, max_cycles=args.max_cycles, train_batch_size=args.train_batch_size, num_epochs=args.num_epochs)
    # The env's default reward is the coverage progress; the default shield.
    env_config = {"scenario": args.scenario, "max_cycles": hp["max_cycles"], "shield": True}

    if not ray.is_initialized():
        if args.address is None and not os.environ.get("RAY_ADDRESS"):
            # A local Ray: one CPU per env runner, at least the machine's cores.
            ray.init(address="local", num_cpus=max(os.cpu_count() or 1, args.num_env_runners), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=args.address, log_to_driver=False)
    algo_config = ppo_config(
        env_config, policies=args.policies, num_env_runners=args.num_env_runners, seed=args.seed,
        train_batch_size=hp["train_batch_size"], minibatch_size=min(hp["minibatch_size"], hp["train_batch_size"]), num_epochs=hp["num_epochs"],
        lr=hp["lr"], gamma=hp["gamma"], lambda_=hp["lambda_"], fcnet_hiddens=hp["fcnet_hiddens"],
    )
    print(f"training RLlib PPO on {args.scenario} (shielded, policies={args.policies}): {args.iterations} iterations of "
          f"{hp['train_batch_size']} env steps, {args.num_env_runners} env runner(s)", flush=True)
    started = time.time()
    algo = algo_config.build_algo()
    build_s = time.time() - started
    curve = {"iteration": [], "env_steps": [], "episode_return_per_agent": [], "time_s": [], "sample_s": [], "learner_s": []}
    n_agents = config.n_agents
    result = {}
    train_start = time.time()
    for i in range(args.iterations):
        result = algo.train()
        runners = result["env_runners"]
        ret = runners.get("episode_return_mean", math.nan)
        curve["iteration"].append(i + 1)
        curve["env_steps"].append(int(runners["num_env_steps_sampled_lifetime"]))
        curve["episode_return_per_agent"].append(float(ret) / n_agents if ret == ret else math.nan)
        curve["time_s"].append(round(time.time() - train_start, 2))
        timers = result.get("timers", {})  # RLlib's (smoothed) timers: sampling, learner update
        curve["sample_s"].append(round(float(timers.get("env_runner_sampling_timer", math.nan)), 3))
        curve["learner_s"].append(round(float(timers.get("learner_update_timer", math.nan)), 3))
        print(f"  iteration {i + 1:3d}  env steps {curve['env_steps'][-1]:7d}  {curve['time_s'][-1]:7.1f} s  "
              f"episode return per agent {curve['episode_return_per_agent'][-1]:8.3f}", flush=True)
    train_s = time.time() - train_start
    shield_training = {k: (float(v) if k == "min_separation" else int(v))
                       for k, v in result.get("env_runners", {}).get("shield", {}).items()}

    modules = {m: algo.get_module(m) for m in algo_config.policies}
    probe = make_env(config, True)
    box = probe.action_space(probe.possible_agents[0])  # multi_agent_spec checked that they agree per module
    probe.close()
    policy = RLlibPolicy(modules, algo_config.policy_mapping_fn, float(box.low.min()), float(box.high.max()))
    algo.stop()

    seeds = rollouts.eval_seeds(args.seed, args.eval_episodes)
    results, gap_closed = rollouts.compare_with_baselines(config, "rllib", policy, seeds, horizon=args.eval_horizon, shield=True)
    report = {
        "scenario": args.scenario,
        "shielded": True,
        "seed": args.seed,
        "policies": args.policies,
        "num_env_runners": args.num_env_runners,
        "iterations": args.iterations,
        "env_steps": curve["env_steps"][-1] if curve["env_steps"] else 0,
        "agent_steps": (curve["env_steps"][-1] if curve["env_steps"] else 0) * n_agents,
        "time_s": round(train_s, 2),
        "time_per_iteration_s": round(train_s / max(args.iterations, 1), 3),
        "build_s": round(build_s, 2),
        "coverage_cost": "total over swarms, sum_j H_j (2.3), at the last step of the horizon; mean over eval episodes",
        "eval_horizon": args.eval_horizon,
        "eval_seeds": seeds,
        "final_coverage_cost": results["rllib"]["final_coverage_cost"],
        "lloyd_final_coverage_cost": results["lloyd"]["final_coverage_cost"],
        "random_final_coverage_cost": results["random"]["final_coverage_cost"],
        "gap_closed": gap_closed,
        "collisions": results["rllib"]["collisions"],
        "interventions": results["rllib"]["interventions"],
        "fallback_steps": results["rllib"]["fallback_steps"],
        "min_separation": results["rllib"]["min_separation"],
        "lloyd_collisions": results["lloyd"]["collisions"],
        "random_collisions": results["random"]["collisions"],
        "training_shield": shield_training,
        "hyperparameters": {k: list(v) if isinstance(v, tuple) else v for k, v in hp.items()},
        "curve": curve,
    }
    (out / "result.json").write_text(json.dumps(report, indent=2))
    references = {
        f"RLlib PPO ({args.policies})": results["rllib"]["final_coverage_cost"],
        "LloydPolicy": results["lloyd"]["final_coverage_cost"],
        "random": results["random"]["final_coverage_cost"],
    }
    plot_learning_curve(curve, references, out / "learning_curve.png",
                        f"RLlib PPO on {args.scenario}, shielded, {args.policies}, {args.num_env_runners} env runner(s), seed {args.seed}")
    print(f"trained {args.iterations} iterations in {train_s:.1f} s; eval on {len(seeds)} held-out seeds, "
          f"horizon {args.eval_horizon} (total coverage cost sum_j H_j):")
    for name in ("rllib", "lloyd", "random"):
        r = results[name]
        print(f"  {name:7s} cost {r['final_coverage_cost']:9.2f}  collisions {r['collisions']:3d}  "
              f"interventions {r['interventions']:6d}  fallback {r['fallback_steps']:4d}")
    print(f"  gap closed (random - rllib) / (random - lloyd) = {gap_closed:.3f}; wrote {out}")
    return report


if __name__ == "__main__":
    main()
