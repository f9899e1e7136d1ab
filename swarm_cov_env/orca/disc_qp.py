"""A compiled primal-dual interior-point solver for the joint repair's small convex programs.

The joint repair (:mod:`swarm_cov_env.orca.repair`) solves, per cluster of k agents, ::

    minimise    sum_c x_c^2 + q . x                (c over the 2k velocity coordinates)
    subject to  G x <= h                           (pair rows, slack bounds, area rows)
                ||x_(2i, 2i+1) - c_j|| <= r_j      (speed discs, exact actuator discs)

in the solver's units (velocities divided by the cluster's largest v_max). Clusters are small
(2-4 agents in the jams of the thesis scenarios), where Clarabel's set-up costs far more than its
iterations. This module solves the same program, from the same conic data
(:func:`swarm_cov_env.orca.repair.program.conic_program`), with the primal-dual interior-point method of
Boyd and Vandenberghe, *Convex Optimization* (2004), section 11.7, on dense Newton systems:

- each disc is the smooth constraint ``(||v - c||^2 - r^2) / (2 r) <= 0``, so the discs stay exact
  discs (no polygon);
- a strictly feasible start comes from phase I (section 11.4): ``minimise s subject to
  f_i(x) <= s``, from any point; its dual bound ``s - eta`` certifies infeasibility when it is
  above zero;
- phase II follows the central path to a surrogate duality gap of ``1e-11 (1 + |f0|)`` and a
  dual residual of ``1e-10 (1 + max |q|)``, the tolerances the repair gave Clarabel, relative
  as Clarabel's are, every iterate strictly inside every constraint (the line search keeps
  ``f_i < 0``); its multipliers start at the size of the objective's gradient (the slack
  weight, with penalised slacks), and a run that stalls within ``1e-8`` of those tolerances
  counts as solved (Clarabel's "AlmostSolved", which the repair accepts too).

Returns a status: :data:`SOLVED`, :data:`INFEASIBLE` (phase I's dual bound is above zero) or
:data:`UNSURE` (no certificate either way within the iteration limit, or a Newton system that is
not numerically positive definite); the repair hands an unsure problem to Clarabel. Whatever
the status, the repair verifies the velocities it keeps against every hard row in double
precision with no tolerance, so this solver decides how fast a cluster is repaired, never
whether the result is safe.

Hand-written on purpose: no well-kept library solves a 4-16 variable conic program without a
set-up that costs more than the solve (Clarabel takes about 0.2 ms of Python and set-up per
call here against microseconds for the iterations), and numba compiles this one into the repair.

Compiled with numba's ``error_model="numpy"``: every division here is by a quantity the method
keeps away from zero (each f_i strictly negative, each disc radius and Cholesky pivot positive,
the surrogate gap positive), so Python's zero-division checks only cost time (12 % of a solve);
were one ever zero, the inf or nan it gives meets the method's own tests (strict feasibility in
the line search, the stopping tests) and the repair's check of the result, instead of raising
ZeroDivisionError inside an env step. Every iterate is the same, bit for bit.

One iteration of :func:`_interior_point` is its stopping tests (:func:`_surrogate_gap`,
:func:`_objective`), the Newton system (:func:`_newton_system`, :func:`_cholesky_solve`), the
multipliers' step (:func:`_multiplier_step`) and the line search (:func:`_line_search`). The
pieces called once per iteration are inlined into it (``inline="always"``; as calls they cost
18 % of a solve); inlining the helpers called from several places as well (:func:`_values`,
:func:`_dual_residual`, :func:`_cholesky_solve`) would save 5 % more of a solve but adds 3 s
to a cold start.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["SOLVED", "INFEASIBLE", "UNSURE", "solve_disc_qp"]

SOLVED, INFEASIBLE, UNSURE = 0, 1, 2

#: Central-path parameter mu of B&V (11.7.3): t = MU m / eta each iteration.
_MU = 10.0
#: Backtracking line search (B&V 11.7.3): sufficient decrease alpha, step shrink beta.
_ALPHA, _BETA = 0.01, 0.5
#: Phase II stops at a surrogate gap below _TOL_GAP (1 + |f0|) and a dual residual below
#: _TOL_FEAS (1 + max |q|) (relative, as Clarabel's tolerances).
_TOL_GAP, _TOL_FEAS = 1e-11, 1e-10
#: A phase II that stalls (no line-search progress, or the iteration limit) at a gap below
#: _ALMOST_GAP (1 + |f0|) and a dual residual below _ALMOST_FEAS has solved the program to the
#: accuracy of Clarabel's "AlmostSolved", which the repair accepts too. Programs with penalised
#: slacks reach it: their multipliers are of the slack weight (1e4), and the complementarity
#: products cannot all fall below 1e-11 in double precision.
_ALMOST_GAP, _ALMOST_FEAS = 1e-8, 1e-7
#: Phase I stops early once every constraint holds with this much to spare (solver units).
_DEEP_ENOUGH = 0.05
#: Phase I's optimum must be this far below zero to start phase II (solver units; the repair
#: plans its rows 1e-7 inside, so a thinner feasible set than this is handed to Clarabel).
_INTERIOR = 1e-10
_MAX_ITER = 100


@numba.njit(cache=True, error_model="numpy")
def _rows_from_conic(data, indices, indptr, b, n_lin, n_soc, k, nx):  # pragma: no cover - jitted
    """The linear rows of the conic data as CSR (``G x <= h``) and the discs (agent, centre, radius)."""
    count = np.zeros(n_lin + 1, dtype=np.int64)
    for c in range(nx):
        for u in range(indptr[c], indptr[c + 1]):
            if indices[u] < n_lin:
                count[indices[u] + 1] += 1
    for r in range(n_lin):
        count[r + 1] += count[r]
    fill = count[:-1].copy()
    cols = np.empty(count[n_lin], dtype=np.int64)
    vals = np.empty(count[n_lin])
    for c in range(nx):  # columns ascending: each row's entries come out sorted by column
        for u in range(indptr[c], indptr[c + 1]):
            r = indices[u]
            if r < n_lin:
                cols[fill[r]] = c
                vals[fill[r]] = data[u]
                fill[r] += 1
    h = b[:n_lin].copy()
    nd = n_soc * k
    agent = np.empty(nd, dtype=np.int64)
    centre = np.empty((nd, 2))
    radius = np.empty(nd)
    for i in range(k):
        for d in range(n_soc):
            j = n_soc * i + d
            base = n_lin + 3 * j
            agent[j] = i
            radius[j] = b[base]
            centre[j, 0] = -b[base + 1]  # the cone's slack is (r, v - c): b = (r, -c)
            centre[j, 1] = -b[base + 2]
    return count, cols, vals, h, agent, centre, radius


@numba.njit(cache=True, error_model="numpy")
def _values(x, phase1, row_ptr, cols, vals, h, agent, centre, radius, f):  # pragma: no cover - jitted
    """f_i(x) of every constraint (minus the phase I variable s = x[-1] in phase I); False where
    one is not strictly negative."""
    n_lin = h.shape[0]
    s = x[x.shape[0] - 1] if phase1 else 0.0
    ok = True
    for r in range(n_lin):
        acc = -h[r]
        for u in range(row_ptr[r], row_ptr[r + 1]):
            acc += vals[u] * x[cols[u]]
        f[r] = acc - s
        if not f[r] < 0.0:
            ok = False
    for j in range(agent.shape[0]):
        ux = x[2 * agent[j]] - centre[j, 0]
        uy = x[2 * agent[j] + 1] - centre[j, 1]
        f[n_lin + j] = (ux * ux + uy * uy - radius[j] * radius[j]) / (2.0 * radius[j]) - s
        if not f[n_lin + j] < 0.0:
            ok = False
    return ok


@numba.njit(cache=True, error_model="numpy")
def _dual_residual(x, lam, phase1, nv, q, row_ptr, cols, vals, agent, centre, radius, out):  # pragma: no cover
    """r_dual = grad f0 + sum_i lam_i grad f_i (B&V (11.53)) into ``out``; returns its norm squared."""
    N = x.shape[0]
    n_lin = row_ptr.shape[0] - 1
    for c in range(N):
        out[c] = q[c]
    if not phase1:
        for c in range(nv):
            out[c] += 2.0 * x[c]
    for r in range(n_lin):
        for u in range(row_ptr[r], row_ptr[r + 1]):
            out[cols[u]] += lam[r] * vals[u]
        if phase1:
            out[N - 1] -= lam[r]
    for j in range(agent.shape[0]):
        a = agent[j]
        w = lam[n_lin + j] / radius[j]
        out[2 * a] += w * (x[2 * a] - centre[j, 0])
        out[2 * a + 1] += w * (x[2 * a + 1] - centre[j, 1])
        if phase1:
            out[N - 1] -= lam[n_lin + j]
    acc = 0.0
    for c in range(N):
        acc += out[c] * out[c]
    return acc


@numba.njit(cache=True, error_model="numpy")
def _cholesky_solve(H, rhs):  # pragma: no cover - jitted
    """Solve H x = rhs in place (rhs becomes x) by Cholesky; False if H is not numerically PD.
    Reads H's lower triangle only (the upper one may be left unset)."""
    N = H.shape[0]
    for j in range(N):
        d = H[j, j]
        for k in range(j):
            d -= H[j, k] * H[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        H[j, j] = d
        for i in range(j + 1, N):
            acc = H[i, j]
            for k in range(j):
                acc -= H[i, k] * H[j, k]
            H[i, j] = acc / d
    for i in range(N):
        acc = rhs[i]
        for k in range(i):
            acc -= H[i, k] * rhs[k]
        rhs[i] = acc / H[i, i]
    for i in range(N - 1, -1, -1):
        acc = rhs[i]
        for k in range(i + 1, N):
            acc -= H[k, i] * rhs[k]
        rhs[i] = acc / H[i, i]
    return True


@numba.njit(cache=True, error_model="numpy", inline="always")
def _surrogate_gap(f, lam):  # pragma: no cover - jitted
    """The surrogate duality gap ``eta = -f(x)^T lam`` of B&V (11.59)."""
    eta = 0.0
    for i in range(f.shape[0]):
        eta -= f[i] * lam[i]
    return eta


@numba.njit(cache=True, error_model="numpy", inline="always")
def _objective(x, q, nv):  # pragma: no cover - jitted
    """Phase II's objective ``f0(x) = q . x + sum_c x_c^2`` (c over the nv velocity coordinates)."""
    f0 = 0.0
    for c in range(x.shape[0]):
        f0 += q[c] * x[c]
    for c in range(nv):
        f0 += x[c] * x[c]
    return f0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _newton_system(x, lam, f, t, phase1, nv, q, row_ptr, cols, vals, agent, centre, radius, H, rhs,
                   grad):  # pragma: no cover - jitted
    """The reduced primal-dual Newton system of B&V (11.55)-(11.56) into H and ``rhs``:
    ``H_pd = hess f0 + sum lam_i hess f_i + sum (lam_i / -f_i) grad f_i grad f_i^T`` and
    ``-(grad f0 + (1/t) sum grad f_i / -f_i)``. H_pd is symmetric, and only its lower triangle
    is built (all :func:`_cholesky_solve` reads); ``grad`` is scratch for a disc's gradient."""
    N = x.shape[0]
    n_lin = row_ptr.shape[0] - 1
    H[:, :] = 0.0
    for c in range(N):
        rhs[c] = -q[c]
    if not phase1:
        for c in range(nv):
            H[c, c] = 2.0
            rhs[c] -= 2.0 * x[c]
    for r in range(n_lin):
        w = lam[r] / -f[r]
        g = 1.0 / (t * -f[r])
        lo, hi = row_ptr[r], row_ptr[r + 1]
        for u in range(lo, hi):
            rhs[cols[u]] -= g * vals[u]
            for v in range(lo, u + 1):  # the lower triangle (a row's columns ascend): all the factorisation reads
                H[cols[u], cols[v]] += w * vals[u] * vals[v]
        if phase1:
            rhs[N - 1] += g
            H[N - 1, N - 1] += w
            for u in range(lo, hi):
                H[N - 1, cols[u]] -= w * vals[u]
    for j in range(agent.shape[0]):
        i = n_lin + j
        a = agent[j]
        w = lam[i] / -f[i]
        g = 1.0 / (t * -f[i])
        grad[0] = (x[2 * a] - centre[j, 0]) / radius[j]
        grad[1] = (x[2 * a + 1] - centre[j, 1]) / radius[j]
        curv = lam[i] / radius[j]
        for u in range(2):
            rhs[2 * a + u] -= g * grad[u]
            H[2 * a + u, 2 * a + u] += curv
            for v in range(u + 1):
                H[2 * a + u, 2 * a + v] += w * grad[u] * grad[v]
        if phase1:
            rhs[N - 1] += g
            H[N - 1, N - 1] += w
            for u in range(2):
                H[N - 1, 2 * a + u] -= w * grad[u]


@numba.njit(cache=True, error_model="numpy", inline="always")
def _multiplier_step(x, dx, lam, f, t, phase1, row_ptr, cols, vals, agent, centre, radius, dlam):  # pragma: no cover
    """The multipliers' Newton step ``dlam_i = (r_cent_i - lam_i grad f_i . dx) / f_i``,
    ``r_cent_i = -lam_i f_i - 1/t`` (B&V (11.54)), into ``dlam``; returns the largest step in
    (0, 1] that keeps every multiplier nonnegative (B&V 11.7.3)."""
    N = x.shape[0]
    n_lin = row_ptr.shape[0] - 1
    step_max = 1.0
    for r in range(n_lin):
        gdx = 0.0
        for u in range(row_ptr[r], row_ptr[r + 1]):
            gdx += vals[u] * dx[cols[u]]
        if phase1:
            gdx -= dx[N - 1]
        dlam[r] = (-lam[r] * f[r] - 1.0 / t - lam[r] * gdx) / f[r]
    for j in range(agent.shape[0]):
        i = n_lin + j
        a = agent[j]
        gdx = ((x[2 * a] - centre[j, 0]) * dx[2 * a] + (x[2 * a + 1] - centre[j, 1]) * dx[2 * a + 1]) / radius[j]
        if phase1:
            gdx -= dx[N - 1]
        dlam[i] = (-lam[i] * f[i] - 1.0 / t - lam[i] * gdx) / f[i]
    for i in range(lam.shape[0]):
        if dlam[i] < 0.0:
            step_max = min(step_max, -lam[i] / dlam[i])
    return step_max


@numba.njit(cache=True, error_model="numpy", inline="always")
def _line_search(x, lam, f, dx, dlam, step_max, t, r2, phase1, nv, q, row_ptr, cols, vals, h, agent, centre, radius,
                 x_new, lam_new, f_new, rd_new):  # pragma: no cover - jitted
    """B&V's backtracking line search on the residual norm ||r_t|| (11.7.3): from 0.99 of
    ``step_max``, shrink by _BETA until the point is strictly feasible and
    ``||r_t(x_new, lam_new)|| <= (1 - _ALPHA step) ||r_t(x, lam)||`` (``r2``: the dual residual
    at (x, lam), squared). Leaves the accepted point in x_new, lam_new, f_new and returns
    (accepted, its dual residual squared)."""
    m = lam.shape[0]
    res = r2
    for i in range(m):
        rc = -lam[i] * f[i] - 1.0 / t
        res += rc * rc
    res = math.sqrt(res)
    step = 0.99 * step_max
    for _ls in range(60):
        for c in range(x.shape[0]):
            x_new[c] = x[c] + step * dx[c]
        for i in range(m):
            lam_new[i] = lam[i] + step * dlam[i]
        if _values(x_new, phase1, row_ptr, cols, vals, h, agent, centre, radius, f_new):
            r2_new = _dual_residual(x_new, lam_new, phase1, nv, q, row_ptr, cols, vals, agent, centre, radius,
                                    rd_new)
            res_new = r2_new
            for i in range(m):
                rc = -lam_new[i] * f_new[i] - 1.0 / t
                res_new += rc * rc
            if math.sqrt(res_new) <= (1.0 - _ALPHA * step) * res:
                return True, r2_new
        step *= _BETA
    return False, 0.0


@numba.njit(cache=True, error_model="numpy")
def _interior_point(x, phase1, nv, q, row_ptr, cols, vals, h, agent, centre, radius, max_iter):  # pragma: no cover
    """B&V's primal-dual interior-point method (11.7.3) from a strictly feasible x (updated in
    place). Phase I (``phase1``): x[-1] is s, the objective is s and the constraints f_i - s.
    Each iteration: the stopping tests, the Newton step (:func:`_newton_system`,
    :func:`_multiplier_step`), the line search (:func:`_line_search`).

    Returns (status, eta): SOLVED at the tolerances (phase I also once s < -_DEEP_ENOUGH),
    UNSURE when the iteration limit or a singular Newton system stops it first."""
    N = x.shape[0]
    m = h.shape[0] + agent.shape[0]
    f, f_new, lam, lam_new, dlam = np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    x_new, dx, rd, rd_new = np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    H = np.empty((N, N))
    grad = np.empty(5)  # a disc's gradient (scratch of _newton_system)
    if not _values(x, phase1, row_ptr, cols, vals, h, agent, centre, radius, f):
        return UNSURE, np.inf
    # Start on the central path of t = 1 / (1 + max |q|): multipliers of the size of the
    # objective's gradient (the slack weight, with slacks), not of 1.
    q_top = 0.0
    for c in range(N):
        q_top = max(q_top, abs(q[c]))
    for i in range(m):
        lam[i] = (1.0 + q_top) / -f[i]
    eta, f0, r2 = m * 1.0, 0.0, np.inf
    have_r2 = False  # the dual residual at (x, lam), kept from the line search that accepted them
    for _ in range(max_iter):
        eta = _surrogate_gap(f, lam)
        if not have_r2:
            r2 = _dual_residual(x, lam, phase1, nv, q, row_ptr, cols, vals, agent, centre, radius, rd)
        if phase1:
            if x[N - 1] < -_DEEP_ENOUGH:
                return SOLVED, eta
            f0 = x[N - 1]
        else:
            f0 = _objective(x, q, nv)
        if eta <= _TOL_GAP * (1.0 + abs(f0)) and r2 <= (_TOL_FEAS * (1.0 + q_top)) ** 2:
            return SOLVED, eta
        t = _MU * m / eta
        _newton_system(x, lam, f, t, phase1, nv, q, row_ptr, cols, vals, agent, centre, radius, H, dx, grad)
        if not _cholesky_solve(H, dx):
            return UNSURE, eta
        step_max = _multiplier_step(x, dx, lam, f, t, phase1, row_ptr, cols, vals, agent, centre, radius, dlam)
        accepted, r2_new = _line_search(x, lam, f, dx, dlam, step_max, t, r2, phase1, nv, q, row_ptr, cols, vals, h,
                                        agent, centre, radius, x_new, lam_new, f_new, rd_new)
        if not accepted:
            break
        r2, have_r2 = r2_new, True
        for c in range(N):  # element by element: a slice copy compiles numba's shape-error formatting
            x[c] = x_new[c]
        for i in range(m):
            f[i] = f_new[i]
            lam[i] = lam_new[i]
    else:
        eta = _surrogate_gap(f, lam)
        f0 = _objective(x, q, nv)
        r2 = _dual_residual(x, lam, phase1, nv, q, row_ptr, cols, vals, agent, centre, radius, rd)
    if not phase1 and eta <= _ALMOST_GAP * (1.0 + abs(f0)) and r2 <= (_ALMOST_FEAS * (1.0 + q_top)) ** 2:
        return SOLVED, eta
    return UNSURE, eta


@numba.njit(cache=True, error_model="numpy")
def solve_disc_qp(data, indices, indptr, b, q, n_lin, n_soc, k):  # pragma: no cover - jitted
    """Solve the repair's conic program (the CSC data, b and q of
    :func:`swarm_cov_env.orca.repair.program.conic_program`: linear rows first, then per agent
    ``n_soc`` three-row second-order cones) by phase I and phase II (module docstring).

    Returns (status, x): x (len(q),) is the solution when status is :data:`SOLVED`."""
    nx = q.shape[0]
    nv = 2 * k
    row_ptr, cols, vals, h, agent, centre, radius = _rows_from_conic(data, indices, indptr, b, n_lin, n_soc, k, nx)
    for j in range(radius.shape[0]):
        if not radius[j] > 0.0:  # a disc planned away (its margin ate it): no interior
            return INFEASIBLE, np.zeros(nx)
    # Phase flags and the iteration limit as run-time values, not literals: with literals
    # numba would compile the method once per call site (10 s more of a cold start).
    phase1 = nx >= 0
    max_iter = _MAX_ITER + 0 * nx
    # Phase I from the origin of every variable, s above the largest constraint value.
    y = np.zeros(nx + 1)
    m = h.shape[0] + radius.shape[0]
    f = np.empty(m)
    _values(y, phase1, row_ptr, cols, vals, h, agent, centre, radius, f)
    worst = 0.0
    for i in range(m):
        worst = max(worst, f[i])
    y[nx] = worst + 1.0
    q1 = np.zeros(nx + 1)
    q1[nx] = 1.0  # phase I minimises s
    status, eta = _interior_point(y, phase1, nv, q1, row_ptr, cols, vals, h, agent, centre, radius, max_iter)
    if status != SOLVED:
        return UNSURE, np.zeros(nx)
    s = y[nx]
    if s - eta > _INTERIOR:  # the dual bound: every point violates some constraint by more
        return INFEASIBLE, np.zeros(nx)
    if not s < -_INTERIOR:
        return UNSURE, np.zeros(nx)
    x = y[:nx].copy()
    status, eta = _interior_point(x, not phase1, nv, q, row_ptr, cols, vals, h, agent, centre, radius, max_iter)
    return status, x
