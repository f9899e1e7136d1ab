"""The compiled interior-point solver of the joint repair (swarm_cov_env.orca.disc_qp): closed-form
optima, certified infeasibility, agreement with Clarabel (an independent conic solver) on every
tier program of random jams, each checked against the program's own constraints, and the seam
through which the repair's compiled tier loop hands a program to Clarabel."""

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_cov_env.orca import disc_qp, repair
from swarm_cov_env.orca.repair import SOLVERS, repair_jointly
from swarm_cov_env.orca.repair.program import PLAN_MARGIN, SLACK_WEIGHT, conic_program, objective_matrix, solve_compiled
from swarm_cov_env.orca.repair.rows import pair_rows

from test_joint_repair import DT, first_pass, head_on_pinned, jam

E1, E2 = np.zeros(0), np.zeros((0, 2))


def rows(*triples):
    """A cluster's rows ``(v_a - v_b) . n >= rhs`` from (a, b, normal, rhs) (b = -1: fixed), none soft."""
    if not triples:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), E2.copy(), E1.copy(), np.zeros(0, bool)
    a, b, n, r = zip(*triples)
    return np.array(a, np.int64), np.array(b, np.int64), np.array(n, float), np.array(r, float), np.zeros(len(a), bool)


def conic(prob, prefs, vmax, relax=False, v_hat=None, umax=None, scale=1.0):
    return conic_program(*prob, relax, vmax, E2 if v_hat is None else v_hat, E1 if umax is None else umax, E2, E2,
                         prefs, 1.0 / scale, PLAN_MARGIN, SLACK_WEIGHT)


def solve(prob, prefs, vmax, v_hat=None, umax=None):
    """The program's optimum by the compiled solver (v (k, 2)), or None."""
    status, v = solve_compiled(conic(prob, prefs, vmax, v_hat=v_hat, umax=umax), len(prefs), 1.0, -1)
    return v if status == disc_qp.SOLVED else None


def test_preference_outside_the_speed_disc_is_projected_onto_it():
    prefs, vmax = np.array([[3.0, 4.0]]), np.array([1.0])
    v = solve(rows(), prefs, vmax)
    # The disc is planned 1e-7 inside: the optimum is the radial projection onto radius 1 - 1e-7.
    np.testing.assert_allclose(v[0], (1.0 - PLAN_MARGIN) * np.array([0.6, 0.8]), rtol=0, atol=1e-10)


def test_half_plane_and_actuator_disc_optimum():
    """One agent, a fixed neighbour's row v_x >= 0.5 and an actuator disc around (0.2, 0) of
    radius 0.6, preference (0, 0.9): the optimum is (0.5 + delta, y) with y on the tighter of the
    two discs at that x."""
    prefs, vmax = np.array([[0.0, 0.9]]), np.array([1.0])
    v_hat, umax = np.array([[0.2, 0.0]]), np.array([0.6])
    prob = rows((0, -1, (1.0, 0.0), 0.5))
    v = solve(prob, prefs, vmax, v_hat, umax)[0]
    d = PLAN_MARGIN
    x = 0.5 + d
    y = min(np.sqrt((1 - d) ** 2 - x**2), np.sqrt((0.6 - d) ** 2 - (x - 0.2) ** 2))
    np.testing.assert_allclose(v, [x, y], rtol=0, atol=1e-9)


def test_infeasible_program_is_certified():
    """v_x >= 2 inside the unit speed disc: phase I's dual bound is above zero."""
    prefs, vmax = np.array([[0.0, 0.0]]), np.array([1.0])
    data, ind, ptr, b, q, n_lin, n_soc = conic(rows((0, -1, (1.0, 0.0), 2.0)), prefs, vmax)
    status, _ = disc_qp.solve_disc_qp(data, ind, ptr, b, q, n_lin, n_soc, 1)
    assert status == disc_qp.INFEASIBLE
    assert solve(rows((0, -1, (1.0, 0.0), 2.0)), prefs, vmax) is None


def test_pair_row_is_shared_as_the_joint_optimum():
    """Two agents head on, one (J) row (v_0 - v_1) . (-1, 0) >= 1 and preferences +-1: the optimum
    splits the row evenly, v_0 = (-0.5 - d/2, 0), v_1 = (0.5 + d/2, 0) (d the planning margin)."""
    prefs, vmax = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.ones(2)
    # The row is v1_x - v0_x >= 1 (+ d as planned) against preferences closing at 2.
    prob = rows((0, 1, (-1.0, 0.0), 1.0))
    v = solve(prob, prefs, vmax)
    d = PLAN_MARGIN
    np.testing.assert_allclose(v, [[-(1 + d) / 2, 0.0], [(1 + d) / 2, 0.0]], rtol=0, atol=1e-9)


def tier_programs(seed):
    """Every tier program repair_jointly solves on one random jam: with ``solver="clarabel"`` the
    tier loop hands each one over (collected where it reaches Clarabel)."""
    n = 2 + seed % 7
    tau = (1.0, 3.0, 10.0)[seed % 3] * DT
    x, radii, prefs, vmax, v_hat, umax, S, area, buffer = jam(seed, n, (0.0, 2.0)[seed % 2])
    kw = dict(time_horizon=tau, time_step=DT, uncertainty=S, area=area, safety_buffer=buffer)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, **kw)
    seen = []
    original = repair.solve_with_clarabel

    def record(*program):
        seen.append(program)
        return original(*program)

    repair.solve_with_clarabel = record
    try:
        result = repair_jointly(x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated,
                                actuator_centers=v_hat, max_thrusts=umax, fixed=first.saturated,
                                soft=("hard_first", "penalty")[seed % 4 // 2], solver="clarabel", **kw)
    finally:
        repair.solve_with_clarabel = original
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
    for data, ind, ptr, b, q, n_lin, n_soc, k, scale in programs:
        relax = len(q) > 2 * k  # slacks on the soft rows
        status, z = disc_qp.solve_disc_qp(data, ind, ptr, b, q, n_lin, n_soc, k)
        cfg = clarabel.DefaultSettings()
        cfg.verbose = False
        cfg.tol_feas = cfg.tol_gap_abs = cfg.tol_gap_rel = 1e-10
        cones = [clarabel.NonnegativeConeT(n_lin)] + [clarabel.SecondOrderConeT(3)] * (n_soc * k)
        ref = clarabel.DefaultSolver(objective_matrix(2 * k, len(q)), q,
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
        allowance = 1e-9 * (1.0 + abs(f_ref)) + (SLACK_WEIGHT if relax else 10.0) * viol_ref * len(b)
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


def test_auto_hands_large_programs_to_clarabel(monkeypatch):
    x, radii, prefs, vmax, v_hat, umax = head_on_pinned()
    kw = dict(time_horizon=DT, time_step=DT, actuator_centers=v_hat, max_thrusts=umax)
    first = first_pass(x, radii, prefs, vmax, v_hat=v_hat, umax=umax, time_horizon=DT, time_step=DT)
    args = (x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated)
    ref = repair_jointly(*args, fixed=first.saturated, solver="clarabel", **kw)
    assert ref.repaired.any()
    compiled = repair_jointly(*args, fixed=first.saturated, solver="compiled", **kw)
    assert not np.array_equal(compiled.velocities, ref.velocities)  # two solvers, two roundings
    # Above the size gate the tier loop hands the program over, and it goes to Clarabel.
    monkeypatch.setattr(repair, "COMPILED_MAX_VARIABLES", 0)
    np.testing.assert_array_equal(repair_jointly(*args, fixed=first.saturated, **kw).velocities, ref.velocities)


def test_auto_hands_a_program_the_compiled_solver_is_unsure_of_to_clarabel():
    """A's row against a fixed neighbour leaves a cap of its speed disc 1.2e-10 v_max high once
    both are planned PLAN_MARGIN inside: thinner than the compiled solver's interior (phase I's
    optimum is about -6e-11, above -1e-10), so it can certify neither way. "auto" hands the
    program to Clarabel, which repairs A; "compiled" does not, and A stays a fallback."""
    x, radii = np.array([[0.0, 0.0], [0.402, 0.0]]), np.full(2, 0.2)
    prefs, vmax = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.ones(2)
    normal, rhs, binding, _ = pair_rows(x, radii, prefs, vmax, None, DT, DT, 1e-8, 0.0, None)
    assert binding[0, 1]
    n = normal[0, 1]
    velocities = np.array([[0.0, 0.0], ((1.0 - 2 * PLAN_MARGIN - 1.2e-10) - rhs[0, 1]) * n])  # n . v_A >= that
    args = (x, radii, prefs, vmax, velocities, np.array([True, False]))
    kw = dict(time_horizon=DT, time_step=DT, fixed=np.array([False, True]))
    data, ind, ptr, b, q, n_lin, n_soc = conic(rows((0, -1, n, rhs[0, 1] + n @ velocities[1])), prefs[:1], vmax[:1])
    assert disc_qp.solve_disc_qp(data, ind, ptr, b, q, n_lin, n_soc, 1)[0] == disc_qp.UNSURE
    auto = repair_jointly(*args, **kw)
    assert auto.repaired[0] and not auto.fallback.any()
    assert n @ auto.velocities[0] >= 1.0 - 2 * PLAN_MARGIN and np.linalg.norm(auto.velocities[0]) <= 1.0
    np.testing.assert_array_equal(auto.velocities, repair_jointly(*args, solver="clarabel", **kw).velocities)
    compiled = repair_jointly(*args, solver="compiled", **kw)
    assert not compiled.repaired.any() and compiled.fallback[0]  # unsure is no result without Clarabel
    np.testing.assert_array_equal(compiled.velocities, velocities)


def wedged_pairs():
    """Two agents between the walls of a strip just wider than them, as in test_joint_repair's
    wedge tests, with and without a buffer: one decided at each tier, and fallbacks after the
    last (gap, tau / dt, buffer). Yields repair_jointly's arguments and options."""
    r = 0.2
    for gap, tau_factor, buffer in ((1e-3, 5.0, 0.0), (1e-3, 5.0, 0.02), (1e-3, 20.0, 0.02), (1e-4, 1.0, 0.0),
                                    (1e-4, 3.0, 0.02)):
        x = np.array([[0.0, 0.0], [2 * r + gap, 0.0]])
        area = np.array([[0.0, 0.0], [2 * r + gap, 0.0], [2 * r + gap, 3.0], [0.0, 3.0]])
        S = np.tile(np.eye(2) * 0.01**2, (2, 1, 1))
        prefs, radii, vmax = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.full(2, r), np.ones(2)
        kw = dict(time_horizon=tau_factor * DT, time_step=DT, uncertainty=S, area=area, safety_buffer=buffer)
        first = first_pass(x, radii, prefs, vmax, **kw)
        args = (x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated)
        yield args, dict(fixed=first.saturated, **kw)


def test_a_handed_program_resumes_the_tier_loop_as_if_it_had_solved_it(monkeypatch):
    """The seam: the tier loop hands repair_jointly the programs above its gate (and any the
    compiled solver is unsure of), and resumes at that tier with the result. With the handed
    programs solved by the compiled solver as well, every gate must give the all-compiled
    result bit for bit: the handed program is the one the loop would have solved, and the loop
    goes on from its result (repaired, relaxed, shortened, or the next tier) as it would have."""
    cases = list(wedged_pairs())
    for seed in range(24):
        _, (x, radii, prefs, vmax, v_hat, umax, first, kw, seed), _ = tier_programs(seed)
        cases.append(((x, radii, prefs, vmax, first.velocities, first.fallback | first.saturated),
                      dict(actuator_centers=v_hat, max_thrusts=umax, fixed=first.saturated,
                           soft=("hard_first", "penalty")[seed % 4 // 2], **kw)))
    handed_tiers = []
    original = repair.handed_program

    def handed(k, tier, *rest):
        handed_tiers.append(tier)
        return original(k, tier, *rest)

    def compiled_instead(data, indices, indptr, b, q, n_lin, n_soc, k, scale):
        status, v = solve_compiled((data, indices, indptr, b, q, n_lin, n_soc), k, scale, -1)
        return v if status == disc_qp.SOLVED else None

    monkeypatch.setattr(repair, "handed_program", handed)
    monkeypatch.setattr(repair, "solve_with_clarabel", compiled_instead)
    for gate in (0, 4, 8, 12, 16):
        monkeypatch.setattr(repair, "COMPILED_MAX_VARIABLES", gate)
        for c, (args, call) in enumerate(cases):
            ref = repair_jointly(*args, solver="compiled", **call)
            got = repair_jointly(*args, solver="auto", **call)
            for name, a, b in zip(ref._fields, ref, got):
                if name != "solve_seconds":
                    np.testing.assert_array_equal(a, b, err_msg=f"{name}, gate {gate}, case {c}")
    assert set(handed_tiers) == {0, 1, 2, 3}  # handed at every place of the tier schedule


def test_unknown_solver_is_rejected_with_the_choices():
    x, radii, prefs, vmax, v_hat, umax, S, area, buffer = jam(3, 4, 0.0)
    with pytest.raises(ValueError, match="solver must be one of"):
        repair_jointly(x, radii, prefs, vmax, prefs, np.ones(4, bool), time_horizon=DT, time_step=DT, solver="cvx")
    assert SOLVERS == ("auto", "compiled", "clarabel")
