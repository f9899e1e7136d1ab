"""The compiled interior-point solver of the joint repair (swarm_cov_env.orca.disc_qp): closed-form
optima, certified infeasibility, and agreement with Clarabel (an independent conic solver) on
every tier program of random jams, each checked against the program's own constraints."""

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_cov_env.orca import disc_qp, repair
from swarm_cov_env.orca.repair import SOLVERS, _Problem, _conic_problem, _solve, repair_jointly

from test_joint_repair import DT, first_pass, head_on_pinned, jam

E1, E2 = np.zeros(0), np.zeros((0, 2))


def rows(*triples):
    """A _Problem of rows ``(v_a - v_b) . n >= rhs`` from (a, b, normal, rhs) (b = -1: fixed)."""
    if not triples:
        return _Problem(np.zeros(0, np.int64), np.zeros(0, np.int64), E2.copy(), E1.copy(), np.zeros(0, bool))
    a, b, n, r = zip(*triples)
    return _Problem(np.array(a, np.int64), np.array(b, np.int64), np.array(n, float), np.array(r, float),
                    np.zeros(len(a), bool))


def conic(prob, prefs, vmax, relax=False, v_hat=None, umax=None, scale=1.0):
    return _conic_problem(prob.pair_a, prob.pair_b, prob.normal, prob.rhs, prob.soft, relax, vmax,
                          E2 if v_hat is None else v_hat, E1 if umax is None else umax, E2, E2, prefs,
                          1.0 / scale, repair._PLAN_MARGIN, repair._SLACK_WEIGHT)


def test_preference_outside_the_speed_disc_is_projected_onto_it():
    prefs, vmax = np.array([[3.0, 4.0]]), np.array([1.0])
    v = _solve(rows(), prefs, vmax, None, None, None, None, False, 1.0, "compiled")
    # The disc is planned 1e-7 inside: the optimum is the radial projection onto radius 1 - 1e-7.
    np.testing.assert_allclose(v[0], (1.0 - repair._PLAN_MARGIN) * np.array([0.6, 0.8]), rtol=0, atol=1e-10)


def test_half_plane_and_actuator_disc_optimum():
    """One agent, a fixed neighbour's row v_x >= 0.5 and an actuator disc around (0.2, 0) of
    radius 0.6, preference (0, 0.9): the optimum is (0.5 + delta, y) with y on the tighter of the
    two discs at that x."""
    prefs, vmax = np.array([[0.0, 0.9]]), np.array([1.0])
    v_hat, umax = np.array([[0.2, 0.0]]), np.array([0.6])
    prob = rows((0, -1, (1.0, 0.0), 0.5))
    v = _solve(prob, prefs, vmax, v_hat, umax, None, None, False, 1.0, "compiled")[0]
    d = repair._PLAN_MARGIN
    x = 0.5 + d
    y = min(np.sqrt((1 - d) ** 2 - x**2), np.sqrt((0.6 - d) ** 2 - (x - 0.2) ** 2))
    np.testing.assert_allclose(v, [x, y], rtol=0, atol=1e-9)


def test_infeasible_program_is_certified():
    """v_x >= 2 inside the unit speed disc: phase I's dual bound is above zero."""
    prefs, vmax = np.array([[0.0, 0.0]]), np.array([1.0])
    data, ind, ptr, b, q, n_lin, n_soc = conic(rows((0, -1, (1.0, 0.0), 2.0)), prefs, vmax)
    status, _ = disc_qp.solve_disc_qp(data, ind, ptr, b, q, n_lin, n_soc, 1)
    assert status == disc_qp.INFEASIBLE
    assert _solve(rows((0, -1, (1.0, 0.0), 2.0)), prefs, vmax, None, None, None, None, False, 1.0, "compiled") is None


def test_pair_row_is_shared_as_the_joint_optimum():
    """Two agents head on, one (J) row (v_0 - v_1) . (-1, 0) >= 1 and preferences +-1: the optimum
    splits the row evenly, v_0 = (-0.5 - d/2, 0), v_1 = (0.5 + d/2, 0) (d the planning margin)."""
    prefs, vmax = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.ones(2)
    # The row is v1_x - v0_x >= 1 (+ d as planned) against preferences closing at 2.
    prob = rows((0, 1, (-1.0, 0.0), 1.0))
    v = _solve(prob, prefs, vmax, None, None, None, None, False, 1.0, "compiled")
    d = repair._PLAN_MARGIN
    np.testing.assert_allclose(v, [[-(1 + d) / 2, 0.0], [(1 + d) / 2, 0.0]], rtol=0, atol=1e-9)


def tier_programs(seed):
    """Every tier program repair_jointly solves on one random jam (collected from the Clarabel run)."""
    n = 2 + seed % 7
    tau = (1.0, 3.0, 10.0)[seed % 3] * DT
    x, radii, prefs, vmax, v_hat, umax, S, area, buffer = jam(seed, n, (0.0, 2.0)[seed % 2])
    kw = dict(time_horizon=tau, time_step=DT, uncertainty=S, area=area, safety_buffer=buffer)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
    seen = []
    original = repair._solve

    def record(*args):
        seen.append(args[:9])
        return original(*args)

    repair._solve = record
    try:
        result = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated,
                                actuator_centers=v_hat, max_thrusts=umax, fixed=first.saturated,
                                soft=("hard_first", "penalty")[seed % 4 // 2], solver="clarabel", **kw)
    finally:
        repair._solve = original
    return seen, (x, radii, prefs, vmax, v_hat, umax, first, kw, seed), result


def program_residuals(data, ind, ptr, b, q, n_lin, n_soc, k, z):
    """Objective and largest violation of the conic program (A z + s = b, s in the cones) at z."""
    A = sp.csc_matrix((data, ind, ptr), shape=(len(b), len(q))).toarray()
    s = b - A @ z
    worst = max(0.0, -s[:n_lin].min()) if n_lin else 0.0
    for j in range(n_soc * k):
        c = s[n_lin + 3 * j : n_lin + 3 * j + 3]
        worst = max(worst, float(np.hypot(c[1], c[2]) - c[0]))
    return float((z[: 2 * k] ** 2).sum() + q @ z), worst


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_compiled_solver_agrees_with_clarabel_on_every_tier_program_of_random_jams(seed):
    programs, _, _ = tier_programs(seed)
    for prob, prefs, vmax, ac, al, am, off, relax, scale in programs:
        k = len(prefs)
        data, ind, ptr, b, q, n_lin, n_soc = _conic_problem(
            prob.pair_a, prob.pair_b, prob.normal, prob.rhs, prob.soft, relax, vmax, E2 if ac is None else ac,
            E1 if al is None else al, E2 if am is None else am, E2 if off is None else off, prefs, 1.0 / scale,
            repair._PLAN_MARGIN, repair._SLACK_WEIGHT)
        status, z = disc_qp.solve_disc_qp(data, ind, ptr, b, q, n_lin, n_soc, k)
        cfg = clarabel.DefaultSettings()
        cfg.verbose = False
        cfg.tol_feas = cfg.tol_gap_abs = cfg.tol_gap_rel = 1e-10
        cones = [clarabel.NonnegativeConeT(n_lin)] + [clarabel.SecondOrderConeT(3)] * (n_soc * k)
        ref = clarabel.DefaultSolver(repair._objective_matrix(2 * k, len(q)), q,
                                     sp.csc_matrix((data, ind, ptr), shape=(len(b), len(q))), b, cones, cfg).solve()
        ref_solved = str(ref.status) in ("Solved", "AlmostSolved")
        assert status != disc_qp.UNSURE  # never seen on these jams; auto would ask Clarabel
        assert (status == disc_qp.SOLVED) == ref_solved, (status, str(ref.status))
        if status != disc_qp.SOLVED:
            continue
        f_ours, viol_ours = program_residuals(data, ind, ptr, b, q, n_lin, n_soc, k, z)
        f_ref, viol_ref = program_residuals(data, ind, ptr, b, q, n_lin, n_soc, k, np.asarray(ref.x))
        assert viol_ours == 0.0  # every iterate is strictly inside
        # Optimal to the tolerances: no worse than Clarabel's point, less what Clarabel's own
        # infeasibility bought it (its multipliers reach the slack weight with relaxed rows).
        allowance = 1e-9 * (1.0 + abs(f_ref)) + (repair._SLACK_WEIGHT if relax else 10.0) * viol_ref * len(b)
        assert f_ours <= f_ref + allowance, (f_ours, f_ref, viol_ref)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_every_solver_repairs_the_same_agents(seed):
    _, (x, radii, prefs, vmax, v_hat, umax, first, kw, seed), ref = tier_programs(seed)
    for solver in ("auto", "compiled"):
        rep = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated,
                             actuator_centers=v_hat, max_thrusts=umax, fixed=first.saturated,
                             soft=("hard_first", "penalty")[seed % 4 // 2], solver=solver, **kw)
        np.testing.assert_array_equal(rep.repaired, ref.repaired)
        np.testing.assert_array_equal(rep.fallback, ref.fallback)
        np.testing.assert_array_equal(rep.soft_relaxed, ref.soft_relaxed)
        np.testing.assert_array_equal(rep.horizon_shortened, ref.horizon_shortened)
        # The optimum is unique (strictly convex objective): both solvers are within their
        # tolerances of it. Clarabel's points sit up to ~1e-4 v_max away with penalised slacks.
        np.testing.assert_allclose(rep.velocities, ref.velocities, rtol=0, atol=1e-3 * vmax.max())


def test_auto_hands_unsure_and_large_programs_to_clarabel(monkeypatch):
    x, radii, prefs, vmax, v_hat, umax = head_on_pinned()
    kw = dict(time_horizon=DT, time_step=DT, actuator_centers=v_hat, max_thrusts=umax)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, time_horizon=DT, time_step=DT)
    args = (x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated)
    ref = repair_jointly(*args, fixed=first.saturated, solver="clarabel", **kw)
    assert ref.repaired.any()
    compiled = repair_jointly(*args, fixed=first.saturated, solver="compiled", **kw)
    assert not np.array_equal(compiled.velocities, ref.velocities)  # two solvers, two roundings
    # Above the size gate the compiled cluster call defers, and the program goes to Clarabel.
    monkeypatch.setattr(repair, "COMPILED_MAX_VARIABLES", 0)
    np.testing.assert_array_equal(repair_jointly(*args, fixed=first.saturated, **kw).velocities, ref.velocities)
    monkeypatch.setattr(repair, "COMPILED_MAX_VARIABLES", 10**6)
    # A deferred cluster whose compiled solve is unsure: "auto" asks Clarabel, "compiled" does not.
    outcomes = []

    def defer(*a):
        outcomes.append(repair._DEFERRED)
        return repair._DEFERRED, False, False

    monkeypatch.setattr(repair, "_repair_cluster", defer)
    monkeypatch.setattr(repair, "solve_disc_qp", lambda *a: (disc_qp.UNSURE, None))
    np.testing.assert_array_equal(repair_jointly(*args, fixed=first.saturated, **kw).velocities, ref.velocities)
    unsure = repair_jointly(*args, fixed=first.saturated, solver="compiled", **kw)
    assert not unsure.repaired.any()  # "compiled" never asks Clarabel: unsure is not repaired
    assert len(outcomes) == 2


def test_compiled_cluster_call_equals_the_python_loop(monkeypatch):
    """repair_jointly's one compiled call per cluster against its Python loop (the path of a
    deferred cluster) with the same compiled solver: bit for bit, on random jams."""
    for seed in range(60):
        _, (x, radii, prefs, vmax, v_hat, umax, first, kw, seed), _ = tier_programs(seed)
        call = dict(actuator_centers=v_hat, max_thrusts=umax, fixed=first.saturated,
                    soft=("hard_first", "penalty")[seed % 4 // 2], solver="compiled", **kw)
        args = (x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated)
        fast = repair_jointly(*args, **call)
        with monkeypatch.context() as patch:
            patch.setattr(repair, "_repair_cluster", lambda *a: (repair._DEFERRED, False, False))
            slow = repair_jointly(*args, **call)
        for name, a, b in zip(fast._fields, fast, slow):
            if name != "solve_seconds":
                np.testing.assert_array_equal(a, b, err_msg=name)


def test_unknown_solver_is_rejected_with_the_choices():
    x, radii, prefs, vmax, v_hat, umax, S, area, buffer = jam(3, 4, 0.0)
    with pytest.raises(ValueError, match="solver must be one of"):
        repair_jointly(x, radii, prefs, vmax, prefs, np.ones(4, bool), time_horizon=DT, time_step=DT, solver="cvx")
    assert SOLVERS == ("auto", "compiled", "clarabel")
