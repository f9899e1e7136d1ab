"""SafetyCost: Safety-Gymnasium's six-tuple step, the per-agent cost beside the reward."""

from __future__ import annotations

from pettingzoo.utils.wrappers import BaseParallelWrapper

__all__ = ["SafetyCost"]


class SafetyCost(BaseParallelWrapper):
    """``step`` returns ``(observations, rewards, costs, terminations, truncations, infos)``, the
    order of Safety-Gymnasium's multi-agent envs, with ``costs[a] = infos[a]["cost"]``.

    The cost itself is the env's (:class:`~swarm_cov_env.config.CostConfig`, chosen with
    ``EnvConfig(cost=...)``); it stays in ``infos[a]["cost"]`` too, where constrained learners
    that read PettingZoo's five-tuple (and Safety-Gymnasium's own Gymnasium adapter) find it.
    ``reset`` is unchanged. Wrap it outermost: its step is no longer PettingZoo's, so
    ``parallel_api_test`` and the RL adapters take the env without it.
    """

    def __init__(self, env):
        super().__init__(env)
        self.metadata = env.metadata

    def reset(self, seed=None, options=None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        costs = {a: float(info["cost"]) for a, info in infos.items()}
        return observations, rewards, costs, terminations, truncations, infos

    def render(self, *args, **kwargs):
        return self.env.render()
