"""Joint repair of infeasible ORCA linear programs (beyond the thesis; thesis sections 3.4, 4.3).

The per-agent ORCA program (2.28)-(2.29) gives each agent of a pair half of the pair's
responsibility. When an agent's permitted set is empty (a squeezed agent in a jam), RVO2's
fallback (linearProgram3) minimises its largest violation and ignores that its neighbours took
only half: the pair can touch. This module chooses the velocities of the agents tied to such an
agent together, which is possible in the shield's ``"proposed"`` mode, where one call chooses
every velocity.

**The joint theorem.** For agents A, B: ``c = x_B - x_A``, ``v_AB = v_A^pref - v_B^pref``
(2.24), p the point of the boundary of the truncated velocity obstacle VO (2.22) nearest to
v_AB, n its outward unit normal, ``d = p - v_AB`` (4.33), ``w = d + (h_A(n) + h_B(n)) n``
(4.37)-(4.39), h the ellipse support ``h(n) = sqrt(n^T S n)``. A's ORCA line (4.40) passes
through ``q_A = v_A^pref + w / 2`` with normal n; B's (4.41) through ``v_B^pref - w / 2`` with
normal -n. Adding the two half-planes (the step (4.46)-(4.50) of the proof of Theorem 4.3)::

    (v_A - v_B) . n >= w . n + v_AB . n = 2 (q_A - v_A^pref) . n + v_AB . n        (J)

equivalently ``(v_A - v_B - p) . n >= h_A(n) + h_B(n)``. (J) alone implies safety: the
realised ground velocities are ``v_A - xi_A`` and ``v_B - xi_B`` with xi in the ellipses
(4.44)-(4.45), so for every admissible error
``(v_A - xi_A - v_B + xi_B - p) . n >= h_A(n) + h_B(n) - xi_A . n + xi_B . n >= 0``
(``xi . n <= h(n)`` and the ellipses are symmetric). VO is convex with a C^1 boundary (the
legs are tangent to the cut-off circle), so it lies in ``{x : (x - p) . n <= 0}``; the
realised relative velocity is therefore outside VO, and by Theorem 3.1 the pair does not touch
within (0, tau] (strictly: R is inflated by ``radius_margin``, so the gap stays open). The
half/half split of (4.40)-(4.41) is one way to meet (J); any split is. Nothing else in the
proofs of Theorems 3.3 and 4.3 uses the split.

For a pair inside the safety buffer the forbidden set is the half-plane
``{v : v . n < sigma}`` (docs/safety.md, section 7), and (J) keeps the same form. Pairs
already in contact (the "collision" branch) are outside the theorem; their lines are soft.

**The repair.** Given the first pass (the per-agent LP, unchanged) and its infeasible agents:

1. Clusters: the connected components, through the infeasible agents, of the graph whose edges
   are the pairs whose line can bind (not ``redundant`` for A or for B in
   :func:`swarm_cov_env.orca.orca_lines`; a pair whose lines are redundant on both sides meets
   (J) for any velocities in the speed discs, since each side's half-plane contains the whole
   disc). Candidate pairs are found first with the per-pair exact culling bound of
   :func:`swarm_cov_env.orca.exact_cull_radius`, so only nearby agents are ever evaluated.
   Agents listed in ``fixed`` (saturated: their own hard lines are infeasible) never join a
   cluster; their first-pass velocity stays and the others take full responsibility.
2. Per cluster C, the convex second-order cone program::

       minimise    sum_{i in C} ||v_i - v_i^pref||^2
       subject to  (J) for every binding pair inside C,
                   n . v_A >= 2 (q_A - v_A^pref) . n + v_AB . n + n . v_B   for B outside C
                   (full responsibility against B's fixed first-pass velocity),
                   ||v_i|| <= v_max,i                          (2.28)
                   ||v_i - v_hat_i|| <= u_max,i                (assumption 7, the exact disc)
                   m . v_i <= (b - m . x_i - mu) / dt - h_i(m)  (area lines, docs/safety.md 3.2)

   solved by an interior-point method, so the discs stay exact discs (unlike the first pass's
   inscribed actuator polygon): the compiled dense primal-dual method of
   :mod:`swarm_cov_env.orca.disc_qp` for small clusters (about 20 us for a cluster of 4), and
   Clarabel, a sparse conic solver, for large clusters and for any program the compiled one
   cannot certify feasible or infeasible (``solver`` of :func:`repair_jointly`). A cluster's
   rows, tiers and checks run in one compiled loop (:func:`~.tiers.repair_cluster`); a program
   it does not solve itself it hands over, and :func:`repair_jointly` solves that one program
   with Clarabel and resumes the loop where it stopped (:mod:`.tiers`). Rows are planned with
   a small margin and the result is then VERIFIED in double precision against every hard row
   with no tolerance; a cluster that does not verify is not repaired.
3. Tiers. Hard rows: (J) with the true combined radius (``safety_buffer = 0``) for pairs that
   are apart, the discs and the area. Soft rows: (J) with the buffer radius R + b, and the
   push-apart rows of pairs already in contact. ``soft="hard_first"`` solves with every row
   hard first and, only if that is infeasible or does not verify, again with the soft rows
   relaxed by slacks s >= 0 penalised by ``W sum s`` (an exact L1 penalty: the soft rows are
   met whenever they can be, for W above their multipliers); ``soft="penalty"`` does only the
   second solve. Either way a last solve drops the soft rows (the bare hard problem), so
   that only a hard problem that is infeasible (or does not verify) reports a fallback.
   With tau > dt a final tier solves the bare hard problem with (J) over the step's own
   horizon dt (rows from :func:`~swarm_cov_env.orca.orca_lines` with ``time_horizon=dt``):
   (J) over (0, tau] is stricter than one step needs, and a long horizon makes crowds of
   small agents infeasible where velocities that are safe for the step exist (23 of 25 such
   fallbacks in a brute-force sweep of random jams with tau = 5-20 dt). Clusters repaired
   this way report ``horizon_shortened``; pairs to agents outside the cluster are not binding
   under tau, so they are safe over tau >= dt whatever the cluster chooses. A cluster whose
   hard problem is infeasible on every tier (no velocities meet the pair constraints) keeps
   the first pass's fallback velocities and is reported in ``fallback``.

   Every solve is done in units of the cluster's largest v_max (:mod:`.program`), so that the
   margins and the solver's tolerances are relative and the repair is scale invariant.

**Modules.** :mod:`.graph`: the candidate pairs, the cluster graph and its components (step 1);
:mod:`.rows`: the pair rows (J); :mod:`.program`: a tier's conic program, its solve by the
compiled method or by Clarabel, and the double-precision check (step 2); :mod:`.tiers`: the
tier schedule and the one compiled tier loop, with its seam to Python and
:func:`repair_clusters` for compiled callers (step 3). This module: :func:`repair_jointly`,
which checks its inputs and drives the loop.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ..disc_qp import INFEASIBLE, SOLVED
from ..lines import error_bounds
from ..validate import (
    EMPTY_1, EMPTY_2, EMPTY_22, convex_area_normals, checked_positive, checked_radius_margin, raise_for, checked_safety_buffer,
    validate_values,
)
from .graph import CULL_SAFETY, candidates, cluster_graph, components
from .program import COMPILED_MAX_VARIABLES, solve_with_clarabel
from .rows import joint_pair_rows
from .tiers import NOT_HANDED, handed_program, repair_cluster, repair_clusters

__all__ = ["JointRepair", "repair_jointly", "repair_clusters", "joint_pair_rows", "SOFT_MODES", "SOLVERS",
           "COMPILED_MAX_VARIABLES"]

SOFT_MODES = ("hard_first", "penalty")

#: Solvers of the cluster programs (:func:`repair_jointly`'s ``solver``).
SOLVERS = ("auto", "compiled", "clarabel")

# The names tests/test_scale_kernels.py reads from this module (their homes: .graph).
_CULL_SAFETY, _candidates, _components = CULL_SAFETY, candidates, components


class JointRepair(NamedTuple):
    """Result of :func:`repair_jointly`.

    Attributes:
        velocities: (n, 2) float64, the first-pass velocities with every repaired cluster's
            rows replaced.
        repaired: (n,) bool, the agent belongs to a cluster whose joint problem was solved and
            verified (its velocity meets every hard row).
        fallback: (n,) bool, an infeasible agent whose cluster could not be repaired (the hard
            joint problem was infeasible or did not verify): its first-pass velocity stays
            and the guarantee is void for it this step.
        cluster: (n,) int64, the cluster index of each agent, -1 outside every cluster.
        cluster_sizes: (k,) int64, agents per cluster.
        solve_seconds: (k,) float64, wall time of each cluster's assembly, solves and check.
        soft_relaxed: (k,) bool, the cluster's soft rows (buffer, contact) had to be relaxed.
        horizon_shortened: (k,) bool, the cluster was repaired only with (J) over the step's
            own horizon dt instead of tau (tiers, module docstring); it is safe for the step.
    """

    velocities: np.ndarray
    repaired: np.ndarray
    fallback: np.ndarray
    cluster: np.ndarray
    cluster_sizes: np.ndarray
    solve_seconds: np.ndarray
    soft_relaxed: np.ndarray
    horizon_shortened: np.ndarray


def _shaped(name, value, tail, n=None, dtype=np.float64):
    """``value`` as an array of shape (n, *tail), or a ValueError that says what it got."""
    a = np.ascontiguousarray(value, dtype=dtype)
    if a.ndim != 1 + len(tail) or a.shape[1:] != tail or (n is not None and len(a) != n):
        want = ", ".join(["n" if n is None else str(n), *map(str, tail)])
        raise ValueError(f"{name} must have shape ({want}), got {a.shape}")
    return a


def _checked(positions, radii, pref_velocities, max_speeds, velocities, infeasible, time_horizon, time_step,
             uncertainty, area, actuator_centers, max_thrusts, safety_buffer, fixed, soft, solver, position_bounds,
             extra_velocity_errors):
    """:func:`repair_jointly`'s arguments checked, in their order, or a ValueError that names the
    first bad one: (x, radii, prefs, vmax, velocities (a copy), seeds, fixed, S, act_c, act_l,
    area, buffer, tau, dt, rho, delta), radii already ``r + rho`` under position errors, empty
    arrays (None for the area) for what is absent."""
    x = _shaped("positions", positions, (2,))
    n = len(x)
    radii = _shaped("radii", radii, (), n)
    prefs = _shaped("pref_velocities", pref_velocities, (2,), n)
    vmax = _shaped("max_speeds", max_speeds, (), n)
    out = _shaped("velocities", velocities, (2,), n).copy()
    seeds = _shaped("infeasible", infeasible, (), n, bool)
    fixed = np.zeros(n, dtype=bool) if fixed is None else _shaped("fixed", fixed, (), n, bool)
    S = EMPTY_22 if uncertainty is None else _shaped("uncertainty", uncertainty, (2, 2), n)
    if (actuator_centers is None) != (max_thrusts is None):
        raise ValueError("actuator_centers and max_thrusts must be given together")
    act_c, act_l = EMPTY_2, EMPTY_1
    if actuator_centers is not None:
        act_c = _shaped("actuator_centers", actuator_centers, (2,), n)
        act_l = _shaped("max_thrusts", max_thrusts, (), n)
    if area is not None:
        area = _shaped("area", area, (2,))
        if len(area) < 3:
            raise ValueError(f"area must have at least 3 vertices, got {len(area)}")
    if soft not in SOFT_MODES:
        raise ValueError(f"soft must be one of {SOFT_MODES}, got {soft!r}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    buffer = checked_safety_buffer(safety_buffer)
    tau, dt = checked_positive("time_horizon", time_horizon), checked_positive("time_step", time_step)
    raise_for(*validate_values(x, radii, prefs, prefs, vmax, S, EMPTY_2, EMPTY_2, EMPTY_1))
    rho, delta = error_bounds(position_bounds, extra_velocity_errors, n)
    if rho.shape[0] > 0:
        radii = radii + rho  # the disc bound of the position errors along every pair direction
    return x, radii, prefs, vmax, out, seeds, fixed, S, act_c, act_l, area, buffer, tau, dt, rho, delta


def _repaired_cluster(k, graph, scene, penalty_only, gate, outputs):
    """Cluster k by the compiled tier loop (:func:`~.tiers.repair_cluster`), each program it
    hands over solved by Clarabel and the loop resumed at that tier with the result. Returns
    (relaxed, shortened)."""
    tier, status, v = NOT_HANDED, SOLVED, EMPTY_2
    while True:
        tier, relaxed, shortened = repair_cluster(k, tier, status, v, graph, scene, penalty_only, gate, outputs)
        if tier == NOT_HANDED:
            return bool(relaxed), bool(shortened)
        v = solve_with_clarabel(*handed_program(k, tier, graph, scene, penalty_only, outputs[0]))
        status, v = (INFEASIBLE, EMPTY_2) if v is None else (SOLVED, v)


def repair_jointly(
    positions,
    radii,
    pref_velocities,
    max_speeds,
    velocities,
    infeasible,
    *,
    time_horizon,
    time_step,
    uncertainty=None,
    area=None,
    actuator_centers=None,
    max_thrusts=None,
    safety_buffer=0.0,
    radius_margin=1e-8,
    fixed=None,
    soft="hard_first",
    position_bounds=None,
    extra_velocity_errors=None,
    solver="auto",
):
    """Choose the velocities of the clusters around infeasible agents jointly (module docstring).

    Args:
        positions: (n, 2) x.
        radii: (n,) r.
        pref_velocities: (n, 2) v^pref, the same the first pass used (``"proposed"`` mode:
            every agent's own v^pref is what the others assumed).
        max_speeds: (n,) v_max.
        velocities: (n, 2) the first pass's result (:func:`~swarm_cov_env.orca.safe_velocities`).
        infeasible: (n,) bool, the first pass's ``fallback | saturated``: the seeds.
        time_horizon: tau of (2.22), > 0.
        time_step: dt, > 0.
        uncertainty: None or (n, 2, 2) ellipse shape matrices S.
        area: None or (k, 2) convex polygon (either orientation).
        actuator_centers, max_thrusts: (n, 2) v_hat and (n,) u_max, both or neither.
        safety_buffer: b >= 0, as in ``safe_velocities``; its rows are the soft tier.
        radius_margin: relative inflation of R, as in ``safe_velocities``.
        fixed: None or (n,) bool, agents whose own hard lines are infeasible (the first pass's
            ``saturated``): they keep their velocity and never join a cluster.
        soft: ``"hard_first"`` or ``"penalty"`` (module docstring, tiers).
        position_bounds, extra_velocity_errors: None or (n,) rho and delta, as in
            ``safe_velocities``: the pair rows plan with r_A + r_B + rho_A + rho_B and the
            support sum grows by delta_A + delta_B; the area rows are
            ``m . v <= (max(b - m . x - rho, 0) - mu) / dt - h(m) - delta``, mu the rounding room of
            :func:`~swarm_cov_env.orca.lines.area_offsets` (docs/safety.md, section 8).
        solver: ``"auto"`` (the compiled interior-point method of
            :mod:`~swarm_cov_env.orca.disc_qp` for programs of up to
            :data:`COMPILED_MAX_VARIABLES` variables, Clarabel for larger ones and for any the
            compiled method cannot certify), ``"compiled"`` or ``"clarabel"``. Every solver's
            result is verified the same way, so this chooses the speed, not the guarantee;
            the two solvers' optima agree to their tolerances (about 1e-5 v_max).
    Returns:
        :class:`JointRepair`.
    """
    x, radii, prefs, vmax, out, seeds, fixed, S, act_c, act_l, area, buffer, tau, dt, rho, delta = _checked(
        positions, radii, pref_velocities, max_speeds, velocities, infeasible, time_horizon, time_step, uncertainty,
        area, actuator_centers, max_thrusts, safety_buffer, fixed, soft, solver, position_bounds, extra_velocity_errors)
    n = len(x)
    movable = ~fixed
    if not (seeds & movable).any():  # nothing to repair: the first pass as it is
        return JointRepair(out, np.zeros(n, bool), np.zeros(n, bool), np.full(n, -1, np.int64),
                           np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
    margin = checked_radius_margin(radius_margin)
    area_m, area_b = (EMPTY_2, EMPTY_1) if area is None else convex_area_normals(area)  # cached: the env's area
    scene = (x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, seeds, movable, area_m, area_b, act_c,
             act_l)
    graph = cluster_graph(x, radii, prefs, vmax, S, delta, tau, dt, margin, buffer, seeds, movable)
    labels = graph[3]
    n_clusters = int(labels.max()) + 1  # numbered 0, 1, ... in the order of their first seed
    # The variables above which the loop hands a program to Clarabel: "compiled" never does, "clarabel" always.
    gate = {"auto": COMPILED_MAX_VARIABLES, "compiled": -1, "clarabel": 0}[solver]
    outputs = (out, np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.full(n, -1, dtype=np.int64))
    seconds = np.empty(n_clusters)
    relaxed = np.zeros(n_clusters, dtype=bool)
    shortened = np.zeros(n_clusters, dtype=bool)
    for k in range(n_clusters):
        t0 = time.perf_counter()
        relaxed[k], shortened[k] = _repaired_cluster(k, graph, scene, soft == "penalty", gate, outputs)
        seconds[k] = time.perf_counter() - t0
    sizes = np.bincount(labels[labels >= 0], minlength=n_clusters).astype(np.int64)
    return JointRepair(*outputs, sizes, seconds, relaxed, shortened)
