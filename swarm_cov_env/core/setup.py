"""An :class:`~swarm_cov_env.config.EnvConfig` resolved once into everything a world needs.

:class:`WorldSetup` is built in one pass from the config: the per-agent arrays, the area and
its half-planes, the density and wind as the compiled step takes them, the reward's resolved
scale and penalty (from J_Q, the area's spread), the observation layout and bounds, the action
limits and the start samplers. The world (:class:`~swarm_cov_env.core.world.SwarmWorld`), the
env, the shield and the batch all read this record; none of them goes back to the config for
a derived quantity.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_cov_env.config import EnvConfig
from swarm_cov_env.geometry import (
    GaussianMixtureDensity,
    as_convex_polygon,
    convex_polygon_halfplanes,
    swarm_cell_moments,
)
from swarm_cov_env.kernels.layout import OUTPUT_FLOATS, STATE_FIELDS, WorldConstants, field_offsets, pack_rows
from swarm_cov_env.kernels.step import (
    ERROR_ADVERSARIAL,
    ERROR_BOUNDARY,
    ERROR_UNIFORM,
    COST_KINDS,
    REWARD_KINDS,
    WIND_CALLABLE,
    WIND_NONE,
    WIND_THESIS,
    WIND_UNIFORM,
)
from swarm_cov_env.kernels.observations import (
    ObservationScale,
    observation_bounds,
    observation_layout,
    observation_offsets,
)
from swarm_cov_env.kernels.position import disc_shape_matrices, wind_lipschitz
from swarm_cov_env.kernels.wind import wind_field

from .starts import StartSampler

__all__ = ["WorldSetup", "ERROR_CODES", "WIND_CODES"]

#: ``WindConfig.field`` and the error modes as the compiled step knows them.
WIND_CODES = {"none": WIND_NONE, "uniform": WIND_UNIFORM, "thesis": WIND_THESIS}
ERROR_CODES = {"uniform": ERROR_UNIFORM, "boundary": ERROR_BOUNDARY, "adversarial": ERROR_ADVERSARIAL}


class WorldSetup:
    """A config resolved for its worlds (read-only; one per config, shared by B worlds).

    Args:
        config: the :class:`~swarm_cov_env.config.EnvConfig`.
        scale: the :class:`~swarm_cov_env.kernels.observations.ObservationScale` the
            observation's bounds are built from; None: the world's own (a scenario family
            passes its fixed one, so that every world it draws has the same spaces).

    Attributes:
        config: the :class:`~swarm_cov_env.config.EnvConfig`.
        agent_names: ``"swarm{j}_{i}"``, swarm by swarm; ``n_agents``, ``n_swarms``.
        swarm_ids, radii, max_speeds, max_thrusts, coverage_weights, energy_weights,
            lloyd_gains: (n,) per agent.
        area: (k, 2) counter-clockwise; area_normals (k, 2), area_offsets (k,): its
            half-planes ``normals . x <= offsets``.
        dt, density, wind (the configs), wind_at (v_d(points, t), the one dispatcher
            :func:`swarm_cov_env.kernels.wind.wind_field`), position_error, position_radii (rho per
            agent), wind_lipschitz (L; 0 without a position error).
        area_mass, area_spread: the mass of Q and J_Q (the cost of one agent at Q's centre of
            mass, :meth:`area_spread`'s definition); wind_bound: a bound of ``||v_hat||`` over Q.
        reward_kind, reward_scale, reward_collision_penalty: the resolved :class:`~swarm_cov_env.config.RewardConfig`.
        n_neighbors, observation_layout, observation_low, observation_high (float32): the
            observation (:mod:`swarm_cov_env.kernels.observations`), from ``scale`` (its
            ``area_low``, ``area_high``, ``relative_speed`` are the ones of the observation).
        n_components: the density's mixture components (0 for a uniform density).
        action_scales: u_max per agent with normalised actions, else None; action_limits: the
            action Box's bound per agent.
        start_samplers: one :class:`~swarm_cov_env.core.starts.StartSampler` per swarm.
        constants: the :class:`~swarm_cov_env.kernels.layout.WorldConstants` of the compiled
            step, and ``packed`` its (float64, int64) arrays.
        state_offsets, output_offsets: the slab layouts (:mod:`swarm_cov_env.kernels.layout`).
    """

    def __init__(self, config: EnvConfig, scale: ObservationScale | None = None):
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        self.config = config
        self.agent_names = config.agent_names()
        self.n_agents, self.n_swarms = config.n_agents, config.n_swarms
        self._agents(config)
        self._geometry(config)
        self._wind(config)
        self._reward_and_observation(config, scale)
        self.start_samplers = [StartSampler(s, self.area, config.start_clearance) for s in config.swarms]
        self.n_components = self.density.weights.shape[0] if isinstance(self.density, GaussianMixtureDensity) else 0
        self.state_offsets = field_offsets(STATE_FIELDS, self.n_agents, self.n_swarms, self.n_components)
        self.output_offsets = field_offsets(OUTPUT_FLOATS, self.n_agents, self.n_swarms)
        self.constants = self._constants()
        self.packed = pack_rows([self.constants])

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["wind_at"]  # a closure: rebuilt from the config
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.wind_at = self._wind_function()

    # ------------------------------------------------------------------ construction

    def _agents(self, config: EnvConfig) -> None:
        self.swarm_ids = np.repeat(np.arange(self.n_swarms, dtype=np.int64), [s.n_agents for s in config.swarms])
        self.radii = config.per_agent("radii")
        self.max_speeds = config.per_agent("max_speed")
        self.max_thrusts = config.per_agent("max_thrust")
        self.coverage_weights = config.per_agent("coverage_weight")
        self.energy_weights = config.per_agent("energy_weight")
        self.lloyd_gains = config.per_agent("lloyd_gain")
        self.dt = config.dt
        # Normalised actions: u = a * u_max (one multiply per row, exact for u_max = 1).
        self.action_scales = self.max_thrusts.copy() if config.normalized_actions else None
        self.action_limits = np.ones(self.n_agents) if config.normalized_actions else self.max_thrusts

    def _geometry(self, config: EnvConfig) -> None:
        self.area = as_convex_polygon(config.area)
        self.area_normals, self.area_offsets = (np.ascontiguousarray(a) for a in convex_polygon_halfplanes(self.area))
        self.density = config.density
        centre = self.area.mean(axis=0)[None]
        one = np.zeros(1, int)
        whole = swarm_cell_moments(centre, one, self.area, self.density)
        self.area_mass = float(whole.masses[0])
        self.area_spread = float(swarm_cell_moments(whole.centroids, one, self.area, self.density).costs[0])

    def _wind(self, config: EnvConfig) -> None:
        self.wind = config.wind
        self.wind_at = self._wind_function()
        self.wind_bound = self._wind_speed_bound()
        pe = self.position_error = config.position_error
        rho = np.zeros(self.n_swarms) if pe is None else np.asarray(pe.radii(self.n_swarms), dtype=np.float64)
        self.position_radii = np.ascontiguousarray(rho[self.swarm_ids])
        #: L of the wind field in space (0 without position error: no term needs it).
        self.wind_lipschitz = 0.0 if pe is None else wind_lipschitz(self.wind, pe.wind_lipschitz)

    def _wind_function(self):
        """v_d(points, t), from the one dispatcher (:func:`swarm_cov_env.kernels.wind.wind_field`)."""
        velocity = self.wind.velocity if self.wind.field == "uniform" else None
        return wind_field(self.wind.field, velocity=velocity, validate=False)

    def _wind_speed_bound(self) -> float:
        """An upper bound of ``||v_hat||`` over Q: the largest wind speed plus the largest error
        (the ellipse's semi-axes scaled by ``error_scale``). For a user wind callable: from its
        declared ``WindConfig.max_speed``, else ``inf``."""
        w = self.wind
        if callable(w.field):
            if w.max_speed is None:
                return math.inf
            speed = w.max_speed
        elif w.field == "thesis":  # linear in x + y: the largest speed is at a vertex
            speed = float(np.linalg.norm(self.wind_at(self.area, 0.0), axis=1).max())
        else:
            speed = float(np.linalg.norm(w.velocity))
        k = w.error_scale  # k = 1: exactly the modelled bound (a product by 1.0 is exact)
        return speed * (1.0 + k * max(w.along, w.across)) + k * w.uncertainty_floor + 1e-6 * (1 + speed)

    def own_scale(self) -> ObservationScale:
        """The world's own :class:`~swarm_cov_env.kernels.observations.ObservationScale`: Q's
        bounding box, the wind bound, Q's mass, twice the largest ``u_max`` plus the wind bound."""
        return ObservationScale(tuple(self.area.min(axis=0)), tuple(self.area.max(axis=0)), self.wind_bound,
                                self.area_mass, 2.0 * (float(self.max_thrusts.max()) + self.wind_bound))

    def _reward_and_observation(self, config: EnvConfig, scale: ObservationScale | None) -> None:
        self.reward_kind = config.reward.kind
        self.reward_scale, self.reward_collision_penalty = config.reward.resolve(self.area_spread)
        self.n_neighbors = config.observation.neighbor_count(self.n_agents)
        self.scale = self.own_scale() if scale is None else scale
        self.area_low, self.area_high = (np.array(a, dtype=np.float64) for a in (self.scale.area_low, self.scale.area_high))
        self.relative_speed = float(self.scale.relative_speed)
        self.observation_low, self.observation_high = observation_bounds(
            self.n_swarms, self.n_neighbors, area_low=self.area_low, area_high=self.area_high,
            wind_bound=float(self.scale.wind_bound), total_mass=float(self.scale.total_mass),
            relative_speed=self.relative_speed,
        )
        self.observation_layout = observation_layout(self.n_swarms, self.n_neighbors)
        self.observation_size = int(self.observation_low.shape[0])

    def _density_arrays(self) -> tuple:
        """(kind, means, precisions, scales, base, barycentric points, weights, velocities) of the density,
        as :func:`swarm_cov_env.geometry.swarm_cell_moments` takes it (a Gaussian mixture with
        no quadrature rule: its exact moments)."""
        d = self.density
        if isinstance(d, GaussianMixtureDensity):
            bary, weights = np.zeros((0, 3)), np.zeros(0)
            velocities = np.zeros_like(d.means) if d.velocities is None else np.array(d.velocities, dtype=np.float64)
            return 1, np.array(d.means, dtype=np.float64), np.array(d.precisions, dtype=np.float64), \
                np.array(d.scales, dtype=np.float64), float(d.base), bary, weights, velocities
        return 0, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), 0.0, np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2))

    def _constants(self) -> WorldConstants:
        kind, means, precisions, scales, base, bary, weights, velocities = self._density_arrays()
        w, pe, cost = self.wind, self.position_error, self.config.cost
        return WorldConstants(
            radii=self.radii, max_speeds=self.max_speeds, max_thrusts=self.max_thrusts,
            action_scales=np.ones(self.n_agents) if self.action_scales is None else self.action_scales,
            coverage_weights=self.coverage_weights, energy_weights=self.energy_weights, swarm_ids=self.swarm_ids,
            area=self.area, area_normals=self.area_normals, area_offsets=self.area_offsets, density_means=means,
            density_precisions=precisions, density_scales=scales, density_bary=bary, density_weights=weights,
            density_velocities=velocities, wind_velocity=np.array(w.velocity, dtype=np.float64),
            position_discs=disc_shape_matrices(self.position_radii), observation_offsets=observation_offsets(self.n_swarms),
            observation_low=self.observation_low.astype(np.float64),
            observation_high=self.observation_high.astype(np.float64), state_offsets=self.state_offsets,
            output_offsets=self.output_offsets, dt=float(self.dt), density_base=base, wind_along=float(w.along),
            wind_across=float(w.across), wind_floor=float(w.uncertainty_floor), wind_mix=float(w.bias_mix),
            position_mix=0.0 if pe is None else float(pe.bias_mix), reward_scale=float(self.reward_scale),
            reward_penalty=float(self.reward_collision_penalty), wind_error_scale=float(w.error_scale),
            cost_margin=float(cost.margin or 0.0), n_swarms=int(self.n_swarms),
            normalized=int(self.action_scales is not None), density_kind=kind,
            density_moving=int(isinstance(self.density, GaussianMixtureDensity) and self.density.moving),
            wind_field=WIND_CALLABLE if callable(w.field) else WIND_CODES[w.field], wind_error=ERROR_CODES[w.error],
            position_error=int(pe is not None), position_mode=ERROR_CODES[pe.error] if pe is not None else 0,
            reward_kind=REWARD_KINDS[self.config.reward.kind], max_cycles=int(self.config.max_cycles),
            n_neighbors=int(self.n_neighbors), cost_kind=COST_KINDS[cost.kind], cost_squared=int(cost.squared),
        )

    def with_reward(self, scale: float, collision_penalty: float, kind: str | None = None) -> "WorldSetup":
        """This setup with another resolved reward scale and collision penalty (the env's
        ``reward_scale`` and ``reward_collision_penalty`` set by hand) and, given ``kind``, another
        :class:`~swarm_cov_env.config.RewardConfig` kind."""
        other = object.__new__(type(self))
        other.__dict__.update(self.__dict__)
        other.reward_scale, other.reward_collision_penalty = float(scale), float(collision_penalty)
        other.reward_kind = self.reward_kind if kind is None else kind
        other.constants = self.constants._replace(reward_scale=float(scale), reward_penalty=float(collision_penalty),
                                                  reward_kind=REWARD_KINDS[other.reward_kind])
        other.packed = pack_rows([other.constants])
        return other

    # ------------------------------------------------------------------ derived

    @property
    def is_calm(self) -> bool:
        """No wind and no measurement error: every uncertainty ellipse is the point 0."""
        return self.wind.is_calm
