"""BenchMARL tasks for the registered scenarios: the swarms are BenchMARL's agent groups.

BenchMARL (MAPPO, IPPO, MASAC, QMIX, ... over TorchRL) trains on this env through
:class:`SwarmCoverageTask`, one member per registered scenario::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from swarm_cov_env.benchmarl import SwarmCoverageTask

    task = SwarmCoverageTask.THESIS.get_task()                 # the defaults of TASK_DEFAULTS
    task = SwarmCoverageTask.THESIS_WIND.get_task({"shield": "thesis", "max_cycles": 300})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()

Each env is :func:`swarm_cov_env.make_env` under :class:`~swarm_cov_env.wrappers.FlatInfos`
(TorchRL stacks every info entry into a tensor) in TorchRL's ``PettingZooWrapper`` with
continuous actions (normalised, ``u / u_max`` in ``Box(-1, 1)``). Agents are grouped by their name's
prefix, one group per swarm (``"swarm0"``, ``"swarm1"``, ...): with BenchMARL's default of one
network per group that is the thesis's non-cooperative setting. Every step's infos reach
BenchMARL's logs as ``collection/<swarm>/info/<key>``: the safety ``cost``
(:class:`~swarm_cov_env.config.CostConfig`), ``collision``, ``min_separation`` and the shield's
report (``shield_intervened``, ``shield_correction``, ``shield_guarantee_holds``, ...); the task
adds ``collection/cost`` and ``collection/shield_intervened`` over all agents.

A task's config (``get_task(config)``; missing keys take :data:`TASK_DEFAULTS`): ``max_cycles``
(episode length), ``shield`` (``"default"``: ``ShieldConfig()``, ``"thesis"``:
``ShieldConfig.thesis()``, ``"none"``), ``cost`` (a ``CostConfig`` kind) and ``cost_margin``
(``"near_miss"``), ``wind_error_scale`` (``WindConfig(error_scale=k)``).

BenchMARL pins ``torchrl<0.12``, older than the ``[clients]`` extra's TorchRL, so it lives in a
venv of its own (docs/clients.md; ``.ci/benchmarl.sh``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

try:
    from benchmarl.environments.common import Task, TaskClass
    from torchrl.data import Composite
    from torchrl.envs import EnvBase, PettingZooWrapper
except ImportError as error:  # pragma: no cover - depends on the venv
    raise ImportError(
        "swarm_cov_env.benchmarl needs BenchMARL, which pins torchrl<0.12 and so has a venv of its own: "
        "pip install torch==2.13.0 && pip install -e \".[benchmarl]\" torch==2.13.0 (docs/clients.md, BenchMARL)"
    ) from error

from swarm_cov_env import scenarios
from swarm_cov_env.config import CostConfig
from swarm_cov_env.factory import SHIELD_NAMES, make_env, resolve_shield

__all__ = ["SwarmCoverageTask", "SwarmCoverageClass", "TASK_DEFAULTS"]

#: Every task's config where ``get_task`` is not told otherwise.
TASK_DEFAULTS = {"max_cycles": 300, "shield": "default", "cost": "contact", "cost_margin": None,
                 "wind_error_scale": 1.0}


def _env_config(scenario: str, config: dict):
    """The scenario's EnvConfig with the task config's cost and wind-error scale (CostConfig and
    WindConfig check them)."""
    env_config = scenarios.get(scenario)
    wind = dataclasses.replace(env_config.wind, error_scale=float(config["wind_error_scale"]))
    return dataclasses.replace(env_config, cost=CostConfig(kind=config["cost"], margin=config["cost_margin"]),
                               wind=wind, max_cycles=int(config["max_cycles"]), normalized_actions=True)


class SwarmCoverageClass(TaskClass):
    """The BenchMARL task class of a registered scenario (``name`` its upper-case name)."""

    def __init__(self, name: str, config: dict | None):
        unknown = sorted(set(config or {}) - set(TASK_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown task config keys {unknown}; the keys are {sorted(TASK_DEFAULTS)}")
        full = dict(TASK_DEFAULTS, **(config or {}))
        if full["shield"] not in SHIELD_NAMES:
            raise ValueError(f"task config 'shield' must be one of {SHIELD_NAMES}, got {full['shield']!r}")
        super().__init__(name=name, config=full)

    @property
    def scenario(self) -> str:
        return self.name.lower()

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("swarm_cov_env's actions are continuous (the control input u); "
                             "use an algorithm with continuous actions")
        from swarm_cov_env.wrappers import FlatInfos

        env_config = _env_config(self.scenario, self.config)
        shield = resolve_shield(self.config["shield"])

        def make() -> EnvBase:
            env = make_env(env_config, shield=shield)
            return PettingZooWrapper(FlatInfos(env), categorical_actions=False, device=device, seed=seed,
                                     use_mask=False)

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config["max_cycles"])

    def group_map(self, env: EnvBase) -> dict:
        return env.group_map

    def _group_entries(self, env: EnvBase, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._group_entries(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "swarm_cov_env"

    @staticmethod
    def log_info(batch) -> dict:
        """The collected batch's mean cost and intervention rate over every agent of every group."""
        out = {}
        groups = [key for key in batch.get("next").keys() if key not in ("done", "terminated", "truncated", "info")]
        for name, key in (("cost", "cost"), ("shield_intervened", "shield_intervened")):
            values = [batch.get(("next", g, "info", key)).float().reshape(-1) for g in groups
                      if key in batch.get(("next", g)).get("info", {}).keys()]
            if values:
                import torch

                out[f"collection/{name}"] = torch.cat(values).mean().item()
        return out


class SwarmCoverageTask(Task):
    """One BenchMARL task per registered scenario (``SwarmCoverageTask.THESIS_WIND``, ...).

    ``get_task(config)`` takes the keys of :data:`TASK_DEFAULTS`; ``get_task()`` (and
    ``get_from_yaml()``, which BenchMARL calls without a config) uses the defaults: this package
    ships no YAML into BenchMARL's own config folder.
    """

    THESIS = None
    THESIS_WIND = None
    THESIS_MONTECARLO = None
    THESIS_MONTECARLO_WIND = None
    THESIS_WIND_GNSS = None

    @staticmethod
    def associated_class():
        return SwarmCoverageClass

    def get_from_yaml(self, path: str | None = None) -> SwarmCoverageClass:
        if path is not None:
            import yaml  # BenchMARL's Hydra brings PyYAML

            with open(path) as f:
                return self.get_task(config=yaml.safe_load(f) or {})
        return self.get_task(config={})
