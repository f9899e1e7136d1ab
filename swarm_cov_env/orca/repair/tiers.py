"""The tiers of the joint repair (step 3 of :mod:`swarm_cov_env.orca.repair`) and the one loop
that runs them, cluster by cluster, in compiled code.

A cluster's tiers, in order (:func:`tier_schedule`): :data:`EVERY_ROW_HARD` (``soft="hard_first"``
only), :data:`SOFT_ROWS_RELAXED` (penalised slacks on the soft rows), :data:`SOFT_ROWS_DROPPED`
(the bare hard problem), and with tau > dt :data:`STEP_HORIZON` (the bare hard problem with (J)
over the step's own horizon dt); a cluster without soft rows has only the first and the last.
The first tier whose result meets every hard row of the cluster decides it.

The loop solves a tier's program with the compiled solver itself, except one above its gate of
variables or one the compiled solver is unsure of (``solver="auto"``). That program it hands to
its caller, and this is the seam between compiled code and Python: :func:`repair_cluster`
returns the tier it stopped at, :func:`handed_program` gives that tier's program, and the
caller calls :func:`repair_cluster` again with the program's result, from which the loop goes on
at that tier as if it had solved the program itself. :func:`repair_clusters`, for callers that
are compiled themselves, stops at the first handed program instead.

In compiled code a cluster's data are tuples: the scene is :func:`repair_clusters`' inputs
``(x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, seeds, movable, area_m,
area_b, act_c, act_l)``, the graph is :func:`~.graph.cluster_graph`'s result, the outputs are
``(velocities, repaired, fallback, cluster)``, a cluster's members ``(in_cluster (m,), local
(m,), glob (k,))`` over the candidates, its agents ``(prefs, vmax, act_c, act_l, area_m,
area_off, scale)`` (:func:`cluster_agents`), its rows as in :mod:`.rows`.
"""

from __future__ import annotations

import numba
import numpy as np

from ..disc_qp import SOLVED, UNSURE
from ..lines import area_offsets
from .graph import candidate_arrays, cluster_graph
from .program import rows_hold, solve_compiled, tier_program
from .rows import COLLISION_BRANCH, cluster_pair_rows, cluster_rows, hard_rows, pair_row_arrays

__all__ = ["EVERY_ROW_HARD", "SOFT_ROWS_RELAXED", "SOFT_ROWS_DROPPED", "STEP_HORIZON", "NOT_HANDED",
           "tier_schedule", "repair_cluster", "handed_program", "repair_clusters"]

#: The tiers (module docstring): every row hard; the soft rows relaxed by penalised slacks; the
#: soft rows dropped; the hard rows with (J) over the step's own horizon dt.
EVERY_ROW_HARD, SOFT_ROWS_RELAXED, SOFT_ROWS_DROPPED, STEP_HORIZON = 0, 1, 2, 3

#: :func:`repair_cluster`'s tier when no program is handed over (the cluster is decided), and its
#: ``resume`` for a cluster not started.
NOT_HANDED = -1


@numba.njit(cache=True, inline="always")
def tier_schedule(any_soft, penalty_only, shorten):  # pragma: no cover - jitted
    """A cluster's tiers, in the order they are tried: every row hard (not with
    ``penalty_only``, ``soft="penalty"``), then with soft rows (``any_soft``) the soft rows
    relaxed and the soft rows dropped, so that a numerically hard penalised solve never reports
    a fallback where safe velocities exist; with ``shorten`` (tau > dt) the step's own horizon
    last: (J) over (0, tau] is stricter than one step needs, and a long horizon makes crowds of
    small agents infeasible where velocities that are safe for the step exist."""
    schedule = np.empty(4, dtype=np.int64)
    count = 0
    if not (any_soft and penalty_only):
        schedule[count] = EVERY_ROW_HARD
        count += 1
    if any_soft:
        schedule[count] = SOFT_ROWS_RELAXED
        schedule[count + 1] = SOFT_ROWS_DROPPED
        count += 2
    if shorten:
        schedule[count] = STEP_HORIZON
        count += 1
    return schedule[:count]


@numba.njit(cache=True, inline="always")
def cluster_members(k, labels, cand):  # pragma: no cover - jitted
    """Cluster k's members: over the candidates whether each is in it and its index there (-1
    outside), and the members' global indices in candidate order."""
    m = cand.shape[0]
    in_c = np.zeros(m, dtype=np.bool_)
    pos_in = np.full(m, -1, dtype=np.int64)
    size = 0
    for c in range(m):
        if labels[c] == k:
            in_c[c] = True
            pos_in[c] = size
            size += 1
    glob = np.empty(size, dtype=np.int64)
    for c in range(m):
        if in_c[c]:
            glob[pos_in[c]] = cand[c]
    return in_c, pos_in, glob


@numba.njit(cache=True, inline="always")
def cluster_agents(glob, scene):  # pragma: no cover - jitted
    """The program's data of the agents ``glob``: v^pref, v_max, the actuator discs (empty
    without), the area normals and the offsets of the first pass's own area lines (docs/safety.md
    3.2 and section 8; empty without an area), and the speed scale, their largest v_max."""
    x, _, prefs, vmax_all, S, rho, delta, _, dt, _, _, _, _, area_m, area_b, act_c, act_l = scene
    size = glob.shape[0]
    kp = np.empty((size, 2))
    vm = np.empty(size)
    for i in range(size):
        kp[i, 0] = prefs[glob[i], 0]
        kp[i, 1] = prefs[glob[i], 1]
        vm[i] = vmax_all[glob[i]]
    with_act = act_c.shape[0] > 0
    ac = np.empty((size if with_act else 0, 2))
    al = np.empty(size if with_act else 0)
    if with_act:
        for i in range(size):
            ac[i, 0] = act_c[glob[i], 0]
            ac[i, 1] = act_c[glob[i], 1]
            al[i] = act_l[glob[i]]
    if area_m.shape[0] > 0:
        step_speed = vm.copy()
        if with_act:
            for i in range(size):
                step_speed[i] = vm[i] + np.sqrt(ac[i, 0] * ac[i, 0] + ac[i, 1] * ac[i, 1])
        off = area_offsets(x, glob, area_m, area_b, S, 1.0 / dt, rho, delta, step_speed)
    else:
        off = np.empty((0, 2))
    return kp, vm, ac, al, area_m, off, vm.max()


@numba.njit(cache=True, inline="always")
def step_horizon_rows(graph, scene):  # pragma: no cover - jitted
    """The candidates' pair rows over the step's own horizon dt, the hard ones with the true
    radius (soft: the pairs in contact), built into the graph's room for them the first time."""
    cand, _, _, _, step, step_built = graph
    x, radii, prefs, vmax, S, _, delta, _, dt, margin, _, _, _, _, _, _, _ = scene
    normal, rhs, binding, collision = step
    if not step_built[0]:
        sx, sr, sp, sv, sS, se = candidate_arrays(cand, x, radii, prefs, vmax, S, delta)
        s_normal, s_rhs, s_binding, s_branch = pair_row_arrays(sx, sr, sp, sv, sS, dt, dt, margin, 0.0, se)
        m = cand.shape[0]
        for a in range(m):
            for b in range(m):
                normal[a, b, 0] = s_normal[a, b, 0]
                normal[a, b, 1] = s_normal[a, b, 1]
                rhs[a, b] = s_rhs[a, b]
                binding[a, b] = s_binding[a, b]
                collision[a, b] = s_branch[a, b] == COLLISION_BRANCH
        step_built[0] = True
    return step


@numba.njit(cache=True, inline="always")
def _cluster_tiers(k, graph, scene, penalty_only, velocities):  # pragma: no cover - jitted
    """Cluster k's members, rows over tau (:func:`~.rows.cluster_rows`), agents, tier schedule
    and whether it has soft rows."""
    cand, exact, buffered, labels, _, _ = graph
    members = cluster_members(k, labels, cand)
    rows = cluster_rows(exact, buffered, members[0], members[1], velocities, cand)
    agents = cluster_agents(members[2], scene)
    soft = rows[4]
    any_soft = False
    for u in range(soft.shape[0]):
        any_soft = any_soft or soft[u]
    return members, rows, agents, tier_schedule(any_soft, penalty_only, scene[7] > scene[8]), any_soft


@numba.njit(cache=True, inline="always")
def _tier_rows(tier, rows, members, graph, scene, velocities):  # pragma: no cover - jitted
    """The rows of a tier's program: the cluster's rows over tau (with their soft rows for the
    first two tiers, without for the third), or its hard rows over dt."""
    if tier == SOFT_ROWS_DROPPED:
        return hard_rows(rows)
    if tier == STEP_HORIZON:
        step = step_horizon_rows(graph, scene)
        return hard_rows(cluster_pair_rows(step, members[0], members[1], velocities, graph[0]))
    return rows


@numba.njit(cache=True)
def repair_cluster(k, resume, resumed_status, resumed_v, graph, scene, penalty_only, gate, outputs):  # pragma: no cover
    """Cluster k's tiers in order until one decides it (module docstring).

    ``resume``: :data:`NOT_HANDED` to start with the first tier, or the tier this call returned
    before, whose handed program was solved outside with ``resumed_status`` (SOLVED, with
    velocities ``resumed_v`` (k, 2), or anything else: no result). ``gate``: the variables above
    which a program is handed over; a program the compiled solver is unsure of is handed over
    too, where ``gate >= 0`` (``gate < 0``: nothing is handed over, unsure is no result).

    Returns (tier, relaxed, shortened). Tier :data:`NOT_HANDED`: the cluster is decided, written
    into ``outputs`` (repaired with its velocities, or its seeds a fallback), with whether its
    soft rows were relaxed and whether its horizon was shortened. Otherwise nothing of it is
    decided yet, and the tier's program (:func:`handed_program`) awaits a solve outside."""
    velocities, repaired, fallback, cluster = outputs
    members, rows, agents, schedule, any_soft = _cluster_tiers(k, graph, scene, penalty_only, velocities)
    glob = members[2]
    every_row = np.ones(rows[4].shape[0], dtype=np.bool_)
    for t in range(max(resume, 0), schedule.shape[0]):
        tier = schedule[t]
        program_rows = _tier_rows(tier, rows, members, graph, scene, velocities)
        if t == resume:
            status, v = resumed_status, resumed_v
        else:
            program = tier_program(program_rows, tier == SOFT_ROWS_RELAXED, agents)
            status, v = solve_compiled(program, glob.shape[0], agents[6], gate)
            if status == UNSURE and gate >= 0:
                return t, False, False
        checked = program_rows if tier == STEP_HORIZON else rows
        if status == SOLVED and rows_hold(v, checked, ~checked[4], agents):
            for i in range(glob.shape[0]):
                velocities[glob[i], 0] = v[i, 0]
                velocities[glob[i], 1] = v[i, 1]
                repaired[glob[i]] = True
                cluster[glob[i]] = k
            if tier == STEP_HORIZON:
                return NOT_HANDED, any_soft, True  # the soft rows were left out
            return NOT_HANDED, not rows_hold(v, rows, every_row, agents), False
    seeds = scene[11]
    for i in range(glob.shape[0]):
        cluster[glob[i]] = k
        fallback[glob[i]] = seeds[glob[i]]
    return NOT_HANDED, False, False


@numba.njit(cache=True)
def handed_program(k, tier_index, graph, scene, penalty_only, velocities):  # pragma: no cover - jitted
    """The program :func:`repair_cluster` handed over at ``tier_index`` of cluster k, as it
    would have solved it (``velocities``: the outputs' velocities, as it left them): the data of
    :func:`~.program.conic_program`, then the cluster's size and speed scale."""
    members, rows, agents, schedule, _ = _cluster_tiers(k, graph, scene, penalty_only, velocities)
    tier = schedule[tier_index]
    program = tier_program(_tier_rows(tier, rows, members, graph, scene, velocities), tier == SOFT_ROWS_RELAXED,
                           agents)
    data, indices, indptr, b, q, n_lin, n_soc = program
    return data, indices, indptr, b, q, n_lin, n_soc, members[2].shape[0], agents[6]


@numba.njit(cache=True)
def repair_clusters(x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, seeds, movable, area_m, area_b,
                    act_c, act_l, gate, out, repaired, fallback, cluster):  # pragma: no cover - jitted
    """:func:`~swarm_cov_env.orca.repair.repair_jointly` (``soft="hard_first"``) in one compiled
    call, for callers that are compiled themselves (the shield's first pass): the cluster graph
    (:func:`~.graph.cluster_graph`), then every cluster in order (:func:`repair_cluster`).

    Arguments as :func:`~swarm_cov_env.orca.repair.repair_jointly` prepares them: ``radii``
    already ``r + rho`` with position errors, S, rho, delta, area_m/area_b, act_c/act_l empty
    when absent, ``gate`` the variables above which a program is handed over
    (:data:`~.program.COMPILED_MAX_VARIABLES`). Writes ``out`` (the first-pass velocities on
    entry), ``repaired``, ``fallback``, ``cluster`` (zero, zero, -1 on entry) and returns True;
    or returns False as soon as a cluster hands a program over (too large, or a tier the
    compiled solver cannot certify), the outputs then undecided: the caller runs
    :func:`~swarm_cov_env.orca.repair.repair_jointly`, which gives that program to Clarabel.
    Where it returns True the result is repair_jointly's, bit for bit."""
    scene = (x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, seeds, movable, area_m, area_b, act_c,
             act_l)
    graph = cluster_graph(x, radii, prefs, vmax, S, delta, tau, dt, margin, buffer, seeds, movable)
    labels = graph[3]
    n_clusters = 0
    for c in range(labels.shape[0]):
        n_clusters = max(n_clusters, labels[c] + 1)
    outputs = (out, repaired, fallback, cluster)
    for k in range(n_clusters):
        tier, _, _ = repair_cluster(k, NOT_HANDED, SOLVED, np.empty((0, 2)), graph, scene, False, gate, outputs)
        if tier != NOT_HANDED:
            return False
    return True
