"""Thesis Example 4.1: ORCA with bounded wind-measurement uncertainty (Algorithm 2).

The wind blows 30 degrees from east at 0.05 (x + y) + 0.1; its estimate is off by an error
inside an ellipse with semi-axes 0.05 |v_d| / 2 along and 0.02 |v_d| / 2 across the wind. The
figures draw these ellipses around the agents, magnified by the factor their legend names
(``--no-ellipses`` leaves them out). Swarm 0 is the thesis's S1, swarm 1 its S2.

    python examples/example_4_1_wind.py [--out out/example_4_1] [--no-ellipses]
"""

import argparse
from pathlib import Path

from swarm_cov_env import figures, scenarios
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.experiments import run_episode
from swarm_cov_env.wind import thesis_wind

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", type=Path, default=Path("out/example_4_1"))
parser.add_argument("--ellipses", action=argparse.BooleanOptionalAction, default=True,
                    help="draw the wind-error ellipses, magnified (default: on)")
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

config = scenarios.get("thesis_wind")
recorder = figures.EpisodeRecorder()  # centroids, ellipses and interventions for the figures
result = run_episode(config, shield=ShieldConfig.thesis(), seed=0, observer=recorder)  # Algorithm 2 exactly
print(f"collisions: {result.metrics['collisions']}, min separation {result.metrics['min_separation']:.2e}")
print(f"fallback steps {result.shield_metrics['fallback_steps']}, saturated {result.shield_metrics['saturated_steps']}")
print(f"final coverage cost per swarm: {result.coverage_costs[-1].round(4)}")
title = "Example 4.1: ORCA with wind uncertainty"
figures.trajectory_panels(result, args.out / "figure_4_3.png", wind=thesis_wind, title=title, recording=recorder,
                          ellipses=args.ellipses)
figures.timeseries_plot(recorder.series(), args.out / "timeseries.png", dt=config.dt, title=title)
figures.animation(result, args.out / "example_4_1.gif", wind=thesis_wind, recording=recorder, ellipses=args.ellipses,
                  title=title)
print(f"wrote {args.out / 'figure_4_3.png'}, {args.out / 'timeseries.png'} and {args.out / 'example_4_1.gif'}")
