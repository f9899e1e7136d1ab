"""The generalisation benchmark: PPO trained on a scenario family's training worlds, evaluated on
held-out worlds it never saw.

    python baselines/generalize.py --tier 1 --timesteps 300000 --seeds 0 1 --out out/generalize/tier1

For each training seed: one shared PPO policy (``baselines/train_ppo.py``'s hyperparameters,
shielded, normalised actions) is trained on the family's first ``--train-worlds`` worlds
(``family(tier, worlds=range(N))``: each training episode one of them, as Procgen's
``num_levels``); then PPO, LloydPolicy and uniform random actions each play one shielded episode of
``--horizon`` steps in every one of ``--eval-worlds`` TRAIN worlds (the first of the training
set, all of it if it is smaller) and of ``--eval-worlds`` TEST worlds (``swarm_cov_env.families.TEST_SEEDS``, never drawn in
training). In each world the gap closed is ``(random - ppo) / (random - lloyd)`` of the final
total coverage cost ``sum_j H_j``; the report gives its mean over worlds (and seeds) with a 95 %
percentile-bootstrap interval over the (seed, world) pairs, the pooled gap of the mean costs,
and the collisions (contact onsets) and guarantee-void agent-steps of each policy under the
shield, for both splits, so the train-test gap is visible.

Writes ``generalize.json`` (every number, per world) and prints the table of
``docs/training.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rollouts  # noqa: E402  (baselines/rollouts.py)
import train_ppo  # noqa: E402  (the hyperparameters and the model)
from ppo_seeds import bootstrap_interval  # noqa: E402

from swarm_cov_env.families import TEST_SEEDS, TIERS, family  # noqa: E402

POLICIES = ("ppo", "lloyd", "random")
SPLITS = ("train", "test")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--tier", type=int, choices=TIERS, required=True, help="the scenario family's tier")
    p.add_argument("--timesteps", type=int, default=300_000, help="agent-steps of training per seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds")
    p.add_argument("--train-worlds", type=int, default=200, help="worlds in the training set (seeds 0..N-1)")
    p.add_argument("--eval-worlds", type=int, default=100,
                   help="worlds evaluated per split (the train split: at most --train-worlds of them)")
    p.add_argument("--horizon", type=int, default=300, help="steps per training and evaluation episode")
    p.add_argument("--out", required=True, type=Path, help="output folder", default=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if not 1 <= args.eval_worlds <= len(TEST_SEEDS):
        p.error(f"--eval-worlds must be in 1..{len(TEST_SEEDS)}")
    if args.train_worlds < 1:
        p.error("--train-worlds must be >= 1")
    return args


def train(tier: int, train_worlds: int, timesteps: int, seed: int, horizon: int, out: Path) -> dict:
    """PPO on the family's first ``train_worlds`` worlds, shielded; saves the model in ``out``."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from swarm_cov_env.sb3 import VECNORMALIZE_FILE, make_vec_env

    torch.set_num_threads(1)
    hp = dict(train_ppo.HYPERPARAMETERS, max_cycles=horizon)
    fam = family(tier, worlds=range(train_worlds), max_cycles=horizon)
    venv = VecNormalize(make_vec_env(fam, n_envs=hp["n_envs"], shield=True, seed=seed), norm_obs=True, norm_reward=True,
                        gamma=hp["gamma"])
    model, batch = train_ppo.build_ppo(venv, hp, seed)
    rollout = hp["n_steps"] * venv.num_envs
    total = -(-timesteps // rollout) * rollout
    start = time.time()
    model.learn(total)
    seconds = time.time() - start
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    venv.save(str(out / VECNORMALIZE_FILE))
    venv.close()
    return {"trained_timesteps": int(model.num_timesteps), "train_seconds": round(seconds, 1),
            "hyperparameters": dict(hp, batch_size=batch)}


def evaluate_worlds(tier: int, world_seeds, policy, horizon: int) -> list[dict]:
    """Every policy's one shielded episode in each world (the world's seed also seeds its episode)."""
    factories = {"ppo": lambda env, s: policy, "lloyd": rollouts.lloyd_factory, "random": rollouts.random_factory}
    fam = family(tier, max_cycles=horizon)
    rows = []
    for s in world_seeds:
        config = fam.draw(int(s))
        row = {"world": int(s)}
        for name in POLICIES:
            r = rollouts.evaluate(config, factories[name], [int(s)], horizon=horizon, shield=True)
            row[name] = {k: r[k] for k in ("final_coverage_cost", "collisions", "guarantee_violated_steps",
                                          "fallback_steps", "saturated_steps")}
        gap = row["random"]["final_coverage_cost"] - row["lloyd"]["final_coverage_cost"]
        closed = row["random"]["final_coverage_cost"] - row["ppo"]["final_coverage_cost"]
        row["gap_closed"] = closed / gap if gap > 0 else float("nan")
        rows.append(row)
    return rows


def summarise(rows: list[dict], n_agents: int, horizon: int) -> dict:
    """Mean per-world gap closed with its bootstrap interval, the pooled gap, the mean costs and
    each policy's collisions and void agent-steps, over the rows of one split."""
    gaps = np.array([r["gap_closed"] for r in rows], float)
    finite = gaps[np.isfinite(gaps)]
    low, high = bootstrap_interval(finite)
    mean_cost = {p: float(np.mean([r[p]["final_coverage_cost"] for r in rows])) for p in POLICIES}
    pooled = (mean_cost["random"] - mean_cost["ppo"]) / (mean_cost["random"] - mean_cost["lloyd"])
    agent_steps = len(rows) * horizon * n_agents
    return {
        "worlds": len(rows),
        "gap_closed_mean": float(finite.mean()),
        "gap_closed_ci95": [low, high],
        "worlds_without_a_gap": int(len(gaps) - len(finite)),
        "pooled_gap_closed": float(pooled),
        "mean_final_coverage_cost": mean_cost,
        "collisions": {p: int(sum(r[p]["collisions"] for r in rows)) for p in POLICIES},
        "guarantee_violated_steps": {p: int(sum(r[p]["guarantee_violated_steps"] for r in rows)) for p in POLICIES},
        "agent_steps_per_policy": agent_steps,
    }


def format_table(report: dict) -> str:
    lines = [f"| split | worlds | gap closed, mean [95 % CI] | pooled gap | sum H_j: PPO / Lloyd / random | "
             f"collisions PPO / Lloyd / random |", "|---|---|---|---|---|---|"]
    for split in SPLITS:
        s = report["summary"][split]
        c, k = s["mean_final_coverage_cost"], s["collisions"]
        lo, hi = s["gap_closed_ci95"]
        lines.append(f"| {split} | {s['worlds'] // len(report['seeds'])} x {len(report['seeds'])} seeds | {s['gap_closed_mean']:.3f} "
                     f"[{lo:.3f}, {hi:.3f}] | {s['pooled_gap_closed']:.3f} | {c['ppo']:.2f} / {c['lloyd']:.2f} / "
                     f"{c['random']:.2f} | {k['ppo']} / {k['lloyd']} / {k['random']} |")
    gap = report["summary"]["train"]["gap_closed_mean"] - report["summary"]["test"]["gap_closed_mean"]
    lines.append(f"\ngeneralisation gap (train - test, mean gap closed): {gap:+.3f}")
    return "\n".join(lines)


def main(argv=None) -> dict:
    args = parse_args(argv)
    from swarm_cov_env.sb3 import SB3Policy

    args.out.mkdir(parents=True, exist_ok=True)
    n_agents = family(args.tier).n_agents
    per_split = {split: [] for split in SPLITS}
    runs = []
    for seed in args.seeds:
        folder = args.out / f"seed_{seed}"
        print(f"== tier {args.tier}, seed {seed}: training on {args.train_worlds} worlds, {args.timesteps:,} agent-steps",
              flush=True)
        run = train(args.tier, args.train_worlds, args.timesteps, seed, args.horizon, folder)
        policy = SB3Policy.load(folder / "model.zip")
        worlds = {"train": range(min(args.eval_worlds, args.train_worlds)), "test": TEST_SEEDS[: args.eval_worlds]}
        for split in SPLITS:
            rows = evaluate_worlds(args.tier, worlds[split], policy, args.horizon)
            for r in rows:
                r["seed"] = seed
            per_split[split] += rows
        runs.append(dict(run, seed=seed))
        print(f"   trained in {run['train_seconds']} s", flush=True)
    report = {
        "tier": args.tier, "seeds": args.seeds, "timesteps": args.timesteps, "train_worlds": args.train_worlds,
        "eval_worlds": args.eval_worlds, "horizon": args.horizon, "shielded": True,
        "coverage_cost": "total over swarms, sum_j H_j (2.3), at the last step of the horizon",
        "gap_closed": "(random - ppo) / (random - lloyd) per world; 95 % CI: percentile bootstrap over (seed, world)",
        "runs": runs,
        "summary": {split: summarise(per_split[split], n_agents, args.horizon) for split in SPLITS},
        "per_world": per_split,
    }
    (args.out / "generalize.json").write_text(json.dumps(report, indent=2))
    print(format_table(report))
    return report


if __name__ == "__main__":
    main()
