"""Stable-Baselines3 over the batched worlds: :class:`VectorSwarmVecEnv`, B worlds x n agents as
one parameter-sharing ``VecEnv`` of B * n sub-environments (the layout, seeding, truncation and
info conventions of :class:`swarm_cov_env.integrations.sb3.SwarmVecEnv`, on one
:class:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv` instead of B single envs)::

    from stable_baselines3 import PPO
    from swarm_cov_env.integrations.vector_sb3 import make_vector_vec_env

    venv = make_vector_vec_env("thesis", n_envs=64, seed=0, max_cycles=300)
    model = PPO("MlpPolicy", venv, seed=0).learn(200_000)

With the same arguments it returns what :func:`swarm_cov_env.integrations.sb3.make_vec_env` returns, bit
for bit (observations, rewards, dones, infos), in a fraction of the time per step.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "swarm_cov_env.integrations.vector_sb3 needs stable-baselines3: pip install 'swarm_cov_env[rl]' "
        "(install torch==2.13.0, or another CPU build of torch, first)"
    ) from error

from swarm_cov_env.config import EnvConfig, RewardConfig, ShieldConfig
from swarm_cov_env.tools.experiments import repetition_seeds as copy_seeds
from swarm_cov_env.factory import shield_with
from swarm_cov_env.families import ScenarioFamily
from swarm_cov_env.integrations.sb3 import training_config
from swarm_cov_env.core.vector import AGENT_INFO_KEYS, VectorMultiSwarmEnv

__all__ = ["VectorSwarmVecEnv", "make_vector_vec_env"]


class VectorSwarmVecEnv(VecEnv):
    """A :class:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv` of B worlds as an SB3 ``VecEnv`` of
    B * n sub-environments: sub-environment ``c * n + i`` is agent ``possible_agents[i]`` of
    world c. Every agent must have the same action space (parameter sharing).

    Args:
        venv: the batched worlds.
        seed: root seed; world c is reset with ``copy_seeds(seed, B)[c]`` at the first
            :meth:`reset` (as :class:`~swarm_cov_env.integrations.sb3.SwarmVecEnv` seeds its copies);
            ``None``: the worlds' own generators. :meth:`seed` replaces it.
        agent_infos: True (default): every sub-environment's info dict holds the single env's
            ``infos[a]`` entries. False: only the keys SB3 reads (those of the last step of an
            episode, below), so that no B * n dicts are built per step: PPO and VecMonitor need
            nothing else, and the step is several times faster.

    Step semantics are SB3's (same-step auto-reset), not the batch's next-step rule: on the
    last step of an episode ``dones[i]`` is True, ``infos[i]["TimeLimit.truncated"]`` is True,
    ``infos[i]["terminal_observation"]`` holds the last observation, ``infos[i]["episode_metrics"]``
    (and, shielded, ``infos[i]["episode_shield_metrics"]``) the finished episode's counters, and
    the returned observation is already the first of the world's next episode (it is reset at
    once with :meth:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv.reset_worlds`, its generator going
    on). Other info keys are the single env's ``infos[a]``, with the same Python types.
    """

    def __init__(self, venv: VectorMultiSwarmEnv, seed: int | None = None, agent_infos: bool = True):
        if not isinstance(venv, VectorMultiSwarmEnv):
            raise ValueError(f"VectorSwarmVecEnv wraps a VectorMultiSwarmEnv, got {type(venv).__name__}")
        self.venv = venv
        self.n_agents = n = venv.n_agents
        self.n_worlds = venv.num_envs
        self.possible_agents = list(venv.possible_agents)
        single = venv.single_action_space
        if not (np.all(single.low == single.low[0]) and np.all(single.high == single.high[0])):
            raise ValueError(
                "parameter sharing needs one action space; the agents' actuator limits differ "
                f"({single.high[:, 0].tolist()}): give every swarm the same max_thrust"
            )
        from gymnasium import spaces

        action_space = spaces.Box(single.low[0], single.high[0], dtype=np.float32)
        self._world_seeds: list[int] | None = None if seed is None else copy_seeds(seed, self.n_worlds)
        self._actions: np.ndarray | None = None
        self.agent_infos = bool(agent_infos)
        super().__init__(self.n_worlds * n, venv.single_observation_space, action_space)

    # ------------------------------------------------------------------ seeding and reset

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed every world from one root seed (used at the next :meth:`reset`); returns one
        seed per sub-environment (its world's)."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1, dtype=np.uint32)[0])
        self._world_seeds = copy_seeds(seed, self.n_worlds)
        return [s for s in self._world_seeds for _ in range(self.n_agents)]

    def reset(self) -> np.ndarray:
        n = self.n_agents
        starts = [self._options[c * n].get("positions") if self._options[c * n] else None for c in range(self.n_worlds)]
        options = {"positions": starts} if any(p is not None for p in starts) else None
        obs, infos = self.venv.reset(seed=self._world_seeds, options=options)
        self._world_seeds = None  # seeds and options are used once
        self._reset_options()
        if self.agent_infos:
            self.reset_infos = self._agent_infos(infos)
        else:
            self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, -1)

    @staticmethod
    def _agent_infos(infos: dict, with_shield: bool = True) -> list[dict]:
        """The batch's infos as the single env's ``infos[a]`` dicts, one per sub-environment
        (shielded: with the shield's report, at reset too, as ``OrcaShield.reset`` gives it)."""
        columns = [list(infos["position"].reshape(-1, 2)), list(infos["velocity"].reshape(-1, 2))]
        columns += [infos[key].reshape(-1).tolist() for key in AGENT_INFO_KEYS[2:]]
        keys = AGENT_INFO_KEYS
        if "position_estimate" in infos:  # with EnvConfig.position_error, as the env adds it
            columns.append(list(infos["position_estimate"].reshape(-1, 2)))
            keys = (*keys, "position_estimate")
        out = [dict(zip(keys, row)) for row in zip(*columns)]
        report = infos.get("shield") if with_shield else None
        if report is not None:
            keys = tuple(report)
            for info, row in zip(out, zip(*(report[key].reshape(-1).tolist() for key in keys))):
                info["shield"] = dict(zip(keys, row))
        return out

    # ------------------------------------------------------------------ stepping

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        expected = (self.num_envs, *self.action_space.shape)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        n, venv = self.n_agents, self.venv
        obs, rewards, terminations, truncations, infos = venv.step(self._actions.reshape(self.n_worlds, n, 2))
        self._actions = None
        finished = terminations[:, 0] | truncations[:, 0]
        obs = obs.reshape(self.num_envs, -1)
        out_infos = self._agent_infos(infos) if self.agent_infos else [{} for _ in range(self.num_envs)]
        done_worlds = np.flatnonzero(finished)
        if len(done_worlds):
            metrics, shield_metrics = venv.metrics, venv.shield_metrics
            for c in done_worlds:
                episode = {key: values[c].item() for key, values in metrics.items()}
                episode_shield = {key: values[c].item() for key, values in shield_metrics.items()}
                for i in range(n):
                    info = out_infos[c * n + i]
                    info["TimeLimit.truncated"] = bool(truncations[c, i]) and not bool(terminations[c, i])
                    info["terminal_observation"] = obs[c * n + i].copy()
                    info["episode_metrics"] = episode
                    if venv.shield is not None:
                        info["episode_shield_metrics"] = episode_shield
            first = venv.reset_worlds(done_worlds)  # SB3's same-step auto-reset
            obs.reshape(self.n_worlds, n, -1)[done_worlds] = first
        dones = np.repeat(finished, n)
        return obs, rewards.reshape(-1).astype(np.float32), dones, out_infos

    # ------------------------------------------------------------------ the VecEnv rest

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> list[None]:
        return [None] * self.num_envs

    def render(self, mode: str | None = None) -> None:
        """The batched worlds do not render (``render_mode`` is None)."""
        return None

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The batch's attribute, once per sub-environment in ``indices``."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Call the batch's method once; its result is repeated for each index."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        """No gymnasium wrappers sit inside the batch."""
        return [False for _ in self._get_indices(indices)]


def make_vector_vec_env(
    scenario_or_config: str | EnvConfig,
    n_envs: int = 1,
    shield: ShieldConfig | bool | None = True,
    seed: int | None = 0,
    *,
    correction_penalty: float = 0.0,
    max_cycles: int | None = None,
    reward: RewardConfig | None = None,
    coverage_progress: bool = False,
    normalized_actions: bool = True,
    time_horizon: float | None = None,
    safety_buffer: float | None = None,
    monitor: bool = True,
    agent_infos: bool = True,
) -> VecEnv:
    """:func:`swarm_cov_env.integrations.sb3.make_vec_env` on batched worlds: ``n_envs`` worlds x n agents.

    The arguments are :func:`~swarm_cov_env.integrations.sb3.make_vec_env`'s (no ``others``: the batch
    shields in ``"proposed"`` mode only; no ``render_mode``). ``coverage_progress`` gives the
    config the ``"coverage_progress"`` reward kind (what
    :class:`~swarm_cov_env.wrappers.CoverageProgressReward` computes), ``correction_penalty``
    subtracts ``lam ||u - u_prop||^2`` (:class:`~swarm_cov_env.wrappers.CorrectionPenalty`).
    ``agent_infos=False`` leaves the per-agent info entries out (:class:`VectorSwarmVecEnv`).

    Returns:
        ``VecMonitor`` over :class:`VectorSwarmVecEnv` when ``monitor``, else the bare view.
    """
    config = training_config(
        scenario_or_config, n_envs, max_cycles=max_cycles, reward=reward, normalized_actions=normalized_actions
    )
    if coverage_progress and not isinstance(config, ScenarioFamily):  # a family's reward is this kind already
        config = dataclasses.replace(config, reward=dataclasses.replace(config.reward, kind="coverage_progress"))
    shield = shield_with(shield, time_horizon=time_horizon, safety_buffer=safety_buffer)
    # VectorMultiSwarmEnv checks the penalty (finite, >= 0, and only with a shield).
    world = {"family": config} if isinstance(config, ScenarioFamily) else {"config": config}
    batch = VectorMultiSwarmEnv(**world, num_envs=int(n_envs), shield=shield, correction_penalty=correction_penalty)
    view = VectorSwarmVecEnv(batch, seed=seed, agent_infos=agent_infos)
    return VecMonitor(view) if monitor else view
