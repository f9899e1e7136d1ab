"""Evaluation shared by ``train_ppo.py`` and ``evaluate.py``: policies on the same seeds.

Every policy is run through :func:`swarm_cov_env.experiments.run_episode` (the same pipeline as
``swarm-cov run``), one episode per seed, for the same horizon, so the numbers of PPO, LloydPolicy
and random actions are directly comparable. The coverage cost reported is the **total over
swarms**, ``sum_j H_j`` (2.3), at the last step of the horizon, averaged over the episodes; the
per-swarm values are kept beside it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.config import EnvConfig
from swarm_cov_env.experiments import repetition_seeds, run_episode
from swarm_cov_env.policies import LloydPolicy, RandomPolicy

__all__ = ["eval_seeds", "evaluate", "MixedPolicy", "lloyd_factory", "random_factory", "EVAL_SEED_OFFSET"]

# Held-out evaluation seeds are derived from root seed + this offset, never from the training
# root itself (training copies use SeedSequence(seed).spawn(k)).
EVAL_SEED_OFFSET = 1_000_003


def eval_seeds(root_seed: int, episodes: int) -> list[int]:
    """The held-out seeds: ``repetition_seeds(root_seed + EVAL_SEED_OFFSET, episodes)``."""
    return repetition_seeds(int(root_seed) + EVAL_SEED_OFFSET, int(episodes))


class MixedPolicy:
    """Each swarm acts with its own policy: ``MixedPolicy(env, {0: ppo, 1: lloyd})``.

    Swarms that are not in the mapping use ``default``. This is the thesis's non-cooperative
    setting: one swarm does not know (or share) what the other one runs.
    """

    def __init__(self, env, policies: dict, default=None):
        base = env.unwrapped
        self._swarm_of = dict(zip(base.possible_agents, base.swarm_ids.tolist()))
        unknown = [j for j in policies if j not in set(self._swarm_of.values())]
        if unknown:
            raise ValueError(f"MixedPolicy: no swarm(s) {unknown}; swarms are 0..{base.n_swarms - 1}")
        self.policies = dict(policies)
        self.default = default

    def __call__(self, observations: dict) -> dict:
        groups: dict = {}
        for a, o in observations.items():
            groups.setdefault(self._swarm_of[a], {})[a] = o
        actions = {}
        for j, obs in groups.items():
            policy = self.policies.get(j, self.default)
            if policy is None:
                raise ValueError(f"MixedPolicy: no policy for swarm {j} and no default")
            actions.update(policy(obs))
        return actions


def lloyd_factory(env, seed):
    return LloydPolicy(env)


def random_factory(env, seed):
    """Uniform random actions, seeded by the episode's seed (a different stream per episode)."""
    return RandomPolicy(env, seed=seed)


def evaluate(config: EnvConfig, policy_factory, seeds, *, horizon: int, shield: bool = True) -> dict:
    """Run ``policy_factory(env, seed)`` for one episode of ``horizon`` steps per seed.

    Returns:
        A JSON-ready dict: ``final_coverage_cost`` (total over swarms, mean over episodes),
        ``final_coverage_cost_per_swarm`` (mean over episodes), ``collisions``,
        ``contact_steps``, ``min_separation`` (over all episodes), ``interventions``,
        ``fallback_steps``, ``saturated_steps``, ``guarantee_violated_steps`` (sums over
        episodes), ``fallback_rate`` (fallback agent-steps / agent-steps), ``energy`` (sum over
        agents of sum ||u||^2 dt, mean over episodes), ``episode_cost`` (an agent's episode sum
        of ``infos[a]["cost"]``, mean over agents and episodes), ``contacts_per_1000_agent_steps``
        (contact onsets) and ``per_episode`` rows; plus
        ``coverage_cost_curve``, the (horizon + 1,) total cost over time, mean over episodes.
    """
    config = dataclasses.replace(config, max_cycles=int(horizon))
    probe = msc.parallel_env(config=config)
    rows, curves = [], []
    for seed in seeds:
        policy = policy_factory(probe, seed)
        costs = []  # the safety cost of every agent-step (CostConfig), summed per episode below

        def record_cost(env, infos, costs=costs):
            costs.append(sum(float(info["cost"]) for info in infos.values()))

        r = run_episode(config, shield=shield, seed=int(seed), steps=int(horizon), policy=policy, observer=record_cost)
        s = r.summary()
        rows.append(
            {
                "seed": int(seed),
                "final_coverage_cost": float(np.sum(s["final_coverage_cost"])),
                "final_coverage_cost_per_swarm": s["final_coverage_cost"],
                "collisions": s["collisions"],
                "contact_steps": s["contact_steps"],
                "min_separation": s["min_separation"],
                "interventions": s["interventions"],
                "fallback_steps": s["fallback_steps"],
                "saturated_steps": s["saturated_steps"],
                "guarantee_violated_steps": int(r.shield_metrics.get("guarantee_violated_steps", 0)),
                "energy": s["energy"],
                "steps": s["steps"],
                "episode_cost": float(np.sum(costs)) / config.n_agents,
            }
        )
        curves.append(r.coverage_costs.sum(axis=1))
    probe.close()
    n_agent_steps = sum(row["steps"] for row in rows) * config.n_agents
    return {
        "final_coverage_cost": float(np.mean([row["final_coverage_cost"] for row in rows])),
        "final_coverage_cost_per_swarm": np.mean([row["final_coverage_cost_per_swarm"] for row in rows], axis=0).tolist(),
        "collisions": int(sum(row["collisions"] for row in rows)),
        "contact_steps": int(sum(row["contact_steps"] for row in rows)),
        "min_separation": float(min(row["min_separation"] for row in rows)),
        "interventions": int(sum(row["interventions"] for row in rows)),
        "fallback_steps": int(sum(row["fallback_steps"] for row in rows)),
        "saturated_steps": int(sum(row["saturated_steps"] for row in rows)),
        "guarantee_violated_steps": int(sum(row["guarantee_violated_steps"] for row in rows)),
        "fallback_rate": float(sum(row["fallback_steps"] for row in rows) / max(n_agent_steps, 1)),
        "energy": float(np.mean([row["energy"] for row in rows])),
        "episode_cost": float(np.mean([row["episode_cost"] for row in rows])),
        "contacts_per_1000_agent_steps": 1000.0 * sum(row["collisions"] for row in rows) / max(n_agent_steps, 1),
        "per_episode": rows,
        "coverage_cost_curve": np.mean(curves, axis=0).tolist(),
    }


def compare_with_baselines(config: EnvConfig, name: str, policy, seeds, *, horizon: int, shield: bool = True):
    """Held-out comparison of a trained ``policy`` with LloydPolicy and random actions.

    The same seeds, horizon and shield for all three. Returns ``(results, gap_closed)``:
    ``results[name | "lloyd" | "random"]`` from :func:`evaluate`, and the share of the
    random-to-Lloyd gap in final coverage cost that ``policy`` closes (NaN if there is none).
    """
    results = {
        name: evaluate(config, lambda env, s: policy, seeds, horizon=horizon, shield=shield),
        "lloyd": evaluate(config, lloyd_factory, seeds, horizon=horizon, shield=shield),
        "random": evaluate(config, random_factory, seeds, horizon=horizon, shield=shield),
    }
    gap = results["random"]["final_coverage_cost"] - results["lloyd"]["final_coverage_cost"]
    closed = results["random"]["final_coverage_cost"] - results[name]["final_coverage_cost"]
    return results, (closed / gap if gap else math.nan)
