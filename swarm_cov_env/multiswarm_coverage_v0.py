"""Multi-swarm coverage: several non-cooperating swarms cover one convex area (thesis chapters 2-4).

Factories, PettingZoo-style::

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    env = msc.parallel_env(scenario="thesis")          # ParallelEnv
    aec = msc.env(scenario="thesis")                   # AEC version
    raw = msc.raw_env(scenario="thesis")               # AEC, no order-enforcing wrapper
    env = msc.parallel_env(config=my_env_config)       # any area, swarms, wind, density

The env holds the state and the API; the numbers come from pure kernels: per-swarm Voronoi
moments (:mod:`swarm_cov_env.geometry`), the wind and its measurement model
(:mod:`swarm_cov_env.wind`) and continuous collision checks (:mod:`swarm_cov_env.collisions`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle, seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper, parallel_to_aec

from swarm_cov_env import scenarios
from swarm_cov_env.collisions import update_contacts
from swarm_cov_env.config import EnvConfig
from swarm_cov_env.coverage import clip_to_disc, energy_criterion_rates
from swarm_cov_env.observations import observation_layout, observation_rows
from swarm_cov_env.geometry import (
    as_convex_polygon,
    convex_polygon_halfplanes,
    swarm_cell_moments,
)
from swarm_cov_env.geometry.polygon import _project_unchecked
from swarm_cov_env.geometry.voronoi import _swarm_cell_moments_unchecked
from swarm_cov_env.wind import (
    _adversarial_unchecked,
    _nearest_other_unchecked,
    _sample_unchecked,
    _thesis_wind_unchecked,
    _uncertainty_ellipses_unchecked,
    draw_bias_directions,
    wind_field,
)

__all__ = ["MultiSwarmCoverageEnv", "parallel_env", "env", "raw_env", "observation_layout"]

class MultiSwarmCoverageEnv(ParallelEnv, EzPickle):
    """Coverage control by N non-cooperating swarms sharing a convex area Q.

    Each swarm j partitions Q into the Voronoi cells of its own agents only (2.1), so the
    partitions of different swarms overlap, and each agent is drawn toward the centre of mass
    of its own cell. Agents of different swarms therefore head for the same places and collide
    unless something (the :class:`~swarm_cov_env.wrappers.OrcaShield`) stops them.

    ## Agents
    ``"swarm{j}_{i}"``: agent i of swarm j, swarm by swarm (``possible_agents`` order; the rows
    of :attr:`positions` follow it).

    ## Action space
    The control input u of (4.1), ``Box(-u_max, u_max, (2,), float32)``, u_max the swarm's
    ``max_thrust``. The actuator limit is the disc ``||u|| <= u_max`` (thesis assumption 7): an
    action outside it is scaled radially onto it and ``infos[a]["action_clipped"]`` is True.
    Non-finite actions, wrong shapes and unknown agent names raise ``ValueError`` and leave the
    state unchanged.

    ## Dynamics
    Forward Euler of (4.1) with step ``dt``: ``x(t + dt) = x(t) + dt (u + v_d(x(t), t))``,
    the velocity constant over the step. The area is a wall: an agent the dynamics would carry
    out of Q is put on its boundary (nearest point) and ``infos[a]["boundary_contact"]`` is
    True. Collisions (2.20) are checked continuously over each step.

    ## Observation space
    A flat ``float32`` Box, the same layout for every agent (N swarms, K neighbours; K =
    ``config.observation.neighbor_count(n)``):

    =========  ==========================  ============================================
    index      entry                       bounds
    =========  ==========================  ============================================
    0:2        position x                  bounding box of Q
    2:2+N      swarm id, one-hot           [0, 1]
    +2         wind estimate v_hat (4.4)   +-(largest wind speed over Q + error)
    +2         centroid offset CM_V - x    +-(size of Q's bounding box)
    +1         cell mass M_V (2.5)         [0, mass of Q]
    6 per      nearest other agents, by    rel. position x_B - x_A: +-box size;
    neighbour  distance: rel. position (2),  rel. velocity v_B - v_A (last step): +-2 (u_max
               rel. velocity (2), same-      + wind bound); flags in [0, 1]. Padding rows
               swarm flag, present flag    are all zero (present = 0).
    =========  ==========================  ============================================

    ``observation_layout(N, K)`` returns the slices by name.
    :class:`~swarm_cov_env.policies.LloydPolicy` acts on exactly these observations.

    ## Rewards
    Per agent (swarms do not cooperate), ``RewardConfig``:

    - ``"energy"`` (default): the integrand of the energy-efficient criterion (2.10) over the
      step, at the state reached: ``-dt (s ||M_V (x - CM_V)||^2 + r_e ||u||^2)``;
    - ``"swarm_cost"``: ``-dt H_j``, the coverage cost (2.3) of the agent's swarm;

    minus ``collision_penalty`` if the agent touched another agent during the step, times
    ``scale``.

    ## Starting state
    Fixed starts from the config, or starts drawn uniformly from each swarm's start region
    intersected with Q, at least the agent's radius (``start_clearance``) from the boundary and
    more than r_A + r_B from every other agent, from the env's own generator seeded by
    ``reset(seed=...)``. ``reset(options={"positions": (n, 2) array})`` sets them explicitly.

    ## Episode end
    No termination; every agent is truncated after ``max_cycles`` steps.

    ## Infos
    ``position``, ``velocity`` (realised this step), ``collision`` (touched another agent this
    step), ``collision_onsets``, ``min_separation`` (smallest clearance
    ``||x_A - x_B|| - r_A - r_B`` to any other agent during the step), ``coverage_cost`` (H_j of
    its swarm), ``action_clipped``, ``boundary_contact``.

    ## Arguments
    ``scenario`` (a name from :func:`swarm_cov_env.scenarios.names`) or ``config`` (an
    :class:`~swarm_cov_env.config.EnvConfig`), ``max_cycles`` (overrides the config's),
    ``render_mode`` (None, ``"human"`` or ``"rgb_array"``), ``render_ellipses`` (draw each
    agent's wind-uncertainty ellipse).

    ## Version history
    * v0: initial release.
    """

    metadata = {
        "name": "multiswarm_coverage_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | None = "thesis",
        *,
        config: EnvConfig | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        render_ellipses: bool = False,
    ):
        EzPickle.__init__(
            self, scenario=scenario, config=config, max_cycles=max_cycles, render_mode=render_mode,
            render_ellipses=render_ellipses,
        )
        if config is None:
            config = scenarios.get(scenario)
        elif not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        if max_cycles is not None:
            config = dataclasses.replace(config, max_cycles=max_cycles)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.config = config
        self.render_mode = render_mode
        self.render_ellipses = bool(render_ellipses)
        # Positions of every step of the episode, kept only when rendering (for the trails).
        self.trajectory: list[np.ndarray] = []

        # Fixed world data, in possible_agents order.
        self.area = as_convex_polygon(config.area)
        self._area_normals, self._area_offsets = convex_polygon_halfplanes(self.area)
        self.possible_agents = config.agent_names()
        self.agents = []
        self.n_agents = len(self.possible_agents)
        self.n_swarms = config.n_swarms
        self.swarm_ids = np.repeat(np.arange(self.n_swarms, dtype=np.int64), [s.n_agents for s in config.swarms])
        self.radii = config.per_agent("radii")
        self.max_speeds = config.per_agent("max_speed")
        self.max_thrusts = config.per_agent("thrust_limit")
        self.coverage_weights = config.per_agent("coverage_weight")
        self.energy_weights = config.per_agent("energy_weight")
        self.lloyd_gains = config.per_agent("lloyd_gain")
        self.dt = config.dt
        self.max_cycles = config.max_cycles
        self.density = config.density
        w = config.wind
        self._wind = _wind_function(w)
        self._n_neighbors = config.observation.neighbor_count(self.n_agents)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}

        self._build_spaces()
        self._start_samplers = [_StartSampler(s, self.area, config.start_clearance) for s in config.swarms]
        self._renderer = None
        self.np_random, self._np_random_seed = seeding.np_random(None)
        self._reset_state(self._initial_positions())

    # ------------------------------------------------------------------ spaces

    def _build_spaces(self) -> None:
        lo, hi = self.area.min(axis=0), self.area.max(axis=0)
        size = hi - lo
        wind_bound = self._wind_bound()
        total_mass = float(swarm_cell_moments(self.area.mean(axis=0)[None], np.zeros(1, int), self.area, self.density).masses[0])
        rel_vel = 2.0 * (float(self.max_thrusts.max()) + wind_bound)
        n_sw, k = self.n_swarms, self._n_neighbors
        low = np.concatenate(
            [lo, np.zeros(n_sw), [-wind_bound] * 2, -size, [0.0], np.tile([-size[0], -size[1], -rel_vel, -rel_vel, 0, 0], k)]
        )
        high = np.concatenate(
            [hi, np.ones(n_sw), [wind_bound] * 2, size, [total_mass * (1 + 1e-9)], np.tile([size[0], size[1], rel_vel, rel_vel, 1, 1], k)]
        )
        self._obs_low, self._obs_high = low.astype(np.float32), high.astype(np.float32)
        self.observation_layout = observation_layout(n_sw, k)
        self.observation_spaces = {
            a: spaces.Box(self._obs_low, self._obs_high, dtype=np.float32) for a in self.possible_agents
        }
        self.action_spaces = {
            a: spaces.Box(-np.float32(u), np.float32(u), shape=(2,), dtype=np.float32)
            for a, u in zip(self.possible_agents, self.max_thrusts)
        }
        n = self.n_agents
        state_low = np.concatenate([np.tile(lo, n), np.full(2 * n, -rel_vel / 2), np.full(2 * n, -wind_bound), np.tile(lo, n), np.zeros(n)])
        state_high = np.concatenate([np.tile(hi, n), np.full(2 * n, rel_vel / 2), np.full(2 * n, wind_bound), np.tile(hi, n), np.full(n, total_mass * (1 + 1e-9))])
        self.state_space = spaces.Box(state_low.astype(np.float32), state_high.astype(np.float32), dtype=np.float32)

    def _wind_bound(self) -> float:
        """An upper bound of ||v_hat|| over Q: the largest wind speed plus the largest error."""
        w = self.config.wind
        if callable(w.field):
            return math.inf
        speeds = np.linalg.norm(self._wind(self.area, 0.0), axis=1)  # linear in x + y: max at a vertex
        speed = float(speeds.max()) if w.field == "thesis" else float(np.linalg.norm(w.velocity))
        return speed * (1.0 + max(w.along, w.across)) + w.uncertainty_floor + 1e-6 * (1 + speed)

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ reset

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random, self._np_random_seed = seeding.np_random(seed)
        options = dict(options or {})
        positions = options.pop("positions", None)
        if options:  # Gymnasium convention: other options are ignored, but never silently
            import gymnasium

            gymnasium.logger.warn(f"reset ignores unknown options {sorted(options)}; known: 'positions'")
        if positions is None:
            positions = self._initial_positions()
        else:
            positions = self._validate_positions(positions)
        self._reset_state(positions)
        self.agents = list(self.possible_agents)
        observations = self._observations()
        infos = self._infos(
            np.zeros(self.n_agents, bool), np.zeros(self.n_agents, int), self._start_clearance,
            np.zeros(self.n_agents, bool), np.zeros(self.n_agents, bool),
        )
        return observations, infos

    def _initial_positions(self) -> np.ndarray:
        fixed = [np.asarray(s.starts, float) if s.starts is not None else None for s in self.config.swarms]
        placed = [f for f in fixed if f is not None]
        placed_radii = [self.radii[self.swarm_ids == j] for j, f in enumerate(fixed) if f is not None]
        out = []
        for j, (sampler, f) in enumerate(zip(self._start_samplers, fixed)):
            if f is None:
                f = sampler.sample(
                    self.np_random,
                    np.concatenate(placed) if placed else np.zeros((0, 2)),
                    np.concatenate(placed_radii) if placed_radii else np.zeros(0),
                    self.radii[self.swarm_ids == j],
                )
                placed.append(f)
                placed_radii.append(self.radii[self.swarm_ids == j])
            out.append(f)
        return np.concatenate(out).astype(np.float64)

    def _validate_positions(self, positions) -> np.ndarray:
        positions = np.array(positions, dtype=np.float64)
        if positions.shape != (self.n_agents, 2) or not np.all(np.isfinite(positions)):
            raise ValueError(
                f"reset option 'positions' must be a finite ({self.n_agents}, 2) array, got shape {positions.shape}"
            )
        outside = self._area_normals @ positions.T > self._area_offsets[:, None] + 1e-12
        if outside.any():
            bad = self.possible_agents[int(np.flatnonzero(outside.any(axis=0))[0])]
            raise ValueError(f"reset option 'positions': {bad} lies outside the area")
        return positions

    def _reset_state(self, positions: np.ndarray) -> None:
        n = self.n_agents
        self.positions = positions
        self.velocities = np.zeros((n, 2))
        self.commands = np.zeros((n, 2))
        self.num_steps = 0
        self.time = 0.0
        self._in_contact = np.zeros((n, n), dtype=np.bool_)
        d = np.linalg.norm(positions[:, None] - positions[None], axis=-1) - (self.radii[:, None] + self.radii[None])
        np.fill_diagonal(d, np.inf)
        self._in_contact[:] = d <= 0
        self._start_clearance = d.min(axis=1)  # each agent's clearance at the start, for reset's infos
        self._bias_directions = draw_bias_directions(self.np_random, n)
        self.metrics = {
            "steps": 0,
            "collisions": 0,
            "contact_steps": 0,
            "min_separation": float(d.min()) if n > 1 else math.inf,
            "boundary_contacts": 0,
            "clipped_actions": 0,
        }
        self._update_cells()
        self._measure_wind()
        if self.render_mode is not None:
            self.trajectory = [positions.copy()]

    # ------------------------------------------------------------------ step

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        return self.step_commands(self.actions_to_array(actions))           # validated first

    def step_commands(self, commands: np.ndarray):
        """:meth:`step` with the actions already validated and stacked, (n, 2) float64 rows in
        ``possible_agents`` order (as :meth:`actions_to_array` returns them). For wrappers
        that computed the commands themselves (``OrcaShield``); no further checks."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        u, clipped = clip_to_disc(commands, self.max_thrusts)                 # assumption 7
        start = self.positions
        velocities = u + self.true_wind                                       # (4.1)
        end = start + self.dt * velocities                                    # forward Euler
        outside = np.any(self._area_normals @ end.T > self._area_offsets[:, None], axis=0)
        if outside.any():                                                     # the area is a wall
            end[outside] = _project_unchecked(np.ascontiguousarray(end[outside]), self.area)
        min_clear, touched, onsets, n_onsets, n_pairs = update_contacts(start, end, self.radii, self._in_contact)

        self.positions = end
        self.velocities = (end - start) / self.dt
        self.commands = u
        self.num_steps += 1
        self.time = self.num_steps * self.dt
        self._update_cells()
        self._measure_wind()
        if self.render_mode is not None:
            self.trajectory.append(end.copy())

        m = self.metrics
        m["steps"] = self.num_steps
        m["collisions"] += int(n_onsets)
        m["contact_steps"] += int(n_pairs)
        if self.n_agents > 1:
            m["min_separation"] = min(m["min_separation"], float(min_clear.min()))
        m["boundary_contacts"] += int(outside.sum())
        m["clipped_actions"] += int(clipped.sum())

        rewards = self._rewards(u, touched)
        truncated = self.num_steps >= self.max_cycles
        observations = self._observations()
        infos = self._infos(touched, onsets, min_clear, clipped, outside)
        agents = self.possible_agents
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, truncated)
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def actions_to_array(self, actions) -> np.ndarray:
        """Validate an action dict and stack it into (n, 2) float64 rows (zeros for dead agents).

        Raises ValueError naming the agent for unknown names, missing live agents, wrong
        shapes and non-finite values; nothing is changed when it raises.
        """
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> (2,) array, got {type(actions).__name__}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent name(s) {unknown}; agents are {self.possible_agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}; every live agent must act")
        u = np.zeros((self.n_agents, 2))
        if len(actions) == self.n_agents:  # the common case: one (2,) action per agent
            try:
                stacked = np.array([actions[a] for a in self.possible_agents], dtype=np.float64)
            except (TypeError, ValueError):
                stacked = None
            if stacked is not None and stacked.shape == (self.n_agents, 2) and np.isfinite(stacked).all():
                return stacked
        for agent, action in actions.items():  # slow path: find and name the bad action
            try:
                a = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"action of {agent} must be a (2,) float array, got {action!r}") from None
            if a.shape != (2,):
                raise ValueError(f"action of {agent} must have shape (2,), got shape {a.shape}")
            if not (math.isfinite(a[0]) and math.isfinite(a[1])):
                raise ValueError(f"action of {agent} must be finite, got {a.tolist()}")
            u[self._index[agent]] = a
        return u

    # ------------------------------------------------------------------ derived quantities

    def _update_cells(self) -> None:
        # Inputs were validated at construction and in step(): the unchecked kernel.
        cells = _swarm_cell_moments_unchecked(self.positions, self.swarm_ids, self.area, self.density)
        self.cell_masses = cells.masses
        self.cell_centroids = cells.centroids
        self.coverage_costs = np.bincount(self.swarm_ids, weights=cells.costs, minlength=self.n_swarms)

    def _measure_wind(self) -> None:
        """v_d at the agents, its uncertainty ellipses, and this step's estimate v_hat (4.4)-(4.10)."""
        w = self.config.wind
        self.true_wind = self._wind(self.positions, self.time)
        self.uncertainty = _uncertainty_ellipses_unchecked(self.true_wind, w.along, w.across, w.uncertainty_floor)  # (4.71)-(4.72)
        if w.error == "adversarial":
            self.measurement_errors = _adversarial_unchecked(self.uncertainty, _nearest_other_unchecked(self.positions))
        else:
            self.measurement_errors = _sample_unchecked(self.np_random, self.uncertainty, w.error, self._bias_directions, w.bias_mix)
        self.wind_estimates = self.true_wind + self.measurement_errors  # (4.10)

    def _observations(self) -> dict:
        obs = observation_rows(
            self.positions, self.velocities, self.swarm_ids, self.n_swarms, self.wind_estimates,
            self.cell_centroids, self.cell_masses, self._n_neighbors, self._obs_low, self._obs_high,
        )
        return dict(zip(self.possible_agents, obs))

    def _rewards(self, u: np.ndarray, touched: np.ndarray) -> dict:
        r = self.config.reward
        if r.kind == "energy":
            rates = energy_criterion_rates(
                self.cell_masses, self.positions, self.cell_centroids, u, self.coverage_weights, self.energy_weights
            )
            values = -self.dt * rates  # (2.10) over one step
        else:
            values = -self.dt * self.coverage_costs[self.swarm_ids]  # (2.3)
        values = r.scale * (values - r.collision_penalty * touched)
        return dict(zip(self.possible_agents, values.tolist()))

    def _infos(self, touched, onsets, min_clear, clipped, boundary) -> dict:
        costs = self.coverage_costs[self.swarm_ids].tolist()
        touched, onsets, min_clear = touched.tolist(), onsets.tolist(), min_clear.tolist()
        clipped, boundary = clipped.tolist(), boundary.tolist()
        positions, velocities = self.positions.copy(), self.velocities.copy()
        return {
            a: {
                "position": positions[i],
                "velocity": velocities[i],
                "collision": touched[i],
                "collision_onsets": onsets[i],
                "min_separation": min_clear[i],
                "coverage_cost": costs[i],
                "action_clipped": clipped[i],
                "boundary_contact": boundary[i],
            }
            for i, a in enumerate(self.possible_agents)
        }

    def state(self) -> np.ndarray:
        """Global state, float32: positions (2n), velocities (2n), wind estimates (2n), cell
        centroids (2n), cell masses (n), all in ``possible_agents`` order."""
        s = np.concatenate(
            [self.positions.ravel(), self.velocities.ravel(), self.wind_estimates.ravel(), self.cell_centroids.ravel(), self.cell_masses]
        )
        return np.clip(s, self.state_space.low, self.state_space.high).astype(np.float32)

    # ------------------------------------------------------------------ rendering

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from swarm_cov_env.render import Renderer

            self._renderer = Renderer(self)
        return self._renderer.render(self.render_mode)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def unwrapped(self):
        return self


def _wind_function(wind):
    """v_d(points (m, 2) float64, t): the built-in fields without per-call validation (the env
    only passes its own positions), a user callable through its checked wrapper."""
    if wind.field == "thesis":
        return lambda points, t: _thesis_wind_unchecked(points)
    if wind.field == "uniform":
        velocity = np.asarray(wind.velocity, dtype=np.float64)
        return lambda points, t: np.broadcast_to(velocity, points.shape).copy()
    if wind.field == "none":
        return lambda points, t: np.zeros_like(points)
    return wind_field(wind.field)  # a user callable: its output is checked on every call


class _StartSampler:
    """Uniform start positions in (start region ∩ Q) shrunk by the boundary clearance."""

    MAX_TRIES = 20000

    def __init__(self, swarm, area: np.ndarray, clearance: float | None):
        import shapely

        self.swarm = swarm
        if swarm.starts is not None:
            self.triangles = None
            return
        q = shapely.Polygon(area)
        region = q if swarm.start_region is None else shapely.Polygon(swarm.start_region)
        if not region.is_valid:
            raise ValueError(f"start_region of {swarm.name or 'swarm'} is not a simple polygon: {swarm.start_region}")
        clearance = max(swarm.radii) if clearance is None else clearance
        feasible = region.intersection(q).buffer(-clearance) if clearance > 0 else region.intersection(q)
        if feasible.is_empty or feasible.area <= 0:
            raise ValueError(
                f"start_region of {swarm.name or 'swarm'} has no room inside the area at clearance {clearance}"
            )
        tris = shapely.get_parts(shapely.constrained_delaunay_triangles(feasible))
        self.triangles = np.array([np.asarray(t.exterior.coords)[:3] for t in tris])  # (T, 3, 2)
        a, b, c = self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]
        areas = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        self.cumulative = np.cumsum(areas) / areas.sum()

    def sample(self, rng: np.random.Generator, others: np.ndarray, other_radii: np.ndarray, radii: np.ndarray) -> np.ndarray:
        placed, placed_r = list(others), list(other_radii)
        out = []
        for r in radii:
            for _ in range(self.MAX_TRIES):
                t = self.triangles[min(int(np.searchsorted(self.cumulative, rng.random())), len(self.triangles) - 1)]
                s1, s2 = rng.random(2)
                if s1 + s2 > 1.0:
                    s1, s2 = 1.0 - s1, 1.0 - s2
                p = t[0] + s1 * (t[1] - t[0]) + s2 * (t[2] - t[0])
                if not placed or np.all(np.linalg.norm(np.asarray(placed) - p, axis=1) > np.asarray(placed_r) + r):
                    break
            else:
                raise RuntimeError(
                    f"could not place {len(radii)} agents of {self.swarm.name or 'swarm'} in its start region "
                    f"more than r_A + r_B apart after {self.MAX_TRIES} tries; the region is too crowded"
                )
            placed.append(p)
            placed_r.append(r)
            out.append(p)
        return np.asarray(out)


def parallel_env(
    scenario: str | None = "thesis",
    *,
    config: EnvConfig | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
) -> MultiSwarmCoverageEnv:
    """The PettingZoo ParallelEnv (see :class:`MultiSwarmCoverageEnv`)."""
    return MultiSwarmCoverageEnv(
        scenario, config=config, max_cycles=max_cycles, render_mode=render_mode, render_ellipses=render_ellipses
    )


def raw_env(
    scenario: str | None = "thesis",
    *,
    config: EnvConfig | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
):
    """The AEC version without the order-enforcing wrapper."""
    return parallel_to_aec_wrapper(
        parallel_env(scenario, config=config, max_cycles=max_cycles, render_mode=render_mode, render_ellipses=render_ellipses)
    )


def env(
    scenario: str | None = "thesis",
    *,
    config: EnvConfig | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    render_ellipses: bool = False,
):
    """The AEC version (PettingZoo convention: ``parallel_to_aec`` with order enforcement)."""
    return parallel_to_aec(
        parallel_env(scenario, config=config, max_cycles=max_cycles, render_mode=render_mode, render_ellipses=render_ellipses)
    )
