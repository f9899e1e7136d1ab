"""The world step, written once (thesis sections 2.1-2.6 and 4.1-4.3).

:func:`step_worlds` is the only compiled step of the package: the single env is a batch of one
world, :class:`~swarm_cov_env.vector.VectorMultiSwarmEnv` a batch of B, and the shield's step
is a part of the same call. Each world of the batch does what its ``stages[b]`` asks, in the
order the physics happens:

1. :data:`RESET`: a new episode from the start positions already in its state: the contacts
   at rest, the per-episode bias directions of the wind error (and of the position error);
2. :data:`SHIELD_PASS`: the shield's first pass (thesis Algorithm 2 up to line 22): the
   proposal clipped onto the actuator disc, ``v_pref = u_prop + v_hat`` on the speed disc,
   the per-agent ORCA LP (:mod:`swarm_cov_env.orca.driver`) and the joint repair of the
   infeasible clusters (:mod:`swarm_cov_env.orca.repair`);
3. :data:`SHIELD_COMMANDS`: line 23, ``u = v_new - v_hat`` where the velocity changed, the
   step's ``guarantee_holds`` and the shield's counters;
4. :data:`ADVANCE`: the world's physics (:mod:`.physics`: the actuator disc, Euler (4.1), the
   wall, the contacts (2.20)), its cells (2.5), (2.6), (2.3), the position measurement, the
   rewards and the episode counters;
5. :data:`MEASURE`: the wind at the new positions, its ellipses (4.71)-(4.72), this step's
   error xi and estimate v_hat (4.4)-(4.10), and the observations.

What only Python can do is handed over at a seam, and the world resumes in a later call with
the remaining stages: a repair too large for the compiled solver (outcome :data:`DEFERRED`,
resumed without :data:`SHIELD_PASS` once Python has written the velocities), and a wind
callable (outcome :data:`NEEDS_WIND`, resumed with ``MEASURE | WIND_GIVEN`` once Python has
written v_d at the new positions and at the estimates). :class:`~swarm_cov_env.core.batch.WorldBatch`
is the one driver of both seams.

Every draw is a ``next_double`` of world b's own numpy bit generator (:mod:`.draws`), in the
order ``SwarmWorld``'s Python reference draws them (the tests keep that reference).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarm_cov_env.collisions import _contact_state
from swarm_cov_env.coverage import _clip_to_disc, energy_criterion_rates, shielded_commands_into
from swarm_cov_env.geometry.voronoi import _moments_core
from swarm_cov_env.observations import observation_rows
from swarm_cov_env.orca.driver import _solve_scene
from swarm_cov_env.orca.repair import repair_clusters
from swarm_cov_env.wind import (
    _adversarial_unchecked,
    _combine,
    _nearest_other_unchecked,
    _thesis_wind_unchecked,
    _uncertainty_ellipses_unchecked,
)

from .draws import draw_uniforms, draw_unit_disc
from .layout import (
    OUTPUT_COUNTS,
    OUTPUT_FLAGS,
    OUTPUT_FLOATS,
    OUTPUT_WORLD_COUNTS,
    STATE_COUNTERS,
    STATE_FIELDS,
    ShieldConstants,
    read_shield,
    read_world,
)
from .physics import advance_positions, onto_area

__all__ = [
    "step_worlds",
    "RESET",
    "SHIELD_PASS",
    "SHIELD_COMMANDS",
    "ADVANCE",
    "MEASURE",
    "WIND_GIVEN",
    "COMMANDS_GIVEN",
    "DONE",
    "DEFERRED",
    "NEEDS_WIND",
    "NOT_FINITE",
    "WIND_NONE",
    "WIND_UNIFORM",
    "WIND_THESIS",
    "WIND_CALLABLE",
    "ERROR_UNIFORM",
    "ERROR_BOUNDARY",
    "ERROR_ADVERSARIAL",
    "REWARD_KINDS",
    "SHIELD_COUNTERS",
    "known_apart",
]

#: Stages, bits of ``stages[b]``. With :data:`COMMANDS_GIVEN` an unshielded :data:`ADVANCE`
#: takes ``actions`` as control inputs u (``SwarmWorld.step``), not in the env's units.
RESET, SHIELD_PASS, SHIELD_COMMANDS, ADVANCE, MEASURE, WIND_GIVEN, COMMANDS_GIVEN = 1, 2, 4, 8, 16, 32, 64
#: Outcomes, ``out_i[b, outcome]``: the stages ran; an action was NaN or infinite (nothing of
#: that world was written or drawn); a cluster waits for Python's repair; the wind at the new
#: positions waits for Python's callable. The last two are the seams (outcome >= DEFERRED).
DONE, NOT_FINITE, DEFERRED, NEEDS_WIND = 0, 1, 2, 3

WIND_NONE, WIND_UNIFORM, WIND_THESIS, WIND_CALLABLE = 0, 1, 2, 3
ERROR_UNIFORM, ERROR_BOUNDARY, ERROR_ADVERSARIAL = 0, 1, 2
REWARD_ENERGY, REWARD_SWARM_COST, REWARD_COVERAGE_PROGRESS = 0, 1, 2
#: ``RewardConfig.kind`` as the step knows it.
REWARD_KINDS = {"energy": REWARD_ENERGY, "swarm_cost": REWARD_SWARM_COST, "coverage_progress": REWARD_COVERAGE_PROGRESS}

#: The shield's episode counters (``OrcaShield.shield_metrics``), in the order of a counter row.
SHIELD_COUNTERS = ("steps", "interventions", "clipped_proposals", "fallback_steps", "saturated_steps",
                   "repaired_steps", "dropped_pairs", "guarantee_violated_steps")

_S = {name: k for k, (name, _) in enumerate(STATE_FIELDS)}
(S_POSITIONS, S_VELOCITIES, S_COMMANDS, S_TRUE_WIND, S_UNCERTAINTY, S_ERRORS, S_ESTIMATES, S_BIAS, S_POSITION_BIAS,
 S_X_HAT, S_WIND_AT_X_HAT, S_EST_MASSES, S_EST_CENTROIDS, S_MASSES, S_CENTROIDS, S_COSTS, S_TIME,
 S_MIN_SEPARATION) = (_S[name] for name, _ in STATE_FIELDS)
C_STEPS, C_COLLISIONS, C_CONTACT_STEPS, C_BOUNDARY, C_CLIPPED = range(len(STATE_COUNTERS))
_F = {name: k for k, (name, _) in enumerate(OUTPUT_FLOATS)}
(O_REWARDS, O_MIN_SEPARATION, O_MAX_VIOLATION, O_CORRECTION, O_U_PROP, O_V_PROP, O_V_PREF, O_V_NEW,
 O_U_SHIELD) = (_F[name] for name, _ in OUTPUT_FLOATS)
(B_CLIPPED, B_OUTSIDE, B_TOUCHED, B_PROPOSAL_CLIPPED, B_FALLBACK, B_SATURATED, B_REPAIRED, B_CHANGED,
 B_CONSISTENT) = range(len(OUTPUT_FLAGS))
I_ONSETS, I_NEIGHBORS, I_DROPPED = range(len(OUTPUT_COUNTS))
(W_OUTCOME, W_ONSETS, W_PAIRS, W_OUTSIDE, W_CLIPPED, W_DROPPED, W_TRUNCATED, W_HOLDS) = range(len(OUTPUT_WORLD_COUNTS))


# ------------------------------------------------------------------------------ views


@njit(cache=True)
def _pairs(row, offsets, k, n):  # pragma: no cover - jitted
    return row[offsets[k]:offsets[k + 1]].reshape((n, 2))


@njit(cache=True)
def _values(row, offsets, k):  # pragma: no cover - jitted
    return row[offsets[k]:offsets[k + 1]]


@njit(cache=True)
def _flags(row, k, n):  # pragma: no cover - jitted
    return row[k * n:(k + 1) * n]


# ------------------------------------------------------------------------------ the batch


@njit(cache=True)
def step_worlds(stages, world_f, world_i, shield_f, shield_i, state_f, state_i, contacts, counters, actions, others,
                rng, out_f, out_b, out_i, observations):  # pragma: no cover - jitted
    """Run ``stages[b]`` for every world b with a non-zero entry (see the module docstring).

    Args:
        stages: (B,) int64 bits (:data:`RESET`, ...).
        world_f, world_i: the packed :class:`~.layout.WorldConstants`.
        shield_f, shield_i: the packed :class:`~.layout.ShieldConstants` (empty arrays for a
            bare world: no stage of the shield may then be asked for).
        state_f: (B, F) float state (:data:`~.layout.STATE_FIELDS`); state_i: (B, 5) int
            counters (:data:`~.layout.STATE_COUNTERS`); contacts: (B, n, n) bool pairs in
            contact. Updated in place.
        counters: (B, 8) int64 shield counters (:data:`SHIELD_COUNTERS`), updated in place.
        actions: (B, n, 2) float64, the proposals (shielded) or the env's actions (bare), in
            the env's units (``u / u_max`` with normalised actions).
        others: (B, n, 2) what the others assume each agent prefers (the shield's ``"model"``
            mode), or (B, 0, 2) (``"proposed"``: the proposals' own preferences).
        rng: (B, 2) int64, world b's bit generator (:func:`~.draws.bit_generator_addresses`).
        out_f, out_b, out_i: (B, .) the step's outputs (:data:`~.layout.OUTPUT_FLOATS`,
            :data:`~.layout.OUTPUT_FLAGS`, :data:`~.layout.OUTPUT_COUNTS` then
            :data:`~.layout.OUTPUT_WORLD_COUNTS`); out_i[b] ends with world b's outcome.
        observations: (B, n, d) float32, written where :data:`MEASURE` completes.

    Returns:
        (P, 3) int64 rows (b, i, j): in world b agent i ignored agent j because of the shield's
        neighbour limits although they could meet within tau (empty in exact mode).
    """
    world = read_world(world_f, world_i)
    n = world.radii.shape[0]
    dropped = np.empty((0, 3), dtype=np.int64)
    for b in range(stages.shape[0]):
        stage = stages[b]
        if stage == 0:
            continue
        row_f, row_b, row_i = out_f[b], out_b[b], out_i[b]
        row_i[3 * n + W_OUTCOME] = DONE
        if stage & RESET:
            _reset(world, state_f[b], state_i[b], contacts[b], rng[b], row_f, row_b, row_i)
        if stage & SHIELD_PASS:
            outcome, pairs = _shield_pass(world, read_shield(shield_f, shield_i), state_f[b], actions[b], others[b],
                                          row_f, row_b, row_i)
            if pairs.shape[0] > 0:
                dropped = _with_pairs(dropped, b, pairs)
            if outcome != DONE:
                row_i[3 * n + W_OUTCOME] = outcome
                continue
        if stage & SHIELD_COMMANDS:
            _shield_commands(world, read_shield(shield_f, shield_i), state_f[b], counters[b], row_f, row_b, row_i)
        if stage & ADVANCE:
            if not stage & SHIELD_COMMANDS and not _finite(actions[b]):
                row_i[3 * n + W_OUTCOME] = NOT_FINITE
                continue
            _advance(world, state_f[b], state_i[b], contacts[b], actions[b], stage, rng[b], row_f, row_b, row_i)
        if stage & MEASURE:
            if world.wind_field == WIND_CALLABLE and not stage & WIND_GIVEN:
                row_i[3 * n + W_OUTCOME] = NEEDS_WIND
                continue
            _measure(world, state_f[b], rng[b], stage & WIND_GIVEN != 0)
            _observe(world, state_f[b], observations[b])
    return dropped


@njit(cache=True)
def _with_pairs(dropped, b, pairs):  # pragma: no cover - jitted
    """``dropped`` with world b's (p, 2) pairs appended as rows (b, i, j)."""
    m = dropped.shape[0]
    grown = np.empty((m + pairs.shape[0], 3), dtype=np.int64)
    for r in range(m):
        for c in range(3):
            grown[r, c] = dropped[r, c]
    for p in range(pairs.shape[0]):
        grown[m + p, 0] = b
        grown[m + p, 1] = pairs[p, 0]
        grown[m + p, 2] = pairs[p, 1]
    return grown


@njit(cache=True)
def _finite(rows):  # pragma: no cover - jitted
    for i in range(rows.shape[0]):
        if not (math.isfinite(rows[i, 0]) and math.isfinite(rows[i, 1])):
            return False
    return True


# ------------------------------------------------------------------------------ reset


@njit(cache=True)
def _reset(world, row, counts, in_contact, rng, out_f, out_b, out_i):  # pragma: no cover - jitted
    """A new episode from the positions in ``row``: zero velocities, commands and counters, the
    contacts at rest (their clearances are the reset's ``min_separation``), the bias directions
    of the wind error (4.9) and of the position error, the cells and the position measurement."""
    n = world.radii.shape[0]
    off = world.state_offsets
    for k in range(row.shape[0]):
        if not (off[S_POSITIONS] <= k < off[S_POSITIONS + 1]):
            row[k] = 0.0
    for k in range(counts.shape[0]):
        counts[k] = 0
    for a in range(n):
        for c in range(n):
            in_contact[a, c] = False
    positions = _pairs(row, off, S_POSITIONS, n)
    clearance = _contact_state(positions, world.radii, in_contact)
    smallest = np.inf
    for i in range(n):
        out_f[world.output_offsets[O_MIN_SEPARATION] + i] = clearance[i]
        smallest = min(smallest, clearance[i])
    for k in range(out_b.shape[0]):
        out_b[k] = False
    for k in range(3 * n):
        out_i[k] = 0
    row[off[S_MIN_SEPARATION]] = smallest if n > 1 else np.inf
    draw_unit_disc(rng, _pairs(row, off, S_BIAS, n))
    if world.position_error:  # drawn only then: the stream is unchanged without one
        draw_unit_disc(rng, _pairs(row, off, S_POSITION_BIAS, n))
    _cells(world, positions, _values(row, off, S_MASSES), _pairs(row, off, S_CENTROIDS, n), _values(row, off, S_COSTS))
    _measure_positions(world, row, rng)


# ------------------------------------------------------------------------------ shield


@njit(cache=True)
def _shield_pass(world, shield, row, actions, others, out_f, out_b, out_i):  # pragma: no cover - jitted
    """Algorithm 2 up to the ORCA velocities for one world: writes u_prop, proposal_clipped,
    v_prop, v_pref, v_new, fallback, saturated, repaired, max_violation, n_neighbors, dropped
    and model_consistent. Returns (outcome, the (p, 2) pairs a neighbour limit dropped)."""
    n = world.radii.shape[0]
    if not _finite(actions):
        return NOT_FINITE, np.empty((0, 2), dtype=np.int64)
    off, oo = world.state_offsets, world.output_offsets
    v_hat = _pairs(row, off, S_ESTIMATES, n)
    u_prop, v_prop, v_pref = _pairs(out_f, oo, O_U_PROP, n), _pairs(out_f, oo, O_V_PROP, n), _pairs(out_f, oo, O_V_PREF, n)
    proposal = _commands_from_actions(world, actions)
    up, clipped = _clip_to_disc(proposal, world.max_thrusts)  # assumption 7
    for i in range(n):
        u_prop[i, 0] = up[i, 0]
        u_prop[i, 1] = up[i, 1]
        out_b[B_PROPOSAL_CLIPPED * n + i] = clipped[i]
        v_prop[i, 0] = up[i, 0] + v_hat[i, 0]  # inverse of (4.12)
        v_prop[i, 1] = up[i, 1] + v_hat[i, 1]
    pref, _ = _clip_to_disc(v_prop, world.max_speeds)
    for i in range(n):
        v_pref[i, 0] = pref[i, 0]
        v_pref[i, 1] = pref[i, 1]
    assumed = pref if others.shape[0] == 0 else others
    for i in range(n):
        out_b[B_CONSISTENT * n + i] = assumed[i, 0] == pref[i, 0] and assumed[i, 1] == pref[i, 1]
    pairs, infeasible = _first_pass(world, shield, row, pref, assumed, out_f, out_b, out_i)
    if shield.joint_repair and infeasible:
        if not _repair(world, shield, row, pref, out_f, out_b):
            return DEFERRED, pairs
    return DONE, pairs


@njit(cache=True)
def _first_pass(world, shield, row, pref, assumed, out_f, out_b, out_i):  # pragma: no cover - jitted
    """The per-agent ORCA LP of every agent (thesis Algorithm 1 / 2, lines 3-22). Returns (the
    dropped pairs, whether some agent's LP was infeasible or saturated)."""
    n = world.radii.shape[0]
    off, oo = world.state_offsets, world.output_offsets
    v_new = _pairs(out_f, oo, O_V_NEW, n)
    fallback, saturated = _flags(out_b, B_FALLBACK, n), _flags(out_b, B_SATURATED, n)
    pairs = _solve_scene(
        _pairs(row, off, S_X_HAT, n), shield.plan_radii, pref, assumed, world.max_speeds,
        _ellipses(world, shield, row), shield.area_normals, shield.area_offsets, _pairs(row, off, S_ESTIMATES, n),
        world.max_thrusts, shield.polygon_normals, shield.apothem, shield.time_horizon, world.dt, shield.radius_margin,
        shield.safety_buffer, shield.search, shield.neighbor_dist, shield.max_neighbors, shield.position_bounds,
        shield.extra_velocity_errors, v_new, fallback, saturated, _values(out_f, oo, O_MAX_VIOLATION),
        out_i[I_NEIGHBORS * n:(I_NEIGHBORS + 1) * n], np.empty(0), np.empty(0, dtype=np.int64),
    )
    infeasible = False
    for i in range(n):
        out_b[B_REPAIRED * n + i] = False
        out_i[I_DROPPED * n + i] = 0
        infeasible = infeasible or fallback[i] or saturated[i]
    for p in range(pairs.shape[0]):
        out_i[I_DROPPED * n + pairs[p, 0]] += 1  # row (i, j): agent i ignored j
    out_i[3 * n + W_DROPPED] = pairs.shape[0]
    return pairs, infeasible


@njit(cache=True)
def _ellipses(world, shield, row):  # pragma: no cover - jitted
    """The wind-error ellipses S the shield plans with: none (0, 2, 2) in a calm world."""
    if shield.calm:
        return np.zeros((0, 2, 2))
    n = world.radii.shape[0]
    off = world.state_offsets
    return row[off[S_UNCERTAINTY]:off[S_UNCERTAINTY + 1]].reshape((n, 2, 2))


@njit(cache=True)
def _repair(world, shield, row, pref, out_f, out_b):  # pragma: no cover - jitted
    """The joint repair of the clusters tied to an infeasible or saturated agent (the saturated
    ones fixed), as ``safe_velocities(..., joint_repair=True)`` does it: writes v_new, fallback
    (``fallback & ~repaired``) and repaired, and returns True; False where a cluster is too
    large or uncertain for the compiled solver (the outputs then stay the first pass's)."""
    n = world.radii.shape[0]
    off, oo = world.state_offsets, world.output_offsets
    v_new = _pairs(out_f, oo, O_V_NEW, n)
    fallback, saturated = _flags(out_b, B_FALLBACK, n), _flags(out_b, B_SATURATED, n)
    seeds = np.empty(n, dtype=np.bool_)
    movable = np.empty(n, dtype=np.bool_)
    any_seed = False
    for i in range(n):
        seeds[i] = fallback[i] or saturated[i]
        movable[i] = not saturated[i]
        any_seed = any_seed or (seeds[i] and movable[i])
    if not any_seed:  # nothing to repair: the first pass as it is
        return True
    out = v_new.copy()
    repaired = np.zeros(n, dtype=np.bool_)
    still_fallback = np.zeros(n, dtype=np.bool_)
    cluster = np.full(n, -1, dtype=np.int64)
    if not repair_clusters(_pairs(row, off, S_X_HAT, n), shield.plan_radii, pref, world.max_speeds,
                           _ellipses(world, shield, row), shield.position_bounds, shield.extra_velocity_errors,
                           shield.time_horizon, world.dt, shield.radius_margin, shield.safety_buffer, seeds, movable,
                           shield.area_normals, shield.area_offsets, _pairs(row, off, S_ESTIMATES, n),
                           world.max_thrusts, shield.repair_gate, out, repaired, still_fallback, cluster):
        return False
    for i in range(n):
        v_new[i, 0] = out[i, 0]
        v_new[i, 1] = out[i, 1]
        fallback[i] = fallback[i] and not repaired[i]
        out_b[B_REPAIRED * n + i] = repaired[i]
    return True


@njit(cache=True)
def _shield_commands(world, shield, row, counters, out_f, out_b, out_i):  # pragma: no cover - jitted
    """Algorithm 2, line 23: ``u = v_new - v_hat`` where the shield changed the velocity (the
    proposal itself elsewhere), the correction ``||u - u_prop||``; then whether every condition
    of the guarantee held this step (docs/safety.md) and the shield's counters."""
    n = world.radii.shape[0]
    off, oo = world.state_offsets, world.output_offsets
    shielded_commands_into(_pairs(out_f, oo, O_U_PROP, n), _pairs(out_f, oo, O_V_PROP, n),
                           _pairs(out_f, oo, O_V_NEW, n), _pairs(row, off, S_ESTIMATES, n),
                           _pairs(out_f, oo, O_U_SHIELD, n), _flags(out_b, B_CHANGED, n),
                           _values(out_f, oo, O_CORRECTION))
    holds = shield.horizon_covers_step and out_i[3 * n + W_DROPPED] == 0
    n_changed = n_clipped = n_fallback = n_saturated = n_repaired = 0
    for i in range(n):
        holds = holds and out_b[B_CONSISTENT * n + i] and not out_b[B_FALLBACK * n + i]
        holds = holds and not out_b[B_SATURATED * n + i]
        n_changed += out_b[B_CHANGED * n + i]
        n_clipped += out_b[B_PROPOSAL_CLIPPED * n + i]
        n_fallback += out_b[B_FALLBACK * n + i]
        n_saturated += out_b[B_SATURATED * n + i]
        n_repaired += out_b[B_REPAIRED * n + i]
    if world.position_error:  # docs/safety.md, section 8: the pairs are known to be apart
        holds = holds and shield.position_aware and shield.wind_shift_known
        if holds:
            holds = known_apart(_pairs(row, off, S_X_HAT, n), shield.known_apart_radii)
    out_i[3 * n + W_HOLDS] = holds
    counters[0] += 1
    counters[1] += n_changed
    counters[2] += n_clipped
    counters[3] += n_fallback
    counters[4] += n_saturated
    counters[5] += n_repaired
    counters[6] += out_i[3 * n + W_DROPPED]
    counters[7] += 0 if holds else 1


@njit(cache=True)
def known_apart(positions, radii):  # pragma: no cover - jitted
    """Every pair strictly farther apart than radii_A + radii_B (with position estimates and
    ``radii = r + rho``: "known to be apart", docs/safety.md section 8)."""
    n = positions.shape[0]
    for a in range(n):
        for c in range(a + 1, n):
            dx = positions[c, 0] - positions[a, 0]
            dy = positions[c, 1] - positions[a, 1]
            if not np.sqrt(dx * dx + dy * dy) > radii[a] + radii[c]:
                return False
    return True


# ------------------------------------------------------------------------------ the world's step


@njit(cache=True)
def _commands_from_actions(world, actions):  # pragma: no cover - jitted
    """The env's control inputs: ``a * u_max`` row by row with normalised actions, else the
    actions (a copy)."""
    out = actions.copy()
    if world.normalized:
        for i in range(actions.shape[0]):
            out[i, 0] = actions[i, 0] * world.action_scales[i]
            out[i, 1] = actions[i, 1] * world.action_scales[i]
    return out


@njit(cache=True)
def _shield_to_commands(world, u):  # pragma: no cover - jitted
    """The shield's commands as the env receives them: with normalised actions the shield hands
    the env ``u / u_max`` and the env multiplies back, ``(u / u_max) u_max`` (not always u)."""
    out = u.copy()
    if world.normalized:
        for i in range(u.shape[0]):
            out[i, 0] = (u[i, 0] / world.action_scales[i]) * world.action_scales[i]
            out[i, 1] = (u[i, 1] / world.action_scales[i]) * world.action_scales[i]
    return out


@njit(cache=True)
def _advance(world, row, counts, in_contact, actions, stage, rng, out_f, out_b, out_i):  # pragma: no cover
    """One step of the world's physics (:func:`.physics.advance_positions`), its cells, the
    position measurement, the rewards and the episode counters; the commands are the shield's
    (``stage`` has :data:`SHIELD_COMMANDS`), ``actions`` themselves (:data:`COMMANDS_GIVEN`)
    or the env's actions in its units."""
    n = world.radii.shape[0]
    off, oo = world.state_offsets, world.output_offsets
    if stage & SHIELD_COMMANDS:
        commands = _shield_to_commands(world, _pairs(out_f, oo, O_U_SHIELD, n))
    elif stage & COMMANDS_GIVEN:
        commands = actions.copy()
    else:
        commands = _commands_from_actions(world, actions)
    u, clipped = _clip_to_disc(commands, world.max_thrusts)  # assumption 7
    positions = _pairs(row, off, S_POSITIONS, n)
    start = positions.copy()
    costs = _values(row, off, S_COSTS)
    previous_costs = costs.copy()
    min_clear, touched, onsets, n_onsets, n_pairs, n_outside = advance_positions(
        u, start, _pairs(row, off, S_TRUE_WIND, n), world.dt, world.area, world.area_normals, world.area_offsets,
        world.radii, in_contact, positions, _pairs(row, off, S_VELOCITIES, n), _flags(out_b, B_OUTSIDE, n))
    applied = _pairs(row, off, S_COMMANDS, n)
    n_clipped = 0
    for i in range(n):
        applied[i, 0] = u[i, 0]
        applied[i, 1] = u[i, 1]
        out_b[B_CLIPPED * n + i] = clipped[i]
        out_b[B_TOUCHED * n + i] = touched[i]
        out_i[I_ONSETS * n + i] = onsets[i]
        out_f[oo[O_MIN_SEPARATION] + i] = min_clear[i]
        n_clipped += clipped[i]
    masses, centroids = _values(row, off, S_MASSES), _pairs(row, off, S_CENTROIDS, n)
    _cells(world, positions, masses, centroids, costs)  # 5. (2.5), (2.6), (2.3)
    counts[C_STEPS] += 1
    row[off[S_TIME]] = counts[C_STEPS] * world.dt
    _measure_positions(world, row, rng)
    _step_rewards(world, masses, positions, centroids, u, previous_costs, costs, touched, _values(out_f, oo, O_REWARDS))
    _count(world, row, counts, min_clear, n_onsets, n_pairs, n_outside, n_clipped, out_i)


@njit(cache=True)
def _count(world, row, counts, min_clear, n_onsets, n_pairs, n_outside, n_clipped, out_i):  # pragma: no cover
    """The step's counts into the episode counters (``SwarmWorld.metrics``) and the outputs."""
    n = world.radii.shape[0]
    counts[C_COLLISIONS] += n_onsets
    counts[C_CONTACT_STEPS] += n_pairs
    counts[C_BOUNDARY] += n_outside
    counts[C_CLIPPED] += n_clipped
    at = world.state_offsets[S_MIN_SEPARATION]
    for i in range(n if n > 1 else 0):
        if min_clear[i] < row[at]:
            row[at] = min_clear[i]
    w = 3 * n
    out_i[w + W_ONSETS] = n_onsets
    out_i[w + W_PAIRS] = n_pairs
    out_i[w + W_OUTSIDE] = n_outside
    out_i[w + W_CLIPPED] = n_clipped
    out_i[w + W_TRUNCATED] = counts[C_STEPS] >= world.max_cycles


@njit(cache=True)
def _cells(world, positions, masses, centroids, costs):  # pragma: no cover - jitted
    """Each swarm's Voronoi cells (2.1) at ``positions``: their masses (2.5) and centroids (2.6),
    and each swarm's coverage cost (2.3), summed in agent order (``np.bincount``'s)."""
    m, c, per_agent = _moments_core(positions, world.swarm_ids, world.area, world.density_kind, world.density_means,
                                    world.density_precisions, world.density_scales, world.density_base,
                                    world.density_bary, world.density_weights)
    for j in range(costs.shape[0]):
        costs[j] = 0.0
    for i in range(positions.shape[0]):
        masses[i] = m[i]
        centroids[i, 0] = c[i, 0]
        centroids[i, 1] = c[i, 1]
        costs[world.swarm_ids[i]] += per_agent[i]


@njit(cache=True)
def _measure_positions(world, row, rng):  # pragma: no cover - jitted
    """The position estimates ``x_hat = P_Q(x + zeta)``, ``||zeta|| <= rho`` (drawn as the wind
    error is, :func:`_errors`), and the cells each swarm computes from them; without a position
    error, copies of the true rows (nothing is drawn)."""
    n = world.radii.shape[0]
    off = world.state_offsets
    x, x_hat = _pairs(row, off, S_POSITIONS, n), _pairs(row, off, S_X_HAT, n)
    est_masses, est_centroids = _values(row, off, S_EST_MASSES), _pairs(row, off, S_EST_CENTROIDS, n)
    if not world.position_error:
        masses, centroids = _values(row, off, S_MASSES), _pairs(row, off, S_CENTROIDS, n)
        for i in range(n):
            x_hat[i, 0], x_hat[i, 1] = x[i, 0], x[i, 1]
            est_masses[i] = masses[i]
            est_centroids[i, 0], est_centroids[i, 1] = centroids[i, 0], centroids[i, 1]
        return
    zeta = _errors(world.position_discs, x, world.position_mode, _pairs(row, off, S_POSITION_BIAS, n),
                   world.position_mix, rng)
    for i in range(n):
        x_hat[i, 0] = x[i, 0] + zeta[i, 0]
        x_hat[i, 1] = x[i, 1] + zeta[i, 1]
    onto_area(x_hat, world.area, world.area_normals, world.area_offsets, np.empty(n, dtype=np.bool_))
    _cells(world, x_hat, est_masses, est_centroids, np.empty(world.n_swarms))


@njit(cache=True)
def _errors(S, positions, mode, bias, mix, rng):  # pragma: no cover - jitted
    """Measurement errors in the ellipses (or discs) S (4.9): toward each agent's nearest other
    (``adversarial``, nothing drawn), else ``E (mix beta + (1 - mix) eta_t)`` with eta_t from
    two doubles per agent (on the edge for ``boundary``)."""
    if mode == ERROR_ADVERSARIAL:
        return _adversarial_unchecked(S, _nearest_other_unchecked(positions))
    uniforms = np.empty((positions.shape[0], 2))
    draw_uniforms(rng, uniforms)
    return _combine(S, bias, uniforms, mix, mode == ERROR_BOUNDARY)


@njit(cache=True)
def _wind_at(world, points, into):  # pragma: no cover - jitted
    """v_d of a built-in field at (m, 2) points, into ``into``."""
    if world.wind_field == WIND_THESIS:
        v = _thesis_wind_unchecked(points)
        for i in range(points.shape[0]):
            into[i, 0], into[i, 1] = v[i, 0], v[i, 1]
        return
    for i in range(points.shape[0]):
        into[i, 0] = world.wind_velocity[0] if world.wind_field == WIND_UNIFORM else 0.0
        into[i, 1] = world.wind_velocity[1] if world.wind_field == WIND_UNIFORM else 0.0


@njit(cache=True)
def _measure(world, row, rng, wind_given):  # pragma: no cover - jitted
    """The wind at the agents, its ellipses (4.71)-(4.72) at the reading, this step's error xi
    (4.9) and estimate ``v_hat = v_d(x_hat) + xi`` (4.10). ``wind_given``: Python wrote v_d at
    the true positions and at the estimates (a wind callable)."""
    n = world.radii.shape[0]
    off = world.state_offsets
    x, x_hat = _pairs(row, off, S_POSITIONS, n), _pairs(row, off, S_X_HAT, n)
    v_d, read = _pairs(row, off, S_TRUE_WIND, n), _pairs(row, off, S_WIND_AT_X_HAT, n)
    if not wind_given:
        _wind_at(world, x, v_d)
        if world.position_error:
            _wind_at(world, x_hat, read)
        else:
            for i in range(n):
                read[i, 0], read[i, 1] = v_d[i, 0], v_d[i, 1]
    S = _uncertainty_ellipses_unchecked(read, world.wind_along, world.wind_across, world.wind_floor)
    xi = _errors(S, x, world.wind_error, _pairs(row, off, S_BIAS, n), world.wind_mix, rng)
    S_row = row[off[S_UNCERTAINTY]:off[S_UNCERTAINTY + 1]]
    errors, v_hat = _pairs(row, off, S_ERRORS, n), _pairs(row, off, S_ESTIMATES, n)
    for i in range(n):
        S_row[4 * i], S_row[4 * i + 1], S_row[4 * i + 2], S_row[4 * i + 3] = S[i, 0, 0], S[i, 0, 1], S[i, 1, 0], S[i, 1, 1]
        errors[i, 0], errors[i, 1] = xi[i, 0], xi[i, 1]
        v_hat[i, 0] = read[i, 0] + xi[i, 0]  # (4.10)
        v_hat[i, 1] = read[i, 1] + xi[i, 1]


@njit(cache=True)
def _observe(world, row, into):  # pragma: no cover - jitted
    """Every agent's observation row (:func:`~swarm_cov_env.observations.observation_rows`) from
    what the agents know: the estimates, the cells of the estimates, the wind estimates."""
    n = world.radii.shape[0]
    off = world.state_offsets
    rows = observation_rows(_pairs(row, off, S_X_HAT, n), _pairs(row, off, S_VELOCITIES, n), world.swarm_ids,
                            _pairs(row, off, S_ESTIMATES, n), _pairs(row, off, S_EST_CENTROIDS, n),
                            _values(row, off, S_EST_MASSES), world.n_neighbors, world.observation_offsets,
                            world.observation_low, world.observation_high)
    for i in range(n):
        for c in range(rows.shape[1]):
            into[i, c] = rows[i, c]


@njit(cache=True)
def _step_rewards(world, masses, end, centroids, u, previous_costs, costs, touched, rewards):  # pragma: no cover
    """Every agent's reward of the step into ``rewards`` (n,): ``scale (value - penalty
    [touched])``, ``value`` the step's ``-dt`` (2.10) (energy), ``-dt H_j`` (2.3) (swarm cost)
    or ``H_j(t) - H_j(t + dt)`` (coverage progress); ``costs`` the H_j after the step."""
    n = rewards.shape[0]
    scale, penalty, dt = world.reward_scale, world.reward_penalty, world.dt
    if world.reward_kind == REWARD_ENERGY:
        rates = energy_criterion_rates(masses, end, centroids, u, world.coverage_weights, world.energy_weights)
        for i in range(n):
            value = -dt * rates[i]  # (2.10) over one step
            rewards[i] = scale * (value - penalty * (1.0 if touched[i] else 0.0))
    elif world.reward_kind == REWARD_SWARM_COST:
        for i in range(n):
            value = -dt * costs[world.swarm_ids[i]]  # (2.3)
            rewards[i] = scale * (value - penalty * (1.0 if touched[i] else 0.0))
    else:
        for i in range(n):
            progress = previous_costs[world.swarm_ids[i]] - costs[world.swarm_ids[i]]
            rewards[i] = scale * (progress - penalty * (1.0 if touched[i] else 0.0))
