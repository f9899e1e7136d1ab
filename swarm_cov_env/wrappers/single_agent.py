"""SingleAgentEnv: one learner in the multi-swarm world as a plain ``gymnasium.Env``."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium

__all__ = ["SingleAgentEnv"]


class SingleAgentEnv(gymnasium.Env):
    """One agent of a ParallelEnv as a single-agent Gymnasium env; the others follow a policy.

    Every step, the other agents act by ``others`` on their own observations, the learner's
    action joins theirs, and the joint action goes to the wrapped env (so a shield in it, e.g.
    ``OrcaShield(msc.parallel_env(...))``, still checks all of them together). The spaces are
    the learner's; the reward, termination, truncation and info are the learner's entries.

    Args:
        env: a :mod:`~swarm_cov_env.multiswarm_coverage_v0` ParallelEnv or a wrapper of one.
        agent: the learner's name; default the first of ``possible_agents``.
        others: what drives the other agents: a policy class taking the env
            (default :class:`~swarm_cov_env.core.policies.LloydPolicy`), or a callable
            ``observations dict -> actions dict`` (e.g. a ``LloydPolicy`` instance or a trained
            :class:`~swarm_cov_env.integrations.sb3.SB3Policy`).

    ``reset(seed=s)`` seeds the others too, where their policy draws (it has a
    ``reset(seed=...)``, as :class:`~swarm_cov_env.core.policies.RandomPolicy` does): with a
    seed drawn from this env's own generator after seeding it with s, so that the same s
    gives the same episode (Gymnasium's determinism check) and the others' stream is not
    the env's.
    """

    def __init__(self, env, agent: str | None = None, others: Callable | type | None = None):
        agents = list(env.possible_agents)
        agent = agents[0] if agent is None else agent
        if agent not in agents:
            raise ValueError(f"SingleAgentEnv: unknown agent {agent!r}; agents are {agents}")
        if others is None:
            from swarm_cov_env.core.policies import LloydPolicy

            others = LloydPolicy
        if isinstance(others, type):
            others = others(env)
        if not callable(others):
            raise ValueError(f"SingleAgentEnv: others must be a policy class or a callable, got {others!r}")
        self.env = env
        self.agent = agent
        self.others = others
        self.observation_space = env.observation_space(agent)
        self.action_space = env.action_space(agent)
        self.render_mode = getattr(env, "render_mode", None)
        self.metadata = dict(getattr(env, "metadata", {}))
        self._observations = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        reseed = getattr(self.others, "reset", None)
        if seed is not None and callable(reseed):
            reseed(seed=int(self.np_random.integers(2**63)))
        self._observations, infos = self.env.reset(seed=seed, options=options)
        return self._observations[self.agent], infos[self.agent]

    def step(self, action):
        rest = {a: o for a, o in self._observations.items() if a != self.agent}
        actions = dict(self.others(rest)) if rest else {}
        actions[self.agent] = action
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        self._observations = observations
        a = self.agent
        return observations[a], float(rewards[a]), bool(terminations[a]), bool(truncations[a]), infos[a]

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()
