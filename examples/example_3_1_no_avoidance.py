"""Thesis Example 3.1: two swarms cover the same area with no collision avoidance.

Each swarm's Voronoi partition uses only its own agents, so both swarms converge to the same
centroidal configuration and agents of different swarms end on (nearly) the same points.
Swarms are numbered from 0 as in the agent names: swarm 0 is the thesis's S1, swarm 1 its S2.

    python examples/example_3_1_no_avoidance.py [--out out/example_3_1]
"""

import argparse
from pathlib import Path

import numpy as np

from swarm_cov_env import figures, scenarios
from swarm_cov_env.experiments import run_episode

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", type=Path, default=Path("out/example_3_1"))
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

recorder = figures.EpisodeRecorder()  # centroids and collisions for the figures
result = run_episode(scenarios.get("thesis"), shield=False, seed=0, observer=recorder)
final = result.trajectory[-1]
pairing = np.linalg.norm(final[:4, None] - final[None, 4:], axis=-1).min(axis=1)
print(f"collisions: {result.metrics['collisions']}, min separation {result.metrics['min_separation']:.3e}")
print(f"distance from each swarm 0 agent to the nearest swarm 1 agent at the end: "
      f"{np.array2string(pairing, formatter={'float_kind': '{:.1e}'.format})}")
print(f"final coverage cost per swarm: {np.round(result.coverage_costs[-1], 4)}")
figures.trajectory_panels(result, args.out / "figure_3_1.png", title="Example 3.1: no collision avoidance",
                          recording=recorder)
figures.timeseries_plot(recorder.series(), args.out / "timeseries.png", dt=scenarios.get("thesis").dt, title="Example 3.1")
print(f"wrote {args.out / 'figure_3_1.png'} and {args.out / 'timeseries.png'}")
