"""Fuzzing the shielded env with hypothesis: random worlds, winds and actions, invariants per step.

Worlds: random convex areas (polygons inscribed in a rotated ellipse, rectangles, triangles;
aspect ratio up to 1:1000), 1 to 5 swarms of 1 to 20 agents, radii and speeds drawn over three
orders of magnitude, the whole world scaled to coordinates of order 1e-3 or 1e4 (or in between),
every wind field (none, uniform, thesis) with every error model (uniform, boundary,
adversarial), degenerate ellipses (along or across 0), an uncertainty floor, a Gaussian density,
both reward kinds. Actions, step by step: uniform in the action box, zero, the box's corners,
huge (up to 1e300), and invalid ones (NaN, inf, wrong shape, unknown agent), which must raise a
ValueError and change nothing. Envs are built with ``multiswarm_coverage_v0.parallel_env`` and
shielded with ``OrcaShield(env)`` (the default ``ShieldConfig``).

Invariants, every step:

* no exception but the documented ``ValueError`` for invalid actions (and a ``RuntimeError``
  for a step after truncation, which the test provokes once per episode);
* observations finite and inside their Box; rewards finite; every number in the infos finite
  (``min_separation`` is ``inf`` exactly in a world of one agent, as documented);
* every agent inside the area, to 1e-9 of the world's size;
* no contact onset (a pair apart at the step's start that touches during it) in a step whose
  shield report says ``guarantee_holds`` (docs/safety.md, section 1).

Budgets: the default hypothesis profile ``fuzz-ci`` (registered in ``tests/conftest.py``) is
derandomized and keeps this file under about a minute on 2 cores. ``SWARM_COV_FUZZ=long``
selects ``fuzz-long``: random examples, 10 times as many, and longer episodes
(``SWARM_COV_FUZZ=long python -m pytest -q tests/test_fuzz.py``; docs/reliability.md).
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import given, note, settings
from hypothesis import strategies as st

from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.config import EnvConfig, ObservationConfig, RewardConfig, SwarmConfig, WindConfig
from swarm_cov_env.coverage import clip_to_disc
from swarm_cov_env.geometry import GaussianMixtureDensity, convex_polygon_halfplanes, polygon_area
from swarm_cov_env.wrappers import OrcaShield

LONG = os.environ.get("SWARM_COV_FUZZ", "") == "long"
#: SWARM_COV_FUZZ_LOG=path appends one JSON line per example of the env fuzz (for the numbers
#: in docs/reliability.md); shrinking re-runs append too.
LOG = os.environ.get("SWARM_COV_FUZZ_LOG")
PROFILE = settings.get_profile("fuzz-long" if LONG else "fuzz-ci")
FACTOR = 10 if LONG else 1
MAX_CYCLES = 60 if LONG else 25


def budget(n_examples: int) -> settings:
    """The active profile with ``n_examples`` (times 10 in the long profile)."""
    return settings(PROFILE, max_examples=n_examples * FACTOR)


def log_uniform(lo_exp: float, hi_exp: float):
    return st.floats(lo_exp, hi_exp, allow_nan=False).map(lambda e: 10.0**e)


# ---------------------------------------------------------------------------- strategies


@st.composite
def convex_areas(draw, scale: float) -> np.ndarray:
    """A convex polygon of size ~10 scale, aspect 1:1 to 1:1000, rotated, offset by ~scale."""
    kind = draw(st.sampled_from(["ellipse", "rectangle", "triangle"]))
    length = scale * draw(st.floats(1.0, 10.0))
    width = length / draw(log_uniform(0.0, 3.0))
    if kind == "rectangle":
        pts = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * [length / 2, width / 2]
    elif kind == "triangle":
        apex = draw(st.floats(-0.9, 0.9))
        pts = np.array([[-length / 2, -width / 2], [length / 2, -width / 2], [apex * length / 2, width / 2]])
    else:  # k vertices on an ellipse, regularly spaced with jitter, so always in convex position
        k = draw(st.integers(3, 12))
        jitter = np.array(draw(st.lists(st.floats(-0.4, 0.4), min_size=k, max_size=k)))
        angles = 2 * np.pi * (np.arange(k) + jitter) / k
        pts = np.column_stack((length / 2 * np.cos(angles), width / 2 * np.sin(angles)))
    theta = draw(st.floats(0.0, 2 * np.pi))
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    offset = scale * np.array(draw(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))))
    return pts @ rot.T + offset


def inradius_bound(area: np.ndarray) -> float:
    """A lower bound of the inradius: the vertex mean's distance to the nearest edge line."""
    normals, offsets = convex_polygon_halfplanes(area)
    return float((offsets - normals @ area.mean(axis=0)).min())


def thesis_wind_bound(area: np.ndarray) -> float:
    """The largest speed of the thesis field 0.05 (x + y) + 0.1 over the area (at a vertex)."""
    return float(np.abs(0.05 * area.sum(axis=1) + 0.1).max())


@st.composite
def winds(draw, area: np.ndarray, v_ref: float) -> WindConfig:
    """Any wind setting. A uniform wind and the uncertainty floor are drawn relative to the
    slowest swarm's v_max (``v_ref``); the thesis field is what it is (fast at 1e4)."""
    field = draw(st.sampled_from(["none", "uniform", "thesis"]))
    kwargs = dict(
        field=field,
        error=draw(st.sampled_from(["uniform", "boundary", "adversarial"])),
        along=draw(st.sampled_from([0.0, 0.025, 0.3])),   # 0: an ellipse degenerate to a segment
        across=draw(st.sampled_from([0.0, 0.01, 0.3])),
        bias_fraction=draw(st.sampled_from([0.0, 0.01, 0.1])),
        bias_mix=draw(st.floats(0.0, 1.0)),
        uncertainty_floor=draw(st.sampled_from([0.0, 1e-3 * v_ref, 0.05 * v_ref])),
    )
    if field == "uniform":
        speed = v_ref * draw(log_uniform(-3.0, 0.3))
        angle = draw(st.floats(0.0, 2 * np.pi))
        kwargs["velocity"] = (speed * math.cos(angle), speed * math.sin(angle))
    return WindConfig(**kwargs)


def wind_speed_bound(wind: WindConfig, area: np.ndarray) -> float:
    """An upper bound of ||v_hat|| over the area: the wind plus its largest error."""
    speed = {"none": 0.0, "uniform": float(np.hypot(*wind.velocity)), "thesis": thesis_wind_bound(area)}[wind.field]
    return speed * (1 + max(wind.along, wind.across)) + wind.uncertainty_floor


@st.composite
def worlds(draw) -> EnvConfig:
    scale = draw(st.one_of(st.sampled_from([1e-3, 1.0, 1e4]), log_uniform(-3.0, 4.0)))
    area = draw(convex_areas(scale))
    n_swarms = draw(st.integers(1, 5))
    counts = [draw(st.integers(1, 20)) for _ in range(n_swarms)]
    n = sum(counts)
    speeds = [scale * draw(log_uniform(-3.0, 0.0)) for _ in counts]
    wind = draw(winds(area, min(speeds)))
    gust = wind_speed_bound(wind, area)
    # Room for everyone: a packing fraction of at most 2 to 25 % and a disc well inside the area.
    packing = draw(st.sampled_from([0.02, 0.1, 0.25]))
    r_cap = min(0.3 * inradius_bound(area), math.sqrt(packing * polygon_area(area) / (n * math.pi)))
    swarms = []
    for m, v_max in zip(counts, speeds):
        r = r_cap * draw(st.one_of(st.just(1.0), log_uniform(-3.0, 0.0)))
        radius = r if draw(st.booleans()) else tuple(float(r * f) for f in draw(
            st.lists(st.floats(0.1, 1.0), min_size=m, max_size=m)))
        # Mostly a thrust that can beat the wind (the guarantee can hold), sometimes one that
        # cannot (saturated steps: no guarantee, but still no crash and no escape).
        thrust_kind = draw(st.sampled_from(["strong", "strong", "strong", "speed", "random"]))
        if thrust_kind == "strong":
            thrust = v_max + 1.2 * gust + 0.01 * v_max
        elif thrust_kind == "speed":
            thrust = None
        else:
            thrust = v_max * draw(log_uniform(-1.0, 1.0))
        swarms.append(SwarmConfig(
            n_agents=m, radius=radius, max_speed=v_max, max_thrust=thrust,
            coverage_weight=draw(st.sampled_from([0.0, 1.0, 3.0])), energy_weight=draw(st.sampled_from([0.1, 1.0])),
        ))
    density = None
    if draw(st.booleans()):
        centre = area.mean(axis=0)
        density = GaussianMixtureDensity([1.0], [centre], [np.eye(2) * (scale * draw(st.floats(0.1, 3.0))) ** 2],
                                         base=draw(st.sampled_from([0.0, 0.1])))
    return EnvConfig(
        area=tuple(map(tuple, area)),
        swarms=tuple(swarms),
        wind=wind,
        density=density,
        dt=draw(st.sampled_from([1e-3, 0.01, 0.05])),
        max_cycles=draw(st.integers(1, MAX_CYCLES)),
        reward=RewardConfig(kind=draw(st.sampled_from(["energy", "swarm_cost"]))),
        observation=ObservationConfig(n_neighbors=draw(st.one_of(st.none(), st.integers(0, 10)))),
        name="fuzz",
    )


ACTION_KINDS = ["random", "random", "random", "attack", "attack", "zero", "corners", "huge", "nan", "inf", "shape", "unknown"]
INVALID = {"nan", "inf", "shape", "unknown"}


def make_actions(kind: str, rng: np.random.Generator, env) -> dict:
    agents = env.agents
    u_max = env.unwrapped.max_thrusts
    if kind == "zero":
        return {a: np.zeros(2, np.float32) for a in agents}
    if kind == "corners":
        signs = rng.choice([-1.0, 1.0], size=(len(agents), 2))
        return {a: (signs[i] * u_max[i]).astype(np.float32) for i, a in enumerate(agents)}
    if kind == "attack":  # full thrust at the nearest other agent, against the wind estimate
        world = env.unwrapped.world
        p = world.positions
        d = p[None] - p[:, None]
        dist = np.linalg.norm(d, axis=-1)
        np.fill_diagonal(dist, np.inf)
        if len(p) > 1:
            j = dist.argmin(axis=1)
            heading = d[np.arange(len(p)), j] / np.maximum(dist[np.arange(len(p)), j], 1e-300)[:, None]
        else:
            heading = np.tile([1.0, 0.0], (1, 1))
        u = heading * world.max_speeds[:, None] - world.wind_estimates
        return {a: u[i] for i, a in enumerate(agents)}
    if kind == "huge":
        mags = 10.0 ** rng.uniform(3, 300, size=(len(agents), 1))
        return {a: rng.choice([-1.0, 1.0], size=2) * mags[i] for i, a in enumerate(agents)}
    actions = {a: env.action_space(a).sample() for a in agents}
    if kind in INVALID:
        victim = agents[int(rng.integers(len(agents)))]
        if kind == "nan":
            actions[victim] = np.array([np.nan, 0.0])
        elif kind == "inf":
            actions[victim] = np.array([0.0, -np.inf])
        elif kind == "shape":
            actions[victim] = np.zeros(3)
        else:
            actions["swarm99_0"] = np.zeros(2)
    return actions


# ---------------------------------------------------------------------------- invariants


def _finite_numbers(value, path=""):
    """Yield (path, number) for every number inside an info dict."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _finite_numbers(v, f"{path}.{k}")
    elif isinstance(value, np.ndarray):
        for j, x in enumerate(value.ravel().tolist()):
            yield f"{path}[{j}]", x
    elif isinstance(value, (bool, np.bool_)):
        return
    elif isinstance(value, (int, float, np.integer, np.floating)):
        yield path, float(value)


def check_outputs(env, observations, rewards, infos, tol):
    base = env.unwrapped
    n = base.n_agents
    for a in base.possible_agents:
        obs = observations[a]
        assert np.all(np.isfinite(obs)), f"{a}: non-finite observation {obs}"
        assert env.observation_space(a).contains(obs), f"{a}: observation outside its Box"
        if rewards is not None:
            assert math.isfinite(rewards[a]), f"{a}: reward {rewards[a]}"
        for path, x in _finite_numbers(infos[a]):
            if path == ".min_separation" and n == 1:
                assert x == math.inf  # documented: no other agent
            else:
                assert math.isfinite(x), f"{a}: info {path} = {x}"
    world = base.world
    excess = (world.area_normals @ world.positions.T - world.area_offsets[:, None]).max()
    assert excess <= tol, f"an agent left the area by {excess:.3g} (tolerance {tol:.3g})"


def in_contact(world) -> np.ndarray:
    p, r = world.positions, world.radii
    gaps = np.linalg.norm(p[:, None] - p[None], axis=-1) - (r[:, None] + r[None])
    np.fill_diagonal(gaps, np.inf)
    return gaps <= 0


def run_episode(config: EnvConfig, seed: int, kinds: list[str], action_seed: int) -> dict:
    """Build, reset and step one shielded env through ``kinds``, checking every invariant;
    returns counts for notes."""
    env = OrcaShield(msc.parallel_env(config=config))
    world = env.unwrapped.world
    extent = float(np.ptp(world.area, axis=0).max())
    tol = 1e-9 * max(extent, float(np.abs(world.area).max()))
    rng = np.random.default_rng(action_seed)
    env.action_space(env.possible_agents[0]).seed(action_seed)
    for a in env.possible_agents:
        env.action_space(a).seed(int(rng.integers(2**31)))
    observations, infos = env.reset(seed=seed)
    check_outputs(env, observations, None, infos, tol)
    counts = dict(steps=0, rejected=0, held=0, onsets=0, resets=0)
    for kind in kinds:
        if not env.agents:  # truncated: a step now is an error, then auto-reset
            with pytest.raises(RuntimeError, match="finished episode"):
                env.step({a: np.zeros(2) for a in env.possible_agents})
            observations, infos = env.reset(seed=int(rng.integers(2**31)))
            check_outputs(env, observations, None, infos, tol)
            counts["resets"] += 1
        actions = make_actions(kind, rng, env)
        if kind in INVALID:
            before = (world.positions.copy(), world.num_steps, env.shield_metrics["steps"])
            with pytest.raises(ValueError, match="action|agent"):
                env.step(actions)
            assert np.array_equal(world.positions, before[0]) and world.num_steps == before[1]
            assert env.shield_metrics["steps"] == before[2]
            counts["rejected"] += 1
            continue
        touching = in_contact(world)
        observations, rewards, _, _, infos = env.step(actions)
        counts["steps"] += 1
        check_outputs(env, observations, rewards, infos, tol)
        agents = env.possible_agents
        holds = [infos[a]["shield"]["guarantee_holds"] for a in agents]
        assert len(set(holds)) == 1, "guarantee_holds is one verdict for the whole step"
        onsets = np.array([infos[a]["collision_onsets"] for a in agents])
        collided = np.array([infos[a]["collision"] for a in agents])
        assert np.all(collided[onsets > 0]), "an onset is a collision"
        counts["onsets"] += int(onsets.sum())
        if holds[0]:
            counts["held"] += 1
            hit = [a for a, k in zip(agents, onsets) if k > 0]
            assert not hit, f"contact onset of {hit} in a step whose guarantee held"
            # A collision in a covered step can only be a contact that already existed.
            stuck = [a for i, a in enumerate(agents) if collided[i] and not touching[i].any()]
            assert not stuck, f"{stuck} collided from apart in a step whose guarantee held"
    env.close()
    return counts


@given(
    config=worlds(),
    seed=st.integers(0, 2**32 - 1),
    kinds=st.integers(1, 2 * MAX_CYCLES).flatmap(
        lambda k: st.lists(st.sampled_from(ACTION_KINDS), min_size=k, max_size=k)),
    action_seed=st.integers(0, 2**32 - 1),
)
@budget(150)
def test_fuzz_shielded_env_invariants(config, seed, kinds, action_seed):
    counts = run_episode(config, seed, kinds, action_seed)
    note(f"counts: {counts}")
    if LOG:
        extent = float(np.ptp(np.array(config.area), axis=0).max())
        with open(LOG, "a") as f:
            f.write(json.dumps(dict(counts, agents=config.n_agents, swarms=config.n_swarms, extent=extent,
                                    wind=config.wind.field, error=config.wind.error)) + "\n")
    assert counts["steps"] + counts["rejected"] == len(kinds)


# ---------------------------------------------------------------------------- invalid configs


def _valid_base() -> dict:
    return dict(
        area=((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)),
        swarms=(SwarmConfig(n_agents=2, radius=0.1),),
    )


# (what is broken, a function of a drawn number -> kwargs of EnvConfig, words the message must hold)
BROKEN = [
    ("negative radius", lambda x: dict(swarms=(SwarmConfig(n_agents=2, radius=-abs(x) - 1e-9),)), "radius"),
    ("nan radius", lambda x: dict(swarms=(SwarmConfig(n_agents=2, radius=math.nan),)), "radius"),
    ("zero max_speed", lambda x: dict(swarms=(SwarmConfig(n_agents=2, max_speed=0.0),)), "max_speed"),
    ("inf max_speed", lambda x: dict(swarms=(SwarmConfig(n_agents=2, max_speed=math.inf),)), "max_speed"),
    ("negative thrust", lambda x: dict(swarms=(SwarmConfig(n_agents=2, max_thrust=-abs(x) - 1e-9),)), "max_thrust"),
    ("no agents", lambda x: dict(swarms=(SwarmConfig(n_agents=0),)), "n_agents"),
    ("no swarms", lambda x: dict(swarms=()), "swarms"),
    ("non-convex area", lambda x: dict(area=((0, 0), (4, 0), (2, 0.5 + abs(x) % 1), (4, 3), (0, 3))), "not convex"),
    ("collinear area", lambda x: dict(area=((0, 0), (1 + abs(x), 0), (2 + 2 * abs(x), 0))), "area"),
    ("nan area", lambda x: dict(area=((0, 0), (4, math.nan), (4, 3))), "finite"),
    ("zero dt", lambda x: dict(dt=0.0), "dt"),
    ("negative dt", lambda x: dict(dt=-abs(x) - 1e-9), "dt"),
    ("zero max_cycles", lambda x: dict(max_cycles=0), "max_cycles"),
    ("start outside", lambda x: dict(swarms=(SwarmConfig(n_agents=1, starts=((5.0 + abs(x), 1.0),)),)), "outside"),
    ("overlapping starts", lambda x: dict(swarms=(SwarmConfig(n_agents=2, radius=0.5, starts=((1.0, 1.0), (1.0 + abs(x) % 0.9, 1.0))),)), "overlap"),
    ("start on the wall", lambda x: dict(swarms=(SwarmConfig(n_agents=1, radius=0.5, starts=((0.1 + abs(x) % 0.3, 1.5),)),)), "boundary"),
    ("unknown wind", lambda x: dict(wind=WindConfig(field="gale")), "WindConfig.field"),
    ("unknown error", lambda x: dict(wind=WindConfig(error="gaussian")), "WindConfig.error"),
    ("negative along", lambda x: dict(wind=WindConfig(along=-abs(x) - 1e-9)), "along"),
    ("bias_mix > 1", lambda x: dict(wind=WindConfig(bias_mix=1.0 + abs(x) + 1e-9)), "bias_mix"),
    ("nan velocity", lambda x: dict(wind=WindConfig(field="uniform", velocity=(math.nan, x))), "velocity"),
]


@pytest.mark.parametrize("what, broken, words", BROKEN, ids=[b[0] for b in BROKEN])
@given(x=st.floats(-1e3, 1e3, allow_nan=False))
@budget(3)
def test_fuzz_invalid_configs_raise_informative_value_errors(what, broken, words, x):
    with pytest.raises(ValueError) as err:
        kwargs = _valid_base()
        kwargs.update(broken(x))
        msc.parallel_env(config=EnvConfig(**kwargs))
    message = str(err.value)
    assert words in message, f"{what}: message {message!r} does not name {words!r}"
    assert len(message) > 30, f"{what}: message {message!r} is too short to say what is allowed"


@pytest.mark.parametrize("thing", [object(), None, 3, "thesis", msc.raw_env()], ids=["object", "None", "int", "str", "aec"])
def test_shield_of_something_that_is_no_parallel_env_is_a_value_error(thing):
    """Before: ``OrcaShield(object())`` raised AttributeError ('object' has no 'unwrapped'), and
    ``OrcaShield(msc.raw_env())`` was accepted and failed at reset with a TypeError."""
    with pytest.raises(ValueError, match="OrcaShield wraps a multiswarm_coverage_v0 env"):
        OrcaShield(thing)


# ---------------------------------------------------------------------------- huge actions


@given(magnitude=log_uniform(155.0, 307.0), angle=st.floats(0.0, 2 * np.pi))
@budget(5)
def test_huge_action_is_clipped_onto_the_disc_in_its_direction(magnitude, angle):
    """Above ~1.3e154 ||u||^2 overflows; the clip scales the row down first (it once returned
    the zero command for a huge action in direction d instead of u_max d)."""
    d = np.array([math.cos(angle), math.sin(angle)])
    clipped, was = clip_to_disc((magnitude * d)[None], np.array([2.0]))
    assert was[0]
    np.testing.assert_allclose(clipped[0], 2.0 * d, rtol=1e-12, atol=1e-12)


@given(magnitude=log_uniform(0.5, 150.0), angle=st.floats(0.0, 2 * np.pi))
@budget(10)
def test_large_action_is_clipped_onto_the_disc_in_its_direction(magnitude, angle):
    """Below the overflow, the clip keeps the direction exactly."""
    d = np.array([math.cos(angle), math.sin(angle)])
    clipped, was = clip_to_disc((magnitude * 2.0 * d)[None], np.array([2.0]))
    assert was[0]
    np.testing.assert_allclose(clipped[0], 2.0 * d, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------- determinism


@given(config=worlds(), seed=st.integers(0, 2**32 - 1), action_seed=st.integers(0, 2**32 - 1))
@budget(8)
def test_fuzz_same_seed_same_episode_bit_for_bit(config, seed, action_seed):
    def episode():
        env = OrcaShield(msc.parallel_env(config=config))
        rng = np.random.default_rng(action_seed)
        env.reset(seed=seed)
        trace = []
        for _ in range(min(config.max_cycles, 10)):
            u = rng.uniform(-1.5, 1.5, (env.unwrapped.n_agents, 2)) * env.unwrapped.max_thrusts[:, None]
            obs, rew, *_ = env.step(dict(zip(env.possible_agents, u)))
            trace.append((env.unwrapped.positions.copy(), np.stack(list(obs.values())), np.array(list(rew.values()))))
        return trace

    first, second = episode(), episode()
    for a, b in zip(first, second):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)
