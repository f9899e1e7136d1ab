"""How collisions grow when the true wind error outgrows the shield's model.

``WindConfig(error_scale=k)`` draws the true measurement error xi in the ellipse scaled by k while
the agents and the shield keep the modelled one. The guarantee covers k <= 1 only; this script
measures what happens past it, for the default and the thesis shield, under LloydPolicy and
under random proposals, in the Monte Carlo variant of Example 4.1 (drawn starts, the thesis's
wind field) with each wind error mode.

    python examples/wind_error_scale.py [--scales 1 1.5 2 3] [--worlds 32] [--steps 400]
        [--errors uniform adversarial] [--json out/wind_error_scale.json] [--plot out/wind_error_scale.png]

Prints, per row, contact onsets per 1,000 agent-steps, the share of episodes without a contact,
and the share of agent-steps whose guarantee was void (every step past k = 1: its premise fails).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np

from swarm_cov_env import scenarios
from swarm_cov_env.experiments import batched_lloyd
from swarm_cov_env.factory import SHIELD_NAMES, resolve_shield
from swarm_cov_env.vector import VectorMultiSwarmEnv


def measure(config, shield, policy: str, worlds: int, steps: int, seed: int = 0) -> dict:
    """One row: ``worlds`` episodes of ``steps`` steps in a batch."""
    venv = VectorMultiSwarmEnv(config=dataclasses.replace(config, max_cycles=steps), num_envs=worlds, shield=shield)
    obs, _ = venv.reset(seed=seed)
    n = venv.n_agents
    rng = np.random.default_rng(seed)
    high = venv.single_action_space.high
    lloyd = batched_lloyd(venv) if policy == "lloyd" else None
    onsets = np.zeros(worlds, dtype=np.int64)
    void = 0
    for _ in range(steps):
        actions = lloyd(obs) if lloyd is not None else (rng.uniform(-1, 1, (worlds, n, 2)) * high).astype(np.float32)
        obs, _, _, _, infos = venv.step(actions)
        onsets += infos["collision_onsets"].sum(axis=1)
        if shield is not None:
            void += int((~infos["shield"]["guarantee_holds"]).sum())
    agent_steps = worlds * steps * n
    return {
        "contacts_per_1000_agent_steps": 1000.0 * float(onsets.sum()) / agent_steps,
        "collision_free_episodes": float(np.mean(onsets == 0)),
        "void_share": void / agent_steps if shield is not None else None,
        "agent_steps": agent_steps,
    }


def plot_rows(rows: list[dict], path: str) -> None:
    """Contacts per 1,000 agent-steps against k, one panel per error mode, one line per shield and
    policy; k = 1 marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errors = sorted({r["error"] for r in rows}, key=[r["error"] for r in rows].index)
    fig, axes = plt.subplots(1, len(errors), figsize=(5.5 * len(errors), 4.2), sharey=True, squeeze=False)
    styles = {"lloyd": "-", "random": "--"}
    colors = {"default": "C2", "thesis": "C3", "none": "0.4"}
    for ax, error in zip(axes[0], errors):
        mine = [r for r in rows if r["error"] == error]
        for shield in sorted({r["shield"] for r in mine}, key=list(colors).index):
            for policy in sorted({r["policy"] for r in mine}):
                line = sorted((r for r in mine if r["shield"] == shield and r["policy"] == policy),
                              key=lambda r: r["error_scale"])
                ax.plot([r["error_scale"] for r in line], [r["contacts_per_1000_agent_steps"] for r in line],
                        styles.get(policy, "-"), marker="o", ms=4, color=colors.get(shield, "k"),
                        label=f"{shield} shield, {policy}" if shield != "none" else f"no shield, {policy}")
        ax.axvline(1.0, color="k", lw=0.8, ls=":", label="k = 1: the modelled ellipse (the guarantee ends here)")
        ax.set_xlabel("error scale k (true error in the ellipse scaled by k)")
        ax.set_title(f"wind error mode {error!r}", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("contact onsets per 1,000 agent-steps")
    axes[0][0].legend(fontsize=8, loc="upper right")  # the uniform panel has room above its lines
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="thesis_montecarlo_wind")
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 1.5, 2.0, 3.0])
    parser.add_argument("--errors", nargs="+", default=["uniform", "adversarial"],
                        choices=["uniform", "boundary", "adversarial"])
    parser.add_argument("--shields", nargs="+", default=["default", "thesis", "none"], choices=SHIELD_NAMES)
    parser.add_argument("--policies", nargs="+", default=["lloyd", "random"], choices=["lloyd", "random"])
    parser.add_argument("--worlds", type=int, default=32)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--json", default=None)
    parser.add_argument("--plot", default=None, help="a PNG of contacts against k")
    args = parser.parse_args()

    base = scenarios.get(args.scenario)
    rows = []
    print(f"{args.scenario}: {args.worlds} episodes of {args.steps} steps per row")
    print(f"{'error':<12} {'k':>4} {'shield':<8} {'policy':<7} {'contacts/1k':>11} {'free eps':>8} {'void':>7}")
    for error in args.errors:
        for k in args.scales:
            config = dataclasses.replace(base, wind=dataclasses.replace(base.wind, error=error, error_scale=k))
            for shield in args.shields:
                for policy in args.policies:
                    row = {"error": error, "error_scale": k, "shield": shield, "policy": policy,
                           **measure(config, resolve_shield(shield), policy, args.worlds, args.steps)}
                    rows.append(row)
                    void = "-" if row["void_share"] is None else f"{row['void_share']:.1%}"
                    print(f"{error:<12} {k:>4g} {shield:<8} {policy:<7} {row['contacts_per_1000_agent_steps']:>11.3f} "
                          f"{row['collision_free_episodes']:>8.0%} {void:>7}")
    if args.plot:
        os.makedirs(os.path.dirname(os.path.abspath(args.plot)), exist_ok=True)
        plot_rows(rows, args.plot)
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump({"scenario": args.scenario, "worlds": args.worlds, "steps": args.steps, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
