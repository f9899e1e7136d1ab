"""The registry of named configurations: the thesis's simulations as data (thesis chapters 3-4).

========================  ==============================================================
name                      what it is
========================  ==============================================================
``"thesis"``              Examples 3.1 / 3.3: area Q, two swarms of four, r = 0.2,
                          dt = 0.01, no wind. Unshielded it is Example 3.1, under
                          :class:`~swarm_cov_env.wrappers.OrcaShield` Example 3.3.
``"thesis_wind"``         Example 4.1: ``"thesis"`` plus the wind field of (4.70)-(4.72).
``"thesis_montecarlo"``   Section 3.6: starts drawn on every reset from the regions
                          [(1,0),(6,0),(2.5,6),(0,4)] and [(0,6),(8,5),(5,8),(2.5,6)], each
                          intersected with Q.
``"thesis_montecarlo_wind"`` The section 3.6 Monte Carlo in the wind of Example 4.1.
``"thesis_wind_gnss"``    Beyond the thesis: ``"thesis_wind"`` with position estimates off by
                          up to rho = 0.01 (5 % of r; uniform mode), so agents know their
                          positions as from RTK-grade GNSS (``docs/results.md``).
========================  ==============================================================

Choices the thesis leaves open (documented in ``docs/results.md``):

- ``max_speed = max_thrust = 1``: the thesis states no v_max. With v_max <= 1 the two swarms of
  Example 3.1 end on the same points, as its Figure 3.1 shows (with v_max = 2 they settle in
  mirror-image layouts instead).
- ``max_cycles = 1500`` (15 time units): enough for Lloyd to converge (every agent within 1e-2
  of its centroid) in Example 3.1 and in the wind of Example 4.1, whose per-episode bias part
  of the estimation error slows the last approach (``docs/results.md`` has the step counts).

Add your own with :func:`register`; :func:`get` returns a fresh, validated
:class:`~swarm_cov_env.config.EnvConfig`.

Scenario families, a new world at every reset in difficulty tiers 0-2, are :func:`family`
(``"tier0"``, ``"tier1"``, ``"tier2"`` by name: :func:`family_names`); their module is
:mod:`swarm_cov_env.families`.
"""

from __future__ import annotations

from collections.abc import Callable

from swarm_cov_env.config import EnvConfig, PositionErrorConfig, SwarmConfig, WindConfig
from swarm_cov_env.families import ScenarioFamily, family, family_names, get_family

__all__ = ["get", "register", "names", "THESIS_AREA", "THESIS_STARTS", "MONTECARLO_REGIONS", "family",
           "family_names", "get_family", "ScenarioFamily"]

THESIS_AREA = ((1.0, 0.0), (6.0, 0.0), (8.0, 5.0), (5.0, 8.0), (0.0, 4.0))
THESIS_STARTS = (
    ((2.0, 1.0), (2.0, 1.5), (2.5, 1.0), (2.5, 1.5)),
    ((5.0, 6.0), (5.0, 6.5), (5.5, 6.0), (5.5, 6.5)),
)
MONTECARLO_REGIONS = (
    ((1.0, 0.0), (6.0, 0.0), (2.5, 6.0), (0.0, 4.0)),
    # Not convex, and its corner (0, 6) lies outside Q: regions are any simple polygon,
    # intersected with the area.
    ((0.0, 6.0), (8.0, 5.0), (5.0, 8.0), (2.5, 6.0)),
)
THESIS_RADIUS = 0.2
THESIS_MAX_SPEED = 1.0
THESIS_DT = 0.01
THESIS_MAX_CYCLES = 1500
THESIS_WIND = WindConfig(field="thesis", error="uniform", bias_fraction=0.01, along=0.05 / 2, across=0.02 / 2)
#: rho of ``thesis_wind_gnss``: 5 % of the radius r = 0.2. Read as metres (agents of 20 cm in an
#: area about 8 m across), 1 cm: a bound on an RTK-GNSS fix (about 1 cm + 1 ppm horizontal) or a
#: camera / motion-capture estimate; docs/results.md.
THESIS_POSITION_ERROR = PositionErrorConfig(radius=0.01, error="uniform")

_REGISTRY: dict[str, Callable[[], EnvConfig]] = {}


def register(name: str, factory: Callable[[], EnvConfig], *, overwrite: bool = False) -> None:
    """Add a named scenario: ``factory()`` must return an :class:`EnvConfig`."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"scenario name must be a non-empty string, got {name!r}")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"scenario {name!r} is already registered; pass overwrite=True to replace it")
    _REGISTRY[name] = factory


def names() -> list[str]:
    """The registered scenario names, sorted."""
    return sorted(_REGISTRY)


def get(name: str) -> EnvConfig:
    """The :class:`EnvConfig` of a named scenario (a fresh object each call)."""
    try:
        factory = _REGISTRY[name]
    except (KeyError, TypeError):
        if isinstance(name, str) and name in family_names():
            raise ValueError(
                f"{name!r} is a scenario family (a new world at every reset), not one world: play it with "
                f"msc.parallel_env({name!r}) or make_env({name!r}); get_family({name!r}).draw(seed) is one of its "
                "worlds' EnvConfig"
            ) from None
        raise ValueError(
            f"unknown scenario {name!r}; known scenarios: {', '.join(names())} (families: {', '.join(family_names())})"
        ) from None
    config = factory()
    if not isinstance(config, EnvConfig):
        raise ValueError(f"scenario {name!r} factory returned {type(config).__name__}, expected EnvConfig")
    return config


def _thesis_swarm(j: int, *, starts=None, start_region=None) -> SwarmConfig:
    return SwarmConfig(
        n_agents=4,
        radius=THESIS_RADIUS,
        max_speed=THESIS_MAX_SPEED,
        max_thrust=THESIS_MAX_SPEED,
        coverage_weight=1.0,
        energy_weight=1.0,
        starts=starts,
        start_region=start_region,
        name=f"S{j + 1}",
    )


def _thesis_world(name: str, wind: WindConfig, starts=(None, None), regions=(None, None)) -> EnvConfig:
    """The thesis area and swarms with fixed ``starts`` or drawn from ``regions``, per swarm."""
    return EnvConfig(
        area=THESIS_AREA,
        swarms=tuple(_thesis_swarm(j, starts=s, start_region=r) for j, (s, r) in enumerate(zip(starts, regions))),
        wind=wind,
        dt=THESIS_DT,
        max_cycles=THESIS_MAX_CYCLES,
        name=name,
    )


def _thesis(wind: WindConfig = WindConfig(), name: str = "thesis") -> EnvConfig:
    return _thesis_world(name, wind, starts=THESIS_STARTS)


def _thesis_montecarlo(wind: WindConfig = WindConfig(), name: str = "thesis_montecarlo") -> EnvConfig:
    return _thesis_world(name, wind, regions=MONTECARLO_REGIONS)


register("thesis", _thesis)
register("thesis_wind", lambda: _thesis(THESIS_WIND, "thesis_wind"))
register("thesis_montecarlo", _thesis_montecarlo)
register("thesis_montecarlo_wind", lambda: _thesis_montecarlo(THESIS_WIND, "thesis_montecarlo_wind"))
register("thesis_wind_gnss", lambda: _thesis(THESIS_WIND, "thesis_wind_gnss").replace(position_error=THESIS_POSITION_ERROR))
