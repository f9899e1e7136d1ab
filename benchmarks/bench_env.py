"""Env step rate: the thesis scenarios (8 agents: bare, the thesis's shield, the default shield)
beside MPE's simple_spread with N=8 (mpe2's simple_spread_v4; mpe2 1.2 has no v3; the old
pettingzoo.mpe v3 where pettingzoo still ships it), in the same run on the same machine.
Actions are uniform random in the action Box.

    pip install -e ".[bench]"          # mpe2==1.2.0, which brings pygame-ce
    python benchmarks/bench_env.py [--steps 20000]

Prints a table and the machine; the numbers go into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import describe_machine  # noqa: E402  (benchmarks/_common.py, beside this script)



def steps_per_second(make_env, steps: int, repeats: int = 3) -> float:
    """Best of ``repeats`` runs of ``steps`` env.step calls with pre-sampled actions (resets excluded)."""
    env = make_env()
    rng = np.random.default_rng(0)
    agents = list(env.possible_agents)
    spaces = {a: env.action_space(a) for a in agents}
    actions = [
        {a: rng.uniform(spaces[a].low, spaces[a].high).astype(spaces[a].dtype) for a in agents} for _ in range(256)
    ]
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        elapsed, done = 0.0, 0
        while done < steps:
            start = time.perf_counter()
            k = 0
            while env.agents and done < steps:
                env.step(actions[k % 256])
                k += 1
                done += 1
            elapsed += time.perf_counter() - start
            env.reset()
        best = max(best, steps / elapsed)
    env.close()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    args = parser.parse_args()

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.config import ShieldConfig
    from swarm_cov_env.wrappers import OrcaShield

    rows = []
    for scenario in ("thesis", "thesis_wind"):
        rows.append((f"swarm_cov_env {scenario} (8 agents, no shield)",
                     steps_per_second(lambda: msc.parallel_env(scenario, max_cycles=1000), args.steps)))
        rows.append((f"swarm_cov_env {scenario} + OrcaShield(ShieldConfig.thesis())",
                     steps_per_second(lambda: OrcaShield(msc.parallel_env(scenario, max_cycles=1000), ShieldConfig.thesis()), args.steps)))
        rows.append((f"swarm_cov_env {scenario} + OrcaShield() (default)",
                     steps_per_second(lambda: OrcaShield(msc.parallel_env(scenario, max_cycles=1000)), args.steps)))
    spread, name = None, None
    for module, version in (("mpe2", "simple_spread_v4"), ("pettingzoo.mpe", "simple_spread_v3")):
        try:
            spread = getattr(__import__(module, fromlist=[version]), version)
            name = f"MPE {version} (N=8, continuous)"
            break
        except (ImportError, AttributeError):
            continue
    if spread is not None:
        mpe = steps_per_second(lambda: spread.parallel_env(N=8, max_cycles=1000, continuous_actions=True), args.steps)
        rows.append((name, mpe))
    else:
        mpe = None
        print("MPE not installed (pip install -e '.[bench]'): no peer measured")

    print(f"machine: {describe_machine()}")
    print(f"{'env':<62} {'steps/s':>10} {'vs MPE':>8}")
    for label, rate in rows:
        ratio = f"{rate / mpe:7.1f}x" if mpe else "   n/a"
        print(f"{label:<62} {rate:10.0f} {ratio}")


if __name__ == "__main__":
    main()
