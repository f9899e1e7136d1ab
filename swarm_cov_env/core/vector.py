"""Batched worlds: B independent multi-swarm coverage worlds stepped together (thesis chapters 2-4).

:class:`VectorMultiSwarmEnv` holds the state of B worlds of one configuration as (B, ...)
arrays and steps them all in one compiled call (:mod:`swarm_cov_env.kernels.step`), under
the ORCA shield or bare. World b is exactly the episode that one
``msc.parallel_env(config=...)`` (under ``OrcaShield(env, shield)`` when shielded) plays when
reset with seed ``s + b`` and given the same actions: observations, rewards, positions and
infos agree bit for bit, across auto-resets. ``docs/vector.md`` has the layout, the
auto-reset rule and measured rates.

::

    from swarm_cov_env.core.vector import VectorMultiSwarmEnv

    venv = VectorMultiSwarmEnv("thesis_wind", num_envs=256)
    obs, infos = venv.reset(seed=0)                   # obs (256, 8, d) float32
    obs, rewards, terminations, truncations, infos = venv.step(actions)   # actions (256, 8, 2)

:func:`swarm_cov_env.integrations.vector_sb3.make_vector_vec_env` is a stable-baselines3 ``VecEnv`` of
B * n agents over it, as :func:`swarm_cov_env.integrations.sb3.make_vec_env` is over single envs.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode

from swarm_cov_env import scenarios
from swarm_cov_env.config import EnvConfig, ShieldConfig
from swarm_cov_env.core.batch import BARE_STEP, RESET, SHIELDED_STEP, WorldBatch
from swarm_cov_env.core.setup import WorldSetup
from swarm_cov_env.core.starts import sample_starts
from swarm_cov_env.factory import resolve_shield
from swarm_cov_env.kernels.step import SHIELD_COUNTERS
from swarm_cov_env.families import ScenarioFamily, resolve_family
from swarm_cov_env.shield import SHIELD_REPORT_AT_RESET, ShieldPlan, ShieldPlans

__all__ = ["VectorMultiSwarmEnv", "AGENT_INFO_KEYS", "SHIELD_INFO_KEYS"]

#: The per-agent info arrays of every step, (B, n) unless noted, as ``infos[a][key]`` of the
#: single env.
AGENT_INFO_KEYS = (
    "position", "velocity", "collision", "collision_onsets", "min_separation", "coverage_cost", "action_clipped",
    "boundary_contact", "cost",
)
#: The shield report's arrays, ``infos["shield"][key]`` (B, n), as ``infos[a]["shield"][key]``.
SHIELD_INFO_KEYS = tuple(SHIELD_REPORT_AT_RESET)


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
        family: a :class:`~swarm_cov_env.families.ScenarioFamily` (or ``scenario`` a family's
            name) instead of one config: world b draws its own world at each of its resets, as
            the single family env does (``reset(seed=s)`` gives world b ``family.draw(s + b)``;
            an auto-reset draws its seed from the world's generator). :attr:`world_configs`
            are the worlds' current configs.
        max_cycles: overrides the config's or the family's.

    Spaces: :attr:`single_observation_space` is one agent's observation Box (d,) and
    :attr:`observation_space` the batch's (B, n, d); :attr:`single_action_space` one world's
    (n, 2) and :attr:`action_space` the batch's (B, n, 2), each agent's row bounded by its
    actuator limit u_max. Agent i of every world is ``possible_agents[i]``.

    :meth:`reset` returns ``(obs, infos)``; :meth:`step` takes actions (B, n, 2) and returns
    ``(obs (B, n, d) float32, rewards (B, n) float64, terminations (B, n) bool,
    truncations (B, n) bool, infos)``. ``infos`` is a dict of arrays:

    - per agent, (B, n) unless noted, the single env's ``infos[a]`` entries:
      ``position`` (B, n, 2), ``velocity`` (B, n, 2), ``collision``, ``collision_onsets``,
      ``min_separation``, ``coverage_cost``, ``action_clipped``, ``boundary_contact``, the safety
      ``cost`` (:class:`~swarm_cov_env.config.CostConfig`) and, with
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
    :data:`~swarm_cov_env.shield.SHIELD_REPORT_AT_RESET`) and ``autoreset`` True.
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
        family: ScenarioFamily | None = None,
        max_cycles: int | None = None,
    ):
        family = resolve_family(scenario, config, family)
        if family is not None and max_cycles is not None:
            family = dataclasses.replace(family, max_cycles=max_cycles)
        config = family.draw(0) if family is not None else _resolve_config(scenario, config)
        if max_cycles is not None and family is None:
            config = dataclasses.replace(config, max_cycles=max_cycles)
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
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        self.config = config
        self.shield = shield
        self.correction_penalty = lam
        self.num_envs = B = int(num_envs)
        self.family = family
        self.setup = setup = WorldSetup(config, None if family is None else family.observation_scale())
        self.batch = WorldBatch(setup, B)
        self.plan = None
        #: Each world's shield plan (a family's worlds differ; else all the one plan). Each
        #: world's setup is the batch's (``batch.setup_of(b)``).
        self._plans = None
        if shield is not None:
            self.plan = ShieldPlan(setup, shield)
            self._plans = [self.plan] * B
            if self.plan.time_horizon < setup.dt:
                warnings.warn(f"time_horizon {self.plan.time_horizon} < dt {setup.dt}: the collision guarantee "
                              "needs tau >= dt", stacklevel=2)
        self.possible_agents = list(setup.agent_names)
        self.n_agents = n = setup.n_agents
        self.max_cycles = config.max_cycles
        self._build_spaces()
        self._counters = np.zeros((B, len(SHIELD_COUNTERS)), dtype=np.int64)
        self._rngs = [seeding.np_random(None if seed is None else int(seed) + b)[0] for b in range(B)]
        self._start_clearance = np.zeros((B, n))
        self._started = False
        self._needs_reset = np.zeros(B, dtype=bool)
        self._actions = np.zeros((B, n, 2))

    # ------------------------------------------------------------------ construction

    def _build_spaces(self) -> None:
        setup, B, n = self.setup, self.num_envs, self.n_agents
        self.single_observation_space = spaces.Box(setup.observation_low, setup.observation_high, dtype=np.float32)
        self.observation_layout = setup.observation_layout
        high = np.repeat(setup.action_limits.astype(np.float32)[:, None], 2, axis=1)
        self.single_action_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(np.broadcast_to(-high, (B, n, 2)), np.broadcast_to(high, (B, n, 2)),
                                       dtype=np.float32)
        obs = self.single_observation_space
        d = obs.shape[0]
        self.observation_space = spaces.Box(np.broadcast_to(obs.low, (B, n, d)), np.broadcast_to(obs.high, (B, n, d)),
                                            dtype=np.float32)

    @property
    def world_configs(self) -> list[EnvConfig]:
        """Each world's current :class:`~swarm_cov_env.config.EnvConfig` (all :attr:`config`
        without a family)."""
        return [self.batch.setup_of(b).config for b in range(self.num_envs)]

    # ------------------------------------------------------------------ state, read-only

    def _state(self, name: str) -> np.ndarray:
        view = self.batch.field(name)
        view.flags.writeable = False
        return view

    @property
    def positions(self) -> np.ndarray:
        """(B, n, 2) agent positions (read-only view)."""
        return self._state("positions")

    @property
    def velocities(self) -> np.ndarray:
        """(B, n, 2) ground velocities realised over the last step (read-only view)."""
        return self._state("velocities")

    @property
    def commands(self) -> np.ndarray:
        """(B, n, 2) control inputs u applied in the last step, after the actuator clip (read-only view)."""
        return self._state("commands")

    @property
    def cell_centroids(self) -> np.ndarray:
        """(B, n, 2) centroids CM_V (2.6) of each agent's own-swarm cell (read-only view)."""
        return self._state("cell_centroids")

    @property
    def cell_masses(self) -> np.ndarray:
        """(B, n) masses M_V (2.5) of each agent's own-swarm cell (read-only view)."""
        return self._state("cell_masses")

    @property
    def wind_estimates(self) -> np.ndarray:
        """(B, n, 2) this step's wind estimates v_hat (read-only view)."""
        return self._state("wind_estimates")

    @property
    def coverage_costs(self) -> np.ndarray:
        """(B, N) coverage cost H_j (2.3) of each swarm (read-only view)."""
        return self._state("coverage_costs")

    @property
    def num_steps(self) -> np.ndarray:
        """(B,) steps of each world's current episode (a copy)."""
        return self.batch.state_i[:, 0].copy()

    @property
    def metrics(self) -> dict:
        """Episode counters of ``SwarmWorld.metrics``, one (B,) array per key (copies)."""
        counts = self.batch.state_i
        return {
            "steps": counts[:, 0].copy(), "collisions": counts[:, 1].copy(), "contact_steps": counts[:, 2].copy(),
            "min_separation": self.batch.field("min_separation").copy(), "boundary_contacts": counts[:, 3].copy(),
            "clipped_actions": counts[:, 4].copy(),
        }

    @property
    def shield_metrics(self) -> dict:
        """``OrcaShield.shield_metrics``, one (B,) array per key (copies); {} without a shield."""
        if self.shield is None:
            return {}
        return {k: self._counters[:, i].copy() for i, k in enumerate(SHIELD_COUNTERS)}

    @property
    def np_random(self) -> list[np.random.Generator]:
        """The worlds' generators, in the state the single envs' ``np_random`` would have now
        (the compiled step draws from them directly)."""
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
        options = dict(options or {})
        positions = options.pop("positions", None)
        if options:
            raise ValueError(f"reset: unknown options {sorted(options)}; known: 'positions' ((B, n, 2) array)")
        starts = self._start_options(positions)
        everyone = np.ones(B, dtype=bool)
        out = self._run(self._reset_stages(everyone, starts, seeds if seed is not None else None))
        self._started = True
        self._needs_reset[:] = False
        infos = self._new_infos()
        self._fill_reset_infos(infos, everyone)
        return out.observations, infos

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
            self._needs_reset[b] = False
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[worlds] = True
        world_seeds = None
        if seeds is not None:
            world_seeds = [None] * self.num_envs
            for k, b in enumerate(worlds):
                world_seeds[b] = seeds[k]
        out = self._run(self._reset_stages(mask, [None] * self.num_envs, world_seeds))
        return out.observations[worlds]

    def _reset_stages(self, mask: np.ndarray, starts: list, seeds=None) -> np.ndarray:
        """World b's start positions (drawn by ``SwarmWorld``'s sampler on its own generator, as
        the single env draws them) written into its state, for every b in ``mask``; the stages
        that reset them. With a family, world b first draws its new world (``seeds[b]``, or
        a seed from its generator)."""
        stages = np.zeros(self.num_envs, dtype=np.int64)
        if self.family is not None:
            self._draw_worlds(mask, seeds)
        positions = self.batch.field("positions")
        for b in np.flatnonzero(mask).tolist():
            setup = self.batch.setup_of(b)
            p = starts[b]
            if p is None:
                p = sample_starts(setup.config, setup.start_samplers, setup.radii, setup.swarm_ids, self._rngs[b])
            else:
                p = _check_positions(setup, p, f"reset option 'positions' of world {b}")
            positions[b] = p
            stages[b] = RESET
            self._counters[b] = 0
        return stages

    def _draw_worlds(self, mask: np.ndarray, seeds) -> None:
        """A family's new world for every b in ``mask`` (its setup and shield plan), as the single
        env's ``reset`` draws it."""
        scale = self.setup.scale
        setups = [self.batch.setup_of(b) for b in range(self.num_envs)]
        for b in np.flatnonzero(mask).tolist():
            seed = None if seeds is None else seeds[b]
            setups[b] = WorldSetup(self.family.draw(self.family.world_seed(seed, self._rngs[b])), scale)
            if self._plans is not None:
                self._plans[b] = ShieldPlan(setups[b], self.shield)
        self.batch.use_setups(setups)
        if self._plans is not None:
            self.plan = ShieldPlans(self._plans)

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
        actions = self._check_actions(actions)
        resetting = self._needs_reset.copy()
        stages = self._reset_stages(resetting, [None] * self.num_envs)
        stages[~resetting] = BARE_STEP if self.shield is None else SHIELDED_STEP
        out = self._run(stages, actions)
        truncated = self.batch.output(out, "truncated").astype(bool) & ~resetting
        infos = self._step_infos(out, resetting)
        rewards = self.batch.output(out, "rewards").copy()
        if self.correction_penalty:  # CorrectionPenalty's transform: lam ||u - u_prop||^2 per agent
            correction = self.batch.output(out, "correction")
            rewards -= self.correction_penalty * correction * correction
        rewards[resetting] = 0.0
        self._needs_reset = truncated.copy()
        truncations = np.repeat(truncated[:, None], self.n_agents, axis=1)
        terminations = np.zeros((self.num_envs, self.n_agents), dtype=bool)
        return out.observations, rewards, terminations, truncations, infos

    def _run(self, stages: np.ndarray, actions: np.ndarray | None = None):
        """The compiled step of ``stages`` for every world; reset worlds' clearances kept."""
        out = self.batch.run(stages, self._actions if actions is None else actions, self._rngs, shield=self.plan,
                             counters=self._counters)
        reset = (stages & RESET) != 0
        if reset.any():
            self._start_clearance[reset] = self.batch.output(out, "min_separation")[reset]
        return out

    def _step_infos(self, out, resetting: np.ndarray) -> dict:
        batch = self.batch
        infos = self._new_infos()
        for key in ("collision", "collision_onsets", "min_separation", "action_clipped", "boundary_contact", "cost"):
            infos[key] = batch.output(out, key).copy()
        if self.shield is not None:
            report = infos["shield"]
            for key in SHIELD_INFO_KEYS[:-1]:
                report[key] = batch.output(out, key).copy()
            holds = batch.output(out, "guarantee_holds").astype(bool)
            report["guarantee_holds"] = np.repeat(holds[:, None], self.n_agents, axis=1)
        if resetting.any():
            self._fill_reset_infos(infos, resetting)
        infos["autoreset"] = resetting
        return infos

    def _new_infos(self) -> dict:
        batch = self.batch
        infos = {
            "position": batch.field("positions").copy(),
            "velocity": batch.field("velocities").copy(),
            "coverage_cost": batch.field("coverage_costs")[:, self.setup.swarm_ids],
        }
        if self.setup.position_error is not None:
            infos["position_estimate"] = batch.field("position_estimates").copy()
        if self.shield is not None:
            infos["shield"] = {}
        return infos

    def _fill_reset_infos(self, infos: dict, mask: np.ndarray) -> None:
        """The single env's reset infos (and the shield's do-nothing report) for worlds in ``mask``."""
        B, n = self.num_envs, self.n_agents
        defaults = {"collision": False, "collision_onsets": 0, "action_clipped": False, "boundary_contact": False,
                    "cost": 0.0}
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


def _resolve_config(scenario, config) -> EnvConfig:
    if config is None:
        return scenarios.get("thesis" if scenario is None else scenario)
    if not isinstance(config, EnvConfig):
        raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
    if scenario is not None:
        raise ValueError(
            f"give a scenario name or a config, not both (got scenario={scenario!r} and a config); "
            "to change a scenario, dataclasses.replace(scenarios.get(name), ...) it"
        )
    return config


def _check_positions(setup: WorldSetup, positions, name: str) -> np.ndarray:
    """Start positions as a finite (n, 2) float64 array inside Q, or a ValueError naming the agent."""
    positions = np.array(positions, dtype=np.float64)
    n = setup.n_agents
    if positions.shape != (n, 2):
        raise ValueError(f"{name} must be a finite ({n}, 2) array, got shape {positions.shape}")
    if not np.all(np.isfinite(positions)):
        k = int(np.flatnonzero(~np.isfinite(positions).all(axis=1))[0])
        raise ValueError(f"{name} must be finite; {setup.agent_names[k]} has {positions[k].tolist()}")
    outside = setup.area_normals @ positions.T > setup.area_offsets[:, None] + 1e-12
    if outside.any():
        k = int(np.flatnonzero(outside.any(axis=0))[0])
        raise ValueError(f"{name}: {setup.agent_names[k]} lies outside the area")
    return positions
