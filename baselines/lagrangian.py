"""PPO-Lagrangian on stable-baselines3: the env's per-step cost, a multiplier learned against a
cost limit (``train_ppo.py --lagrangian --cost-limit C``).

The constrained problem of safe RL (Altman's CMDP; Ray, Achiam and Amodei 2019, "Benchmarking
Safe Exploration in Deep Reinforcement Learning", whose PPO-Lagrangian this follows):

    max_pi J_r(pi)   subject to   J_c(pi) <= d,

J_c the expected cost of an episode (here per agent: the sum of ``infos[a]["cost"]`` over its
episode, :class:`~swarm_cov_env.config.CostConfig`) and d the cost limit. Its Lagrangian
``J_r - lam (J_c - d)`` is maximised over pi by PPO and minimised over lam >= 0 by projected
gradient steps after every rollout, ``lam <- max(0, lam + lr (J_c_hat - d))`` with J_c_hat the
mean cost of the episodes that ended in the rollout.

What was done, and how it differs from Ray et al.: PPO here optimises the shaped reward
``r - lam c`` with its one critic (the value of the shaped return), instead of a separate cost
critic whose advantage enters the surrogate as ``(A_r - lam A_c) / (1 + lam)``. SB3's PPO has one
value head and one rollout buffer; a second critic would mean a custom policy, buffer and
``train`` loop, a fork of SB3's PPO rather than a client of it. For a fixed lam the two
surrogates have the same maximiser (the shaped return is the Lagrangian's return); they differ in
the critic's target while lam moves. ``VecNormalize`` normalises the shaped reward, as it would
the plain one.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

__all__ = ["LagrangianCost", "MultiplierUpdate"]


class LagrangianCost(VecEnvWrapper):
    """Rewards ``r - lam c`` with ``c = infos[i]["cost"]`` of every sub-environment; keeps the
    cost sum of each episode that ends (``finished``, emptied by :class:`MultiplierUpdate`).

    Wrap the monitored VecEnv (``make_vec_env(..., monitor=True)``) with it, below
    ``VecNormalize``: the monitor then still records the env's own episode rewards.
    """

    def __init__(self, venv, multiplier: float = 0.0):
        super().__init__(venv)
        if not np.isfinite(multiplier) or multiplier < 0:
            raise ValueError(f"LagrangianCost: the multiplier must be finite and >= 0, got {multiplier!r}")
        self.multiplier = float(multiplier)
        self._running = np.zeros(self.num_envs)
        self.finished: list[float] = []

    def reset(self):
        self._running[:] = 0.0
        return self.venv.reset()

    def step_wait(self):
        observations, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([float(info["cost"]) for info in infos])
        self._running += costs
        for i in np.flatnonzero(dones).tolist():
            self.finished.append(float(self._running[i]))
            self._running[i] = 0.0
        return observations, rewards - self.multiplier * costs, dones, infos


class MultiplierUpdate(BaseCallback):
    """After every rollout, ``lam <- max(0, lam + lr (J_c_hat - d))`` on the
    :class:`LagrangianCost` wrapper; ``rows`` records (agent-steps, J_c_hat, lam) per update (a
    rollout in which no episode ended leaves lam as it is). ``lr=None`` only records (plain PPO:
    lam stays 0)."""

    def __init__(self, wrapper: LagrangianCost, cost_limit: float, lr: float | None):
        super().__init__()
        if not np.isfinite(cost_limit) or cost_limit < 0:
            raise ValueError(f"the cost limit must be finite and >= 0, got {cost_limit!r}")
        if lr is not None and (not np.isfinite(lr) or lr <= 0):
            raise ValueError(f"the multiplier's learning rate must be finite and > 0, got {lr!r}")
        self.wrapper, self.cost_limit, self.lr = wrapper, float(cost_limit), None if lr is None else float(lr)
        self.rows: list[dict] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        episodes, self.wrapper.finished = self.wrapper.finished, []
        if not episodes:
            return
        cost = float(np.mean(episodes))
        if self.lr is not None:
            self.wrapper.multiplier = max(0.0, self.wrapper.multiplier + self.lr * (cost - self.cost_limit))
        self.rows.append({"timesteps": int(self.num_timesteps), "episode_cost": cost,
                          "multiplier": self.wrapper.multiplier, "episodes": len(episodes)})
        if getattr(self, "model", None) is not None:  # inside learn(): the run's logger (TensorBoard too)
            self.logger.record("lagrangian/episode_cost", cost)
            self.logger.record("lagrangian/multiplier", self.wrapper.multiplier)
