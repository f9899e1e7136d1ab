"""SwarmWorld: the state and physics of one multi-swarm coverage world (thesis sections 2.1-2.4, 4.1-4.2).

The world is arrays and one step, with no PettingZoo, no dicts and no random state of its own:
the caller passes its ``np.random.Generator`` (the env's ``np_random``), so that the env owns
seeding as Gymnasium prescribes. The PettingZoo env
(:mod:`swarm_cov_env.multiswarm_coverage_v0`), the shield
(:class:`~swarm_cov_env.wrappers.OrcaShield`) and any batched or planning code read the same
arrays from here.

One step, in the order the physics happens (:meth:`SwarmWorld.step`):

1. clip each command onto the actuator disc ``||u|| <= u_max`` (thesis assumption 7);
2. forward Euler of (4.1): ``x(t + dt) = x(t) + dt (u + v_d(x(t), t))``;
3. the area is a wall: a centre carried out of Q is put back on its boundary (nearest point);
4. contacts (2.20), checked continuously over the straight segments of the step;
5. each swarm's Voronoi cells, their masses (2.5), centroids (2.6) and coverage costs (2.3);
6. the wind at the new positions, its uncertainty ellipses (4.71)-(4.72) and this step's
   estimate v_hat = v_d + xi (4.4)-(4.10).

With ``EnvConfig.position_error`` (beyond the thesis) step 6 is preceded by the position
measurement: each agent's estimate ``x_hat = P_Q(x + zeta)`` (:mod:`swarm_cov_env.position`),
the Voronoi cells its swarm computes from the estimates, and the wind read at the estimate,
``v_hat = v_d(x_hat) + xi`` with xi in the ellipse of ``v_d(x_hat)``. The physics (steps 1-5)
and the metrics use the true positions. Without it the estimates are the true arrays
themselves and nothing is drawn, so every result is unchanged bit for bit.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numpy as np

from swarm_cov_env.batch_kernels import (
    ERROR_ADVERSARIAL,
    STEP_OUT_FLAGS,
    STEP_OUT_PAIRS,
    STEP_OUT_VALUES,
    advance_and_measure,
    advance_world,
    density_arguments,
    probe_dot_mode,
    wind_arguments,
)
from swarm_cov_env.collisions import contact_state, update_contacts
from swarm_cov_env.config import EnvConfig
from swarm_cov_env.coverage import clip_to_disc
from swarm_cov_env.geometry import (
    as_convex_polygon,
    convex_polygon_halfplanes,
    onto_convex_polygon,
    swarm_cell_moments,
)
from swarm_cov_env.position import estimate_positions, sample_position_errors, wind_lipschitz
from swarm_cov_env.wind import (
    draw_bias_directions,
    nearest_other_directions,
    sample_measurement_errors,
    uncertainty_ellipses,
    wind_field,
)

__all__ = ["SwarmWorld", "StepResult", "StartSampler"]


class StepResult(NamedTuple):
    """What one :meth:`SwarmWorld.step` did, one row per agent (``possible_agents`` order).

    Attributes:
        commands: (n, 2) the control inputs applied, after the actuator clip.
        clipped: (n,) bool, the command was scaled onto ``||u|| <= u_max``.
        boundary_contact: (n,) bool, the wall put the agent back on the boundary of Q.
        collision: (n,) bool, the agent touched another agent during the step (2.20).
        collision_onsets: (n,) int, contacts with agents it was apart from at the start.
        min_separation: (n,) smallest clearance ``||x_A - x_B|| - r_A - r_B`` to any other
            agent during the step (inf for a world of one agent).
    """

    commands: np.ndarray
    clipped: np.ndarray
    boundary_contact: np.ndarray
    collision: np.ndarray
    collision_onsets: np.ndarray
    min_separation: np.ndarray


class SwarmWorld:
    """State arrays and physics of one world built from an :class:`~swarm_cov_env.config.EnvConfig`.

    Fixed data (per agent, swarm by swarm): ``swarm_ids``, ``radii``, ``max_speeds`` (v_max),
    ``max_thrusts`` (u_max), ``coverage_weights`` (s), ``energy_weights`` (r_e),
    ``lloyd_gains`` (k of (2.9)); the ``area`` (k, 2) counter-clockwise with its half-planes
    ``area_normals . x <= area_offsets``; ``dt``; ``density``.

    State, replaced (never mutated in place) by :meth:`reset` and :meth:`step`: ``positions``,
    ``velocities`` (realised over the last step), ``commands``, ``num_steps``, ``time``,
    ``cell_masses``, ``cell_centroids``, ``coverage_costs`` (H_j per swarm), ``true_wind``,
    ``uncertainty`` ((n, 2, 2) ellipse shape matrices S), ``measurement_errors`` (xi),
    ``wind_estimates`` (v_hat), the position measurement ``position_estimates`` (x_hat),
    ``position_errors`` (x_hat - x), ``estimate_cell_masses``, ``estimate_cell_centroids`` (the
    cells each swarm computes from its estimates) and ``wind_at_estimates`` (v_d(x_hat)) -- the
    true arrays themselves when ``position_error`` is None -- and ``metrics`` (episode counters: ``steps``,
    ``collisions`` (contact onsets), ``contact_steps`` (pair-steps in contact),
    ``min_separation``, ``boundary_contacts``, ``clipped_actions``).
    """

    def __init__(self, config: EnvConfig):
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        self.config = config
        self.area = as_convex_polygon(config.area)
        self.area_normals, self.area_offsets = convex_polygon_halfplanes(self.area)
        self.n_agents = config.n_agents
        self.n_swarms = config.n_swarms
        self.swarm_ids = np.repeat(np.arange(self.n_swarms, dtype=np.int64), [s.n_agents for s in config.swarms])
        self.radii = config.per_agent("radii")
        self.max_speeds = config.per_agent("max_speed")
        self.max_thrusts = config.per_agent("max_thrust")
        self.coverage_weights = config.per_agent("coverage_weight")
        self.energy_weights = config.per_agent("energy_weight")
        self.lloyd_gains = config.per_agent("lloyd_gain")
        self.dt = config.dt
        self.density = config.density
        self.wind = config.wind
        self.wind_at = self._wind_function()
        self.start_samplers = [StartSampler(s, self.area, config.start_clearance) for s in config.swarms]
        pe = config.position_error
        self.position_error = pe
        rho = np.zeros(self.n_swarms) if pe is None else np.asarray(pe.radii(self.n_swarms), dtype=np.float64)
        self.position_radii = np.ascontiguousarray(rho[self.swarm_ids])  # (n,) rho per agent
        #: L of the wind field in space (0 without position error: no term needs it).
        self.wind_lipschitz = 0.0 if pe is None else wind_lipschitz(self.wind, pe.wind_lipschitz)
        self._no_position_errors = np.zeros((self.n_agents, 2))
        self._dot_mode = self._probe_blas()
        self._compiled = self._compiled_step_arguments()
        n = self.n_agents
        # Made once: a third of an allocation here; a dtype instance is converted faster than a type.
        self._shapes = (n, (n, 2), np.empty, np.dtype(np.bool_), np.dtype(np.int64))
        # The compiled step's packed outputs (advance_and_measure's out): shapes made once.
        self._out_shapes = ((STEP_OUT_PAIRS, n, 2), (n, 2, 2), (STEP_OUT_VALUES, n), (STEP_OUT_FLAGS, n), (n,),
                            (self.n_swarms,))

    def _probe_blas(self):
        """How this machine's BLAS rounds the wall test ``normals @ points.T``, so that the
        compiled step (:func:`swarm_cov_env.batch_kernels.advance_world`) is the numpy step bit
        for bit; None (no rounding mode reproduces it): :meth:`step` runs the numpy lines."""
        return probe_dot_mode(self.area_normals, self.n_agents, self.area.min(axis=0), self.area.max(axis=0))

    def _compiled_step_arguments(self):
        """The constant arguments of :meth:`step` in one compiled call
        (:func:`swarm_cov_env.batch_kernels.advance_and_measure`): (physics, wind, draws), or
        None where :meth:`step` runs its Python lines (a position error, a wind callable, or a
        BLAS whose rounding of the wall test no mode reproduces). ``draws``: whether the step
        draws the wind error's uniforms (every mode but ``"adversarial"``)."""
        wind = wind_arguments(self.wind)
        if self.position_error is not None or wind is None or self._dot_mode is None:
            return None
        physics = (self.max_thrusts, float(self.dt), self.area, np.ascontiguousarray(self.area_normals),
                   np.ascontiguousarray(self.area_offsets), self._dot_mode, self.radii, self.swarm_ids,
                   int(self.n_swarms), density_arguments(self.density))
        return physics, wind, wind[5] != ERROR_ADVERSARIAL

    def _wind_function(self):
        """v_d(points, t), from the one dispatcher (:func:`swarm_cov_env.wind.wind_field`)."""
        velocity = self.wind.velocity if self.wind.field == "uniform" else None
        return wind_field(self.wind.field, velocity=velocity, validate=False)

    def __getstate__(self) -> dict:
        # Everything but the wind function (a closure), which is rebuilt from the config, and
        # the BLAS probe, which is redone.
        state = self.__dict__.copy()
        del state["wind_at"]
        del state["_dot_mode"]
        del state["_compiled"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.wind_at = self._wind_function()
        self._dot_mode = self._probe_blas()  # again: the machine unpickling may have another BLAS
        self._compiled = self._compiled_step_arguments()

    # ------------------------------------------------------------------ derived constants

    @property
    def is_calm(self) -> bool:
        """No wind and no measurement error: every uncertainty ellipse is the point 0."""
        return self.wind.is_calm

    def area_mass(self) -> float:
        """The mass of Q under the density (its area for phi = 1)."""
        centre = self.area.mean(axis=0)[None]
        return float(swarm_cell_moments(centre, np.zeros(1, int), self.area, self.density).masses[0])

    def area_spread(self) -> float:
        """J_Q: the coverage cost (2.3) of one agent at Q's centre of mass,
        ``integral over Q of ||q - CM_Q||^2 phi(q) dq`` (the polar second moment of Q under the
        density; exact for phi = 1). The smallest cost one agent can have, and the unit in which
        the default reward measures coverage progress (:class:`~swarm_cov_env.config.RewardConfig`)."""
        centre = self.area.mean(axis=0)[None]
        one = np.zeros(1, int)
        centroid = swarm_cell_moments(centre, one, self.area, self.density).centroids
        return float(swarm_cell_moments(centroid, one, self.area, self.density).costs[0])

    def wind_speed_bound(self) -> float:
        """An upper bound of ``||v_hat||`` over Q: the largest wind speed plus the largest error.

        For a user wind callable: from its declared ``WindConfig.max_speed``, else ``inf``.
        """
        w = self.wind
        if callable(w.field):
            if w.max_speed is None:
                return math.inf
            speed = w.max_speed
        elif w.field == "thesis":  # linear in x + y: the largest speed is at a vertex
            speed = float(np.linalg.norm(self.wind_at(self.area, 0.0), axis=1).max())
        else:
            speed = float(np.linalg.norm(w.velocity))
        return speed * (1.0 + max(w.along, w.across)) + w.uncertainty_floor + 1e-6 * (1 + speed)

    # ------------------------------------------------------------------ starts

    def sample_starts(self, rng: np.random.Generator) -> np.ndarray:
        """Start positions (n, 2): each swarm's fixed starts, or draws from its start region.

        Drawn starts keep the config's ``start_clearance`` (default: the agent's radius) from
        the boundary and more than r_A + r_B from every agent placed before, swarm by swarm.
        """
        fixed = [np.asarray(s.starts, float) if s.starts is not None else None for s in self.config.swarms]
        # One grid of the agents placed so far, shared by the swarms (StartSampler.sample
        # builds its own from ``others``; the draws are the same either way).
        grid = _PlacedGrid(float(self.radii.max()))
        for j, f in enumerate(fixed):
            if f is not None:
                grid.add_many(f, self.radii[self.swarm_ids == j])
        out = []
        for j, (sampler, f) in enumerate(zip(self.start_samplers, fixed)):
            if f is None:
                f = sampler.draw(rng, grid, self.radii[self.swarm_ids == j])
            out.append(f)
        return np.concatenate(out).astype(np.float64)

    def check_positions(self, positions, name: str = "positions") -> np.ndarray:
        """``positions`` as a finite (n, 2) float64 array inside Q, or a ValueError naming the agent."""
        positions = np.array(positions, dtype=np.float64)
        if positions.shape != (self.n_agents, 2):
            raise ValueError(f"{name} must be a finite ({self.n_agents}, 2) array, got shape {positions.shape}")
        if not np.all(np.isfinite(positions)):
            k = int(np.flatnonzero(~np.isfinite(positions).all(axis=1))[0])
            raise ValueError(
                f"{name} must be finite; {self.config.agent_names()[k]} has {positions[k].tolist()}"
            )
        outside = self.area_normals @ positions.T > self.area_offsets[:, None] + 1e-12
        if outside.any():
            k = int(np.flatnonzero(outside.any(axis=0))[0])
            raise ValueError(f"{name}: {self.config.agent_names()[k]} lies outside the area")
        return positions

    # ------------------------------------------------------------------ reset and step

    def reset(self, positions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Start an episode at ``positions`` (already checked, (n, 2) float64).

        Draws the per-episode wind-error bias directions and the first wind estimate from
        ``rng``. Returns each agent's clearance to its nearest other agent, (n,).
        """
        n = self.n_agents
        self.positions = positions
        self.velocities = np.zeros((n, 2))
        self.commands = np.zeros((n, 2))
        self.num_steps = 0
        self.time = 0.0
        clearance, self.in_contact = contact_state(positions, self.radii)  # (n,), (n, n) bool
        self.bias_directions = draw_bias_directions(rng, n)
        if self.position_error is not None:  # drawn only when on: the stream is unchanged when off
            self.position_bias_directions = draw_bias_directions(rng, n)
        self.metrics = {
            "steps": 0,
            "collisions": 0,
            "contact_steps": 0,
            "min_separation": float(clearance.min()) if n > 1 else math.inf,
            "boundary_contacts": 0,
            "clipped_actions": 0,
        }
        self._update_cells()
        self._measure_positions(rng)
        self._measure_wind(rng)
        return clearance

    def clip_commands(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each command scaled radially onto its actuator disc ``||u|| <= u_max`` (assumption 7).

        Returns (commands (n, 2), clipped (n,) bool); rows inside the disc are unchanged.
        """
        return clip_to_disc(commands, self.max_thrusts)

    def step(self, commands: np.ndarray, rng: np.random.Generator) -> StepResult:
        """Advance one step ``dt`` under ``commands`` ((n, 2) float64, finite, checked by the caller)."""
        if self._compiled is not None:  # every line below in one compiled call
            return self._step_compiled(commands, rng)
        start = self.positions
        if self._dot_mode is not None:  # the same four lines below, compiled into one call
            end = np.empty_like(start)
            u, clipped, outside, velocities, min_clear, touched, onsets, n_onsets, n_pairs = advance_world(
                np.ascontiguousarray(commands, dtype=np.float64), self.max_thrusts, start, self.true_wind, self.dt,
                self.area, self.area_normals, self.area_offsets, self._dot_mode, self.radii, self.in_contact, end)
        else:
            u, clipped = self.clip_commands(commands)                             # assumption 7
            end = start + self.dt * (u + self.true_wind)                          # (4.1), forward Euler
            outside = onto_convex_polygon(end, self.area, self.area_normals, self.area_offsets)  # the area is a wall
            min_clear, touched, onsets, n_onsets, n_pairs = update_contacts(start, end, self.radii, self.in_contact)  # (2.20)
            velocities = (end - start) / self.dt

        self.positions = end
        self.velocities = velocities
        self.commands = u
        self.num_steps += 1
        self.time = self.num_steps * self.dt
        self._update_cells()
        self._measure_positions(rng)
        self._measure_wind(rng)

        m = self.metrics
        m["steps"] = self.num_steps
        m["collisions"] += int(n_onsets)
        m["contact_steps"] += int(n_pairs)
        if self.n_agents > 1:
            m["min_separation"] = min(m["min_separation"], float(min_clear.min()))
        m["boundary_contacts"] += int(outside.sum())
        m["clipped_actions"] += int(clipped.sum())
        return StepResult(u, clipped, outside, touched, onsets, min_clear)

    def _step_compiled(self, commands: np.ndarray, rng: np.random.Generator) -> StepResult:
        """:meth:`step` in one compiled call (:func:`~swarm_cov_env.batch_kernels.advance_and_measure`),
        the same arrays bit for bit and the same draws from ``rng``; the state arrays are new
        arrays, as the Python lines make them."""
        uniforms, out = self._step_buffers(rng)
        return self._advance_compiled(commands, uniforms, out)

    def _advance_compiled(self, commands: np.ndarray, uniforms: np.ndarray, out) -> StepResult:
        """The compiled step on the draws and fresh arrays of :meth:`_step_buffers`, adopted."""
        physics, wind, _ = self._compiled
        counts = advance_and_measure(
            np.ascontiguousarray(commands, dtype=np.float64), uniforms, physics, wind, self.positions, self.true_wind,
            self.in_contact, self.bias_directions, out,
        )
        return self._adopt_step(out, counts)

    def _step_buffers(self, rng: np.random.Generator):
        """The compiled step's inputs drawn from ``rng`` and its fresh output arrays: (uniforms,
        out) for :func:`~swarm_cov_env.batch_kernels.advance_and_measure`."""
        return self._step_uniforms(rng), self._step_outputs()

    def _step_uniforms(self, rng: np.random.Generator) -> np.ndarray:
        """The compiled step's draws from ``rng``: a step without position error draws only the
        wind error's eta_t (4.9), as ``sample_measurement_errors`` draws them (none in
        adversarial mode)."""
        return rng.random(self._shapes[1]) if self._compiled[2] else self._no_position_errors

    def _step_outputs(self) -> tuple:
        """Fresh output arrays of the compiled step (``out`` of
        :func:`~swarm_cov_env.batch_kernels.advance_and_measure`, packed: the state arrays are
        views of them)."""
        pairs, ellipses, values, flags, agents, swarms = self._out_shapes  # shapes made once: a third of an allocation
        empty = np.empty
        _, _, _, b, i = self._shapes
        return empty(pairs), empty(ellipses), empty(values), empty(flags, b), empty(agents, i), empty(swarms)

    def _adopt_step(self, out, counts) -> StepResult:
        """Make the compiled step's outputs the world's state (:meth:`_adopt_state`) and
        return its :class:`StepResult`."""
        self._adopt_state(out, counts)
        _, _, values, flags, onsets, _ = out
        return StepResult(self.commands, flags[0], flags[1], flags[2], onsets, values[0])

    @staticmethod
    def _step_columns(out) -> tuple:
        """The per-agent columns of the compiled step's outputs that the env's infos show, as
        Python lists in ``possible_agents`` order: (collision, collision_onsets,
        min_separation, clipped, boundary_contact), the :class:`StepResult` fields' values.
        The flags come out of one ``tolist`` call: one per column costs 0.1 us more each."""
        _, _, values, flags, onsets, _ = out
        clipped, outside, touched = flags.tolist()
        return touched, onsets.tolist(), values[0].tolist(), clipped, outside

    def _adopt_state(self, out, counts) -> None:
        """Make the compiled step's outputs the world's state (``in_contact`` was updated in
        place) and add its ``counts`` (onsets, contact pairs, smallest clearance, boundary
        contacts, clipped commands) to the metrics."""
        n_onsets, n_pairs, smallest, n_outside, n_clipped = counts
        pairs, S, values, _, _, costs = out
        # Views of the slabs, by index: unpacking the arrays by iteration costs twice as much.
        end, u, velocities, centroids, v_d, xi, v_hat = pairs[0], pairs[1], pairs[2], pairs[3], pairs[4], pairs[5], \
            pairs[6]
        masses = values[1]
        self.positions = self.position_estimates = end
        self.velocities = velocities
        self.commands = u
        self.num_steps += 1
        self.time = self.num_steps * self.dt
        self.cell_masses = self.estimate_cell_masses = masses
        self.cell_centroids = self.estimate_cell_centroids = centroids
        self.coverage_costs = costs
        self.position_errors = self._no_position_errors
        self.true_wind = self.wind_at_estimates = v_d
        self.uncertainty = S
        self.measurement_errors = xi
        self.wind_estimates = v_hat
        m = self.metrics
        m["steps"] = self.num_steps
        m["collisions"] += n_onsets
        m["contact_steps"] += n_pairs
        if self.n_agents > 1 and smallest < m["min_separation"]:
            m["min_separation"] = smallest
        m["boundary_contacts"] += n_outside
        m["clipped_actions"] += n_clipped

    # ------------------------------------------------------------------ derived quantities

    def _update_cells(self) -> None:
        """Per-swarm Voronoi cells (2.1): masses (2.5), centroids (2.6), coverage costs (2.3)."""
        cells = swarm_cell_moments(self.positions, self.swarm_ids, self.area, self.density, validate=False)
        self.cell_masses = cells.masses
        self.cell_centroids = cells.centroids
        self.coverage_costs = np.bincount(self.swarm_ids, weights=cells.costs, minlength=self.n_swarms)

    def _measure_positions(self, rng: np.random.Generator) -> None:
        """The position estimates x_hat = P_Q(x + zeta) and the cells computed from them
        (:mod:`swarm_cov_env.position`); without position error, the true arrays themselves."""
        pe = self.position_error
        if pe is None:
            self.position_estimates = self.positions
            self.position_errors = self._no_position_errors
            self.estimate_cell_masses = self.cell_masses
            self.estimate_cell_centroids = self.cell_centroids
            return
        zeta = sample_position_errors(
            rng, self.positions, self.position_radii, pe.error, bias_directions=self.position_bias_directions,
            mix=pe.bias_mix,
        )
        self.position_estimates = estimate_positions(self.positions, zeta, self.area, (self.area_normals, self.area_offsets))
        self.position_errors = self.position_estimates - self.positions
        cells = swarm_cell_moments(self.position_estimates, self.swarm_ids, self.area, self.density, validate=False)
        self.estimate_cell_masses = cells.masses
        self.estimate_cell_centroids = cells.centroids

    def _measure_wind(self, rng: np.random.Generator) -> None:
        """v_d at the agents, its uncertainty ellipses, and this step's estimate v_hat (4.4)-(4.10).

        With position error the agent reads the wind at its estimate: the ellipse is that of
        ``v_d(x_hat)`` and ``v_hat = v_d(x_hat) + xi``; ``true_wind`` (the physics) stays ``v_d(x)``.
        """
        w = self.wind
        self.true_wind = self.wind_at(self.positions, self.time)
        if self.position_error is None:
            read = self.wind_at_estimates = self.true_wind
        else:
            read = self.wind_at_estimates = self.wind_at(self.position_estimates, self.time)
        if w.max_speed is not None:
            speed = float(np.sqrt(np.einsum("ij,ij->i", self.true_wind, self.true_wind)).max(initial=0.0))
            if speed > w.max_speed * (1 + 1e-9):
                raise ValueError(
                    f"the wind callable gave a speed of {speed:.6g} at t = {self.time:.6g}, above its declared "
                    f"WindConfig.max_speed = {w.max_speed:.6g}; raise max_speed or fix the field"
                )
        self.uncertainty = uncertainty_ellipses(read, w.along, w.across, w.uncertainty_floor, validate=False)  # (4.71)-(4.72)
        toward = nearest_other_directions(self.positions, validate=False) if w.error == "adversarial" else None
        self.measurement_errors = sample_measurement_errors(
            rng, self.uncertainty, w.error, bias_directions=self.bias_directions, mix=w.bias_mix, toward=toward,
            validate=False,
        )
        self.wind_estimates = read + self.measurement_errors  # (4.10)


class StartSampler:
    """Uniform start positions in (start region ∩ Q) shrunk by the boundary clearance.

    The feasible region is triangulated once (shapely's constrained Delaunay triangulation);
    a draw picks a triangle by area and a uniform point in it, and is rejected while it lies
    within r_A + r_B of an agent placed before.
    """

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
        """One start per entry of ``radii``, (m, 2), apart from ``others`` and from each other.

        A draw is rejected while ``||p - q|| <= r_p + r_q`` for an agent q placed before (the
        distance as ``sqrt(dx * dx + dy * dy)``). Placed agents are kept in a hash grid of side
        ``2 max r`` so that a draw is compared only with the agents of the 3 x 3 cells around
        it (every agent it could be too close to): the same accept/reject decisions, and the
        same draws from ``rng``, as a comparison with every placed agent, in O(m) time.
        """
        others = np.asarray(others, dtype=np.float64).reshape(-1, 2)
        other_radii = np.asarray(other_radii, dtype=np.float64).reshape(-1)
        radii = np.asarray(radii, dtype=np.float64).reshape(-1)
        grid = _PlacedGrid(max(float(other_radii.max(initial=0.0)), float(radii.max(initial=0.0))))
        grid.add_many(others, other_radii)
        return self.draw(rng, grid, radii)

    def draw(self, rng: np.random.Generator, grid: "_PlacedGrid", radii: np.ndarray) -> np.ndarray:
        """:meth:`sample` against the agents already in ``grid``, which the draws join."""
        if not hasattr(self, "_triangle_list"):  # plain floats: the same IEEE arithmetic, faster
            self._triangle_list = self.triangles.tolist()
            self._cumulative_list = self.cumulative.tolist()
        triangles, cumulative, last = self._triangle_list, self._cumulative_list, len(self._triangle_list) - 1
        out = []
        for r in np.asarray(radii, dtype=np.float64).reshape(-1).tolist():
            for _ in range(self.MAX_TRIES):
                # bisect_left on the sorted cumulative areas is np.searchsorted's side='left'
                (ax, ay), (bx, by), (cx, cy) = triangles[min(bisect.bisect_left(cumulative, rng.random()), last)]
                s1, s2 = rng.random(2).tolist()
                if s1 + s2 > 1.0:
                    s1, s2 = 1.0 - s1, 1.0 - s2
                px = ax + s1 * (bx - ax) + s2 * (cx - ax)
                py = ay + s1 * (by - ay) + s2 * (cy - ay)
                if grid.is_free(px, py, r):
                    break
            else:
                raise ValueError(
                    f"could not place {len(radii)} agents of {self.swarm.name or 'swarm'} in its start region "
                    f"more than r_A + r_B apart after {self.MAX_TRIES} tries; the region is too crowded "
                    "(enlarge start_region, or give fewer or smaller agents)"
                )
            grid.add(px, py, r)
            out.append((px, py))
        return np.array(out, dtype=np.float64) if out else np.asarray(out)


class _PlacedGrid:
    """Placed agents in a hash grid of side ``2 r_max (1 + 1e-9)``: two agents closer than
    r_A + r_B <= 2 r_max lie in neighbouring cells (the margin keeps that true through the
    rounding of the cell index), so a candidate is checked against the 3 x 3 cells around it."""

    def __init__(self, r_max: float):
        self.side = max(2.0 * r_max * (1.0 + 1e-9), 1e-200)
        self.cells: dict[tuple[int, int], list[tuple[float, float, float]]] = {}

    def add(self, x: float, y: float, r: float) -> None:
        self.cells.setdefault((math.floor(x / self.side), math.floor(y / self.side)), []).append((x, y, r))

    def add_many(self, points: np.ndarray, radii: np.ndarray) -> None:
        for (x, y), r in zip(np.asarray(points, float).reshape(-1, 2).tolist(), np.asarray(radii, float).tolist()):
            self.add(x, y, r)

    def is_free(self, px: float, py: float, r: float) -> bool:
        """Every agent in the grid is more than r + its radius from (px, py)."""
        cx, cy = math.floor(px / self.side), math.floor(py / self.side)
        cells, sqrt = self.cells, math.sqrt
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for qx, qy, qr in cells.get((gx, gy), ()):
                    dx = qx - px
                    dy = qy - py
                    if not sqrt(dx * dx + dy * dy) > qr + r:
                        return False
        return True
