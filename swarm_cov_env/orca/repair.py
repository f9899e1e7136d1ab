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
   cannot certify feasible or infeasible (``solver`` of :func:`repair_jointly`). With the
   compiled solver a cluster's rows, tiers and checks run in one compiled call
   (:func:`_repair_cluster`); a cluster it defers is solved by the Python loop of
   :func:`repair_jointly`, the same steps with :func:`_solve`. Rows are planned with a small margin and the
   result is then VERIFIED in double precision against every hard row with no tolerance; a
   cluster that does not verify is not repaired.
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

   Every solve is done in units of the cluster's largest v_max (:func:`_solve`), so that the
   margins and the solver's tolerances are relative and the repair is scale invariant.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import numba
import numpy as np
import scipy.sparse as sp

from swarm_cov_env.geometry.grid import build_grid

from .disc_qp import INFEASIBLE, SOLVED, UNSURE, solve_disc_qp
from .driver import _speeds_and_axes
from .lines import DX, DY, PX, PY, _all_lines, area_offsets, error_bounds
from .validate import (
    _EMPTY_1, _EMPTY_2, _EMPTY_22, _area_normals, _positive, _radius_margin, _raise_for, _safety_buffer,
    _validate_values,
)

__all__ = ["JointRepair", "repair_jointly", "joint_pair_rows", "SOFT_MODES", "SOLVERS", "COMPILED_MAX_VARIABLES"]

SOFT_MODES = ("hard_first", "penalty")

#: Solvers of the cluster programs (:func:`repair_jointly`'s ``solver``).
SOLVERS = ("auto", "compiled", "clarabel")

#: Largest program (velocity and slack variables) that ``solver="auto"`` gives the compiled
#: dense interior-point method; larger ones go to Clarabel, whose sparse factorisation wins there
#: (``jamming_suite.py --timing``: a 20-agent jam, 40 variables, 0.3 ms compiled against 1.2-2.7
#: ms with Clarabel; a 100-agent jam took 0.6 s dense against 10 ms with Clarabel).
COMPILED_MAX_VARIABLES = 64

#: Branch code of pairs already in contact (``swarm_cov_env.orca.BRANCH_NAMES``).
_COLLISION_BRANCH = 3

#: Planning margin, relative to the cluster's speed scale (its largest v_max): rows are solved
#: with this much to spare so that the double-precision check of the exact rows passes despite
#: solver tolerance.
_PLAN_MARGIN = 1e-7

#: L1 penalty on soft-row slacks, in the solver's units (velocities divided by the cluster's
#: largest v_max, so cost gradients are of order 4; the multipliers of jammed pair rows stay far
#: below this).
_SLACK_WEIGHT = 1e4

#: Relative safety factor on the candidate-pair bound (rounding must never drop a binding pair).
_CULL_SAFETY = 1e-6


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


def joint_pair_rows(lines, pref_velocities, members):
    """(J) rows for the pairs of ``members`` from their ORCA lines, owner = the lower index.

    Args:
        lines: list of :class:`~swarm_cov_env.orca.OrcaLines` for the agents ``members``
            (computed on exactly that subset, so ``others`` index into it).
        pref_velocities: (m, 2) the subset's v^pref.
        members: (m,) the subset's global indices (only their count is used).
    Returns:
        (normal (m, m, 2), rhs (m, m), binding (m, m) bool, branch (m, m)): for every ordered
        pair (a, b) A's normal n, the right side ``2 (q_A - v_A^pref) . n + v_AB . n`` of
        ``(v_a - v_b) . n >= rhs``, whether the line can bind for a or for b, and A's branch.
    """
    m = len(members)
    if m < 2:
        return _rows_from(m, None, None, None, None, None, pref_velocities)
    return _rows_from(
        m, np.concatenate([ln.others for ln in lines]), np.concatenate([ln.normal for ln in lines]),
        np.concatenate([ln.point for ln in lines]), np.concatenate([ln.redundant for ln in lines]),
        np.concatenate([ln.branch for ln in lines]), pref_velocities,
    )


def _pair_rows(x, radii, prefs, vmax, S, tau, dt, margin, buffer, extra):
    """``joint_pair_rows(orca_lines(...), prefs, ...)`` for the repair's own checked arrays: the
    compiled all-pairs lines (the kernel :func:`~swarm_cov_env.orca.orca_lines` runs), read
    straight into the (m, m) arrays by :func:`_rows_of_lines` (:func:`_rows_for`, with None for
    no ellipses and no extra errors). The same values, bit for bit."""
    return _rows_for(x, radii, prefs, vmax, _EMPTY_22 if S is None else S, tau, dt, margin, buffer,
                     _EMPTY_1 if extra is None else extra)


@numba.njit(cache=True)
def _rows_of_lines(out, js, branches, redundant_lines, prefs):  # pragma: no cover - jitted
    """:func:`_rows_from` on the (m, m - 1) outputs of ``_all_lines`` (A's normal is
    ``(-direction_y, direction_x)``, as ``OrcaLines.normal``), in one pass, the same arithmetic."""
    m = out.shape[0]
    normal = np.zeros((m, m, 2))
    rhs = np.full((m, m), -np.inf)
    redundant = np.ones((m, m), dtype=np.bool_)
    branch = np.zeros((m, m), dtype=np.int64)
    for a in range(m):
        for u in range(m - 1):
            b = js[a, u]
            n0 = -out[a, u, DY]
            n1 = out[a, u, DX]
            normal[a, b, 0] = n0
            normal[a, b, 1] = n1
            w0 = prefs[a, 0] - prefs[b, 0]
            w1 = prefs[a, 1] - prefs[b, 1]
            rhs[a, b] = (2.0 * ((out[a, u, PX] - prefs[a, 0]) * n0 + (out[a, u, PY] - prefs[a, 1]) * n1)
                         + (w0 * n0 + w1 * n1))
            redundant[a, b] = redundant_lines[a, u]
            branch[a, b] = branches[a, u]
    binding = np.zeros((m, m), dtype=np.bool_)
    for a in range(m):
        for b in range(m):
            binding[a, b] = a != b and not (redundant[a, b] and redundant[b, a])
    return normal, rhs, binding, branch


def _rows_from(m, cols, nrm, pts, redundant_lines, branch_lines, pref_velocities):
    """The (m, m) arrays of :func:`joint_pair_rows` from the m (m - 1) lines, agent by agent
    (rows 0, 0, ..., 1, 1, ...), each against ``cols``."""
    normal = np.zeros((m, m, 2))
    rhs = np.full((m, m), -np.inf)
    redundant = np.ones((m, m), dtype=bool)
    branch = np.zeros((m, m), dtype=np.int64)
    if m < 2:
        return normal, rhs, ~redundant, branch
    rows = np.repeat(np.arange(m), m - 1)
    v_ab = pref_velocities[rows] - pref_velocities[cols]
    normal[rows, cols] = nrm
    rhs[rows, cols] = 2.0 * np.einsum("kj,kj->k", pts - pref_velocities[rows], nrm) + np.einsum("kj,kj->k", v_ab, nrm)
    redundant[rows, cols] = redundant_lines
    branch[rows, cols] = branch_lines
    binding = ~(redundant & redundant.T)
    np.fill_diagonal(binding, False)
    return normal, rhs, binding, branch


@numba.njit(cache=True)
def _components(adjacency, seeds):  # pragma: no cover - jitted
    """Labels (m,) of the connected components that contain a seed (-1 elsewhere), numbered in
    the order of their first seed, by breadth-first search on a dense symmetric boolean
    adjacency (m, m)."""
    m = adjacency.shape[0]
    labels = np.full(m, -1, dtype=np.int64)
    queue = np.empty(m, dtype=np.int64)
    k = 0
    for s in range(m):
        if not seeds[s] or labels[s] >= 0:
            continue
        labels[s] = k
        queue[0] = s
        head, tail = 0, 1
        while head < tail:
            a = queue[head]
            head += 1
            for b in range(m):
                if adjacency[a, b] and labels[b] < 0:
                    labels[b] = k
                    queue[tail] = b
                    tail += 1
        k += 1
    return labels


def _candidates(positions, radii, prefs, max_speeds, S, tau, R_extra, seeds, movable, extra=None):
    """Agents that can be tied to ``seeds`` by a chain of pairs whose lines may bind.

    Per-pair exact culling bound (proof in ``swarm_cov_env.orca.exact_cull_radius``): A's line
    contains D(0, v_max,A) once ``gap >= tau (2 v_max,A + 2 ||v_A^pref|| + ||v_AB|| + H)``,
    with H = h_A + h_B <= a1_A + a1_B (a1 the largest semi-axis, plus ``extra`` = delta with
    position error); both sides, with the larger speeds. ``gap = ||c|| - R (1 + margin) - b``.
    The chains grow through movable agents only (a fixed agent is a boundary, never a bridge);
    the result also holds the agents next to the chains. Returns a boolean mask (n,).
    """
    S = _EMPTY_22 if S is None else np.ascontiguousarray(S, dtype=np.float64)
    extra = _EMPTY_1 if extra is None else np.ascontiguousarray(extra, dtype=np.float64)
    return _candidate_mask(positions, radii, prefs, max_speeds, S, extra, float(tau), float(R_extra),
                           np.ascontiguousarray(seeds, dtype=np.bool_), np.ascontiguousarray(movable, dtype=np.bool_))


@numba.njit(cache=True)
def _candidate_mask(positions, radii, prefs, max_speeds, S, extra, tau, R_extra, seeds, movable):  # pragma: no cover
    """:func:`_candidates`, compiled: breadth-first search from the movable seeds over a
    bucket grid whose cells are at least as wide as the largest distance at which the pair
    test can hold, so only the 3 x 3 cells around an agent are visited; the pair test is the
    expression of the all-pairs reference (the tests compare the two)."""
    n = positions.shape[0]
    speeds, _, a1 = _speeds_and_axes(prefs, prefs, S)
    if extra.shape[0] > 0:
        a1 = a1 + extra  # the largest ground-velocity error: a1 + delta
    # Every term of the test at its largest (||v_AB|| <= 2 max ||v^pref||), widened for rounding.
    r_top = radii.max()
    reach_top = tau * (2.0 * max_speeds.max() + 4.0 * speeds.max() + 2.0 * a1.max())
    reach_top *= (1.0 + _CULL_SAFETY) * (1.0 + 1e-9)
    cutoff = 2.0 * r_top * (1.0 + 1e-7) + R_extra + reach_top + _CULL_SAFETY * (2.0 * r_top + R_extra + 1e-12)
    # Cells a relative 1e-9 wider than the cutoff: a pair within it is never two cells apart.
    grid = build_grid(positions, cutoff * (1.0 + 1e-9) + 1e-300)
    xmin, ymin, cell, nx, ny, starts, order = grid
    reached = np.zeros(n, dtype=np.bool_)
    near_any = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for i in range(n):
        if seeds[i] and movable[i]:
            reached[i] = True
            queue[tail] = i
            tail += 1
    head = 0
    while head < tail:
        i = queue[head]
        head += 1
        gx = min(max(int((positions[i, 0] - xmin) / cell), 0), nx - 1)
        gy = min(max(int((positions[i, 1] - ymin) / cell), 0), ny - 1)
        for cx in range(max(gx - 1, 0), min(gx + 2, nx)):
            for cy in range(max(gy - 1, 0), min(gy + 2, ny)):
                c = cx * ny + cy
                for q in range(starts[c], starts[c + 1]):
                    j = order[q]
                    if j == i:
                        continue
                    dx = positions[j, 0] - positions[i, 0]
                    dy = positions[j, 1] - positions[i, 1]
                    dist = math.sqrt(dx * dx + dy * dy)
                    R = radii[i] + radii[j]
                    wx = prefs[i, 0] - prefs[j, 0]
                    wy = prefs[i, 1] - prefs[j, 1]
                    v_ab = math.sqrt(wx * wx + wy * wy)
                    vm = max(max_speeds[i], max_speeds[j])
                    pm = max(speeds[i], speeds[j])
                    reach = tau * (2.0 * vm + 2.0 * pm + v_ab + a1[i] + a1[j]) * (1.0 + _CULL_SAFETY)
                    if dist - R * (1.0 + 1e-7) - R_extra <= reach + _CULL_SAFETY * (R + R_extra + 1e-12):
                        near_any[j] = True  # i is movable, so the pair counts
                        if movable[j] and not reached[j]:
                            reached[j] = True
                            queue[tail] = j
                            tail += 1
    return reached | near_any


class _Problem(NamedTuple):
    pair_a: np.ndarray  # (p,) local index of A (in the cluster)
    pair_b: np.ndarray  # (p,) local index of B in the cluster, or -1 (fixed B)
    normal: np.ndarray  # (p, 2)
    rhs: np.ndarray  # (p,) right side, the fixed B's n . v_B already added
    soft: np.ndarray  # (p,) bool


@numba.njit(cache=True)
def _cluster_rows(normal, rhs, binding, soft, in_cluster, local, velocities, cand):  # pragma: no cover - jitted
    """A cluster's (J) rows from the candidates' (m, m) arrays: every binding pair inside the
    cluster once (owner a < b), and every binding pair to an agent outside it with B fixed at
    its current velocity (``n . v_B`` moved into the right side). Returns the fields of
    :class:`_Problem` (A's and B's indices in the cluster, B = -1 when fixed)."""
    m = binding.shape[0]
    count = 0
    for a in range(m):
        if in_cluster[a]:
            for b in range(m):
                if binding[a, b] and (a < b or not in_cluster[b]):
                    count += 1
    pair_a = np.empty(count, dtype=np.int64)
    pair_b = np.empty(count, dtype=np.int64)
    normals = np.empty((count, 2))
    right = np.empty(count)
    soft_rows = np.empty(count, dtype=np.bool_)
    k = 0
    for a in range(m):
        if not in_cluster[a]:
            continue
        for b in range(m):
            if not (binding[a, b] and (a < b or not in_cluster[b])):
                continue
            pair_a[k] = local[a]
            normals[k, 0] = normal[a, b, 0]
            normals[k, 1] = normal[a, b, 1]
            if in_cluster[b]:
                pair_b[k] = local[b]
                right[k] = rhs[a, b]
            else:
                g = cand[b]
                pair_b[k] = -1
                right[k] = rhs[a, b] + (normal[a, b, 0] * velocities[g, 0] + normal[a, b, 1] * velocities[g, 1])
            soft_rows[k] = soft[a, b]
            k += 1
    return pair_a, pair_b, normals, right, soft_rows


@numba.njit(cache=True)
def _cluster_rows_both(normal, rhs, binding, soft, b_normal, b_rhs, b_binding, b_soft, in_cluster, local, velocities,
                       cand):  # pragma: no cover - jitted
    """:func:`_cluster_rows` of the rows with the true radius, then of the buffer rows (an
    all-False ``b_binding`` when there is no buffer), concatenated in that order."""
    a1, b1, n1, r1, s1 = _cluster_rows(normal, rhs, binding, soft, in_cluster, local, velocities, cand)
    a2, b2, n2, r2, s2 = _cluster_rows(b_normal, b_rhs, b_binding, b_soft, in_cluster, local, velocities, cand)
    return (np.concatenate((a1, a2)), np.concatenate((b1, b2)), np.concatenate((n1, n2)), np.concatenate((r1, r2)),
            np.concatenate((s1, s2)))


@numba.njit(cache=True)
def _cluster_graph(x, radii, prefs, vmax, S, extra, tau, dt, margin, buffer, seeds, movable):  # pragma: no cover
    """Steps 1 of :func:`repair_jointly` in one compiled call: the candidates
    (:func:`_candidate_mask`), their arrays, their (J) rows with the true radius and (with a
    buffer) the buffer radius (:func:`_pair_rows`), and the clusters (:func:`_components` over
    the pairs that can bind, through movable agents).

    Returns (cand, sub = (x, radii, prefs, vmax, S, extra) of the candidates, rows = (normal,
    rhs, binding, collision, b_normal, b_rhs, b_binding, b_soft), labels). Without a buffer the
    second set repeats the first with no binding pair (so that it adds no row)."""
    cand = np.nonzero(_candidate_mask(x, radii, prefs, vmax, S, extra, tau, buffer, seeds, movable))[0]
    m = cand.shape[0]
    sx = np.empty((m, 2))
    sp = np.empty((m, 2))
    sr = np.empty(m)
    sv = np.empty(m)
    sS = np.empty((m if S.shape[0] > 0 else 0, 2, 2))
    se = np.empty(m if extra.shape[0] > 0 else 0)
    mov = np.empty(m, dtype=np.bool_)
    start = np.empty(m, dtype=np.bool_)
    for c in range(m):
        g = cand[c]
        sx[c, 0], sx[c, 1] = x[g, 0], x[g, 1]
        sp[c, 0], sp[c, 1] = prefs[g, 0], prefs[g, 1]
        sr[c] = radii[g]
        sv[c] = vmax[g]
        if S.shape[0] > 0:
            for r in range(2):  # element by element: a slice copy compiles numba's shape-error formatting
                for q in range(2):
                    sS[c, r, q] = S[g, r, q]
        if extra.shape[0] > 0:
            se[c] = extra[g]
        mov[c] = movable[g]
        start[c] = seeds[g] and movable[g]
    normal, rhs, binding, branch = _rows_for(sx, sr, sp, sv, sS, tau, dt, margin, 0.0, se)
    collision = branch == _COLLISION_BRANCH  # soft: pairs already in contact are outside the theorem
    if buffer > 0.0:
        b_normal, b_rhs, b_binding, _ = _rows_for(sx, sr, sp, sv, sS, tau, dt, margin, buffer, se)
        b_soft = np.ones_like(b_binding)  # every buffer row is soft
    else:
        b_normal, b_rhs, b_binding, b_soft = normal, rhs, np.zeros_like(binding), collision
    adjacency = np.empty((m, m), dtype=np.bool_)
    for a in range(m):
        for b in range(m):
            adjacency[a, b] = (binding[a, b] or b_binding[a, b]) and mov[a] and mov[b]
    labels = _components(adjacency, start)
    return cand, (sx, sr, sp, sv, sS, se), (normal, rhs, binding, collision, b_normal, b_rhs, b_binding, b_soft), labels


@numba.njit(cache=True)
def _rows_for(x, radii, prefs, vmax, S, tau, dt, margin, buffer, extra):  # pragma: no cover - jitted
    """:func:`_pair_rows`, compiled (S and extra empty when absent)."""
    m = x.shape[0]
    if m < 2:
        return (np.zeros((m, m, 2)), np.full((m, m), -np.inf), np.zeros((m, m), dtype=np.bool_),
                np.zeros((m, m), dtype=np.int64))
    out, js, branches, redundant = _all_lines(x, radii, prefs, prefs, vmax, S, tau, dt, margin, buffer, extra)
    return _rows_of_lines(out, js, branches, redundant, prefs)


#: Outcomes of :func:`_repair_cluster`.
_REPAIRED, _FALLBACK, _DEFERRED = 0, 1, 2


@numba.njit(cache=True)
def _compiled_tier(pair_a, pair_b, normal, rhs, soft, keep_soft, relax, kp, vm, ac, al, area_m, off, scale,
                   gate):  # pragma: no cover - jitted
    """One tier of :func:`_repair_cluster`: the rows (all, or the hard ones when not
    ``keep_soft``), solved by :func:`~swarm_cov_env.orca.disc_qp.solve_disc_qp`. Returns
    (status, v): SOLVED with v (k, 2); INFEASIBLE; or UNSURE, also for a program above ``gate``
    variables (``gate < 0``: no gate), which :func:`_solve` would give Clarabel."""
    k = kp.shape[0]
    if keep_soft:
        a, b, nrm, r, sf = pair_a, pair_b, normal, rhs, soft
    else:
        hard = ~soft
        a, b, nrm, r, sf = pair_a[hard], pair_b[hard], normal[hard], rhs[hard], soft[hard]
    data, indices, indptr, bb, q, n_lin, n_soc = _conic_problem(a, b, nrm, r, sf, relax, vm, ac, al, area_m, off, kp,
                                                            1.0 / scale, _PLAN_MARGIN, _SLACK_WEIGHT)
    if gate >= 0 and q.shape[0] > gate:
        return UNSURE, np.empty((k, 2))
    status, z = solve_disc_qp(data, indices, indptr, bb, q, n_lin, n_soc, k)
    v = np.empty((k, 2))
    if status == SOLVED:
        for i in range(k):
            v[i, 0] = z[2 * i] * scale
            v[i, 1] = z[2 * i + 1] * scale
    return status, v


@numba.njit(cache=True)
def _repair_cluster(lab, k_index, labels, cand, x, prefs, vmax_all, S, rho, delta, sub, tau, dt, margin, rows, area_m,
                    area_b, act_c, act_l, penalty_only, gate, out, seeds, repaired, fallback, cluster):  # pragma: no cover
    """One cluster of :func:`repair_jointly` with the compiled solver, the same steps and tiers
    as its Python loop (which calls :func:`_solve`), bit for bit. ``rows``: the candidates'
    (normal, rhs, binding, collision, b_normal, b_rhs, b_binding, b_soft); ``sub``: their
    (x, radii, prefs, vmax, S, extra) for the short-horizon rows; ``gate``: the variables
    above which ``solver="auto"`` gives Clarabel the program (-1: ``"compiled"``).

    Writes ``out``, ``repaired``, ``fallback``, ``cluster`` for the cluster and returns
    (outcome, relaxed, shortened); :data:`_DEFERRED` (a tier this solver cannot certify, or too
    large): nothing of the cluster is decided, the caller solves it as before."""
    normal, rhs, binding, collision, b_normal, b_rhs, b_binding, b_soft = rows
    m = cand.shape[0]
    in_c = np.zeros(m, dtype=np.bool_)
    pos_in = np.full(m, -1, dtype=np.int64)
    size = 0
    for c in range(m):
        if labels[c] == lab:
            in_c[c] = True
            pos_in[c] = size
            size += 1
    glob = np.empty(size, dtype=np.int64)
    for c in range(m):
        if in_c[c]:
            glob[pos_in[c]] = cand[c]
    pair_a, pair_b, nrm, r, soft = _cluster_rows_both(normal, rhs, binding, collision, b_normal, b_rhs, b_binding,
                                                      b_soft, in_c, pos_in, out, cand)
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
    if area_m.shape[0] > 0:  # the first pass's own area lines (docs/safety.md 3.2 and section 8)
        step_speed = vm.copy()
        if with_act:
            for i in range(size):
                step_speed[i] = vm[i] + np.sqrt(ac[i, 0] * ac[i, 0] + ac[i, 1] * ac[i, 1])
        off = area_offsets(x, glob, area_m, area_b, S, 1.0 / dt, rho, delta, step_speed)
    else:
        off = np.empty((0, 2))
    scale = vm.max()
    any_soft = False
    for u in range(soft.shape[0]):
        any_soft = any_soft or soft[u]
    everything = np.ones(soft.shape[0], dtype=np.bool_)
    not_soft = ~soft
    # Tiers as repair_jointly's: (keep the soft rows, relax them).
    if not any_soft:
        n_tiers = 1
    else:
        n_tiers = 2 if penalty_only else 3
    for t in range(n_tiers):
        if not any_soft:
            keep_soft, relax = True, False
        elif penalty_only:
            keep_soft, relax = t == 0, t == 0
        else:
            keep_soft, relax = t < 2, t == 1
        status, v = _compiled_tier(pair_a, pair_b, nrm, r, soft, keep_soft, relax, kp, vm, ac, al, area_m, off,
                                   scale, gate)
        if status == UNSURE and gate >= 0:
            return _DEFERRED, False, False
        if status == SOLVED and _rows_hold(v, pair_a, pair_b, nrm, r, not_soft, vm, ac, al, area_m, off):
            relaxed = not _rows_hold(v, pair_a, pair_b, nrm, r, everything, vm, ac, al, area_m, off)
            _decide(glob, v, k_index, out, repaired, cluster)
            return _REPAIRED, relaxed, False
    if tau > dt:  # the last tier: the step's own horizon (repair_jointly's comment)
        sx, sr, sp, sv, sS, sextra = sub
        s_normal, s_rhs, s_binding, s_branch = _rows_for(sx, sr, sp, sv, sS, dt, dt, margin, 0.0, sextra)
        qa, qb, qn, qr, qs = _cluster_rows(s_normal, s_rhs, s_binding, s_branch == _COLLISION_BRANCH, in_c, pos_in,
                                           out, cand)
        hard = ~qs
        qa, qb, qn, qr, qs = qa[hard], qb[hard], qn[hard], qr[hard], qs[hard]
        every_row = qs.shape[0] >= 0  # True as a run-time value: literal flags would compile the tier twice
        status, v = _compiled_tier(qa, qb, qn, qr, qs, every_row, not every_row, kp, vm, ac, al, area_m, off, scale,
                                   gate)
        if status == UNSURE and gate >= 0:
            return _DEFERRED, False, False
        if status == SOLVED and _rows_hold(v, qa, qb, qn, qr, ~qs, vm, ac, al, area_m, off):
            _decide(glob, v, k_index, out, repaired, cluster)
            return _REPAIRED, any_soft, True
    for i in range(size):
        cluster[glob[i]] = k_index
        fallback[glob[i]] = seeds[glob[i]]
    return _FALLBACK, False, False


@numba.njit(cache=True)
def repair_clusters(x, radii, prefs, vmax, S, rho, delta, tau, dt, margin, buffer, seeds, movable, area_m, area_b,
                    act_c, act_l, gate, out, repaired, fallback, cluster):  # pragma: no cover - jitted
    """:func:`repair_jointly` with the compiled solver (``soft="hard_first"``) in one compiled
    call, for callers that are compiled themselves (the shield's first pass): the candidate
    graph (:func:`_cluster_graph`), then every cluster in order (:func:`_repair_cluster`).

    Arguments as :func:`repair_jointly` prepares them: ``radii`` already ``r + rho`` with
    position errors, S, rho, delta, area_m/area_b, act_c/act_l empty when absent, ``gate`` the
    variables above which a program is deferred (:data:`COMPILED_MAX_VARIABLES`). Writes
    ``out`` (the first-pass velocities on entry), ``repaired``, ``fallback``, ``cluster`` (zero,
    zero, -1 on entry) and returns True; or returns False as soon as a cluster is deferred
    (too large, or a tier the compiled solver cannot certify), the outputs then undecided: the
    caller runs :func:`repair_jointly`, whose Python loop gives that cluster to Clarabel, from
    the first pass again. Where it returns True the result is repair_jointly's, bit for bit."""
    cand, sub, rows, labels = _cluster_graph(x, radii, prefs, vmax, S, delta, tau, dt, margin, buffer, seeds, movable)
    n_clusters = 0
    for c in range(labels.shape[0]):
        n_clusters = max(n_clusters, labels[c] + 1)
    for k in range(n_clusters):  # seed labels are 0, 1, ... in the order of their first seed
        outcome, _, _ = _repair_cluster(k, k, labels, cand, x, prefs, vmax, S, rho, delta, sub, tau, dt, margin, rows,
                                        area_m, area_b, act_c, act_l, False, gate, out, seeds, repaired, fallback,
                                        cluster)
        if outcome == _DEFERRED:
            return False
    return True


@numba.njit(cache=True)
def _decide(glob, v, k_index, out, repaired, cluster):  # pragma: no cover - jitted
    for i in range(glob.shape[0]):
        out[glob[i], 0] = v[i, 0]
        out[glob[i], 1] = v[i, 1]
        repaired[glob[i]] = True
        cluster[glob[i]] = k_index


def _solve(prob, prefs, vmax, act_c, act_l, area_m, area_off, relax, scale, solver="auto"):
    """One solve of a tier's conic program. ``relax``: the soft rows get penalised slacks.
    Returns v (k, 2) or None.

    The problem is solved in units of ``scale`` (the cluster's largest v_max): velocities are
    divided by it, so the planning margin, the solvers' tolerances and the slack weight are all
    relative, and the same jam at any length or speed scale gets the same answer (with
    absolute units a jam scaled by 1e-3 needed 0.3 % of slack to be repaired instead of 1e-5).
    Area rows that cannot bind inside the speed disc (offset >= v_max) are left out of the
    solve (the check in :func:`_verified` keeps them).

    ``solver``: ``"auto"`` solves programs of up to :data:`COMPILED_MAX_VARIABLES` variables with
    the compiled interior-point method of :mod:`swarm_cov_env.orca.disc_qp` and hands larger
    ones, and any it is unsure of, to Clarabel; ``"compiled"`` never calls Clarabel (unsure is
    None); ``"clarabel"`` always does.
    """
    k = len(prefs)
    nv = 2 * k
    data, indices, indptr, b, q, n_lin, n_soc = _conic_problem(
        prob.pair_a, prob.pair_b, prob.normal, prob.rhs, prob.soft, relax, vmax,
        _EMPTY_2 if act_c is None else act_c, _EMPTY_1 if act_l is None else act_l,
        _EMPTY_2 if area_m is None else area_m, _EMPTY_2 if area_off is None else area_off,
        prefs, 1.0 / scale, _PLAN_MARGIN, _SLACK_WEIGHT,
    )
    nx = len(q)
    if solver == "compiled" or (solver == "auto" and nx <= COMPILED_MAX_VARIABLES):
        status, x = solve_disc_qp(data, indices, indptr, b, q, n_lin, n_soc, k)
        if status == SOLVED:
            return x[:nv].reshape(k, 2) * scale
        if status == INFEASIBLE or solver == "compiled":
            return None
    return _solve_with_clarabel(data, indices, indptr, b, q, n_lin, n_soc, k, scale)


def _solve_with_clarabel(data, indices, indptr, b, q, n_lin, n_soc, k, scale):
    """:func:`_solve`'s program by Clarabel (an interior-point conic solver; sparse, so it is the
    one for large clusters). Returns v (k, 2) or None."""
    import clarabel

    nv = 2 * k
    nx = len(q)
    A = sp.csc_matrix((data, indices, indptr), shape=(len(b), nx))
    P = _objective_matrix(nv, nx)
    cones = [clarabel.NonnegativeConeT(n_lin)] + [clarabel.SecondOrderConeT(3)] * (n_soc * k)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_feas = 1e-10
    settings.tol_gap_abs = 1e-10
    settings.tol_gap_rel = 1e-10
    settings.max_iter = 200
    solution = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
    if str(solution.status) not in ("Solved", "AlmostSolved"):
        return None
    x = np.asarray(solution.x, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        return None
    return x[:nv].reshape(k, 2) * scale


@numba.njit(cache=True)
def _conic_problem(pair_a, pair_b, normal, rhs, soft, relax, vmax, act_c, act_l, area_m, area_off, prefs, inv,
                   delta, slack_weight):  # pragma: no cover - jitted
    """The data of :func:`_solve`'s conic program, in the solver's units (velocities times
    ``inv``): A as CSC (data, int32 row indices sorted within each column, int32 column
    pointers), b, q, the number of linear rows and of cones per agent.

    Rows, in order: the pair rows ``-(n . v_a) + n . v_b - s <= -(rhs inv + delta)`` (B fixed
    when ``pair_b < 0``; the slack s only on soft rows, with ``relax``); ``-s <= 0`` per slack;
    the area rows ``m . v <= off inv - delta`` of every agent and edge with ``off < v_max`` (the
    others hold for any ||v|| <= v_max); then per agent its speed cone ``(vmax inv - delta, v)``
    and, with actuator discs, ``(u_max inv - delta, v - v_hat inv)``.
    """
    k = prefs.shape[0]
    nv = 2 * k
    p = rhs.shape[0]
    ns = 0
    if relax:
        for r in range(p):
            if soft[r]:
                ns += 1
    nx = nv + ns
    n_area = 0
    for i in range(k if area_m.shape[0] > 0 else 0):
        for e in range(area_m.shape[0]):
            if area_off[i, e] < vmax[i]:
                n_area += 1
    n_soc = 2 if act_c.shape[0] > 0 else 1
    n_lin = p + ns + n_area
    n_rows = n_lin + 3 * n_soc * k
    cap = 4 * p + 2 * ns + 2 * n_area + 2 * n_soc * k
    t_row = np.empty(cap, dtype=np.int64)
    t_col = np.empty(cap, dtype=np.int64)
    t_val = np.empty(cap)
    b = np.zeros(n_rows)
    t = 0
    for r in range(p):
        a = pair_a[r]
        t_row[t], t_col[t], t_val[t] = r, 2 * a, -normal[r, 0]
        t_row[t + 1], t_col[t + 1], t_val[t + 1] = r, 2 * a + 1, -normal[r, 1]
        t += 2
        if pair_b[r] >= 0:
            t_row[t], t_col[t], t_val[t] = r, 2 * pair_b[r], normal[r, 0]
            t_row[t + 1], t_col[t + 1], t_val[t + 1] = r, 2 * pair_b[r] + 1, normal[r, 1]
            t += 2
        b[r] = -(rhs[r] * inv + delta)
    row = p
    if ns > 0:
        slack = 0
        for r in range(p):
            if soft[r]:
                t_row[t], t_col[t], t_val[t] = r, nv + slack, -1.0
                t_row[t + 1], t_col[t + 1], t_val[t + 1] = row + slack, nv + slack, -1.0
                t += 2
                slack += 1
        row += ns
    for i in range(k if area_m.shape[0] > 0 else 0):
        for e in range(area_m.shape[0]):
            if area_off[i, e] < vmax[i]:
                t_row[t], t_col[t], t_val[t] = row, 2 * i, area_m[e, 0]
                t_row[t + 1], t_col[t + 1], t_val[t + 1] = row, 2 * i + 1, area_m[e, 1]
                t += 2
                b[row] = area_off[i, e] * inv - delta
                row += 1
    # Second-order cones (t, x): t - ||x|| >= 0 with t = b0, x = b[1:] - A[1:] v.
    for i in range(k):
        base = row + 3 * n_soc * i
        for d in range(n_soc):
            t_row[t], t_col[t], t_val[t] = base + 3 * d + 1, 2 * i, -1.0
            t_row[t + 1], t_col[t + 1], t_val[t + 1] = base + 3 * d + 2, 2 * i + 1, -1.0
            t += 2
        b[base] = vmax[i] * inv - delta
        if n_soc == 2:
            b[base + 3] = act_l[i] * inv - delta
            b[base + 4] = -act_c[i, 0] * inv
            b[base + 5] = -act_c[i, 1] * inv
    # CSC: bucket the triplets by column, rows ascending within each (no entry repeats).
    indptr = np.zeros(nx + 1, dtype=np.int32)
    for u in range(t):
        indptr[t_col[u] + 1] += 1
    for c in range(nx):
        indptr[c + 1] += indptr[c]
    fill = indptr[:-1].copy()
    indices = np.empty(t, dtype=np.int32)
    data = np.empty(t)
    for u in range(t):
        c = t_col[u]
        pos = fill[c]
        while pos > indptr[c] and indices[pos - 1] > t_row[u]:
            indices[pos] = indices[pos - 1]
            data[pos] = data[pos - 1]
            pos -= 1
        indices[pos] = t_row[u]
        data[pos] = t_val[u]
        fill[c] += 1
    q = np.empty(nx)
    for i in range(k):
        q[2 * i] = -2.0 * inv * prefs[i, 0]
        q[2 * i + 1] = -2.0 * inv * prefs[i, 1]
    for c in range(nv, nx):
        q[c] = slack_weight
    return data, indices, indptr, b, q, n_lin, n_soc


@functools.lru_cache(maxsize=64)
def _objective_matrix(nv, nx):
    """P of :func:`_solve`: 2 on the diagonal of the nv velocity columns of nx (slacks: 0).
    Cached by size (the solver only reads it)."""
    indptr = np.minimum(np.arange(nx + 1), nv).astype(np.int32)
    return sp.csc_matrix((np.full(nv, 2.0), np.arange(nv, dtype=np.int32), indptr), shape=(nx, nx))


def _verified(v, prob, vmax, act_c, act_l, area_m, area_off, hard_only=True):
    """Every hard row of the cluster at v, checked in double precision with no tolerance."""
    keep = ~prob.soft if hard_only else np.ones(len(prob.rhs), dtype=bool)
    return _rows_hold(
        v, prob.pair_a, prob.pair_b, prob.normal, prob.rhs, keep, vmax,
        _EMPTY_2 if act_c is None else act_c, _EMPTY_1 if act_l is None else act_l,
        _EMPTY_2 if area_m is None else area_m, _EMPTY_2 if area_off is None else area_off,
    )


@numba.njit(cache=True)
def _rows_hold(v, pair_a, pair_b, normal, rhs, keep, vmax, act_c, act_l, area_m, area_off):  # pragma: no cover
    """:func:`_verified`'s checks: (J) rows ``(v_a - v_b) . n >= rhs`` (B fixed when
    ``pair_b < 0``: its n . v_B is in rhs), speed discs, exact actuator discs, area rows."""
    for r in range(rhs.shape[0]):
        if not keep[r]:
            continue
        a = pair_a[r]
        b = pair_b[r]
        dx = v[a, 0] - (v[b, 0] if b >= 0 else 0.0)
        dy = v[a, 1] - (v[b, 1] if b >= 0 else 0.0)
        if dx * normal[r, 0] + dy * normal[r, 1] < rhs[r]:
            return False
    for i in range(v.shape[0]):
        if v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] > vmax[i] * vmax[i]:
            return False
        if act_c.shape[0] > 0:
            ux = v[i, 0] - act_c[i, 0]
            uy = v[i, 1] - act_c[i, 1]
            if ux * ux + uy * uy > act_l[i] * act_l[i] * (1.0 - 1e-12):
                return False
        for e in range(area_m.shape[0]):
            if v[i, 0] * area_m[e, 0] + v[i, 1] * area_m[e, 1] > area_off[i, e]:
                return False
    return True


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
            :mod:`~swarm_cov_env.orca.disc_qp` for clusters of up to
            :data:`COMPILED_MAX_VARIABLES` variables, Clarabel for larger ones and for any the
            compiled method cannot certify), ``"compiled"`` or ``"clarabel"``. Every solver's
            result is verified the same way, so this chooses the speed, not the guarantee;
            the two solvers' optima agree to their tolerances (about 1e-5 v_max).
    Returns:
        :class:`JointRepair`.
    """
    x = _shaped("positions", positions, (2,))
    n = len(x)
    radii = _shaped("radii", radii, (), n)
    prefs = _shaped("pref_velocities", pref_velocities, (2,), n)
    vmax_all = _shaped("max_speeds", max_speeds, (), n)
    out = _shaped("velocities", velocities, (2,), n).copy()
    seeds = _shaped("infeasible", infeasible, (), n, bool)
    fixed = np.zeros(n, dtype=bool) if fixed is None else _shaped("fixed", fixed, (), n, bool)
    S = None if uncertainty is None else _shaped("uncertainty", uncertainty, (2, 2), n)
    if (actuator_centers is None) != (max_thrusts is None):
        raise ValueError("actuator_centers and max_thrusts must be given together")
    if actuator_centers is not None:
        actuator_centers = _shaped("actuator_centers", actuator_centers, (2,), n)
        max_thrusts = _shaped("max_thrusts", max_thrusts, (), n)
    if area is not None:
        area = _shaped("area", area, (2,))
        if len(area) < 3:
            raise ValueError(f"area must have at least 3 vertices, got {len(area)}")
    if soft not in SOFT_MODES:
        raise ValueError(f"soft must be one of {SOFT_MODES}, got {soft!r}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    buffer = _safety_buffer(safety_buffer)
    tau, dt = _positive("time_horizon", time_horizon), _positive("time_step", time_step)
    _raise_for(*_validate_values(x, radii, prefs, prefs, vmax_all, _EMPTY_22 if S is None else S,
                                 _EMPTY_2, _EMPTY_2, _EMPTY_1))
    rho, delta = error_bounds(position_bounds, extra_velocity_errors, n)
    errors = rho.shape[0] > 0
    if errors:
        radii = radii + rho  # the disc bound of the position errors along every pair direction
    movable = ~fixed
    if not (seeds & movable).any():  # nothing to repair: the first pass as it is
        return JointRepair(out, np.zeros(n, bool), np.zeros(n, bool), np.full(n, -1, np.int64),
                           np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))

    margin = _radius_margin(radius_margin)
    cand, sub_arrays, rows, labels = _cluster_graph(
        x, radii, prefs, vmax_all, _EMPTY_22 if S is None else np.ascontiguousarray(S, dtype=np.float64),
        delta if errors else _EMPTY_1, float(tau), float(dt), margin, float(buffer), seeds, movable,
    )
    normal, rhs, binding, collision, b_normal, b_rhs, b_binding, b_soft = rows
    sub = sub_arrays[:5]
    sub_extra = sub_arrays[5] if errors else None
    seed_labels = range(int(labels.max()) + 1)  # numbered 0, 1, ... in the order of their first seed

    area_m = area_b = None
    if area is not None:
        area_m, area_b = _area_normals(area)  # cached: the env's area is the same every step
    act_c = None if actuator_centers is None else np.asarray(actuator_centers, dtype=np.float64)
    act_l = None if max_thrusts is None else np.asarray(max_thrusts, dtype=np.float64)

    repaired = np.zeros(n, dtype=bool)
    fallback = np.zeros(n, dtype=bool)
    cluster = np.full(n, -1, dtype=np.int64)
    sizes, seconds, relaxed, shortened = [], [], [], []
    short = None  # (J) rows of the candidates over the step's own horizon, built when needed
    compiled = solver != "clarabel"
    if compiled:
        gate = COMPILED_MAX_VARIABLES if solver == "auto" else -1
        no_area = (_EMPTY_2, _EMPTY_1) if area_m is None else (area_m, area_b)
    for k, lab in enumerate(seed_labels):
        t0 = time.perf_counter()
        if compiled:  # the whole cluster in one compiled call; Python below only if it defers
            outcome, was_relaxed, was_shortened = _repair_cluster(
                lab, k, labels, cand, x, prefs, vmax_all, _EMPTY_22 if S is None else S, rho if errors else _EMPTY_1,
                delta if errors else _EMPTY_1, sub_arrays, tau, dt, margin, rows, no_area[0], no_area[1],
                _EMPTY_2 if act_c is None else act_c, _EMPTY_1 if act_l is None else act_l, soft == "penalty", gate,
                out, seeds, repaired, fallback, cluster,
            )
            if outcome != _DEFERRED:
                sizes.append(int(np.count_nonzero(labels == lab)))
                seconds.append(time.perf_counter() - t0)
                relaxed.append(bool(was_relaxed))
                shortened.append(bool(was_shortened))
                continue
        loc = np.flatnonzero(labels == lab)  # indices into cand
        glob = cand[loc]
        cluster[glob] = k
        in_c = np.zeros(len(cand), dtype=bool)
        in_c[loc] = True
        pos_in = np.full(len(cand), -1)
        pos_in[loc] = np.arange(len(loc))

        # The (J) rows with the true radius, then (with a buffer) those with the buffer radius.
        prob = _Problem(*_cluster_rows_both(normal, rhs, binding, collision, b_normal, b_rhs, b_binding, b_soft,
                                            in_c, pos_in, out, cand))
        kp = prefs[glob]
        vm = vmax_all[glob]
        ac = None if act_c is None else act_c[glob]
        al = None if act_l is None else act_l[glob]
        off = None
        if area_m is not None:  # the first pass's own area lines (docs/safety.md 3.2 and section 8)
            step_speed = vm if ac is None else vm + np.sqrt(ac[:, 0] * ac[:, 0] + ac[:, 1] * ac[:, 1])
            off = area_offsets(x, glob, area_m, area_b, _EMPTY_22 if S is None else S, 1.0 / dt,
                               rho if errors else _EMPTY_1, delta if errors else _EMPTY_1, step_speed)
        scale = float(vm.max())  # v_max > 0: the solver's unit of velocity
        v = None
        was_relaxed = False
        # Tiers: every row hard; soft rows relaxed by penalised slacks; soft rows dropped (the
        # bare hard problem, so that a numerically hard penalised solve never reports a
        # fallback where safe velocities exist).
        any_soft = bool(prob.soft.any())
        tiers = ((False, False), (False, True), (True, False)) if soft == "hard_first" else ((False, True), (True, False))
        if not any_soft:
            tiers = ((False, False),)
        for hard_only, relax in tiers:
            tier = _Problem(*(f[~prob.soft] for f in prob)) if hard_only else prob
            cand_v = _solve(tier, kp, vm, ac, al, area_m, off, relax, scale, solver)
            if cand_v is not None and _verified(cand_v, prob, vm, ac, al, area_m, off, hard_only=True):
                v = cand_v
                was_relaxed = not _verified(cand_v, prob, vm, ac, al, area_m, off, hard_only=False)
                break
        was_shortened = False
        if v is None and tau > dt:
            # Last tier: the step's own horizon. (J) over (0, tau] is stricter than the step
            # needs; (J) over (0, dt] still keeps every pair of the cluster apart during the
            # step (condition 1 of docs/safety.md is tau >= dt). Pairs to agents outside the
            # cluster are not binding under tau, so they stay safe over tau >= dt.
            if short is None:
                short = _pair_rows(*sub, dt, dt, margin, 0.0, sub_extra)
            s_normal, s_rhs, s_binding, s_branch = short
            short_prob = _Problem(*_cluster_rows(s_normal, s_rhs, s_binding, s_branch == _COLLISION_BRANCH, in_c,
                                                 pos_in, out, cand))
            short_prob = _Problem(*(f[~short_prob.soft] for f in short_prob))
            cand_v = _solve(short_prob, kp, vm, ac, al, area_m, off, False, scale, solver)
            if cand_v is not None and _verified(cand_v, short_prob, vm, ac, al, area_m, off, hard_only=True):
                v = cand_v
                was_shortened = True
                was_relaxed = any_soft  # the soft rows were left out
        if v is not None:
            out[glob] = v
            repaired[glob] = True
        else:
            fallback[glob] = seeds[glob]
        sizes.append(len(glob))
        seconds.append(time.perf_counter() - t0)
        relaxed.append(was_relaxed)
        shortened.append(was_shortened)
    return JointRepair(out, repaired, fallback, cluster, np.asarray(sizes, np.int64),
                       np.asarray(seconds), np.asarray(relaxed, bool), np.asarray(shortened, bool))
