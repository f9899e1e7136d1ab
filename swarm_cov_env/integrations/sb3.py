"""Stable-Baselines3 integration: the ParallelEnv as a parameter-sharing ``VecEnv``, and a learned
policy as a dict policy: training under the shield.

One policy network is shared by every agent of every swarm: each agent of each env copy is one
sub-environment of the ``VecEnv``, and the swarm id (the one-hot in the observation) tells the
network whose agent it is acting for. ``k`` env copies of ``n`` agents give ``k * n``
sub-environments, ordered copy by copy and, within a copy, in ``possible_agents`` order::

    from stable_baselines3 import PPO
    from swarm_cov_env.integrations.sb3 import make_vec_env, SB3Policy

    venv = make_vec_env("thesis", n_envs=2, shield=True, seed=0, max_cycles=300)
    model = PPO("MlpPolicy", venv, seed=0).learn(20_000)
    policy = SB3Policy(model)                     # obs dict -> action dict, like LloydPolicy

Three things SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` get wrong for
this env, and :class:`SwarmVecEnv` gets right:

- ``seed(root)`` exists (``PPO(..., seed=0)`` calls it), and every env copy gets its own seed
  from ``numpy.random.SeedSequence(root).spawn(k)``, so copies never start identically;
- reaching ``max_cycles`` is a truncation, not a termination: the last step of an episode has
  ``dones[i] = True``, ``infos[i]["TimeLimit.truncated"] = True`` and
  ``infos[i]["terminal_observation"]``, so SB3 bootstraps from the value of the last state;
- the step after the time limit starts a new episode (auto-reset), as SB3 expects.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor
    from stable_baselines3.common.vec_env.base_vec_env import tile_images
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "swarm_cov_env.integrations.sb3 needs stable-baselines3: pip install 'swarm_cov_env[rl]' "
        "(install torch==2.13.0 first; the README's note on torch gives the CPU-only build)"
    ) from error

from swarm_cov_env.config import EnvConfig, RewardConfig, ShieldConfig
from swarm_cov_env.families import family_of
from swarm_cov_env.tools.experiments import repetition_seeds as copy_seeds
from swarm_cov_env.factory import make_env, resolve_config, shield_with
from swarm_cov_env.wrappers import CorrectionPenalty, CoverageProgressReward

__all__ = ["SwarmVecEnv", "CoverageProgressReward", "make_vec_env", "copy_seeds", "SB3Policy", "VECNORMALIZE_FILE"]

# Where train_ppo.py stores the observation statistics of VecNormalize, next to model.zip.
VECNORMALIZE_FILE = "vecnormalize.pkl"


class SwarmVecEnv(VecEnv):
    """k PettingZoo ParallelEnvs of n agents as one SB3 ``VecEnv`` of k * n sub-environments.

    Sub-environment ``c * n + i`` is agent ``possible_agents[i]`` of copy c. Every agent must
    have the same observation and action space (parameter sharing); the swarm id is part of
    the observation. The copies run in this process, one after the other (no subprocesses:
    on the 2-core machines this project targets, PPO's own work dominates).

    Args:
        env_fns: one callable per copy, each returning a ParallelEnv (a
            :mod:`~swarm_cov_env.multiswarm_coverage_v0` env, bare or under
            :class:`~swarm_cov_env.wrappers.OrcaShield`). All copies must have the same agents.
        seed: root seed; copy c is reset with ``copy_seeds(seed, k)[c]`` at the first
            :meth:`reset`. ``None``: the copies draw fresh entropy. :meth:`seed` replaces it.

    Step semantics: ``dones[i]`` is True on the last step of an episode. Since the env has no
    termination, that is the time limit: ``infos[i]["TimeLimit.truncated"]`` is True and
    ``infos[i]["terminal_observation"]`` holds the last observation; the returned observation
    is already the first of the next episode (the copy was reset). On that step
    ``infos[i]["episode_metrics"]`` also holds the finished episode's
    ``env.unwrapped.metrics`` and, under the shield, ``infos[i]["episode_shield_metrics"]``
    (the env's counters are zeroed by the reset that follows). Other info keys are the env's.

    ``get_attr``, ``set_attr`` and ``env_method`` address the copy that holds a sub-environment:
    ``get_attr("dt")`` gives one value per sub-environment; ``env_method`` calls the method
    once per distinct copy among ``indices`` and repeats its result for each of that copy's
    indices (so ``env_method("reset", indices=[0, 1])`` resets copy 0 once, not twice).
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]], seed: int | None = None):
        if not env_fns:
            raise ValueError("SwarmVecEnv needs at least one env factory, got none")
        self.envs = [fn() for fn in env_fns]
        first = self.envs[0]
        self.possible_agents = list(first.possible_agents)
        for c, env in enumerate(self.envs[1:], start=1):
            if list(env.possible_agents) != self.possible_agents:
                raise ValueError(
                    f"env copy {c} has agents {list(env.possible_agents)}, expected {self.possible_agents} "
                    "(all copies must have the same agents)"
                )
        self.n_agents = len(self.possible_agents)
        self.n_copies = len(self.envs)
        observation_space = first.observation_space(self.possible_agents[0])
        action_space = first.action_space(self.possible_agents[0])
        for a in self.possible_agents:
            if first.observation_space(a) != observation_space:
                raise ValueError(
                    f"parameter sharing needs one observation space; {a} has {first.observation_space(a)}, "
                    f"{self.possible_agents[0]} has {observation_space}"
                )
            if first.action_space(a) != action_space:
                raise ValueError(
                    f"parameter sharing needs one action space; {a} has {first.action_space(a)}, "
                    f"{self.possible_agents[0]} has {action_space} (give every swarm the same max_thrust, or normalized_actions=True)"
                )
        self._actions: np.ndarray | None = None
        self._copy_seeds: list[int | None] = (
            [None] * self.n_copies if seed is None else copy_seeds(seed, self.n_copies)
        )
        super().__init__(self.n_copies * self.n_agents, observation_space, action_space)

    # ------------------------------------------------------------------ seeding and reset

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed every copy from one root seed (used at the next :meth:`reset`).

        Returns:
            One seed per sub-environment: the seed of the copy that holds it.
        """
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1, dtype=np.uint32)[0])
        self._copy_seeds = copy_seeds(seed, self.n_copies)
        return [s for s in self._copy_seeds for _ in range(self.n_agents)]

    def reset(self) -> np.ndarray:
        obs = np.empty((self.num_envs, *self.observation_space.shape), dtype=self.observation_space.dtype)
        for c, env in enumerate(self.envs):
            options = self._options[c * self.n_agents] or None
            observations, infos = env.reset(seed=self._copy_seeds[c], options=options)
            self._write_copy(c, observations, infos, obs)
        self._copy_seeds = [None] * self.n_copies  # seeds and options are used once
        self._reset_options()
        return obs

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Reset options for the next :meth:`reset`, per sub-environment (SB3 convention).

        A copy uses the options of its first sub-environment (agent 0), e.g.
        ``{"positions": (n, 2) array}``.
        """
        super().set_options(options)

    def _write_copy(self, c: int, observations: dict, infos: dict, obs: np.ndarray) -> None:
        base = c * self.n_agents
        for i, a in enumerate(self.possible_agents):
            obs[base + i] = observations[a]
            self.reset_infos[base + i] = infos.get(a, {})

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
        n = self.n_agents
        obs = np.empty((self.num_envs, *self.observation_space.shape), dtype=self.observation_space.dtype)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        out_infos: list[dict] = [{} for _ in range(self.num_envs)]
        for c, env in enumerate(self.envs):
            base = c * n
            actions = {a: self._actions[base + i] for i, a in enumerate(self.possible_agents)}
            observations, rews, terms, truncs, infos = env.step(actions)
            finished = not env.agents
            if not finished and len(env.agents) != n:
                raise NotImplementedError(
                    "SwarmVecEnv expects every agent of a copy to finish together; "
                    f"copy {c} has live agents {env.agents}"
                )
            for i, a in enumerate(self.possible_agents):
                info = dict(infos.get(a, {}))
                obs[base + i] = observations[a]
                rewards[base + i] = rews[a]
                if finished:
                    terminated = bool(terms[a])
                    dones[base + i] = True
                    info["TimeLimit.truncated"] = bool(truncs[a]) and not terminated
                    info["terminal_observation"] = np.asarray(observations[a]).copy()
                out_infos[base + i] = info
            if finished:
                self._attach_episode_metrics(env, out_infos[base : base + n])
                observations, infos = env.reset()
                self._write_copy(c, observations, infos, obs)
        self._actions = None
        return obs, rewards, dones, out_infos

    @staticmethod
    def _attach_episode_metrics(env, infos: list[dict]) -> None:
        metrics = dict(env.unwrapped.metrics)
        shield_metrics = getattr(env, "shield_metrics", None)
        for info in infos:
            info["episode_metrics"] = metrics
            if shield_metrics is not None:
                info["episode_shield_metrics"] = dict(shield_metrics)

    # ------------------------------------------------------------------ rendering and closing

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Render every copy once (not once per agent).

        ``"rgb_array"``: copy 0's frame for one copy, the copies' frames tiled for several.
        ``"human"``: each copy draws its own figure. Needs ``render_mode`` at construction.
        """
        mode = mode or self.render_mode
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' or 'human' to make_vec_env")
            return None
        if mode != self.render_mode:
            raise ValueError(f"render mode {mode!r} differs from the envs' render_mode {self.render_mode!r}")
        frames = [env.render() for env in self.envs]
        if mode != "rgb_array":
            return None
        return frames[0] if len(frames) == 1 else tile_images(frames)

    def get_images(self) -> list[np.ndarray | None]:
        """One frame per sub-environment (each copy rendered once, repeated for its agents)."""
        if self.render_mode != "rgb_array":
            warnings.warn(f"get_images() needs render_mode='rgb_array', got {self.render_mode!r}")
            return [None] * self.num_envs
        frames = [env.render() for env in self.envs]
        return [f for f in frames for _ in range(self.n_agents)]

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ attributes

    def _copies(self, indices) -> list[int]:
        return [i // self.n_agents for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.envs[c], attr_name) for c in self._copies(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set an attribute on the copies that hold ``indices`` (every agent of a copy sees it)."""
        for c in sorted(set(self._copies(indices))):
            setattr(self.envs[c], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        copies = self._copies(indices)
        results = {c: getattr(self.envs[c], method_name)(*method_args, **method_kwargs) for c in dict.fromkeys(copies)}
        return [results[c] for c in copies]

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        """Whether each sub-environment's copy has ``wrapper_class`` in its wrapper chain."""

        def wrapped(env) -> bool:
            while env is not None:
                if isinstance(env, wrapper_class):
                    return True
                env = env.__dict__.get("env")
            return False

        return [wrapped(self.envs[c]) for c in self._copies(indices)]


def training_config(
    scenario_or_config: str | EnvConfig,
    n_envs: int,
    *,
    max_cycles: int | None = None,
    reward: RewardConfig | None = None,
    normalized_actions: bool = True,
) -> EnvConfig:
    """The config the SB3 adapters train on (:func:`make_vec_env` and
    :func:`swarm_cov_env.integrations.vector_sb3.make_vector_vec_env` alike): ``n_envs`` checked, the
    scenario resolved, ``max_cycles`` and ``reward`` replaced when given, actions normalised
    unless ``normalized_actions=False``. A scenario family (or its name) comes back as the
    family (``max_cycles`` replaced): its draws have normalised actions and the default reward."""
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
    family = family_of(scenario_or_config)
    if family is not None:  # its worlds: normalised actions and the default reward already
        if reward is not None:
            raise ValueError("a scenario family's worlds keep their default reward; reward= is not supported with one")
        return family if max_cycles is None else dataclasses.replace(family, max_cycles=max_cycles)
    config = resolve_config(scenario_or_config, max_cycles=max_cycles)
    if normalized_actions:
        config = dataclasses.replace(config, normalized_actions=True)
    if reward is not None:
        if not isinstance(reward, RewardConfig):
            raise ValueError(f"reward must be a RewardConfig, got {type(reward).__name__}")
        config = dataclasses.replace(config, reward=reward)
    return config


def make_vec_env(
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
    others: str | None = None,
    safety_buffer: float | None = None,
    render_mode: str | None = None,
    monitor: bool = True,
) -> VecEnv:
    """The SB3 ``VecEnv`` for training with one shared policy: ``n_envs`` copies x n agents.

    Each copy is :func:`swarm_cov_env.make_env` (the env under ``OrcaShield``), with the
    reward wrappers over it.

    Args:
        scenario_or_config: a scenario name (:func:`swarm_cov_env.scenarios.names`) or an
            :class:`~swarm_cov_env.config.EnvConfig`.
        n_envs: k env copies; the VecEnv has ``k * n_agents`` sub-environments.
        shield: a :class:`~swarm_cov_env.config.ShieldConfig`; ``True`` (default) for
            ``ShieldConfig()``, ``None``/``False`` to learn without the shield.
        seed: root seed of the copies' resets (:func:`copy_seeds`); ``PPO(..., seed=s)``
            replaces it through :meth:`SwarmVecEnv.seed`.
        correction_penalty: lam of :class:`~swarm_cov_env.wrappers.CorrectionPenalty`:
            rewards lose ``lam ||u - u_prop||^2``, so the policy learns to propose what the
            shield would let through (shield only).
        max_cycles: episode length in steps (overrides the config's).
        reward: replaces the config's :class:`~swarm_cov_env.config.RewardConfig` (e.g. its
            ``scale``).
        coverage_progress: reward the decrease of the swarm's coverage cost per step
            (:class:`CoverageProgressReward`) instead of the config's reward kind (the default
            kind, ``"coverage_progress"``, is the same reward already).
        normalized_actions: actions ``u / u_max`` in ``Box(-1, 1)`` (default), so one shared
            policy serves swarms with different ``max_thrust``; ``False`` keeps the config's
            setting. Evaluate a policy trained so on an env with the same setting
            (``dataclasses.replace(config, normalized_actions=True)``).
        time_horizon, others, safety_buffer: when not None, replace the shield's settings.
        render_mode: the env's (None, ``"rgb_array"``, ``"human"``).
        monitor: wrap in SB3's ``VecMonitor`` so that episode returns and lengths are logged
            (``infos[i]["episode"]``), one episode per agent.

    Returns:
        A ``VecEnv`` (``VecMonitor`` over :class:`SwarmVecEnv` when ``monitor``).
    """
    config = training_config(
        scenario_or_config, n_envs, max_cycles=max_cycles, reward=reward, normalized_actions=normalized_actions
    )
    shield = shield_with(shield, time_horizon=time_horizon, others=others, safety_buffer=safety_buffer)
    penalty = float(correction_penalty)
    if not math.isfinite(penalty) or penalty < 0:
        raise ValueError(f"correction_penalty must be finite and >= 0, got {correction_penalty!r}")
    if penalty and shield is None:
        raise ValueError("correction_penalty needs the shield (there is no correction without it)")

    def factory():
        env = make_env(config, shield, render_mode=render_mode)
        if coverage_progress:
            env = CoverageProgressReward(env)
        if penalty:
            env = CorrectionPenalty(env, penalty)
        return env

    venv = SwarmVecEnv([factory] * int(n_envs), seed=seed)
    return VecMonitor(venv) if monitor else venv


class SB3Policy:
    """A trained SB3 model as a dict policy: ``policy(observations) -> actions``, like LloydPolicy.

    Args:
        model: any SB3 model with ``predict`` (PPO, SAC, ...) trained on a :class:`SwarmVecEnv`
            of the same observation layout.
        obs_normalizer: a ``VecNormalize`` (or anything with ``normalize_obs``) whose
            statistics the model was trained with; ``None``: observations go in raw.
        deterministic: act with the distribution's mode (default) or sample.

    The observations of all agents in the dict are stacked and predicted in one batch; the
    returned actions are float32, within the action space (SB3 clips them).
    """

    def __init__(self, model, obs_normalizer=None, deterministic: bool = True):
        self.model = model
        self.obs_normalizer = obs_normalizer
        self.deterministic = bool(deterministic)

    @classmethod
    def load(cls, path: str | Path, *, algorithm=None, deterministic: bool = True) -> "SB3Policy":
        """Load ``path`` (a ``model.zip``, or the folder holding it) and, if present, the
        ``vecnormalize.pkl`` beside it. ``algorithm``: the SB3 class, PPO by default."""
        path = Path(path)
        if path.is_dir():
            path = path / "model.zip"
        if not path.exists():
            raise FileNotFoundError(f"no SB3 model at {path}")
        if algorithm is None:
            from stable_baselines3 import PPO as algorithm
        model = algorithm.load(path, device="cpu")
        stats = path.parent / VECNORMALIZE_FILE
        normalizer = None
        if stats.exists():
            with open(stats, "rb") as f:
                normalizer = pickle.load(f)  # VecNormalize pickles without its venv
            normalizer.training = False
        return cls(model, normalizer, deterministic)

    def __call__(self, observations: dict) -> dict:
        if not observations:
            return {}
        agents = list(observations)
        obs = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        if self.obs_normalizer is not None:
            obs = self.obs_normalizer.normalize_obs(obs)
        actions, _ = self.model.predict(obs, deterministic=self.deterministic)
        return dict(zip(agents, np.asarray(actions, dtype=np.float32)))
