"""One way to build an env: ``make_env(config, shield)``, shared by the experiments, the RL
adapters and the command line, so that they can never build different shields."""

from __future__ import annotations

import dataclasses

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, ShieldConfig
from swarm_cov_env.families import ScenarioFamily, family_of
from swarm_cov_env.wrappers import OrcaShield

__all__ = ["make_env", "resolve_config", "resolve_shield", "shield_with", "SHIELD_NAMES"]

#: The shields by name (the scripts' ``--shield`` values, BenchMARL's task config):
#: ``ShieldConfig()``, ``ShieldConfig.thesis()`` and no shield.
SHIELD_NAMES = ("default", "thesis", "none")


def resolve_config(scenario_or_config: str | EnvConfig, *, max_cycles: int | None = None) -> EnvConfig:
    """The :class:`EnvConfig` of a scenario name or a config, with ``max_cycles`` replaced if given."""
    if isinstance(scenario_or_config, EnvConfig):
        config = scenario_or_config
    elif isinstance(scenario_or_config, str):
        config = scenarios.get(scenario_or_config)
    else:
        raise ValueError(
            f"expected a scenario name ({', '.join(scenarios.names())}) or an EnvConfig, "
            f"got {type(scenario_or_config).__name__}"
        )
    if max_cycles is not None:
        config = dataclasses.replace(config, max_cycles=max_cycles)
    return config


def resolve_shield(shield: ShieldConfig | bool | str | None) -> ShieldConfig | None:
    """A ShieldConfig, or None for no shield. ``True`` means ``ShieldConfig()`` (the default
    shield) and ``False`` means None; a name of :data:`SHIELD_NAMES` its shield."""
    if shield is True or shield == "default":
        return ShieldConfig()
    if shield is False or shield is None or shield == "none":
        return None
    if shield == "thesis":
        return ShieldConfig.thesis()
    if isinstance(shield, ShieldConfig):
        return shield
    raise ValueError(f"shield must be a ShieldConfig, True, False, None or one of {SHIELD_NAMES}, got {shield!r}")


def shield_with(shield: ShieldConfig | bool | None, **overrides) -> ShieldConfig | None:
    """:func:`resolve_shield`, then the ``overrides`` that are not None replace its fields.

    Raises ValueError when settings are given for no shield (they would be ignored).
    """
    shield = resolve_shield(shield)
    given = {k: v for k, v in overrides.items() if v is not None}
    if not given:
        return shield
    if shield is None:
        raise ValueError(f"shield settings {sorted(given)} were given without a shield; they would be ignored")
    return dataclasses.replace(shield, **given)


def make_env(
    scenario_or_config: str | EnvConfig | ScenarioFamily,
    shield: ShieldConfig | bool | None = True,
    *,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
    time_horizon: float | None = None,
    others: str | None = None,
    safety_buffer: float | None = None,
):
    """The ParallelEnv of a scenario or config, under :class:`OrcaShield` unless ``shield`` is None.

    Args:
        scenario_or_config: a scenario name (:func:`swarm_cov_env.scenarios.names`), an
            :class:`~swarm_cov_env.config.EnvConfig`, or a scenario family
            (:class:`~swarm_cov_env.families.ScenarioFamily` or its name, ``"tier1"``).
        shield: a :class:`~swarm_cov_env.config.ShieldConfig`; ``True`` (default) for
            ``ShieldConfig()``, ``None`` or ``False`` for the bare env.
        max_cycles, render_mode, render_ellipses: the env's.
        time_horizon, others, safety_buffer: when not None, replace the shield's settings of
            the same names (a ValueError without a shield).
    """
    shield = shield_with(shield, time_horizon=time_horizon, others=others, safety_buffer=safety_buffer)
    family = family_of(scenario_or_config)
    if family is not None:
        env = msc.parallel_env(family=family, max_cycles=max_cycles, render_mode=render_mode,
                               render_ellipses=render_ellipses)
    else:
        config = resolve_config(scenario_or_config, max_cycles=max_cycles)
        env = msc.parallel_env(config=config, render_mode=render_mode, render_ellipses=render_ellipses)
    return env if shield is None else OrcaShield(env, shield)
