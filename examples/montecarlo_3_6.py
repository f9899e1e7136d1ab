"""Thesis section 3.6: 100 repetitions from random starts, with and without the shield.

Swarm 0 (the thesis's S1) starts are drawn from [(1,0),(6,0),(2.5,6),(0,4)] and swarm 1 (S2)
starts from [(0,6),(8,5),(5,8),(2.5,6)], each intersected with the area, at least r_A + r_B apart
and one radius from the boundary. Repetition seeds come from one root seed, so the numbers do not
depend on --workers. Writes Figure 3.10 (the starts) and, per shield setting, the outcomes
(collisions, final cost, settle time) as distributions.

    python examples/montecarlo_3_6.py [--reps 100] [--workers 2] [--wind] [--out out/montecarlo]
"""

import argparse
import json
from pathlib import Path

import numpy as np

from swarm_cov_env import figures, scenarios
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.experiments import monte_carlo

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--reps", type=int, default=100)
parser.add_argument("--workers", type=int, default=2)
parser.add_argument("--wind", action="store_true", help="the Example 4.1 wind (thesis_montecarlo_wind)")
parser.add_argument("--out", type=Path, default=Path("out/montecarlo"))
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

config = scenarios.get("thesis_montecarlo_wind" if args.wind else "thesis_montecarlo")
for shield in (ShieldConfig.thesis(), None):  # the thesis's shield, and none
    report = monte_carlo(config, args.reps, shield=shield, workers=args.workers, progress=True)
    tag = "shield" if shield else "no_shield"
    (args.out / f"{config.name}_{tag}.json").write_text(json.dumps(report, indent=2))
    swarm_ids = np.repeat(np.arange(config.n_swarms), [s.n_agents for s in config.swarms])
    figures.montecarlo_plot(report, config.area, swarm_ids, args.out / f"{config.name}_{tag}.png",
                            regions=[s.start_region for s in config.swarms], dt=config.dt)
    print(f"{tag}: collisions {report['collisions']} in {report['collision_episodes']} of {report['reps']} episodes, "
          f"min separation {report['min_separation']:.2e}, fallback steps {report['fallback_steps']}, "
          f"mean final coverage cost {np.round(report['mean_final_coverage_cost'], 4)}")
    print(f"  wrote {args.out / f'{config.name}_{tag}.json'} and {args.out / f'{config.name}_{tag}.png'}")
starts = np.array([row["start_positions"] for row in report["per_rep"]])
figures.start_positions_plot(config.area, starts, swarm_ids, args.out / "figure_3_10.png",
                             regions=[s.start_region for s in config.swarms])
print(f"wrote {args.out / 'figure_3_10.png'}")
