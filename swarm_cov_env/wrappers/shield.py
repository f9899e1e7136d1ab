"""OrcaShield: the collision-avoidance safety shield as a wrapper (thesis Algorithms 1 and 2).

The shield takes ANY proposed actions (a learned policy's, random ones, an adversary's), turns
each into a preferred velocity ``v_pref = u_prop + v_hat``, projects it into the set of
velocities that cannot collide within the horizon even when the wind estimate is off by
anything inside its uncertainty ellipse (:func:`swarm_cov_env.orca.safe_velocities`), and
steps the env with ``u = v_new - v_hat`` (Algorithm 2, line 23). When the guarantee holds is
stated in ``docs/safety.md``; every step reports whether it did.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_cov_env import batch_kernels as bk
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.coverage import clip_to_disc, shielded_commands
from swarm_cov_env.multiswarm_coverage_v0 import MultiSwarmCoverageEnv
from swarm_cov_env.orca import RVO2_LIMITS, SafeVelocities, _repaired_jointly, _search_mode, safe_velocities
from swarm_cov_env.orca.lines import _apothem_factor, _polygon_normals
from swarm_cov_env.orca.validate import _area_normals
from swarm_cov_env.wrappers.rewards import apply_correction_penalty

__all__ = ["OrcaShield", "SHIELD_REPORT_AT_RESET", "known_apart", "report_dicts"]

#: safe_velocities' defaults, which the shield keeps (and the batched worlds with it): the sides
#: of the inscribed actuator polygon and the relative inflation of R.
_ACTUATOR_SIDES = 16
_RADIUS_MARGIN = 1e-8
_NO_ELLIPSES = np.zeros((0, 2, 2))  # a calm world's S: the kernels skip the support terms
#: The compiled paths' dropped pairs (the shield's and the batch's): none in exact mode
#: (read-only, shared by every step).
_NO_PAIRS = np.zeros((0, 2), dtype=np.int64)
_NO_PAIRS.flags.writeable = False
_FLOAT32 = np.dtype(np.float32)  # the observations' dtype: an instance is converted faster than the type

_UNSET = object()

#: The keys of ``infos[a]["shield"]``, in order, with the values they would have in a step in
#: which nothing happened: what ``OrcaShield.reset`` reports, so the info keys at reset are
#: those of every step.
SHIELD_REPORT_AT_RESET = {
    "proposal_clipped": False, "intervened": False, "correction": 0.0, "fallback": False,
    "saturated": False, "repaired": False, "n_neighbors": 0, "max_violation": 0.0, "dropped_pairs": 0,
    "model_consistent": True, "guarantee_holds": True,
}


def report_dicts(columns, holds: bool) -> list:
    """The per-agent ``infos[a]["shield"]`` dicts of :meth:`OrcaShield._reports`'s (columns,
    holds). One dict display per agent over the columns: the reports are most of the wrapper's
    own time at a thousand agents. The env's infos build the same displays inside their own
    (``MultiSwarmCoverageEnv._infos``); tests/test_wrappers.py compares the two."""
    return [
        {
            "proposal_clipped": pc, "intervened": iv, "correction": co, "fallback": fb, "saturated": sa,
            "repaired": rp, "n_neighbors": nn, "max_violation": mv, "dropped_pairs": dp,
            "model_consistent": mc, "guarantee_holds": holds,
        }  # the keys of SHIELD_REPORT_AT_RESET
        for pc, iv, co, fb, sa, rp, nn, mv, dp, mc in zip(*columns)
    ]


def _safe_velocities_of(velocities, flags, values, neighbors) -> SafeVelocities:
    """The :class:`~swarm_cov_env.orca.SafeVelocities` of the one-call step's outputs
    (:func:`~swarm_cov_env.batch_kernels.shielded_world_step`'s ``velocities``, ``flags``,
    ``values`` and ``n_neighbors``): views of its slabs."""
    return SafeVelocities(velocities, flags[1], flags[2], values[0], neighbors, _NO_PAIRS, flags[3])


def _report_columns(clipped, changed, correction, result) -> tuple:
    """The step columns of :meth:`OrcaShield._reports` as Python lists, one ``tolist`` call
    each: the proposal clipped, the velocity changed, the correction, and the
    :class:`~swarm_cov_env.orca.SafeVelocities` fields the report shows."""
    return (clipped.tolist(), changed.tolist(), correction.tolist(), result.fallback.tolist(),
            result.saturated.tolist(), result.repaired.tolist(), result.n_neighbors.tolist(),
            result.max_violation.tolist())


def known_apart(positions, radii) -> bool:
    """True when every pair is farther apart than ``radii_A + radii_B`` (strictly); with
    position estimates and ``radii = r + rho`` this is "known to be apart" (docs/safety.md,
    section 8). A k-d tree finds the pairs within twice the largest radius."""
    n = len(positions)
    if n < 2:
        return True
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions).query_pairs(2.0 * float(np.max(radii)), output_type="ndarray")
    if not len(pairs):
        return True
    d = positions[pairs[:, 1]] - positions[pairs[:, 0]]
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    return bool(np.all(dist > radii[pairs[:, 0]] + radii[pairs[:, 1]]))


class OrcaShield(BaseParallelWrapper):
    """Project proposed actions onto ORCA's permitted set, robust to wind-estimate errors.

    Args:
        env: a :mod:`~swarm_cov_env.multiswarm_coverage_v0` ParallelEnv, or a wrapper of one
            (a shield cannot wrap another shield).
        config: the :class:`~swarm_cov_env.config.ShieldConfig` (default ``ShieldConfig()``,
            where the defaults live; ``ShieldConfig.thesis()`` is the thesis's shield).
        time_horizon, others, neighbor_dist, max_neighbors, safety_buffer, joint_repair,
        energy_efficient:
            keyword overrides of the config's fields of the same names
            (``OrcaShield(env, safety_buffer=0.02)`` is
            ``OrcaShield(env, ShieldConfig(safety_buffer=0.02))``).
        correction_penalty: deprecated; use :class:`~swarm_cov_env.wrappers.CorrectionPenalty`
            over the shield.
        account_position_error: with ``EnvConfig.position_error`` the shield plans from the
            position estimates and accounts for their bounds (docs/safety.md, section 8).
            ``False`` is for comparisons only: the estimates are taken as exact (the shield
            of sections 1-7 fed with estimates), and ``guarantee_holds`` is False in every
            step of a world with a position error.

    A proposal is first clipped onto the actuator disc ``||u|| <= u_max`` (reported as
    ``proposal_clipped``), and a ground velocity ``u_prop + v_hat`` beyond v_max is scaled onto
    the speed disc; that preferred velocity builds the half-planes (2.26) of both agents of a
    pair. The safe commands then go to the wrapped env's ``step`` as an ordinary action dict.

    Spaces, agents and observations are the env's. ``infos[a]["shield"]`` holds, per step:
    ``proposal_clipped`` (the proposal lay outside the actuator disc and was scaled onto it),
    ``intervened`` (the applied command differs from the clipped proposal), ``correction``
    (``||u - u_prop||``), ``repaired`` (the agent's own LP was infeasible, or a neighbour's,
    and its cluster's velocities were chosen jointly: the guarantee still holds),
    ``fallback`` (no safe velocities exist for it: the minimum-violation velocity, no
    guarantee; with ``joint_repair`` off, simply "the LP was infeasible"), ``saturated`` (the
    area and actuator lines had no common point in the speed disc), ``n_neighbors`` (ORCA lines used), ``max_violation``, ``dropped_pairs`` (other agents
    this agent ignored because of the neighbour limits although they could meet within tau),
    ``model_consistent`` and ``guarantee_holds`` (every condition of docs/safety.md held this
    step for every agent). ``infos[a]["action_clipped"]`` stays the env's: whether the command
    the env received was clipped. :attr:`shield_metrics` counts all of it over the episode.
    """

    def __init__(
        self,
        env,
        config: ShieldConfig | None = None,
        *,
        time_horizon=_UNSET,
        others=_UNSET,
        neighbor_dist=_UNSET,
        max_neighbors=_UNSET,
        safety_buffer=_UNSET,
        joint_repair=_UNSET,
        energy_efficient=_UNSET,
        correction_penalty: float | None = None,
        account_position_error: bool = True,
    ):
        super().__init__(env)
        base = getattr(env, "unwrapped", None)  # an object that is no env at all has none
        world = getattr(base, "world", None)
        if world is None or not hasattr(world, "wind_estimates"):
            got = type(env if base is None else base).__name__
            raise ValueError(f"OrcaShield wraps a multiswarm_coverage_v0 env, got {got}")
        if not isinstance(env, ParallelEnv):  # e.g. msc.env(): its step takes one agent's action
            raise ValueError(
                f"OrcaShield wraps a multiswarm_coverage_v0 env as a ParallelEnv, got {type(env).__name__}; "
                "shield msc.parallel_env(...) and convert the shielded env with "
                "pettingzoo.utils.conversions.parallel_to_aec if an AEC env is needed"
            )
        inner = env
        while inner is not base:
            if isinstance(inner, OrcaShield):
                raise ValueError("OrcaShield wraps an env that is already shielded; wrap the bare env once")
            inner = inner.env
        if isinstance(config, (int, float)) and not isinstance(config, bool) and time_horizon is _UNSET:
            warnings.warn(
                "OrcaShield(env, time_horizon) with a positional horizon is deprecated; the second "
                "argument is a ShieldConfig: pass OrcaShield(env, time_horizon=...)",
                DeprecationWarning, stacklevel=2,
            )
            config, time_horizon = None, float(config)
        if config is None:
            config = ShieldConfig()
        elif not isinstance(config, ShieldConfig):
            raise ValueError(
                f"OrcaShield's second argument is a ShieldConfig, got {config!r}; "
                "pass settings as keywords, e.g. OrcaShield(env, time_horizon=0.03)"
            )
        local = dict(time_horizon=time_horizon, others=others, neighbor_dist=neighbor_dist,
                     max_neighbors=max_neighbors, safety_buffer=safety_buffer, joint_repair=joint_repair,
                     energy_efficient=energy_efficient)
        overrides = {k: v for k, v in local.items() if v is not _UNSET}
        if overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self.time_horizon = config.horizon(world.dt)
        if not isinstance(account_position_error, (bool, np.bool_)):
            raise ValueError(f"account_position_error must be True or False, got {account_position_error!r}")
        # Position errors (beyond the thesis, docs/safety.md section 8): each agent's bound
        # rho, and delta = L rho, the bound of v_d(x_hat) - v_d(x) for an L-Lipschitz wind.
        self._position_aware = world.position_error is not None and bool(account_position_error)
        self._position_ignored = world.position_error is not None and not account_position_error
        self._position_bounds = self._extra_velocity_errors = None
        self._wind_shift_known = True
        self._known_apart = True
        if self._position_aware:
            rho = world.position_radii
            lipschitz = world.wind_lipschitz
            self._wind_shift_known = math.isfinite(lipschitz)
            if not self._wind_shift_known:
                warnings.warn(
                    "the wind is a callable without a declared Lipschitz constant: the shield cannot bound "
                    "v_d(x_hat) - v_d(x) and reports guarantee_holds False; declare "
                    "PositionErrorConfig(wind_lipschitz=...)",
                    stacklevel=2,
                )
                lipschitz = 0.0
            self._position_bounds = rho
            self._extra_velocity_errors = np.ascontiguousarray(lipschitz * rho)
        self.safety_buffer = config.buffer(
            world.max_speeds, world.dt, world.position_radii if self._position_aware else None
        )
        if self.time_horizon < world.dt:
            warnings.warn(
                f"time_horizon {self.time_horizon} < dt {world.dt}: the collision guarantee needs tau >= dt",
                stacklevel=2,
            )
        self._correction_penalty = 0.0
        if correction_penalty is not None:
            warnings.warn(
                "OrcaShield(correction_penalty=...) is deprecated; wrap the shield in "
                "swarm_cov_env.wrappers.CorrectionPenalty(shield, penalty) instead",
                DeprecationWarning, stacklevel=2,
            )
            lam = float(correction_penalty)
            if not math.isfinite(lam) or lam < 0:
                raise ValueError(f"correction_penalty must be finite and >= 0, got {correction_penalty!r}")
            self._correction_penalty = lam
        self.metadata = env.metadata
        self._base = base
        self._world = world
        # Directly around the env, whose step() is validation + step_commands(), the shield
        # hands it the stacked actions (the same float64 rows the dict would be stacked into);
        # with any wrapper in between, that wrapper sees the action dict.
        self._hands_rows = env is base and type(base).step is MultiSwarmCoverageEnv.step
        self._last_observations = None
        self._model = None
        if config.others == "model":
            from swarm_cov_env.policies import LloydPolicy

            self._model = LloydPolicy(base, energy_efficient=config.energy_efficient)
        self.last_result = None
        self.shield_metrics = self._zero_metrics()
        self._compiled = self._compiled_first_pass_constants()
        self._prepare_fused_step()

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        # The world probes the unpickling machine's BLAS again (SwarmWorld.__setstate__); the
        # fused step's packed constants hold that probe, so they follow it.
        self._prepare_fused_step()

    def _prepare_fused_step(self) -> None:
        """Set up the whole step in one compiled call (the shield, the world, the observations:
        :meth:`_fused_step`): ``_fused``, its packed constants, or None where the shield does
        not wrap the bare env directly or its world does not step in one compiled call itself;
        the observation rows' shape and the work arrays (u_prop, v_prop, v_pref and u as
        (4, n, 2), the dropped-pair counts). The world's fixed data (radii, speeds, thrusts,
        the area, the coverage and energy weights) are packed as they are now; the env's
        ``reward_scale`` and ``reward_collision_penalty``, which a user may set, are checked
        every step (:meth:`_fused_step` packs them again when they change)."""
        world, base = self._world, self._base
        self._fused = None
        reward = base.config.reward
        if (self._compiled is None or not self._hands_rows or world._compiled is None
                or reward.kind not in bk.REWARD_KINDS):
            return
        scales, normalized, calm, area_n, area_b, poly_n, apothem, tau, _, margin, buffer, search, nd, mn, \
            joint, _, _, _ = self._compiled
        physics, wind, draws = world._compiled
        n = world.n_agents
        self._rows_shape = (n, base._obs_low.shape[0])
        self._out_shapes = ((5, n), (3, n))  # the kernel's flags and values
        self._bits = (None, 0, 0)  # the env generator's bit generator and its addresses (_fused_step)
        self._scratch = (np.empty((4, n, 2)), np.empty(n, dtype=np.int64))
        self._fused_reward = (base.reward_scale, base.reward_collision_penalty)  # packed below: _fused_step checks them
        self._fused = bk.pack_shielded_step(
            scales, normalized, world.max_speeds, area_n, area_b, poly_n, apothem, tau, margin, buffer, search, nd,
            mn, joint, physics, wind, draws, base._n_neighbors, base._obs_offsets,
            (bk.REWARD_KINDS[reward.kind], base.reward_scale, base.reward_collision_penalty, world.coverage_weights,
             world.energy_weights),
        ) + (base._obs_low, base._obs_high)

    def _compiled_first_pass_constants(self):
        """The constant arguments of the compiled step (:func:`swarm_cov_env.batch_kernels.shield_step`,
        one world of the batched worlds' first pass, with the joint repair and the commands), or
        None where the step calls :func:`safe_velocities` instead: ``"model"``
        mode (each agent's own model of the others) and the RVO2-style neighbour limits (whose
        dropped pairs the compiled pass only counts). Both give the same velocities and
        reports, bit for bit (tests/test_wrappers.py compares them)."""
        cfg, world = self.config, self._world
        n = world.n_agents
        search, nd, mn = _search_mode(cfg.neighbor_dist, cfg.max_neighbors, "auto", n)
        if cfg.others != "proposed" or search == RVO2_LIMITS:
            return None
        area_n, area_b = _area_normals(world.area)
        if self._position_bounds is None:
            rho, plan_radii, delta = np.zeros(0), world.radii, np.zeros(0)
        else:
            rho, delta = self._position_bounds, self._extra_velocity_errors
            plan_radii = world.radii + rho
        scales = self._base.action_scales  # normalised actions: u = a * u_max
        return (
            np.ones(n) if scales is None else np.ascontiguousarray(scales, dtype=np.float64), scales is not None,
            bool(world.is_calm), area_n, area_b, _polygon_normals(_ACTUATOR_SIDES), _apothem_factor(_ACTUATOR_SIDES),
            float(self.time_horizon), float(world.dt), _RADIUS_MARGIN, float(self.safety_buffer), search, nd, mn,
            bool(cfg.repairs_jointly), rho, plan_radii, delta,
        )

    def _first_pass(self, actions):
        """Algorithm 2 up to the ORCA velocities through :func:`safe_velocities` (``"model"``
        mode and the neighbour limits; :meth:`_compiled_pass` otherwise), for the stacked
        ``actions``: (u_prop, proposal clipped, v_prop, v_pref, the others' modelled
        preferences (None in ``"proposed"`` mode), SafeVelocities)."""
        world, base = self._world, self._base
        u_prop, clipped = world.clip_commands(base.commands_from_actions(actions))  # assumption 7
        v_hat = world.wind_estimates
        v_prop = u_prop + v_hat  # the proposal's ground velocity, inverse of (4.12)
        # A ground velocity beyond the speed disc cannot be flown: scale it onto D(0, v_max)
        # first, as RVO2 builds its lines from velocities inside the disc. Lines through a point
        # outside the disc can exclude the whole disc and force a needless fallback.
        v_pref, _ = clip_to_disc(v_prop, world.max_speeds)
        others_pref = self._modelled_preferences(v_hat)
        return u_prop, clipped, v_prop, v_pref, others_pref, self._safe_velocities(v_pref, others_pref, v_hat)

    def _compiled_pass(self, actions):
        """Algorithm 2 up to the commands for the env, for the stacked ``actions``, in one
        compiled call (:func:`swarm_cov_env.batch_kernels.shield_step`: the first pass, the
        joint repair, line 23). Returns (u_prop, proposal clipped, v_prop, v_pref,
        SafeVelocities, u, changed, correction, counts), counts = (changed, proposal clipped,
        fallback, saturated, repaired) agents."""
        world = self._world
        scales, normalized, calm, area_n, area_b, poly_n, apothem, tau, dt, margin, buffer, search, nd, mn, joint, \
            rho, plan_radii, delta = self._compiled
        n = world.n_agents
        if world.position_error is not None:
            self._known_apart = self._position_ignored or known_apart(
                world.position_estimates, world.radii + world.position_radii
            )
        u_prop, v_prop, v_pref, velocities, u_new = (np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)),
                                                     np.empty((n, 2)), np.empty((n, 2)))
        clipped, fallback, saturated, repaired, changed = (np.empty(n, dtype=bool), np.empty(n, dtype=bool),
                                                           np.empty(n, dtype=bool), np.empty(n, dtype=bool),
                                                           np.empty(n, dtype=bool))
        violation, correction, neighbors, dropped = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64), \
            np.empty(n, dtype=np.int64)
        positions = np.ascontiguousarray(world.position_estimates)
        deferred, _, *counts = bk.shield_step(
            actions, scales, normalized, positions, world.wind_estimates, _NO_ELLIPSES if calm else world.uncertainty,
            world.radii, world.max_speeds, world.max_thrusts, area_n, area_b, poly_n, apothem, tau, dt, margin, buffer,
            search, nd, mn, joint, rho, plan_radii, delta, u_prop, clipped, v_prop, v_pref, velocities, fallback,
            saturated, violation, neighbors, dropped, repaired, u_new, changed, correction,
        )
        result = SafeVelocities(velocities, fallback, saturated, violation, neighbors, _NO_PAIRS, repaired)
        if deferred:
            result, u_new, changed, correction = self._repair_deferred(result, positions, u_prop, v_prop, v_pref)
            counts = None
        return u_prop, clipped, v_prop, v_pref, result, u_new, changed, correction, counts

    def _repair_deferred(self, first, positions, u_prop, v_prop, v_pref):
        """A first pass whose cluster was too large or uncertain for the compiled solver,
        repaired in Python (Clarabel for that cluster) as ``safe_velocities`` repairs it, and
        Algorithm 2, line 23: (SafeVelocities, u, changed, correction)."""
        world = self._world
        _, _, calm, _, _, _, _, tau, dt, margin, buffer, _, _, _, _, rho, _, delta = self._compiled
        result = _repaired_jointly(
            first, positions, world.radii, v_pref, world.max_speeds, tau, dt, None if calm else world.uncertainty,
            world.area, world.wind_estimates, world.max_thrusts, buffer, margin, rho, delta,
        )
        return (result, *shielded_commands(u_prop, v_prop, result.velocities, world.wind_estimates))

    def _fused_step(self, action_dict, actions):
        """:meth:`step` over the bare env in one compiled call
        (:func:`swarm_cov_env.batch_kernels.shielded_world_step`): the shield, the env's
        commands from the ``actions`` it is handed (``action_dict`` stacked, their finiteness
        checked in the call), the world's step and the observations, with the same draws from
        the env's generator and the same arrays bit for bit as the shield calling
        ``step_commands``."""
        world, base = self._world, self._base
        if not base.agents:
            base.actions_to_array(action_dict)  # a bad action is named first, as in the other paths
            raise RuntimeError(base._not_running())
        if (base.reward_scale, base.reward_collision_penalty) != self._fused_reward:  # set by hand since packed
            self._prepare_fused_step()
        calm = self._compiled[2]
        work, dropped = self._scratch  # never handed out
        n, n2, empty, b, i = world._shapes
        previous_costs = world.coverage_costs
        rng = base.np_random
        bits = rng.bit_generator  # the kernel draws the wind error's uniforms from it
        if bits is not self._bits[0]:  # a new generator (a seeded reset): its addresses once
            self._bits = (bits, *bk.bit_generator_addresses(bits))
        out = world._step_outputs()
        flag_shape, value_shape = self._out_shapes
        velocities, flags, values, neighbors = empty(n2), empty(flag_shape, b), empty(value_shape), empty(n, i)
        rows = empty(self._rows_shape, _FLOAT32)
        done = bk.shielded_world_step(
            actions, world.wind_estimates, _NO_ELLIPSES if calm else world.uncertainty, world.positions,
            world.true_wind, world.in_contact, world.bias_directions, previous_costs, self._bits[1], self._bits[2],
            *self._fused, velocities, flags, values, neighbors, work, dropped, out, rows,
        )
        if done[0] == bk.STEP_NOT_FINITE:
            base.actions_to_array(action_dict)  # raises, naming the action
            raise ValueError(f"actions must be finite, got {actions.tolist()}")  # not reached: the line above raises
        if done[0]:  # deferred: Clarabel repairs the cluster, then the world steps (and draws)
            result, u, changed, correction = self._repair_deferred(
                _safe_velocities_of(velocities, flags, values, neighbors), world.positions, work[0], work[1], work[2])
            self.last_result = result
            commands = base.commands_from_actions(base.actions_from_commands(u))
            step_result = world._advance_compiled(commands, world._step_uniforms(rng), out)
            reports = self._reports(_report_columns(flags[0], changed, correction, result), result.dropped_pairs,
                                    None, None, None)
            step = base._step_returns(step_result, previous_costs, None, reports)
        else:
            world._adopt_state(out, done[7:])
            # The report's columns and the rewards as Python lists, one tolist call per slab.
            proposal_clipped, fallback, saturated, repaired, intervened = flags.tolist()
            max_violation, correction, rewards = values.tolist()
            reports = self._reports(
                (proposal_clipped, intervened, correction, fallback, saturated, repaired, neighbors.tolist(),
                 max_violation), _NO_PAIRS, done[2:7], None, None,
            )
            step = base._step_returns(None, previous_costs, rows, reports, rewards, world._step_columns(out))
            self._last_result = (velocities, flags, values, neighbors)  # made a SafeVelocities when read
        self._last_observations = step[0]
        if self._correction_penalty:
            apply_correction_penalty(step[1], step[4], self._correction_penalty)
        return step

    @property
    def last_result(self):
        """The last step's :class:`~swarm_cov_env.orca.SafeVelocities` (None before the first
        step and after a reset)."""
        result = self._last_result
        if type(result) is tuple:  # the one-call step's outputs: built on the first read (0.9 us a step)
            result = self._last_result = _safe_velocities_of(*result)
        return result

    @last_result.setter
    def last_result(self, result) -> None:
        self._last_result = result

    @staticmethod
    def _zero_metrics() -> dict:
        return {
            "steps": 0, "interventions": 0, "clipped_proposals": 0, "fallback_steps": 0, "saturated_steps": 0,
            "repaired_steps": 0, "dropped_pairs": 0, "guarantee_violated_steps": 0,
        }

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        self._last_observations = observations
        self.shield_metrics = self._zero_metrics()
        self.last_result = None
        for info in infos.values():  # the same info keys at reset as at every step
            info["shield"] = dict(SHIELD_REPORT_AT_RESET)
        return observations, infos

    def render(self, *args, **kwargs):
        return self.env.render()

    def step(self, actions):
        world, base = self._world, self._base
        agents = base.possible_agents
        if self._fused is not None and len(actions) == len(agents) and type(base.np_random) is np.random.Generator:
            # the kernel checks the actions' finiteness first and draws from the generator's bit generator
            return self._fused_step(actions, base.actions_to_array(actions, check_finite=False))
        stacked = base.actions_to_array(actions)
        if self._compiled is not None:
            u_prop, clipped, v_prop, v_pref, result, u_new, changed, correction, counts = self._compiled_pass(stacked)
            others_pref = None
        else:
            u_prop, clipped, v_prop, v_pref, others_pref, result = self._first_pass(stacked)
            u_new, changed, correction = shielded_commands(u_prop, v_prop, result.velocities, world.wind_estimates)  # Algorithm 2, line 23
            counts = None
        self.last_result = result
        applied = base.actions_from_commands(u_new)
        if len(actions) != len(agents):
            step = self.env.step({a: applied[i] for i, a in enumerate(agents) if a in actions})
        elif self._hands_rows:
            step = base.step_commands(applied)
        else:
            step = self.env.step(dict(zip(agents, applied)))
        observations, rewards, terminations, truncations, infos = step
        self._last_observations = observations
        reports = report_dicts(*self._reports(_report_columns(clipped, changed, correction, result),
                                              result.dropped_pairs, counts, others_pref, v_pref))
        if self._hands_rows:  # the env's own infos: every agent, in possible_agents order
            for info, report in zip(infos.values(), reports):
                info["shield"] = report
        else:
            for a, report in zip(agents, reports):
                info = infos.get(a)
                if info is not None:
                    info["shield"] = report
        apply_correction_penalty(rewards, infos, self._correction_penalty)
        return observations, rewards, terminations, truncations, infos

    def _reports(self, step_columns, pairs, counts, others_pref, v_pref) -> tuple:
        """The step's ``infos[a]["shield"]`` reports as (columns, holds), with
        :attr:`shield_metrics` counted: ``columns`` the values of every key of
        :data:`SHIELD_REPORT_AT_RESET` but the last as Python lists in ``possible_agents`` order,
        ``holds`` the step's ``guarantee_holds`` (:func:`report_dicts` makes the dicts;
        ``MultiSwarmCoverageEnv._infos`` makes them inside the infos' own).

        ``step_columns``: the first eight columns, (proposal_clipped, intervened, correction,
        fallback, saturated, repaired, n_neighbors, max_violation), as :func:`_report_columns`
        makes them; ``pairs`` the step's dropped pairs; ``counts`` (changed, proposal clipped,
        fallback, saturated, repaired agents) or None to count them here."""
        world = self._world
        n = world.n_agents
        proposal_clipped, intervened, correction, fallback, saturated, repaired, n_neighbors, max_violation = step_columns
        # Row (i, j) of the dropped pairs: agent i ignored j.
        # Per agent: the pairs it ignored, and whether the others' modelled preferences were its own.
        dropped = np.bincount(pairs[:, 0], minlength=n).tolist() if len(pairs) else [0] * n
        consistent = [True] * n if others_pref is None else np.all(others_pref == v_pref, axis=1).tolist()
        if counts is None:
            counts = (sum(intervened), sum(proposal_clipped), sum(fallback), sum(saturated), sum(repaired))
        holds = (
            self.time_horizon >= world.dt
            and not counts[2]  # fallback
            and not counts[3]  # saturated
            and not len(pairs)
            and all(consistent)
        )
        if world.position_error is not None:  # docs/safety.md, section 8: conditions 8 and 9
            holds = holds and self._position_aware and self._wind_shift_known and self._known_apart
        self._count(counts, len(pairs), holds)
        columns = (proposal_clipped, intervened, correction, fallback, saturated, repaired, n_neighbors, max_violation,
                   dropped, consistent)
        return columns, holds

    def _modelled_preferences(self, v_hat):
        """``"model"`` mode: what each agent assumes the others prefer (their swarm's controller
        on their last observations); None in ``"proposed"`` mode."""
        if self._model is None:
            return None
        agents = self._base.possible_agents
        obs = np.stack([self._last_observations[a] for a in agents])
        commands = self._model.commands(agents, obs).astype(np.float64)
        return clip_to_disc(commands + v_hat, self._world.max_speeds)[0]

    def _safe_velocities(self, v_pref, others_pref, v_hat):
        world, cfg = self._world, self.config
        if world.position_error is not None:
            # The shield knows only the estimates; a pair is known to be apart when its
            # estimated distance exceeds r_A + r_B + rho_A + rho_B (condition 9).
            self._known_apart = self._position_ignored or known_apart(
                world.position_estimates, world.radii + world.position_radii
            )
        return safe_velocities(
            world.position_estimates,  # the true positions themselves without position error
            world.radii,
            v_pref,
            world.max_speeds,
            time_horizon=self.time_horizon,
            time_step=world.dt,
            # Calm world: every ellipse is the point 0, so the kernel can skip the support terms.
            uncertainty=None if world.is_calm else world.uncertainty,
            area=world.area,
            neighbor_dist=cfg.neighbor_dist,
            max_neighbors=cfg.max_neighbors,
            others_pref_velocities=others_pref,
            actuator_centers=v_hat,
            max_thrusts=world.max_thrusts,
            validate=False,  # every input comes from the world, which validated it
            safety_buffer=self.safety_buffer,
            joint_repair=cfg.repairs_jointly,
            position_bounds=self._position_bounds,
            extra_velocity_errors=self._extra_velocity_errors,
        )

    def _count(self, counts, n_dropped_pairs: int, holds: bool) -> None:
        """Add one step to :attr:`shield_metrics`; ``counts``: the step's (changed, proposal
        clipped, fallback, saturated, repaired) agents."""
        m = self.shield_metrics
        m["steps"] += 1
        m["interventions"] += counts[0]
        m["clipped_proposals"] += counts[1]
        m["fallback_steps"] += counts[2]
        m["saturated_steps"] += counts[3]
        m["repaired_steps"] += counts[4]
        m["dropped_pairs"] += n_dropped_pairs
        m["guarantee_violated_steps"] += int(not holds)
