"""The pair rows of the joint repair: the constraint (J) of every pair from its ORCA lines.

For agents A, B with ORCA lines (4.40)-(4.41) through ``q_A`` with normal n (module docstring
of :mod:`swarm_cov_env.orca.repair`), the sum of the two half-planes is ::

    (v_A - v_B) . n >= 2 (q_A - v_A^pref) . n + v_AB . n        (J)

In compiled code the pair rows of a set of m agents are the tuple ``(normal (m, m, 2), rhs
(m, m), binding (m, m), soft (m, m))``: for every ordered pair (a, b) A's normal n, the right
side of ``(v_a - v_b) . n >= rhs``, whether the line can bind for a or for b, and whether the
row is soft (tiers). A cluster's rows are the tuple ``(pair_a, pair_b, normal, rhs, soft)`` of
its p binding pairs: A's and B's indices in the cluster (B = -1 when B is outside it and fixed
at its current velocity, its ``n . v_B`` already in rhs), (p, 2) normals, (p,) right sides and
(p,) soft flags.
"""

from __future__ import annotations

import numba
import numpy as np

from ..lines import DX, DY, PX, PY, all_lines
from ..validate import EMPTY_1, EMPTY_22

__all__ = ["COLLISION_BRANCH", "joint_pair_rows", "pair_rows", "pair_row_arrays",
           "cluster_pair_rows", "cluster_rows", "hard_rows"]

#: Branch code of pairs already in contact (``swarm_cov_env.orca.BRANCH_NAMES``).
COLLISION_BRANCH = 3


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


def pair_rows(x, radii, prefs, vmax, S, tau, dt, margin, buffer, extra):
    """``joint_pair_rows(orca_lines(...), prefs, ...)`` for the repair's own checked arrays: the
    compiled all-pairs lines (the kernel :func:`~swarm_cov_env.orca.orca_lines` runs), read
    straight into the (m, m) arrays (:func:`pair_row_arrays`, with None for no ellipses and no
    extra errors). The same values, bit for bit."""
    return pair_row_arrays(x, radii, prefs, vmax, EMPTY_22 if S is None else S, tau, dt, margin, buffer,
                           EMPTY_1 if extra is None else extra)


@numba.njit(cache=True)
def pair_row_arrays(x, radii, prefs, vmax, S, tau, dt, margin, buffer, extra):  # pragma: no cover - jitted
    """:func:`pair_rows`, compiled (S and extra empty when absent): (normal, rhs, binding,
    branch) of every ordered pair."""
    m = x.shape[0]
    if m < 2:
        return (np.zeros((m, m, 2)), np.full((m, m), -np.inf), np.zeros((m, m), dtype=np.bool_),
                np.zeros((m, m), dtype=np.int64))
    out, js, branches, redundant = all_lines(x, radii, prefs, prefs, vmax, S, tau, dt, margin, buffer, extra)
    return _rows_of_lines(out, js, branches, redundant, prefs)


@numba.njit(cache=True)
def _rows_of_lines(out, js, branches, redundant_lines, prefs):  # pragma: no cover - jitted
    """:func:`_rows_from` on the (m, m - 1) outputs of ``all_lines`` (A's normal is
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


@numba.njit(cache=True)
def cluster_pair_rows(rows, in_cluster, local, velocities, cand):  # pragma: no cover - jitted
    """A cluster's (J) rows (module docstring) from the candidates' pair rows ``rows``: every
    binding pair inside the cluster once (owner a < b), and every binding pair to an agent
    outside it with B fixed at its current velocity (``n . v_B`` moved into the right side).
    ``in_cluster`` (m,) bool and ``local`` (m,) index in the cluster, of each candidate."""
    normal, rhs, binding, soft = rows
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


@numba.njit(cache=True, inline="always")
def cluster_rows(exact, buffered, in_cluster, local, velocities, cand):  # pragma: no cover - jitted
    """The cluster's rows over tau: :func:`cluster_pair_rows` of the rows with the true radius
    (``exact``), then of the buffer rows (``buffered``; no binding pair when there is no
    buffer), concatenated in that order."""
    a1, b1, n1, r1, s1 = cluster_pair_rows(exact, in_cluster, local, velocities, cand)
    a2, b2, n2, r2, s2 = cluster_pair_rows(buffered, in_cluster, local, velocities, cand)
    return (np.concatenate((a1, a2)), np.concatenate((b1, b2)), np.concatenate((n1, n2)), np.concatenate((r1, r2)),
            np.concatenate((s1, s2)))


@numba.njit(cache=True, inline="always")
def hard_rows(rows):  # pragma: no cover - jitted
    """The cluster rows ``rows`` that are not soft, in their order."""
    pair_a, pair_b, normal, rhs, soft = rows
    hard = ~soft
    return pair_a[hard], pair_b[hard], normal[hard], rhs[hard], soft[hard]
