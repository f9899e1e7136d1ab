"""The world step, written once (thesis sections 2.1-2.6 and 4.1-4.3).

:func:`step_worlds` is the only compiled step of the package: the single env is a batch of one
world, :class:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv` a batch of B, and the shield's step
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
written v_d at the new positions and at the estimates). A neighbour limit's dropped pairs go into
a buffer the caller owns; a world whose pairs do not fit stops after its shield pass (outcome
:data:`NEEDS_ROOM`, nothing of its state written) and runs again once the buffer has grown.
:class:`~swarm_cov_env.core.batch.WorldBatch` is the one driver of these seams.

Every draw is a ``next_double`` of world b's own numpy bit generator (:mod:`.draws`), in the
order ``SwarmWorld``'s Python reference draws them (the tests keep that reference). The large
kernels (the ORCA pass, the joint repair, the cells, the contacts, the observations) are
:mod:`.units`, called by address, so that this module's compilation never repeats theirs.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from swarm_cov_env.kernels.coverage import clip_rows_to_disc, energy_criterion_rates, shielded_commands_into
from swarm_cov_env.kernels.wind import (
    adversarial_unchecked,
    combine_errors,
    nearest_other_unchecked,
    thesis_wind_unchecked,
    uncertainty_ellipses_unchecked,
)

from .draws import draw_uniforms, draw_unit_disc
from .layout import (
    OUTPUT_COUNTS,
    OUTPUT_FLAGS,
    OUTPUT_FLOATS,
    OUTPUT_WORLD_COUNTS,
    STATE_COUNTERS,
    STATE_FIELDS,
    read_shield,
    read_world,
    view_of,
)
from .physics import onto_area
from .units import (
    AT_CELL_MOMENTS,
    AT_CONTACTS_AT_REST,
    AT_CONTACTS_STEP,
    AT_JOINT_REPAIR,
    AT_OBSERVATIONS,
    AT_ORCA_FIRST_PASS,
    call_cell_moments,
    call_contacts_at_rest,
    call_contacts_step,
    call_joint_repair,
    call_observations,
    call_orca_first_pass,
)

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
    "NEEDS_ROOM",
    "NOT_FINITE",
    "WIND_NONE",
    "WIND_UNIFORM",
    "WIND_THESIS",
    "WIND_CALLABLE",
    "ERROR_UNIFORM",
    "ERROR_BOUNDARY",
    "ERROR_ADVERSARIAL",
    "REWARD_KINDS",
    "COST_KINDS",
    "SHIELD_COUNTERS",
    "known_apart",
    "errors_in_ellipses",
    "move_means",
]

#: Stages, bits of ``stages[b]``. With :data:`COMMANDS_GIVEN` an unshielded :data:`ADVANCE`
#: takes ``actions`` as control inputs u (``SwarmWorld.step``), not in the env's units.
RESET, SHIELD_PASS, SHIELD_COMMANDS, ADVANCE, MEASURE, WIND_GIVEN, COMMANDS_GIVEN = 1, 2, 4, 8, 16, 32, 64
#: Outcomes, ``out_i[b, outcome]``: the stages ran; an action was NaN or infinite (nothing of
#: that world was written or drawn); a cluster waits for Python's repair; the wind at the new
#: positions waits for Python's callable. The last two are the seams (outcome >= DEFERRED).
DONE, NOT_FINITE, DEFERRED, NEEDS_WIND, NEEDS_ROOM = 0, 1, 2, 3, 4

WIND_NONE, WIND_UNIFORM, WIND_THESIS, WIND_CALLABLE = 0, 1, 2, 3
ERROR_UNIFORM, ERROR_BOUNDARY, ERROR_ADVERSARIAL = 0, 1, 2
REWARD_ENERGY, REWARD_SWARM_COST, REWARD_COVERAGE_PROGRESS = 0, 1, 2
#: ``RewardConfig.kind`` as the step knows it.
REWARD_KINDS = {"energy": REWARD_ENERGY, "swarm_cost": REWARD_SWARM_COST, "coverage_progress": REWARD_COVERAGE_PROGRESS}
COST_CONTACT, COST_NEAR_MISS, COST_INTERVENTION = 0, 1, 2
#: ``CostConfig.kind`` as the step knows it.
COST_KINDS = {"contact": COST_CONTACT, "near_miss": COST_NEAR_MISS, "intervention": COST_INTERVENTION}

#: The shield's episode counters (``OrcaShield.shield_metrics``), in the order of a counter row.
SHIELD_COUNTERS = ("steps", "interventions", "clipped_proposals", "fallback_steps", "saturated_steps",
                   "repaired_steps", "dropped_pairs", "guarantee_violated_steps")

_S = {name: k for k, (name, _) in enumerate(STATE_FIELDS)}
(S_POSITIONS, S_VELOCITIES, S_COMMANDS, S_TRUE_WIND, S_UNCERTAINTY, S_ERRORS, S_ESTIMATES, S_BIAS, S_POSITION_BIAS,
 S_X_HAT, S_WIND_AT_X_HAT, S_EST_MASSES, S_EST_CENTROIDS, S_MASSES, S_CENTROIDS, S_COSTS, S_TIME,
 S_MIN_SEPARATION, S_IN_MODEL, S_DENSITY_MEANS, S_DENSITY_VELOCITIES) = (_S[name] for name, _ in STATE_FIELDS)
C_STEPS, C_COLLISIONS, C_CONTACT_STEPS, C_BOUNDARY, C_CLIPPED = range(len(STATE_COUNTERS))
_F = {name: k for k, (name, _) in enumerate(OUTPUT_FLOATS)}
(O_REWARDS, O_MIN_SEPARATION, O_MAX_VIOLATION, O_CORRECTION, O_COST, O_U_PROP, O_V_PROP, O_V_PREF, O_V_NEW,
 O_U_SHIELD) = (_F[name] for name, _ in OUTPUT_FLOATS)
(B_CLIPPED, B_OUTSIDE, B_TOUCHED, B_PROPOSAL_CLIPPED, B_FALLBACK, B_SATURATED, B_REPAIRED, B_CHANGED,
 B_CONSISTENT) = range(len(OUTPUT_FLAGS))
I_ONSETS, I_NEIGHBORS, I_DROPPED = range(len(OUTPUT_COUNTS))
(W_OUTCOME, W_ONSETS, W_PAIRS, W_OUTSIDE, W_CLIPPED, W_DROPPED, W_TRUNCATED, W_HOLDS) = range(len(OUTPUT_WORLD_COUNTS))


# ------------------------------------------------------------------------------ views


class WorldState(NamedTuple):
    """World b's state as views of its slab rows (:data:`~.layout.STATE_FIELDS`; ``scalars`` is
    (time, min_separation, wind_errors_in_model), ``density_means`` and ``density_velocities``
    (c, 2) the mixture's moving means, ``counts`` the episode counters, ``in_contact`` (n, n))."""

    positions: np.ndarray
    velocities: np.ndarray
    commands: np.ndarray
    true_wind: np.ndarray
    uncertainty: np.ndarray
    measurement_errors: np.ndarray
    wind_estimates: np.ndarray
    bias_directions: np.ndarray
    position_bias_directions: np.ndarray
    position_estimates: np.ndarray
    wind_at_estimates: np.ndarray
    estimate_cell_masses: np.ndarray
    estimate_cell_centroids: np.ndarray
    cell_masses: np.ndarray
    cell_centroids: np.ndarray
    coverage_costs: np.ndarray
    scalars: np.ndarray
    density_means: np.ndarray
    density_velocities: np.ndarray
    counts: np.ndarray
    in_contact: np.ndarray


class StepRow(NamedTuple):
    """World b's outputs of one call as views of its output rows (:data:`~.layout.OUTPUT_FLOATS`,
    :data:`~.layout.OUTPUT_FLAGS`, :data:`~.layout.OUTPUT_COUNTS`; ``world`` the per-world counts
    of :data:`~.layout.OUTPUT_WORLD_COUNTS`)."""

    rewards: np.ndarray
    min_separation: np.ndarray
    max_violation: np.ndarray
    correction: np.ndarray
    cost: np.ndarray
    u_prop: np.ndarray
    v_prop: np.ndarray
    v_pref: np.ndarray
    v_new: np.ndarray
    u_shield: np.ndarray
    action_clipped: np.ndarray
    boundary_contact: np.ndarray
    collision: np.ndarray
    proposal_clipped: np.ndarray
    fallback: np.ndarray
    saturated: np.ndarray
    repaired: np.ndarray
    intervened: np.ndarray
    model_consistent: np.ndarray
    collision_onsets: np.ndarray
    n_neighbors: np.ndarray
    dropped_pairs: np.ndarray
    world: np.ndarray


@njit(cache=True, inline="always")
def _state_of(world, row, counts, in_contact):  # pragma: no cover - jitted
    """World b's :class:`WorldState` (views of ``row`` (F,), ``counts`` (5,) and ``in_contact``)."""
    n = world.radii.shape[0]
    c = world.density_velocities.shape[0]
    o = world.state_offsets
    return WorldState(
        view_of(row, o[S_POSITIONS], (n, 2)), view_of(row, o[S_VELOCITIES], (n, 2)),
        view_of(row, o[S_COMMANDS], (n, 2)), view_of(row, o[S_TRUE_WIND], (n, 2)),
        view_of(row, o[S_UNCERTAINTY], (n, 2, 2)), view_of(row, o[S_ERRORS], (n, 2)),
        view_of(row, o[S_ESTIMATES], (n, 2)), view_of(row, o[S_BIAS], (n, 2)),
        view_of(row, o[S_POSITION_BIAS], (n, 2)), view_of(row, o[S_X_HAT], (n, 2)),
        view_of(row, o[S_WIND_AT_X_HAT], (n, 2)), row[o[S_EST_MASSES]:o[S_EST_MASSES + 1]],
        view_of(row, o[S_EST_CENTROIDS], (n, 2)), row[o[S_MASSES]:o[S_MASSES + 1]],
        view_of(row, o[S_CENTROIDS], (n, 2)), row[o[S_COSTS]:o[S_COSTS + 1]],
        row[o[S_TIME]:o[S_IN_MODEL + 1]], view_of(row, o[S_DENSITY_MEANS], (c, 2)),
        view_of(row, o[S_DENSITY_VELOCITIES], (c, 2)), counts, in_contact,
    )


@njit(cache=True, inline="always")
def _outputs_of(world, f, b, i):  # pragma: no cover - jitted
    """World b's :class:`StepRow` (views of its rows of the three output slabs)."""
    n = world.radii.shape[0]
    o = world.output_offsets
    return StepRow(
        f[o[O_REWARDS]:o[O_REWARDS + 1]], f[o[O_MIN_SEPARATION]:o[O_MIN_SEPARATION + 1]],
        f[o[O_MAX_VIOLATION]:o[O_MAX_VIOLATION + 1]], f[o[O_CORRECTION]:o[O_CORRECTION + 1]],
        f[o[O_COST]:o[O_COST + 1]], view_of(f, o[O_U_PROP], (n, 2)), view_of(f, o[O_V_PROP], (n, 2)),
        view_of(f, o[O_V_PREF], (n, 2)), view_of(f, o[O_V_NEW], (n, 2)),
        view_of(f, o[O_U_SHIELD], (n, 2)),
        b[B_CLIPPED * n:(B_CLIPPED + 1) * n], b[B_OUTSIDE * n:(B_OUTSIDE + 1) * n],
        b[B_TOUCHED * n:(B_TOUCHED + 1) * n], b[B_PROPOSAL_CLIPPED * n:(B_PROPOSAL_CLIPPED + 1) * n],
        b[B_FALLBACK * n:(B_FALLBACK + 1) * n], b[B_SATURATED * n:(B_SATURATED + 1) * n],
        b[B_REPAIRED * n:(B_REPAIRED + 1) * n], b[B_CHANGED * n:(B_CHANGED + 1) * n],
        b[B_CONSISTENT * n:(B_CONSISTENT + 1) * n],
        i[I_ONSETS * n:(I_ONSETS + 1) * n], i[I_NEIGHBORS * n:(I_NEIGHBORS + 1) * n],
        i[I_DROPPED * n:(I_DROPPED + 1) * n], i[3 * n:],
    )


# ------------------------------------------------------------------------------ the batch


@njit(cache=True)
def step_worlds(stages, world_f, world_i, shield_f, shield_i, state_f, state_i, contacts, counters, actions, others,
                rng, units, out_f, out_b, out_i, observations, dropped, n_dropped):  # pragma: no cover - jitted
    """Run ``stages[b]`` for every world b with a non-zero entry (see the module docstring).

    Args:
        stages: (B,) int64 bits (:data:`RESET`, ...).
        world_f, world_i: the packed :class:`~.layout.WorldConstants`, (1, .) shared by every
            world or (B, .) one row per world (a scenario family's worlds differ).
        shield_f, shield_i: the packed :class:`~.layout.ShieldConstants`, (1, .) or (B, .) as
            well (a bare world's batch passes :data:`~.layout.NO_SHIELD`, and asks for no stage
            of the shield).
        state_f: (B, F) float state (:data:`~.layout.STATE_FIELDS`); state_i: (B, 5) int
            counters (:data:`~.layout.STATE_COUNTERS`); contacts: (B, n, n) bool pairs in
            contact. Updated in place.
        counters: (B, 8) int64 shield counters (:data:`SHIELD_COUNTERS`), updated in place.
        actions: (B, n, 2) float64, the proposals (shielded) or the env's actions (bare), in
            the env's units (``u / u_max`` with normalised actions).
        others: (B, n, 2) what the others assume each agent prefers (the shield's ``"model"``
            mode), or (B, 0, 2) (``"proposed"``: the proposals' own preferences).
        rng: (B, 2) int64, world b's bit generator (:func:`~.draws.bit_generator_addresses`).
        units: the addresses of :mod:`.units` (:func:`~.linking.unit_addresses`).
        out_f, out_b, out_i: (B, .) the step's outputs (:class:`StepRow`); ``out_i[b]`` ends with
            world b's per-world counts, the first of them its outcome.
        observations: (B, n, d) float32, written where :data:`MEASURE` completes.
        dropped: (P, 3) int64, rows (b, i, j) from row ``n_dropped`` on: in world b agent i
            ignored agent j because of the shield's neighbour limits although they could meet
            within tau (none in exact mode).

    Returns:
        The number of rows of ``dropped`` in use (``n_dropped`` plus this call's). A world whose
        rows do not fit reports :data:`NEEDS_ROOM` (its count of them in its ``dropped`` count).
        (An int, not an array: returning an array costs a numpy object per call, 1.5 us.)
    """
    worlds_differ, shields_differ = world_f.shape[0] > 1, shield_f.shape[0] > 1
    for b in range(stages.shape[0]):
        stage = stages[b]
        if stage == 0:
            continue
        # World b's constants: its own row, or the one row all share (read in one place: an
        # inlined reader is compiled at every place it is written).
        row, shield_row = (b if worlds_differ else 0), (b if shields_differ else 0)
        world = read_world(world_f[row], world_i[row])
        shield = read_shield(shield_f[shield_row], shield_i[shield_row])
        st = _state_of(world, state_f[b], state_i[b], contacts[b])
        out = _outputs_of(world, out_f[b], out_b[b], out_i[b])
        out.world[W_OUTCOME] = DONE
        if stage & RESET:
            _reset(world, st, rng[b], units, out)
        if stage & SHIELD_PASS:
            outcome, pairs = _shield_pass(world, shield, st, actions[b], others[b], units, out)
            if n_dropped + pairs.shape[0] > dropped.shape[0]:
                out.world[W_OUTCOME] = NEEDS_ROOM  # before anything of the state is written
                continue
            n_dropped = _with_pairs(dropped, n_dropped, b, pairs)
            if outcome != DONE:
                out.world[W_OUTCOME] = outcome
                continue
        if stage & SHIELD_COMMANDS:
            _shield_commands(world, shield, st, counters[b], out)
        if stage & ADVANCE:
            if not stage & SHIELD_COMMANDS and not _finite(actions[b]):
                out.world[W_OUTCOME] = NOT_FINITE
                continue
            _advance(world, st, actions[b], stage, rng[b], units, out)
        if stage & MEASURE:
            if world.wind_field == WIND_CALLABLE and not stage & WIND_GIVEN:
                out.world[W_OUTCOME] = NEEDS_WIND
                continue
            _measure(world, st, rng[b], stage & WIND_GIVEN != 0)
            _observe(world, st, units, observations[b])
    return n_dropped


@njit(cache=True, inline="always")
def _with_pairs(dropped, at, b, pairs):  # pragma: no cover - jitted
    """World b's (p, 2) pairs as rows (b, i, j) of ``dropped`` from row ``at``; returns the next free row."""
    for p in range(pairs.shape[0]):
        dropped[at + p, 0] = b
        dropped[at + p, 1] = pairs[p, 0]
        dropped[at + p, 2] = pairs[p, 1]
    return at + pairs.shape[0]


@njit(cache=True, inline="always")
def _finite(rows):  # pragma: no cover - jitted
    for i in range(rows.shape[0]):
        if not (math.isfinite(rows[i, 0]) and math.isfinite(rows[i, 1])):
            return False
    return True


# ------------------------------------------------------------------------------ reset


@njit(cache=True, inline="always")
def _reset(world, st, rng, units, out):  # pragma: no cover - jitted
    """A new episode from the positions in the state: zero velocities, commands and counters, the
    contacts at rest (their clearances are the reset's ``min_separation``), the bias directions
    of the wind error (4.9) and of the position error, the cells and the position measurement."""
    n = world.radii.shape[0]
    for i in range(n):
        for c in range(2):
            st.velocities[i, c] = 0.0
            st.commands[i, c] = 0.0
    for k in range(st.counts.shape[0]):
        st.counts[k] = 0
    for a in range(n):
        for c in range(n):
            st.in_contact[a, c] = False
    clearance = call_contacts_at_rest(units[AT_CONTACTS_AT_REST], st.positions, world.radii, st.in_contact)
    smallest = np.inf
    for i in range(n):
        out.min_separation[i] = clearance[i]
        smallest = min(smallest, clearance[i])
        for flags in (out.action_clipped, out.boundary_contact, out.collision):
            flags[i] = False
        out.collision_onsets[i] = 0
        out.cost[i] = 0.0
    st.scalars[0] = 0.0
    st.scalars[1] = smallest if n > 1 else np.inf
    draw_unit_disc(rng, st.bias_directions)
    if world.position_error:  # drawn only then: the stream is unchanged without one
        draw_unit_disc(rng, st.position_bias_directions)
    for k in range(world.density_means.shape[0]):  # the mixture at t = 0
        for c in range(2):
            st.density_means[k, c] = world.density_means[k, c]
            st.density_velocities[k, c] = world.density_velocities[k, c]
    _cells(world, st, units, st.positions, st.cell_masses, st.cell_centroids, st.coverage_costs)
    _measure_positions(world, st, rng, units)


# ------------------------------------------------------------------------------ shield


@njit(cache=True, inline="always")
def _shield_pass(world, shield, st, actions, others, units, out):  # pragma: no cover - jitted
    """Algorithm 2 up to the ORCA velocities for one world: writes u_prop, proposal_clipped,
    v_prop, v_pref, v_new, fallback, saturated, repaired, max_violation, n_neighbors, dropped
    and model_consistent. Returns (outcome, the (p, 2) pairs a neighbour limit dropped)."""
    n = world.radii.shape[0]
    if not _finite(actions):
        return NOT_FINITE, np.empty((0, 2), dtype=np.int64)
    up, clipped = clip_rows_to_disc(_commands_from_actions(world, actions), world.max_thrusts)  # assumption 7
    for i in range(n):
        out.u_prop[i, 0] = up[i, 0]
        out.u_prop[i, 1] = up[i, 1]
        out.proposal_clipped[i] = clipped[i]
        out.v_prop[i, 0] = up[i, 0] + st.wind_estimates[i, 0]  # inverse of (4.12)
        out.v_prop[i, 1] = up[i, 1] + st.wind_estimates[i, 1]
    pref, _ = clip_rows_to_disc(out.v_prop, world.max_speeds)
    assumed = pref if others.shape[0] == 0 else others
    for i in range(n):
        out.v_pref[i, 0] = pref[i, 0]
        out.v_pref[i, 1] = pref[i, 1]
        out.model_consistent[i] = assumed[i, 0] == pref[i, 0] and assumed[i, 1] == pref[i, 1]
    S = _ellipses(shield, st)
    pairs = call_orca_first_pass(
        units[AT_ORCA_FIRST_PASS], st.position_estimates, shield.plan_radii, pref, assumed, world.max_speeds, S,
        shield.area_normals, shield.area_offsets, st.wind_estimates, world.max_thrusts, shield.polygon_normals,
        shield.apothem, shield.time_horizon, world.dt, shield.radius_margin, shield.safety_buffer, shield.search,
        shield.neighbor_dist, shield.max_neighbors, shield.position_bounds, shield.extra_velocity_errors, out.v_new,
        out.fallback, out.saturated, out.max_violation, out.n_neighbors, np.empty(0), np.empty(0, dtype=np.int64),
    )
    infeasible = False
    for i in range(n):
        out.repaired[i] = False
        out.dropped_pairs[i] = 0
        infeasible = infeasible or out.fallback[i] or out.saturated[i]
    for p in range(pairs.shape[0]):
        out.dropped_pairs[pairs[p, 0]] += 1  # row (i, j): agent i ignored j
    out.world[W_DROPPED] = pairs.shape[0]
    if shield.joint_repair and infeasible and not _repair(world, shield, st, pref, S, units, out):
        return DEFERRED, pairs
    return DONE, pairs


@njit(cache=True, inline="always")
def _ellipses(shield, st):  # pragma: no cover - jitted
    """The wind-error ellipses S the shield plans with: none (0, 2, 2) in a calm world."""
    if shield.calm:
        return np.zeros((0, 2, 2))
    return st.uncertainty


@njit(cache=True, inline="always")
def _repair(world, shield, st, pref, S, units, out):  # pragma: no cover - jitted
    """The joint repair of the clusters tied to an infeasible or saturated agent (the saturated
    ones fixed), as ``safe_velocities(..., joint_repair=True)`` does it: writes v_new, fallback
    (``fallback & ~repaired``) and repaired, and returns True; False where a cluster is too
    large or uncertain for the compiled solver (the outputs then stay the first pass's)."""
    n = world.radii.shape[0]
    seeds = np.empty(n, dtype=np.bool_)
    movable = np.empty(n, dtype=np.bool_)
    any_seed = False
    for i in range(n):
        seeds[i] = out.fallback[i] or out.saturated[i]
        movable[i] = not out.saturated[i]
        any_seed = any_seed or (seeds[i] and movable[i])
    if not any_seed:  # nothing to repair: the first pass as it is
        return True
    velocities = out.v_new.copy()
    repaired = np.zeros(n, dtype=np.bool_)
    still_fallback = np.zeros(n, dtype=np.bool_)
    cluster = np.full(n, -1, dtype=np.int64)
    if not call_joint_repair(units[AT_JOINT_REPAIR], st.position_estimates, shield.plan_radii, pref,
                             world.max_speeds, S, shield.position_bounds, shield.extra_velocity_errors,
                             shield.time_horizon, world.dt, shield.radius_margin, shield.safety_buffer, seeds, movable,
                             shield.area_normals, shield.area_offsets, st.wind_estimates, world.max_thrusts,
                             shield.repair_gate, velocities, repaired, still_fallback, cluster):
        return False
    for i in range(n):
        out.v_new[i, 0] = velocities[i, 0]
        out.v_new[i, 1] = velocities[i, 1]
        out.fallback[i] = out.fallback[i] and not repaired[i]
        out.repaired[i] = repaired[i]
    return True


@njit(cache=True, inline="always")
def _shield_commands(world, shield, st, counters, out):  # pragma: no cover - jitted
    """Algorithm 2, line 23: ``u = v_new - v_hat`` where the shield changed the velocity (the
    proposal itself elsewhere), the correction ``||u - u_prop||``; then whether every condition
    of the guarantee held this step (docs/safety.md) and the shield's counters."""
    n = world.radii.shape[0]
    shielded_commands_into(out.u_prop, out.v_prop, out.v_new, st.wind_estimates, out.u_shield, out.intervened,
                           out.correction)
    _intervention_costs(world, out)
    # The theorem's premises known before the step: tau >= dt, no pair dropped, and every true
    # wind error of the estimates planned with inside its modelled ellipse.
    holds = shield.horizon_covers_step and out.world[W_DROPPED] == 0 and st.scalars[2] != 0.0
    n_changed = n_clipped = n_fallback = n_saturated = n_repaired = 0
    for i in range(n):
        holds = holds and out.model_consistent[i] and not out.fallback[i] and not out.saturated[i]
        n_changed += out.intervened[i]
        n_clipped += out.proposal_clipped[i]
        n_fallback += out.fallback[i]
        n_saturated += out.saturated[i]
        n_repaired += out.repaired[i]
    if world.position_error:  # docs/safety.md, section 8: the pairs are known to be apart
        holds = holds and shield.position_aware and shield.wind_shift_known
        if holds:
            holds = known_apart(st.position_estimates, shield.known_apart_radii)
    out.world[W_HOLDS] = holds
    counters[0] += 1
    counters[1] += n_changed
    counters[2] += n_clipped
    counters[3] += n_fallback
    counters[4] += n_saturated
    counters[5] += n_repaired
    counters[6] += out.world[W_DROPPED]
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


@njit(cache=True, inline="always")
def _commands_from_actions(world, actions):  # pragma: no cover - jitted
    """The env's control inputs: ``a * u_max`` row by row with normalised actions, else the
    actions (a copy)."""
    out = actions.copy()
    if world.normalized:
        for i in range(actions.shape[0]):
            out[i, 0] = actions[i, 0] * world.action_scales[i]
            out[i, 1] = actions[i, 1] * world.action_scales[i]
    return out


@njit(cache=True, inline="always")
def _commands_of(world, stage, actions, out):  # pragma: no cover - jitted
    """The commands of an :data:`ADVANCE`: the shield's (``stage`` has :data:`SHIELD_COMMANDS`;
    with normalised actions the shield hands the env ``u / u_max`` and the env multiplies back,
    ``(u / u_max) u_max``, not always u), ``actions`` themselves (:data:`COMMANDS_GIVEN`), or
    the env's actions in its units."""
    if stage & SHIELD_COMMANDS:
        commands = out.u_shield.copy()
        if world.normalized:
            for i in range(commands.shape[0]):
                commands[i, 0] = (commands[i, 0] / world.action_scales[i]) * world.action_scales[i]
                commands[i, 1] = (commands[i, 1] / world.action_scales[i]) * world.action_scales[i]
        return commands
    if stage & COMMANDS_GIVEN:
        return actions.copy()
    return _commands_from_actions(world, actions)


@njit(cache=True, inline="always")
def _advance(world, st, actions, stage, rng, units, out):  # pragma: no cover - jitted
    """One step of the world's physics: the actuator disc (assumption 7), forward Euler (4.1),
    the wall, the contacts over the step (2.20); then its cells, the position measurement, the
    rewards and the episode counters."""
    n = world.radii.shape[0]
    u, clipped = clip_rows_to_disc(_commands_of(world, stage, actions, out), world.max_thrusts)
    start = st.positions.copy()
    previous_costs = st.coverage_costs.copy()
    for i in range(n):
        st.positions[i, 0] = start[i, 0] + world.dt * (u[i, 0] + st.true_wind[i, 0])  # (4.1)
        st.positions[i, 1] = start[i, 1] + world.dt * (u[i, 1] + st.true_wind[i, 1])
    n_outside = onto_area(st.positions, world.area, world.area_normals, world.area_offsets, out.boundary_contact)
    min_clear, touched, onsets, n_onsets, n_pairs = call_contacts_step(
        units[AT_CONTACTS_STEP], start, st.positions, world.radii, st.in_contact)
    n_clipped = 0
    for i in range(n):
        st.velocities[i, 0] = (st.positions[i, 0] - start[i, 0]) / world.dt
        st.velocities[i, 1] = (st.positions[i, 1] - start[i, 1]) / world.dt
        st.commands[i, 0] = u[i, 0]
        st.commands[i, 1] = u[i, 1]
        out.action_clipped[i] = clipped[i]
        out.collision[i] = touched[i]
        out.collision_onsets[i] = onsets[i]
        out.min_separation[i] = min_clear[i]
        n_clipped += clipped[i]
    _step_costs(world, stage, touched, min_clear, out)
    if world.density_moving:  # the density at t + dt
        move_means(st.density_means, st.density_velocities, world.dt, world.area_normals, world.area_offsets)
    _cells(world, st, units, st.positions, st.cell_masses, st.cell_centroids, st.coverage_costs)  # (2.5), (2.6), (2.3)
    st.counts[C_STEPS] += 1
    st.scalars[0] = st.counts[C_STEPS] * world.dt
    _measure_positions(world, st, rng, units)
    _step_rewards(world, st, u, previous_costs, touched, out.rewards)
    st.counts[C_COLLISIONS] += n_onsets
    st.counts[C_CONTACT_STEPS] += n_pairs
    st.counts[C_BOUNDARY] += n_outside
    st.counts[C_CLIPPED] += n_clipped
    for i in range(n if n > 1 else 0):
        if min_clear[i] < st.scalars[1]:
            st.scalars[1] = min_clear[i]
    out.world[W_ONSETS] = n_onsets
    out.world[W_PAIRS] = n_pairs
    out.world[W_OUTSIDE] = n_outside
    out.world[W_CLIPPED] = n_clipped
    out.world[W_TRUNCATED] = st.counts[C_STEPS] >= world.max_cycles


@njit(cache=True, inline="always")
def _step_costs(world, stage, touched, min_clear, out):  # pragma: no cover - jitted
    """Every agent's safety cost of the step into ``out.cost``
    (:class:`~swarm_cov_env.config.CostConfig`): 1.0 for a contact (2.20) in the step, or for a
    smallest clearance below the margin; the shield's correction is written with its commands
    (:func:`_intervention_costs`), and is 0.0 where no shield's commands were applied."""
    n = touched.shape[0]
    kind = world.cost_kind
    for i in range(n):
        if kind == COST_CONTACT:
            out.cost[i] = 1.0 if touched[i] else 0.0
        elif kind == COST_NEAR_MISS:
            out.cost[i] = 1.0 if min_clear[i] < world.cost_margin else 0.0
        elif not stage & SHIELD_COMMANDS:
            out.cost[i] = 0.0  # nothing intervened


@njit(cache=True, inline="always")
def _intervention_costs(world, out):  # pragma: no cover - jitted
    """The ``"intervention"`` cost: the shield's correction ``||u - u_prop||`` (or its square)."""
    if world.cost_kind != COST_INTERVENTION:
        return
    for i in range(out.cost.shape[0]):
        c = out.correction[i]
        out.cost[i] = c * c if world.cost_squared else c


@njit(cache=True, inline="always")
def _cells(world, st, units, positions, masses, centroids, costs):  # pragma: no cover - jitted
    """Each swarm's Voronoi cells (2.1) at ``positions``: their masses (2.5) and centroids (2.6),
    and each swarm's coverage cost (2.3), summed in agent order (``np.bincount``'s), under the
    density at the state's time (its means ``st.density_means``)."""
    m, c, per_agent = call_cell_moments(units[AT_CELL_MOMENTS], positions, world.swarm_ids, world.area,
                                        world.density_kind, st.density_means, world.density_precisions,
                                        world.density_scales, world.density_base, world.density_bary,
                                        world.density_weights)
    for j in range(costs.shape[0]):
        costs[j] = 0.0
    for i in range(positions.shape[0]):
        masses[i] = m[i]
        centroids[i, 0] = c[i, 0]
        centroids[i, 1] = c[i, 1]
        costs[world.swarm_ids[i]] += per_agent[i]


@njit(cache=True)
def move_means(means, velocities, dt, normals, offsets):  # pragma: no cover - jitted
    """One step ``dt`` of a moving density's means, in place: ``mu += dt v``, and a mean the step
    carries across an edge of the area ``normals . x <= offsets`` is reflected back across it,
    its velocity with it (a specular bounce; repeated for a corner)."""
    for k in range(means.shape[0]):
        x = means[k, 0] + dt * velocities[k, 0]
        y = means[k, 1] + dt * velocities[k, 1]
        for _ in range(4):
            bounced = False
            for e in range(normals.shape[0]):
                nx, ny = normals[e, 0], normals[e, 1]
                excess = nx * x + ny * y - offsets[e]
                if excess > 0.0:
                    x -= 2.0 * excess * nx
                    y -= 2.0 * excess * ny
                    along = nx * velocities[k, 0] + ny * velocities[k, 1]
                    if along > 0.0:
                        velocities[k, 0] -= 2.0 * along * nx
                        velocities[k, 1] -= 2.0 * along * ny
                    bounced = True
            if not bounced:
                break
        means[k, 0], means[k, 1] = x, y


@njit(cache=True, inline="always")
def _measure_positions(world, st, rng, units):  # pragma: no cover - jitted
    """The position estimates ``x_hat = P_Q(x + zeta)``, ``||zeta|| <= rho`` (drawn as the wind
    error is, :func:`_errors`), and the cells each swarm computes from them; without a position
    error, copies of the true rows (nothing is drawn)."""
    n = world.radii.shape[0]
    x, x_hat = st.positions, st.position_estimates
    if not world.position_error:
        for i in range(n):
            x_hat[i, 0], x_hat[i, 1] = x[i, 0], x[i, 1]
            st.estimate_cell_masses[i] = st.cell_masses[i]
            st.estimate_cell_centroids[i, 0] = st.cell_centroids[i, 0]
            st.estimate_cell_centroids[i, 1] = st.cell_centroids[i, 1]
        return
    zeta = _errors(world.position_discs, x, world.position_mode, st.position_bias_directions, world.position_mix, rng)
    for i in range(n):
        x_hat[i, 0] = x[i, 0] + zeta[i, 0]
        x_hat[i, 1] = x[i, 1] + zeta[i, 1]
    onto_area(x_hat, world.area, world.area_normals, world.area_offsets, np.empty(n, dtype=np.bool_))
    _cells(world, st, units, x_hat, st.estimate_cell_masses, st.estimate_cell_centroids, np.empty(world.n_swarms))


@njit(cache=True, inline="always")
def _errors(S, positions, mode, bias, mix, rng):  # pragma: no cover - jitted
    """Measurement errors in the ellipses (or discs) S (4.9): toward each agent's nearest other
    (``adversarial``, nothing drawn), else ``E (mix beta + (1 - mix) eta_t)`` with eta_t from
    two doubles per agent (on the edge for ``boundary``)."""
    if mode == ERROR_ADVERSARIAL:
        return adversarial_unchecked(S, nearest_other_unchecked(positions))
    uniforms = np.empty((positions.shape[0], 2))
    draw_uniforms(rng, uniforms)
    return combine_errors(S, bias, uniforms, mix, mode == ERROR_BOUNDARY)


@njit(cache=True, inline="always")
def _wind_at(world, points, into):  # pragma: no cover - jitted
    """v_d of a built-in field at (m, 2) points, into ``into``."""
    if world.wind_field == WIND_THESIS:
        v = thesis_wind_unchecked(points)
        for i in range(points.shape[0]):
            into[i, 0], into[i, 1] = v[i, 0], v[i, 1]
        return
    uniform = world.wind_field == WIND_UNIFORM
    for i in range(points.shape[0]):
        into[i, 0] = world.wind_velocity[0] if uniform else 0.0
        into[i, 1] = world.wind_velocity[1] if uniform else 0.0


@njit(cache=True, inline="always")
def _measure(world, st, rng, wind_given):  # pragma: no cover - jitted
    """The wind at the agents, its ellipses (4.71)-(4.72) at the reading, this step's error xi
    (4.9) and estimate ``v_hat = v_d(x_hat) + xi`` (4.10). ``wind_given``: Python wrote v_d at
    the true positions and at the estimates (a wind callable)."""
    n = world.radii.shape[0]
    v_d, read = st.true_wind, st.wind_at_estimates
    if not wind_given:
        _wind_at(world, st.positions, v_d)
        if world.position_error:
            _wind_at(world, st.position_estimates, read)
        else:
            for i in range(n):
                read[i, 0], read[i, 1] = v_d[i, 0], v_d[i, 1]
    S = uncertainty_ellipses_unchecked(read, world.wind_along, world.wind_across, world.wind_floor)
    xi = _errors(S, st.positions, world.wind_error, st.bias_directions, world.wind_mix, rng)
    k = world.wind_error_scale
    if k != 1.0:
        # A misspecified model: the true error is k times the one drawn in the modelled ellipse
        # (in the ellipse scaled by k, every mode's draw being linear in the ellipse's factor);
        # the modelled S stays the agents' and the shield's.
        for i in range(n):
            xi[i, 0] *= k
            xi[i, 1] *= k
    # The guarantee's premise for the next step: every xi in its modelled ellipse (true by
    # construction unless the model is misspecified past it).
    st.scalars[2] = 1.0 if k <= 1.0 or errors_in_ellipses(xi, S) else 0.0
    for i in range(n):
        for r in range(2):
            st.uncertainty[i, r, 0] = S[i, r, 0]
            st.uncertainty[i, r, 1] = S[i, r, 1]
        st.measurement_errors[i, 0], st.measurement_errors[i, 1] = xi[i, 0], xi[i, 1]
        st.wind_estimates[i, 0] = read[i, 0] + xi[i, 0]  # (4.10)
        st.wind_estimates[i, 1] = read[i, 1] + xi[i, 1]


@njit(cache=True)
def errors_in_ellipses(xi, S):  # pragma: no cover - jitted
    """Whether every error ``xi[i]`` lies in its ellipse ``{z : z^T S_i^-1 z <= 1}`` (4.9), to a
    relative 1e-9: ``z^T adj(S) z <= det(S)`` for an invertible S; a zero S holds only z = 0; a
    singular, non-zero S (a segment) is not checked and counts as outside."""
    for i in range(xi.shape[0]):
        a, b, d = S[i, 0, 0], S[i, 0, 1], S[i, 1, 1]
        x, y = xi[i, 0], xi[i, 1]
        det = a * d - b * b
        if det > 1e-12 * (a + d) * (a + d):
            if d * x * x - 2.0 * b * x * y + a * y * y > det * (1.0 + 1e-9):
                return False
        elif a + d == 0.0:
            if x != 0.0 or y != 0.0:
                return False
        else:
            return False
    return True


@njit(cache=True, inline="always")
def _observe(world, st, units, into):  # pragma: no cover - jitted
    """Every agent's observation row (:func:`~swarm_cov_env.kernels.observations.observation_rows`) from
    what the agents know: the estimates, the cells of the estimates, the wind estimates."""
    rows = call_observations(units[AT_OBSERVATIONS], st.position_estimates, st.velocities, world.swarm_ids,
                             st.wind_estimates, st.estimate_cell_centroids, st.estimate_cell_masses,
                             world.n_neighbors, world.observation_offsets, world.observation_low,
                             world.observation_high)
    for i in range(rows.shape[0]):
        for c in range(rows.shape[1]):
            into[i, c] = rows[i, c]


@njit(cache=True, inline="always")
def _step_rewards(world, st, u, previous_costs, touched, rewards):  # pragma: no cover - jitted
    """Every agent's reward of the step into ``rewards`` (n,): ``scale (value - penalty
    [touched])``, ``value`` the step's ``-dt`` (2.10) (energy), ``-dt H_j`` (2.3) (swarm cost)
    or ``H_j(t) - H_j(t + dt)`` (coverage progress)."""
    n = rewards.shape[0]
    scale, penalty, dt, costs = world.reward_scale, world.reward_penalty, world.dt, st.coverage_costs
    if world.reward_kind == REWARD_ENERGY:
        rates = energy_criterion_rates(st.cell_masses, st.positions, st.cell_centroids, u, world.coverage_weights,
                                       world.energy_weights)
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
