"""A moving density: LloydPolicy tracks two drifting Gaussian bumps (beyond the thesis).

The thesis's area and swarms (Example 3.1's starts, under the default shield), the density
``0.1 + two Gaussian bumps`` whose means move at 0.3 and 0.2 per time unit and bounce off the
area's edges, for 30 time units. Two runs: LloydPolicy all along, and LloydPolicy that stops at
t = 3 (its agents hold where they settled on the density of that moment). The figure shows each
swarm's coverage cost H_j(t) (2.3) in both runs, and the world at the end of the tracking run.

    python examples/moving_density.py [--out docs/img/moving_density.png] [--json FILE] [--steps 3000]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.geometry import GaussianMixtureDensity
from swarm_cov_env.policies import LloydPolicy
from swarm_cov_env.wrappers import OrcaShield

HOLD_FROM = 300  # steps: the second run stops tracking at t = 3


def moving_config(steps: int):
    density = GaussianMixtureDensity(
        weights=[14.0, 10.0], means=[[2.5, 2.0], [5.5, 5.0]],
        covariances=[np.diag([0.8, 0.5]), np.diag([0.5, 0.9])], base=0.1,
        velocities=[[0.24, 0.18], [-0.12, 0.16]],
    )
    return scenarios.get("thesis").replace(density=density, max_cycles=steps, name="thesis_moving_density")


def run(config, hold_from: int | None):
    """H_j(t) (steps + 1, N), the means over time and the env at the end."""
    env = OrcaShield(msc.parallel_env(config=config, render_mode="rgb_array"))
    policy = LloydPolicy(env)
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    costs, means = [base.coverage_costs.copy()], [base.world.density_means.copy()]
    collisions = 0
    while env.agents:
        if hold_from is not None and base.num_steps >= hold_from:
            actions = {a: np.zeros(2, np.float32) for a in env.agents}
        else:
            actions = policy(obs)
        obs, _, _, _, infos = env.step(actions)
        collisions += sum(info["collision_onsets"] for info in infos.values())
        costs.append(base.coverage_costs.copy())
        means.append(base.world.density_means.copy())
    return np.array(costs), np.array(means), collisions, env


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/moving_density.png"))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    config = moving_config(args.steps)
    tracking, means, collisions, env = run(config, None)
    holding, _, _, _ = run(config, HOLD_FROM)
    t = np.arange(len(tracking)) * config.dt
    late = t >= 5.0
    summary = {
        "steps": args.steps, "dt": config.dt, "collisions": int(collisions),
        "H_start": tracking[0].tolist(),
        "H_tracking_max_after_t5": tracking[late].max(axis=0).tolist(),
        "H_tracking_min_after_t5": tracking[late].min(axis=0).tolist(),
        "H_holding_max_after_t5": holding[late].max(axis=0).tolist(),
        "mean_path_length": float(np.linalg.norm(np.diff(means, axis=0), axis=2).sum(axis=0).max()),
    }
    print(json.dumps(summary, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = env.render()
    fig, (ax, right) = plt.subplots(1, 2, figsize=(14, 5.2), gridspec_kw={"width_ratios": [1.0, 1.25]})
    for j in range(tracking.shape[1]):
        color = f"C{3 if j == 0 else 0}"
        ax.plot(t, tracking[:, j], color=color, lw=1.6, label=f"swarm {j} (S{j + 1}): LloydPolicy, tracking")
        ax.plot(t, holding[:, j], color=color, lw=1.2, ls="--", label=f"swarm {j} (S{j + 1}): stops at t = {HOLD_FROM * config.dt:g}")
    ax.axvline(HOLD_FROM * config.dt, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("time t")
    ax.set_ylabel("coverage cost H_j(t) (2.3)")
    ax.set_yscale("log")
    ax.set_title("Two Gaussian bumps drifting at 0.3 and 0.2, bouncing off the area's edges\n"
                 f"(thesis area and starts, default shield; {collisions} collisions)", fontsize=10)
    ax.legend(fontsize=8)
    right.imshow(frame)
    right.set_axis_off()
    right.set_title(f"tracking run at t = {t[-1]:g} (grey: the density, diamonds: its means)", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
