"""Frozen, validated configuration of a multi-swarm coverage world and its shield (thesis chapters 2-4).

A configuration is plain data: the area Q, the swarms that share it, the wind and its
measurement model, the density, the step length, and the reward and observation settings. The
env (:mod:`swarm_cov_env.multiswarm_coverage_v0`) reads it; named configurations live in
:mod:`swarm_cov_env.scenarios`. Every dataclass validates itself in ``__post_init__`` and raises a
``ValueError`` that names the field and says what is allowed, so that a typo never passes
silently::

    import dataclasses
    from swarm_cov_env import scenarios
    cfg = dataclasses.replace(scenarios.get("thesis_wind"), max_cycles=200)

Sequences given as lists are stored as tuples so that configurations stay hashable and frozen.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from swarm_cov_env.geometry import (
    GaussianMixtureDensity,
    UniformDensity,
    as_convex_polygon,
    convex_polygon_halfplanes,
    points_in_convex_polygon,
)

__all__ = [
    "SwarmConfig",
    "WindConfig",
    "RewardConfig",
    "ObservationConfig",
    "EnvConfig",
    "ShieldConfig",
    "PositionErrorConfig",
    "CostConfig",
    "Density",
]

Density = Union[UniformDensity, GaussianMixtureDensity]
Points = tuple[tuple[float, float], ...]

WIND_FIELDS = ("none", "uniform", "thesis")
WIND_ERRORS = ("uniform", "boundary", "adversarial")
POSITION_ERRORS = WIND_ERRORS
REWARD_KINDS = ("coverage_progress", "energy", "swarm_cost")
COST_KINDS = ("contact", "near_miss", "intervention")
SHIELD_OTHERS = ("proposed", "model")


def _resolved_max_thrust(swarm: "SwarmConfig") -> float:
    """u_max of a swarm: ``max_thrust``, or ``max_speed`` when it is None."""
    return swarm.max_speed if swarm.max_thrust is None else swarm.max_thrust


def _finite_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return value


def _as_points(name: str, points, *, min_count: int = 1) -> Points:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < min_count:
        raise ValueError(
            f"{name} must be a sequence of (x, y) pairs with at least {min_count} entries, "
            f"got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must contain only finite numbers, got {array.tolist()}")
    return tuple((float(x), float(y)) for x, y in array)


def _per_agent(name: str, value, n_agents: int) -> tuple[float, ...]:
    """A scalar or one value per agent, returned as an n-tuple of floats."""
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if array.ndim != 1 or array.shape[0] not in (1, n_agents):
        raise ValueError(
            f"{name} must be a number or a sequence of {n_agents} numbers (one per agent), "
            f"got shape {array.shape}"
        )
    array = np.broadcast_to(array, (n_agents,))
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class SwarmConfig:
    """One swarm: its size, its agents' bodies and limits, its coverage gains and its starts.

    Args:
        n_agents: m_j >= 1 agents.
        radius: safety-disc radius r of each agent (a number, or one per agent), > 0.
        max_speed: v_max, the largest ground speed the shield lets an agent plan (the disc
            D(0, v_max) of (2.28)), > 0.
        max_thrust: u_max, the actuator limit on the control input ``||u|| <= u_max`` (thesis
            assumption 7). ``None`` means equal to ``max_speed``. Actions beyond it are clipped
            radially onto the disc and reported in ``infos[a]["action_clipped"]``.
        coverage_weight: s of (2.10), >= 0.
        energy_weight: r_e of (2.10), > 0.
        gain: k of plain Lloyd (2.9) used by ``LloydPolicy(energy_efficient=False)``; ``None``
            means sqrt(s / r_e), the thesis's (3.41).
        starts: fixed start positions, one per agent, inside the area and pairwise more than
            r_A + r_B apart. Exclusive with ``start_region``.
        start_region: any simple polygon; starts are drawn uniformly from its intersection
            with the area on each reset, from the env's own generator. ``None`` with no
            ``starts`` means: drawn from the whole area.
        name: display name (legends); defaults to ``"swarm{j}"``.
    """

    n_agents: int
    radius: float | tuple[float, ...] = 0.2
    max_speed: float = 1.0
    max_thrust: float | None = None
    coverage_weight: float = 1.0
    energy_weight: float = 1.0
    gain: float | None = None
    starts: Points | None = None
    start_region: Points | None = None
    name: str | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if isinstance(self.n_agents, bool) or not isinstance(self.n_agents, (int, np.integer)):
            raise ValueError(f"SwarmConfig.n_agents must be an int >= 1, got {self.n_agents!r}")
        if self.n_agents < 1:
            raise ValueError(f"SwarmConfig.n_agents must be >= 1, got {self.n_agents}")
        set_(self, "n_agents", int(self.n_agents))
        radii = _per_agent("SwarmConfig.radius", self.radius, self.n_agents)
        if any(not math.isfinite(r) or r <= 0 for r in radii):
            raise ValueError(f"SwarmConfig.radius must be finite and > 0, got {self.radius!r}")
        set_(self, "radius", radii[0] if len(set(radii)) == 1 else radii)
        set_(self, "max_speed", _finite_positive("SwarmConfig.max_speed", self.max_speed))
        if self.max_thrust is not None:
            set_(self, "max_thrust", _finite_positive("SwarmConfig.max_thrust", self.max_thrust))
        set_(
            self,
            "coverage_weight",
            _finite_positive("SwarmConfig.coverage_weight", self.coverage_weight, allow_zero=True),
        )
        set_(self, "energy_weight", _finite_positive("SwarmConfig.energy_weight", self.energy_weight))
        if self.gain is not None:
            set_(self, "gain", _finite_positive("SwarmConfig.gain", self.gain))
        if self.starts is not None and self.start_region is not None:
            raise ValueError("SwarmConfig: give either starts or start_region, not both")
        if self.starts is not None:
            starts = _as_points("SwarmConfig.starts", self.starts)
            if len(starts) != self.n_agents:
                raise ValueError(
                    f"SwarmConfig.starts must have one position per agent "
                    f"({self.n_agents}), got {len(starts)}"
                )
            set_(self, "starts", starts)
        if self.start_region is not None:
            set_(self, "start_region", _as_points("SwarmConfig.start_region", self.start_region, min_count=3))

    @property
    def radii(self) -> tuple[float, ...]:
        """One radius per agent."""
        return _per_agent("radius", self.radius, self.n_agents)

    @property
    def thrust_limit(self) -> float:
        """Deprecated: u_max is ``max_thrust`` everywhere; ``EnvConfig.per_agent("max_thrust")``
        gives it per agent with None resolved to ``max_speed``."""
        warnings.warn(
            "SwarmConfig.thrust_limit is deprecated; use EnvConfig.per_agent('max_thrust')",
            DeprecationWarning, stacklevel=2,
        )
        return _resolved_max_thrust(self)

    @property
    def lloyd_gain(self) -> float:
        """k of (2.9): ``gain``, or sqrt(s / r_e) (3.41) when not given."""
        if self.gain is not None:
            return self.gain
        return math.sqrt(self.coverage_weight / self.energy_weight)


@dataclass(frozen=True)
class WindConfig:
    """The disturbance field v_d and its measurement model (thesis section 4.2).

    Args:
        field: ``"none"``, ``"uniform"`` (constant ``velocity``), ``"thesis"`` (Example 4.1:
            30 deg from east, speed 0.05 (x + y) + 0.1) or a callable
            ``f(points (m, 2), t) -> (m, 2)``.
        velocity: the uniform field's velocity (only for ``field="uniform"``).
        error: how xi = v_hat - v_d (4.11) is drawn inside its ellipse each step:
            ``"uniform"`` (bias fixed per episode plus noise per step, uniform in the unit
            disc mapped onto the ellipse), ``"boundary"`` (on the ellipse edge) or
            ``"adversarial"`` (on the ellipse, pushing each agent toward its nearest other agent:
            the worst case the guarantee must survive).
        bias_fraction: b_hat = bias_fraction * v_d (4.70).
        along, across: semi-axes a1 = along * ||v_d|| (along the wind) and
            a2 = across * ||v_d|| (across it) of the uncertainty ellipse (4.71)-(4.72).
        bias_mix: lam in xi = E (lam * beta + (1 - lam) * eta_t): the share of the ellipse
            spent on the per-episode bias part beta; the rest is per-step noise.
        uncertainty_floor: smallest semi-axis of every ellipse (0: none); lets a user model a
            sensor error that does not vanish where the wind does.
        max_speed: for a callable ``field`` only: a bound of ``||v_d||`` over the area and all
            times. It makes the observation bounds finite (normalisers need them); a field
            that exceeds it raises a ValueError. None: the bounds of the wind entries are
            infinite (the env warns).
        error_scale: k >= 0, a misspecified model: the true error xi is k times the error
            drawn (in the configured mode) in the modelled ellipse, so it lies in the ellipse
            scaled by k (semi-axes k a1, k a2), while the agents, their observations and the
            shield keep the modelled ellipse (4.71)-(4.72). ``1.0`` (default) is the thesis's
            model, bit for bit. Past k = 1 the shield's guarantee promises nothing where its
            premise, xi in the modelled ellipse, fails: ``guarantee_holds`` is then False in
            every step in which some error the shield planned with lies outside its modelled
            ellipse (docs/safety.md, section 9).
    """

    field: str | Callable = "none"
    velocity: tuple[float, float] = (0.0, 0.0)
    error: str = "uniform"
    bias_fraction: float = 0.01
    along: float = 0.05 / 2
    across: float = 0.02 / 2
    bias_mix: float = 0.5
    uncertainty_floor: float = 0.0
    max_speed: float | None = None
    error_scale: float = 1.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "error_scale", _finite_positive("WindConfig.error_scale", self.error_scale, allow_zero=True))
        if self.max_speed is not None:
            if not callable(self.field):
                raise ValueError(
                    "WindConfig.max_speed declares the speed bound of a user wind callable; the "
                    f"built-in field {self.field!r} has a known bound, so leave max_speed None"
                )
            set_(self, "max_speed", _finite_positive("WindConfig.max_speed", self.max_speed, allow_zero=True))
        if not callable(self.field) and self.field not in WIND_FIELDS:
            raise ValueError(
                f"WindConfig.field must be one of {WIND_FIELDS} or a callable "
                f"f(points, t) -> (m, 2), got {self.field!r}"
            )
        if self.error not in WIND_ERRORS:
            raise ValueError(f"WindConfig.error must be one of {WIND_ERRORS}, got {self.error!r}")
        velocity = np.asarray(self.velocity, dtype=float)
        if velocity.shape != (2,) or not np.all(np.isfinite(velocity)):
            raise ValueError(f"WindConfig.velocity must be a finite (vx, vy) pair, got {self.velocity!r}")
        set_(self, "velocity", (float(velocity[0]), float(velocity[1])))
        for name in ("bias_fraction", "along", "across", "uncertainty_floor"):
            set_(self, name, _finite_positive(f"WindConfig.{name}", getattr(self, name), allow_zero=True))
        mix = float(self.bias_mix)
        if not 0.0 <= mix <= 1.0:
            raise ValueError(f"WindConfig.bias_mix must be in [0, 1], got {self.bias_mix!r}")
        set_(self, "bias_mix", mix)

    @property
    def is_calm(self) -> bool:
        """True when there is no wind and no measurement error at all."""
        return self.field == "none" and self.uncertainty_floor == 0.0


@dataclass(frozen=True)
class PositionErrorConfig:
    """The position measurement model: each agent knows only an estimate ``x_hat = x + zeta``.

    Beyond the thesis, which assumes exact positions (its conclusion lists position and
    velocity uncertainty together as future work). ``zeta`` lies in the disc
    ``||zeta|| <= rho`` of its swarm; the estimate is then projected onto the area Q (the
    agent knows it is inside Q; the projection never moves an estimate farther from the true
    position, so the bound holds). ``docs/safety.md`` (section 8) states what the shield
    guarantees with both errors.

    Args:
        radius: rho >= 0, the error bound: one number for every swarm, or one per swarm
            (a sequence of ``len(EnvConfig.swarms)`` numbers).
        error: how zeta is drawn inside its disc each step, as the wind error is
            (:class:`WindConfig`): ``"uniform"`` (a per-episode bias plus per-step noise,
            ``zeta = rho (mix beta + (1 - mix) eta_t)``), ``"boundary"`` (the same point
            scaled onto the circle ``||zeta|| = rho``) or ``"adversarial"`` (on the circle,
            such that the TRUE position lies rho toward the agent's nearest other agent from
            where the agent believes it is: every agent thinks itself farther from its nearest
            neighbour than it is).
        bias_mix: the share of the disc spent on the per-episode bias, in [0, 1].
        wind_lipschitz: L, a Lipschitz constant of the wind field in space,
            ``||v_d(x, t) - v_d(y, t)|| <= L ||x - y||``. The agent reads the wind at its
            estimated position, so its wind estimate carries the extra error
            ``v_d(x_hat) - v_d(x)``, at most ``L rho``. ``None``: from the built-in field
            (``"none"`` and ``"uniform"``: 0; ``"thesis"``: ``0.05 sqrt(2)``, exact); a wind
            callable must declare it, or the shield reports that its guarantee does not hold.
    """

    radius: float | tuple[float, ...] = 0.0
    error: str = "uniform"
    bias_mix: float = 0.5
    wind_lipschitz: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        values = np.atleast_1d(np.asarray(self.radius, dtype=float)) if not isinstance(self.radius, str) else None
        if values is None or values.ndim != 1 or values.size == 0:
            raise ValueError(
                f"PositionErrorConfig.radius must be a number or a sequence of numbers (one per swarm), "
                f"got {self.radius!r}"
            )
        if not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(f"PositionErrorConfig.radius must be finite and >= 0, got {self.radius!r}")
        scalar = np.ndim(self.radius) == 0
        set_(self, "radius", float(values[0]) if scalar else tuple(float(v) for v in values))
        if self.error not in POSITION_ERRORS:
            raise ValueError(f"PositionErrorConfig.error must be one of {POSITION_ERRORS}, got {self.error!r}")
        mix = _finite_positive("PositionErrorConfig.bias_mix", self.bias_mix, allow_zero=True)
        if mix > 1.0:
            raise ValueError(f"PositionErrorConfig.bias_mix must be in [0, 1], got {self.bias_mix!r}")
        set_(self, "bias_mix", mix)
        if self.wind_lipschitz is not None:
            set_(self, "wind_lipschitz",
                 _finite_positive("PositionErrorConfig.wind_lipschitz", self.wind_lipschitz, allow_zero=True))

    def radii(self, n_swarms: int) -> tuple[float, ...]:
        """rho of each swarm, (N,)."""
        if isinstance(self.radius, tuple):
            if len(self.radius) != n_swarms:
                raise ValueError(
                    f"PositionErrorConfig.radius has {len(self.radius)} entries but the world has "
                    f"{n_swarms} swarms; give one number, or one per swarm"
                )
            return self.radius
        return (self.radius,) * n_swarms


@dataclass(frozen=True)
class CostConfig:
    """The per-step safety cost ``infos[a]["cost"]`` (constrained RL's c_t, as Safety-Gymnasium
    and OmniSafe consume it), one per agent:

    - ``kind="contact"`` (default): 1.0 in a step in which the agent touches another agent
      (2.20): its disc met another's at some instant of the step, else 0.0;
    - ``kind="near_miss"``: 1.0 when the agent's smallest clearance to any other agent during
      the step (``infos[a]["min_separation"]``) is below ``margin``, else 0.0 (contacts
      included);
    - ``kind="intervention"``: the shield's correction ``||u - u_prop||`` of the agent's
      proposal (its square with ``squared=True``), so a constrained learner can budget how
      much the filter may change it. Without a shield nothing intervenes: 0.0.

    The cost at a reset is 0.0. Args:
        kind: one of ``"contact"``, ``"near_miss"``, ``"intervention"``.
        margin: the near miss's clearance, > 0 (required for ``"near_miss"``, in the area's
            units; the thesis's agents have radius 0.2, so ``margin=0.4`` is one diameter).
        squared: ``"intervention"`` only: ``||u - u_prop||^2`` instead of the norm.
    """

    kind: str = "contact"
    margin: float | None = None
    squared: bool = False

    def __post_init__(self) -> None:
        if self.kind not in COST_KINDS:
            raise ValueError(f"CostConfig.kind must be one of {COST_KINDS}, got {self.kind!r}")
        if self.kind == "near_miss":
            if self.margin is None:
                raise ValueError("CostConfig(kind='near_miss') needs a margin > 0 (a clearance in the area's units, e.g. margin=0.4)")
            object.__setattr__(self, "margin", _finite_positive("CostConfig.margin", self.margin))
        elif self.margin is not None:
            raise ValueError(f"CostConfig.margin is the near miss's clearance; kind={self.kind!r} takes no margin")
        if not isinstance(self.squared, (bool, np.bool_)):
            raise ValueError(f"CostConfig.squared must be True or False, got {self.squared!r}")
        if self.squared and self.kind != "intervention":
            raise ValueError(f"CostConfig.squared squares the shield's correction; kind={self.kind!r} is 0 or 1")
        object.__setattr__(self, "squared", bool(self.squared))


@dataclass(frozen=True)
class RewardConfig:
    """Per-agent reward; swarms are non-cooperative, so each agent gets its own.

    Every kind is ``scale * (value - collision_penalty * [agent in contact this step])``:

    - ``kind="coverage_progress"`` (default): ``value = H_j(t) - H_j(t + dt)``, the decrease of
      the coverage cost (2.3) of the agent's swarm j over the step, shared by its agents. It is
      the potential-based shaping of ``-H_j`` (Ng, Harada and Russell 1999, gamma = 1): an
      episode's return telescopes to ``scale * (H_j(0) - H_j(T))`` less the penalties, so it
      ranks policies exactly as the final coverage cost does, and it is 0 while the swarm
      stands still. This is what a learner should be given.
    - ``kind="energy"``: the integrand of the energy-efficient criterion (2.10) over one step,
      at the state reached: ``-dt * (s ||M_V (x - CM_V)||^2 + r_e ||u||^2)``. Each agent's own
      term is smallest for a tiny cell, so a learner is taught to crowd its swarm into a
      corner: PPO on it (100k agent-steps, thesis scenario) ended at a coverage cost of 1,992,
      worse than random actions (1,148). Kept for the thesis's criterion.
    - ``kind="swarm_cost"``: ``-dt * H_j`` for every agent of swarm j: a large level the value
      function must learn to well below a percent before one action's effect shows.

    ``scale=None`` and ``collision_penalty=None`` resolve per kind (:meth:`resolve`): for
    ``coverage_progress`` ``scale = 10 / J_Q`` and ``collision_penalty = J_Q / 10``, where
    ``J_Q`` is the coverage cost of one agent at the area's centre of mass (the polar second
    moment of Q under the density), so the reward is dimensionless,
    ``10 (H_j(t) - H_j(t + dt)) / J_Q - [contact]``, for any area size; an episode of the
    thesis scenario (1500 steps) returns 15 to 17 under Lloyd (docs/training.md). For ``energy`` and ``swarm_cost`` both
    resolve to 1.
    """

    kind: str = "coverage_progress"
    collision_penalty: float | None = None
    scale: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in REWARD_KINDS:
            raise ValueError(f"RewardConfig.kind must be one of {REWARD_KINDS}, got {self.kind!r}")
        if self.collision_penalty is not None:
            object.__setattr__(
                self,
                "collision_penalty",
                _finite_positive("RewardConfig.collision_penalty", self.collision_penalty, allow_zero=True),
            )
        if self.scale is not None:
            object.__setattr__(self, "scale", _finite_positive("RewardConfig.scale", self.scale))

    def resolve(self, area_spread: float) -> tuple[float, float]:
        """``(scale, collision_penalty)`` with the ``None`` defaults filled in, given ``J_Q``
        (:meth:`swarm_cov_env.core.world.SwarmWorld.area_spread`)."""
        normalised = self.kind == "coverage_progress"
        scale = self.scale if self.scale is not None else (10.0 / area_spread if normalised else 1.0)
        penalty = (
            self.collision_penalty if self.collision_penalty is not None else (area_spread / 10.0 if normalised else 1.0)
        )
        return float(scale), float(penalty)


@dataclass(frozen=True)
class ObservationConfig:
    """Observation settings.

    Args:
        n_neighbors: how many nearest other agents each observation lists (padded with zeros,
            with a ``present`` flag of 0). ``None``: all others, at most 8.
    """

    n_neighbors: int | None = None

    def __post_init__(self) -> None:
        if self.n_neighbors is not None and (
            isinstance(self.n_neighbors, bool)
            or not isinstance(self.n_neighbors, (int, np.integer))
            or self.n_neighbors < 0
        ):
            raise ValueError(
                f"ObservationConfig.n_neighbors must be None or an int >= 0, got {self.n_neighbors!r}"
            )

    def neighbor_count(self, n_agents: int) -> int:
        if self.n_neighbors is None:
            return min(n_agents - 1, 8)
        return int(self.n_neighbors)


@dataclass(frozen=True)
class EnvConfig:
    """A whole world: area, swarms, wind, density, time and the learning interface.

    Args:
        area: vertices of the convex area Q (stored counter-clockwise; clockwise input is
            re-oriented; non-convex, self-intersecting or degenerate input is rejected).
        swarms: one :class:`SwarmConfig` per swarm, N >= 1.
        wind: :class:`WindConfig`.
        density: ``None`` or :class:`~swarm_cov_env.geometry.UniformDensity` (phi = 1, the
            thesis), or a :class:`~swarm_cov_env.geometry.GaussianMixtureDensity`.
        dt: Euler step (4.1), > 0 (thesis: 0.01).
        max_cycles: episode length in steps; the episode is truncated after it.
        reward: :class:`RewardConfig`.
        observation: :class:`ObservationConfig`.
        start_clearance: smallest distance from a drawn start to the area's boundary;
            ``None`` means the agent's own radius (its disc starts inside Q).
        position_error: ``None`` (default): every agent knows its position exactly (the thesis).
            A :class:`PositionErrorConfig`: agents know only estimates ``x_hat = x + zeta``
            (observations, cells and wind readings come from them; ``docs/design.md``).
        cost: :class:`CostConfig`, the per-step safety cost ``infos[a]["cost"]`` (default:
            contacts).
        normalized_actions: ``False`` (default): the action is the control input u itself,
            ``Box(-u_max, u_max)``. ``True``: the action is ``u / u_max`` with each agent's own
            u_max, ``Box(-1, 1)`` for every agent, the unit disc its actuator limit; one shared
            policy can then serve swarms with different limits. The RL adapters
            (:func:`swarm_cov_env.integrations.sb3.make_vec_env`, :mod:`swarm_cov_env.integrations.rllib`) turn it on.
        name: scenario name (recorded in metrics).
    """

    area: Points
    swarms: tuple[SwarmConfig, ...]
    wind: WindConfig = field(default_factory=WindConfig)
    density: Density | None = None
    dt: float = 0.01
    max_cycles: int = 1000
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    start_clearance: float | None = None
    normalized_actions: bool = False
    name: str = "custom"
    position_error: PositionErrorConfig | None = None
    cost: CostConfig = field(default_factory=CostConfig)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        area = as_convex_polygon(self.area, name="EnvConfig.area")
        set_(self, "area", tuple((float(x), float(y)) for x, y in area))
        swarms = tuple(self.swarms) if isinstance(self.swarms, Sequence) else None
        if not swarms or not all(isinstance(s, SwarmConfig) for s in swarms):
            raise ValueError(
                f"EnvConfig.swarms must be a non-empty sequence of SwarmConfig, got {self.swarms!r}"
            )
        set_(self, "swarms", swarms)
        for name, kind in (("wind", WindConfig), ("reward", RewardConfig), ("observation", ObservationConfig),
                           ("cost", CostConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"EnvConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")
        if self.density is not None and not isinstance(self.density, (UniformDensity, GaussianMixtureDensity)):
            raise ValueError(
                "EnvConfig.density must be None, UniformDensity or GaussianMixtureDensity, "
                f"got {self.density!r}"
            )
        if isinstance(self.density, GaussianMixtureDensity) and self.density.velocities is not None:
            inside = points_in_convex_polygon(self.density.means, area)
            if not np.all(inside):
                k = int(np.flatnonzero(~inside)[0])
                raise ValueError(
                    f"a moving density's means must start inside EnvConfig.area (they bounce off its edges); "
                    f"mean {k} is {self.density.means[k].tolist()}"
                )
        set_(self, "dt", _finite_positive("EnvConfig.dt", self.dt))
        if isinstance(self.max_cycles, bool) or not isinstance(self.max_cycles, (int, np.integer)) or self.max_cycles < 1:
            raise ValueError(f"EnvConfig.max_cycles must be an int >= 1, got {self.max_cycles!r}")
        set_(self, "max_cycles", int(self.max_cycles))
        if self.start_clearance is not None:
            set_(
                self,
                "start_clearance",
                _finite_positive("EnvConfig.start_clearance", self.start_clearance, allow_zero=True),
            )
        if not isinstance(self.normalized_actions, (bool, np.bool_)):
            raise ValueError(f"EnvConfig.normalized_actions must be True or False, got {self.normalized_actions!r}")
        set_(self, "normalized_actions", bool(self.normalized_actions))
        if self.position_error is not None:
            if not isinstance(self.position_error, PositionErrorConfig):
                raise ValueError(
                    f"EnvConfig.position_error must be None or a PositionErrorConfig, got {self.position_error!r}"
                )
            self.position_error.radii(len(swarms))  # one rho per swarm, or a ValueError
        self._validate_fixed_starts(area)

    def _validate_fixed_starts(self, area: np.ndarray) -> None:
        """Fixed starts must lie in Q with their disc inside it (as drawn starts do: at least
        ``start_clearance``, default the radius, from every edge) and be pairwise more than
        r_A + r_B apart (2.21)."""
        fixed = [
            (j, i, np.array(p), r)
            for j, s in enumerate(self.swarms)
            if s.starts is not None
            for i, (p, r) in enumerate(zip(s.starts, s.radii))
        ]
        if not fixed:
            return
        points = np.array([p for _, _, p, _ in fixed])
        inside = points_in_convex_polygon(points, area, tol=1e-12)
        for (j, i, p, _), ok in zip(fixed, inside):
            if not ok:
                raise ValueError(
                    f"EnvConfig.swarms[{j}].starts[{i}] = {tuple(p.tolist())} lies outside the area; "
                    "fixed starts must be inside Q"
                )
        normals, offsets = convex_polygon_halfplanes(area)
        edge_distance = (offsets[None, :] - points @ normals.T).min(axis=1)
        for (j, i, p, r), d in zip(fixed, edge_distance.tolist()):
            clearance = r if self.start_clearance is None else self.start_clearance
            if d < clearance * (1 - 1e-12):
                raise ValueError(
                    f"EnvConfig.swarms[{j}].starts[{i}] = {tuple(p.tolist())} is {d:.6g} from the area's "
                    f"boundary, less than its clearance {clearance:.6g} (its radius unless start_clearance "
                    "is set): its disc would cross the wall; move it inward or set EnvConfig.start_clearance"
                )
        radii = np.array([r for *_, r in fixed])
        gaps = np.linalg.norm(points[:, None] - points[None], axis=-1) - (radii[:, None] + radii[None])
        np.fill_diagonal(gaps, np.inf)
        a, b = np.unravel_index(np.argmin(gaps), gaps.shape)
        if gaps[a, b] <= 0:
            (ja, ia, pa, _), (jb, ib, pb, _) = fixed[a], fixed[b]
            raise ValueError(
                f"EnvConfig: fixed starts swarms[{ja}].starts[{ia}] = {tuple(pa.tolist())} and "
                f"swarms[{jb}].starts[{ib}] = {tuple(pb.tolist())} overlap (distance "
                f"{np.linalg.norm(pa - pb):.6g} <= r_A + r_B = {radii[a] + radii[b]:.6g}); "
                "starts must be more than r_A + r_B apart"
            )

    # Derived per-agent arrays, in possible_agents order (swarm by swarm).
    @property
    def n_agents(self) -> int:
        return sum(s.n_agents for s in self.swarms)

    @property
    def n_swarms(self) -> int:
        return len(self.swarms)

    def agent_names(self) -> list[str]:
        """``"swarm{j}_{i}"`` for every agent, swarm by swarm."""
        return [f"swarm{j}_{i}" for j, s in enumerate(self.swarms) for i in range(s.n_agents)]

    def per_agent(self, attribute: str) -> np.ndarray:
        """One value of a swarm attribute (``radii``, ``max_speed``, ...) per agent, (n,).

        ``"max_thrust"`` gives u_max with None resolved to the swarm's ``max_speed``.
        """
        values = []
        for s in self.swarms:
            value = _resolved_max_thrust(s) if attribute == "max_thrust" else getattr(s, attribute)
            values.extend(value if isinstance(value, tuple) else [value] * s.n_agents)
        return np.asarray(values, dtype=float)

    def replace(self, **changes) -> "EnvConfig":
        """``dataclasses.replace`` as a method."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class ShieldConfig:
    """Settings of the ORCA safety shield (:class:`~swarm_cov_env.wrappers.OrcaShield`).

    This is the one place the shield's defaults live: ``OrcaShield(env)``,
    :func:`swarm_cov_env.make_env`, the SB3 adapter and the command line all take a
    ``ShieldConfig``. The defaults are the configuration that let no collision through on the
    jamming suite (``docs/safety.md``): joint repair on, and a safety buffer of two steps at
    the fastest agent's speed. :meth:`thesis` is the shield exactly as the thesis has it.

    Args:
        time_horizon: tau of (2.22), > 0; ``None`` means one step ``dt`` (the thesis). The
            guarantee needs ``tau >= dt``.
        others: whose preferred velocities enter v_AB (2.24). ``"proposed"``: every agent's
            proposed action of this step (symmetric, so the guarantee holds for any policy).
            ``"model"``: each agent assumes the others run their swarm's coverage controller
            (thesis Algorithm 1 line 10, assumption 2): decentralised, and safe only when the
            others really do.
        neighbor_dist, max_neighbors: RVO2-style neighbour limits (a speed option). ``None``
            (both): every pair that could meet is considered, the same answer as all pairs.
            Pairs a limit drops although they could meet within tau are reported.
        safety_buffer: b >= 0, extra clearance kept between agents: pairs plan with the
            combined radius plus b. ``None`` (default): ``2 max(v_max) dt``, the most two
            steps can close, plus ``2 max(rho_A + rho_B)`` with position errors
            (:meth:`buffer`). 0 is the thesis.
        joint_repair: where an agent's own LP is infeasible, choose the velocities of its
            cluster jointly (``"proposed"`` mode only: ``"model"`` mode is decentralised and
            keeps the per-agent fallback). False is the thesis.
        energy_efficient: the controller assumed in ``"model"`` mode: (2.13)-(2.14) if True,
            plain Lloyd (2.9) otherwise.
    """

    time_horizon: float | None = None
    others: str = "proposed"
    neighbor_dist: float | None = None
    max_neighbors: int | None = None
    safety_buffer: float | None = None
    joint_repair: bool = True
    energy_efficient: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.time_horizon is not None:
            set_(self, "time_horizon", _finite_positive("ShieldConfig.time_horizon", self.time_horizon))
        if self.others not in SHIELD_OTHERS:
            raise ValueError(f"ShieldConfig.others must be one of {SHIELD_OTHERS}, got {self.others!r}")
        if self.neighbor_dist is not None:
            set_(self, "neighbor_dist", _finite_positive("ShieldConfig.neighbor_dist", self.neighbor_dist))
        if self.max_neighbors is not None:
            if (
                isinstance(self.max_neighbors, bool)
                or not isinstance(self.max_neighbors, (int, np.integer))
                or self.max_neighbors < 0
            ):
                raise ValueError(f"ShieldConfig.max_neighbors must be None or an int >= 0, got {self.max_neighbors!r}")
            set_(self, "max_neighbors", int(self.max_neighbors))
        if self.safety_buffer is not None:
            set_(self, "safety_buffer", _finite_positive("ShieldConfig.safety_buffer", self.safety_buffer, allow_zero=True))
        for name in ("joint_repair", "energy_efficient"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"ShieldConfig.{name} must be a bool, got {getattr(self, name)!r}")
            set_(self, name, bool(getattr(self, name)))

    @classmethod
    def thesis(cls) -> "ShieldConfig":
        """The thesis's shield (Algorithms 1 and 2): tau = dt, ``"proposed"`` mode, no buffer,
        no joint repair (an infeasible LP falls back to RVO2's minimum-violation velocity)."""
        return cls(time_horizon=None, others="proposed", safety_buffer=0.0, joint_repair=False)

    def horizon(self, dt: float) -> float:
        """tau in seconds for a world with step ``dt``."""
        return float(dt) if self.time_horizon is None else self.time_horizon

    def buffer(self, max_speeds, dt: float, position_radii=None) -> float:
        """b for a world with speeds ``max_speeds`` (n,) and step ``dt``.

        With position errors (``position_radii``: rho per agent, (n,)) the default grows by
        the largest ``2 (rho_A + rho_B)`` over pairs: the most that two fresh estimates can
        shrink a pair's estimated distance from one step to the next, so that a pair the
        shield kept outside the buffer is still known to be apart in the next step
        (docs/safety.md, section 8). An explicit ``safety_buffer`` is used as given.
        """
        if self.safety_buffer is not None:
            return self.safety_buffer
        b = 2.0 * float(np.max(max_speeds)) * float(dt)
        if position_radii is not None and len(position_radii) > 1:
            top = np.sort(np.asarray(position_radii, dtype=float))[-2:]
            b += 2.0 * float(top.sum())
        return b

    @property
    def repairs_jointly(self) -> bool:
        """Joint repair is on and possible (``"proposed"`` mode)."""
        return self.joint_repair and self.others == "proposed"

    def replace(self, **changes) -> "ShieldConfig":
        """``dataclasses.replace`` as a method."""
        return dataclasses.replace(self, **changes)
