"""Compiled loops over a batch of worlds: the step of :class:`~swarm_cov_env.world.SwarmWorld`
and of :class:`~swarm_cov_env.wrappers.OrcaShield`, world by world in one call (thesis
sections 2.1-2.6, 4.1-4.3).

Each loop calls the package's own kernels on each world's rows (the actuator clip, the ORCA
first pass :func:`swarm_cov_env.orca.driver._core_with_errors`, the contact check, the Voronoi moments,
the wind and its measurement error, the observation rows), in the order ``SwarmWorld.step``
and ``OrcaShield.step`` call them, so that world b of a batch computes bit for bit what one
world computes. Pure functions on arrays: the state comes in as (B, ...) arrays and is
updated in place; nothing is kept between calls. State of world b is row b of every array.

Randomness: every world's ``numpy.random.Generator`` is a PCG64 (Gymnasium's
``seeding.np_random``), whose 128-bit state the loops advance themselves
(:func:`pcg64_next_double`), exactly as ``Generator.random`` does; the state is two
(hi, lo) pairs of uint64 per world, ``(state_hi, state_lo, inc_hi, inc_lo)``.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from swarm_cov_env.collisions import update_contacts
from swarm_cov_env.coverage import _clip_to_disc, energy_criterion_rates, shielded_commands_into
from swarm_cov_env.geometry.polygon import _project_unchecked
from swarm_cov_env.geometry.voronoi import _moments_core
from swarm_cov_env.observations import observation_rows
from swarm_cov_env.orca.driver import _core_with_errors
from swarm_cov_env.orca.repair import COMPILED_MAX_VARIABLES, repair_clusters
from swarm_cov_env.wind import (
    _adversarial_unchecked,
    _combine,
    _nearest_other_unchecked,
    _thesis_wind_unchecked,
    _uncertainty_ellipses_unchecked,
)

__all__ = [
    "pcg64_next_double",
    "pcg64_pack",
    "pcg64_unpack",
    "halfplane_values",
    "shield_first_pass",
    "shield_step",
    "shielded_world_step",
    "bit_generator_addresses",
    "STEP_TAKEN",
    "STEP_DEFERRED",
    "STEP_NOT_FINITE",
    "pack_shielded_step",
    "world_step",
    "observe",
    "WIND_NONE",
    "WIND_UNIFORM",
    "WIND_THESIS",
    "ERROR_UNIFORM",
    "ERROR_BOUNDARY",
    "ERROR_ADVERSARIAL",
    "REWARD_ENERGY",
    "REWARD_SWARM_COST",
    "REWARD_COVERAGE_PROGRESS",
    "REWARD_KINDS",
    "DOT_PLAIN",
    "advance_world",
    "advance_and_measure",
    "STEP_OUT_PAIRS",
    "STEP_OUT_VALUES",
    "STEP_OUT_FLAGS",
    "wind_arguments",
    "density_arguments",
    "probe_dot_mode",
    "DOT_FMA_SECOND",
    "DOT_FMA_FIRST",
]

WIND_NONE, WIND_UNIFORM, WIND_THESIS = 0, 1, 2
ERROR_UNIFORM, ERROR_BOUNDARY, ERROR_ADVERSARIAL = 0, 1, 2
REWARD_ENERGY, REWARD_SWARM_COST, REWARD_COVERAGE_PROGRESS = 0, 1, 2
#: How ``normals @ points.T`` rounds ``n0 x + n1 y`` on this machine's BLAS: two roundings
#: (plain), or one fused multiply-add over the second or the first product.
DOT_PLAIN, DOT_FMA_SECOND, DOT_FMA_FIRST = 0, 1, 2

# ------------------------------------------------------------------------------ the cache

#: The modules whose compiled kernels the batched loops call: numba's cache checks only the
#: source of the cached function's own file, so the loops' cache is keyed by all of them.
_KERNEL_SOURCES = ("batch_kernels.py", "collisions.py", "coverage.py", "observations.py", "wind.py", "geometry",
                   "orca")


def _install_cache_locator() -> bool:
    """Cache this module's loops keyed by the sources of every kernel they call; False (no
    cache) where numba's cache machinery differs from the version this was written for.

    Two locators go in front of numba's own, used for this file only: the package's
    ``__pycache__`` (or ``NUMBA_CACHE_DIR``), and where that is not writable the user's cache
    directory, so that numba's default locators, keyed by this file alone, never cache it.
    """
    try:
        from numba.core import caching, config
    except ImportError:  # pragma: no cover - numba without the caching module
        return False
    bases = [getattr(caching, name, None) for name in ("InTreeCacheLocator", "UserWideCacheLocator")]
    impl = getattr(caching, "CacheImpl", None)
    if None in bases or not isinstance(getattr(impl, "_locator_classes", None), list):  # pragma: no cover
        return False
    package = Path(__file__).resolve().parent
    this_file = str(Path(__file__).resolve())

    def stamp():
        digest = hashlib.sha256()
        for name in _KERNEL_SOURCES:
            path = package / name
            for source in sorted(path.glob("*.py")) if path.is_dir() else [path]:
                digest.update(source.name.encode())
                digest.update(source.read_bytes())
        return digest.hexdigest()

    def keyed_by_kernel_sources(base):
        class Locator(base):
            def __init__(self, py_func, py_file):
                super().__init__(py_func, py_file)
                if config.CACHE_DIR:
                    self._cache_path = os.path.join(config.CACHE_DIR, self.get_suitable_cache_subpath(py_file))

            def get_source_stamp(self):
                return stamp()

            @classmethod
            def from_function(cls, py_func, py_file):
                if str(Path(py_file).resolve()) != this_file:
                    return None
                return super().from_function(py_func, py_file)

        Locator.__name__ = Locator.__qualname__ = f"KernelSources{base.__name__}"
        return Locator

    for base in reversed(bases):
        impl._locator_classes.insert(0, keyed_by_kernel_sources(base))
    return True


_CACHE = _install_cache_locator()

# ------------------------------------------------------------------------------ PCG64

_MULT_HI = np.uint64(2549297995355413924)  # PCG's default 128-bit multiplier
_MULT_LO = np.uint64(4865540595714422341)
_MASK32 = np.uint64(0xFFFFFFFF)
_U32 = np.uint64(32)
_U11 = np.uint64(11)
_U58 = np.uint64(58)
_U63 = np.uint64(63)
_U64 = np.uint64(64)
_ONE = np.uint64(1)
_ZERO = np.uint64(0)
_INV_2_53 = 1.0 / 9007199254740992.0
_MASK64 = (1 << 64) - 1


@njit(cache=True, inline="always")
def _mul_hi64(a, b):  # pragma: no cover - jitted
    """The high 64 bits of the 128-bit product of two uint64."""
    a_lo = a & _MASK32
    a_hi = a >> _U32
    b_lo = b & _MASK32
    b_hi = b >> _U32
    p0 = a_lo * b_lo
    p1 = a_lo * b_hi
    p2 = a_hi * b_lo
    mid = (p0 >> _U32) + (p1 & _MASK32) + (p2 & _MASK32)
    return a_hi * b_hi + (p1 >> _U32) + (p2 >> _U32) + (mid >> _U32)


@njit(cache=True)
def pcg64_next_double(state, b):  # pragma: no cover - jitted
    """World b's next double in [0, 1), advancing ``state[b]`` ((B, 4) uint64) in place.

    numpy's PCG64 (XSL-RR output of a 128-bit LCG, step first) and its ``next_double``
    ``(next64 >> 11) * 2**-53``: the same values, in the same order, as ``Generator.random``.
    """
    s_hi = state[b, 0]
    s_lo = state[b, 1]
    lo = s_lo * _MULT_LO
    hi = _mul_hi64(s_lo, _MULT_LO) + s_lo * _MULT_HI + s_hi * _MULT_LO
    new_lo = lo + state[b, 3]
    carry = _ONE if new_lo < lo else _ZERO
    new_hi = hi + state[b, 2] + carry
    state[b, 0] = new_hi
    state[b, 1] = new_lo
    x = new_hi ^ new_lo
    rot = new_hi >> _U58
    out = (x >> rot) | (x << ((_U64 - rot) & _U63))
    return np.float64(out >> _U11) * _INV_2_53


def pcg64_pack(generator: np.random.Generator) -> tuple[int, int, int, int]:
    """(state_hi, state_lo, inc_hi, inc_lo) of a PCG64 generator, or a ValueError."""
    state = generator.bit_generator.state
    if state.get("bit_generator") != "PCG64":
        raise ValueError(f"the batched worlds need PCG64 generators, got {state.get('bit_generator')!r}")
    s, inc = state["state"]["state"], state["state"]["inc"]
    return s >> 64, s & _MASK64, inc >> 64, inc & _MASK64


def pcg64_unpack(generator: np.random.Generator, row) -> None:
    """Set a PCG64 generator's 128-bit state from a packed row (its buffered uint32 stays)."""
    state = generator.bit_generator.state
    hi, lo, inc_hi, inc_lo = (int(v) for v in row)
    state["state"] = {"state": (hi << 64) | lo, "inc": (inc_hi << 64) | inc_lo}
    generator.bit_generator.state = state


@intrinsic
def _next_double_at(typingctx, function, state):  # pragma: no cover - compiled
    """``next_double(state)`` of a numpy bit generator, both given as addresses (its
    ``ctypes.next_double`` cast to an integer and its ``ctypes.state_address``): a ctypes
    function object as a compiled call's argument costs about 1 us of type checking, an integer
    0.07 us."""
    sig = types.float64(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        address, state_address = args
        byte_pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.DoubleType(), [byte_pointer])
        return builder.call(builder.inttoptr(address, kind.as_pointer()), [builder.inttoptr(state_address, byte_pointer)])

    return sig, codegen


def bit_generator_addresses(bit_generator) -> tuple[int, int]:
    """(next_double, state) of a numpy bit generator as the integers the compiled step's
    draws take (:func:`shielded_world_step`); valid while ``bit_generator`` lives."""
    import ctypes

    handles = bit_generator.ctypes
    return ctypes.cast(handles.next_double, ctypes.c_void_p).value, handles.state_address


# ------------------------------------------------------------------------------ the wall test


@intrinsic
def _fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """a * b + c with one rounding (LLVM's llvm.fma.f64)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [double], ir.FunctionType(double, [double] * 3))
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True, inline="always")
def _halfplane_value(n0, n1, x, y, dot_mode):  # pragma: no cover - jitted
    """``n0 x + n1 y`` rounded as ``dot_mode`` says (see :data:`DOT_PLAIN`)."""
    if dot_mode == DOT_FMA_SECOND:
        return _fma(n1, y, n0 * x)
    if dot_mode == DOT_FMA_FIRST:
        return _fma(n0, x, n1 * y)
    return n0 * x + n1 * y


@njit(cache=True)
def halfplane_values(normals, points, dot_mode):  # pragma: no cover - jitted
    """(k, m) ``normals @ points.T`` rounded as ``dot_mode`` says (for the BLAS probe)."""
    out = np.empty((normals.shape[0], points.shape[0]))
    for e in range(normals.shape[0]):
        for i in range(points.shape[0]):
            out[e, i] = _halfplane_value(normals[e, 0], normals[e, 1], points[i, 0], points[i, 1], dot_mode)
    return out


_DOT_MODES: dict = {}  # (area normals bytes, n) -> the BLAS rounding of normals @ points.T


def probe_dot_mode(normals: np.ndarray, n: int, low: np.ndarray, high: np.ndarray) -> int | None:
    """How ``normals @ points.T`` rounds on this machine's BLAS for (n, 2) points, or None.

    The env's wall test (:func:`swarm_cov_env.geometry.onto_convex_polygon`) finds the centres
    carried out of the area with that product; BLAS kernels use a fused multiply-add or not,
    so the compiled physics (:func:`advance_world`, the batched loops) reproduces whichever
    this BLAS uses (:data:`DOT_PLAIN`), found by comparing on random points around the area
    (cached per area and n). None: no mode reproduces it on every probe.
    """
    key = (normals.tobytes(), int(n))
    if key not in _DOT_MODES:
        rng = np.random.default_rng(0)
        extent = high - low
        modes = [DOT_PLAIN, DOT_FMA_SECOND, DOT_FMA_FIRST]
        for _ in range(200):
            points = rng.uniform(low - 0.1 * extent, high + 0.1 * extent, size=(n, 2))
            reference = normals @ points.T
            modes = [m for m in modes if np.array_equal(halfplane_values(normals, points, m), reference)]
            if not modes:
                break
        _DOT_MODES[key] = modes[0] if modes else None
    return _DOT_MODES[key]


# ------------------------------------------------------------------------------ shield


@njit(cache=True, inline="always")
def _through_actions(commands, action_scales):  # pragma: no cover - jitted
    """The shield's commands through the env's normalised actions, in place: the shield hands
    the env ``u / u_max``, the env multiplies back, ``(u / u_max) u_max`` (not always u)."""
    for i in range(commands.shape[0]):
        commands[i, 0] = (commands[i, 0] / action_scales[i]) * action_scales[i]
        commands[i, 1] = (commands[i, 1] / action_scales[i]) * action_scales[i]


@njit(cache=True)
def _commands_from_actions(actions, action_scales, normalized):  # pragma: no cover - jitted
    """The env's ``commands_from_actions``: ``a * u_max`` row by row, or the actions (a copy)."""
    out = actions.copy()
    if normalized:
        for i in range(actions.shape[0]):
            out[i, 0] = actions[i, 0] * action_scales[i]
            out[i, 1] = actions[i, 1] * action_scales[i]
    return out


@njit(cache=_CACHE)
def shield_first_pass(active, actions, action_scales, normalized, positions, wind_estimates, uncertainty, radii,
                      max_speeds, max_thrusts, calm, area_n, area_b, poly_n, apothem, tau, dt, radius_margin,
                      safety_buffer, search,
                      neighbor_dist, max_neighbors, joint_repair, position_bounds, plan_radii,
                      extra_velocity_errors,
                      u_prop, proposal_clipped, v_prop, v_pref, velocities, fallback, saturated, max_violation,
                      n_neighbors, dropped, n_dropped, repaired, needs_repair):  # pragma: no cover - jitted
    """OrcaShield.step up to the ORCA first pass, for every active world b.

    Per world: the proposal's command (``a * u_max`` row by row when ``normalized``, else the
    action itself), clipped onto the actuator disc (proposal_clipped), v_prop = u_prop +
    v_hat, v_pref = v_prop scaled onto the speed disc, then the per-agent LP
    (:func:`swarm_cov_env.orca.driver._core_with_errors`, ``"proposed"`` mode; with position
    errors on the estimates ``positions``, with ``plan_radii = r + rho``, the bounds rho and the
    extra velocity errors delta, as ``safe_velocities`` calls it; plan_radii = r and the other
    two empty without). Writes u_prop, v_prop,
    v_pref (B, n, 2), the LP's velocities, fallback, saturated, max_violation, n_neighbors,
    dropped (per agent: pairs it ignored) and n_dropped (B,).

    With ``joint_repair``, where an agent's LP was infeasible or saturated, the world's clusters
    are repaired here too (:func:`swarm_cov_env.orca.repair.repair_clusters`, the compiled
    solver): velocities, fallback (``fallback & ~repaired``) and ``repaired`` (B, n) are then
    ``safe_velocities(..., joint_repair=True)``'s, bit for bit. ``needs_repair[b]`` is set where
    a cluster was too large or uncertain for the compiled solver: world b's outputs are then the
    first pass's, and the caller repairs it with :func:`swarm_cov_env.orca._repaired_jointly`
    (Clarabel for that cluster).
    """
    no_ellipses = np.zeros((0, 2, 2))
    for b in range(actions.shape[0]):
        if not active[b]:
            continue
        S = no_ellipses if calm else uncertainty[b]
        n_dropped[b], needs_repair[b] = _first_pass_world(
            actions[b], action_scales, normalized, positions[b], wind_estimates[b], S,
            radii, max_speeds, max_thrusts, area_n, area_b, poly_n, apothem, tau, dt, radius_margin, safety_buffer,
            search, neighbor_dist, max_neighbors, joint_repair, position_bounds, plan_radii, extra_velocity_errors,
            u_prop[b], proposal_clipped[b], v_prop[b], v_pref[b], velocities[b], fallback[b], saturated[b],
            max_violation[b], n_neighbors[b], dropped[b], repaired[b])


@njit(cache=_CACHE)
def shield_step(actions, action_scales, normalized, positions, wind_estimates, S, radii, max_speeds, max_thrusts,
                area_n, area_b, poly_n, apothem, tau, dt, radius_margin, safety_buffer, search, neighbor_dist,
                max_neighbors, joint_repair, position_bounds, plan_radii, extra_velocity_errors, u_prop,
                proposal_clipped, v_prop, v_pref, velocities, fallback, saturated, max_violation, n_neighbors, dropped,
                repaired, u_new, changed, correction):  # pragma: no cover - jitted
    """OrcaShield's step for one world, up to the commands it hands the env: the first pass with
    the joint repair (:func:`shield_first_pass`'s, for (n, ...) arrays; S empty in a calm
    world), then Algorithm 2, line 23 (:func:`~swarm_cov_env.coverage.shielded_commands_into`):
    ``u_new``, ``changed`` and ``correction`` (n,).

    Returns (deferred, n_dropped, and the counts of changed, proposal_clipped, fallback,
    saturated and repaired agents). Where ``deferred`` (a cluster too large or uncertain for the
    compiled solver) the outputs are the first pass's and ``u_new``, ``changed``,
    ``correction`` and the counts are unwritten: the caller repairs and finishes in Python.
    """
    n_dropped, deferred = _first_pass_world(
        actions, action_scales, normalized, positions, wind_estimates, S, radii, max_speeds, max_thrusts, area_n,
        area_b, poly_n, apothem, tau, dt, radius_margin, safety_buffer, search, neighbor_dist, max_neighbors,
        joint_repair, position_bounds, plan_radii, extra_velocity_errors, u_prop, proposal_clipped, v_prop, v_pref,
        velocities, fallback, saturated, max_violation, n_neighbors, dropped, repaired)
    if deferred:
        return True, n_dropped, 0, 0, 0, 0, 0
    n_changed, n_clipped, n_fallback, n_saturated, n_repaired = _commands_and_counts(
        u_prop, v_prop, velocities, wind_estimates, u_new, changed, correction, proposal_clipped, fallback, saturated,
        repaired)
    return False, n_dropped, n_changed, n_clipped, n_fallback, n_saturated, n_repaired


@njit(cache=_CACHE, inline="always")
def _commands_and_counts(u_prop, v_prop, velocities, wind_estimates, u_new, changed, correction, proposal_clipped,
                         fallback, saturated, repaired):  # pragma: no cover - jitted
    """Algorithm 2, line 23 (:func:`~swarm_cov_env.coverage.shielded_commands_into`) and the
    step's counts of changed, proposal_clipped, fallback, saturated and repaired agents.
    Inlined into its callers: each call level of compiled code costs the cold start seconds."""
    shielded_commands_into(u_prop, v_prop, velocities, wind_estimates, u_new, changed, correction)
    n_changed = n_clipped = n_fallback = n_saturated = n_repaired = 0
    for i in range(u_prop.shape[0]):
        n_changed += changed[i]
        n_clipped += proposal_clipped[i]
        n_fallback += fallback[i]
        n_saturated += saturated[i]
        n_repaired += repaired[i]
    return n_changed, n_clipped, n_fallback, n_saturated, n_repaired


def pack_shielded_step(action_scales, normalized, max_speeds, area_n, area_b, poly_n, apothem, tau, radius_margin,
                       safety_buffer, search, neighbor_dist, max_neighbors, joint_repair, physics, wind, draws,
                       n_neighbors, obs_offsets, reward) -> tuple[np.ndarray, np.ndarray]:
    """The constants of :func:`shielded_world_step` packed into one float64 and one int64
    array (fixed_f, fixed_i): a call's cost at 8 agents is mostly its arguments' checks, about
    0.1 us each, and these are about fifty. The shield's (``OrcaShield._compiled``'s), the world's
    ``physics`` and ``wind`` (:func:`advance_and_measure`), whether the step draws the wind
    error's uniforms (``SwarmWorld._compiled``'s ``draws``), the observation layout and the
    env's reward (kind (:data:`REWARD_KINDS`), scale, collision penalty, coverage weights s and
    energy weights r_e per agent); the kernel takes the arrays back out as views, in the layout
    of :func:`_unpack_shielded_step`."""
    max_thrusts, dt, area, area_normals, area_offsets, dot_mode, radii, swarm_ids, n_swarms, density = physics
    d_kind, d_means, d_prec, d_scales, d_base, d_bary, d_w = density
    field, wind_velocity, along, across, floor, error_mode, mix = wind
    r_kind, r_scale, r_penalty, coverage_weights, energy_weights = reward
    n = radii.shape[0]
    parts = [action_scales, max_speeds, max_thrusts, radii, area_n, area_b, poly_n, area, area_normals, area_offsets,
             wind_velocity, d_means, d_prec, d_scales, d_bary, d_w, coverage_weights, energy_weights,
             [apothem, tau, radius_margin, safety_buffer, neighbor_dist, dt, along, across, floor, mix, d_base, r_scale,
              r_penalty]]
    fixed_f = np.concatenate([np.asarray(a, dtype=np.float64).ravel() for a in parts])
    counts = [n, area_n.shape[0], poly_n.shape[0], area.shape[0], area_normals.shape[0], d_means.shape[0],
              d_bary.shape[0], int(normalized), int(search), int(max_neighbors), int(joint_repair), int(dot_mode),
              int(n_swarms), int(d_kind), int(field), int(error_mode), int(n_neighbors), int(draws), int(r_kind)]
    fixed_i = np.concatenate([np.array(counts, dtype=np.int64), np.asarray(obs_offsets, dtype=np.int64),
                              np.asarray(swarm_ids, dtype=np.int64)])
    return fixed_f, fixed_i


@njit(cache=_CACHE, inline="always")
def _take(buf, at, k):  # pragma: no cover - jitted
    """The next ``k`` entries of ``buf`` from ``at`` as a view, and the offset after them."""
    return buf[at:at + k], at + k


@njit(cache=_CACHE, inline="always")
def _take_rows(buf, at, rows, cols):  # pragma: no cover - jitted
    """The next ``rows`` rows of ``cols`` entries of ``buf`` from ``at`` as a (rows, cols) view,
    and the offset after them."""
    return buf[at:at + rows * cols].reshape((rows, cols)), at + rows * cols


@njit(cache=_CACHE)
def _unpack_shielded_step(fixed_f, fixed_i):  # pragma: no cover - jitted
    """:func:`pack_shielded_step`'s arrays as views: (action_scales, normalized, max_speeds,
    area_n, area_b, poly_n, apothem, tau, radius_margin, safety_buffer, search, neighbor_dist,
    max_neighbors, joint_repair, physics, wind, draws, n_neighbors, obs_offsets, swarm_ids, reward)."""
    n, ka, kp, kq, kw, c, qb = fixed_i[0], fixed_i[1], fixed_i[2], fixed_i[3], fixed_i[4], fixed_i[5], fixed_i[6]
    action_scales, o = _take(fixed_f, 0, n)
    max_speeds, o = _take(fixed_f, o, n)
    max_thrusts, o = _take(fixed_f, o, n)
    radii, o = _take(fixed_f, o, n)
    area_n, o = _take_rows(fixed_f, o, ka, 2)
    area_b, o = _take(fixed_f, o, ka)
    poly_n, o = _take_rows(fixed_f, o, kp, 2)
    area, o = _take_rows(fixed_f, o, kq, 2)
    area_normals, o = _take_rows(fixed_f, o, kw, 2)
    area_offsets, o = _take(fixed_f, o, kw)
    wind_velocity, o = _take(fixed_f, o, 2)
    d_means, o = _take_rows(fixed_f, o, c, 2)
    d_prec, o = _take_rows(fixed_f, o, c, 3)
    d_scales, o = _take(fixed_f, o, c)
    d_bary, o = _take_rows(fixed_f, o, qb, 3)
    d_w, o = _take(fixed_f, o, qb)
    coverage_weights, o = _take(fixed_f, o, n)
    energy_weights, o = _take(fixed_f, o, n)
    apothem, tau, radius_margin, safety_buffer, neighbor_dist, dt, along, across, floor, mix, d_base = (
        fixed_f[o], fixed_f[o + 1], fixed_f[o + 2], fixed_f[o + 3], fixed_f[o + 4], fixed_f[o + 5], fixed_f[o + 6],
        fixed_f[o + 7], fixed_f[o + 8], fixed_f[o + 9], fixed_f[o + 10])
    r_scale, r_penalty = fixed_f[o + 11], fixed_f[o + 12]
    normalized, search, max_neighbors, joint_repair = fixed_i[7] != 0, fixed_i[8], fixed_i[9], fixed_i[10] != 0
    dot_mode, n_swarms, d_kind, field, error_mode, n_neighbors = (fixed_i[11], fixed_i[12], fixed_i[13], fixed_i[14],
                                                                  fixed_i[15], fixed_i[16])
    draws, r_kind = fixed_i[17] != 0, fixed_i[18]
    obs_offsets = fixed_i[19:25]
    swarm_ids = fixed_i[25:25 + n]
    density = (d_kind, d_means, d_prec, d_scales, d_base, d_bary, d_w)
    physics = (max_thrusts, dt, area, area_normals, area_offsets, dot_mode, radii, swarm_ids, n_swarms, density)
    wind = (field, wind_velocity, along, across, floor, error_mode, mix)
    reward = (r_kind, r_scale, r_penalty, coverage_weights, energy_weights)
    return (action_scales, normalized, max_speeds, area_n, area_b, poly_n, apothem, tau, radius_margin, safety_buffer,
            search, neighbor_dist, max_neighbors, joint_repair, physics, wind, draws, n_neighbors, obs_offsets,
            swarm_ids, reward)


#: The first return of :func:`shielded_world_step`: the step taken; the repair deferred (only
#: the first pass written); an action not finite (nothing written, nothing drawn).
STEP_TAKEN, STEP_DEFERRED, STEP_NOT_FINITE = 0, 1, 2


@njit(cache=_CACHE)
def shielded_world_step(actions, wind_estimates, S, start, true_wind, in_contact, bias_directions, costs_before,
                        next_double, rng_state, fixed_f, fixed_i, obs_low, obs_high, velocities, flags, values,
                        n_neighbors, work, dropped, out, observations):  # pragma: no cover - jitted
    """OrcaShield over the bare env, a whole step in one compiled call for a world without
    position errors: :func:`shield_step` (the first pass, the joint repair, the commands),
    the env's round trip of the commands through its actions (``(u / u_max) u_max`` with
    normalised actions), :func:`advance_and_measure` (the world's step, ``uniforms`` drawn
    here) and the observation rows (:func:`~swarm_cov_env.observations.observation_rows`,
    bounds ``obs_low``/``obs_high``) into ``observations`` (n, d) float32.

    ``next_double``, ``rng_state``: the env generator's bit generator, as addresses
    (:func:`bit_generator_addresses`): the wind error's uniforms are drawn from it here,
    the doubles ``Generator.random`` would draw, in the same order, once the shield is done
    (it draws nothing), so the caller's generator moves exactly as ``SwarmWorld.step`` moves
    it. Not under the generator's lock: the env's generator is the env's own.

    The shield's outputs: ``velocities`` (n, 2), ``flags`` (5, n) bool (proposal clipped,
    fallback, saturated, repaired, changed), ``values`` (3, n) (max_violation, correction, and
    the env's rewards (:func:`_step_rewards`, from ``costs_before``, the H_j before the step))
    and ``n_neighbors`` (n,); ``out`` the world's (:func:`advance_and_measure`).

    ``fixed_f``, ``fixed_i``: the constants (:func:`pack_shielded_step`). ``work`` (4, n, 2):
    u_prop, v_prop, v_pref and the shield's commands u, and ``dropped`` (n,), the caller's
    work arrays. Returns (:data:`STEP_TAKEN` or another outcome, n_dropped, the five counts of
    :func:`shield_step`, and the five returns of :func:`advance_and_measure`).
    :data:`STEP_NOT_FINITE`: an action is NaN or infinite, checked before anything else
    (nothing is written or drawn; the caller names the action). :data:`STEP_DEFERRED`: only
    the first pass is written (as :func:`shield_step` leaves it), nothing drawn: the caller
    repairs in Python and steps the world itself.
    """
    action_scales, normalized, max_speeds, area_n, area_b, poly_n, apothem, tau, radius_margin, safety_buffer, \
        search, neighbor_dist, max_neighbors, joint_repair, physics, wind, draws, n_obs_neighbors, obs_offsets, \
        swarm_ids, reward = _unpack_shielded_step(fixed_f, fixed_i)
    n = actions.shape[0]
    for i in range(n):  # before anything is written or drawn
        if not (math.isfinite(actions[i, 0]) and math.isfinite(actions[i, 1])):
            return STEP_NOT_FINITE, 0, 0, 0, 0, 0, 0, 0, 0, np.inf, 0, 0
    radii, dt, max_thrusts = physics[6], physics[1], physics[0]
    u_prop, v_prop, v_pref, u_new = work[0], work[1], work[2], work[3]
    proposal_clipped, fallback, saturated, repaired, changed = flags[0], flags[1], flags[2], flags[3], flags[4]
    max_violation, correction = values[0], values[1]
    no_bounds = np.zeros(0)
    # shield_step's lines, written here: one call level less to compile.
    n_dropped, deferred = _first_pass_world(
        actions, action_scales, normalized, start, wind_estimates, S, radii, max_speeds, max_thrusts, area_n, area_b,
        poly_n, apothem, tau, dt, radius_margin, safety_buffer, search, neighbor_dist, max_neighbors, joint_repair,
        no_bounds, radii, no_bounds, u_prop, proposal_clipped, v_prop, v_pref, velocities, fallback, saturated,
        max_violation, n_neighbors, dropped, repaired)
    if deferred:
        return STEP_DEFERRED, n_dropped, 0, 0, 0, 0, 0, 0, 0, np.inf, 0, 0
    n_changed, n_clipped, n_fallback, n_saturated, n_repaired = _commands_and_counts(
        u_prop, v_prop, velocities, wind_estimates, u_new, changed, correction, proposal_clipped, fallback, saturated,
        repaired)
    commands = u_new.copy()
    if normalized:
        _through_actions(commands, action_scales)
    uniforms = np.empty((n if draws else 0, 2))
    for i in range(uniforms.shape[0]):  # Generator.random((n, 2))'s doubles, row by row
        uniforms[i, 0] = _next_double_at(next_double, rng_state)
        uniforms[i, 1] = _next_double_at(next_double, rng_state)
    n_onsets, n_pairs, smallest, n_outside, n_cmd_clipped = advance_and_measure(
        commands, uniforms, physics, wind, start, true_wind, in_contact, bias_directions, out)
    pairs, measures, touched = out[0], out[2], out[3][2]
    r_kind, r_scale, r_penalty, coverage_weights, energy_weights = reward
    _step_rewards(r_kind, r_scale, r_penalty, dt, measures[1], pairs[0], pairs[3], pairs[1], coverage_weights,
                  energy_weights, costs_before, out[5], swarm_ids, touched, values[2])
    rows = observation_rows(pairs[0], pairs[2], swarm_ids, pairs[6], pairs[3], measures[1], n_obs_neighbors,
                            obs_offsets, obs_low, obs_high)
    for i in range(n):
        for c in range(rows.shape[1]):
            observations[i, c] = rows[i, c]
    return (STEP_TAKEN, n_dropped, n_changed, n_clipped, n_fallback, n_saturated, n_repaired, n_onsets, n_pairs,
            smallest, n_outside, n_cmd_clipped)


@njit(cache=_CACHE)
def _first_pass_world(actions, action_scales, normalized, positions, wind_estimates, S, radii, max_speeds,
                      max_thrusts, area_n, area_b, poly_n, apothem, tau, dt, radius_margin, safety_buffer, search,
                      neighbor_dist, max_neighbors, joint_repair, position_bounds, plan_radii, extra_velocity_errors,
                      u_prop, proposal_clipped, v_prop, v_pref, velocities, fallback, saturated, max_violation,
                      n_neighbors, dropped, repaired):  # pragma: no cover - jitted
    """:func:`shield_first_pass` for one world's (n, ...) arrays. Returns (n_dropped, deferred)."""
    n = actions.shape[0]
    proposal = _commands_from_actions(actions, action_scales, normalized)
    up, clipped = _clip_to_disc(proposal, max_thrusts)  # assumption 7
    vp = np.empty((n, 2))
    for i in range(n):
        vp[i, 0] = up[i, 0] + wind_estimates[i, 0]  # inverse of (4.12)
        vp[i, 1] = up[i, 1] + wind_estimates[i, 1]
    pref, _ = _clip_to_disc(vp, max_speeds)
    # One call for both cases (empty bounds and plan_radii = radii without position errors),
    # and ``validate`` False as a run-time value: a literal would compile the callee again.
    validate = position_bounds.shape[0] < 0
    _, _, v, fb, sat, viol, nn, pairs = _core_with_errors(
        positions, plan_radii, pref, pref, max_speeds, S, area_n, area_b, wind_estimates, max_thrusts, poly_n,
        apothem, tau, dt, radius_margin, safety_buffer, search, neighbor_dist, max_neighbors, validate,
        position_bounds, extra_velocity_errors,
    )
    infeasible = False
    for i in range(n):
        u_prop[i, 0] = up[i, 0]
        u_prop[i, 1] = up[i, 1]
        proposal_clipped[i] = clipped[i]
        v_prop[i, 0] = vp[i, 0]
        v_prop[i, 1] = vp[i, 1]
        v_pref[i, 0] = pref[i, 0]
        v_pref[i, 1] = pref[i, 1]
        velocities[i, 0] = v[i, 0]
        velocities[i, 1] = v[i, 1]
        fallback[i] = fb[i]
        saturated[i] = sat[i]
        max_violation[i] = viol[i]
        n_neighbors[i] = nn[i]
        dropped[i] = 0
        repaired[i] = False
        infeasible = infeasible or fb[i] or sat[i]
    for p in range(pairs.shape[0]):
        dropped[pairs[p, 0]] += 1  # row (i, j): agent i ignored j
    deferred = False
    if joint_repair and infeasible:
        deferred = not _repair_world(positions, plan_radii, pref, max_speeds, S, position_bounds,
                                     extra_velocity_errors, tau, dt, radius_margin, safety_buffer, area_n, area_b,
                                     wind_estimates, max_thrusts, v, fb, sat, velocities, fallback, repaired)
    return pairs.shape[0], deferred


@njit(cache=_CACHE, inline="always")
def _repair_world(x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, area_m, area_b, act_c, act_l, v, fb,
                  sat, velocities, fallback, repaired):  # pragma: no cover - jitted
    """:func:`shield_first_pass`'s joint repair of one world, as ``safe_velocities`` calls
    :func:`~swarm_cov_env.orca.repair.repair_jointly` (seeds ``fallback | saturated``, the
    saturated agents fixed, ``soft="hard_first"``, ``solver="auto"``): writes velocities,
    fallback and repaired, and returns True; False where a cluster is deferred (the outputs
    then stay the first pass's)."""
    n = v.shape[0]
    seeds = np.empty(n, dtype=np.bool_)
    movable = np.empty(n, dtype=np.bool_)
    any_seed = False
    for i in range(n):
        seeds[i] = fb[i] or sat[i]
        movable[i] = not sat[i]
        any_seed = any_seed or (seeds[i] and movable[i])
    if not any_seed:  # nothing to repair: the first pass as it is
        return True
    out = v.copy()
    joint_repaired = np.zeros(n, dtype=np.bool_)
    joint_fallback = np.zeros(n, dtype=np.bool_)
    cluster = np.full(n, -1, dtype=np.int64)
    if not repair_clusters(x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, seeds, movable, area_m,
                           area_b, act_c, act_l, COMPILED_MAX_VARIABLES, out, joint_repaired, joint_fallback,
                           cluster):
        return False
    for i in range(n):
        velocities[i, 0] = out[i, 0]
        velocities[i, 1] = out[i, 1]
        fallback[i] = fb[i] and not joint_repaired[i]
        repaired[i] = joint_repaired[i]
    return True


# ------------------------------------------------------------------------------ world


@njit(cache=True)
def _wind_at(points, field, velocity):  # pragma: no cover - jitted
    """v_d at (n, 2) points for a built-in field (the world's ``wind_at``)."""
    if field == WIND_THESIS:
        return _thesis_wind_unchecked(points)
    out = np.zeros((points.shape[0], 2))
    if field == WIND_UNIFORM:
        for i in range(points.shape[0]):
            out[i, 0] = velocity[0]
            out[i, 1] = velocity[1]
    return out


@njit(cache=True)
def _onto_area(points, area, normals, offsets, dot_mode):  # pragma: no cover - jitted
    """Rows of (n, 2) ``points`` beyond a half-plane of the area put onto its boundary, in
    place (``SwarmWorld.step``'s wall, and ``position.estimate_positions``). Returns the (n,)
    bool mask of the rows moved."""
    n = points.shape[0]
    outside = np.zeros(n, dtype=np.bool_)
    n_out = 0
    for i in range(n):
        for e in range(normals.shape[0]):
            if _halfplane_value(normals[e, 0], normals[e, 1], points[i, 0], points[i, 1], dot_mode) > offsets[e]:
                outside[i] = True
        n_out += outside[i]
    if n_out > 0:
        away = np.empty((n_out, 2))
        q = 0
        for i in range(n):
            if outside[i]:
                away[q, 0] = points[i, 0]
                away[q, 1] = points[i, 1]
                q += 1
        back = _project_unchecked(away, area)
        q = 0
        for i in range(n):
            if outside[i]:
                points[i, 0] = back[q, 0]
                points[i, 1] = back[q, 1]
                q += 1
    return outside


@njit(cache=True)
def _known_apart(positions, radii):  # pragma: no cover - jitted
    """``wrappers.shield.known_apart``: every pair strictly farther apart than radii_A + radii_B."""
    n = positions.shape[0]
    for a in range(n):
        for c in range(a + 1, n):
            dx = positions[c, 0] - positions[a, 0]
            dy = positions[c, 1] - positions[a, 1]
            if not np.sqrt(dx * dx + dy * dy) > radii[a] + radii[c]:
                return False
    return True


@njit(cache=_CACHE)
def observe(mask, positions, velocities, swarm_ids, wind_estimates, centroids, masses, n_neighbors, offsets, low,
            high, out):  # pragma: no cover - jitted
    """The observation rows (:func:`swarm_cov_env.observations.observation_rows`) of every
    world b with ``mask[b]``, into ``out[b]`` ((B, n, d) float32)."""
    for b in range(positions.shape[0]):
        if mask[b]:
            out[b] = observation_rows(positions[b], velocities[b], swarm_ids, wind_estimates[b], centroids[b],
                                      masses[b], n_neighbors, offsets, low, high)


@njit(cache=True)
def _error_draw(S, positions, mode, bias, mix, rng_state, b, uniforms):  # pragma: no cover - jitted
    """World b's measurement errors in the ellipses (or discs) S: toward each agent's nearest
    other (``adversarial``), else from two PCG64 doubles per agent (the draws of
    ``sample_measurement_errors`` / ``sample_position_errors``), into the scratch ``uniforms``."""
    if mode == ERROR_ADVERSARIAL:
        return _adversarial_unchecked(S, _nearest_other_unchecked(positions))
    for i in range(positions.shape[0]):
        uniforms[i, 0] = pcg64_next_double(rng_state, b)
        uniforms[i, 1] = pcg64_next_double(rng_state, b)
    return _combine(S, bias, uniforms, mix, mode == ERROR_BOUNDARY)


@njit(cache=_CACHE)
def advance_world(commands, max_thrusts, start, true_wind, dt, area, area_normals, area_offsets, dot_mode, radii,
                  in_contact, end):  # pragma: no cover - jitted
    """One world's physics over a step, ``SwarmWorld.step`` steps 1-4: the actuator disc
    (assumption 7), forward Euler (4.1) into ``end`` (n, 2), the area's wall, and the contacts
    over the step (2.20) (``in_contact`` updated in place).

    The same arithmetic as the numpy expressions it replaces, bit for bit (the wall test rounds
    as ``dot_mode`` says, :func:`probe_dot_mode`). Returns (u, clipped, outside, velocities,
    min_clearance, touched, onsets, n_onsets, n_contact_pairs), velocities ``(end - start) / dt``.
    """
    u, clipped = _clip_to_disc(commands, max_thrusts)
    n = start.shape[0]
    for i in range(n):
        end[i, 0] = start[i, 0] + dt * (u[i, 0] + true_wind[i, 0])
        end[i, 1] = start[i, 1] + dt * (u[i, 1] + true_wind[i, 1])
    outside = _onto_area(end, area, area_normals, area_offsets, dot_mode)
    min_clear, touched, onsets, n_onsets, n_pairs = update_contacts(start, end, radii, in_contact)
    velocities = np.empty((n, 2))
    for i in range(n):
        velocities[i, 0] = (end[i, 0] - start[i, 0]) / dt
        velocities[i, 1] = (end[i, 1] - start[i, 1]) / dt
    return u, clipped, outside, velocities, min_clear, touched, onsets, n_onsets, n_pairs


def wind_arguments(wind) -> tuple | None:
    """The compiled kernels' ``wind`` tuple for a :class:`~swarm_cov_env.config.WindConfig`:
    (field code, velocity (2,), along, across, floor, error mode code, bias_mix); None for a
    user callable field, which only Python can evaluate."""
    if callable(wind.field):
        return None
    field = {"none": WIND_NONE, "uniform": WIND_UNIFORM, "thesis": WIND_THESIS}[wind.field]
    error = {"uniform": ERROR_UNIFORM, "boundary": ERROR_BOUNDARY, "adversarial": ERROR_ADVERSARIAL}[wind.error]
    return (field, np.array(wind.velocity, dtype=np.float64), float(wind.along), float(wind.across),
            float(wind.uncertainty_floor), error, float(wind.bias_mix))


def density_arguments(density) -> tuple:
    """The compiled kernels' ``density`` tuple (kind, means, precisions, scales, base,
    barycentric points, weights) for :func:`swarm_cov_env.geometry.voronoi._moments_core`, as
    ``swarm_cell_moments`` builds it (a Gaussian mixture with the default quadrature order)."""
    from swarm_cov_env.geometry import GaussianMixtureDensity
    from swarm_cov_env.geometry.quadrature import composite_rule
    from swarm_cov_env.geometry.voronoi import DEFAULT_QUADRATURE_ORDER

    if isinstance(density, GaussianMixtureDensity):
        bary, weights = (np.array(a, dtype=np.float64) for a in composite_rule(DEFAULT_QUADRATURE_ORDER))
        # Writeable copies: the density's arrays are read-only, a separate compiled variant.
        return (1, np.array(density.means, dtype=np.float64), np.array(density._precisions, dtype=np.float64),
                np.array(density._scales, dtype=np.float64), float(density.base), bary, weights)
    return 0, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), 0.0, np.zeros((0, 3)), np.zeros(0)


#: The shapes of :func:`advance_and_measure`'s ``out`` arrays but the costs', for n agents: the
#: slabs of ``pairs`` (end, u, velocities, cell_centroids, true_wind, measurement_errors,
#: wind_estimates), ``values`` (min_clearance, cell_masses) and ``flags`` (clipped, outside,
#: touched).
STEP_OUT_PAIRS, STEP_OUT_VALUES, STEP_OUT_FLAGS = 7, 2, 3


@njit(cache=_CACHE)
def advance_and_measure(commands, uniforms, physics, wind, start, true_wind, in_contact, bias_directions,
                        out):  # pragma: no cover - jitted
    """``SwarmWorld.step`` without position errors in one compiled call: the physics of
    :func:`advance_world` (steps 1-4), each swarm's cells (2.5), (2.6), (2.3) (step 5) and the
    wind at the new positions with its ellipses (4.71)-(4.72) and this step's estimate
    (4.4)-(4.10) (step 6). The same arithmetic as the world's Python lines, bit for bit.

    Args:
        commands: (n, 2) float64, the commands before the actuator clip.
        uniforms: (n, 2) the step's two uniform doubles per agent, drawn by the caller from its
            generator as ``sample_measurement_errors`` draws them (unused, and may be empty, in
            adversarial mode).
        physics: (max_thrusts, dt, area, area_normals, area_offsets, dot_mode, radii,
            swarm_ids, n_swarms, density (:func:`density_arguments`)).
        wind: :func:`wind_arguments`.
        start, true_wind, bias_directions: (n, 2) the world's state; ``in_contact`` (n, n)
            updated in place.
        out: fresh arrays written here (:data:`STEP_OUT_PAIRS` and the others say what is
            where): (pairs (7, n, 2): end, u, velocities, cell_centroids, true_wind,
            measurement_errors, wind_estimates; uncertainty (n, 2, 2); values (2, n):
            min_clearance, cell_masses; flags (3, n) bool: clipped, outside, touched; onsets (n,)
            int; coverage_costs (N,)). Six arrays instead of fifteen: at 8 agents each
            argument's check costs about as much as its allocation.

    Returns (n_onsets, n_contact_pairs, smallest clearance (inf for n < 2), boundary contacts,
    clipped commands).
    """
    max_thrusts, dt, area, area_normals, area_offsets, dot_mode, radii, swarm_ids, n_swarms, density = physics
    d_kind, d_means, d_prec, d_scales, d_base, d_bary, d_w = density
    field, wind_velocity, along, across, floor, error_mode, mix = wind
    pairs, S_out, values, flags, o_onsets, costs_out = out
    end, o_u, o_velocities, centroids_out = pairs[0], pairs[1], pairs[2], pairs[3]
    wind_out, errors_out, estimates_out = pairs[4], pairs[5], pairs[6]
    o_min_clear, masses_out = values[0], values[1]
    o_clipped, o_outside, o_touched = flags[0], flags[1], flags[2]
    n = start.shape[0]
    u, clipped, outside, velocities, min_clear, touched, onsets, n_onsets, n_pairs = advance_world(
        commands, max_thrusts, start, true_wind, dt, area, area_normals, area_offsets, dot_mode, radii, in_contact, end)
    masses, centroids, costs = _moments_core(end, swarm_ids, area, d_kind, d_means, d_prec, d_scales, d_base, d_bary,
                                             d_w)
    for j in range(n_swarms):
        costs_out[j] = 0.0
    n_outside = 0
    n_clipped = 0
    smallest = np.inf
    for i in range(n):
        o_u[i, 0] = u[i, 0]
        o_u[i, 1] = u[i, 1]
        o_clipped[i] = clipped[i]
        o_outside[i] = outside[i]
        o_velocities[i, 0] = velocities[i, 0]
        o_velocities[i, 1] = velocities[i, 1]
        o_min_clear[i] = min_clear[i]
        o_touched[i] = touched[i]
        o_onsets[i] = onsets[i]
        masses_out[i] = masses[i]
        centroids_out[i, 0] = centroids[i, 0]
        centroids_out[i, 1] = centroids[i, 1]
        costs_out[swarm_ids[i]] += costs[i]  # np.bincount's order
        n_outside += outside[i]
        n_clipped += clipped[i]
        if min_clear[i] < smallest:
            smallest = min_clear[i]
    v_d = _wind_at(end, field, wind_velocity)
    S = _uncertainty_ellipses_unchecked(v_d, along, across, floor)
    if error_mode == ERROR_ADVERSARIAL:
        xi = _adversarial_unchecked(S, _nearest_other_unchecked(end))
    else:
        xi = _combine(S, bias_directions, uniforms, mix, error_mode == ERROR_BOUNDARY)
    for i in range(n):
        wind_out[i, 0] = v_d[i, 0]
        wind_out[i, 1] = v_d[i, 1]
        for r in range(2):
            for c in range(2):
                S_out[i, r, c] = S[i, r, c]
        errors_out[i, 0] = xi[i, 0]
        errors_out[i, 1] = xi[i, 1]
        estimates_out[i, 0] = v_d[i, 0] + xi[i, 0]  # (4.10)
        estimates_out[i, 1] = v_d[i, 1] + xi[i, 1]
    return n_onsets, n_pairs, smallest if n > 1 else np.inf, n_outside, n_clipped


@njit(cache=_CACHE, inline="always")
def _step_rewards(kind, scale, penalty, dt, masses, end, centroids, u, coverage_weights, energy_weights,
                  previous_costs, costs, swarm_ids, touched, rewards):  # pragma: no cover - jitted
    """``MultiSwarmCoverageEnv._rewards`` of one world's step into ``rewards`` (n,), the same
    IEEE operations: ``scale (value - penalty [touched])`` with ``value`` the step's
    ``-dt`` (2.10) (energy), ``-dt`` H_j (2.3) (swarm cost) or ``H_j(t) - H_j(t + dt)``
    (coverage progress, from ``previous_costs``); ``costs`` the H_j after the step."""
    n = rewards.shape[0]
    if kind == REWARD_ENERGY:
        rates = energy_criterion_rates(masses, end, centroids, u, coverage_weights, energy_weights)
        for i in range(n):
            value = -dt * rates[i]  # (2.10) over one step
            rewards[i] = scale * (value - penalty * (1.0 if touched[i] else 0.0))
    elif kind == REWARD_SWARM_COST:
        for i in range(n):
            value = -dt * costs[swarm_ids[i]]  # (2.3)
            rewards[i] = scale * (value - penalty * (1.0 if touched[i] else 0.0))
    else:
        for i in range(n):
            progress = previous_costs[swarm_ids[i]] - costs[swarm_ids[i]]
            rewards[i] = scale * (progress - penalty * (1.0 if touched[i] else 0.0))


#: ``RewardConfig.kind`` as the compiled steps know it.
REWARD_KINDS = {"energy": REWARD_ENERGY, "swarm_cost": REWARD_SWARM_COST, "coverage_progress": REWARD_COVERAGE_PROGRESS}


@njit(cache=_CACHE)
def world_step(active, commands, shielded, physics, wind, reward, shield_in, state, metrics, shield_metrics,
               rng_state, out, position, estimates):  # pragma: no cover - jitted
    """One step of every active world: (the shield's last part), ``SwarmWorld.step``, rewards.

    Args:
        active: (B,) bool, the worlds to step (the others are left as they are).
        commands: (B, n, 2) float64, the proposals (shielded) or the env's commands (bare).
        shielded: whether ``shield_in`` holds this step's first pass (then the applied command
            is OrcaShield's ``u = v_new - v_hat`` where v_new differs from v_prop).
        physics: (radii, max_thrusts, swarm_ids, coverage_weights, energy_weights, dt, area,
            area_normals, area_offsets, dot_mode, density (kind, means, precisions, scales,
            base, bary, weights), n_swarms, action_scales (n,), normalized).
        wind: (field, velocity (2,), along, across, floor, error mode, bias_mix).
        reward: (kind, scale, collision_penalty, correction_penalty, max_cycles).
        shield_in: (u_prop, proposal_clipped, v_prop, velocities, fallback, saturated, repaired,
            n_dropped, guarantee_possible, first_positions) from :func:`shield_first_pass` and
            the joint repair (guarantee_possible: tau >= dt; first_positions: the (B, n, 2)
            positions it planned from, the estimates with position errors).
        state: (positions, velocities, applied commands, in_contact (B, n, n), bias_directions,
            true_wind, uncertainty, measurement_errors, wind_estimates, cell_masses,
            cell_centroids, coverage_costs (B, N), num_steps (B,), time (B,)), updated in place.
        metrics: (steps, collisions, contact_steps, min_separation, boundary_contacts,
            clipped_actions), (B,) each, updated in place.
        shield_metrics: (steps, interventions, clipped_proposals, fallback_steps,
            saturated_steps, repaired_steps, dropped_pairs, guarantee_violated_steps).
        rng_state: (B, 4) uint64 PCG64 states, advanced in place.
        out: (rewards, truncated (B,), collision, collision_onsets, min_separation,
            action_clipped, boundary_contact, intervened, correction, guarantee_holds), (B, n)
            each except truncated.
        position: (enabled, disc shape matrices rho^2 I (n, 2, 2), error mode, bias_mix,
            known_apart_radii r + rho (n,)): ``EnvConfig.position_error``; disabled, nothing of
            it is drawn or used.
        estimates: (position_estimates (B, n, 2), position_bias_directions (B, n, 2),
            estimate_cell_masses (B, n), estimate_cell_centroids (B, n, 2)), updated in place
            when enabled (the agents' view: observations, wind reading, shield).
    """
    radii, max_thrusts, swarm_ids, coverage_weights, energy_weights, dt, area, area_normals, area_offsets, \
        dot_mode, density, n_swarms, action_scales, normalized = physics
    d_kind, d_means, d_prec, d_scales, d_base, d_bary, d_w = density
    field, wind_velocity, along, across, floor, error_mode, mix = wind
    r_kind, r_scale, r_penalty, r_correction, max_cycles = reward
    u_prop, proposal_clipped, v_prop, first_velocities, fallback, saturated, repaired, n_dropped, \
        guarantee_possible, first_positions = shield_in
    positions, velocities, applied, in_contact, bias_directions, true_wind, uncertainty, errors, wind_estimates, \
        cell_masses, cell_centroids, coverage_costs, num_steps, times = state
    m_steps, m_collisions, m_contact_steps, m_min_separation, m_boundary, m_clipped = metrics
    s_steps, s_interventions, s_clipped, s_fallback, s_saturated, s_repaired, s_dropped, s_violated = shield_metrics
    rewards, truncated, o_collision, o_onsets, o_min_sep, o_clipped, o_boundary, o_intervened, o_correction, \
        o_holds = out
    pe_on, pe_discs, pe_mode, pe_mix, apart_radii = position
    x_hat, pe_bias, est_masses, est_centroids = estimates
    n_worlds = commands.shape[0]
    n = commands.shape[1]
    uniforms = np.empty((n, 2))  # scratch, reused world by world
    start = np.empty((n, 2))
    end = np.empty((n, 2))
    previous_costs = np.empty(n_swarms)
    est = np.empty((n, 2))
    shield_u = np.empty((n, 2))
    for b in range(n_worlds):
        if not active[b]:
            continue
        # OrcaShield: u = v_new - v_hat where the velocity changed (Algorithm 2, line 23).
        if shielded:
            u_cmd = shield_u  # scratch: _clip_to_disc below copies it
            shielded_commands_into(u_prop[b], v_prop[b], first_velocities[b], wind_estimates[b], u_cmd,
                                   o_intervened[b], o_correction[b])
            if normalized:
                _through_actions(u_cmd, action_scales)
        else:
            u_cmd = _commands_from_actions(commands[b], action_scales, normalized)
        # 1-4. the actuator disc, forward Euler, the wall, the contacts (SwarmWorld.step's kernel)
        for i in range(n):
            start[i, 0] = positions[b, i, 0]
            start[i, 1] = positions[b, i, 1]
        u, clipped, outside, step_velocities, min_clear, touched, onsets, step_onsets, step_pairs = advance_world(
            u_cmd, max_thrusts, start, true_wind[b], dt, area, area_normals, area_offsets, dot_mode, radii,
            in_contact[b], end)
        for j in range(n_swarms):
            previous_costs[j] = coverage_costs[b, j]
        steps = num_steps[b] + 1
        num_steps[b] = steps
        t = steps * dt
        times[b] = t
        for i in range(n):
            positions[b, i, 0] = end[i, 0]
            positions[b, i, 1] = end[i, 1]
            velocities[b, i, 0] = step_velocities[i, 0]
            velocities[b, i, 1] = step_velocities[i, 1]
            applied[b, i, 0] = u[i, 0]
            applied[b, i, 1] = u[i, 1]
        # 5. cells: masses (2.5), centroids (2.6), costs (2.3)
        masses, centroids, costs = _moments_core(end, swarm_ids, area, d_kind, d_means, d_prec, d_scales, d_base,
                                                 d_bary, d_w)
        for j in range(n_swarms):
            coverage_costs[b, j] = 0.0
        for i in range(n):
            cell_masses[b, i] = masses[i]
            cell_centroids[b, i, 0] = centroids[i, 0]
            cell_centroids[b, i, 1] = centroids[i, 1]
            coverage_costs[b, swarm_ids[i]] += costs[i]  # np.bincount's order
        # position estimates x_hat = P_Q(x + zeta), ||zeta|| <= rho, and the cells seen from them
        if pe_on:
            zeta = _error_draw(pe_discs, end, pe_mode, pe_bias[b], pe_mix, rng_state, b, uniforms)
            for i in range(n):
                est[i, 0] = end[i, 0] + zeta[i, 0]
                est[i, 1] = end[i, 1] + zeta[i, 1]
            _onto_area(est, area, area_normals, area_offsets, dot_mode)
            e_masses, e_centroids, _ = _moments_core(est, swarm_ids, area, d_kind, d_means, d_prec, d_scales,
                                                     d_base, d_bary, d_w)
            for i in range(n):
                x_hat[b, i, 0] = est[i, 0]
                x_hat[b, i, 1] = est[i, 1]
                est_masses[b, i] = e_masses[i]
                est_centroids[b, i, 0] = e_centroids[i, 0]
                est_centroids[b, i, 1] = e_centroids[i, 1]
        # 6. the wind, its ellipses (4.71)-(4.72) and this step's estimate (4.4)-(4.10), read
        # at the estimates (the physics keeps v_d at the true positions)
        v_d = _wind_at(end, field, wind_velocity)
        read = _wind_at(est, field, wind_velocity) if pe_on else v_d
        S = _uncertainty_ellipses_unchecked(read, along, across, floor)
        xi = _error_draw(S, end, error_mode, bias_directions[b], mix, rng_state, b, uniforms)
        for i in range(n):
            true_wind[b, i, 0] = v_d[i, 0]
            true_wind[b, i, 1] = v_d[i, 1]
            for r in range(2):
                for c in range(2):
                    uncertainty[b, i, r, c] = S[i, r, c]
            errors[b, i, 0] = xi[i, 0]
            errors[b, i, 1] = xi[i, 1]
            wind_estimates[b, i, 0] = read[i, 0] + xi[i, 0]  # (4.10)
            wind_estimates[b, i, 1] = read[i, 1] + xi[i, 1]
        # episode counters, as SwarmWorld.metrics
        m_steps[b] = steps
        m_collisions[b] += step_onsets
        m_contact_steps[b] += step_pairs
        if n > 1:
            smallest = min_clear[0]
            for i in range(1, n):
                if min_clear[i] < smallest:
                    smallest = min_clear[i]
            if smallest < m_min_separation[b]:
                m_min_separation[b] = smallest
        for i in range(n):
            m_boundary[b] += outside[i]
        n_clipped = 0
        for i in range(n):
            n_clipped += clipped[i]
        m_clipped[b] += n_clipped
        _step_rewards(r_kind, r_scale, r_penalty, dt, masses, end, centroids, u, coverage_weights, energy_weights,
                      previous_costs, coverage_costs[b], swarm_ids, touched, rewards[b])
        truncated[b] = steps >= max_cycles
        for i in range(n):
            o_collision[b, i] = touched[i]
            o_onsets[b, i] = onsets[i]
            o_min_sep[b, i] = min_clear[i]
            o_clipped[b, i] = clipped[i]
            o_boundary[b, i] = outside[i]
        if shielded:
            holds = guarantee_possible and n_dropped[b] == 0
            if pe_on and holds:  # docs/safety.md, section 8: the pairs are known to be apart
                holds = _known_apart(first_positions[b], apart_radii)
            n_int = 0
            n_prop = 0
            n_fb = 0
            n_sat = 0
            n_rep = 0
            for i in range(n):
                holds = holds and not fallback[b, i] and not saturated[b, i]
                n_int += o_intervened[b, i]
                n_prop += proposal_clipped[b, i]
                n_fb += fallback[b, i]
                n_sat += saturated[b, i]
                n_rep += repaired[b, i]
            for i in range(n):
                o_holds[b, i] = holds
                if r_correction != 0.0:
                    rewards[b, i] = rewards[b, i] - r_correction * o_correction[b, i] * o_correction[b, i]
            s_steps[b] += 1
            s_interventions[b] += n_int
            s_clipped[b] += n_prop
            s_fallback[b] += n_fb
            s_saturated[b] += n_sat
            s_repaired[b] += n_rep
            s_dropped[b] += n_dropped[b]
            s_violated[b] += 0 if holds else 1
