"""Compare a saved SB3 model with LloydPolicy and random actions, with and without the shield.

    python baselines/evaluate.py --model out/ppo --scenario thesis --episodes 5 --out out/ppo/eval
    python baselines/evaluate.py --model out/ppo --scenario thesis --mixed --out out/ppo/eval

Every policy runs on the same seeds for the same horizon (one episode per seed), once under
:class:`~swarm_cov_env.wrappers.OrcaShield` and once without it. ``--mixed`` adds the thesis's
non-cooperative setting: one swarm driven by the learned policy, the other by LloydPolicy, both
under the shield (and the swap). Swarms are numbered from 0 as in the agent names (``swarm 0``
is the thesis's S1): a row ``mixed: swarm 0 PPO, swarm 1 Lloyd, shield`` has swarm 0 learned.
Prints a table (clearances in scientific notation); writes ``evaluation.json`` and
``evaluation.png`` (total coverage cost over time, collisions, interventions, fallback rate and
energy sum ||u||^2 dt) to ``--out``.

The model is anything :meth:`swarm_cov_env.sb3.SB3Policy.load` reads: a ``model.zip`` (PPO by
default, ``--algorithm`` for others) or the folder holding it, with its ``vecnormalize.pkl``
if there is one. Without ``--model`` only LloydPolicy and random actions are run.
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

def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--model", type=Path, default=None, help="model.zip or the folder holding it")
    p.add_argument("--algorithm", default="PPO", help="the SB3 class that saved the model")
    p.add_argument("--scenario", default="thesis", help="scenario name")
    p.add_argument("--episodes", type=int, default=5, help="episodes per policy (when --seeds is not given)")
    p.add_argument("--seeds", type=int, nargs="*", default=None,
                   help="explicit episode seeds; default: the held-out seeds of train_ppo.py for --seed")
    p.add_argument("--seed", type=int, default=0, help="root seed of the default held-out seeds")
    p.add_argument("--horizon", type=int, default=300, help="steps per episode; the final cost is at this step")
    p.add_argument("--mixed", action="store_true", help="also: learned policy for one swarm vs LloydPolicy for the other, shielded")
    p.add_argument("--stochastic", action="store_true", help="sample the learned policy's actions instead of its mode")
    p.add_argument("--out", type=Path, default=None, help="folder for evaluation.json and evaluation.png")
    return p.parse_args(argv)


def _entries(args, config, policy):
    """(label, policy factory, shield, swarm roles) for every run."""
    entries = []
    for shield in (True, False):
        tag = "shield" if shield else "no shield"
        if policy is not None:
            entries.append((f"PPO, {tag}", lambda env, s: policy, shield))
        entries.append((f"Lloyd, {tag}", rollouts.lloyd_factory, shield))
        entries.append((f"random, {tag}", rollouts.random_factory, shield))
    if args.mixed and policy is not None:
        from swarm_cov_env.policies import LloydPolicy

        for learned in range(config.n_swarms):
            others = ", ".join(f"swarm {j} Lloyd" for j in range(config.n_swarms) if j != learned)
            label = f"mixed: swarm {learned} PPO, {others}, shield"

            def factory(env, s, learned=learned):
                return rollouts.MixedPolicy(env, {learned: policy}, default=LloydPolicy(env))

            entries.append((label, factory, True))
    return entries


def print_table(rows: dict) -> None:
    width = max(len(k) for k in rows) + 2
    header = f"{'policy':{width}s}{'cost (sum H_j)':>15s}{'per swarm 0/1/..':>22s}{'collisions':>11s}{'min sep':>11s}{'interv.':>9s}{'fallback':>9s}{'energy':>9s}"
    print(header)
    print("-" * len(header))
    for label, r in rows.items():
        per = "/".join(f"{c:.1f}" for c in r["final_coverage_cost_per_swarm"])
        print(f"{label:{width}s}{r['final_coverage_cost']:15.2f}{per:>22s}{r['collisions']:11d}{r['min_separation']:11.2e}"
              f"{r['interventions']:9d}{r['fallback_rate']:9.4f}{r['energy']:9.2f}")


def plot(rows: dict, path: Path, title: str, dt: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(rows)
    fig = plt.figure(figsize=(14, 8))
    grid = fig.add_gridspec(2, 3)
    ax = fig.add_subplot(grid[0, :2])
    for i, label in enumerate(labels):
        curve = np.asarray(rows[label]["coverage_cost_curve"])
        style = "-" if "no shield" not in label else "--"
        ax.plot(np.arange(len(curve)) * dt, curve, style, color=f"C{i % 10}", label=label)
    ax.set_xlabel("time t (steps x dt)")
    ax.set_ylabel("total coverage cost sum_j H_j")
    ax.set_title("coverage cost over time (mean over episodes)")
    ax.legend(fontsize=7, ncol=2)
    panels = (
        ("collisions", "collisions (total over episodes)", grid[0, 2], True),
        ("interventions", "shield interventions (agent-steps)", grid[1, 0], True),
        ("fallback_rate", "shield fallback rate (per agent-step)", grid[1, 1], False),
        ("energy", "energy sum ||u||^2 dt (mean per episode)", grid[1, 2], False),
    )
    y = np.arange(len(labels))
    for key, name, slot, labelled in panels:
        axb = fig.add_subplot(slot)
        values = [rows[k][key] for k in labels]
        axb.barh(y, values, color=[f"C{i % 10}" for i in range(len(labels))])
        axb.set_yticks(y, labels if labelled else [""] * len(labels), fontsize=8)
        axb.invert_yaxis()
        axb.set_title(name, fontsize=9)
        if not any(values):
            axb.text(0.5, 0.5, "all zero", transform=axb.transAxes, ha="center", va="center", color="0.4")
            axb.set_xlim(0, 1)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    args = parse_args(argv)
    from swarm_cov_env import scenarios

    # Models trained through make_vec_env act in normalised units (u / u_max): evaluate in them.
    config = dataclasses.replace(scenarios.get(args.scenario), normalized_actions=True)
    policy = None
    if args.model is not None:
        import torch

        from swarm_cov_env.sb3 import SB3Policy

        torch.set_num_threads(1)
        import stable_baselines3

        algorithm = getattr(stable_baselines3, args.algorithm)
        policy = SB3Policy.load(args.model, algorithm=algorithm, deterministic=not args.stochastic)
    seeds = list(args.seeds) if args.seeds else rollouts.eval_seeds(args.seed, args.episodes)
    rows = {}
    for label, factory, shield in _entries(args, config, policy):
        rows[label] = rollouts.evaluate(config, factory, seeds, horizon=args.horizon, shield=shield)
    print(f"{args.scenario}: {len(seeds)} episodes of {args.horizon} steps, seeds {seeds}")
    print_table(rows)
    report = {
        "scenario": args.scenario,
        "model": str(args.model) if args.model else None,
        "horizon": args.horizon,
        "seeds": seeds,
        "coverage_cost": "total over swarms, sum_j H_j (2.3), at the last step; mean over episodes",
        "results": rows,
    }
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "evaluation.json").write_text(json.dumps(report, indent=2))
        plot(rows, args.out / "evaluation.png", f"{args.scenario}: {len(seeds)} episodes, {args.horizon} steps", config.dt)
        print(f"wrote {args.out / 'evaluation.json'} and {args.out / 'evaluation.png'}")
    return report


if __name__ == "__main__":
    main()
