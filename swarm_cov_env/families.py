"""Scenario families: a new world drawn at every reset, in three difficulty tiers (beyond the thesis).

A registered scenario is one fixed world (the thesis pentagon, two swarms of four). A family is
a distribution over worlds: ``msc.parallel_env(family=family(1))`` (or ``scenario="tier1"``)
draws a new area, wind, density and set of agents' bodies from it at every ``reset(seed=s)``,
the same world for the same s. A policy trained on some seeds of a family and evaluated on
others is tested on worlds it has never seen (Procgen's train and test levels,
Safety-Gymnasium's levels 0 / 1 / 2).

=====  ====================================================================================
tier   what is drawn
=====  ====================================================================================
0      convex areas of 4-8 vertices at the thesis's scale (30 to 50 area units, redrawn until
       one fits the box; the thesis's Q has 42.5), calm air, the uniform density, equal swarms
       (r = 0.2, v_max = u_max = 1); the agents' discs cover about 3 % of the area
1      tier 0, and: areas of 15 to 40 units stretched up to 1 : 3 (thin areas), a uniform wind
       of random direction and a strength up to 0.3 with the thesis's measurement model
       (uniform errors, semi-axes 2.5 % and 1 % of the wind speed, a 1 % bias), a
       Gaussian-mixture density of ``components`` bumps over a floor, and swarms that differ
       in radius (0.15-0.25), speed (0.8-1.2) and thrust (0.9-1.1 times the speed)
2      tier 1, and: the mixture's means move (0.05-0.2 per time unit, bouncing off the
       area's edges), adversarial wind errors (every error toward the agent's nearest other),
       position errors of up to 5 % of the radius, and crowded areas (the agents' discs cover
       5-10 % of the area; 2-10 % in tier 1)
=====  ====================================================================================

What stays fixed within one env (PettingZoo needs it): the agents (``n_swarms`` swarms of
``agents_per_swarm``), the step ``dt``, ``max_cycles``, the number of density components, and
the spaces. Actions are normalised (``u / u_max``, ``Box(-1, 1)``: the thrusts differ per draw);
observations keep the world's own coordinates, and their bounds are the family's
(:meth:`ScenarioFamily.observation_scale`): every area lies in the box ``[0, 8]^2``, every
wind estimate within the family's wind bound, every cell mass within the box's mass. The
registered families ``"tier0"``, ``"tier1"``, ``"tier2"`` are :func:`family` with its defaults.

Train and test worlds: :data:`TRAIN_SEEDS` and :data:`TEST_SEEDS` are disjoint seed ranges
(``baselines/generalize.py`` trains on the first and reports on the second).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from swarm_cov_env.config import EnvConfig, PositionErrorConfig, SwarmConfig, WindConfig
from swarm_cov_env.geometry import GaussianMixtureDensity, points_in_convex_polygon, polygon_area
from swarm_cov_env.kernels.observations import ObservationScale

__all__ = ["ScenarioFamily", "family", "family_names", "get_family", "family_of", "resolve_family", "TIERS", "TRAIN_SEEDS",
           "TEST_SEEDS", "BOX"]

TIERS = (0, 1, 2)
#: Every drawn area lies in this box (the observation's position bounds).
BOX = (0.0, 8.0)
#: The seeds of the training worlds and of the held-out test worlds (never drawn in training).
TRAIN_SEEDS = range(0, 1_000_000)
TEST_SEEDS = range(1_000_000, 1_000_100)

_MARGIN = 0.25  # between a drawn area and the box
_MAX_WIND = 0.3
_ALONG, _ACROSS, _BIAS = 0.05 / 2, 0.02 / 2, 0.01  # the thesis's ellipse (4.71)-(4.72)
_MAX_RADIUS, _MAX_SPEED, _MAX_THRUST_RATIO = 0.25, 1.2, 1.1
_POSITION_ERROR = 0.05  # of the radius, tier 2
_DENSITY_FLOOR = 0.2  # of the mean density


@dataclass(frozen=True)
class ScenarioFamily:
    """A distribution over worlds of one tier; :meth:`draw` gives world s.

    Args:
        tier: 0, 1 or 2 (the module's table).
        n_swarms: N >= 1 swarms.
        agents_per_swarm: agents in each swarm, >= 1.
        max_cycles: steps per episode.
        dt: the Euler step.
        components: Gaussian bumps of the tier 1 and 2 densities (>= 1).
        worlds: None (default): ``reset(seed=s)`` draws world s, and a reset without a seed a
            world of :data:`TRAIN_SEEDS`. A range of world seeds: the env draws only those
            worlds, ``reset(seed=s)`` world ``worlds[s % len(worlds)]`` and a reset without a
            seed one of them at random (a finite training set of levels, as Procgen's
            ``num_levels``; ``worlds=TEST_SEEDS`` the held-out ones).
    """

    tier: int = 0
    n_swarms: int = 2
    agents_per_swarm: int = 4
    max_cycles: int = 1000
    dt: float = 0.01
    components: int = 2
    worlds: range | None = None

    def __post_init__(self):
        if self.tier not in TIERS:
            raise ValueError(f"tier must be one of {TIERS}, got {self.tier!r}")
        for name in ("n_swarms", "agents_per_swarm", "max_cycles", "components"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be finite and > 0, got {self.dt!r}")
        if self.worlds is not None and not (isinstance(self.worlds, range) and len(self.worlds) > 0
                                            and self.worlds.start >= 0 and self.worlds.step > 0):
            raise ValueError(f"worlds must be None or a non-empty range of seeds >= 0, got {self.worlds!r}")

    @property
    def name(self) -> str:
        return f"tier{self.tier}"

    @property
    def n_agents(self) -> int:
        return self.n_swarms * self.agents_per_swarm

    # ------------------------------------------------------------------ bounds

    def wind_bound(self) -> float:
        """A bound of ``||v_hat||`` for every world of the family (in calm air the rounding margin
        of a world's own bound, 1e-6, so that no observation bound is a point)."""
        if self.tier == 0:
            return 1e-6
        return _MAX_WIND * (1.0 + max(_ALONG, _ACROSS)) + 1e-6 * (1 + _MAX_WIND)

    def observation_scale(self) -> ObservationScale:
        """The bounds every world of the family observes in: the box ``[0, 8]^2``, the family's
        wind bound, the box's mass under the largest density drawn, and twice the largest
        ``u_max`` plus the wind bound as the relative-speed bound."""
        lo, hi = BOX
        wind = self.wind_bound()
        thrust = 1.0 if self.tier == 0 else _MAX_SPEED * _MAX_THRUST_RATIO
        return ObservationScale((lo, lo), (hi, hi), wind, (hi - lo) ** 2, 2.0 * (thrust + wind))

    # ------------------------------------------------------------------ draws

    def world_seed(self, seed: int | None, rng: np.random.Generator) -> int:
        """The seed of the world a reset draws (see ``worlds``): for ``reset(seed=s)`` world s
        (or ``worlds[s % len(worlds)]``), for a reset without a seed one drawn from ``rng``."""
        choices = TRAIN_SEEDS if self.worlds is None else self.worlds
        if seed is None:
            return int(choices[int(rng.integers(len(choices)))])
        return int(seed) if self.worlds is None else int(self.worlds[int(seed) % len(self.worlds)])

    def draw(self, seed: int) -> EnvConfig:
        """World ``seed`` of the family (the same config for the same seed, in any process)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {seed!r}")
        rng = np.random.default_rng([int(seed), self.tier, 0x5C0F])
        swarms = self._swarms(rng)
        area = self._area(rng, swarms)
        wind = self._wind(rng)
        density = self._density(rng, area)
        position_error = None
        if self.tier == 2:
            position_error = PositionErrorConfig(radius=tuple(_POSITION_ERROR * s.radius for s in swarms))
        return EnvConfig(
            area=area, swarms=swarms, wind=wind, density=density, dt=float(self.dt), max_cycles=int(self.max_cycles),
            normalized_actions=True, name=f"{self.name}-{int(seed)}", position_error=position_error,
        )

    def _swarms(self, rng) -> tuple[SwarmConfig, ...]:
        swarms = []
        for j in range(self.n_swarms):
            if self.tier == 0:
                radius, speed, thrust = 0.2, 1.0, 1.0
            else:
                radius = float(rng.uniform(0.15, _MAX_RADIUS))
                speed = float(rng.uniform(0.8, _MAX_SPEED))
                thrust = float(speed * rng.uniform(0.9, _MAX_THRUST_RATIO))
            swarms.append(SwarmConfig(n_agents=self.agents_per_swarm, radius=radius, max_speed=speed,
                                      max_thrust=thrust, name=f"S{j + 1}"))
        return tuple(swarms)

    def _area(self, rng, swarms) -> tuple:
        """A convex polygon of 4-8 vertices: points around a circle, their hull, stretched (tier
        1 and 2: up to 1 : 3), turned, scaled to its drawn size and placed in the box (drawn
        again while it does not fit)."""
        lo, hi = BOX
        room = hi - lo - 2 * _MARGIN
        for _ in range(100):
            k = int(rng.integers(4, 9))
            angles = 2 * np.pi * (np.arange(k) + rng.uniform(-0.3, 0.3, k)) / k + rng.uniform(0, 2 * np.pi)
            points = rng.uniform(0.8, 1.0, k)[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
            if self.tier > 0:
                points[:, 0] *= rng.uniform(1.0, 3.0)
            turn = rng.uniform(0, 2 * np.pi)
            c, s = math.cos(turn), math.sin(turn)
            points = points @ np.array([[c, s], [-s, c]])
            hull = ConvexHull(points)
            if len(hull.vertices) < 4:
                continue
            points = points[hull.vertices]
            target = self._target_area(rng, swarms)
            points *= math.sqrt(target / polygon_area(points))
            extent = points.max(axis=0) - points.min(axis=0)
            if extent.max() > room:  # too long for the box: drawn again (its size is the tier's)
                continue
            corner = lo + _MARGIN + rng.uniform(0, 1, 2) * (room - extent)
            points = points - points.min(axis=0) + corner
            return tuple(map(tuple, points.tolist()))
        raise RuntimeError("could not draw a convex area in 100 tries")  # pragma: no cover - p ~ 0

    def _target_area(self, rng, swarms) -> float:
        if self.tier == 0:
            return float(rng.uniform(30.0, 50.0))
        if self.tier == 1:
            return float(rng.uniform(15.0, 40.0))
        discs = sum(s.n_agents * math.pi * s.radius ** 2 for s in swarms)
        return discs / float(rng.uniform(0.05, 0.10))  # the discs cover 5-10 % of it

    def _wind(self, rng) -> WindConfig:
        if self.tier == 0:
            return WindConfig()
        speed, heading = float(rng.uniform(0.0, _MAX_WIND)), float(rng.uniform(0, 2 * np.pi))
        return WindConfig(
            field="uniform", velocity=(speed * math.cos(heading), speed * math.sin(heading)),
            error="uniform" if self.tier == 1 else "adversarial", bias_fraction=_BIAS, along=_ALONG, across=_ACROSS,
        )

    def _density(self, rng, area):
        """Tier 0: uniform. Else ``components`` Gaussian bumps with means in the area and
        standard deviations of 0.1-0.3 of its size, over a floor, the mean density about 1."""
        if self.tier == 0:
            return None
        q = np.asarray(area)
        size = math.sqrt(polygon_area(q))
        c = self.components
        means = _points_in(rng, q, c)
        sigmas = rng.uniform(0.1, 0.3, (c, 2)) * size
        turn = rng.uniform(0, np.pi, c)
        cos, sin = np.cos(turn), np.sin(turn)
        rot = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)  # (c, 2, 2)
        covariances = rot @ (sigmas[:, :, None] * np.eye(2) * sigmas[:, None, :]) @ np.transpose(rot, (0, 2, 1))
        total = polygon_area(q)
        weights = (1.0 - _DENSITY_FLOOR) * total * rng.dirichlet(np.ones(c))
        velocities = None
        if self.tier == 2:
            speed = rng.uniform(0.05, 0.2, c)
            heading = rng.uniform(0, 2 * np.pi, c)
            velocities = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1)
        return GaussianMixtureDensity(weights, means, covariances, base=_DENSITY_FLOOR, velocities=velocities)


def _points_in(rng, polygon: np.ndarray, m: int) -> np.ndarray:
    """m points uniform in the convex polygon's inner half (shrunk toward its centroid), by
    rejection from its bounding box."""
    centre = polygon.mean(axis=0)
    inner = centre + 0.5 * (polygon - centre)
    lo, hi = inner.min(axis=0), inner.max(axis=0)
    out = []
    while len(out) < m:
        p = rng.uniform(lo, hi)
        if points_in_convex_polygon(p[None], inner)[0]:
            out.append(p)
    return np.array(out)


_FAMILIES = {f"tier{t}": t for t in TIERS}


def family(tier: int, *, n_swarms: int = 2, agents_per_swarm: int = 4, max_cycles: int = 1000, dt: float = 0.01,
           components: int = 2, worlds: range | None = None) -> ScenarioFamily:
    """The :class:`ScenarioFamily` of ``tier`` (0, 1 or 2) with these fixed sizes (and, given
    ``worlds``, only those worlds)."""
    return ScenarioFamily(tier=tier, n_swarms=n_swarms, agents_per_swarm=agents_per_swarm, max_cycles=max_cycles,
                          dt=dt, components=components, worlds=worlds)


def family_names() -> list[str]:
    """The registered family names: ``"tier0"``, ``"tier1"``, ``"tier2"``."""
    return sorted(_FAMILIES)


def get_family(name: str) -> ScenarioFamily:
    """The family registered as ``name`` (:func:`family` of its tier with the defaults)."""
    if name not in _FAMILIES:
        raise ValueError(f"unknown family {name!r}; known families: {', '.join(family_names())}")
    return family(_FAMILIES[name])


def family_of(scenario_or_config) -> "ScenarioFamily | None":
    """The family a factory's ``scenario_or_config`` argument names (a :class:`ScenarioFamily`,
    or a registered family's name), else None (a scenario name or an EnvConfig)."""
    if isinstance(scenario_or_config, ScenarioFamily):
        return scenario_or_config
    if isinstance(scenario_or_config, str) and scenario_or_config in family_names():
        return get_family(scenario_or_config)
    return None


def resolve_family(scenario, config, family) -> "ScenarioFamily | None":
    """An env's family from its arguments: ``family``, or the registered family ``scenario``
    names, else None (a fixed scenario or config); ValueError for two of them at once."""
    if family is not None:
        if not isinstance(family, ScenarioFamily):
            raise ValueError(f"family must be a ScenarioFamily (swarm_cov_env.scenarios.family(tier)), got "
                             f"{type(family).__name__}")
        if scenario is not None or config is not None:
            raise ValueError("give a family, a scenario name or a config, not two of them")
        return family
    named = family_of(scenario) if isinstance(scenario, str) else None
    if named is not None and config is not None:
        raise ValueError(f"give a scenario name or a config, not both (got scenario={scenario!r} and a config)")
    return named
