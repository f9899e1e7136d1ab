"""Ray RLlib integration: the env registered under one name, ready multi-agent specs, a PPO config.

RLlib builds envs from a name and an ``env_config`` dict, on every env runner. :func:`register`
registers :func:`env_creator` under :data:`ENV_NAME`; the creator builds the env with
:func:`swarm_cov_env.make_env` (so RLlib, SB3, the experiments and the command line can never
build different shields) and wraps it in RLlib's ``ParallelPettingZooEnv``::

    from swarm_cov_env.integrations.rllib import ppo_config

    config = ppo_config({"scenario": "thesis", "max_cycles": 300}, policies="per_swarm",
                        num_env_runners=1, seed=0)
    algo = config.build_algo()
    algo.train()

Two multi-agent layouts (agents are ``"swarm{j}_{i}"``; the swarm one-hot is in the
observation, so one network can act for every swarm):

- ``"shared"``: one module, :data:`SHARED_MODULE`, for every agent (parameter sharing);
- ``"per_swarm"``: one module per swarm, ``"swarm{j}"`` (the thesis's non-cooperative setting:
  each swarm learns its own policy).

Agents that share a module must have identical observation and action spaces. Actions are
normalised by default (``u / u_max`` in ``Box(-1, 1)``), so swarms with different
``max_thrust`` share one; with ``normalized_actions=False`` their boxes differ, and
:func:`multi_agent_spec` checks that and raises a ``ValueError`` that names them.

``env_config`` keys (anything else is an error, so that a typo never passes silently):

=====================  ==========================================================================
``scenario``           a scenario name (:func:`swarm_cov_env.scenarios.names`); or
``config``             an :class:`~swarm_cov_env.config.EnvConfig` (exactly one of the two)
``shield``             ``True`` (default, ``ShieldConfig()``), ``False``/``None`` (no shield), a
                       :class:`~swarm_cov_env.config.ShieldConfig`, or a dict of its fields
``max_cycles``         episode length in steps (default: the config's)
``coverage_progress``  reward the decrease of the swarm's coverage cost per step
                       (:class:`~swarm_cov_env.wrappers.CoverageProgressReward`) whatever the
                       config's reward kind; default False (the default kind is that reward)
``normalized_actions`` actions ``u / u_max`` in ``Box(-1, 1)``; default True
``render_mode``        the env's (None, ``"rgb_array"``, ``"human"``)
=====================  ==========================================================================
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from typing import Any

try:
    from ray.rllib.callbacks.callbacks import RLlibCallback
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "swarm_cov_env.integrations.rllib needs Ray RLlib: pip install 'swarm_cov_env[ray]' "
        "(install torch==2.13.0 first; the README's note on torch gives the CPU-only build)"
    ) from error

from swarm_cov_env.config import EnvConfig, ShieldConfig
from swarm_cov_env.factory import make_env, resolve_config
from swarm_cov_env.wrappers import CoverageProgressReward

__all__ = [
    "ENV_NAME",
    "SHARED_MODULE",
    "POLICY_LAYOUTS",
    "env_creator",
    "register",
    "swarm_of",
    "shared_policy_mapping_fn",
    "per_swarm_policy_mapping_fn",
    "multi_agent_spec",
    "ShieldMetricsCallback",
    "ppo_config",
]

ENV_NAME = "multiswarm_coverage_v0"
SHARED_MODULE = "shared"
POLICY_LAYOUTS = ("shared", "per_swarm")
ENV_CONFIG_KEYS = ("scenario", "config", "shield", "max_cycles", "coverage_progress", "normalized_actions", "render_mode")

_AGENT_NAME = re.compile(r"swarm(\d+)_(\d+)")


def _shield_from(value) -> ShieldConfig | bool | None:
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(ShieldConfig.__dataclass_fields__))
        if unknown:
            raise ValueError(
                f"env_config['shield'] has unknown ShieldConfig fields {unknown}; "
                f"fields are {sorted(ShieldConfig.__dataclass_fields__)}"
            )
        return ShieldConfig(**value)
    return value  # make_env validates the rest


def _resolve_env_config(env_config: Mapping | None) -> tuple[EnvConfig, Any, bool, str | None]:
    """(EnvConfig, shield, coverage_progress, render_mode) of an RLlib ``env_config``."""
    env_config = dict(env_config or {})
    unknown = sorted(set(env_config) - set(ENV_CONFIG_KEYS))
    if unknown:
        raise ValueError(f"env_config has unknown keys {unknown}; allowed keys are {list(ENV_CONFIG_KEYS)}")
    if ("scenario" in env_config) == ("config" in env_config):
        raise ValueError(
            "env_config needs exactly one of 'scenario' (a scenario name) and 'config' (an EnvConfig), "
            f"got keys {sorted(env_config)}"
        )
    source = env_config["scenario"] if "scenario" in env_config else env_config["config"]
    config = resolve_config(source, max_cycles=env_config.get("max_cycles"))
    normalized = env_config.get("normalized_actions", True)
    if not isinstance(normalized, bool):
        raise ValueError(f"env_config['normalized_actions'] must be True or False, got {normalized!r}")
    if normalized:
        config = dataclasses.replace(config, normalized_actions=True)
    shield = _shield_from(env_config.get("shield", True))
    return config, shield, bool(env_config.get("coverage_progress", False)), env_config.get("render_mode")


def env_creator(env_config: Mapping | None = None) -> ParallelPettingZooEnv:
    """The env of an RLlib ``env_config`` (keys in the module docstring), as RLlib's
    ``ParallelPettingZooEnv`` over :func:`swarm_cov_env.make_env`.

    ``env.render()`` (RLlib's, which passes the render mode on) returns the frame of the
    ``render_mode`` fixed here.
    """
    config, shield, coverage_progress, render_mode = _resolve_env_config(env_config)
    env = make_env(config, shield, render_mode=render_mode)
    if coverage_progress:
        env = CoverageProgressReward(env)
    wrapped = ParallelPettingZooEnv(env)
    wrapped.render_mode = render_mode
    return wrapped


def register(name: str = ENV_NAME) -> str:
    """Register :func:`env_creator` with Ray Tune under ``name`` (default :data:`ENV_NAME`);
    returns the name. Registering again is harmless."""
    register_env(name, env_creator)
    return name


def swarm_of(agent_id: str) -> int:
    """The swarm index j of an agent name ``"swarm{j}_{i}"``."""
    match = _AGENT_NAME.fullmatch(str(agent_id))
    if match is None:
        raise ValueError(f"agent id {agent_id!r} is not of the form 'swarm{{j}}_{{i}}'")
    return int(match.group(1))


def shared_policy_mapping_fn(agent_id, episode=None, **kwargs) -> str:
    """Every agent to :data:`SHARED_MODULE` (RLlib's ``policy_mapping_fn`` signature)."""
    return SHARED_MODULE


def per_swarm_policy_mapping_fn(agent_id, episode=None, **kwargs) -> str:
    """Agent ``"swarm{j}_{i}"`` to module ``"swarm{j}"`` (RLlib's ``policy_mapping_fn`` signature)."""
    return f"swarm{swarm_of(agent_id)}"


def multi_agent_spec(env_config: Mapping | None, policies: str = "shared") -> tuple[list[str], Callable]:
    """The module ids and the ``policy_mapping_fn`` of a layout, checked against the env's spaces.

    Args:
        env_config: as for :func:`env_creator`.
        policies: ``"shared"`` (one module for every agent) or ``"per_swarm"`` (module
            ``"swarm{j}"`` for the agents of swarm j).
    Returns:
        (module ids in swarm order, mapping fn), for ``PPOConfig.multi_agent(policies=...,
        policy_mapping_fn=...)``.
    Raises:
        ValueError: for an unknown layout, or when agents that map to one module have
            different observation or action spaces.
    """
    if policies not in POLICY_LAYOUTS:
        raise ValueError(f"policies must be one of {POLICY_LAYOUTS}, got {policies!r}")
    mapping_fn = shared_policy_mapping_fn if policies == "shared" else per_swarm_policy_mapping_fn
    config, shield, coverage_progress, _ = _resolve_env_config(env_config)
    env = make_env(config, shield)
    try:
        first: dict[str, str] = {}
        for agent in env.possible_agents:
            module = mapping_fn(agent)
            if module not in first:
                first[module] = agent
                continue
            other = first[module]
            for kind, space_of in (("observation", env.observation_space), ("action", env.action_space)):
                if space_of(agent) != space_of(other):
                    hint = " (give every swarm the same max_thrust, keep normalized_actions=True, or use policies='per_swarm')" if kind == "action" else ""
                    raise ValueError(
                        f"agents {other} and {agent} map to module {module!r} but have different {kind} spaces: "
                        f"{space_of(other)} and {space_of(agent)}{hint}"
                    )
    finally:
        env.close()
    return list(first), mapping_fn


class ShieldMetricsCallback(RLlibCallback):
    """Logs what the env and the shield report during training, from the agents' infos.

    Per training iteration's results, under ``result["env_runners"]["shield"]``:
    ``collisions`` (collision onsets between pairs, the env's ``metrics["collisions"]``),
    ``fallback_steps`` and ``interventions`` (agent-steps, as in ``env.shield_metrics``), each
    summed over the episodes completed so far in training (lifetime sums), and
    ``min_separation`` (the smallest clearance of any completed episode in the iteration).
    """

    KEYS = ("collisions", "fallback_steps", "interventions")

    def on_episode_step(self, *, episode, **kwargs) -> None:
        data = episode.custom_data
        if "shield" not in data:
            data["shield"] = {"onsets": 0, "fallback_steps": 0, "interventions": 0, "min_separation": float("inf")}
        acc = data["shield"]
        for info in episode.get_infos(-1).values():
            if not info or "collision_onsets" not in info:
                continue  # the reset step
            acc["onsets"] += int(info["collision_onsets"])
            acc["min_separation"] = min(acc["min_separation"], float(info["min_separation"]))
            shield = info.get("shield")
            if shield is not None:
                acc["fallback_steps"] += int(shield["fallback"])
                acc["interventions"] += int(shield["intervened"])

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
        acc = episode.custom_data.get("shield")
        if acc is None or metrics_logger is None:
            return
        # Each pair onset is counted by both agents of the pair.
        metrics_logger.log_value(("shield", "collisions"), acc["onsets"] // 2, reduce="lifetime_sum")
        metrics_logger.log_value(("shield", "fallback_steps"), acc["fallback_steps"], reduce="lifetime_sum")
        metrics_logger.log_value(("shield", "interventions"), acc["interventions"], reduce="lifetime_sum")
        metrics_logger.log_value(("shield", "min_separation"), acc["min_separation"], reduce="min")


def ppo_config(
    env_config: Mapping | None = None,
    *,
    policies: str = "shared",
    num_env_runners: int = 0,
    seed: int | None = None,
    env_name: str = ENV_NAME,
    train_batch_size: int = 4000,
    minibatch_size: int = 512,
    num_epochs: int = 10,
    lr: float = 3e-4,
    gamma: float = 0.99,
    lambda_: float = 0.95,
    fcnet_hiddens: tuple[int, ...] = (64, 64),
):
    """A ready ``PPOConfig`` for this env: registered env, multi-agent spec, env runners, seed,
    and :class:`ShieldMetricsCallback`.

    Args:
        env_config: as for :func:`env_creator`; default ``{"scenario": "thesis"}``.
        policies: ``"shared"`` or ``"per_swarm"`` (:func:`multi_agent_spec`).
        num_env_runners: remote env runners (Ray actors, one CPU each); 0 samples in the
            driver process.
        seed: RLlib's seed (``debugging(seed=...)``): env resets and network initialisation.
            Bit-identical results also need the same ``PYTHONHASHSEED`` (RLlib keeps agent
            ids in sets).
        train_batch_size: env steps per training iteration (each step gives one sample per
            agent).
        minibatch_size, num_epochs, lr, gamma, lambda_, fcnet_hiddens: PPO's.

    Returns:
        A ``ray.rllib.algorithms.ppo.PPOConfig``; adjust it further as usual, then
        ``.build_algo()``.
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    env_config = dict(env_config or {"scenario": "thesis"})
    modules, mapping_fn = multi_agent_spec(env_config, policies)
    register(env_name)
    config = (
        PPOConfig()
        .environment(env=env_name, env_config=env_config)
        .multi_agent(policies=set(modules), policy_mapping_fn=mapping_fn)
        .env_runners(num_env_runners=int(num_env_runners), num_envs_per_env_runner=1)
        .training(
            train_batch_size_per_learner=int(train_batch_size),
            minibatch_size=int(minibatch_size),
            num_epochs=int(num_epochs),
            lr=lr,
            gamma=gamma,
            lambda_=lambda_,
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=list(fcnet_hiddens), vf_share_layers=False))
        .callbacks(ShieldMetricsCallback)
    )
    if seed is not None:
        config = config.debugging(seed=int(seed))
    return config
