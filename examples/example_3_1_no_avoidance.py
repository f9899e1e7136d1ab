"""Thesis Example 3.1: two swarms cover the same area with no collision avoidance.

Each swarm's Voronoi partition uses only its own agents, so both swarms converge to the same
centroidal configuration and agents of different swarms end on (nearly) the same points.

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

result = run_episode(scenarios.get("thesis"), shield=False, seed=0)
final = result.trajectory[-1]
pairing = np.linalg.norm(final[:4, None] - final[None, 4:], axis=-1).min(axis=1)
print(f"collisions: {result.metrics['collisions']}, min separation {result.metrics['min_separation']:.4f}")
print(f"distance from each S1 agent to the nearest S2 agent at the end: {np.array2string(pairing, precision=2)}")
print(f"final coverage cost per swarm: {np.round(result.coverage_costs[-1], 4)}")
figures.trajectory_panels(result, args.out / "figure_3_1.png", title="Example 3.1: no collision avoidance")
print(f"wrote {args.out / 'figure_3_1.png'}")
