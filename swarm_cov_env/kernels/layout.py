"""Named records for the compiled step: one layout per concept, packed in one place.

A compiled call costs about 0.1 us per argument at a handful of agents, so the constants of a
world (:class:`WorldConstants`) and of a shield (``ShieldConstants``, :mod:`swarm_cov_env.shield`)
cross into compiled code as two flat arrays each, a float64 one and an int64 one, and come out
of them again as the same named record of views (:func:`read_world`). :func:`pack_record` is
the one packer: it walks a record's fields in order (an array contributes its rank, shape and
values; a scalar its value), and each record's reader takes the fields back in the same order.
``tests/test_layout.py`` round-trips every record.

The per-world state and the step's outputs are rows of slabs, (B, width) arrays: world b's
state is row b. :data:`STATE_FIELDS` and :data:`OUTPUT_FIELDS` are their tables (name, width
per agent, or :data:`PER_SWARM`, or :data:`SCALAR`); :func:`field_offsets` turns a table into
the (fields + 1,) offsets that Python's views and the compiled readers both use.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic

__all__ = [
    "view_of",
    "WorldConstants",
    "ShieldConstants",
    "pack_record",
    "pack_rows",
    "read_world",
    "read_shield",
    "NO_SHIELD",
    "STATE_FIELDS",
    "STATE_COUNTERS",
    "OUTPUT_FLOATS",
    "OUTPUT_FLAGS",
    "OUTPUT_COUNTS",
    "PER_SWARM",
    "SCALAR",
    "PER_COMPONENT",
    "field_offsets",
    "field_view",
    "take_vector",
    "take_matrix",
    "take_array3",
    "take_ints",
    "take_float",
    "take_int",
]

#: Table widths: one value per swarm, one value for the whole world, or a point (2 values) per
#: component of the density's mixture.
PER_SWARM, SCALAR, PER_COMPONENT = -1, 0, -2


class WorldConstants(NamedTuple):
    """Everything a world's step needs that does not change during an episode (one record per
    config, shared by the B worlds of a batch). Per agent, ``possible_agents`` order:

    radii, max_speeds (v_max), max_thrusts (u_max), action_scales (u_max with normalised actions,
    else 1), coverage_weights (s), energy_weights (r_e), lloyd_gains (k of (2.9)): (n,) float;
    swarm_ids: (n,) int. The area Q: ``area`` (k, 2) counter-clockwise, its half-planes
    ``area_normals . x <= area_offsets``. The density phi (2.5)-(2.6): ``density_kind`` (0
    uniform, 1 Gaussian mixture), its means (c, 2), precisions (c, 3), scales (c,), base, and the
    quadrature's barycentric points (q, 3) and weights (q,) (none, (0, 3) and (0,): the mixture's
    exact moments, what the env uses); a moving mixture's
    ``density_velocities`` (c, 2) and ``density_moving`` (1: the means move, from the state's
    ``density_means``; 0: they stay the constants'). The wind (4.70)-(4.72):
    ``wind_field`` (:data:`~swarm_cov_env.kernels.wind.WIND_FIELD_CODES`; a callable is
    :data:`~swarm_cov_env.kernels.wind.WIND_CALLABLE`), ``wind_velocity`` (2,), the ellipse's
    ``wind_along``, ``wind_across``, ``wind_floor``, and the error's ``wind_error`` mode and
    ``wind_mix``. The position error (beyond the thesis): ``position_error`` (0 off, 1 on), its
    ``position_discs`` (n, 2, 2) shape matrices rho^2 I, ``position_mode``, ``position_mix``.
    ``wind_error_scale``: k of a misspecified model, the true error drawn in the ellipse scaled
    by k (1: the model). The reward: ``reward_kind``, ``reward_scale``, ``reward_penalty``; the
    safety cost: ``cost_kind`` (:data:`COST_CONTACT`, ...), ``cost_margin``, ``cost_squared``;
    ``max_cycles``. The
    observation: ``n_neighbors`` (K), ``observation_offsets`` (6,), ``observation_low`` and
    ``observation_high`` (d,). ``state_offsets`` and ``output_offsets``: the slab layouts
    (:func:`field_offsets`). ``dt``; ``normalized`` (1 with normalised actions).
    """

    radii: np.ndarray
    max_speeds: np.ndarray
    max_thrusts: np.ndarray
    action_scales: np.ndarray
    coverage_weights: np.ndarray
    energy_weights: np.ndarray
    swarm_ids: np.ndarray
    area: np.ndarray
    area_normals: np.ndarray
    area_offsets: np.ndarray
    density_means: np.ndarray
    density_precisions: np.ndarray
    density_scales: np.ndarray
    density_bary: np.ndarray
    density_weights: np.ndarray
    density_velocities: np.ndarray
    wind_velocity: np.ndarray
    position_discs: np.ndarray
    observation_offsets: np.ndarray
    observation_low: np.ndarray
    observation_high: np.ndarray
    state_offsets: np.ndarray
    output_offsets: np.ndarray
    dt: float
    density_base: float
    wind_along: float
    wind_across: float
    wind_floor: float
    wind_mix: float
    position_mix: float
    reward_scale: float
    reward_penalty: float
    wind_error_scale: float
    cost_margin: float
    n_swarms: int
    normalized: int
    density_kind: int
    density_moving: int
    wind_field: int
    wind_error: int
    position_error: int
    position_mode: int
    reward_kind: int
    max_cycles: int
    n_neighbors: int
    cost_kind: int
    cost_squared: int


def pack_record(record) -> tuple[np.ndarray, np.ndarray]:
    """A record (a NamedTuple of arrays and scalars) as (float64 values, int64 values), field by
    field in order: a float array adds its rank and shape to the ints and its values to the
    floats; an integer or bool array its rank, shape and values to the ints; a float scalar one
    float, an int or bool scalar one int."""
    floats: list = []
    ints: list = []
    for name, value in zip(record._fields, record):
        if isinstance(value, np.ndarray):
            ints.append([value.ndim, *value.shape])
            if value.dtype.kind == "f":
                floats.append(np.asarray(value, dtype=np.float64).ravel())
            elif value.dtype.kind in "iub":
                ints.append(np.asarray(value, dtype=np.int64).ravel())
            else:
                raise TypeError(f"{type(record).__name__}.{name}: cannot pack dtype {value.dtype}")
        elif isinstance(value, (bool, int, np.integer, np.bool_)):
            ints.append([int(value)])
        elif isinstance(value, (float, np.floating)):
            floats.append([float(value)])
        else:
            raise TypeError(f"{type(record).__name__}.{name}: cannot pack {type(value).__name__}")
    f = np.concatenate([np.asarray(v, dtype=np.float64) for v in floats]) if floats else np.zeros(0)
    i = np.concatenate([np.asarray(v, dtype=np.int64) for v in ints]) if ints else np.zeros(0, np.int64)
    return np.ascontiguousarray(f), np.ascontiguousarray(i)


def pack_rows(records) -> tuple[np.ndarray, np.ndarray]:
    """Records of one type packed (:func:`pack_record`) as the rows of two C-contiguous slabs,
    (R, longest float part) and (R, longest int part), each row zero-padded at its end (a
    reader stops where its record ends): what the compiled step takes, one row shared by every
    world or one row per world."""
    packed = [pack_record(r) for r in records]
    if not packed:
        raise ValueError("pack_rows needs at least one record")
    rows = []
    for part in (0, 1):
        width = max(p[part].shape[0] for p in packed)
        slab = np.zeros((len(packed), width), dtype=packed[0][part].dtype)
        for k, p in enumerate(packed):
            slab[k, : p[part].shape[0]] = p[part]
        rows.append(slab)
    return rows[0], rows[1]


@intrinsic
def view_of(typingctx, flat, start, shape):  # pragma: no cover - compiled
    """``flat[start:start + prod(shape)].reshape(shape)`` as one C-contiguous view, built inline.

    numba's ``reshape`` calls a C helper that checks the strides on every call (about 45 cycles
    each, and the world step makes some forty views per world and call). Here the view is
    C-contiguous by construction: the start and the shape come from this module's offset
    tables, which fit the record or the state row they describe (not checked again here).
    """
    if not (isinstance(flat, types.Array) and flat.ndim == 1 and flat.layout == "C"
            and isinstance(shape, types.UniTuple) and isinstance(shape.dtype, types.Integer)):
        return None
    result = types.Array(flat.dtype, shape.count, "C")

    def codegen(context, builder, signature, args):
        flat_value, start_value, shape_value = args
        src = context.make_array(signature.args[0])(context, builder, flat_value)
        view = context.make_array(result)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(flat.dtype)))
        dims = [builder.sext(v, cgutils.intp_t) if v.type.width < 64 else v
                for v in cgutils.unpack_tuple(builder, shape_value)]
        strides, step = [], itemsize
        for dim in reversed(dims):
            strides.insert(0, step)
            step = builder.mul(step, dim)
        start = context.cast(builder, start_value, signature.args[1], types.intp)
        context.populate_array(view, data=builder.gep(src.data, [start]), shape=dims, strides=strides,
                               itemsize=itemsize, meminfo=src.meminfo, parent=src.parent)
        return impl_ret_borrowed(context, builder, result, view._getvalue())

    return result(flat, start, shape), codegen


@njit(cache=True, inline="always")
def take_vector(f, i, af, ai):  # pragma: no cover - jitted
    """The next (m,) float field of a packed record: (view, next float offset, next int offset)."""
    m = i[ai + 1]
    return f[af:af + m], af + m, ai + 2


@njit(cache=True, inline="always")
def take_matrix(f, i, af, ai):  # pragma: no cover - jitted
    """The next (m, k) float field of a packed record."""
    m, k = i[ai + 1], i[ai + 2]
    return view_of(f, af, (m, k)), af + m * k, ai + 3


@njit(cache=True, inline="always")
def take_array3(f, i, af, ai):  # pragma: no cover - jitted
    """The next (m, k, l) float field of a packed record."""
    m, k, l = i[ai + 1], i[ai + 2], i[ai + 3]
    return view_of(f, af, (m, k, l)), af + m * k * l, ai + 4


@njit(cache=True, inline="always")
def take_ints(i, ai):  # pragma: no cover - jitted
    """The next (m,) integer field of a packed record: (view, next int offset)."""
    m = i[ai + 1]
    return i[ai + 2:ai + 2 + m], ai + 2 + m


@njit(cache=True, inline="always")
def take_float(f, af):  # pragma: no cover - jitted
    return f[af], af + 1


@njit(cache=True, inline="always")
def take_int(i, ai):  # pragma: no cover - jitted
    return i[ai], ai + 1


@njit(cache=True, inline="always")
def read_world(f, i):  # pragma: no cover - jitted
    """:class:`WorldConstants` back out of :func:`pack_record`'s arrays, as views."""
    af = ai = 0
    radii, af, ai = take_vector(f, i, af, ai)
    max_speeds, af, ai = take_vector(f, i, af, ai)
    max_thrusts, af, ai = take_vector(f, i, af, ai)
    action_scales, af, ai = take_vector(f, i, af, ai)
    coverage_weights, af, ai = take_vector(f, i, af, ai)
    energy_weights, af, ai = take_vector(f, i, af, ai)
    swarm_ids, ai = take_ints(i, ai)
    area, af, ai = take_matrix(f, i, af, ai)
    area_normals, af, ai = take_matrix(f, i, af, ai)
    area_offsets, af, ai = take_vector(f, i, af, ai)
    density_means, af, ai = take_matrix(f, i, af, ai)
    density_precisions, af, ai = take_matrix(f, i, af, ai)
    density_scales, af, ai = take_vector(f, i, af, ai)
    density_bary, af, ai = take_matrix(f, i, af, ai)
    density_weights, af, ai = take_vector(f, i, af, ai)
    density_velocities, af, ai = take_matrix(f, i, af, ai)
    wind_velocity, af, ai = take_vector(f, i, af, ai)
    position_discs, af, ai = take_array3(f, i, af, ai)
    observation_offsets, ai = take_ints(i, ai)
    observation_low, af, ai = take_vector(f, i, af, ai)
    observation_high, af, ai = take_vector(f, i, af, ai)
    state_offsets, ai = take_ints(i, ai)
    output_offsets, ai = take_ints(i, ai)
    dt, af = take_float(f, af)
    density_base, af = take_float(f, af)
    wind_along, af = take_float(f, af)
    wind_across, af = take_float(f, af)
    wind_floor, af = take_float(f, af)
    wind_mix, af = take_float(f, af)
    position_mix, af = take_float(f, af)
    reward_scale, af = take_float(f, af)
    reward_penalty, af = take_float(f, af)
    wind_error_scale, af = take_float(f, af)
    cost_margin, af = take_float(f, af)
    n_swarms, ai = take_int(i, ai)
    normalized, ai = take_int(i, ai)
    density_kind, ai = take_int(i, ai)
    density_moving, ai = take_int(i, ai)
    wind_field, ai = take_int(i, ai)
    wind_error, ai = take_int(i, ai)
    position_error, ai = take_int(i, ai)
    position_mode, ai = take_int(i, ai)
    reward_kind, ai = take_int(i, ai)
    max_cycles, ai = take_int(i, ai)
    n_neighbors, ai = take_int(i, ai)
    cost_kind, ai = take_int(i, ai)
    cost_squared, ai = take_int(i, ai)
    return WorldConstants(
        radii, max_speeds, max_thrusts, action_scales, coverage_weights, energy_weights, swarm_ids, area,
        area_normals, area_offsets, density_means, density_precisions, density_scales, density_bary,
        density_weights, density_velocities, wind_velocity, position_discs, observation_offsets, observation_low,
        observation_high, state_offsets, output_offsets, dt, density_base, wind_along, wind_across, wind_floor,
        wind_mix, position_mix, reward_scale, reward_penalty, wind_error_scale, cost_margin, n_swarms, normalized,
        density_kind, density_moving, wind_field, wind_error, position_error, position_mode, reward_kind, max_cycles,
        n_neighbors, cost_kind, cost_squared,
    )


class ShieldConstants(NamedTuple):
    """Everything the shield's part of the step needs that does not change during an episode
    (built by :meth:`swarm_cov_env.shield.ShieldPlan.constants`).

    ``area_normals`` (k, 2), ``area_offsets`` (k,): the area's outward unit normals and offsets
    as the ORCA area lines use them; ``polygon_normals`` (s, 2) and ``apothem``: the inscribed
    actuator polygon. ``plan_radii`` (n,): the radii the pairs plan with (r, or r + rho with a
    position error); ``position_bounds`` rho and ``extra_velocity_errors`` delta = L rho: (n,)
    each, or (0,) without a position error; ``known_apart_radii`` r + rho (or (0,)).
    ``time_horizon`` tau, ``radius_margin``, ``safety_buffer`` b, ``neighbor_dist``,
    ``max_neighbors`` and ``search`` (:mod:`swarm_cov_env.orca.neighbors`); ``joint_repair``
    (1: repair infeasible clusters jointly) and ``repair_gate`` (the largest program the
    compiled solver takes); ``calm`` (1: every ellipse is the point 0); the conditions of the
    guarantee known when the shield is built: ``horizon_covers_step`` (tau >= dt),
    ``position_aware`` (the shield accounts for the position error) and ``wind_shift_known``
    (the wind's Lipschitz constant is known).
    """

    area_normals: np.ndarray
    area_offsets: np.ndarray
    polygon_normals: np.ndarray
    plan_radii: np.ndarray
    position_bounds: np.ndarray
    extra_velocity_errors: np.ndarray
    known_apart_radii: np.ndarray
    apothem: float
    time_horizon: float
    radius_margin: float
    safety_buffer: float
    neighbor_dist: float
    search: int
    max_neighbors: int
    joint_repair: int
    repair_gate: int
    calm: int
    horizon_covers_step: int
    position_aware: int
    wind_shift_known: int


@njit(cache=True, inline="always")
def read_shield(f, i):  # pragma: no cover - jitted
    """:class:`ShieldConstants` back out of :func:`pack_record`'s arrays, as views."""
    af = ai = 0
    area_normals, af, ai = take_matrix(f, i, af, ai)
    area_offsets, af, ai = take_vector(f, i, af, ai)
    polygon_normals, af, ai = take_matrix(f, i, af, ai)
    plan_radii, af, ai = take_vector(f, i, af, ai)
    position_bounds, af, ai = take_vector(f, i, af, ai)
    extra_velocity_errors, af, ai = take_vector(f, i, af, ai)
    known_apart_radii, af, ai = take_vector(f, i, af, ai)
    apothem, af = take_float(f, af)
    time_horizon, af = take_float(f, af)
    radius_margin, af = take_float(f, af)
    safety_buffer, af = take_float(f, af)
    neighbor_dist, af = take_float(f, af)
    search, ai = take_int(i, ai)
    max_neighbors, ai = take_int(i, ai)
    joint_repair, ai = take_int(i, ai)
    repair_gate, ai = take_int(i, ai)
    calm, ai = take_int(i, ai)
    horizon_covers_step, ai = take_int(i, ai)
    position_aware, ai = take_int(i, ai)
    wind_shift_known, ai = take_int(i, ai)
    return ShieldConstants(
        area_normals, area_offsets, polygon_normals, plan_radii, position_bounds, extra_velocity_errors,
        known_apart_radii, apothem, time_horizon, radius_margin, safety_buffer, neighbor_dist, search, max_neighbors,
        joint_repair, repair_gate, calm, horizon_covers_step, position_aware, wind_shift_known,
    )


#: The packed constants of no shield (every array empty, every number 0), one row: what a bare
#: batch passes for the shield's constants.
NO_SHIELD = pack_rows([ShieldConstants(
    *(np.zeros((0, 2)) if name in ("area_normals", "polygon_normals") else np.zeros(0)
      for name in ShieldConstants._fields[:7]),
    *(0.0 for _ in range(5)), *(0 for _ in range(8)),
)])


# ------------------------------------------------------------------------------ slabs

#: World b's float state, row b of a (B, width) slab: (name, values per agent, or
#: :data:`PER_SWARM` or :data:`SCALAR`). Without a position error the ``position_*``,
#: ``wind_at_estimates`` and ``estimate_*`` rows are copies of the true ones.
STATE_FIELDS = (
    ("positions", 2),
    ("velocities", 2),
    ("commands", 2),
    ("true_wind", 2),
    ("uncertainty", 4),
    ("measurement_errors", 2),
    ("wind_estimates", 2),
    ("bias_directions", 2),
    ("position_bias_directions", 2),
    ("position_estimates", 2),
    ("wind_at_estimates", 2),
    ("estimate_cell_masses", 1),
    ("estimate_cell_centroids", 2),
    ("cell_masses", 1),
    ("cell_centroids", 2),
    ("coverage_costs", PER_SWARM),
    ("time", SCALAR),
    ("min_separation", SCALAR),
    ("wind_errors_in_model", SCALAR),  # 1.0: every error of the last measurement in its modelled ellipse
    ("density_means", PER_COMPONENT),  # the mixture's means at this step's time (moving densities)
    ("density_velocities", PER_COMPONENT),  # and their velocities (reversed at the area's walls)
)

#: World b's integer state (the episode counters of ``SwarmWorld.metrics`` and the step count).
STATE_COUNTERS = ("num_steps", "collisions", "contact_steps", "boundary_contacts", "clipped_actions")

#: One step's float outputs per agent (rows of the output slab): the reward, the smallest
#: clearance over the step, and the shield's ``max_violation``, correction ``||u - u_prop||``, the step's
#: safety cost (:class:`~swarm_cov_env.config.CostConfig`),
#: proposal u_prop, its ground velocity v_prop = u_prop + v_hat, the preferred velocity v_pref
#: (v_prop on the speed disc), the ORCA velocity v_new and the command u it hands the world.
OUTPUT_FLOATS = (
    ("rewards", 1),
    ("min_separation", 1),
    ("max_violation", 1),
    ("correction", 1),
    ("cost", 1),
    ("u_prop", 2),
    ("v_prop", 2),
    ("v_pref", 2),
    ("v_new", 2),
    ("u_shield", 2),
)

#: One step's flags per agent: the world's (command clipped, wall, contact) and the shield's.
OUTPUT_FLAGS = (
    "action_clipped", "boundary_contact", "collision", "proposal_clipped", "fallback", "saturated",
    "repaired", "intervened", "model_consistent",
)

#: One step's integer outputs: per agent (contact onsets, ORCA lines used, pairs dropped by a
#: neighbour limit), then per world: the outcome (:data:`~swarm_cov_env.kernels.step.DONE`, ...),
#: the counts of the step (onsets, contact pairs, boundary contacts, clipped commands, dropped
#: pairs), truncated, guarantee_holds.
OUTPUT_COUNTS = ("collision_onsets", "n_neighbors", "dropped_pairs")
OUTPUT_WORLD_COUNTS = ("outcome", "n_onsets", "n_contact_pairs", "n_outside", "n_clipped", "n_dropped", "truncated",
                       "guarantee_holds")


def field_offsets(table, n: int, n_swarms: int, n_components: int = 0) -> np.ndarray:
    """(len(table) + 1,) int64 start offsets of a slab table's fields for n agents, N swarms and
    a density of ``n_components`` mixture components (0 for a uniform density)."""
    widths = {PER_SWARM: n_swarms, SCALAR: 1, PER_COMPONENT: 2 * n_components}
    sizes = [n * w if w > 0 else widths[w] for _, w in table]
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


def field_view(row: np.ndarray, offsets: np.ndarray, k: int, shape: tuple) -> np.ndarray:
    """Field k of a slab row as an array of ``shape`` (a view)."""
    return row[offsets[k]:offsets[k + 1]].reshape(shape)
