"""OrcaShield: the collision-avoidance safety shield as a wrapper (thesis Algorithms 1 and 2).

The shield takes ANY proposed actions (a learned policy's, random ones, an adversary's), turns
each into a preferred velocity ``v_pref = u_prop + v_hat``, projects it into the set of
velocities that cannot collide within the horizon even when the wind estimate is off by
anything inside its uncertainty ellipse, and steps the env with ``u = v_new - v_hat``
(Algorithm 2, line 23). Its part of the step is the shield's stages of the world's one compiled
step (:mod:`swarm_cov_env.kernels.step`); directly over the bare env the shield and the world
step in one call. When the guarantee holds is stated in ``docs/safety.md``; every step reports
whether it did.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.core.batch import SHIELD_ONLY, SHIELDED_STEP
from swarm_cov_env.core.env import MultiSwarmCoverageEnv
from swarm_cov_env.kernels.coverage import clip_to_disc
from swarm_cov_env.kernels import step as kernel
from swarm_cov_env.orca import SafeVelocities

from .plan import ShieldPlan

__all__ = ["OrcaShield", "SHIELD_REPORT_AT_RESET", "known_apart", "report_dicts", "apply_correction_penalty"]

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
    """The per-agent ``infos[a]["shield"]`` dicts from the report's columns (the values of every
    key of :data:`SHIELD_REPORT_AT_RESET` but the last, as lists in ``possible_agents`` order)
    and the step's ``guarantee_holds``: one dict display per agent."""
    return [
        {
            "proposal_clipped": pc, "intervened": iv, "correction": co, "fallback": fb, "saturated": sa,
            "repaired": rp, "n_neighbors": nn, "max_violation": mv, "dropped_pairs": dp,
            "model_consistent": mc, "guarantee_holds": holds,
        }  # the keys of SHIELD_REPORT_AT_RESET
        for pc, iv, co, fb, sa, rp, nn, mv, dp, mc in zip(*columns)
    ]


def known_apart(positions, radii) -> bool:
    """True when every pair is farther apart than ``radii_A + radii_B`` (strictly); with
    position estimates and ``radii = r + rho`` this is "known to be apart" (docs/safety.md,
    section 8), the condition the shield's step checks."""
    return bool(kernel.known_apart(np.ascontiguousarray(positions, dtype=np.float64),
                                   np.ascontiguousarray(radii, dtype=np.float64)))


def apply_correction_penalty(rewards: dict, infos: dict, penalty: float) -> None:
    """``rewards[a] -= penalty * correction_a^2`` in place, for every agent with a shield report
    (:class:`~swarm_cov_env.wrappers.CorrectionPenalty`'s transform)."""
    if not penalty:
        return
    for a, info in infos.items():
        if a in rewards and "shield" in info:
            correction = info["shield"]["correction"]
            rewards[a] = rewards[a] - penalty * correction * correction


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
    pair. The safe commands then go to the wrapped env's ``step`` as an ordinary action dict
    (directly over the bare env: into the same compiled call as the world's step).

    Spaces, agents and observations are the env's. ``infos[a]["shield"]`` holds, per step:
    ``proposal_clipped`` (the proposal lay outside the actuator disc and was scaled onto it),
    ``intervened`` (the applied command differs from the clipped proposal), ``correction``
    (``||u - u_prop||``), ``repaired`` (the agent's own LP was infeasible, or a neighbour's,
    and its cluster's velocities were chosen jointly: the guarantee still holds),
    ``fallback`` (no safe velocities exist for it: the minimum-violation velocity, no
    guarantee; with ``joint_repair`` off, simply "the LP was infeasible"), ``saturated`` (the
    area and actuator lines had no common point in the speed disc), ``n_neighbors`` (ORCA
    lines used), ``max_violation``, ``dropped_pairs`` (other agents this agent ignored because
    of the neighbour limits although they could meet within tau), ``model_consistent`` and
    ``guarantee_holds`` (every condition of docs/safety.md held this step for every agent).
    ``infos[a]["action_clipped"]`` stays the env's: whether the command the env received was
    clipped. :attr:`shield_metrics` counts all of it over the episode.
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
        base = self._check_wrapped(env)
        config = _resolve_config(config, time_horizon, dict(
            time_horizon=time_horizon, others=others, neighbor_dist=neighbor_dist, max_neighbors=max_neighbors,
            safety_buffer=safety_buffer, joint_repair=joint_repair, energy_efficient=energy_efficient))
        if not isinstance(account_position_error, (bool, np.bool_)):
            raise ValueError(f"account_position_error must be True or False, got {account_position_error!r}")
        world = base.world
        self.config = config
        self.account_position_error = bool(account_position_error)
        self._plan_for(world)
        if self.time_horizon < world.dt:
            warnings.warn(
                f"time_horizon {self.time_horizon} < dt {world.dt}: the collision guarantee needs tau >= dt",
                stacklevel=2,
            )
        self._correction_penalty = _deprecated_penalty(correction_penalty)
        self.metadata = env.metadata
        self._base = base
        self._world = world
        # Directly around the env, whose step() is validation + step_commands(), the shield and
        # the world step in one compiled call; with any wrapper in between, that wrapper sees
        # the action dict.
        self._direct = env is base and type(base).step is MultiSwarmCoverageEnv.step
        self._last_observations = None
        self._intervention_cost = base.config.cost.kind == "intervention"
        self._model = None
        if config.others == "model":
            from swarm_cov_env.core.policies import LloydPolicy

            self._model = LloydPolicy(base, energy_efficient=config.energy_efficient)
        self._counters = np.zeros((1, len(kernel.SHIELD_COUNTERS)), dtype=np.int64)
        self._last = None
        # Where the report's columns sit in a step's output slabs (row 0).
        batch = world.batch
        self._flag_columns = [batch.output_slice(name)[1] for name in (
            "proposal_clipped", "intervened", "fallback", "saturated", "repaired", "model_consistent")]
        self._float_columns = [batch.output_slice(name)[1] for name in ("correction", "max_violation")]
        self._count_columns = [batch.output_slice(name)[1] for name in ("n_neighbors", "dropped_pairs")]
        self._holds_column = batch.output_slice("guarantee_holds")[1]

    def _plan_for(self, world) -> None:
        """The shield's plan for the world's setup (again at a reset that drew a new world)."""
        self.plan = ShieldPlan(world.setup, self.config, account_position_error=self.account_position_error)
        self.time_horizon, self.safety_buffer = self.plan.time_horizon, self.plan.safety_buffer

    @staticmethod
    def _check_wrapped(env):
        base = getattr(env, "unwrapped", None)  # an object that is no env at all has none
        if not isinstance(base, MultiSwarmCoverageEnv):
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
        return base

    # ------------------------------------------------------------------ counters and results

    @property
    def shield_metrics(self) -> dict:
        """This episode's counters: ``steps``, ``interventions``, ``clipped_proposals``,
        ``fallback_steps``, ``saturated_steps``, ``repaired_steps``, ``dropped_pairs``,
        ``guarantee_violated_steps`` (agent-steps, except ``steps`` and the last)."""
        return dict(zip(kernel.SHIELD_COUNTERS, self._counters[0].tolist()))

    @property
    def last_result(self):
        """The last step's :class:`~swarm_cov_env.orca.SafeVelocities` (None before the first
        step and after a reset), built from the step's outputs when first read."""
        last = self._last
        if last is None or isinstance(last, SafeVelocities):
            return last
        batch = self._world.batch
        out = last
        result = SafeVelocities(
            batch.output(out, "v_new")[0], batch.output(out, "fallback")[0], batch.output(out, "saturated")[0],
            batch.output(out, "max_violation")[0], batch.output(out, "n_neighbors")[0],
            np.ascontiguousarray(out.dropped_pairs[:, 1:]), batch.output(out, "repaired")[0],
        )
        self._last = result
        return result

    # ------------------------------------------------------------------ API

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        if self._world.setup.config is not self.plan.setup.config:  # a family drew a new world
            self._plan_for(self._world)
        self._last_observations = observations
        self._counters[:] = 0
        self._last = None
        for info in infos.values():  # the same info keys at reset as at every step
            info["shield"] = dict(SHIELD_REPORT_AT_RESET)
        return observations, infos

    def render(self, *args, **kwargs):
        return self.env.render()

    def step(self, actions):
        base, world = self._base, self._world
        if not base.agents:
            base.actions_to_array(actions)  # a bad action is named first
            raise RuntimeError(base.not_running_message())
        everyone = len(actions) == len(base.possible_agents)
        stacked = base.actions_to_array(actions, check_finite=False)  # the compiled step checks finiteness
        direct = self._direct and everyone
        others = None if self._model is None else self._modelled_preferences()
        out = world.advance(stacked, base.np_random, stage=SHIELDED_STEP if direct else SHIELD_ONLY,
                            shield=self.plan, counters=self._counters, others=others)
        if world.outcome(out) == kernel.NOT_FINITE:
            base.actions_to_array(actions)  # raises, naming the action; nothing was changed
        self._last = out
        reports = report_dicts(*self._report_columns(out))
        if direct:
            step = base.finish_step(out, ("shield", reports))
        else:
            step = self._step_inner(actions, out, reports)
        self._last_observations = step[0]
        if self._correction_penalty:
            apply_correction_penalty(step[1], step[4], self._correction_penalty)
        return step

    def _step_inner(self, actions, out, reports):
        """The wrapped env's step with the shield's commands as an action dict (a wrapper sits
        in between, or only some agents act), and the reports added to its infos."""
        base = self._base
        agents = base.possible_agents
        applied = base.actions_from_commands(self._world.batch.output(out, "u_shield")[0])
        if len(actions) != len(agents):
            step = self.env.step({a: applied[i] for i, a in enumerate(agents) if a in actions})
        else:
            step = self.env.step(dict(zip(agents, applied)))
        infos = step[4]
        # The "intervention" cost is the shield's: the inner step applied given commands.
        costs = self._world.batch.output(out, "cost")[0].tolist() if self._intervention_cost else None
        for i, (a, report) in enumerate(zip(agents, reports)):
            info = infos.get(a)
            if info is not None:
                info["shield"] = report
                if costs is not None:
                    info["cost"] = costs[i]
        return step

    def _report_columns(self, out) -> tuple:
        """The step's ``infos[a]["shield"]`` columns as Python lists (one ``tolist`` per slab)
        and its ``guarantee_holds``."""
        flags, counts, floats = out.flags[0].tolist(), out.counts[0].tolist(), out.floats[0]
        c_clip, c_int, c_fb, c_sat, c_rep, c_mc = self._flag_columns
        c_corr, c_viol = self._float_columns
        c_nn, c_drop = self._count_columns
        clipped, intervened, fallback, saturated = flags[c_clip], flags[c_int], flags[c_fb], flags[c_sat]
        repaired, consistent, neighbors, dropped = flags[c_rep], flags[c_mc], counts[c_nn], counts[c_drop]
        correction, violation = floats[c_corr].tolist(), floats[c_viol].tolist()
        columns = (clipped, intervened, correction, fallback, saturated, repaired, neighbors, violation, dropped,
                   consistent)
        return columns, bool(counts[self._holds_column])

    def _modelled_preferences(self):
        """``"model"`` mode: what each agent assumes the others prefer (their swarm's controller
        on their last observations), (1, n, 2); None in ``"proposed"`` mode."""
        if self._model is None:
            return None
        agents = self._base.possible_agents
        world = self._world
        obs = np.stack([self._last_observations[a] for a in agents])
        commands = self._model.commands(agents, obs).astype(np.float64)
        return clip_to_disc(commands + world.wind_estimates, world.max_speeds)[0][None]


def _resolve_config(config, time_horizon, local: dict) -> ShieldConfig:
    """The ShieldConfig of OrcaShield's arguments: the config (default ``ShieldConfig()``) with
    the keyword overrides; a positional horizon is deprecated."""
    if isinstance(config, (int, float)) and not isinstance(config, bool) and time_horizon is _UNSET:
        warnings.warn(
            "OrcaShield(env, time_horizon) with a positional horizon is deprecated; the second "
            "argument is a ShieldConfig: pass OrcaShield(env, time_horizon=...)",
            DeprecationWarning, stacklevel=3,
        )
        local["time_horizon"] = float(config)
        config = None
    if config is None:
        config = ShieldConfig()
    elif not isinstance(config, ShieldConfig):
        raise ValueError(
            f"OrcaShield's second argument is a ShieldConfig, got {config!r}; "
            "pass settings as keywords, e.g. OrcaShield(env, time_horizon=0.03)"
        )
    overrides = {k: v for k, v in local.items() if v is not _UNSET}
    return dataclasses.replace(config, **overrides) if overrides else config


def _deprecated_penalty(correction_penalty) -> float:
    if correction_penalty is None:
        return 0.0
    warnings.warn(
        "OrcaShield(correction_penalty=...) is deprecated; wrap the shield in "
        "swarm_cov_env.wrappers.CorrectionPenalty(shield, penalty) instead",
        DeprecationWarning, stacklevel=3,
    )
    lam = float(correction_penalty)
    if not math.isfinite(lam) or lam < 0:
        raise ValueError(f"correction_penalty must be finite and >= 0, got {correction_penalty!r}")
    return lam
