"""The jamming suite: worlds and policies that squeeze agents until an ORCA LP is infeasible.

One home for the held-out jamming worlds, used by ``tests/test_jamming.py`` and
``examples/jamming_suite.py``:

* worlds (:func:`jamming_world`): a random convex area (scipy ``ConvexHull`` of random points,
  every third one thin), 3 to 5 unequal swarms of 2 to 6 agents with random radii and speeds,
  an actuator limit ``max_thrust`` that covers the strongest wind over the area (so assumption
  7 can hold everywhere), and the wind ``WindConfig(field="thesis"|"uniform",
  error="uniform"|"boundary"|"adversarial")``;
* policies (:data:`POLICIES`): every agent aims at one common point, at its nearest rival, at
  its nearest corner, bang-bang flips toward and away from the middle, uniform random actions;
* the count (:func:`run_episode`, :func:`run_suite`): contact onsets (the env's
  ``metrics["collisions"]``, of the TRUE positions), agent-steps, fallback, saturated,
  repaired and guarantee-void agent-steps (fallback or saturated after the shield), and the
  steps whose ``guarantee_holds`` was False (``shield_metrics``), per policy;
* scenario families (``SuiteProfile.tier``, profiles ``"tier0"`` to ``"tier2"``): the worlds
  :func:`swarm_cov_env.families.family` draws for that tier (seeds ``seed + index``) instead;
* position errors (``SuiteProfile.position_error``): each world's agents know only estimates
  off by up to rho_j per swarm (``position_radius`` times 0.5, 1 or 1.5 in turn), in the mode
  given, or with ``"all"`` in the three modes in turn, crossed with the wind's error modes.

The shield comes in as a factory ``make_shield(env, time_horizon) -> wrapped env``, so the same
suite runs ``OrcaShield(env, time_horizon)``, ``OrcaShield(env, time_horizon,
safety_buffer=b)`` or a prototype. Factories must be picklable (module-level functions or
``functools.partial``) for ``workers > 1``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.config import EnvConfig, PositionErrorConfig, SwarmConfig, WindConfig
from swarm_cov_env.families import family

WINDS = tuple((f, e) for f in ("thesis", "uniform") for e in ("uniform", "boundary", "adversarial"))
POLICY_NAMES = ("common_point", "nearest_rival", "nearest_corner", "bang_bang", "uniform_random")
COUNT_KEYS = ("onsets", "agent_steps", "fallback", "saturated", "void", "repaired", "episodes", "violated_steps")
POSITION_MODES = ("uniform", "boundary", "adversarial")


def random_convex_area(rng: np.random.Generator, thin: bool = False) -> tuple:
    """Convex hull of 12 random points: about 10 x 10, or a rotated strip about 14 x 2.5."""
    while True:
        if thin:
            pts = rng.uniform((0.0, 0.0), (14.0, 2.5), size=(12, 2))
            a = rng.uniform(0, np.pi)
            pts = pts @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
            pts -= pts.min(axis=0)  # thesis wind grows with x + y: keep the area in x, y >= 0
            if ConvexHull(pts).volume > 22:
                return tuple(map(tuple, pts[ConvexHull(pts).vertices]))
        else:
            pts = rng.uniform(0, 10, size=(12, 2))
            hull = ConvexHull(pts)
            if hull.volume > 45:
                return tuple(map(tuple, pts[hull.vertices]))


def strongest_wind(area, wind: WindConfig) -> float:
    """Largest ||v_d|| over the area (the thesis field's speed is linear in x + y: a vertex)."""
    if wind.field == "thesis":
        a = np.asarray(area)
        return float((0.05 * (a[:, 0] + a[:, 1]) + 0.1).max())
    return float(np.linalg.norm(wind.velocity))


def jamming_world(rng: np.random.Generator, field: str, error: str, *, thin: bool = False, max_cycles: int = 200) -> EnvConfig:
    """One held-out world; ``max_thrust`` = v_max + 1.2 (strongest wind) + 0.01 per swarm."""
    area = random_convex_area(rng, thin)
    velocity = (0.0, 0.0)
    if field == "uniform":
        ang, speed = rng.uniform(0, 2 * np.pi), rng.uniform(0.1, 0.6)
        velocity = (speed * np.cos(ang), speed * np.sin(ang))
    wind = WindConfig(field=field, velocity=velocity, error=error)
    gust = strongest_wind(area, wind)
    swarms = []
    for _ in range(int(rng.integers(3, 6))):
        m = int(rng.integers(2, 7))
        v_max = float(rng.uniform(0.5, 1.5))
        swarms.append(SwarmConfig(
            m, radius=tuple(rng.uniform(0.1, 0.25 if thin else 0.3, m)), max_speed=v_max,
            max_thrust=v_max + 1.2 * gust + 0.01,
        ))
    return EnvConfig(area=area, swarms=tuple(swarms), wind=wind, dt=0.01, max_cycles=max_cycles, name="jamming")


# --------------------------------------------------------------------------------------------
# Policies: make(base, rng) -> policy(observations) -> action dict. Each aims a ground velocity
# v_des and commands u = v_des - v_hat (the shield's v_pref is then v_des), clipped into u_max.
# --------------------------------------------------------------------------------------------


def _commands(base, v_des):
    """The actions (in the env's units: ``u / u_max`` with normalised actions) of the commands
    that fly ``v_des`` in the estimated wind, within the actuator disc."""
    u = v_des - base.wind_estimates
    lim = 0.999 * base.max_thrusts
    norm = np.linalg.norm(u, axis=1)
    u *= np.minimum(1.0, lim / np.maximum(norm, 1e-300))[:, None]
    a = base.actions_from_commands(u)
    return {name: a[i].astype(np.float32) for i, name in enumerate(base.possible_agents)}


def _toward(base, targets):
    d = targets - base.positions
    dist = np.linalg.norm(d, axis=1)
    speed = np.minimum(base.max_speeds, dist / base.dt)  # do not overshoot the target
    return d * (speed / np.maximum(dist, 1e-12))[:, None]


def toward_common_point(base, rng):
    """Every agent at full speed toward one point of the area, drawn per episode."""
    area = np.asarray(base.area)
    w = rng.dirichlet(np.ones(len(area)))
    target = w @ area
    return lambda obs: _commands(base, _toward(base, np.broadcast_to(target, base.positions.shape)))


def toward_nearest_rival(base, rng):
    """Every agent at full speed toward its nearest agent of another swarm."""
    def policy(obs):
        x, s = base.positions, base.swarm_ids
        d = np.linalg.norm(x[:, None] - x[None], axis=-1)
        d[s[:, None] == s[None]] = np.inf
        return _commands(base, _toward(base, x[d.argmin(axis=1)]))
    return policy


def toward_nearest_corner(base, rng):
    """Every agent at full speed toward its nearest vertex of the area (corners jam)."""
    area = np.asarray(base.area)

    def policy(obs):
        d = np.linalg.norm(base.positions[:, None] - area[None], axis=-1)
        return _commands(base, _toward(base, area[d.argmin(axis=1)]))
    return policy


def bang_bang(base, rng):
    """Full speed toward the area's centroid, flipped to away from it every k_i steps (k_i in 3..30)."""
    centre = np.asarray(base.area).mean(axis=0)
    period = rng.integers(3, 31, base.n_agents)
    phase = rng.integers(0, 60, base.n_agents)
    step = [0]

    def policy(obs):
        sign = np.where(((step[0] + phase) // period) % 2 == 0, 1.0, -1.0)
        step[0] += 1
        d = centre - base.positions
        d /= np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
        return _commands(base, sign[:, None] * base.max_speeds[:, None] * d)
    return policy


def uniform_random(base, rng):
    """Commands uniform in the action box [-u_max, u_max]^2 (the env clips them to the disc)."""
    lim = base.max_thrusts[:, None] if base.action_scales is None else np.ones((base.n_agents, 1))
    return lambda obs: {a: (rng.uniform(-1, 1, 2) * lim[i]).astype(np.float32) for i, a in enumerate(base.possible_agents)}


POLICIES: dict[str, Callable] = dict(zip(POLICY_NAMES, (
    toward_common_point, toward_nearest_rival, toward_nearest_corner, bang_bang, uniform_random,
)))


# --------------------------------------------------------------------------------------------
# Running and counting
# --------------------------------------------------------------------------------------------


def run_episode(config: EnvConfig, policy: str, make_shield, time_horizon: float, seed: int) -> dict:
    """One shielded episode; returns the counts of :data:`COUNT_KEYS` and ``min_separation``."""
    env = make_shield(msc.parallel_env(config=config), time_horizon)
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    act = POLICIES[policy](base, np.random.default_rng(seed + 7919))
    c = dict.fromkeys(COUNT_KEYS, 0)
    c["episodes"] = 1
    while env.agents:
        obs, _, _, _, infos = env.step(act(obs))
        sh = [infos[a].get("shield", {}) for a in base.possible_agents]
        fb = np.array([s.get("fallback", False) for s in sh])
        sat = np.array([s.get("saturated", False) for s in sh])
        c["fallback"] += int(fb.sum())
        c["saturated"] += int(sat.sum())
        c["void"] += int((fb | sat).sum())
        c["repaired"] += int(sum(bool(s.get("repaired", False)) for s in sh))
        c["agent_steps"] += base.n_agents
    c["onsets"] = int(base.metrics["collisions"])
    c["violated_steps"] = int(getattr(env, "shield_metrics", {}).get("guarantee_violated_steps", 0))
    c["min_separation"] = float(base.metrics["min_separation"])
    return c


@dataclass(frozen=True)
class SuiteProfile:
    """How much of the suite to run: ``worlds`` worlds (wind combinations in turn, every third
    area thin), each under every policy and every horizon factor (tau = factor * dt)."""

    worlds: int
    steps: int
    horizon_factors: tuple[float, ...] = (1.0, 3.0)
    policies: tuple[str, ...] = POLICY_NAMES
    seed: int = 20240
    position_error: str | None = None  # None, one of POSITION_MODES, or "all" (in turn)
    position_radius: float = 0.02
    tier: int | None = None  # the worlds of a scenario family's tier instead (its draws seed + index)


PROFILES = {
    "test": SuiteProfile(worlds=6, steps=80),
    "short": SuiteProfile(worlds=18, steps=200),
    "long": SuiteProfile(worlds=36, steps=300),  # ~1.8e6 agent-steps
    # A scenario family's worlds (2 swarms of 4): 24 x 5 policies x 2 horizons x 300 steps x 8 agents.
    **{f"tier{t}": SuiteProfile(worlds=24, steps=300, tier=t) for t in (0, 1, 2)},  # 576k agent-steps each
}


def position_mode(profile: SuiteProfile, index: int) -> str | None:
    """World ``index``'s position-error mode: the profile's, or with ``"all"`` the three in
    turn, offset against the wind's error modes (uniform/uniform, boundary/boundary,
    adversarial/adversarial, then uniform/boundary, boundary/adversarial, adversarial/uniform)."""
    if profile.position_error in (None, "all"):
        return None if profile.position_error is None else POSITION_MODES[(index + index // 3) % 3]
    if profile.position_error not in POSITION_MODES:
        raise ValueError(f"position_error must be None, 'all' or one of {POSITION_MODES}, got {profile.position_error!r}")
    return profile.position_error


def world_config(profile: SuiteProfile, index: int) -> EnvConfig:
    if profile.tier is not None:
        return family(profile.tier, max_cycles=profile.steps).draw(profile.seed + index)
    field, error = WINDS[index % len(WINDS)]
    rng = np.random.default_rng(profile.seed + index)
    cfg = jamming_world(rng, field, error, thin=index % 3 == 2, max_cycles=profile.steps)
    mode = position_mode(profile, index)
    if mode is None:
        return cfg
    rho = tuple(profile.position_radius * (0.5 + 0.5 * (j % 3)) for j in range(len(cfg.swarms)))
    return cfg.replace(position_error=PositionErrorConfig(radius=rho, error=mode))


def _job(make_shield, profile, job):
    index, policy, factor = job
    cfg = world_config(profile, index)
    counts = run_episode(cfg, policy, make_shield, factor * cfg.dt, seed=profile.seed + 1000 * index)
    return policy, factor, counts


def run_suite(make_shield, profile: SuiteProfile, workers: int = 1) -> dict:
    """Totals per (policy, horizon factor): ``{(policy, factor): counts}``."""
    jobs = [(i, p, f) for i in range(profile.worlds) for p in profile.policies for f in profile.horizon_factors]
    run = functools.partial(_job, make_shield, profile)
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
            results = list(pool.map(run, jobs, chunksize=1))
    else:
        results = [run(j) for j in jobs]
    totals = {}
    for policy, factor, counts in results:
        t = totals.setdefault((policy, factor), dict.fromkeys(COUNT_KEYS, 0) | {"min_separation": np.inf})
        for k in COUNT_KEYS:
            t[k] += counts[k]
        t["min_separation"] = min(t["min_separation"], counts["min_separation"])
    return totals


def format_table(totals: dict) -> str:
    """A per-policy table: onsets, agent-steps, fallback / void rates, repaired, min clearance."""
    head = (f"{'policy':<15} {'tau/dt':>6} {'onsets':>7} {'agent-steps':>12} {'fallback':>9} {'void':>9} {'repaired':>9} "
            f"{'min clear':>10} {'no-guar. steps':>14}")
    lines = [head]
    for (policy, factor), t in sorted(totals.items(), key=lambda kv: (POLICY_NAMES.index(kv[0][0]), kv[0][1])):
        n = max(t["agent_steps"], 1)
        lines.append(
            f"{policy:<15} {factor:>6g} {t['onsets']:>7d} {t['agent_steps']:>12d} {t['fallback'] / n:>9.3%} "
            f"{t['void'] / n:>9.3%} {t['repaired'] / n:>9.3%} {t['min_separation']:>10.2e} {t['violated_steps']:>14d}"
        )
    all_n = sum(t["agent_steps"] for t in totals.values())
    lines.append(
        f"{'all':<15} {'':>6} {sum(t['onsets'] for t in totals.values()):>7d} {all_n:>12d} "
        f"{sum(t['fallback'] for t in totals.values()) / max(all_n, 1):>9.3%} "
        f"{sum(t['void'] for t in totals.values()) / max(all_n, 1):>9.3%} "
        f"{sum(t['repaired'] for t in totals.values()) / max(all_n, 1):>9.3%} "
        f"{min(t['min_separation'] for t in totals.values()):>10.2e} "
        f"{sum(t['violated_steps'] for t in totals.values()):>14d}"
    )
    return "\n".join(lines)
