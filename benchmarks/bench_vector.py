"""Batched worlds against the single env: agent-steps per second of
:class:`swarm_cov_env.vector.VectorMultiSwarmEnv` at B = 1, 16, 256, 1024 beside the single-env
loop (``msc.parallel_env`` under ``OrcaShield``), measured in the same run, and the memory per
batched world.

    python benchmarks/bench_vector.py [--scenario thesis_wind] [--policy lloyd|random]
                                      [--shield default|thesis|none] [--rounds 3] [--profile]

One core: the step has no parallel code (``NUMBA_NUM_THREADS=1`` is set). Each round measures
every configuration once, in turn (single env, then each B), so that a load change on a shared
machine hits all of them alike; the table shows the median over the rounds and the spread
(min-max), per wall second and per CPU second of the process (which other processes' time
slices do not inflate). Only ``step`` is timed: the policy's actions are computed outside the
timer. Every world plays the same part of an episode in every configuration: in each round
each runner is reset (seed = the round) and steps ``--steps`` times; the single env and B = 1
do that for ``--episodes`` seeds, so that the states (and so the work, jams and repairs
included) are alike.

Policies: ``lloyd`` is the thesis's controller (:class:`~swarm_cov_env.policies.LloydPolicy`,
batched over the observations with the same function); it never needs the shield's joint
repair in the thesis scenarios. ``random`` is uniform random actions in the action box, drawn
afresh every step: where the agents jam, the default shield's joint repair (Python around
compiled parts and the compiled solver, about 0.1 ms per repaired world-step, the same in both)
runs; the table reports the share of world-steps that needed it.

``--profile`` splits the batched step at B = 256 into its parts (shield first pass, joint
repair, world step, observations, the rest in Python), in CPU time.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import statistics
import time
import tracemalloc

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _common import describe_machine  # noqa: E402  (benchmarks/_common.py, beside this script)

from swarm_cov_env import multiswarm_coverage_v0 as msc  # noqa: E402
from swarm_cov_env import scenarios  # noqa: E402
from swarm_cov_env.factory import SHIELD_NAMES, resolve_shield  # noqa: E402
from swarm_cov_env.experiments import batched_lloyd  # noqa: E402  (LloydPolicy over a batch)
from swarm_cov_env.policies import LloydPolicy  # noqa: E402
from swarm_cov_env.vector import VectorMultiSwarmEnv  # noqa: E402
from swarm_cov_env.wrappers import OrcaShield  # noqa: E402


class SingleRunner:
    """The single-env loop: one ``msc.parallel_env`` (under OrcaShield), dict actions."""

    def __init__(self, config, shield, policy, seed=0):
        env = msc.parallel_env(config=config)
        self.env = env if shield is None else OrcaShield(env, shield)
        self.agents = self.env.possible_agents
        self.obs, _ = self.env.reset(seed=seed)
        self.repaired = 0
        if policy == "lloyd":
            lloyd = LloydPolicy(self.env)
            self.act = lambda obs: lloyd(obs)
        else:
            rng = np.random.default_rng(seed)
            high = np.stack([self.env.action_space(a).high for a in self.agents])
            self.act = lambda obs: dict(zip(self.agents,
                                            (rng.uniform(-1.0, 1.0, high.shape) * high).astype(np.float32)))

    def reset(self, seed: int) -> None:
        self.obs, _ = self.env.reset(seed=seed)

    def run(self, steps: int) -> tuple[float, float]:
        """(wall, CPU) seconds spent in env.step (and resets) over ``steps`` steps."""
        env, elapsed, cpu = self.env, 0.0, 0.0
        for _ in range(steps):
            actions = self.act(self.obs)
            c0, t0 = time.process_time(), time.perf_counter()
            if not env.agents:
                self.obs, _ = env.reset()
            else:
                self.obs, _, _, _, infos = env.step(actions)
            elapsed += time.perf_counter() - t0
            cpu += time.process_time() - c0
            if env.agents and "shield" in infos[self.agents[0]]:
                self.repaired += any(infos[a]["shield"]["repaired"] for a in self.agents)
        return elapsed, cpu


class BatchRunner:
    """One VectorMultiSwarmEnv of B worlds under the same policy."""

    def __init__(self, config, shield, policy, num_envs, seed=0):
        self.venv = VectorMultiSwarmEnv(config=config, num_envs=num_envs, shield=shield)
        self.obs, _ = self.venv.reset(seed=seed)
        self.repaired = 0
        if policy == "lloyd":
            self.act = batched_lloyd(self.venv)
        else:
            rng = np.random.default_rng(seed)
            high = self.venv.single_action_space.high
            self.act = lambda obs: (rng.uniform(-1.0, 1.0, (num_envs, *high.shape)) * high).astype(np.float32)

    def reset(self, seed: int) -> None:
        self.obs, _ = self.venv.reset(seed=seed)

    def run(self, steps: int) -> tuple[float, float]:
        """(wall, CPU) seconds spent in step over ``steps`` steps."""
        elapsed, cpu = 0.0, 0.0
        for _ in range(steps):
            actions = self.act(self.obs)
            c0, t0 = time.process_time(), time.perf_counter()
            self.obs, _, _, _, infos = self.venv.step(actions)
            elapsed += time.perf_counter() - t0
            cpu += time.process_time() - c0
            if "shield" in infos:
                self.repaired += int(infos["shield"]["repaired"].any(axis=1).sum())
        return elapsed, cpu


def memory_per_world(config, shield, sizes=(16, 1024)) -> float:
    """Bytes per world held by a batch after reset and one step (its state, its generators and the
    step's returned arrays), from tracemalloc: (mem(B_large) - mem(B_small)) / (B_large - B_small)."""
    held = []
    for B in sizes:
        gc.collect()
        tracemalloc.start()
        venv = VectorMultiSwarmEnv(config=config, num_envs=B, shield=shield)
        venv.reset(seed=0)
        out = venv.step(np.zeros((B, venv.n_agents, 2), np.float32))
        held.append(tracemalloc.get_traced_memory()[0])
        tracemalloc.stop()
        del venv, out
    return (held[1] - held[0]) / (sizes[1] - sizes[0])


def profile(config, shield, policy, num_envs=256, steps=40) -> dict:
    """CPU microseconds per world-step in each part of the batched step (the compiled step and
    the Python repair seam timed by wrapping them), after 100 untimed steps."""
    from swarm_cov_env.core import batch as batch_module
    from swarm_cov_env.shield.plan import ShieldPlan

    runner = BatchRunner(config, shield, policy, num_envs)
    runner.run(100)
    names = ("the compiled step (every stage of every world)", "deferred repairs (Python, Clarabel)")
    parts = dict.fromkeys(names, 0.0)
    originals = (batch_module.kernel.step_worlds, ShieldPlan.repair)

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            c0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                parts[name] += time.process_time() - c0
        return wrapper

    batch_module.kernel.step_worlds, ShieldPlan.repair = (timed(name, fn) for name, fn in zip(names, originals))
    try:
        total = runner.run(steps)[1]
    finally:
        batch_module.kernel.step_worlds, ShieldPlan.repair = originals
    parts["Python rest (checks, resets, infos)"] = total - sum(parts.values())
    return {k: v * 1e6 / (steps * num_envs) for k, v in parts.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="thesis_wind")
    parser.add_argument("--policy", choices=("lloyd", "random"), default="lloyd")
    parser.add_argument("--shield", choices=SHIELD_NAMES, default="default")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 256, 1024])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=150, help="steps of each world from its reset, per round")
    parser.add_argument("--episodes", type=int, default=8, help="episodes per round for the single env and B = 1")
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()

    config = dataclasses.replace(scenarios.get(args.scenario), max_cycles=1000)
    shield = resolve_shield(args.shield)
    n = config.n_agents
    runners = {"single env": SingleRunner(config, shield, args.policy)}
    for B in args.sizes:
        runners[f"B = {B}"] = BatchRunner(config, shield, args.policy, B)
    for r in runners.values():  # compile and warm up
        r.run(3)
        r.repaired = 0
    rates = {name: [] for name in runners}  # agent-steps per wall second
    cpu_rates = {name: [] for name in runners}  # agent-steps per CPU second of this process
    steps_done = dict.fromkeys(runners, 0)
    for k in range(args.rounds):
        for name, r in runners.items():
            B = 1 if name == "single env" else r.venv.num_envs
            episodes = args.episodes if B == 1 else 1
            wall = cpu = 0.0
            for e in range(episodes):
                r.reset(seed=1000 * k + e)
                w, c = r.run(args.steps)
                wall, cpu = wall + w, cpu + c
            work = episodes * args.steps * B
            rates[name].append(work * n / wall)
            cpu_rates[name].append(work * n / max(cpu, 1e-9))
            steps_done[name] += work

    print(f"machine: {describe_machine()}; load average {os.getloadavg()[0]:.1f} at the end")
    print(f"scenario {args.scenario}, shield {args.shield}, policy {args.policy}, steps 1-{args.steps} of each "
          f"episode; median of {args.rounds} interleaved rounds (min-max)")
    single = statistics.median(rates["single env"])
    single_cpu = statistics.median(cpu_rates["single env"])
    print(f"{'':<11} {'agent-steps/s':>13} {'(min-max)':>21} {'vs single':>9} | {'per CPU-s':>10} {'vs single':>9} "
          f"| {'repaired':>8}")
    for name, values in rates.items():
        med, cpu_med = statistics.median(values), statistics.median(cpu_rates[name])
        share = runners[name].repaired / max(steps_done[name], 1)
        print(f"{name:<11} {med:>13,.0f} {f'({min(values):,.0f}-{max(values):,.0f})':>21} {med / single:>8.1f}x | "
              f"{cpu_med:>10,.0f} {cpu_med / single_cpu:>8.1f}x | {share:>8.1%}")
    print("(per CPU-s: agent-steps per second of this process's CPU time, which time-slicing by other "
          "processes does not inflate; repaired: share of world-steps with a joint repair)")
    per_world = memory_per_world(config, shield)
    print(f"memory per batched world (tracemalloc, B = 1024 vs 16): {per_world / 1024:.1f} kB")
    if args.profile:
        print("profile at B = 256, steps 101-140, CPU microseconds per world-step:")
        for part, micros in profile(config, shield, args.policy).items():
            print(f"  {part:<38} {micros:8.2f}")


if __name__ == "__main__":
    main()
