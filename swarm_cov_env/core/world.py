"""SwarmWorld: the state and physics of one multi-swarm coverage world (thesis sections 2.1-2.4, 4.1-4.2).

The world is arrays and one step, with no PettingZoo, no dicts and no random state of its own:
the caller passes its ``np.random.Generator`` (the env's ``np_random``), so that the env owns
seeding as Gymnasium prescribes. It is a batch of one world
(:class:`~swarm_cov_env.core.batch.WorldBatch`): the compiled step of
:mod:`swarm_cov_env.kernels.step` is the single env's, the batched env's and the shield's.

One step, in the order the physics happens:

1. clip each command onto the actuator disc ``||u|| <= u_max`` (thesis assumption 7);
2. forward Euler of (4.1): ``x(t + dt) = x(t) + dt (u + v_d(x(t), t))``;
3. the area is a wall: a centre carried out of Q is put back on its boundary (nearest point);
4. contacts (2.20), checked continuously over the straight segments of the step;
5. each swarm's Voronoi cells, their masses (2.5), centroids (2.6) and coverage costs (2.3);
6. the wind at the new positions, its uncertainty ellipses (4.71)-(4.72) and this step's
   estimate v_hat = v_d + xi (4.4)-(4.10).

With ``EnvConfig.position_error`` (beyond the thesis) step 6 is preceded by the position
measurement: each agent's estimate ``x_hat = P_Q(x + zeta)``, the Voronoi cells its swarm
computes from the estimates, and the wind read at the estimate, ``v_hat = v_d(x_hat) + xi``
with xi in the ellipse of ``v_d(x_hat)``. The physics (steps 1-5) and the metrics use the true
positions. Without it the estimates are the true arrays themselves and nothing is drawn.

The state arrays are replaced at every reset and step, never written in place: an array read
before a step keeps its values.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm_cov_env.config import EnvConfig
from swarm_cov_env.kernels.coverage import clip_to_disc
from swarm_cov_env.kernels import step as kernel
from swarm_cov_env.kernels.layout import STATE_COUNTERS

from .batch import BARE_STEP, RESET, STATE_SHAPES, StepOutputs, WorldBatch
from .setup import WorldSetup
from .starts import StartSampler, sample_starts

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


class _State:
    """A read-only state array of the world: a view of its state slab, made once per step.
    ``alias``: the field that stands in for it without a position error (the true array)."""

    def __init__(self, name: str, doc: str, alias: str | None = None):
        self.name, self.alias, self.__doc__ = name, alias, doc

    def __get__(self, world, owner=None):
        if world is None:
            return self
        name = self.alias if self.alias is not None and world.position_error is None else self.name
        view = world.views.get(name)
        if view is None:
            columns, shape = world.field_slices[name]
            view = world.views[name] = world.batch.state_f[0, columns].reshape(shape)
        return view


class SwarmWorld:
    """State arrays and physics of one world built from an :class:`~swarm_cov_env.config.EnvConfig`.

    Fixed data (per agent, swarm by swarm): ``swarm_ids``, ``radii``, ``max_speeds`` (v_max),
    ``max_thrusts`` (u_max), ``coverage_weights`` (s), ``energy_weights`` (r_e),
    ``lloyd_gains`` (k of (2.9)); the ``area`` (k, 2) counter-clockwise with its half-planes
    ``area_normals . x <= area_offsets``; ``dt``; ``density``; ``setup`` (the
    :class:`~swarm_cov_env.core.setup.WorldSetup` all of them come from).

    State, replaced by :meth:`reset` and every step: ``positions``, ``velocities`` (realised
    over the last step), ``commands``, ``num_steps``, ``time``, ``cell_masses``,
    ``cell_centroids``, ``coverage_costs`` (H_j per swarm), ``true_wind``, ``uncertainty``
    ((n, 2, 2) ellipse shape matrices S), ``measurement_errors`` (xi), ``wind_estimates``
    (v_hat), ``bias_directions``, ``in_contact`` (n, n), the position measurement
    ``position_estimates`` (x_hat), ``position_errors`` (x_hat - x), ``estimate_cell_masses``,
    ``estimate_cell_centroids`` (the cells each swarm computes from its estimates) and
    ``wind_at_estimates`` (v_d(x_hat)) -- the true arrays themselves when ``position_error`` is
    None -- and ``metrics`` (episode counters: ``steps``, ``collisions`` (contact onsets),
    ``contact_steps`` (pair-steps in contact), ``min_separation``, ``boundary_contacts``,
    ``clipped_actions``).
    """

    positions = _State("positions", "(n, 2) agent positions x")
    velocities = _State("velocities", "(n, 2) ground velocities realised over the last step")
    commands = _State("commands", "(n, 2) control inputs u applied in the last step")
    true_wind = _State("true_wind", "(n, 2) v_d at the agents")
    uncertainty = _State("uncertainty", "(n, 2, 2) shape matrices S of the wind-error ellipses")
    measurement_errors = _State("measurement_errors", "(n, 2) xi = v_hat - v_d(x_hat) (4.11)")
    wind_estimates = _State("wind_estimates", "(n, 2) v_hat (4.4)")
    bias_directions = _State("bias_directions", "(n, 2) the wind error's per-episode beta (4.9)")
    position_bias_directions = _State("position_bias_directions", "(n, 2) the position error's per-episode beta")
    position_estimates = _State("position_estimates", "(n, 2) x_hat", alias="positions")
    wind_at_estimates = _State("wind_at_estimates", "(n, 2) v_d(x_hat)", alias="true_wind")
    estimate_cell_masses = _State("estimate_cell_masses", "(n,) M_V of the cells of the estimates", alias="cell_masses")
    estimate_cell_centroids = _State("estimate_cell_centroids", "(n, 2) CM_V of the cells of the estimates",
                                     alias="cell_centroids")
    cell_masses = _State("cell_masses", "(n,) M_V (2.5)")
    cell_centroids = _State("cell_centroids", "(n, 2) CM_V (2.6)")
    coverage_costs = _State("coverage_costs", "(N,) H_j (2.3)")

    def __init__(self, config: EnvConfig | WorldSetup):
        self.use_setup(config if isinstance(config, WorldSetup) else WorldSetup(config))

    def use_setup(self, setup: WorldSetup) -> None:
        """Make this world ``setup``'s (a scenario family's next draw, at a reset): its fixed data
        and its batch of one come from ``setup``, and its state is zero until the next
        :meth:`reset`."""
        self.setup = setup
        self.config = setup.config
        for name in ("area", "area_normals", "area_offsets", "n_agents", "n_swarms", "swarm_ids", "radii",
                     "max_speeds", "max_thrusts", "coverage_weights", "energy_weights", "lloyd_gains", "dt",
                     "density", "wind", "wind_at", "start_samplers", "position_error", "position_radii",
                     "wind_lipschitz"):
            setattr(self, name, getattr(setup, name))
        self.batch = WorldBatch(setup, 1)
        #: Each state field's (columns of the state slab, shape).
        self.field_slices = {name: self.batch.field_slice(name) for name in STATE_SHAPES}
        self._stages = {stage: np.array([stage], dtype=np.int64) for stage in (RESET, BARE_STEP)}
        self._no_position_errors = np.zeros((self.n_agents, 2))
        self._generators = [None]  # the one world's generator, in the list the batch takes
        self.views: dict = {}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["views"] = {}
        del state["wind_at"]  # a closure: the setup rebuilds it
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.wind_at = self.setup.wind_at

    # ------------------------------------------------------------------ state

    def state_array(self, name: str) -> np.ndarray:
        """The state field ``name`` (:data:`~swarm_cov_env.kernels.layout.STATE_FIELDS`) of this
        world, as an array of its shape (a view of the current state slab)."""
        return self.batch.world_field(0, name)

    def positions_and_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (positions, velocities), (n, 2) each, made in one copy of their slab."""
        both = self.batch.state_f[0, : 4 * self.n_agents].copy().reshape(2, self.n_agents, 2)
        return both[0], both[1]

    @property
    def position_errors(self) -> np.ndarray:
        """(n, 2) x_hat - x (zeros without a position error)."""
        if self.position_error is None:
            return self._no_position_errors
        return self.position_estimates - self.positions

    @property
    def density_means(self) -> np.ndarray:
        """(c, 2) the density's mixture means at this step's time (they move with a moving
        density; (0, 2) for a uniform one)."""
        return self.state_array("density_means")

    @property
    def density_now(self):
        """The density at this step's time: :attr:`density` itself unless its means move, then
        that mixture with its means at :attr:`density_means`."""
        d = self.density
        if d is None or not getattr(d, "moving", False):
            return d
        return d.at(self.density_means.copy())

    @property
    def in_contact(self) -> np.ndarray:
        """(n, n) bool, the pairs in contact at the end of the last step."""
        return self.batch.contacts[0]

    @property
    def num_steps(self) -> int:
        """Steps taken in this episode."""
        return int(self.batch.state_i[0, 0])

    @property
    def time(self) -> float:
        """``num_steps * dt``."""
        return float(self.state_array("time"))

    @property
    def metrics(self) -> dict:
        """Episode counters: ``steps``, ``collisions`` (contact onsets), ``contact_steps``,
        ``min_separation``, ``boundary_contacts``, ``clipped_actions``."""
        c = dict(zip(STATE_COUNTERS, self.batch.state_i[0].tolist()))
        return {
            "steps": c["num_steps"], "collisions": c["collisions"], "contact_steps": c["contact_steps"],
            "min_separation": float(self.state_array("min_separation")), "boundary_contacts": c["boundary_contacts"],
            "clipped_actions": c["clipped_actions"],
        }

    @property
    def is_calm(self) -> bool:
        """No wind and no measurement error: every uncertainty ellipse is the point 0."""
        return self.setup.is_calm

    def area_mass(self) -> float:
        """The mass of Q under the density (its area for phi = 1)."""
        return self.setup.area_mass

    def area_spread(self) -> float:
        """J_Q: the coverage cost (2.3) of one agent at Q's centre of mass (the polar second
        moment of Q under the density; exact for phi = 1): the unit in which the default
        reward measures coverage progress (:class:`~swarm_cov_env.config.RewardConfig`)."""
        return self.setup.area_spread

    def wind_speed_bound(self) -> float:
        """An upper bound of ``||v_hat||`` over Q (``inf`` for a callable without ``max_speed``)."""
        return self.setup.wind_bound

    def set_reward(self, scale: float, collision_penalty: float, kind: str | None = None) -> None:
        """Give the step's rewards another resolved scale and collision penalty from now on
        (the env's settable ``reward_scale`` and ``reward_collision_penalty``) and, given
        ``kind``, another reward kind (:class:`~swarm_cov_env.wrappers.CoverageProgressReward`)."""
        self.setup = self.batch.setup = self.setup.with_reward(scale, collision_penalty, kind)

    # ------------------------------------------------------------------ starts

    def sample_starts(self, rng: np.random.Generator) -> np.ndarray:
        """Start positions (n, 2): each swarm's fixed starts, or draws from its start region.

        Drawn starts keep the config's ``start_clearance`` (default: the agent's radius) from
        the boundary and more than r_A + r_B from every agent placed before, swarm by swarm.
        """
        return sample_starts(self.config, self.start_samplers, self.radii, self.swarm_ids, rng)

    def check_positions(self, positions, name: str = "positions") -> np.ndarray:
        """``positions`` as a finite (n, 2) float64 array inside Q, or a ValueError naming the agent."""
        positions = np.array(positions, dtype=np.float64)
        if positions.shape != (self.n_agents, 2):
            raise ValueError(f"{name} must be a finite ({self.n_agents}, 2) array, got shape {positions.shape}")
        if not np.all(np.isfinite(positions)):
            k = int(np.flatnonzero(~np.isfinite(positions).all(axis=1))[0])
            raise ValueError(f"{name} must be finite; {self.setup.agent_names[k]} has {positions[k].tolist()}")
        outside = self.area_normals @ positions.T > self.area_offsets[:, None] + 1e-12
        if outside.any():
            k = int(np.flatnonzero(outside.any(axis=0))[0])
            raise ValueError(f"{name}: {self.setup.agent_names[k]} lies outside the area")
        return positions

    # ------------------------------------------------------------------ reset and step

    def reset(self, positions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Start an episode at ``positions`` (already checked, (n, 2) float64).

        Draws the per-episode wind-error bias directions and the first wind estimate from
        ``rng``. Returns each agent's clearance to its nearest other agent, (n,).
        """
        out = self.reset_world(positions, rng)
        return self.batch.output(out, "min_separation")[0].copy()

    def reset_world(self, positions: np.ndarray, rng: np.random.Generator) -> StepOutputs:
        """:meth:`reset`, returning the compiled step's outputs (the observations included)."""
        batch = self.batch
        batch.state_f = np.zeros_like(batch.state_f)
        batch.field("positions")[0] = positions
        return self._run(self._stages[RESET], np.zeros((1, self.n_agents, 2)), rng)

    def clip_commands(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each command scaled radially onto its actuator disc ``||u|| <= u_max`` (assumption 7).

        Returns (commands (n, 2), clipped (n,) bool); rows inside the disc are unchanged.
        """
        return clip_to_disc(commands, self.max_thrusts)

    def step(self, commands: np.ndarray, rng: np.random.Generator) -> StepResult:
        """Advance one step ``dt`` under ``commands`` ((n, 2) float64 control inputs u, finite,
        checked by the caller)."""
        stage = np.array([BARE_STEP | kernel.COMMANDS_GIVEN], dtype=np.int64)
        out = self._run(stage, np.ascontiguousarray(commands, dtype=np.float64)[None], rng)
        return self.step_result(out)

    def advance(self, actions: np.ndarray, rng: np.random.Generator, *, stage: int = BARE_STEP, shield=None,
                counters=None, others=None) -> StepOutputs:
        """One call of the compiled step for this world, its state replaced by the result.

        Args:
            actions: (n, 2) float64 actions in the env's units (the proposals under a shield).
            rng: the env's generator, which the step draws from.
            stage: :data:`~swarm_cov_env.core.batch.BARE_STEP`, ``SHIELDED_STEP`` or
                ``SHIELD_ONLY`` (the state is then not replaced: nothing changes).
            shield, counters, others: the shield's plan, its (1, 8) counters and the others'
                assumed preferences ((1, n, 2), ``"model"`` mode), as
                :meth:`~swarm_cov_env.core.batch.WorldBatch.run` takes them.
        Returns:
            The :class:`~swarm_cov_env.core.batch.StepOutputs` of the call (row 0).
        """
        return self._run(self._stage_array(stage), actions[None], rng, shield, counters, others, stage)

    def _stage_array(self, stage: int) -> np.ndarray:
        array = self._stages.get(stage)
        if array is None:
            array = self._stages[stage] = np.array([stage], dtype=np.int64)
        return array

    def _run(self, stages, actions, rng, shield=None, counters=None, others=None, stage=None) -> StepOutputs:
        batch = self.batch
        if (int(stages[0]) if stage is None else stage) & (kernel.ADVANCE | kernel.RESET):
            batch.state_f = batch.state_f.copy()  # replaced, never written in place
            self.views = {}
        self._generators[0] = rng
        out = batch.run(stages, actions, self._generators, shield=shield, counters=counters, others=others)
        self.last = out
        return out

    def step_result(self, out: StepOutputs) -> StepResult:
        """The :class:`StepResult` of a step's outputs (row 0)."""
        batch = self.batch
        return StepResult(self.commands, batch.output(out, "action_clipped")[0], batch.output(out, "boundary_contact")[0],
                          batch.output(out, "collision")[0], batch.output(out, "collision_onsets")[0],
                          batch.output(out, "min_separation")[0])

    def outcome(self, out: StepOutputs) -> int:
        """The call's outcome for this world (``swarm_cov_env.kernels.step.DONE``, ...)."""
        return int(out.counts[0, self.batch.outcome_column])
