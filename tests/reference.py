"""The reference step: the world, the env's returns and the shield written in numpy and the
package's public functions, line by line as the thesis orders them, to compare the one compiled
step (swarm_cov_env.kernels.step) against.

Nothing here is fast; everything here is plain:

- :class:`ReferenceWorld`: reset and step with numpy expressions (the actuator clip, Euler (4.1),
  the wall, the contacts (2.20), the cells, the position and wind measurements), drawing from
  the generator with ``Generator.random`` as the thesis's model prescribes;
- :class:`ReferenceEnv`: the env's five dicts (observations, rewards of every kind, infos) over it;
- :class:`ReferenceShield`: OrcaShield with the public :func:`swarm_cov_env.orca.safe_velocities`
  (``"proposed"`` and ``"model"`` modes, the neighbour limits, the joint repair), Algorithm 2's
  line 23 and the per-step report.

The wall test's ``n . x`` is ``fma(n_y, y, n_x x)``, the compiled step's definition, computed
exactly here with fractions (numpy has no fused multiply-add).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from swarm_cov_env.collisions import contact_state, update_contacts
from swarm_cov_env.core.setup import WorldSetup
from swarm_cov_env.core.starts import sample_starts
from swarm_cov_env.coverage import clip_to_disc, energy_criterion_rates, shielded_commands
from swarm_cov_env.geometry import project_onto_convex_polygon, swarm_cell_moments
from swarm_cov_env.observations import observation_rows
from swarm_cov_env.orca import safe_velocities
from swarm_cov_env.position import sample_position_errors
from swarm_cov_env.shield import ShieldPlan
from swarm_cov_env.wind import (
    draw_bias_directions,
    nearest_other_directions,
    sample_measurement_errors,
    uncertainty_ellipses,
)

__all__ = ["ReferenceWorld", "ReferenceEnv", "ReferenceShield", "fma", "onto_area"]


def fma(a: float, b: float, c: float) -> float:
    """``a * b + c`` rounded once (exact rational arithmetic, then the nearest double)."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def onto_area(points: np.ndarray, area: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """The wall: rows of ``points`` beyond an edge (``fma(n_y, y, n_x x) > b``) put on the area's
    nearest point, in place; returns the (m,) mask of the rows moved."""
    outside = np.array([
        any(fma(n[1], y, n[0] * x) > b for n, b in zip(normals.tolist(), offsets.tolist()))
        for x, y in points.tolist()
    ], dtype=bool)
    if outside.any():
        points[outside] = project_onto_convex_polygon(points[outside], area)
    return outside


class ReferenceWorld:
    """One world's state and its numpy step (the order of swarm_cov_env.core.world's docstring)."""

    def __init__(self, config):
        self.setup = s = WorldSetup(config)
        self.config = config
        for name in ("area", "area_normals", "area_offsets", "n_agents", "n_swarms", "swarm_ids", "radii",
                     "max_speeds", "max_thrusts", "coverage_weights", "energy_weights", "dt", "density", "wind",
                     "wind_at", "position_error", "position_radii"):
            setattr(self, name, getattr(s, name))

    def sample_starts(self, rng):
        s = self.setup
        return sample_starts(s.config, s.start_samplers, s.radii, s.swarm_ids, rng)

    def reset(self, positions, rng):
        n = self.n_agents
        self.positions = np.array(positions, dtype=np.float64)
        self.velocities = np.zeros((n, 2))
        self.commands = np.zeros((n, 2))
        self.num_steps, self.time = 0, 0.0
        clearance, self.in_contact = contact_state(self.positions, self.radii)
        self.bias_directions = draw_bias_directions(rng, n)
        if self.position_error is not None:
            self.position_bias_directions = draw_bias_directions(rng, n)
        self.metrics = {"steps": 0, "collisions": 0, "contact_steps": 0,
                        "min_separation": float(clearance.min()) if n > 1 else math.inf,
                        "boundary_contacts": 0, "clipped_actions": 0}
        self._cells()
        self._measure_positions(rng)
        self._measure_wind(rng)
        return clearance

    def step(self, commands, rng):
        """(u, clipped, outside, touched, onsets, min_clear) of one step under ``commands``."""
        start = self.positions
        u, clipped = clip_to_disc(commands, self.max_thrusts)                  # assumption 7
        end = start + self.dt * (u + self.true_wind)                           # (4.1), forward Euler
        outside = onto_area(end, self.area, self.area_normals, self.area_offsets)  # the area is a wall
        min_clear, touched, onsets, n_onsets, n_pairs = update_contacts(start, end, self.radii, self.in_contact)
        self.velocities = (end - start) / self.dt
        self.positions, self.commands = end, u
        self.num_steps += 1
        self.time = self.num_steps * self.dt
        self._cells()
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
        return u, clipped, outside, touched, onsets, min_clear

    def _cells(self):
        cells = swarm_cell_moments(self.positions, self.swarm_ids, self.area, self.density)
        self.cell_masses, self.cell_centroids = cells.masses, cells.centroids
        self.coverage_costs = np.bincount(self.swarm_ids, weights=cells.costs, minlength=self.n_swarms)

    def _measure_positions(self, rng):
        pe = self.position_error
        if pe is None:
            self.position_estimates = self.positions
            self.estimate_cell_masses, self.estimate_cell_centroids = self.cell_masses, self.cell_centroids
            return
        zeta = sample_position_errors(rng, self.positions, self.position_radii, pe.error,
                                      bias_directions=self.position_bias_directions, mix=pe.bias_mix)
        self.position_estimates = self.positions + zeta
        onto_area(self.position_estimates, self.area, self.area_normals, self.area_offsets)
        cells = swarm_cell_moments(self.position_estimates, self.swarm_ids, self.area, self.density)
        self.estimate_cell_masses, self.estimate_cell_centroids = cells.masses, cells.centroids

    def _measure_wind(self, rng):
        w = self.wind
        self.true_wind = np.asarray(self.wind_at(self.positions, self.time), dtype=np.float64)
        read = self.true_wind if self.position_error is None else self.wind_at(self.position_estimates, self.time)
        self.wind_at_estimates = np.asarray(read, dtype=np.float64)
        self.uncertainty = uncertainty_ellipses(self.wind_at_estimates, w.along, w.across, w.uncertainty_floor)
        toward = nearest_other_directions(self.positions) if w.error == "adversarial" else None
        self.measurement_errors = sample_measurement_errors(
            rng, self.uncertainty, w.error, bias_directions=self.bias_directions, mix=w.bias_mix, toward=toward)
        if w.error_scale != 1.0:  # misspecified: k times the error drawn in the modelled ellipse
            self.measurement_errors = self.measurement_errors * w.error_scale
        self.wind_estimates = self.wind_at_estimates + self.measurement_errors  # (4.10)


class ReferenceEnv:
    """The env's reset and step returns over a :class:`ReferenceWorld` (the same spaces, agent
    names and generator as ``msc.parallel_env(config=...)``)."""

    def __init__(self, config):
        from gymnasium.utils import seeding

        self.world = ReferenceWorld(config)
        s = self.world.setup
        self.possible_agents = list(s.agent_names)
        self.action_scales = s.action_scales
        self.reward_scale, self.reward_collision_penalty = s.reward_scale, s.reward_collision_penalty
        self.config = config
        self.np_random = seeding.np_random(None)[0]

    def reset(self, seed=None):
        from gymnasium.utils import seeding

        if seed is not None:
            self.np_random = seeding.np_random(seed)[0]
        clearance = self.world.reset(self.world.sample_starts(self.np_random), self.np_random)
        n = self.world.n_agents
        infos = self._infos([False] * n, [0] * n, clearance.tolist(), [False] * n, [False] * n)
        for info in infos.values():
            info["cost"] = 0.0  # CostConfig: the cost at a reset is 0
        return self._observations(), infos

    def commands_from_actions(self, actions):
        return actions if self.action_scales is None else actions * self.action_scales[:, None]

    def actions_from_commands(self, commands):
        return commands if self.action_scales is None else commands / self.action_scales[:, None]

    def step_array(self, actions):
        w = self.world
        previous = w.coverage_costs
        u, clipped, outside, touched, onsets, min_clear = w.step(self.commands_from_actions(actions), self.np_random)
        rewards = self._rewards(u, touched, previous)
        infos = self._infos(touched.tolist(), onsets.tolist(), min_clear.tolist(), clipped.tolist(), outside.tolist())
        truncated = w.num_steps >= self.config.max_cycles
        agents = self.possible_agents
        return (self._observations(), rewards, dict.fromkeys(agents, False), dict.fromkeys(agents, truncated), infos)

    def step(self, actions: dict):
        return self.step_array(np.array([actions[a] for a in self.possible_agents], dtype=np.float64))

    def _observations(self):
        w, s = self.world, self.world.setup
        obs = observation_rows(w.position_estimates, w.velocities, w.swarm_ids, w.wind_estimates,
                               w.estimate_cell_centroids, w.estimate_cell_masses, s.n_neighbors,
                               s.constants.observation_offsets, s.observation_low, s.observation_high)
        return dict(zip(self.possible_agents, obs))

    def _rewards(self, u, touched, previous):
        w, kind = self.world, self.config.reward.kind
        scale, penalty = self.reward_scale, self.reward_collision_penalty
        if kind == "coverage_progress":
            value = (previous - w.coverage_costs)[w.swarm_ids]
        elif kind == "energy":
            value = -w.dt * energy_criterion_rates(w.cell_masses, w.positions, w.cell_centroids, u,
                                                   w.coverage_weights, w.energy_weights)  # (2.10)
        else:
            value = -w.dt * w.coverage_costs[w.swarm_ids]  # (2.3)
        return dict(zip(self.possible_agents, (scale * (value - penalty * touched)).tolist()))

    def _infos(self, touched, onsets, min_clear, clipped, outside):
        w = self.world
        costs = w.coverage_costs[w.swarm_ids].tolist()
        cost = self.config.cost
        if cost.kind == "contact":
            safety = [1.0 if t else 0.0 for t in touched]
        elif cost.kind == "near_miss":
            safety = [1.0 if m < cost.margin else 0.0 for m in min_clear]
        else:  # intervention: nothing intervenes without a shield (ReferenceShield sets it)
            safety = [0.0] * len(touched)
        infos = {}
        for i, a in enumerate(self.possible_agents):
            infos[a] = {"position": w.positions[i].copy(), "velocity": w.velocities[i].copy(),
                        "collision": touched[i], "collision_onsets": onsets[i], "min_separation": min_clear[i],
                        "coverage_cost": costs[i], "action_clipped": clipped[i], "boundary_contact": outside[i],
                        "cost": safety[i]}
            if w.position_error is not None:
                infos[a]["position_estimate"] = w.position_estimates[i].copy()
        return infos


class ReferenceShield:
    """OrcaShield over a :class:`ReferenceEnv`, with the public safe_velocities."""

    def __init__(self, env: ReferenceEnv, config, *, account_position_error=True):
        self.env, self.config = env, config
        w = env.world
        self.plan = ShieldPlan(w.setup, config, account_position_error=account_position_error)
        self.possible_agents = env.possible_agents
        self.shield_metrics = dict.fromkeys(("steps", "interventions", "clipped_proposals", "fallback_steps",
                                             "saturated_steps", "repaired_steps", "dropped_pairs",
                                             "guarantee_violated_steps"), 0)
        self._model = None
        if config.others == "model":
            from swarm_cov_env.coverage import observation_commands

            self._model = observation_commands
        self.last_result = None

    def reset(self, seed=None):
        observations, infos = self.env.reset(seed=seed)
        self._last_observations = observations
        for k in self.shield_metrics:
            self.shield_metrics[k] = 0
        for info in infos.values():  # the keys of every step, with the values of a quiet one
            info["shield"] = {"proposal_clipped": False, "intervened": False, "correction": 0.0, "fallback": False,
                              "saturated": False, "repaired": False, "n_neighbors": 0, "max_violation": 0.0,
                              "dropped_pairs": 0, "model_consistent": True, "guarantee_holds": True}
        return observations, infos

    def step(self, actions: dict):
        env, w, plan = self.env, self.env.world, self.plan
        stacked = np.array([actions[a] for a in self.possible_agents], dtype=np.float64)
        u_prop, clipped = clip_to_disc(env.commands_from_actions(stacked), w.max_thrusts)  # assumption 7
        v_prop = u_prop + w.wind_estimates                                     # inverse of (4.12)
        v_pref, _ = clip_to_disc(v_prop, w.max_speeds)
        others = self._modelled(w)
        rho = plan.position_bounds
        result = safe_velocities(
            w.position_estimates, w.radii, v_pref, w.max_speeds, time_horizon=plan.time_horizon, time_step=w.dt,
            uncertainty=None if w.setup.is_calm else w.uncertainty, area=w.area,
            neighbor_dist=self.config.neighbor_dist, max_neighbors=self.config.max_neighbors,
            others_pref_velocities=others, actuator_centers=w.wind_estimates, max_thrusts=w.max_thrusts,
            safety_buffer=plan.safety_buffer, joint_repair=self.config.repairs_jointly,
            position_bounds=rho if rho.shape[0] else None,
            extra_velocity_errors=plan.extra_velocity_errors if rho.shape[0] else None,
        )
        self.last_result = result
        u, changed, correction = shielded_commands(u_prop, v_prop, result.velocities, w.wind_estimates)  # line 23
        consistent = [True] * w.n_agents if others is None else np.all(others == v_pref, axis=1).tolist()
        holds = self._holds(result, consistent)
        step = env.step_array(env.actions_from_commands(u))
        dropped = np.bincount(result.dropped_pairs[:, 0], minlength=w.n_agents).tolist() \
            if len(result.dropped_pairs) else [0] * w.n_agents
        columns = (clipped.tolist(), changed.tolist(), correction.tolist(), result.fallback.tolist(),
                   result.saturated.tolist(), result.repaired.tolist(), result.n_neighbors.tolist(),
                   result.max_violation.tolist(), dropped, consistent)
        keys = ("proposal_clipped", "intervened", "correction", "fallback", "saturated", "repaired", "n_neighbors",
                "max_violation", "dropped_pairs", "model_consistent")
        cost = env.config.cost
        for i, a in enumerate(self.possible_agents):
            step[4][a]["shield"] = {**{k: c[i] for k, c in zip(keys, columns)}, "guarantee_holds": holds}
            if cost.kind == "intervention":
                step[4][a]["cost"] = correction[i] ** 2 if cost.squared else correction[i]
        m = self.shield_metrics
        m["steps"] += 1
        m["interventions"] += int(changed.sum())
        m["clipped_proposals"] += int(clipped.sum())
        m["fallback_steps"] += int(result.fallback.sum())
        m["saturated_steps"] += int(result.saturated.sum())
        m["repaired_steps"] += int(result.repaired.sum())
        m["dropped_pairs"] += len(result.dropped_pairs)
        m["guarantee_violated_steps"] += int(not holds)
        self._last_observations = step[0]
        return step

    def _modelled(self, w):
        if self._model is None:
            return None
        from swarm_cov_env.policies import LloydPolicy

        obs = np.stack([self._last_observations[a] for a in self.possible_agents])
        s = w.setup
        layout = dict(s.observation_layout)
        commands = self._model(obs, centroid_slice=layout["centroid_offset"], mass_slice=layout["cell_mass"],
                               wind_slice=layout["wind_estimate"], lloyd_gains=s.lloyd_gains,
                               coverage_weights=s.coverage_weights, energy_weights=s.energy_weights,
                               max_thrusts=s.max_thrusts, energy_efficient=self.config.energy_efficient)
        assert LloydPolicy  # the policy this models
        return clip_to_disc(commands.astype(np.float64) + w.wind_estimates, w.max_speeds)[0]

    @staticmethod
    def _errors_in_model(w) -> bool:
        """Every wind error of the estimates planned with in its modelled ellipse (always, unless
        WindConfig.error_scale > 1): z^T S^-1 z <= 1 + 1e-9, z = 0 for S = 0."""
        if w.wind.error_scale <= 1.0:
            return True
        for z, S in zip(w.measurement_errors, w.uncertainty):
            if not S.any():
                if z.any():
                    return False
            elif np.linalg.det(S) <= 1e-12 * np.trace(S) ** 2 or z @ np.linalg.solve(S, z) > 1.0 + 1e-9:
                return False
        return True

    def _holds(self, result, consistent) -> bool:
        w, plan = self.env.world, self.plan
        holds = (plan.time_horizon >= w.dt and not result.fallback.any() and not result.saturated.any()
                 and not len(result.dropped_pairs) and all(consistent) and self._errors_in_model(w))
        if w.position_error is not None:  # docs/safety.md, section 8: conditions 8 and 9
            radii = w.radii + w.position_radii
            x = w.position_estimates
            gaps = np.linalg.norm(x[:, None] - x[None], axis=-1) - (radii[:, None] + radii[None])
            np.fill_diagonal(gaps, np.inf)
            holds = holds and plan.position_aware and plan.wind_shift_known and bool(np.all(gaps > 0))
        return holds
