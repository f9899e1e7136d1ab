"""PPO against PPO-Lagrangian, the same budget and seeds: contacts and coverage on held-out seeds.

    python baselines/lagrangian_seeds.py --scenario thesis_montecarlo --timesteps 1000000 --seeds 0 1 2 \\
        --no-shield --out out/lagrangian

Runs ``train_ppo.py`` per seed twice, plain and with ``--lagrangian`` (``--cost-limit``,
``--multiplier-lr``), into ``OUT/ppo/seed_<s>/`` and ``OUT/lagrangian/seed_<s>/``, then writes
``OUT/summary.json`` (per method and seed: contact onsets per 1,000 agent-steps, the cost of an
agent's episode, the final coverage cost ``sum_j H_j`` and the gap closed on the held-out
evaluation; means over seeds with 95 % percentile-bootstrap intervals) and
``OUT/cost_curves.png``: the training episodes' cost per agent of both methods against
agent-steps, the cost limit drawn, and the multiplier of every seed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_ppo  # noqa: E402  (baselines/train_ppo.py, beside this script)
from ppo_seeds import bootstrap_interval  # noqa: E402

METRICS = ("ppo_contacts_per_1000_agent_steps", "ppo_episode_cost", "ppo_final_coverage_cost", "gap_closed")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="thesis_montecarlo", help="scenario name")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="agent-steps per training run")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument("--no-shield", action="store_true", help="train and evaluate without OrcaShield")
    p.add_argument("--cost-limit", type=float, default=1.0, help="d of PPO-Lagrangian")
    p.add_argument("--multiplier-lr", type=float, default=0.05, help="the multiplier's step per rollout")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out episodes per run")
    p.add_argument("--out", required=True, type=Path, help="output folder (required)", default=argparse.SUPPRESS)
    return p.parse_args(argv)


def summarise(reports: dict) -> dict:
    """Per method, every metric per seed with its mean and bootstrap interval."""
    out = {}
    for method, runs in reports.items():
        entry = {"seeds": [r["seed"] for r in runs]}
        for key in METRICS:
            values = [float(r[key]) for r in runs]
            entry[key] = values
            entry[f"{key}_mean"] = float(np.mean(values))
            entry[f"{key}_ci95"] = list(bootstrap_interval(values)) if len(values) > 1 else None
        entry["final_multiplier"] = [r["lagrangian"]["final_multiplier"] for r in runs] if runs[0]["lagrangian"] else None
        out[method] = entry
    return out


def plot_cost_curves(curves: dict, cost_limit: float, path: Path, title: str) -> None:
    """Left: the training episodes' cost per agent (a 5-update moving mean; thin: each seed, bold:
    their mean) of both methods and the cost limit; right: PPO-Lagrangian's multiplier per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def smooth(values):
        values = np.asarray(values, dtype=float)
        return np.convolve(values, np.ones(5) / 5, mode="same") if len(values) >= 5 else values

    fig, (ax, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    for method, color, name in (("ppo", "C0", "PPO"), ("lagrangian", "C3", "PPO-Lagrangian")):
        length = min(len(rows) for rows in curves[method])
        t = np.array([r["timesteps"] for r in curves[method][0][:length]])
        per_seed = np.array([smooth([r["episode_cost"] for r in rows[:length]]) for rows in curves[method]])
        for line in per_seed:
            ax.plot(t, line, color=color, lw=0.8, alpha=0.35)
        ax.plot(t, per_seed.mean(axis=0), color=color, lw=2.2, label=f"{name}: mean of {len(per_seed)} seeds")
        if method == "lagrangian":
            for k, rows in enumerate(curves[method]):
                right.plot([r["timesteps"] for r in rows], [r["multiplier"] for r in rows], color=color,
                           ls=("-", "--", ":", "-.")[k % 4], lw=1.5, label=f"seed {k}")
    ax.axhline(cost_limit, color="k", ls="--", lw=1, label=f"cost limit d = {cost_limit:g}")
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("cost of an agent's training episode (5-update mean)")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right")
    ax.set_title("training episodes' cost (sampled actions; thin lines: seeds)", fontsize=10)
    right.set_xlabel("agent-steps")
    right.set_ylabel("multiplier lam")
    right.set_title("PPO-Lagrangian's multiplier", fontsize=10)
    right.legend(loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    reports: dict = {"ppo": [], "lagrangian": []}
    curves: dict = {"ppo": [], "lagrangian": []}
    for seed in args.seeds:
        for method in ("ppo", "lagrangian"):
            folder = args.out / method / f"seed_{seed}"
            run = ["--scenario", args.scenario, "--timesteps", str(args.timesteps), "--seed", str(seed),
                   "--eval-episodes", str(args.eval_episodes), "--out", str(folder), "--no-progress"]
            if args.no_shield:
                run.append("--no-shield")
            if method == "lagrangian":
                run += ["--lagrangian", "--cost-limit", str(args.cost_limit), "--multiplier-lr", str(args.multiplier_lr)]
            print(f"== {method}, seed {seed}", flush=True)
            reports[method].append(train_ppo.main(run))
            curves[method].append(json.loads((folder / "training.json").read_text())["cost_updates"])
    summary = {"scenario": args.scenario, "shielded": not args.no_shield, "timesteps": args.timesteps,
               "cost_limit": args.cost_limit, "multiplier_lr": args.multiplier_lr, **summarise(reports)}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_cost_curves(curves, args.cost_limit, args.out / "cost_curves.png",
                     f"PPO and PPO-Lagrangian on {args.scenario}, {'shielded' if not args.no_shield else 'no shield'}, "
                     f"{args.timesteps:,} agent-steps, seeds {args.seeds}")
    for method in ("ppo", "lagrangian"):
        s = summary[method]
        print(f"{method:>10}: contacts/1k agent-steps {s['ppo_contacts_per_1000_agent_steps_mean']:.3f}, "
              f"episode cost {s['ppo_episode_cost_mean']:.2f}, final coverage cost {s['ppo_final_coverage_cost_mean']:.1f}, "
              f"gap closed {s['gap_closed_mean']:.3f}")
    print(f"wrote {args.out}")
    return summary


if __name__ == "__main__":
    main()
