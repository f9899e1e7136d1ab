"""Train PPO over several training seeds and report the gap closed with a bootstrap interval.

    python baselines/ppo_seeds.py --scenario thesis --timesteps 100000 --seeds 0 1 2 3 4 --out out/ppo_seeds

Runs ``train_ppo.py`` once per seed (default reward, default shield, unless told otherwise)
into ``OUT/seed_<s>/``, then writes:

- ``OUT/summary.json``: per seed the gap closed, the final coverage costs of PPO, LloydPolicy
  and random actions, collisions and fallbacks; over seeds the mean gap closed with a 95%
  percentile-bootstrap interval (10,000 resamples of the seeds, fixed generator), the total
  collisions and fallback steps;
- ``OUT/learning_curves.png``: the final coverage cost of the training episodes against
  agent-steps, mean over seeds with a band from the smallest to the largest seed, beside the
  evaluation's Lloyd and random levels.

The gap closed is ``(random - ppo) / (random - lloyd)`` in final coverage cost on held-out
seeds (``train_ppo.py``'s evaluation).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_ppo  # noqa: E402  (baselines/train_ppo.py, beside this script)

BOOTSTRAP_RESAMPLES = 10_000


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="thesis", help="scenario name (swarm_cov_env.scenarios.names())")
    p.add_argument("--timesteps", type=int, default=100_000, help="agent-steps per training run")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="training seeds")
    p.add_argument("--out", required=True, type=Path, help="output folder (required)", default=argparse.SUPPRESS)
    p.add_argument("--no-shield", action="store_true", help="train and evaluate without OrcaShield")
    p.add_argument("--reward", default=None, help="RewardConfig kind (default: the env's default)")
    return p.parse_args(argv)


def bootstrap_interval(values, *, level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0):
    """Percentile-bootstrap interval of the mean of ``values`` (resampling them with replacement)."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or len(values) < 2:
        raise ValueError(f"bootstrap_interval needs at least 2 values, got {values.tolist()}")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(resamples, len(values)))].mean(axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return float(low), float(high)


def summarise(reports: list[dict], curves: list[dict]) -> dict:
    """The cross-seed summary of ``train_ppo`` reports (``eval.json``) and curves (``training.json``)."""
    gaps = [r["gap_closed"] for r in reports]
    low, high = bootstrap_interval(gaps)
    return {
        "scenario": reports[0]["scenario"],
        "shielded": reports[0]["shielded"],
        "reward": reports[0]["reward"],
        "timesteps": reports[0]["timesteps"],
        "trained_timesteps": reports[0].get("trained_timesteps"),
        "seeds": [r["seed"] for r in reports],
        "gap_closed": gaps,
        "gap_closed_mean": float(np.mean(gaps)),
        "gap_closed_ci95": [low, high],
        "gap_closed_ci_method": f"percentile bootstrap of the mean over seeds, {BOOTSTRAP_RESAMPLES} resamples, seed 0",
        "ppo_final_coverage_cost": [r["ppo_final_coverage_cost"] for r in reports],
        "lloyd_final_coverage_cost": [r["lloyd_final_coverage_cost"] for r in reports],
        "random_final_coverage_cost": [r["random_final_coverage_cost"] for r in reports],
        "ppo_collisions": int(sum(r["ppo_collisions"] for r in reports)),
        "ppo_fallback_steps": int(sum(r["ppo_fallback_steps"] for r in reports)),
        "train_seconds": [r["train_seconds"] for r in reports],
        "curve_timesteps": curves[0]["timesteps"],
    }


def plot_band(summary: dict, curves: list[dict], path: Path, n_swarms: int, max_cycles: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    length = min(len(c["timesteps"]) for c in curves)
    t = np.asarray(curves[0]["timesteps"][:length])
    costs = np.array([c["final_swarm_coverage_cost"][:length] for c in curves])
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.fill_between(t, costs.min(axis=0), costs.max(axis=0), color="C1", alpha=0.25, label=f"PPO, range over {len(curves)} seeds")
    ax.plot(t, costs.mean(axis=0), color="C1", lw=2, label="PPO, mean over seeds (training episodes, sampled actions)")
    lloyd = np.mean(summary["lloyd_final_coverage_cost"]) / n_swarms
    random = np.mean(summary["random_final_coverage_cost"]) / n_swarms
    ppo = np.mean(summary["ppo_final_coverage_cost"]) / n_swarms
    ax.axhline(lloyd, color="k", ls="--", lw=1, label="LloydPolicy, evaluation")
    ax.axhline(random, color="k", ls=":", lw=1, label="random actions, evaluation")
    ax.axhline(ppo, color="C1", ls="-.", lw=1, label="PPO deterministic, evaluation (mean over seeds)")
    ax.set_xlabel("agent-steps")
    ax.set_ylabel(f"coverage cost per swarm at step {max_cycles}, mean H_j")
    lo, hi = summary["gap_closed_ci95"]
    ax.set_title(
        f"PPO on {summary['scenario']} ({'shielded' if summary['shielded'] else 'no shield'}, reward {summary['reward']}): "
        f"gap closed {summary['gap_closed_mean']:.3f} [{lo:.3f}, {hi:.3f}]",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    reports, curves = [], []
    for seed in args.seeds:
        run = ["--scenario", args.scenario, "--timesteps", str(args.timesteps), "--seed", str(seed),
               "--out", str(args.out / f"seed_{seed}"), "--no-progress"]
        if args.no_shield:
            run.append("--no-shield")
        if args.reward is not None:
            run += ["--reward", args.reward]
        print(f"== seed {seed}", flush=True)
        reports.append(train_ppo.main(run))
        curves.append(json.loads((args.out / f"seed_{seed}" / "training.json").read_text()))
    summary = summarise(reports, curves)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    from swarm_cov_env import scenarios

    plot_band(summary, curves, args.out / "learning_curves.png", scenarios.get(args.scenario).n_swarms,
              reports[0]["hyperparameters"]["max_cycles"])
    lo, hi = summary["gap_closed_ci95"]
    print(f"gap closed over seeds {summary['seeds']}: {', '.join(f'{g:.3f}' for g in summary['gap_closed'])}; "
          f"mean {summary['gap_closed_mean']:.3f}, 95% bootstrap interval [{lo:.3f}, {hi:.3f}]; "
          f"collisions {summary['ppo_collisions']}, fallback steps {summary['ppo_fallback_steps']}; wrote {args.out}")
    return summary


if __name__ == "__main__":
    main()
