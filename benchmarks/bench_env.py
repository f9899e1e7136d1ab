"""Env step rate: the thesis scenario (8 agents, unshielded and shielded) beside PettingZoo's MPE
simple_spread_v3 with N=8, measured in the same run on the same machine.

    pip install -e ".[bench]"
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
    from swarm_cov_env.wrappers import OrcaShield

    rows = []
    rows.append(("swarm_cov_env thesis (8 agents, no shield)", steps_per_second(lambda: msc.parallel_env("thesis", max_cycles=1000), args.steps)))
    rows.append(("swarm_cov_env thesis_wind (8 agents, no shield)", steps_per_second(lambda: msc.parallel_env("thesis_wind", max_cycles=1000), args.steps)))
    rows.append(("swarm_cov_env thesis + OrcaShield", steps_per_second(lambda: OrcaShield(msc.parallel_env("thesis", max_cycles=1000)), args.steps)))
    rows.append(("swarm_cov_env thesis_wind + OrcaShield", steps_per_second(lambda: OrcaShield(msc.parallel_env("thesis_wind", max_cycles=1000)), args.steps)))
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        try:
            from pettingzoo.mpe import simple_spread_v3
        except ImportError:
            simple_spread_v3 = None
    if simple_spread_v3 is not None:
        mpe = steps_per_second(lambda: simple_spread_v3.parallel_env(N=8, max_cycles=1000, continuous_actions=True), args.steps)
        rows.append(("MPE simple_spread_v3 (N=8, continuous)", mpe))
    else:
        mpe = None
        print("MPE not installed (pip install mpe2): no peer measured")

    print(f"machine: {describe_machine()}")
    print(f"{'env':<52} {'steps/s':>10} {'vs MPE':>8}")
    for name, rate in rows:
        ratio = f"{rate / mpe:7.1f}x" if mpe else "   n/a"
        print(f"{name:<52} {rate:10.0f} {ratio}")


if __name__ == "__main__":
    main()
