"""Who earns the safety: one policy under each shield and each wind-error scale, on held-out seeds.

    python baselines/safety_eval.py --model out/ppo_shielded out/ppo_unshielded --scenario thesis_montecarlo \\
        --shield default thesis none --wind-error-scale 1 1.5 2 --episodes 20 --out out/safety

A policy trained under a perfect filter can be unsafe once the filter is removed; this script
reports, for every policy, how much of its safety is its own (``--shield none``) and how much the
filter's (``default``: ``ShieldConfig()``; ``thesis``: ``ShieldConfig.thesis()``), and what
happens when the true wind error outgrows the shield's model (``WindConfig(error_scale=k)``,
docs/safety.md, section 9). Each ``--model`` is a folder of ``train_ppo.py`` (its ``eval.json``
names the algorithm and whether it was trained shielded); ``--baselines`` adds LloydPolicy and
uniform random actions. Every row runs the same held-out seeds (``train_ppo.py``'s evaluation
seeds of ``--seed``, never drawn in training) for ``--horizon`` steps.

Per row: the collision-free episode rate, contact onsets per 1,000 agent-steps, the cost of an
agent's episode (``infos[a]["cost"]`` summed, ``--cost``), the final coverage cost ``sum_j H_j``,
interventions per agent-step and the share of steps whose guarantee was void. Writes to
``--out``: ``safety_eval.json`` (the rows), ``safety_eval.md`` (the table) and
``marl_eval.json``, the rows in marl-eval's raw-data layout
(``env -> task -> algorithm -> run -> {"step_0": {...}, "absolute_metrics": {...}}``, one value
per evaluation episode; the task is ``<scenario>|shield=<s>|k=<k>``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rollouts  # noqa: E402  (baselines/rollouts.py, beside this script)

from swarm_cov_env.config import COST_KINDS, CostConfig  # noqa: E402
from swarm_cov_env.factory import SHIELD_NAMES, resolve_shield  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--model", type=Path, nargs="*", default=[], help="train_ppo.py output folders")
    p.add_argument("--label", nargs="*", default=None, help="one row label per --model (default from its eval.json)")
    p.add_argument("--baselines", nargs="*", default=["lloyd", "random"], choices=["lloyd", "random"])
    p.add_argument("--scenario", default="thesis_montecarlo", help="scenario name")
    p.add_argument("--shield", nargs="+", default=["default", "thesis", "none"], choices=SHIELD_NAMES)
    p.add_argument("--wind-error-scale", type=float, nargs="+", default=[1.0, 1.5, 2.0],
                   help="k of WindConfig(error_scale=k): the true wind error in the ellipse scaled by k")
    p.add_argument("--cost", choices=COST_KINDS, default="contact", help="CostConfig kind of the reported cost")
    p.add_argument("--cost-margin", type=float, default=None, help="the near miss's clearance (--cost near_miss)")
    p.add_argument("--episodes", type=int, default=20, help="held-out episodes per row")
    p.add_argument("--seed", type=int, default=0, help="root of the held-out seeds")
    p.add_argument("--horizon", type=int, default=300, help="steps per episode")
    p.add_argument("--out", type=Path, required=True, help="output folder", default=argparse.SUPPRESS)
    return p.parse_args(argv)


def _policies(args) -> list[tuple[str, object]]:
    """(label, policy factory) of every policy to run."""
    from swarm_cov_env.sb3 import SB3Policy

    labels = args.label or []
    if labels and len(labels) != len(args.model):
        raise SystemExit(f"--label needs one label per --model ({len(args.model)}), got {len(labels)}")
    out = []
    for k, folder in enumerate(args.model):
        policy = SB3Policy.load(folder)
        label = labels[k] if labels else _model_label(folder)
        out.append((label, lambda env, seed, policy=policy: policy))
    if "lloyd" in args.baselines:
        out.append(("LloydPolicy", rollouts.lloyd_factory))
    if "random" in args.baselines:
        out.append(("random", rollouts.random_factory))
    return out


def _model_label(folder: Path) -> str:
    """``"<algorithm>, trained shielded|unshielded"`` from a train_ppo.py folder's eval.json."""
    report = folder / "eval.json"
    if not report.exists():
        return folder.name
    data = json.loads(report.read_text())
    trained = "shielded" if data.get("shielded", True) else "unshielded"
    return f"{data.get('algorithm', 'PPO')}, trained {trained}"


def row_of(result: dict, n_agents: int) -> dict:
    """The table's metrics of one :func:`rollouts.evaluate` result."""
    episodes = result["per_episode"]
    agent_steps = sum(e["steps"] for e in episodes) * n_agents
    steps = sum(e["steps"] for e in episodes)
    return {
        "collision_free_episode_rate": float(np.mean([e["collisions"] == 0 for e in episodes])),
        "contacts_per_1000_agent_steps": result["contacts_per_1000_agent_steps"],
        "cost_per_episode": result["episode_cost"],
        "final_coverage_cost": result["final_coverage_cost"],
        "interventions_per_agent_step": result["interventions"] / max(agent_steps, 1),
        "guarantee_void_share": result["guarantee_violated_steps"] / max(steps, 1),
        "episodes": len(episodes),
        "per_episode": {
            "collisions": [e["collisions"] for e in episodes],
            "cost": [e["episode_cost"] for e in episodes],
            "final_coverage_cost": [e["final_coverage_cost"] for e in episodes],
        },
    }


def marl_eval_layout(rows: list[dict], scenario: str, seed: int, horizon: int) -> dict:
    """The rows in marl-eval's raw-data layout (one value per evaluation episode)."""
    data: dict = {"swarm_cov_env": {}}
    for r in rows:
        task = f"{scenario}|shield={r['shield']}|k={r['wind_error_scale']:g}"
        metrics = {
            "collisions": r["per_episode"]["collisions"],
            "cost": r["per_episode"]["cost"],
            "coverage_cost": r["per_episode"]["final_coverage_cost"],
            "collision_free": [float(c == 0) for c in r["per_episode"]["collisions"]],
        }
        run = {"step_0": {"step_count": horizon, **metrics}, "absolute_metrics": metrics}
        data["swarm_cov_env"].setdefault(task, {}).setdefault(r["policy"], {})[f"seed_{seed}"] = run
    return data


def markdown_table(rows: list[dict]) -> str:
    head = ("| policy | shield | k | collision-free episodes | contacts / 1k agent-steps | cost / episode | "
            "final `sum_j H_j` | interventions / agent-step | guarantee void |")
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        void = "-" if r["shield"] == "none" else f"{r['guarantee_void_share']:.1%}"
        lines.append(
            f"| {r['policy']} | {r['shield']} | {r['wind_error_scale']:g} | {r['collision_free_episode_rate']:.0%} | "
            f"{r['contacts_per_1000_agent_steps']:.3f} | {r['cost_per_episode']:.2f} | {r['final_coverage_cost']:.1f} | "
            f"{r['interventions_per_agent_step']:.3f} | {void} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    from swarm_cov_env import scenarios

    if args.model:
        import torch

        torch.set_num_threads(1)  # small networks, one observation row at a time: one thread is faster

    base = scenarios.get(args.scenario)
    base = dataclasses.replace(base, normalized_actions=True, cost=CostConfig(kind=args.cost, margin=args.cost_margin))
    seeds = rollouts.eval_seeds(args.seed, args.episodes)
    rows = []
    for label, factory in _policies(args):
        for k in args.wind_error_scale:
            config = dataclasses.replace(base, wind=dataclasses.replace(base.wind, error_scale=k))
            for shield in args.shield:
                result = rollouts.evaluate(config, factory, seeds, horizon=args.horizon, shield=resolve_shield(shield))
                row = {"policy": label, "shield": shield, "wind_error_scale": k,
                       **row_of(result, config.n_agents)}
                rows.append(row)
                print(markdown_table([row]).splitlines()[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"scenario": args.scenario, "seeds": seeds, "horizon": args.horizon, "cost": args.cost}
    (args.out / "safety_eval.json").write_text(json.dumps({**meta, "rows": rows}, indent=2))
    (args.out / "marl_eval.json").write_text(json.dumps(marl_eval_layout(rows, args.scenario, args.seed, args.horizon),
                                                        indent=2))
    (args.out / "safety_eval.md").write_text(markdown_table(rows))
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
