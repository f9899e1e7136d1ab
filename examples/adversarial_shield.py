"""Adversarial check of the shield: random convex areas, three unequal swarms, worst-case wind
errors, and policies that attack (full thrust at the nearest rival) or act at random.

Counts collisions (continuous check) with and without OrcaShield, collisions in steps where
neither agent of the pair reported fallback or saturation (the guarantee says: none), and the
fallback rate. The same setup runs in tests/test_wrappers.py.

    python examples/adversarial_shield.py [--areas 8] [--steps 300]
"""

import argparse

import numpy as np
from scipy.spatial import ConvexHull

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.config import EnvConfig, SwarmConfig, WindConfig
from swarm_cov_env.wrappers import OrcaShield


def random_convex_area(rng):
    while True:
        pts = rng.uniform(0, 10, size=(12, 2))
        hull = ConvexHull(pts)
        if hull.volume > 45:
            return tuple(map(tuple, pts[hull.vertices]))


def world(rng, steps):
    return EnvConfig(
        area=random_convex_area(rng),
        swarms=(SwarmConfig(2, radius=0.3), SwarmConfig(3, radius=0.2), SwarmConfig(5, radius=0.25)),
        wind=WindConfig(field="thesis", error="adversarial"),
        max_cycles=steps,
        name="adversarial",
    )


def attack(base):
    def policy(observations):
        x, s = base.positions, base.swarm_ids
        d = np.linalg.norm(x[:, None] - x[None], axis=-1)
        d[s[:, None] == s[None]] = np.inf
        j = d.argmin(axis=1)
        g = (x[j] - x) / np.maximum(d[np.arange(len(x)), j], 1e-12)[:, None]
        return {a: (0.999 * base.max_thrusts[i] * g[i]).astype(np.float32) for i, a in enumerate(base.possible_agents)}
    return policy


def random_actions(seed):
    rng = np.random.default_rng(seed)
    return lambda obs: {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in obs}


def run(env, policy, seed):
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    guarded = fallback = agent_steps = 0
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        touched = [a for a in base.possible_agents if infos[a]["collision"]]
        void = {a for a in base.possible_agents if "shield" in infos[a] and (infos[a]["shield"]["fallback"] or infos[a]["shield"]["saturated"])}
        guarded += sum(a not in void for a in touched)
        fallback += len(void)
        agent_steps += base.n_agents
    return base.metrics["collisions"], guarded, fallback / agent_steps


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--areas", type=int, default=8)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    print(f"{'policy':<8} {'shield':<7} {'collisions':>10} {'unguarded touches':>18} {'fallback rate':>14}")
    for kind in ("attack", "random"):
        for shield in (True, False):
            totals = np.zeros(3)
            for k in range(args.areas):
                env = msc.parallel_env(config=world(np.random.default_rng(100 + k), args.steps))
                env = OrcaShield(env) if shield else env
                policy = attack(env.unwrapped) if kind == "attack" else random_actions(k)
                c, g, f = run(env, policy, seed=k)
                totals += (c, g, f / args.areas)
            print(f"{kind:<8} {str(shield):<7} {int(totals[0]):>10} {int(totals[1]) if shield else '-':>18} {totals[2]:>14.4f}")


if __name__ == "__main__":
    main()
