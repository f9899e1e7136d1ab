"""Multi-swarm coverage: several non-cooperating swarms cover one convex area (thesis chapters 2-4).

Factories, PettingZoo-style::

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    env = msc.parallel_env(scenario="thesis")          # ParallelEnv
    aec = msc.env(scenario="thesis")                   # AEC version
    raw = msc.raw_env(scenario="thesis")               # AEC, no order-enforcing wrapper
    env = msc.parallel_env(config=my_env_config)       # any area, swarms, wind, density
    env = msc.parallel_env(family=scenarios.family(1)) # a new world at every reset (or "tier1")

The env is the PettingZoo API (spaces, agent names, action dicts, rewards, infos, rendering)
over a :class:`~swarm_cov_env.core.world.SwarmWorld`, which holds the state arrays and steps the
physics; ``env.world`` is that world, and the env's array attributes (``positions``,
``wind_estimates``, ...) are read-only views of it.
"""

from __future__ import annotations

from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from swarm_cov_env.config import EnvConfig
from swarm_cov_env.core.env import MultiSwarmCoverageEnv
from swarm_cov_env.families import ScenarioFamily
from swarm_cov_env.kernels.observations import observation_layout

__all__ = ["MultiSwarmCoverageEnv", "parallel_env", "env", "raw_env", "observation_layout"]


def parallel_env(
    scenario: str | None = None,
    *,
    config: EnvConfig | None = None,
    family: ScenarioFamily | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
) -> MultiSwarmCoverageEnv:
    """The PettingZoo ParallelEnv (see :class:`MultiSwarmCoverageEnv`)."""
    return MultiSwarmCoverageEnv(
        scenario, config=config, family=family, max_cycles=max_cycles, render_mode=render_mode,
        render_ellipses=render_ellipses,
    )


def raw_env(
    scenario: str | None = None,
    *,
    config: EnvConfig | None = None,
    family: ScenarioFamily | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
):
    """The AEC version without the order-enforcing wrapper."""
    return parallel_to_aec_wrapper(
        parallel_env(scenario, config=config, family=family, max_cycles=max_cycles, render_mode=render_mode,
                     render_ellipses=render_ellipses)
    )


def env(
    scenario: str | None = None,
    *,
    config: EnvConfig | None = None,
    family: ScenarioFamily | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
):
    """The AEC version (PettingZoo convention: ``parallel_to_aec`` with order enforcement)."""
    return parallel_to_aec(
        parallel_env(scenario, config=config, family=family, max_cycles=max_cycles, render_mode=render_mode,
                     render_ellipses=render_ellipses)
    )
