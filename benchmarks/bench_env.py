"""Env step rate: the thesis scenarios (8 agents: bare, the thesis's shield, the default shield)
and the tier-1 scenario family (a new world at every reset; its step rate against
thesis_wind's, and what a reset costs) beside MPE's simple_spread with N=8 (mpe2's simple_spread_v4; mpe2 1.2 has no v3; the old
pettingzoo.mpe v3 where pettingzoo still ships it), in the same run on the same machine.
Actions are uniform random in the action Box.

    pip install -e ".[bench]"          # mpe2==1.2.0, which brings pygame-ce
    python benchmarks/bench_env.py [--steps 40000] [--rounds 10]

Every env is built once and stepped in ``--rounds`` rounds of ``steps / rounds`` steps each,
the envs taking turns within a round (the order rotates from round to round), each episode
carried on from round to round and reset only when it ends (resets are not timed). A round's
ratio compares each env with MPE in that round, so that a slower or faster stretch of a shared
machine hits both; the table gives the median rate and the median ratio over the rounds, with
the ratios' range. Ten rounds by default: a round of this env is a fifth of a second against five
seconds of MPE, so a burst of load on a shared host moves single rounds by 10-20 %, and five
rounds left the median with that noise. Prints the machine; the numbers go into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _common import describe_machine  # noqa: E402  (benchmarks/_common.py, beside this script)


class TimedEnv:
    """One env with 256 pre-sampled action dicts, stepped chunk by chunk."""

    def __init__(self, label: str, make_env):
        self.label = label
        self.env = make_env()
        rng = np.random.default_rng(0)
        agents = list(self.env.possible_agents)
        spaces = {a: self.env.action_space(a) for a in agents}
        self.actions = [
            {a: rng.uniform(spaces[a].low, spaces[a].high).astype(spaces[a].dtype) for a in agents}
            for _ in range(256)
        ]
        self.env.reset(seed=0)
        self.k = 0

    def steps_per_second(self, steps: int) -> float:
        """``steps`` env.step calls, resets (at episode ends) excluded from the time."""
        env, elapsed, done = self.env, 0.0, 0
        while done < steps:
            if not env.agents:
                env.reset()
            start = time.perf_counter()
            while env.agents and done < steps:
                env.step(self.actions[self.k % 256])
                self.k += 1
                done += 1
            elapsed += time.perf_counter() - start
        return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40000, help="steps of each env in all")
    parser.add_argument("--rounds", type=int, default=10)
    args = parser.parse_args()

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.config import ShieldConfig
    from swarm_cov_env.wrappers import OrcaShield

    timed = []
    for scenario in ("thesis", "thesis_wind"):
        timed.append(TimedEnv(f"swarm_cov_env {scenario} (8 agents, no shield)",
                              lambda: msc.parallel_env(scenario, max_cycles=1000)))
        timed.append(TimedEnv(f"swarm_cov_env {scenario} + OrcaShield(ShieldConfig.thesis())",
                              lambda: OrcaShield(msc.parallel_env(scenario, max_cycles=1000), ShieldConfig.thesis())))
        timed.append(TimedEnv(f"swarm_cov_env {scenario} + OrcaShield() (default)",
                              lambda: OrcaShield(msc.parallel_env(scenario, max_cycles=1000))))
    # A scenario family's env (a new world at every reset) beside the fixed thesis_wind env.
    families = {}
    for shielded in (False, True):
        label = f"swarm_cov_env tier1 family{' + OrcaShield() (default)' if shielded else ' (8 agents, no shield)'}"
        timed.append(TimedEnv(label, lambda s=shielded: (OrcaShield if s else (lambda e: e))(
            msc.parallel_env("tier1", max_cycles=1000))))
        families[label] = timed[5 if shielded else 3].label  # thesis_wind's row of the same shield
    mpe = None
    for module, version in (("mpe2", "simple_spread_v4"), ("pettingzoo.mpe", "simple_spread_v3")):
        try:
            spread = getattr(__import__(module, fromlist=[version]), version)
        except (ImportError, AttributeError):
            continue
        mpe = TimedEnv(f"MPE {version} (N=8, continuous)",
                       lambda: spread.parallel_env(N=8, max_cycles=1000, continuous_actions=True))
        timed.append(mpe)
        break
    if mpe is None:
        print("MPE not installed (pip install -e '.[bench]'): no peer measured")

    chunk = max(1, args.steps // args.rounds)
    for t in timed:  # load the compiled kernels, warm the caches
        t.steps_per_second(min(chunk, 200))
    rates = {t.label: [] for t in timed}
    for r in range(args.rounds):
        shift = r % len(timed)
        for t in timed[shift:] + timed[:shift]:
            rates[t.label].append(t.steps_per_second(chunk))
    for t in timed:
        t.env.close()

    print(f"machine: {describe_machine()}")
    print(f"{args.rounds} rounds of {chunk} steps per env; medians over the rounds")
    print(f"{'env':<62} {'steps/s':>10} {'vs MPE':>8} {'(range)':>15}")
    for t in timed:
        rate = statistics.median(rates[t.label])
        if mpe is None:
            print(f"{t.label:<62} {rate:10.0f}      n/a")
            continue
        ratios = [a / b for a, b in zip(rates[t.label], rates[mpe.label])]
        spread_txt = f"({min(ratios):.1f}-{max(ratios):.1f})"
        print(f"{t.label:<62} {rate:10.0f} {statistics.median(ratios):7.1f}x {spread_txt:>15}")
    for label, fixed in families.items():
        ratios = [a / b for a, b in zip(rates[label], rates[fixed])]
        print(f"{label} / {fixed}: {statistics.median(ratios):.2f}x (range {min(ratios):.2f}-{max(ratios):.2f})")
    for name in ("thesis_wind", "tier1"):  # what a reset costs (a family's draws a new world)
        env = OrcaShield(msc.parallel_env(name, max_cycles=1000))
        env.reset(seed=0)
        start = time.perf_counter()
        for k in range(100):
            env.reset(seed=k)
        print(f"reset of {name} + OrcaShield(): {1e3 * (time.perf_counter() - start) / 100:.2f} ms")


if __name__ == "__main__":
    main()
