"""The multi-swarm coverage env: the PettingZoo API over one :class:`~swarm_cov_env.core.world.SwarmWorld`.

The env is the API (spaces, agent names, action dicts, rewards, infos, rendering) over a world,
which holds the state arrays and steps the physics in the one compiled step; ``env.world`` is
that world, and the env's array attributes (``positions``, ``wind_estimates``, ...) are
read-only views of it. Its factories live in :mod:`swarm_cov_env.multiswarm_coverage_v0`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import operator

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle, seeding
from pettingzoo import ParallelEnv

from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig
from swarm_cov_env.families import ScenarioFamily, resolve_family
from swarm_cov_env.kernels.observations import observation_layout

from .setup import WorldSetup
from .world import SwarmWorld

__all__ = ["MultiSwarmCoverageEnv", "observation_layout"]


_WARNED_OPTIONS: set[tuple[str, ...]] = set()


def _per_agent_getter(indices) -> operator.itemgetter:
    """``operator.itemgetter`` of ``indices`` (one per agent) that returns a tuple also for a
    single agent (the index twice: its one consumer, ``zip`` with the agents, stops at them)."""
    indices = list(indices)
    return operator.itemgetter(*indices) if len(indices) > 1 else operator.itemgetter(*indices, *indices)


def _warn_ignored_options(keys: list[str]) -> None:
    """Warn once per process for each set of unknown ``reset`` options (PettingZoo's own API
    test passes ``{"options": 1}`` on every run; one line says it, not one per reset)."""
    key = tuple(keys)
    if key in _WARNED_OPTIONS:
        return
    _WARNED_OPTIONS.add(key)
    import gymnasium

    gymnasium.logger.warn(f"reset ignores unknown options {list(key)}; known: 'positions' (warned once per process)")


class _WorldView:
    """A read-only attribute of the env that is the SwarmWorld's array of the same name."""

    def __init__(self, name: str, doc: str):
        self.name, self.__doc__ = name, doc

    def __get__(self, env, owner=None):
        if env is None:
            return self
        return getattr(env.world, self.name)

    def __set__(self, env, value):
        raise AttributeError(f"{self.name} is the world's state; it is read-only on the env (env.world holds it)")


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
    With ``EnvConfig(normalized_actions=True)`` the action is ``u / u_max`` instead,
    ``Box(-1, 1, (2,), float32)`` for every agent and the unit disc as its limit (the RL
    adapters use this; for the thesis scenarios, u_max = 1, the two are the same numbers).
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
    :class:`~swarm_cov_env.core.policies.LloydPolicy` acts on exactly these observations.

    ## Rewards
    Per agent (swarms do not cooperate), ``RewardConfig``:

    - ``"coverage_progress"`` (default): ``H_j(t) - H_j(t + dt)``, the decrease over the step of
      the coverage cost (2.3) of the agent's swarm, shared by its agents. Potential-based: an
      episode's return is ``scale (H_j(0) - H_j(T))`` less the penalties, so it ranks policies as
      the final coverage cost does. Default ``scale = 10 / J_Q`` and ``collision_penalty =
      J_Q / 10`` (J_Q: the cost of one agent at Q's centre of mass,
      ``world.area_spread()``): dimensionless, ``-1`` per step in contact, and a thesis episode
      returns 15 to 17 under Lloyd (about 0.1 to 0.2 per step at the start, 0 once settled);
    - ``"energy"``: the integrand of the energy-efficient criterion (2.10) over the step, at the
      state reached: ``-dt (s ||M_V (x - CM_V)||^2 + r_e ||u||^2)``, about -30 per agent-step
      in the thesis scenario. It teaches a learner the wrong thing: an agent's own term is
      smallest for a tiny cell, and PPO on it crowded its swarm into a corner (a final cost of
      1,992 against random actions' 1,148);
    - ``"swarm_cost"``: ``-dt H_j``, the coverage cost (2.3) of the agent's swarm;

    minus ``collision_penalty`` if the agent touched another agent during the step, times
    ``scale`` (both 1 by default for ``"energy"`` and ``"swarm_cost"``). The resolved values
    are :attr:`reward_scale` and :attr:`reward_collision_penalty`.

    ## Starting state
    Fixed starts from the config, or starts drawn uniformly from each swarm's start region
    intersected with Q, at least the agent's radius (``start_clearance``) from the boundary and
    more than r_A + r_B from every other agent, from the env's own generator seeded by
    ``reset(seed=...)``. ``reset(options={"positions": (n, 2) array})`` sets them explicitly.

    ## Episode end
    No termination; every agent is truncated after ``max_cycles`` steps.

    ## Infos
    ``position`` (true), ``position_estimate`` (x_hat, what the agent knows; only with
    ``EnvConfig.position_error``), ``velocity`` (realised this step),
    ``collision`` (touched another agent this
    step), ``collision_onsets``, ``min_separation`` (smallest clearance
    ``||x_A - x_B|| - r_A - r_B`` to any other agent during the step), ``coverage_cost`` (H_j of
    its swarm), ``action_clipped``, ``boundary_contact``.

    ## Scenario families
    With ``family`` (a :class:`~swarm_cov_env.families.ScenarioFamily`, or ``scenario`` one of
    :func:`swarm_cov_env.families.family_names`: ``"tier0"``, ``"tier1"``, ``"tier2"``) the env
    draws a new world at every reset: ``reset(seed=s)`` makes it ``family.draw(s)`` (a reset
    without a seed draws a training world's seed from :attr:`np_random`;
    :meth:`~swarm_cov_env.families.ScenarioFamily.world_seed`), and :attr:`config`,
    :attr:`area` and the other fixed data are that world's. The agents, the spaces and
    ``max_cycles`` are the family's and never change; the observation bounds are the family's
    (:meth:`~swarm_cov_env.families.ScenarioFamily.observation_scale`). The reward's scale and
    penalty are each world's own (from its J_Q). Before the first reset the env holds world 0.

    ## Arguments
    ``scenario`` (a name from :func:`swarm_cov_env.scenarios.names` or a family's name; default
    ``"thesis"``), ``config`` (an :class:`~swarm_cov_env.config.EnvConfig`) or ``family``,
    ``max_cycles`` (overrides the config's or the family's),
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

    # The world's arrays, read-only here (the SwarmWorld owns and replaces them).
    positions = _WorldView("positions", "(n, 2) agent positions x, rows in possible_agents order")
    velocities = _WorldView("velocities", "(n, 2) ground velocities realised over the last step")
    commands = _WorldView("commands", "(n, 2) control inputs u applied in the last step")
    num_steps = _WorldView("num_steps", "steps taken in this episode")
    time = _WorldView("time", "num_steps * dt")
    cell_masses = _WorldView("cell_masses", "(n,) M_V of each agent's own-swarm Voronoi cell (2.5)")
    cell_centroids = _WorldView("cell_centroids", "(n, 2) CM_V of each agent's cell (2.6)")
    coverage_costs = _WorldView("coverage_costs", "(N,) H_j of each swarm (2.3)")
    true_wind = _WorldView("true_wind", "(n, 2) v_d at the agents")
    uncertainty = _WorldView("uncertainty", "(n, 2, 2) shape matrices S of the wind-error ellipses")
    measurement_errors = _WorldView("measurement_errors", "(n, 2) xi = v_hat - v_d (4.11)")
    wind_estimates = _WorldView("wind_estimates", "(n, 2) v_hat (4.4)")
    metrics = _WorldView("metrics", "episode counters (collisions, min_separation, ...)")
    position_estimates = _WorldView("position_estimates", "(n, 2) x_hat, what each agent knows of its position")
    position_errors = _WorldView("position_errors", "(n, 2) x_hat - x")
    area = _WorldView("area", "(k, 2) vertices of Q, counter-clockwise")
    radii = _WorldView("radii", "(n,) agent radii r")
    swarm_ids = _WorldView("swarm_ids", "(n,) swarm index of each agent")
    max_speeds = _WorldView("max_speeds", "(n,) v_max")
    max_thrusts = _WorldView("max_thrusts", "(n,) u_max, the actuator limit")
    coverage_weights = _WorldView("coverage_weights", "(n,) s of (2.10)")
    energy_weights = _WorldView("energy_weights", "(n,) r_e of (2.10)")
    lloyd_gains = _WorldView("lloyd_gains", "(n,) k of (2.9)")
    dt = _WorldView("dt", "the Euler step")
    density = _WorldView("density", "the density phi on Q")
    n_agents = _WorldView("n_agents", "n")
    n_swarms = _WorldView("n_swarms", "N")

    def __init__(
        self,
        scenario: str | None = None,
        *,
        config: EnvConfig | None = None,
        family: ScenarioFamily | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        render_ellipses: bool = False,
    ):
        EzPickle.__init__(
            self, scenario=scenario, config=config, family=family, max_cycles=max_cycles, render_mode=render_mode,
            render_ellipses=render_ellipses,
        )
        family = resolve_family(scenario, config, family)
        if family is not None:
            if max_cycles is not None:
                family = dataclasses.replace(family, max_cycles=max_cycles)
            config = family.draw(0)
        elif config is None:
            config = scenarios.get("thesis" if scenario is None else scenario)
        elif not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        elif scenario is not None:
            raise ValueError(
                f"give a scenario name or a config, not both (got scenario={scenario!r} and a config); "
                "to change a scenario, dataclasses.replace(scenarios.get(name), ...) it"
            )
        if max_cycles is not None and family is None:
            config = dataclasses.replace(config, max_cycles=max_cycles)
        self.family = family
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.config = config
        self.render_mode = render_mode
        self.render_ellipses = bool(render_ellipses)
        # Positions of every step of the episode, kept only when rendering (for the trails).
        self.trajectory: list[np.ndarray] = []
        # The config resolved once; the world and the spaces read it.
        setup = WorldSetup(config, None if family is None else family.observation_scale())
        self.world = SwarmWorld(setup)
        self.possible_agents = list(setup.agent_names)
        self.agents = []
        self.max_cycles = config.max_cycles
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._swarm_list = setup.swarm_ids.tolist()  # the swarm of each agent, Python ints
        # The infos' per-agent lookups, one C call each (iterating costs 1.6x, a comprehension 2x):
        # the rows of an (n, ...) array and each agent's entry of a per-swarm list.
        self._each_row = _per_agent_getter(range(setup.n_agents))
        self._each_swarm = _per_agent_getter(self._swarm_list)
        # The step's termination and truncation dicts are copies of these (a copy is a sixth of
        # dict.fromkeys at 8 agents).
        self._every_agent = {flag: dict.fromkeys(self.possible_agents, flag) for flag in (False, True)}
        self._columns = _OutputColumns(self.world.batch)
        self._build_spaces(setup)
        self._renderer = None
        self.np_random, self._np_random_seed = seeding.np_random(None)
        self._start_clearance = self.world.reset(self.world.sample_starts(self.np_random), self.np_random)

    # ------------------------------------------------------------------ spaces

    def _build_spaces(self, setup: WorldSetup) -> None:
        if math.isinf(setup.wind_bound):
            import gymnasium

            gymnasium.logger.warn(
                "the wind is a callable without a declared bound, so the observation bounds of the wind "
                "estimate are infinite (observation normalisers need finite ones): declare "
                "WindConfig(field=..., max_speed=...)"
            )
        self.observation_layout = setup.observation_layout
        # One Box built, then shallow copies (one per agent, each with its own sampling
        # generator): gymnasium's Box construction checks and formats its bounds, which costs
        # seconds at thousands of agents.
        observation_box = spaces.Box(setup.observation_low, setup.observation_high, dtype=np.float32)
        self.observation_spaces = {a: copy.copy(observation_box) for a in self.possible_agents}
        self.action_scales = setup.action_scales
        boxes: dict[float, spaces.Box] = {}
        for u in map(float, setup.action_limits):
            if u not in boxes:
                boxes[u] = spaces.Box(-np.float32(u), np.float32(u), shape=(2,), dtype=np.float32)
        self.action_spaces = {a: copy.copy(boxes[float(u)]) for a, u in zip(self.possible_agents, setup.action_limits)}
        n, lo, hi = setup.n_agents, setup.area_low, setup.area_high
        rel, wind, mass = setup.relative_speed, setup.scale.wind_bound, setup.scale.total_mass
        state_low = np.concatenate([np.tile(lo, n), np.full(2 * n, -rel / 2), np.full(2 * n, -wind), np.tile(lo, n), np.zeros(n)])
        state_high = np.concatenate([np.tile(hi, n), np.full(2 * n, rel / 2), np.full(2 * n, wind), np.tile(hi, n), np.full(n, mass * (1 + 1e-9))])
        self.state_space = spaces.Box(state_low.astype(np.float32), state_high.astype(np.float32), dtype=np.float32)

    @property
    def reward_scale(self) -> float:
        """The resolved reward scale (``RewardConfig.scale``, None filled in); settable."""
        return self.world.setup.reward_scale

    @reward_scale.setter
    def reward_scale(self, value: float) -> None:
        self.world.set_reward(float(value), self.reward_collision_penalty)

    @property
    def reward_collision_penalty(self) -> float:
        """The resolved collision penalty (``RewardConfig.collision_penalty``, None filled in); settable."""
        return self.world.setup.reward_collision_penalty

    @reward_collision_penalty.setter
    def reward_collision_penalty(self, value: float) -> None:
        self.world.set_reward(self.reward_scale, float(value))

    # ------------------------------------------------------------------ copies

    def __getstate__(self) -> dict:
        """The whole state, so that ``pickle`` and ``copy.deepcopy`` of a running episode
        continue it bit for bit (EzPickle alone would rebuild a fresh, un-reset env)."""
        state = self.__dict__.copy()
        state["_renderer"] = None  # matplotlib figures are not copied; a copy draws its own
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ reset

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random, self._np_random_seed = seeding.np_random(seed)
        if self.family is not None:  # a new world: the family's draw for this reset
            self.use_config(self.family.draw(self.family.world_seed(seed, self.np_random)))
        options = dict(options or {})
        positions = options.pop("positions", None)
        if options:  # Gymnasium convention: other options are ignored, but never silently
            _warn_ignored_options(sorted(options))
        if positions is None:
            positions = self.world.sample_starts(self.np_random)
        else:
            positions = self.world.check_positions(positions, name="reset option 'positions'")
        out = self.world.reset_world(positions, self.np_random)
        self._start_clearance = self._columns.min_separation(out)
        if self.render_mode is not None:
            self.trajectory = [positions.copy()]
        self.agents = list(self.possible_agents)
        n = self.world.n_agents
        no = [False] * n
        infos = self._infos((no, no, no), [0] * n, self._start_clearance.tolist(), [0.0] * n)
        return dict(zip(self.possible_agents, out.observations[0])), infos

    def use_config(self, config: EnvConfig) -> None:
        """Make the env's world ``config``'s from now on (a family env's draw at a reset; the
        next :meth:`reset` starts it). The spaces stay the env's, so ``config`` must fit them:
        the env's agents, its observation size and action limits, and its own observation
        bounds within the env's (its area in the env's box, its wind, mass and speeds no larger),
        else a ValueError says which does not."""
        if config.agent_names() != self.possible_agents:
            raise ValueError(f"use_config: the config's agents {config.agent_names()} are not the env's "
                             f"{self.possible_agents}")
        scale = self.world.setup.scale
        setup = WorldSetup(config, scale)
        if setup.observation_size != self.world.setup.observation_size:
            raise ValueError(f"use_config: the config's observations have {setup.observation_size} entries, the "
                             f"env's {self.world.setup.observation_size}")
        if not np.array_equal(setup.action_limits, self.world.setup.action_limits):
            raise ValueError(f"use_config: the config's action limits {setup.action_limits.tolist()} are not the "
                             f"env's {self.world.setup.action_limits.tolist()} (normalised actions make them all 1)")
        own = setup.own_scale()
        fits = (np.all(np.asarray(own.area_low) >= np.asarray(scale.area_low))
                and np.all(np.asarray(own.area_high) <= np.asarray(scale.area_high))
                and own.wind_bound <= scale.wind_bound and own.total_mass <= scale.total_mass
                and own.relative_speed <= scale.relative_speed)
        if not fits:
            raise ValueError(f"use_config: the config's observation bounds {own} exceed the env's {scale}; its "
                             "observations would be clipped (a family declares bounds that hold all its worlds)")
        self.world.use_setup(setup)
        self.config = config
        self.action_scales = setup.action_scales
        self.agents = []

    # ------------------------------------------------------------------ step

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError(self.not_running_message())
        return self.step_commands(self.actions_to_array(actions))           # validated first

    def step_commands(self, actions: np.ndarray):
        """:meth:`step` with the actions already validated and stacked, (n, 2) float64 rows in
        ``possible_agents`` order (as :meth:`actions_to_array` returns them); no further checks."""
        if not self.agents:
            raise RuntimeError(self.not_running_message())
        return self.finish_step(self.world.advance(actions, self.np_random))

    def finish_step(self, out, extra_infos: tuple | None = None):
        """The five dicts of :meth:`step` for the world's step just taken.

        Args:
            out: the :class:`~swarm_cov_env.core.batch.StepOutputs` of ``world.advance``.
            extra_infos: ``(key, values)``, one value per agent in ``possible_agents`` order,
                added to every agent's infos as ``infos[a][key]`` (a wrapper's per-step report).
        """
        if self.render_mode is not None:
            self.trajectory.append(self.world.positions.copy())
        flags, onsets, min_clear, costs, rewards, truncated = self._columns.step_columns(out)
        observations = dict(zip(self.possible_agents, out.observations[0]))
        infos = self._infos(flags, onsets, min_clear, costs, extra_infos)
        terminations = self._every_agent[False].copy()
        truncations = self._every_agent[truncated].copy()
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, dict(zip(self.possible_agents, rewards)), terminations, truncations, infos

    def not_running_message(self) -> str:
        """Why :meth:`step` cannot run now (no reset yet, or the episode is over)."""
        if self.world.num_steps >= self.max_cycles:
            return "step() called on a finished episode (truncated after max_cycles); call reset() first"
        return "step() called before reset(); call reset() first"

    def commands_from_actions(self, actions: np.ndarray) -> np.ndarray:
        """Control inputs u (n, 2) from stacked actions: the actions themselves, or
        ``a * u_max`` row by row with ``normalized_actions``."""
        return actions if self.action_scales is None else actions * self.action_scales[:, None]

    def actions_from_commands(self, commands: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`commands_from_actions`: actions (n, 2) for control inputs u."""
        return commands if self.action_scales is None else commands / self.action_scales[:, None]

    def actions_to_array(self, actions, check_finite: bool = True) -> np.ndarray:
        """Validate an action dict and stack it into (n, 2) float64 rows (zeros for dead agents).

        Raises ValueError naming the agent for unknown names, missing live agents, wrong
        shapes and non-finite values; nothing is changed when it raises. ``check_finite=False``
        leaves the finiteness of a full dict's actions to the caller (the shield's compiled
        step checks it before anything else, and calls this again to name the action).
        """
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> (2,) array, got {type(actions).__name__}")
        n = self.world.n_agents
        # Every agent acts: stack. In a plain dict an unknown name leaves an agent out, whose
        # lookup raises KeyError; a subclass may answer a missing key (defaultdict), so its names
        # are compared first.
        if len(actions) == n and (type(actions) is dict or actions.keys() == self._index.keys()):
            try:
                stacked = np.array([actions[a] for a in self.possible_agents], dtype=np.float64)
            except (KeyError, TypeError, ValueError):
                stacked = None
            if stacked is not None and stacked.shape == (n, 2) and (not check_finite or np.isfinite(stacked).all()):
                return stacked
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent name(s) {unknown}; agents are {self.possible_agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}; every live agent must act")
        u = np.zeros((n, 2))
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

    # ------------------------------------------------------------------ infos

    def _infos(self, flags, onsets, min_clear, costs, extra=None) -> dict:
        """The infos dicts; ``flags`` (action_clipped, boundary_contact, collision), ``onsets``,
        ``min_clear`` and the safety ``costs``: the per-agent columns as Python lists; ``extra``:
        (key, one value per agent)."""
        w = self.world
        clipped, boundary, touched = flags
        # One dict display per agent over columns made Python lists (or row views) in one
        # call each; the positions and velocities are copies, so an info outlives the step.
        rows = self._each_row
        positions, velocities = w.positions_and_velocities()
        columns = (
            self.possible_agents, rows(positions), rows(velocities), touched, onsets, min_clear,
            self._each_swarm(w.coverage_costs.tolist()), clipped, boundary, costs,
        )
        if extra is None:
            infos = {
                a: {
                    "position": x, "velocity": v, "collision": hit, "collision_onsets": k, "min_separation": gap,
                    "coverage_cost": cost, "action_clipped": clip, "boundary_contact": wall, "cost": c,
                }
                for a, x, v, hit, k, gap, cost, clip, wall, c in zip(*columns)
            }
        else:  # the same display with the wrapper's entry: one dict per agent, built once
            key, values = extra
            infos = {
                a: {
                    "position": x, "velocity": v, "collision": hit, "collision_onsets": k, "min_separation": gap,
                    "coverage_cost": cost, "action_clipped": clip, "boundary_contact": wall, "cost": c, key: value,
                }
                for a, x, v, hit, k, gap, cost, clip, wall, c, value in zip(*columns, values)
            }
        if w.position_error is not None:  # only then: without it the infos are unchanged
            estimates = w.position_estimates.copy()
            for i, a in enumerate(self.possible_agents):
                infos[a]["position_estimate"] = estimates[i]
        return infos

    def state(self) -> np.ndarray:
        """Global state, float32: positions (2n), velocities (2n), wind estimates (2n), cell
        centroids (2n), cell masses (n), all in ``possible_agents`` order."""
        w = self.world
        s = np.concatenate(
            [w.positions.ravel(), w.velocities.ravel(), w.wind_estimates.ravel(), w.cell_centroids.ravel(), w.cell_masses]
        )
        return np.clip(s, self.state_space.low, self.state_space.high).astype(np.float32)

    # ------------------------------------------------------------------ rendering

    def render(self, *args, **kwargs):
        """Draw the world (``render_mode`` is fixed at construction; extra arguments, which
        some RL libraries pass, are ignored)."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from swarm_cov_env.core.render import Renderer

            self._renderer = Renderer(self)
        return self._renderer.render(self.render_mode)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def unwrapped(self):
        return self




class _OutputColumns:
    """Where the env's columns sit in the compiled step's output slabs (row 0, the batch's
    :meth:`~swarm_cov_env.core.batch.WorldBatch.output_slice`), read with one ``tolist`` call
    per slab."""

    def __init__(self, batch):
        def at(name):
            return batch.output_slice(name)[1]

        self.n = batch.n_agents
        self.rewards, self.clearance, self.onsets, self.truncated, self.cost = (
            at("rewards"), at("min_separation"), at("collision_onsets"), at("truncated"), at("cost"))
        # action_clipped, boundary_contact, collision: consecutive rows of the flag slab.
        first, middle, last = at("action_clipped"), at("boundary_contact"), at("collision")
        if not (first.stop == middle.start and middle.stop == last.start):
            raise RuntimeError("the flag slab no longer starts with action_clipped, boundary_contact, collision")
        self.flags = slice(first.start, last.stop)

    def step_columns(self, out):
        """(flags (3 lists), onsets, min_separation, costs, rewards (lists), truncated) of a step."""
        n = self.n
        floats, counts = out.floats[0], out.counts[0]
        flags = out.flags[0, self.flags].reshape(3, n).tolist()
        return flags, counts[self.onsets].tolist(), floats[self.clearance].tolist(), floats[self.cost].tolist(), \
            floats[self.rewards].tolist(), bool(counts[self.truncated])

    def min_separation(self, out) -> np.ndarray:
        """(n,) each agent's clearance to its nearest other agent at a reset (a copy)."""
        return out.floats[0, self.clearance].copy()


