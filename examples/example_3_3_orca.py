"""Thesis Example 3.3: the same two swarms under the ORCA shield (Algorithm 1).

Swarms are numbered from 0 as in the agent names: swarm 0 is the thesis's S1, swarm 1 its S2.

    python examples/example_3_3_orca.py [--out out/example_3_3]
"""

import argparse
from pathlib import Path

from swarm_cov_env import figures, scenarios
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.experiments import run_episode

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", type=Path, default=Path("out/example_3_3"))
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

config = scenarios.get("thesis")
recorder = figures.EpisodeRecorder()  # centroids and the shield's interventions for the figures
shielded = run_episode(config, shield=ShieldConfig.thesis(), seed=0, observer=recorder)  # LloydPolicy, thesis shield
unshielded = run_episode(config, shield=False, seed=0)    # Example 3.1, for comparison
print(f"collisions: {shielded.metrics['collisions']}, min separation {shielded.metrics['min_separation']:.2e}")
print(f"interventions {shielded.shield_metrics['interventions']}, fallback steps {shielded.shield_metrics['fallback_steps']}")
for j in range(2):
    a, b = shielded.coverage_costs[-1, j], unshielded.coverage_costs[-1, j]
    print(f"swarm {j} final coverage cost {a:.4f} (Example 3.1: {b:.4f}, {100 * (a - b) / b:+.2f}%)")
figures.trajectory_panels(shielded, args.out / "figure_3_11.png", title="Example 3.3: ORCA", recording=recorder)
figures.speed_plot(shielded, args.out / "figure_3_12.png", agent="swarm0_1", dt=config.dt)
figures.timeseries_plot(recorder.series(), args.out / "timeseries.png", dt=config.dt, title="Example 3.3: ORCA")
print(f"wrote {args.out / 'figure_3_11.png'}, {args.out / 'figure_3_12.png'} and {args.out / 'timeseries.png'}")
