"""The conic program of one tier of a cluster (step 2 of :mod:`swarm_cov_env.orca.repair`),
its solve, and the check of its result.

Per cluster C, in the solver's units (velocities divided by the cluster's largest v_max, so that
the margins, the solvers' tolerances and the slack weight are relative and the same jam at any
length or speed scale gets the same answer; with absolute units a jam scaled by 1e-3 needed
0.3 % of slack to be repaired instead of 1e-5)::

    minimise    sum_{i in C} ||v_i - v_i^pref||^2 + W sum s
    subject to  (J) for every binding pair (minus s on a relaxed soft row), s >= 0,
                ||v_i|| <= v_max,i                          (2.28)
                ||v_i - v_hat_i|| <= u_max,i                (assumption 7, the exact disc)
                m . v_i <= (b - m . x_i - mu) / dt - h_i(m)  (area lines, docs/safety.md 3.2)

every row planned :data:`PLAN_MARGIN` inside. It is solved by the compiled dense interior-point
method of :mod:`swarm_cov_env.orca.disc_qp` (:func:`solve_compiled`) or by Clarabel
(:func:`solve_with_clarabel`), and whatever solved it, the velocities are then checked in double
precision against every hard row with no tolerance (:func:`rows_hold`).
"""

from __future__ import annotations

import functools

import numba
import numpy as np
import scipy.sparse as sp

from ..disc_qp import SOLVED, UNSURE, solve_disc_qp

__all__ = ["COMPILED_MAX_VARIABLES", "PLAN_MARGIN", "SLACK_WEIGHT", "conic_program", "tier_program",
           "solve_compiled", "solve_with_clarabel", "objective_matrix", "rows_hold"]

#: Largest program (velocity and slack variables) that ``solver="auto"`` gives the compiled
#: dense interior-point method; larger ones go to Clarabel, whose sparse factorisation wins there
#: (``jamming_suite.py --timing``: a 20-agent jam, 40 variables, 0.3 ms compiled against 1.2-2.7
#: ms with Clarabel; a 100-agent jam took 0.6 s dense against 10 ms with Clarabel).
COMPILED_MAX_VARIABLES = 64

#: Planning margin, relative to the cluster's speed scale (its largest v_max): rows are solved
#: with this much to spare so that the double-precision check of the exact rows passes despite
#: solver tolerance.
PLAN_MARGIN = 1e-7

#: L1 penalty on soft-row slacks, in the solver's units (velocities divided by the cluster's
#: largest v_max, so cost gradients are of order 4; the multipliers of jammed pair rows stay far
#: below this).
SLACK_WEIGHT = 1e4


@numba.njit(cache=True, inline="always")
def _program_size(soft, relax, vmax, act_c, area_m, area_off, k):  # pragma: no cover - jitted
    """(slacks, area rows, cones per agent, linear rows) of :func:`conic_program`: a slack per
    soft row with ``relax``, an area row per agent and edge with ``off < v_max`` (the others
    hold for any ||v|| <= v_max), a speed cone per agent and, with actuator discs, a second."""
    ns = 0
    if relax:
        for r in range(soft.shape[0]):
            if soft[r]:
                ns += 1
    n_area = 0
    for i in range(k if area_m.shape[0] > 0 else 0):
        for e in range(area_m.shape[0]):
            if area_off[i, e] < vmax[i]:
                n_area += 1
    n_soc = 2 if act_c.shape[0] > 0 else 1
    return ns, n_area, n_soc, soft.shape[0] + ns + n_area


@numba.njit(cache=True, inline="always")
def _linear_rows(pair_a, pair_b, normal, rhs, soft, ns, vmax, area_m, area_off, inv, delta, nv, t_row, t_col, t_val,
                 b):  # pragma: no cover - jitted
    """The linear rows of :func:`conic_program` as triplets (into ``t_row``, ``t_col``,
    ``t_val``) and their right sides (into b): the pair rows, the slack bounds, the area rows.
    Returns the number of triplets and the first row after them."""
    p = rhs.shape[0]
    k = vmax.shape[0]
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
    return t, row


@numba.njit(cache=True, inline="always")
def _cone_rows(t, row, n_soc, vmax, act_c, act_l, inv, delta, t_row, t_col, t_val, b):  # pragma: no cover - jitted
    """The second-order cones (s0, s) of :func:`conic_program` from ``row`` on, after the ``t``
    linear triplets: ``s0 - ||s|| >= 0`` with s0 = b0 and s = b[1:] - A[1:] v, per agent its
    speed cone and, with ``n_soc == 2``, its actuator cone. Returns the number of triplets."""
    for i in range(vmax.shape[0]):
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
    return t


@numba.njit(cache=True, inline="always")
def _csc(t_row, t_col, t_val, t, nx):  # pragma: no cover - jitted
    """The first ``t`` triplets as CSC (data, int32 row indices, int32 column pointers): bucketed
    by column, rows ascending within each (no entry repeats)."""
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
    return data, indices, indptr


@numba.njit(cache=True)
def conic_program(pair_a, pair_b, normal, rhs, soft, relax, vmax, act_c, act_l, area_m, area_off, prefs, inv,
                  delta, slack_weight):  # pragma: no cover - jitted
    """The data of a tier's conic program (module docstring), in the solver's units
    (velocities times ``inv``): A as CSC (data, int32 row indices sorted within each column,
    int32 column pointers), b, q, the number of linear rows and of cones per agent.

    Rows, in order: the pair rows ``-(n . v_a) + n . v_b - s <= -(rhs inv + delta)`` (B fixed
    when ``pair_b < 0``; the slack s only on soft rows, with ``relax``); ``-s <= 0`` per slack;
    the area rows ``m . v <= off inv - delta`` of every agent and edge with ``off < v_max`` (the
    others hold for any ||v|| <= v_max); then per agent its speed cone ``(vmax inv - delta, v)``
    and, with actuator discs, ``(u_max inv - delta, v - v_hat inv)``. The cost is
    ``sum_c x_c^2 + q . x`` with ``q = -2 inv v^pref`` on the velocities and the slack weight
    on the slacks.
    """
    k = prefs.shape[0]
    nv = 2 * k
    p = rhs.shape[0]
    ns, n_area, n_soc, n_lin = _program_size(soft, relax, vmax, act_c, area_m, area_off, k)
    nx = nv + ns
    cap = 4 * p + 2 * ns + 2 * n_area + 2 * n_soc * k
    t_row = np.empty(cap, dtype=np.int64)
    t_col = np.empty(cap, dtype=np.int64)
    t_val = np.empty(cap)
    b = np.zeros(n_lin + 3 * n_soc * k)
    t, row = _linear_rows(pair_a, pair_b, normal, rhs, soft, ns, vmax, area_m, area_off, inv, delta, nv, t_row, t_col,
                          t_val, b)
    t = _cone_rows(t, row, n_soc, vmax, act_c, act_l, inv, delta, t_row, t_col, t_val, b)
    data, indices, indptr = _csc(t_row, t_col, t_val, t, nx)
    q = np.empty(nx)
    for i in range(k):
        q[2 * i] = -2.0 * inv * prefs[i, 0]
        q[2 * i + 1] = -2.0 * inv * prefs[i, 1]
    for c in range(nv, nx):
        q[c] = slack_weight
    return data, indices, indptr, b, q, n_lin, n_soc


@numba.njit(cache=True, inline="always")
def tier_program(rows, relax, agents):  # pragma: no cover - jitted
    """:func:`conic_program` of a cluster's rows ``(pair_a, pair_b, normal, rhs, soft)`` and its
    agents ``(prefs, vmax, act_c, act_l, area_m, area_off, scale)`` (:mod:`.tiers`), in units
    of ``scale``, with the repair's margin and slack weight."""
    pair_a, pair_b, normal, rhs, soft = rows
    prefs, vmax, act_c, act_l, area_m, area_off, scale = agents
    return conic_program(pair_a, pair_b, normal, rhs, soft, relax, vmax, act_c, act_l, area_m, area_off, prefs,
                         1.0 / scale, PLAN_MARGIN, SLACK_WEIGHT)


@numba.njit(cache=True, inline="always")
def solve_compiled(program, k, scale, gate):  # pragma: no cover - jitted
    """Solve a program of :func:`conic_program` by :func:`~swarm_cov_env.orca.disc_qp.solve_disc_qp`.
    Returns (status, v): SOLVED with v (k, 2) back in the units of the velocities; INFEASIBLE;
    or UNSURE, also, without a solve, for a program above ``gate`` variables (``gate < 0``:
    no gate), which ``solver="auto"`` gives Clarabel."""
    data, indices, indptr, b, q, n_lin, n_soc = program
    if gate >= 0 and q.shape[0] > gate:
        return UNSURE, np.empty((k, 2))
    status, z = solve_disc_qp(data, indices, indptr, b, q, n_lin, n_soc, k)
    v = np.empty((k, 2))
    if status == SOLVED:
        for i in range(k):
            v[i, 0] = z[2 * i] * scale
            v[i, 1] = z[2 * i + 1] * scale
    return status, v


@functools.lru_cache(maxsize=64)
def objective_matrix(nv, nx):
    """P of the program, ``x^T P x / 2 = sum_c x_c^2``: 2 on the diagonal of the nv velocity
    columns of nx (slacks: 0). Cached by size (the solver only reads it)."""
    indptr = np.minimum(np.arange(nx + 1), nv).astype(np.int32)
    return sp.csc_matrix((np.full(nv, 2.0), np.arange(nv, dtype=np.int32), indptr), shape=(nx, nx))


def solve_with_clarabel(data, indices, indptr, b, q, n_lin, n_soc, k, scale):
    """A program of :func:`conic_program` by Clarabel (an interior-point conic solver; sparse,
    so it is the one for large clusters). Returns v (k, 2), back in the units of the
    velocities, or None."""
    import clarabel

    nv = 2 * k
    nx = len(q)
    A = sp.csc_matrix((data, indices, indptr), shape=(len(b), nx))
    P = objective_matrix(nv, nx)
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
def rows_hold(v, rows, keep, agents):  # pragma: no cover - jitted
    """The check of a solve, in double precision with no tolerance: at v (k, 2), every row of
    ``rows`` marked in ``keep`` (``(v_a - v_b) . n >= rhs``, B fixed when ``pair_b < 0``: its
    ``n . v_B`` is in rhs), every speed disc, every exact actuator disc and every area row of
    the cluster's ``agents`` (the area rows the program left out too)."""
    pair_a, pair_b, normal, rhs, _ = rows
    _, vmax, act_c, act_l, area_m, area_off, _ = agents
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
