"""Batched worlds: B independent multi-swarm coverage worlds stepped together (thesis chapters 2-4).

:class:`VectorMultiSwarmEnv` holds the state of B worlds of one configuration as (B, ...)
arrays and steps them all in one compiled loop (:mod:`swarm_cov_env.batch_kernels`), under
the ORCA shield or bare. World b is exactly the episode that one
``msc.parallel_env(config=...)`` (under ``OrcaShield(env, shield)`` when shielded) plays when
reset with seed ``s + b`` and given the same actions: observations, rewards, positions and
infos agree bit for bit, across auto-resets. ``docs/vector.md`` has the layout, the
auto-reset rule and measured rates.

::

    from swarm_cov_env.vector import VectorMultiSwarmEnv

    venv = VectorMultiSwarmEnv("thesis_wind", num_envs=256)
    obs, infos = venv.reset(seed=0)                   # obs (256, 8, d) float32
    obs, rewards, terminations, truncations, infos = venv.step(actions)   # actions (256, 8, 2)

:func:`swarm_cov_env.vector_sb3.make_vector_vec_env` is a stable-baselines3 ``VecEnv`` of
B * n agents over it, as :func:`swarm_cov_env.sb3.make_vec_env` is over single envs.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode

from swarm_cov_env import batch_kernels as bk
from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, ShieldConfig
from swarm_cov_env.factory import resolve_shield
from swarm_cov_env.orca import SafeVelocities, _repaired_jointly, _search_mode
from swarm_cov_env.orca.lines import _apothem_factor, _polygon_normals
from swarm_cov_env.orca.validate import _area_normals, _positive, _radius_margin, _safety_buffer
from swarm_cov_env.position import disc_shape_matrices
from swarm_cov_env.wrappers.shield import _ACTUATOR_SIDES, _NO_PAIRS, _RADIUS_MARGIN, SHIELD_REPORT_AT_RESET

__all__ = ["VectorMultiSwarmEnv", "AGENT_INFO_KEYS", "SHIELD_INFO_KEYS"]

#: The per-agent info arrays of every step, (B, n) unless noted, as ``infos[a][key]`` of the
#: single env.
AGENT_INFO_KEYS = (
    "position", "velocity", "collision", "collision_onsets", "min_separation", "coverage_cost", "action_clipped",
    "boundary_contact",
)
#: The shield report's arrays, ``infos["shield"][key]`` (B, n), as ``infos[a]["shield"][key]``.
SHIELD_INFO_KEYS = tuple(SHIELD_REPORT_AT_RESET)


def _probe_dot_mode(normals: np.ndarray, n: int, low: np.ndarray, high: np.ndarray) -> int:
    """:func:`swarm_cov_env.batch_kernels.probe_dot_mode`, warning (and taking the plain
    rounding) where no mode reproduces this machine's BLAS."""
    mode = bk.probe_dot_mode(normals, n, low, high)
    if mode is None:
        warnings.warn(
            "this BLAS rounds the area test normals @ points.T in a way the batched worlds do not "
            "reproduce; a centre within a rounding error of the wall may be judged differently than "
            "in the single env", stacklevel=3,
        )
        return bk.DOT_PLAIN
    return mode


class VectorMultiSwarmEnv:
    """B independent worlds of one configuration, stepped together; optionally shielded.

    Args:
        scenario: a scenario name (default ``"thesis"``, as ``parallel_env``), or
        config: an :class:`~swarm_cov_env.config.EnvConfig` (not both).
        num_envs: B >= 1 worlds.
        shield: a :class:`~swarm_cov_env.config.ShieldConfig`; ``True`` (default) for
            ``ShieldConfig()``, ``None`` or ``False`` for bare worlds (as
            :func:`swarm_cov_env.make_env`). ``others="model"`` is not supported (its
            assumed commands come from each world's observations through Python). With
            ``EnvConfig.position_error`` the shield plans from the estimates, as
            ``OrcaShield(env, shield)`` does by default (``account_position_error=True``).
        seed: seeds the worlds' generators (world b with ``seed + b``) for a first
            :meth:`reset` without a seed; ``None``: fresh entropy.
        correction_penalty: lam >= 0 of :class:`~swarm_cov_env.wrappers.CorrectionPenalty`
            (shield only): rewards lose ``lam ||u - u_prop||^2``.

    Spaces: :attr:`single_observation_space` is one agent's observation Box (d,) and
    :attr:`observation_space` the batch's (B, n, d); :attr:`single_action_space` one world's
    (n, 2) and :attr:`action_space` the batch's (B, n, 2), each agent's row bounded by its
    actuator limit u_max. Agent i of every world is ``possible_agents[i]``.

    :meth:`reset` returns ``(obs, infos)``; :meth:`step` takes actions (B, n, 2) and returns
    ``(obs (B, n, d) float32, rewards (B, n) float64, terminations (B, n) bool,
    truncations (B, n) bool, infos)``. ``infos`` is a dict of arrays:

    - per agent, (B, n) unless noted, the single env's ``infos[a]`` entries:
      ``position`` (B, n, 2), ``velocity`` (B, n, 2), ``collision``, ``collision_onsets``,
      ``min_separation``, ``coverage_cost``, ``action_clipped``, ``boundary_contact`` and, with
      ``EnvConfig.position_error``, ``position_estimate`` (B, n, 2);
    - shielded, ``infos["shield"]``: a dict of (B, n) arrays with the shield report's keys
      (``proposal_clipped``, ``intervened``, ``correction``, ``fallback``, ``saturated``,
      ``repaired``, ``n_neighbors``, ``max_violation``, ``dropped_pairs``,
      ``model_consistent``, ``guarantee_holds``), as ``infos[a]["shield"]``;
    - ``infos["autoreset"]`` (B,) bool: the worlds this call reset (see below).

    Auto-reset, Gymnasium's ``AutoresetMode.NEXT_STEP``: a world whose episode was truncated
    (``max_cycles`` steps) keeps its last state until the next :meth:`step`; that call resets
    it (no seed: its generator goes on, as ``env.reset()``) and ignores its actions. For that
    world the call returns the first observation of the new episode, reward 0, no termination
    or truncation, the reset's infos (those of the single env's ``reset``; shield keys with
    the values of a step in which nothing happened,
    :data:`~swarm_cov_env.wrappers.shield.SHIELD_REPORT_AT_RESET`) and ``autoreset`` True.
    The env has no termination: ``terminations`` is always False.

    Episode counters: :attr:`metrics` (``SwarmWorld.metrics``) and, shielded,
    :attr:`shield_metrics` (``OrcaShield.shield_metrics``), one (B,) array per key, for the
    episode each world is in (a truncated world's until its reset).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "name": "multiswarm_coverage_v0_vector"}
    render_mode = None  # the batch does not render; a single env does (msc.parallel_env)

    def __init__(
        self,
        scenario: str | None = None,
        *,
        config: EnvConfig | None = None,
        num_envs: int = 1,
        shield: ShieldConfig | bool | None = True,
        seed: int | None = None,
        correction_penalty: float = 0.0,
    ):
        if config is None:
            config = scenarios.get("thesis" if scenario is None else scenario)
        elif not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        elif scenario is not None:
            raise ValueError(
                f"give a scenario name or a config, not both (got scenario={scenario!r} and a config); "
                "to change a scenario, dataclasses.replace(scenarios.get(name), ...) it"
            )
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if callable(config.wind.field):
            raise ValueError(
                "VectorMultiSwarmEnv supports the built-in wind fields ('none', 'uniform', 'thesis'), "
                "not a wind callable; use msc.parallel_env for a callable field"
            )
        shield = resolve_shield(shield)
        if shield is not None and shield.others != "proposed":
            raise ValueError(
                f"VectorMultiSwarmEnv supports ShieldConfig(others='proposed') only, got others={shield.others!r}; "
                "use OrcaShield over msc.parallel_env for 'model' mode"
            )
        lam = float(correction_penalty)
        if not math.isfinite(lam) or lam < 0:
            raise ValueError(f"correction_penalty must be finite and >= 0, got {correction_penalty!r}")
        if lam and shield is None:
            raise ValueError("correction_penalty needs the shield (there is no correction without it)")
        self.config = config
        self.shield = shield
        self.correction_penalty = lam
        self.num_envs = B = int(num_envs)
        # One template env: the spaces, the observation bounds and the world whose reset code
        # starts every world's episode (resets are per world, in Python; steps are batched).
        self._template = msc.parallel_env(config=config)
        world = self._world = self._template.world
        self.possible_agents = list(self._template.possible_agents)
        self.n_agents = n = world.n_agents
        self.max_cycles = config.max_cycles
        self._build_spaces()
        self._build_constants()
        self._allocate(B, n)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        self._rngs = [seeding.np_random(None if seed is None else int(seed) + b)[0] for b in range(B)]
        self._rng_fresh = np.ones(B, dtype=bool)  # generator replaced since its state was packed
        self._started = False
        self._needs_reset = np.zeros(B, dtype=bool)

    # ------------------------------------------------------------------ construction

    def _build_spaces(self) -> None:
        env, B, n = self._template, self.num_envs, self.n_agents
        self.single_observation_space = env.observation_space(self.possible_agents[0])
        for a in self.possible_agents:
            if env.observation_space(a) != self.single_observation_space:  # pragma: no cover - one layout
                raise ValueError(f"agents have different observation spaces ({a})")
        self.observation_layout = env.observation_layout
        low = np.stack([env.action_space(a).low for a in self.possible_agents])
        high = np.stack([env.action_space(a).high for a in self.possible_agents])
        self.single_action_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(np.broadcast_to(low, (B, n, 2)), np.broadcast_to(high, (B, n, 2)),
                                       dtype=np.float32)
        obs = self.single_observation_space
        d = obs.shape[0]
        self.observation_space = spaces.Box(np.broadcast_to(obs.low, (B, n, d)), np.broadcast_to(obs.high, (B, n, d)),
                                            dtype=np.float32)

    def _build_constants(self) -> None:
        world, cfg = self._world, self.config
        env = self._template
        self._wind = bk.wind_arguments(cfg.wind)
        density = bk.density_arguments(world.density)
        scales = getattr(env, "action_scales", None)  # normalised actions: u = a * u_max
        self._normalized = scales is not None
        self._action_scales = np.ones(world.n_agents) if scales is None else np.ascontiguousarray(scales, np.float64)
        normals = np.ascontiguousarray(world.area_normals, dtype=np.float64)
        offsets = np.ascontiguousarray(world.area_offsets, dtype=np.float64)
        lo, hi = world.area.min(axis=0), world.area.max(axis=0)
        self._physics = (
            world.radii, world.max_thrusts, world.swarm_ids, world.coverage_weights, world.energy_weights,
            float(world.dt), world.area, normals, offsets, _probe_dot_mode(normals, world.n_agents, lo, hi),
            density, int(world.n_swarms), self._action_scales, self._normalized,
        )
        reward = cfg.reward
        kinds = bk.REWARD_KINDS
        if reward.kind not in kinds:  # pragma: no cover - a kind added to RewardConfig but not here
            raise ValueError(f"VectorMultiSwarmEnv has no reward kind {reward.kind!r}; known: {sorted(kinds)}")
        # The env's resolved scale and penalty (RewardConfig's None defaults filled in).
        scale = getattr(env, "reward_scale", reward.scale)
        penalty = getattr(env, "reward_collision_penalty", reward.collision_penalty)
        self._reward = (kinds[reward.kind], float(scale), float(penalty), self.correction_penalty, int(cfg.max_cycles))
        self._obs_args = (world.swarm_ids, env._n_neighbors, env._obs_offsets, env._obs_low, env._obs_high)
        pe = getattr(world, "position_error", None)
        self._position_error = pe is not None
        rho = np.ascontiguousarray(getattr(world, "position_radii", np.zeros(world.n_agents)), dtype=np.float64)
        modes = {"uniform": bk.ERROR_UNIFORM, "boundary": bk.ERROR_BOUNDARY, "adversarial": bk.ERROR_ADVERSARIAL}
        self._position = (
            self._position_error, disc_shape_matrices(rho), modes[pe.error] if pe is not None else bk.ERROR_UNIFORM,
            float(pe.bias_mix) if pe is not None else 0.0, world.radii + rho,
        )
        if self.shield is not None:
            s = self.shield
            tau = _positive("time_horizon", s.horizon(world.dt))
            if tau < world.dt:
                warnings.warn(f"time_horizon {tau} < dt {world.dt}: the collision guarantee needs tau >= dt",
                              stacklevel=3)
            area_n, area_b = _area_normals(world.area)
            search, nd, mn = _search_mode(s.neighbor_dist, s.max_neighbors, "auto", world.n_agents)
            if self._position_error:  # as OrcaShield (account_position_error=True) and safe_velocities
                lipschitz = world.wind_lipschitz  # finite for the built-in fields
                bounds = (rho, world.radii + rho, np.ascontiguousarray(lipschitz * rho))
                buffer = s.buffer(world.max_speeds, world.dt, world.position_radii)
            else:
                bounds = (np.zeros(0), world.radii, np.zeros(0))
                buffer = s.buffer(world.max_speeds, world.dt)
            self._shield_consts = (
                bool(world.is_calm), area_n, area_b, _polygon_normals(_ACTUATOR_SIDES),
                _apothem_factor(_ACTUATOR_SIDES),
                tau, float(world.dt), _radius_margin(_RADIUS_MARGIN),
                _safety_buffer(buffer), search, nd, mn, bool(s.repairs_jointly), *bounds,
            )
            self._guarantee_possible = tau >= world.dt

    def _allocate(self, B: int, n: int) -> None:
        N = self._world.n_swarms
        z2 = lambda: np.zeros((B, n, 2))  # noqa: E731
        self._positions, self._velocities, self._commands = z2(), z2(), z2()
        self._in_contact = np.zeros((B, n, n), dtype=np.bool_)
        self._bias_directions, self._true_wind, self._errors, self._wind_estimates = z2(), z2(), z2(), z2()
        self._uncertainty = np.zeros((B, n, 2, 2))
        self._cell_masses = np.zeros((B, n))
        self._cell_centroids = z2()
        self._coverage_costs = np.zeros((B, N))
        self._num_steps = np.zeros(B, dtype=np.int64)
        self._time = np.zeros(B)
        self._state = (self._positions, self._velocities, self._commands, self._in_contact, self._bias_directions,
                       self._true_wind, self._uncertainty, self._errors, self._wind_estimates, self._cell_masses,
                       self._cell_centroids, self._coverage_costs, self._num_steps, self._time)
        self._metric_keys = ("steps", "collisions", "contact_steps", "min_separation", "boundary_contacts",
                             "clipped_actions")
        self._metrics = tuple(np.zeros(B, dtype=np.float64 if k == "min_separation" else np.int64)
                              for k in self._metric_keys)
        self._shield_metric_keys = ("steps", "interventions", "clipped_proposals", "fallback_steps", "saturated_steps",
                                    "repaired_steps", "dropped_pairs", "guarantee_violated_steps")
        self._shield_metrics = tuple(np.zeros(B, dtype=np.int64) for _ in self._shield_metric_keys)
        # The agents' view with position errors: estimates, their bias directions, estimate cells.
        self._x_hat, self._position_bias = z2(), z2()
        self._estimate_masses, self._estimate_centroids = np.zeros((B, n)), z2()
        self._estimates = (self._x_hat, self._position_bias, self._estimate_masses, self._estimate_centroids)
        self._rng_state = np.zeros((B, 4), dtype=np.uint64)
        self._start_clearance = np.zeros((B, n))
        # The first pass's results, between the shield's two compiled parts.
        self._u_prop, self._v_prop, self._v_pref, self._first = z2(), z2(), z2(), z2()
        self._proposal_clipped = np.zeros((B, n), dtype=np.bool_)
        self._fallback = np.zeros((B, n), dtype=np.bool_)
        self._saturated = np.zeros((B, n), dtype=np.bool_)
        self._repaired = np.zeros((B, n), dtype=np.bool_)
        self._max_violation = np.zeros((B, n))
        self._n_neighbors = np.zeros((B, n), dtype=np.int64)
        self._dropped = np.zeros((B, n), dtype=np.int64)
        self._n_dropped = np.zeros(B, dtype=np.int64)
        self._needs_repair = np.zeros(B, dtype=np.bool_)

    # ------------------------------------------------------------------ state, read-only

    def _view(self, array: np.ndarray) -> np.ndarray:
        view = array.view()
        view.flags.writeable = False
        return view

    @property
    def positions(self) -> np.ndarray:
        """(B, n, 2) agent positions (read-only view)."""
        return self._view(self._positions)

    @property
    def velocities(self) -> np.ndarray:
        """(B, n, 2) ground velocities realised over the last step (read-only view)."""
        return self._view(self._velocities)

    @property
    def commands(self) -> np.ndarray:
        """(B, n, 2) control inputs u applied in the last step, after the actuator clip (read-only view)."""
        return self._view(self._commands)

    @property
    def cell_centroids(self) -> np.ndarray:
        """(B, n, 2) centroids CM_V (2.6) of each agent's own-swarm cell (read-only view)."""
        return self._view(self._cell_centroids)

    @property
    def cell_masses(self) -> np.ndarray:
        """(B, n) masses M_V (2.5) of each agent's own-swarm cell (read-only view)."""
        return self._view(self._cell_masses)

    @property
    def wind_estimates(self) -> np.ndarray:
        """(B, n, 2) this step's wind estimates v_hat (read-only view)."""
        return self._view(self._wind_estimates)

    @property
    def coverage_costs(self) -> np.ndarray:
        """(B, N) coverage cost H_j (2.3) of each swarm (read-only view)."""
        return self._view(self._coverage_costs)

    @property
    def num_steps(self) -> np.ndarray:
        """(B,) steps of each world's current episode (read-only view)."""
        return self._view(self._num_steps)

    @property
    def metrics(self) -> dict:
        """Episode counters of ``SwarmWorld.metrics``, one (B,) array per key (copies)."""
        return {k: v.copy() for k, v in zip(self._metric_keys, self._metrics)}

    @property
    def shield_metrics(self) -> dict:
        """``OrcaShield.shield_metrics``, one (B,) array per key (copies); {} without a shield."""
        if self.shield is None:
            return {}
        return {k: v.copy() for k, v in zip(self._shield_metric_keys, self._shield_metrics)}

    @property
    def np_random(self) -> list[np.random.Generator]:
        """The worlds' generators, in the state the single envs' ``np_random`` would have now
        (the compiled loop advances a packed copy of each state; this writes it back)."""
        for b, rng in enumerate(self._rngs):
            if not self._rng_fresh[b]:
                bk.pcg64_unpack(rng, self._rng_state[b])
        return list(self._rngs)

    # ------------------------------------------------------------------ reset

    def reset(self, seed=None, options: dict | None = None):
        """Reset every world; returns ``(obs (B, n, d), infos)``.

        Args:
            seed: None (each world's generator goes on), an int s (world b gets ``s + b``, as
                SB3's ``VecEnv.seed`` does) or a sequence of B ints.
            options: None, or ``{"positions": starts}`` with starts a (B, n, 2) array, or a
                sequence of B entries, each an (n, 2) array or None (that world draws its starts).
        """
        B = self.num_envs
        if seed is not None:
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
                seeds = [int(seed) + b for b in range(B)]
            else:
                seeds = list(seed)
                if len(seeds) != B or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool)
                                              for s in seeds):
                    raise ValueError(f"seed must be None, an int or a sequence of {B} ints, got {seed!r}")
            self._rngs = [seeding.np_random(int(s))[0] for s in seeds]
            self._rng_fresh[:] = True
        options = dict(options or {})
        positions = options.pop("positions", None)
        if options:
            raise ValueError(f"reset: unknown options {sorted(options)}; known: 'positions' ((B, n, 2) array)")
        starts = self._start_options(positions)
        for b in range(B):
            self._reset_world(b, starts[b])
        self._started = True
        self._needs_reset[:] = False
        everyone = np.ones(B, dtype=bool)
        obs = np.empty((B, self.n_agents, self.single_observation_space.shape[0]), dtype=np.float32)
        self._observe(everyone, obs)
        infos = self._new_infos()
        self._fill_reset_infos(infos, everyone)
        return obs, infos

    def _start_options(self, positions) -> list:
        """One entry per world, None or (n, 2) float64, from the ``positions`` reset option."""
        B, n = self.num_envs, self.n_agents
        if positions is None:
            return [None] * B
        if isinstance(positions, np.ndarray) or not isinstance(positions, (list, tuple)):
            array = np.asarray(positions, dtype=np.float64)
            if array.shape != (B, n, 2):
                raise ValueError(f"reset option 'positions' must have shape {(B, n, 2)}, got {array.shape}")
            return list(array)
        if len(positions) != B:
            raise ValueError(f"reset option 'positions' must have one entry per world ({B}), got {len(positions)}")
        return [None if p is None else np.asarray(p, dtype=np.float64) for p in positions]

    def reset_worlds(self, worlds, seeds=None) -> np.ndarray:
        """Reset only ``worlds`` (indices) now, optionally with ``seeds`` (one int each); returns
        their first observations (len(worlds), n, d). Their pending auto-reset is cleared."""
        worlds = [int(b) for b in np.atleast_1d(np.asarray(worlds, dtype=np.int64))]
        if seeds is not None:
            seeds = list(seeds)
            if len(seeds) != len(worlds):
                raise ValueError(f"reset_worlds: {len(worlds)} worlds but {len(seeds)} seeds")
        for k, b in enumerate(worlds):
            if not 0 <= b < self.num_envs:
                raise ValueError(f"reset_worlds: world {b} does not exist (0 <= b < {self.num_envs})")
            if seeds is not None and seeds[k] is not None:
                self._rngs[b] = seeding.np_random(int(seeds[k]))[0]
                self._rng_fresh[b] = True
            self._reset_world(b, None)
            self._needs_reset[b] = False
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[worlds] = True
        obs = np.empty((self.num_envs, self.n_agents, self.single_observation_space.shape[0]), dtype=np.float32)
        self._observe(mask, obs)
        return obs[worlds]

    def _reset_world(self, b: int, positions) -> None:
        """World b's reset, by ``SwarmWorld.reset`` on its own generator (as the single env)."""
        rng, world = self._rngs[b], self._world
        if not self._rng_fresh[b]:
            bk.pcg64_unpack(rng, self._rng_state[b])
        if positions is None:
            positions = world.sample_starts(rng)
        else:
            positions = world.check_positions(positions, name=f"reset option 'positions' of world {b}")
        self._start_clearance[b] = world.reset(positions, rng)
        self._rng_state[b] = bk.pcg64_pack(rng)
        self._rng_fresh[b] = False
        self._positions[b] = world.positions
        self._velocities[b] = world.velocities
        self._commands[b] = world.commands
        self._in_contact[b] = world.in_contact
        self._bias_directions[b] = world.bias_directions
        self._true_wind[b] = world.true_wind
        self._uncertainty[b] = world.uncertainty
        self._errors[b] = world.measurement_errors
        self._wind_estimates[b] = world.wind_estimates
        self._cell_masses[b] = world.cell_masses
        self._cell_centroids[b] = world.cell_centroids
        self._coverage_costs[b] = world.coverage_costs
        if self._position_error:
            self._x_hat[b] = world.position_estimates
            self._position_bias[b] = world.position_bias_directions
            self._estimate_masses[b] = world.estimate_cell_masses
            self._estimate_centroids[b] = world.estimate_cell_centroids
        self._num_steps[b] = 0
        self._time[b] = 0.0
        for key, values in zip(self._metric_keys, self._metrics):
            values[b] = world.metrics[key]
        for values in self._shield_metrics:
            values[b] = 0

    # ------------------------------------------------------------------ step

    def _check_actions(self, actions) -> np.ndarray:
        expected = (self.num_envs, self.n_agents, 2)
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"actions must be a numeric array of shape {expected}, got {type(actions).__name__}"
            ) from None
        if a.shape != expected:
            raise ValueError(f"actions must have shape {expected} (worlds, agents, 2), got {a.shape}")
        finite = np.isfinite(a).all(axis=2)
        if not finite.all():
            b, i = (int(v) for v in np.argwhere(~finite)[0])
            raise ValueError(f"action of world {b}, {self.possible_agents[i]} must be finite, got {a[b, i].tolist()}")
        return np.ascontiguousarray(a)

    def step(self, actions):
        """Step every world once (see the class docstring for the returns and the auto-reset)."""
        if not self._started:
            raise RuntimeError("step() called before reset(); call reset() first")
        commands = self._check_actions(actions)
        B, n = self.num_envs, self.n_agents
        resetting = self._needs_reset.copy()
        for b in np.flatnonzero(resetting):
            self._reset_world(int(b), None)
        active = ~resetting
        if self.shield is not None:
            self._shield_first_pass(active, commands)
        rewards = np.zeros((B, n))
        truncated = np.zeros(B, dtype=bool)
        out = (rewards, truncated, np.zeros((B, n), dtype=bool), np.zeros((B, n), dtype=np.int64), np.zeros((B, n)),
               np.zeros((B, n), dtype=bool), np.zeros((B, n), dtype=bool), np.zeros((B, n), dtype=bool),
               np.zeros((B, n)), np.zeros((B, n), dtype=bool))
        planned_from = self._x_hat.copy() if self._position_error else self._positions
        shield_in = (self._u_prop, self._proposal_clipped, self._v_prop, self._first, self._fallback, self._saturated,
                     self._repaired, self._n_dropped, self.shield is not None and self._guarantee_possible,
                     planned_from)
        bk.world_step(active, commands, self.shield is not None, self._physics, self._wind, self._reward, shield_in,
                      self._state, self._metrics, self._shield_metrics, self._rng_state, out, self._position,
                      self._estimates)
        obs = np.empty((B, n, self.single_observation_space.shape[0]), dtype=np.float32)
        self._observe(np.ones(B, dtype=bool), obs)
        infos = self._new_infos()
        infos["collision"], infos["collision_onsets"], infos["min_separation"] = out[2], out[3], out[4]
        infos["action_clipped"], infos["boundary_contact"] = out[5], out[6]
        if self.shield is not None:
            report = infos["shield"]
            report["proposal_clipped"] = self._proposal_clipped.copy()
            report["intervened"], report["correction"] = out[7], out[8]
            report["fallback"], report["saturated"] = self._fallback.copy(), self._saturated.copy()
            report["repaired"] = self._repaired.copy()
            report["n_neighbors"], report["max_violation"] = self._n_neighbors.copy(), self._max_violation.copy()
            report["dropped_pairs"] = self._dropped.copy()
            report["model_consistent"] = np.ones((B, n), dtype=bool)  # "proposed" mode
            report["guarantee_holds"] = out[9]
        if resetting.any():
            self._fill_reset_infos(infos, resetting)
        infos["autoreset"] = resetting
        self._needs_reset = truncated.copy()
        truncations = np.repeat(truncated[:, None], n, axis=1)
        terminations = np.zeros((B, n), dtype=bool)
        return obs, rewards, terminations, truncations, infos

    def _shield_first_pass(self, active: np.ndarray, commands: np.ndarray) -> None:
        calm, area_n, area_b, poly_n, apothem, tau, dt, margin, buffer, search, nd, mn, joint, rho, plan_radii, delta = \
            self._shield_consts
        world = self._world
        positions = self._x_hat if self._position_error else self._positions  # what the agents know
        self._repaired[:] = False
        bk.shield_first_pass(
            active, commands, self._action_scales, self._normalized, positions, self._wind_estimates,
            self._uncertainty, world.radii,
            world.max_speeds, world.max_thrusts, calm, area_n, area_b, poly_n, apothem, tau, dt, margin, buffer,
            search, nd, mn, joint, rho, plan_radii, delta, self._u_prop, self._proposal_clipped, self._v_prop, self._v_pref, self._first,
            self._fallback, self._saturated, self._max_violation, self._n_neighbors, self._dropped, self._n_dropped,
            self._repaired, self._needs_repair,
        )
        # The joint repair is compiled into the first pass; a world whose cluster was too large
        # or uncertain for the compiled solver is repaired here (Clarabel for that cluster).
        for b in np.flatnonzero(self._needs_repair & active):
            first = SafeVelocities(self._first[b], self._fallback[b], self._saturated[b].copy(),
                                   self._max_violation[b], self._n_neighbors[b], _NO_PAIRS, self._repaired[b])
            # The call safe_velocities and OrcaShield make, with this world's rows.
            result = _repaired_jointly(
                first, positions[b], world.radii, self._v_pref[b], world.max_speeds, tau, dt,
                None if calm else self._uncertainty[b], world.area, self._wind_estimates[b], world.max_thrusts,
                buffer, margin, rho, delta,
            )
            self._first[b] = result.velocities
            self._fallback[b] = result.fallback
            self._repaired[b] = result.repaired

    def _observe(self, mask: np.ndarray, out: np.ndarray) -> None:
        swarm_ids, k, offsets, low, high = self._obs_args
        if self._position_error:  # the agents see their estimates and the cells of the estimates
            positions, centroids, masses = self._x_hat, self._estimate_centroids, self._estimate_masses
        else:
            positions, centroids, masses = self._positions, self._cell_centroids, self._cell_masses
        bk.observe(mask, positions, self._velocities, swarm_ids, self._wind_estimates, centroids, masses, k, offsets,
                   low, high, out)

    def _new_infos(self) -> dict:
        infos = {
            "position": self._positions.copy(),
            "velocity": self._velocities.copy(),
            "coverage_cost": self._coverage_costs[:, self._world.swarm_ids],
        }
        if self._position_error:
            infos["position_estimate"] = self._x_hat.copy()
        if self.shield is not None:
            infos["shield"] = {}
        return infos

    def _fill_reset_infos(self, infos: dict, mask: np.ndarray) -> None:
        """The single env's reset infos (and the shield's do-nothing report) for worlds in ``mask``."""
        B, n = self.num_envs, self.n_agents
        defaults = {"collision": False, "collision_onsets": 0, "action_clipped": False, "boundary_contact": False}
        for key, value in defaults.items():
            if key not in infos:
                infos[key] = np.full((B, n), value)
            infos[key][mask] = value
        if "min_separation" not in infos:
            infos["min_separation"] = np.zeros((B, n))
        infos["min_separation"][mask] = self._start_clearance[mask]
        if self.shield is not None:
            report = infos["shield"]
            for key, value in SHIELD_REPORT_AT_RESET.items():
                if key not in report:
                    report[key] = np.full((B, n), value)
                report[key][mask] = value

    def close(self) -> None:
        """Nothing to release (no renderer, no processes)."""
