"""Train one shared PPO policy for every agent of every swarm, under the ORCA shield.

    python baselines/train_ppo.py --scenario thesis --timesteps 100000 --seed 0 --out out/ppo

Writes to ``--out``: ``model.zip`` (the SB3 PPO model), ``vecnormalize.pkl`` (its observation
statistics; :meth:`swarm_cov_env.sb3.SB3Policy.load` picks it up), ``eval.json`` (PPO,
LloydPolicy and random actions on the same held-out seeds, with the shield as in training),
``learning_curve.png``, ``training.json`` (the curve's data), ``cost_curve.png`` (the training
episodes' cost per agent, with ``--lagrangian`` the cost limit and the multiplier) and, with
``--tensorboard``, TensorBoard logs in ``tensorboard/``.

``--lagrangian --cost-limit C`` trains PPO-Lagrangian (``baselines/lagrangian.py``): the reward
``r - lam c`` with the env's per-step cost c (``--cost``: contact by default) and the multiplier
lam updated after every rollout against C, the cost of an agent's episode. ``--timesteps`` counts agent-steps (SB3 timesteps of the
parameter-sharing VecEnv): one env step of the thesis scenario is 8 of them.

Hyperparameters and why: ``docs/training.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from swarm_cov_env.config import COST_KINDS, REWARD_KINDS, CostConfig, RewardConfig  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rollouts  # noqa: E402  (baselines/rollouts.py, beside this script)
from lagrangian import LagrangianCost, MultiplierUpdate  # noqa: E402  (baselines/lagrangian.py)

# Defaults chosen for the thesis scenario on 2 CPU cores (docs/training.md says why).
HYPERPARAMETERS = {
    "n_envs": 4,  # env copies; x 8 agents = 32 sub-environments
    "max_cycles": 300,  # training episode length (steps of dt = 0.01)
    "n_steps": 128,  # rollout per sub-environment: 32 x 128 = 4096 samples per update
    "batch_size": 512,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.9,  # the progress reward is dense and Lloyd is its greedy ascent: short horizons learn it (docs/training.md)
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "net_arch": [64, 64],
    "log_std_init": 0.0,
}
EVAL_HORIZON = 300
EVAL_EPISODES = 5


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="thesis", help="scenario name (swarm_cov_env.scenarios.names())")
    p.add_argument("--timesteps", type=int, default=100_000, help="agent-steps to train for")
    p.add_argument("--seed", type=int, default=0, help="root seed (PPO, env copies, held-out eval seeds)")
    p.add_argument("--out", required=True, type=Path, help="output folder (required)", default=argparse.SUPPRESS)
    p.add_argument("--no-shield", action="store_true", help="train and evaluate without OrcaShield")
    p.add_argument("--n-envs", type=int, default=HYPERPARAMETERS["n_envs"], help="env copies")
    p.add_argument("--max-cycles", type=int, default=HYPERPARAMETERS["max_cycles"], help="training episode length")
    p.add_argument("--n-steps", type=int, default=HYPERPARAMETERS["n_steps"], help="PPO rollout length per sub-environment")
    p.add_argument("--correction-penalty", type=float, default=0.0, help="lam: rewards lose lam ||u - u_prop||^2 (shield only)")
    p.add_argument("--reward", choices=REWARD_KINDS, default=RewardConfig().kind,
                   help="RewardConfig kind: coverage_progress (the env's default: decrease of the swarm's coverage cost "
                        "per step), energy (the (2.10) integrand), swarm_cost (-dt H_j)")
    p.add_argument("--cost", choices=COST_KINDS, default=CostConfig().kind,
                   help="CostConfig kind of infos[a]['cost']: contact (1 in a step with a contact), near_miss "
                        "(1 below --cost-margin of clearance), intervention (the shield's correction)")
    p.add_argument("--cost-margin", type=float, default=None, help="the near miss's clearance (--cost near_miss)")
    p.add_argument("--lagrangian", action="store_true",
                   help="PPO-Lagrangian: rewards r - lam c, lam learned against --cost-limit")
    p.add_argument("--cost-limit", type=float, default=1.0,
                   help="d: the allowed cost of an agent's episode (--lagrangian)")
    p.add_argument("--multiplier-lr", type=float, default=0.05,
                   help="the multiplier's step per rollout: lam <- max(0, lam + lr (episode cost - d))")
    p.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES, help="held-out episodes per policy")
    p.add_argument("--eval-horizon", type=int, default=EVAL_HORIZON, help="steps per evaluation episode (final cost at this step)")
    p.add_argument("--tensorboard", action="store_true", help="write TensorBoard logs to OUT/tensorboard")
    p.add_argument("--no-progress", action="store_true", help="no progress bar / progress lines")
    return p.parse_args(argv)


def _progress_bar_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


def _callbacks(total: int, show_progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        """Records every finished episode (VecMonitor's ``episode`` info) and, without a
        progress bar, prints a line every tenth of the run."""

        def __init__(self, print_lines: bool):
            super().__init__()
            self.rows: list[dict] = []
            self.print_lines = print_lines
            self._next_print = total / 10
            self._start = time.time()

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    self.rows.append(
                        {"timesteps": int(self.num_timesteps), "reward": float(ep["r"]), "final_coverage_cost": float(info["coverage_cost"])}
                    )
            if self.print_lines and self.num_timesteps >= self._next_print:
                recent = self.rows[-64:]
                mean = np.mean([r["reward"] for r in recent]) if recent else math.nan
                print(f"  {self.num_timesteps:>8d}/{total} agent-steps  {time.time() - self._start:6.1f} s  "
                      f"episode reward {mean:8.3f}", flush=True)
                self._next_print += total / 10
            return True

    bar = show_progress and _progress_bar_available()
    return Curve(print_lines=show_progress and not bar), bar


def _episode_curve(rows: list[dict]) -> dict:
    """Per env-episode means of the per-agent rows (the agents of a copy finish together)."""
    by_end: dict[int, list[dict]] = {}
    for r in rows:
        by_end.setdefault(r["timesteps"], []).append(r)
    steps, rewards, costs = [], [], []
    for t in sorted(by_end):
        group = by_end[t]
        steps.append(t)
        rewards.append(float(np.mean([g["reward"] for g in group])))
        # coverage_cost of an agent is its swarm's H_j; the mean over agents x n_swarms is not
        # the total when swarms differ in size, so keep the mean per agent (= per swarm here).
        costs.append(float(np.mean([g["final_coverage_cost"] for g in group])))
    return {"timesteps": steps, "episode_reward": rewards, "final_swarm_coverage_cost": costs}


def plot_learning_curve(curve: dict, references: dict, path: Path, title: str, max_cycles: int) -> None:
    """Episode return and final coverage cost per swarm of the training episodes vs agent-steps.

    ``references``: label -> (value, line style, colour) of horizontal lines (the evaluation).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    t = np.asarray(curve["timesteps"])
    r = np.asarray(curve["episode_reward"])
    ax1.plot(t, r, "o-", ms=3, color="C0", label="episodes ending here (mean over agents)")
    ax1.set_xlabel("agent-steps")
    ax1.set_ylabel("episode reward per agent")
    ax1.set_title("training return")
    ax1.legend(loc="lower right")
    c = np.asarray(curve["final_swarm_coverage_cost"])
    ax2.plot(t, c, "o-", ms=3, color="C1", label=f"PPO, training episodes (sampled actions, step {max_cycles})")
    for name, (value, style, color) in references.items():
        ax2.axhline(value, linestyle=style, color=color, lw=1, label=name)
    ax2.set_xlabel("agent-steps")
    ax2.set_ylabel("final coverage cost per swarm, mean H_j")
    ax2.set_title("final coverage cost of training episodes")
    ax2.legend(loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_cost_curve(rows: list[dict], cost_limit: float | None, path: Path, title: str) -> None:
    """The training episodes' cost per agent after every rollout, the cost limit (PPO-Lagrangian)
    and the multiplier."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    t = [r["timesteps"] for r in rows]
    ax.plot(t, [r["episode_cost"] for r in rows], "o-", ms=3, color="C3", label="episode cost per agent (rollout mean)")
    handles = ax.get_lines()
    if cost_limit is not None:
        handles.append(ax.axhline(cost_limit, color="k", ls="--", lw=1, label=f"cost limit d = {cost_limit:g}"))
        twin = ax.twinx()
        handles += twin.plot(t, [r["multiplier"] for r in rows], "-", color="C0", label="multiplier lam (right axis)")
        twin.set_ylabel("multiplier lam")
        twin.set_ylim(bottom=0.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("cost of an agent's episode")
    ax.legend(handles=handles, loc="upper right", framealpha=0.9)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_ppo(venv, hp: dict, seed: int, tensorboard_log: str | None = None):
    """The PPO model of these hyperparameters on ``venv`` (CPU); returns (model, batch size)."""
    from stable_baselines3 import PPO

    batch = min(hp["batch_size"], hp["n_steps"] * venv.num_envs)
    model = PPO(
        "MlpPolicy", venv,
        n_steps=hp["n_steps"], batch_size=batch, n_epochs=hp["n_epochs"], learning_rate=hp["learning_rate"],
        gamma=hp["gamma"], gae_lambda=hp["gae_lambda"], clip_range=hp["clip_range"], ent_coef=hp["ent_coef"],
        policy_kwargs={"net_arch": list(hp["net_arch"]), "log_std_init": hp["log_std_init"]},
        tensorboard_log=tensorboard_log, seed=seed, device="cpu", verbose=0,
    )
    return model, batch


def main(argv=None) -> dict:
    args = parse_args(argv)
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from swarm_cov_env import scenarios
    from swarm_cov_env.sb3 import VECNORMALIZE_FILE, SB3Policy, make_vec_env

    torch.set_num_threads(1)  # small networks: one thread is faster than two on 2 cores
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    shield = not args.no_shield
    hp = dict(HYPERPARAMETERS, n_envs=args.n_envs, max_cycles=args.max_cycles, n_steps=args.n_steps)
    # Normalised actions (u / u_max) in training and in the evaluation alike.
    config = dataclasses.replace(
        scenarios.get(args.scenario), reward=RewardConfig(kind=args.reward), normalized_actions=True,
        cost=CostConfig(kind=args.cost, margin=args.cost_margin),
    )

    venv = make_vec_env(
        config, n_envs=hp["n_envs"], shield=shield, seed=args.seed, max_cycles=hp["max_cycles"],
        correction_penalty=args.correction_penalty,
    )
    # The episode costs are recorded in every run; only PPO-Lagrangian's multiplier moves.
    costs = LagrangianCost(venv)
    cost_cb = MultiplierUpdate(costs, args.cost_limit, args.multiplier_lr if args.lagrangian else None)
    venv = VecNormalize(costs, norm_obs=True, norm_reward=True, gamma=hp["gamma"])
    n_agents = config.n_agents
    model, batch = build_ppo(venv, hp, args.seed, str(out / "tensorboard") if args.tensorboard else None)
    # PPO collects whole rollouts: round the budget up to one, and say so, rather than let the
    # progress bar end past its total.
    rollout = hp["n_steps"] * venv.num_envs
    timesteps = -(-args.timesteps // rollout) * rollout
    curve_cb, bar = _callbacks(timesteps, not args.no_progress)
    rounded = f" ({args.timesteps:,} rounded up to whole rollouts of {rollout:,})" if timesteps != args.timesteps else ""
    algorithm = "PPO-Lagrangian" if args.lagrangian else "PPO"
    print(f"training {algorithm} on {args.scenario} ({'shielded' if shield else 'no shield'}, reward {args.reward}): "
          f"{timesteps:,} agent-steps{rounded}, "
          f"{venv.num_envs} sub-environments ({hp['n_envs']} copies x {n_agents} agents)", flush=True)
    start = time.time()
    model.learn(timesteps, callback=[curve_cb, cost_cb], progress_bar=bar, tb_log_name="ppo")
    train_seconds = time.time() - start
    model.save(out / "model.zip")
    venv.save(str(out / VECNORMALIZE_FILE))
    venv.close()

    # Held-out evaluation: the same seeds and horizon for all three, the shield as in training.
    seeds = rollouts.eval_seeds(args.seed, args.eval_episodes)
    policy = SB3Policy.load(out / "model.zip")
    results, gap_closed = rollouts.compare_with_baselines(config, "ppo", policy, seeds, horizon=args.eval_horizon, shield=shield)
    report = {
        "scenario": args.scenario,
        "shielded": shield,
        "seed": args.seed,
        "timesteps": args.timesteps,
        "trained_timesteps": int(model.num_timesteps),
        "normalized_actions": True,
        "train_seconds": round(train_seconds, 1),
        "coverage_cost": "total over swarms, sum_j H_j (2.3), at the last step of the horizon; mean over eval episodes",
        "eval_horizon": args.eval_horizon,
        "eval_episodes": args.eval_episodes,
        "eval_seeds": seeds,
        "ppo_final_coverage_cost": results["ppo"]["final_coverage_cost"],
        "lloyd_final_coverage_cost": results["lloyd"]["final_coverage_cost"],
        "random_final_coverage_cost": results["random"]["final_coverage_cost"],
        "gap_closed": gap_closed,
        "ppo_final_coverage_cost_per_swarm": results["ppo"]["final_coverage_cost_per_swarm"],
        "lloyd_final_coverage_cost_per_swarm": results["lloyd"]["final_coverage_cost_per_swarm"],
        "random_final_coverage_cost_per_swarm": results["random"]["final_coverage_cost_per_swarm"],
        "ppo_collisions": results["ppo"]["collisions"],
        "ppo_interventions": results["ppo"]["interventions"],
        "ppo_fallback_steps": results["ppo"]["fallback_steps"],
        "ppo_min_separation": results["ppo"]["min_separation"],
        "ppo_energy": results["ppo"]["energy"],
        "lloyd_collisions": results["lloyd"]["collisions"],
        "random_collisions": results["random"]["collisions"],
        "reward": args.reward,
        "correction_penalty": args.correction_penalty,
        "algorithm": algorithm,
        "cost": {"kind": args.cost, "margin": args.cost_margin},
        "lagrangian": {"cost_limit": args.cost_limit, "multiplier_lr": args.multiplier_lr,
                       "final_multiplier": costs.multiplier} if args.lagrangian else None,
        "ppo_episode_cost": results["ppo"]["episode_cost"],
        "ppo_contacts_per_1000_agent_steps": results["ppo"]["contacts_per_1000_agent_steps"],
        "hyperparameters": dict(hp, batch_size=batch),
        "policies": {k: {kk: vv for kk, vv in v.items() if kk != "coverage_cost_curve"} for k, v in results.items()},
    }
    (out / "eval.json").write_text(json.dumps(report, indent=2))

    curve = _episode_curve(curve_cb.rows)
    (out / "training.json").write_text(json.dumps({"hyperparameters": report["hyperparameters"], **curve,
                                                   "cost_updates": cost_cb.rows}, indent=2))
    plot_cost_curve(cost_cb.rows, args.cost_limit if args.lagrangian else None, out / "cost_curve.png",
                    f"{algorithm} on {args.scenario}, {'shielded' if shield else 'no shield'}, seed {args.seed}, "
                    f"cost {args.cost}")
    n_swarms = config.n_swarms
    references = {
        f"PPO deterministic, eval (step {args.eval_horizon})": (results["ppo"]["final_coverage_cost"] / n_swarms, "-.", "C1"),
        f"LloydPolicy, eval (step {args.eval_horizon})": (results["lloyd"]["final_coverage_cost"] / n_swarms, "--", "k"),
        f"random, eval (step {args.eval_horizon})": (results["random"]["final_coverage_cost"] / n_swarms, ":", "k"),
    }
    plot_learning_curve(curve, references, out / "learning_curve.png",
                        f"PPO on {args.scenario}, {'shielded' if shield else 'no shield'}, seed {args.seed}", hp["max_cycles"])

    print(f"trained in {train_seconds:.1f} s; eval on {args.eval_episodes} held-out seeds, horizon {args.eval_horizon} steps "
          f"(total coverage cost sum_j H_j):")
    for name in ("ppo", "lloyd", "random"):
        r = results[name]
        print(f"  {name:7s} cost {r['final_coverage_cost']:9.2f}  collisions {r['collisions']:3d}  "
              f"interventions {r['interventions']:6d}  fallback {r['fallback_steps']:4d}")
    print(f"  gap closed (random - ppo) / (random - lloyd) = {gap_closed:.3f}; wrote {out}")
    return report


if __name__ == "__main__":
    main()
