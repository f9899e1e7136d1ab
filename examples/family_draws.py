"""A few draws of each scenario family tier, as the env starts them (docs/scenarios.md's figure).

    python examples/family_draws.py [--out docs/img/families.png] [--draws 4]

Row k shows tier k's worlds 0, 1, ... (``family(k).draw(s)``, started by ``reset(seed=s)``): the
area in the family's box, the agents at their drawn starts with their own swarm's Voronoi cells,
the wind (arrows) and the density (grey, its means as diamonds).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.core.render import draw_world
from swarm_cov_env.families import BOX, TIERS, family
from swarm_cov_env.geometry import polygon_area


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/families.png"))
    parser.add_argument("--draws", type=int, default=4)
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(TIERS), args.draws, figsize=(3.4 * args.draws, 3.6 * len(TIERS)), squeeze=False)
    frame = np.array([[BOX[0], BOX[0]], [BOX[1], BOX[1]]])
    for row, tier in enumerate(TIERS):
        env = msc.parallel_env(family=family(tier))
        for col in range(args.draws):
            env.reset(seed=col)
            world = env.world
            ax = axes[row, col]
            wind = None if world.is_calm else (lambda p, w=world: w.wind_at(p, 0.0))
            draw_world(ax, world.area, world.positions, world.radii, world.swarm_ids, wind=wind,
                       centroids=world.cell_centroids, density=world.density_now, frame=frame)
            speed = float(np.linalg.norm(world.true_wind[0]))
            share = float(np.sum(np.pi * world.radii ** 2) / polygon_area(world.area))
            ax.set_title(f"tier {tier}, world {col}: area {polygon_area(world.area):.0f}, wind {speed:.2f},\n"
                         f"discs cover {100 * share:.0f} %, r = {'/'.join(f'{r:.2f}' for r in np.unique(world.radii))}",
                         fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("")
            ax.set_ylabel("")
    fig.suptitle("Scenario families: worlds 0-3 of tiers 0, 1, 2 at their first step "
                 "(grey: density; arrows: wind; +: cell centroids)", fontsize=11)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
