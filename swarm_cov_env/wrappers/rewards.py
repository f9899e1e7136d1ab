"""Reward wrappers: coverage progress, and a penalty on the shield's correction."""

from __future__ import annotations

import dataclasses
import math

from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_cov_env.shield.wrapper import apply_correction_penalty

__all__ = ["CoverageProgressReward", "CorrectionPenalty"]


class CoverageProgressReward(BaseParallelWrapper):
    """Reward each agent with the decrease of its swarm's coverage cost over the step.

    This is the env's default reward (``RewardConfig(kind="coverage_progress")``); the wrapper
    gives it to an env configured with another kind. ``r_a = scale * (H_j(t) - H_j(t + dt) -
    collision_penalty * collision_a)`` for agent a of swarm j, with H_j the coverage cost (2.3)
    and ``scale``, ``collision_penalty`` from the env's
    :class:`~swarm_cov_env.config.RewardConfig`, resolved as for ``"coverage_progress"``
    (``None``: ``10 / J_Q`` and ``J_Q / 10``; its ``kind`` is ignored). Summed over an
    episode it telescopes to ``scale * (H_j(0) - H_j(T))`` less the penalties, so the return is
    exactly the final coverage cost that the evaluation reports, up to a constant; per step it
    is the potential-based shaping of ``-H_j`` (Ng, Harada and Russell 1999) with gamma = 1.
    Unlike ``kind="swarm_cost"`` (``-dt H_j``, a large level that the value function must
    learn to well below a percent before the effect of one action shows) it is zero while the
    swarm stands still (``docs/training.md``).

    The reward is the world step's own (its one definition, :mod:`swarm_cov_env.kernels.step`):
    the wrapper switches the wrapped env's world to this kind, scale and penalty, so it may sit
    under :class:`~swarm_cov_env.wrappers.OrcaShield` or over it, and the env beneath it returns
    the same rewards (``env.unwrapped.reward_scale`` is this scale).
    """

    def __init__(self, env):
        super().__init__(env)
        world = getattr(env.unwrapped, "world", None)
        if world is None or not hasattr(world, "set_reward"):
            raise ValueError(f"CoverageProgressReward wraps a multiswarm_coverage_v0 env, got {type(env.unwrapped).__name__}")
        self.metadata = env.metadata
        progress = dataclasses.replace(world.config.reward, kind="coverage_progress")
        self.reward_scale, self.reward_collision_penalty = progress.resolve(world.area_spread())
        world.set_reward(self.reward_scale, self.reward_collision_penalty, kind="coverage_progress")

    def render(self, *args, **kwargs):
        return self.env.render()


class CorrectionPenalty(BaseParallelWrapper):
    """Subtract ``penalty * ||u - u_prop||^2`` from each agent's reward: a shaping term that
    teaches a policy to propose what the shield lets through.

    It reads ``infos[a]["shield"]["correction"]`` (``||u - u_prop||``), so it wraps an
    :class:`~swarm_cov_env.wrappers.OrcaShield` (directly or through other wrappers).

    Args:
        env: an env under ``OrcaShield``.
        penalty: lam >= 0.
    """

    def __init__(self, env, penalty: float):
        super().__init__(env)
        lam = float(penalty)
        if not math.isfinite(lam) or lam < 0:
            raise ValueError(f"CorrectionPenalty: penalty must be finite and >= 0, got {penalty!r}")
        inner = env
        while not hasattr(inner, "shield_metrics"):
            if not hasattr(inner, "env"):
                raise ValueError("CorrectionPenalty reads the shield's corrections: wrap an OrcaShield")
            inner = inner.env
        self.metadata = env.metadata
        self.penalty = lam

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        apply_correction_penalty(rewards, infos, self.penalty)
        return observations, rewards, terminations, truncations, infos

    def render(self, *args, **kwargs):
        return self.env.render()
