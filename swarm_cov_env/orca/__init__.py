"""The ORCA safety shield as pure functions: thesis sections 2.6, 3.4 and 4.3.

K. Schmidt, "Collision Avoidance for Non-Cooperative Multi-Swarm Coverage Control with
Measurement Uncertainty" (thesis, 2025). Truncated velocity obstacles (2.22), their nearest
boundary point (2.25) / (4.32)-(4.34), the ORCA half-planes (2.26)-(2.27) shifted outward by
the wind-uncertainty support (4.37)-(4.39), the permitted set (2.28) and the new velocity
(2.29), plus hard half-planes for the area boundary and the actuator limit (thesis assumption
7). ``docs/safety.md`` states exactly when the collision-freedom guarantee holds and how to
read the per-agent report.

Laid out as RVO2 (``snape/RVO2``) is: :mod:`.neighbors` finds the pairs (its ``KdTree``),
:mod:`.lines` builds each pair's line (its ``Agent::computeNewVelocity``), :mod:`.lp` solves
the 2-D LP (its ``linearProgram1/2/3``); :mod:`.validate` checks the input and
:mod:`.driver` runs the compiled per-agent loop. A half-plane is a line
``point + t * direction`` with unit ``direction``; the permitted side is to the LEFT of
``direction``, i.e. ``normal . (v - point) >= 0`` with ``normal = (-direction_y,
direction_x)``. For an ORCA line ``normal`` is the outward normal n of the velocity obstacle
at p.

Departures from the thesis and from RVO2 (each also marked in the code):

* Differs from the thesis: Example 3.2's printed half-planes project on a cone leg where the
  cut-off circle is nearer; this package uses the exact nearest boundary point (RVO2's rule,
  checked against brute force in the tests).
* Differs from the thesis: pairs already overlapping (``||c|| <= r_A + r_B``) use the cut-off
  disc of horizon ``time_step`` (as RVO2 does); the thesis does not treat them.
* Differs from RVO2: double precision, a much smaller parallel-line tolerance, the 1-D step
  parametrised from each line's foot point, a relative radius margin, hard (never relaxed)
  area and actuator lines, uncertainty shifts, and an exact neighbour culling that returns
  bit-for-bit what the all-pairs loop returns.
"""

from __future__ import annotations

import threading
import warnings
from typing import NamedTuple

import numpy as np

from swarm_cov_env.kernels.wind import ellipse_support

from .driver import WORK_ROWS, core_into
from .lines import (
    BRANCH_NAMES,
    DX,
    DY,
    LINE_WIDTH,
    PX,
    PY,
    OrcaLines,
    polygon_apothem_factor,
    regular_polygon_normals,
    actuator_lines,
    area_lines,
    closest_approach_time,
    error_bounds,
    in_velocity_obstacle,
    orca_half_plane,
    orca_lines,
    velocity_obstacle_boundary_point,
)
from .lp import LP_EPSILON
from .repair import repair_jointly
from .solver import OrcaSolver
from .neighbors import ALL_PAIRS, EXACT_GRID, RVO2_LIMITS, exact_cull_radius
from .validate import (
    EMPTY_1,
    EMPTY_2,
    EMPTY_I,
    agent_arrays,
    convex_area_normals,
    as_array,
    checked_positive,
    checked_radius_margin,
    raise_for,
    checked_safety_buffer,
)

__all__ = [
    "SafeVelocities",
    "repair_jointly",
    "area_halfplanes",
    "actuator_polygon",
    "search_settings",
    "OrcaLines",
    "safe_velocities",
    "OrcaSolver",
    "velocity_obstacle_boundary_point",
    "orca_half_plane",
    "in_velocity_obstacle",
    "closest_approach_time",
    "ellipse_support",
    "orca_lines",
    "area_lines",
    "actuator_lines",
    "exact_cull_radius",
    "BRANCH_NAMES",
    "LP_EPSILON",
    "PX",
    "PY",
    "DX",
    "DY",
    "LINE_WIDTH",
]


class SafeVelocities(NamedTuple):
    """Result of :func:`safe_velocities`, one row per agent.

    Attributes:
        velocities: (n, 2) float64, the new velocities v_new (2.29).
        fallback: (n,) bool, the ORCA LP was infeasible; the min-max-violation fallback
            (RVO2's LP3) was used, so the collision guarantee is void this step for that agent.
        saturated: (n,) bool, the hard lines (area, actuator) had no common point in
            D(0, v_max); the area lines were satisfied first, then the actuator lines, each as
            well as possible; the guarantee is void this step for that agent.
        max_violation: (n,) float64, the largest violation ``normal . (point - v_new)`` of the
            agent's ORCA lines (0 when the LP was feasible).
        n_neighbors: (n,) int64, the number of ORCA lines used per agent (lines whose
            half-plane contains the whole speed disc are not counted: they cannot bind).
        dropped_pairs: (p, 2) int64 rows (i, j): agent i ignored agent j because of
            ``neighbor_dist``/``max_neighbors`` although they could touch within tau; (0, 2)
            in exact mode.
        repaired: (n,) bool, with ``joint_repair``: the agent's velocity was chosen jointly
            with its cluster (:mod:`.repair`); every pair constraint of the cluster holds.
            Then ``fallback`` is False for it, and ``max_violation`` is still the first pass's
            (a repaired agent may take more than half of a pair's responsibility).
    """

    velocities: np.ndarray
    fallback: np.ndarray
    saturated: np.ndarray
    max_violation: np.ndarray
    n_neighbors: np.ndarray
    dropped_pairs: np.ndarray
    repaired: np.ndarray


def safe_velocities(
    positions,
    radii,
    pref_velocities,
    max_speeds,
    *,
    time_horizon,
    time_step,
    uncertainty=None,
    area=None,
    neighbor_dist=None,
    max_neighbors=None,
    others_pref_velocities=None,
    actuator_centers=None,
    max_thrusts=None,
    actuator_sides=16,
    radius_margin=1e-8,
    candidate_search="auto",
    validate=True,
    safety_buffer=0.0,
    joint_repair=False,
    actuator_limits=None,
    position_bounds=None,
    extra_velocity_errors=None,
):
    """Collision-avoiding velocities for all agents: ORCA (2.22)-(2.29) with (4.37)-(4.39).

    For every agent A and every other agent B: c = x_B - x_A, R = r_A + r_B (inflated by
    ``radius_margin`` relative), v_AB = v_A^pref - v_B^pref (2.24) with v_B^pref taken from
    ``others_pref_velocities``; p, n = the nearest point of the boundary of the truncated VO
    (2.22) to v_AB and its outward normal (2.25)/(4.32); d = p - v_AB (4.33);
    w = d + (h_A(n) + h_B(n)) n (4.37)-(4.39); A's half-plane
    {v : (v - (v_A^pref + w / 2)) . n >= 0} (2.26)/(4.40). The new velocity is the point of
    D(0, v_max) ∩ (all half-planes) ∩ (hard lines) nearest to v_A^pref (2.28)-(2.29), by the
    exact incremental 2-D LP of van den Berg et al. (RVO2's linearProgram1/2, :mod:`.lp`). When
    the set is empty,
    RVO2's linearProgram3 minimises the largest violation of the ORCA lines, never relaxing the
    hard lines, and ``fallback`` is set.

    Overlapping pairs (||c|| <= r_A + r_B, TRUE radius) use the cut-off disc of horizon
    ``time_step``; a pair with r_A + r_B < ||c|| <= inflated R uses a combined radius just
    below ||c|| (``||c|| - 1e-6 (||c|| - r_A - r_B)``), so it may close at most a millionth of
    its gap per step.

    Hard lines (listed first in the LP, never relaxed by the fallback):
      * area: for each edge with outward unit normal m and offset b (m . x <= b inside),
        m . v <= (b - m . x_A - mu) / time_step - h_A(m): the centre stays in the area after one
        step for any wind error in the ellipse (mu = 1e-12 (|b| + |m_x x| + |m_y y| + dt (v_max +
        ||v_hat||)) leaves room for the rounding of the step, docs/safety.md 3.2);
      * actuator: ||v - v_hat|| <= u_max as an inscribed regular polygon with
        ``actuator_sides`` sides, so that u = v_new - v_hat never exceeds u_max.
    If the hard lines have no common point in D(0, v_max), the area lines are satisfied as well
    as possible first (smallest largest violation), then the actuator lines, the remaining
    violation is relaxed, ``saturated`` is set, and the ORCA LP runs on the relaxed hard set.

    Args:
        positions: (n, 2) x_A.
        radii: (n,) r_A >= 0.
        pref_velocities: (n, 2) v_A^pref (what each agent wants for itself).
        max_speeds: (n,) v_A^max > 0, the radius of the speed disc.
        time_horizon: tau > 0. The guarantee needs tau >= time_step (the velocity is held for
            one step); smaller values are accepted but only protect up to tau.
        time_step: dt > 0, the step the velocity is held for.
        uncertainty: None, or (n, 2, 2) symmetric PSD ellipse shape matrices S
            (eps = {z : z^T S^-1 z <= 1}, support h(n) = sqrt(n^T S n)).
        area: None, or (k, 2) vertices of a convex polygon (either orientation).
        neighbor_dist, max_neighbors: None (default) for exact culling, the same answer as
            all pairs. Either set: RVO2-style limits (centre distance < neighbor_dist, the
            max_neighbors nearest, lines nearest first); pairs they drop that could touch within
            tau are listed in ``dropped_pairs``.
        others_pref_velocities: (n, 2) what the others assume each agent prefers (used as
            v_B^pref); default ``pref_velocities``. A uses its own row of
            ``pref_velocities`` for itself.
        actuator_centers, max_thrusts: (n, 2) v_hat and (n,) u_max >= 0, both or neither.
        actuator_sides: sides of the inscribed polygon (>= 3, default 16).
        radius_margin: relative inflation of R, in [0, 1e-7] (default 1e-8).
        safety_buffer: b >= 0 (default 0, the thesis): pairs plan with the combined radius
            R (1 + margin) + b, so while the guarantee holds they stay b apart. A pair closer
            than that but not in contact is in the margin zone (it may not approach; it is
            not pushed apart, since the time-step disc's chord could let it touch mid-step);
            a pair in contact is pushed apart to R (1 + margin). Beyond the thesis: it leaves
            the fallback's violations room before real contact (docs/safety.md, section 7).
        joint_repair: False (default, the thesis): an infeasible LP keeps RVO2's
            minimum-violation fallback. True (beyond the thesis; needs
            ``others_pref_velocities=None``): the clusters of agents tied to an infeasible
            (or saturated) one are re-solved jointly under the unsplit pair constraints
            (:func:`.repair.repair_jointly`, ``docs/safety.md``); only where no safe
            velocities exist does ``fallback`` stay set. When every LP is feasible the result
            is the first pass's, bit for bit.
        candidate_search: "auto" | "grid" | "all_pairs": how exact mode finds candidate pairs.
            All give identical arrays ("all_pairs" is the reference the tests compare with);
            "auto" uses the grid above 64 agents.
        validate: False skips the value checks (NaN/inf, signs, ellipses) for internal callers
            that already validated; shapes are always checked.
        actuator_limits: deprecated alias of ``max_thrusts`` (emits a DeprecationWarning).
        position_bounds: None (default: exact positions, the thesis), or (n,) rho_A >= 0:
            ``positions`` are estimates and each agent's true position lies within rho_A of
            its row (beyond the thesis; docs/safety.md, section 8). Every pair plans with the
            combined radius r_A + r_B + rho_A + rho_B (the disc bound along the pair's
            direction), and the area lines keep the TRUE position in Q:
            ``m . v <= (max(b - m . x_hat - rho_A, 0) - mu) / dt - h_A(m) - delta_A`` (the true position
            is inside Q and within rho_A of x_hat).
        extra_velocity_errors: None, or (n,) delta_A >= 0: a disc of radius delta_A added to
            each agent's velocity-error set (with position error: the wind read at x_hat is
            off from the wind at x by at most L rho_A for an L-Lipschitz field). The support
            becomes h_A(n) + delta_A in (4.38), in the area lines and in the culling bound.

    Returns:
        SafeVelocities(velocities, fallback, saturated, max_violation, n_neighbors,
        dropped_pairs).

    Raises:
        ValueError: naming the argument, for wrong shapes, NaN/inf, negative radii, non-positive
            speeds, horizons or steps, bad ellipses, a bad area or a margin outside [0, 1e-7].
    """
    positions, radii, pref_velocities, max_speeds, others, S = agent_arrays(
        positions, radii, pref_velocities, max_speeds, others_pref_velocities, uncertainty
    )
    n = positions.shape[0]
    if actuator_limits is not None:
        warnings.warn(
            "safe_velocities(actuator_limits=...) is deprecated; use max_thrusts=...",
            DeprecationWarning,
            stacklevel=2,
        )
        if max_thrusts is not None:
            raise ValueError("give max_thrusts or its deprecated alias actuator_limits, not both")
        max_thrusts = actuator_limits
    act_c, act_l, poly_n, apothem = actuator_inputs(actuator_centers, max_thrusts, actuator_sides, n)
    area_n, area_b = (EMPTY_2, EMPTY_1) if area is None else convex_area_normals(area)
    time_horizon = checked_positive("time_horizon", time_horizon)
    time_step = checked_positive("time_step", time_step)
    radius_margin = checked_radius_margin(radius_margin)
    safety_buffer = checked_safety_buffer(safety_buffer)
    search, nd, mn = search_mode(neighbor_dist, max_neighbors, candidate_search, n)
    if joint_repair and others_pref_velocities is not None:
        raise ValueError(
            "joint_repair needs every agent's own preferred velocity in v_AB ('proposed' mode); "
            "with others_pref_velocities the choice is decentralised and cannot be made jointly"
        )
    if n == 0:
        return SafeVelocities(
            np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0, bool), np.zeros(0),
            np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0, bool),
        )
    rho, delta = error_bounds(position_bounds, extra_velocity_errors, n)
    # R + rho_A + rho_B for every pair (docs/safety.md, section 8).
    plan_radii = radii if rho.shape[0] == 0 else radii + rho
    outputs = (np.empty((n, 2)), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n), np.zeros(n, np.int64))
    code, k, dropped = core_into(
        positions, plan_radii, pref_velocities, others, max_speeds, S, area_n, area_b, act_c, act_l, poly_n,
        apothem, time_horizon, time_step, radius_margin, safety_buffer, search, nd, mn, bool(validate), rho, delta,
        *outputs, *_scratch(n if search == EXACT_GRID else 0),
    )
    raise_for(code, k)
    first = SafeVelocities(*outputs, dropped, np.zeros(n, bool))
    if not joint_repair or not (first.fallback.any() or first.saturated.any()):
        return first  # every LP feasible: the thesis's answer, bit for bit
    return repaired_jointly(first, positions, radii, pref_velocities, max_speeds, time_horizon, time_step,
                             None if uncertainty is None else S, area, actuator_centers, max_thrusts, safety_buffer,
                             radius_margin, rho, delta)


def repaired_jointly(first, positions, radii, pref_velocities, max_speeds, time_horizon, time_step, S, area,
                      actuator_centers, max_thrusts, safety_buffer, radius_margin, rho, delta):
    """``first`` (the per-agent pass, some agent infeasible or saturated) with its clusters
    repaired by :func:`~swarm_cov_env.orca.repair.repair_jointly`, as ``safe_velocities(...,
    joint_repair=True)`` returns it (rho, delta empty without position errors)."""
    joint = repair_jointly(
        positions, radii, pref_velocities, max_speeds, first.velocities, first.fallback | first.saturated,
        time_horizon=time_horizon, time_step=time_step, uncertainty=S,
        area=area, actuator_centers=actuator_centers, max_thrusts=max_thrusts,
        safety_buffer=safety_buffer, radius_margin=radius_margin, fixed=first.saturated,
        position_bounds=None if rho.shape[0] == 0 else rho, extra_velocity_errors=None if rho.shape[0] == 0 else delta,
    )
    return first._replace(velocities=joint.velocities, fallback=first.fallback & ~joint.repaired, repaired=joint.repaired)



_SCRATCH = threading.local()
#: The largest scratch kept between calls, in 8-byte words (floats and integers), 8 MB.
_SCRATCH_MAX = 1 << 20


def _scratch(n):
    """Work arrays for the exact pass's waiting lines of n agents, kept per thread between calls
    (a fresh megabyte per call at 1000 agents was faulted in page by page, up to a third of the
    step); empty for n = 0 or past :data:`_SCRATCH_MAX` (the kernel then allocates its own)."""
    rows = WORK_ROWS * n
    if rows == 0 or 6 * rows > _SCRATCH_MAX:
        return EMPTY_1, EMPTY_I
    work = getattr(_SCRATCH, "work", None)
    if work is None or work[1].shape[0] < 2 * rows:
        work = (np.empty(4 * rows), np.empty(2 * rows, dtype=np.int64))
        _SCRATCH.work = work
    return work


def actuator_inputs(actuator_centers, max_thrusts, actuator_sides, n):
    """(centres, limits, polygon normals, apothem factor) of the actuator lines, or empties."""
    if (actuator_centers is None) != (max_thrusts is None):
        raise ValueError("actuator_centers and max_thrusts must be given together")
    if actuator_centers is None:
        return EMPTY_2, EMPTY_1, EMPTY_2, 1.0
    act_c = as_array("actuator_centers", actuator_centers, (2,), n)
    act_l = as_array("max_thrusts", max_thrusts, (), n)
    return act_c, act_l, regular_polygon_normals(actuator_sides), polygon_apothem_factor(actuator_sides)


def search_mode(neighbor_dist, max_neighbors, candidate_search, n):
    """(search, neighbor_dist, max_neighbors) for the compiled loop, or ValueError."""
    if neighbor_dist is None and max_neighbors is None:
        searches = {"auto": EXACT_GRID if n > 64 else ALL_PAIRS, "grid": EXACT_GRID, "all_pairs": ALL_PAIRS}
        if candidate_search not in searches:
            raise ValueError(
                f"candidate_search must be 'auto', 'grid' or 'all_pairs', got {candidate_search!r}"
            )
        return searches[candidate_search], 0.0, 0
    nd = np.inf if neighbor_dist is None else float(neighbor_dist)
    if not nd > 0.0:
        raise ValueError(f"neighbor_dist must be > 0, got {neighbor_dist}")
    if max_neighbors is None:
        return RVO2_LIMITS, nd, max(n - 1, 0)
    if int(max_neighbors) != max_neighbors or max_neighbors < 0:
        raise ValueError(f"max_neighbors must be an integer >= 0, got {max_neighbors!r}")
    return RVO2_LIMITS, nd, min(int(max_neighbors), max(n - 1, 0))


def area_halfplanes(area) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2) outward unit normals and (k,) offsets of a convex polygon's edges, as the ORCA
    area lines use them (``normals . x <= offsets`` inside), or a ValueError."""
    return convex_area_normals(area)


def actuator_polygon(sides: int = 16) -> tuple[np.ndarray, float]:
    """The actuator lines' inscribed regular polygon: its (sides, 2) outward unit edge normals
    and its apothem factor (the apothem over the radius, a hair inside the disc)."""
    return regular_polygon_normals(sides), polygon_apothem_factor(sides)


def search_settings(neighbor_dist, max_neighbors, n: int) -> tuple[int, float, int]:
    """(search, neighbor_dist, max_neighbors) of the compiled loop for the shield's settings
    (``None`` for both: exact culling, :data:`.neighbors.EXACT_GRID` above 64 agents), or a
    ValueError."""
    return search_mode(neighbor_dist, max_neighbors, "auto", n)
