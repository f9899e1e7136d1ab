"""OrcaSolver: safe_velocities prepared once for fixed agents.

Ground truth is ``safe_velocities`` itself (checked against brute force and RVO2 elsewhere):
the solver must return its arrays bit for bit, in every mode, from its packed constants and
its own buffers, and refuse bad input as it does.
"""

import numpy as np
import pytest

from swarm_cov_env.orca import OrcaSolver, safe_velocities

AREA = np.array([(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)], float)


def _scene(rng, n, spread=4.0):
    pos = rng.uniform(1.5, 1.5 + spread, (n, 2))
    th = rng.uniform(0, 2 * np.pi, n)
    prefs = np.column_stack((np.cos(th), np.sin(th))) * rng.uniform(0, 1.3, (n, 1))
    return pos, rng.uniform(0.05, 0.3, n), prefs, rng.uniform(0.5, 1.5, n)


def _psd(rng, n, size):
    A = rng.normal(scale=size, size=(n, 2, 2))
    return np.einsum("nij,nkj->nik", A, A)


# (constructor options, per-step options) of safe_velocities, built from a generator.
MODES = {
    "plain": lambda rng, n: ({}, {}),
    "area": lambda rng, n: (dict(area=AREA), {}),
    "area+wind": lambda rng, n: (dict(area=AREA), dict(uncertainty=_psd(rng, n, 0.05))),
    "actuators": lambda rng, n: (
        dict(area=AREA, max_thrusts=rng.uniform(0.2, 1.0, n), actuator_sides=12),
        dict(actuator_centers=rng.normal(scale=0.3, size=(n, 2)), uncertainty=_psd(rng, n, 0.03)),
    ),
    "limits": lambda rng, n: (dict(neighbor_dist=1.0, max_neighbors=3), {}),
    "limits+wind": lambda rng, n: (dict(neighbor_dist=2.0, max_neighbors=2), dict(uncertainty=_psd(rng, n, 0.05))),
    "grid": lambda rng, n: (dict(candidate_search="grid", area=AREA), {}),
    "buffer": lambda rng, n: (dict(safety_buffer=0.05, radius_margin=1e-7), {}),
    "others": lambda rng, n: ({}, dict(others_pref_velocities=rng.normal(size=(n, 2)))),
    "position errors": lambda rng, n: (
        dict(area=AREA, position_bounds=rng.uniform(0, 0.02, n), extra_velocity_errors=rng.uniform(0, 0.05, n)),
        dict(uncertainty=_psd(rng, n, 0.03)),
    ),
    "joint repair": lambda rng, n: (
        dict(area=AREA, joint_repair=True, max_thrusts=np.full(n, 0.8)),
        dict(actuator_centers=rng.normal(scale=0.2, size=(n, 2))),
    ),
}


@pytest.mark.parametrize("mode", sorted(MODES))
def test_solver_is_safe_velocities_bit_for_bit(mode):
    rng = np.random.default_rng(sorted(MODES).index(mode))
    for n, spread in ((8, 1.5), (30, 2.5), (90, 4.0)):
        for horizon in (0.05, 1.0):
            x, radii, prefs, vmax = _scene(rng, n, spread)
            fixed, state = MODES[mode](rng, n)
            kw = dict(time_horizon=horizon, time_step=0.05)
            solver = OrcaSolver(radii, vmax, **kw, **fixed)
            for _ in range(3):  # the buffers are reused: every step must still be right
                want = safe_velocities(x, radii, prefs, vmax, **kw, **fixed, **state)
                got = solver.solve(x, prefs, **state)
                for field, a, b in zip(want._fields, want, got):
                    assert a.dtype == b.dtype and a.shape == b.shape, field
                    np.testing.assert_array_equal(a, b, err_msg=field)
                x = x + 0.05 * want.velocities
                prefs = prefs[rng.permutation(n)]
                _, state = MODES[mode](rng, n)  # (the constants' draw is not used)


def test_joint_repair_steps_are_reported_then_cleared():
    """A head-on jam (A pinned by a wind its thrust cannot beat, B coming at it): A's LP is
    infeasible and the pair is repaired jointly; the next, free step clears the flags."""
    r, gap = 0.2, 0.002
    x = np.array([[0.0, 0.0], [2 * r + gap, 0.0]])
    radii, vmax = np.array([r, r]), np.ones(2)
    prefs = np.array([[0.8, 0.0], [-1.0, 0.0]])
    v_hat = np.array([[0.8, 0.0], [0.0, 0.0]])
    kw = dict(time_horizon=0.01, time_step=0.01, max_thrusts=np.array([0.5, 2.0]), joint_repair=True)
    solver = OrcaSolver(radii, vmax, **kw)
    got = solver.solve(x, prefs, actuator_centers=v_hat)
    want = safe_velocities(x, radii, prefs, vmax, actuator_centers=v_hat, **kw)
    assert want.repaired.all() and not want.fallback.any()
    for field, a, b in zip(want._fields, want, got):
        np.testing.assert_array_equal(a, b, err_msg=field)
    apart = np.array([[-0.3, 0.0], [0.3, 0.0]])  # both back off: every LP feasible
    free = solver.solve(x, apart + v_hat, actuator_centers=v_hat)
    want = safe_velocities(x, radii, apart + v_hat, vmax, actuator_centers=v_hat, **kw)
    assert not want.repaired.any()
    for field, a, b in zip(want._fields, want, free):
        np.testing.assert_array_equal(a, b, err_msg=field)


def test_result_is_the_solvers_read_only_buffer():
    rng = np.random.default_rng(7)
    x, radii, prefs, vmax = _scene(rng, 6)
    solver = OrcaSolver(radii, vmax, time_horizon=1.0, time_step=0.1)
    first = solver.solve(x, prefs)
    kept = first.velocities.copy()
    with pytest.raises(ValueError, match="read-only"):
        first.velocities[0, 0] = 1.0
    second = solver.solve(x, -prefs)
    assert second.velocities is first.velocities  # overwritten in place, as documented
    assert not np.array_equal(kept, second.velocities)


def test_dropped_pairs_grow_past_the_buffer():
    """More dropped pairs than the buffer holds: the solver grows it and reports them all."""
    rng = np.random.default_rng(300)
    n = 120
    x = rng.uniform(0, 10, (n, 2))
    radii, vmax, prefs = np.full(n, 0.1), np.ones(n), rng.normal(size=(n, 2))
    kw = dict(time_horizon=100.0, time_step=0.1, neighbor_dist=0.5, max_neighbors=2)
    want = safe_velocities(x, radii, prefs, vmax, **kw)
    assert len(want.dropped_pairs) > 64 * n
    got = OrcaSolver(radii, vmax, **kw).solve(x, prefs)
    np.testing.assert_array_equal(got.dropped_pairs, want.dropped_pairs)
    np.testing.assert_array_equal(got.velocities, want.velocities)


def test_no_agents():
    solver = OrcaSolver(np.zeros(0), np.zeros(0), time_horizon=1.0, time_step=0.1)
    res = solver.solve(np.zeros((0, 2)), np.zeros((0, 2)))
    assert res.velocities.shape == (0, 2) and res.dropped_pairs.shape == (0, 2)


GOOD = dict(radii=np.array([0.2, 0.2]), max_speeds=np.array([1.0, 1.0]))
STEP = dict(positions=np.array([[0.0, 0.0], [1.0, 0.0]]), pref_velocities=np.array([[0.5, 0.0], [-0.5, 0.0]]))


@pytest.mark.parametrize(
    "build, step, match",
    [
        (dict(radii=np.array([0.2, -0.1])), {}, "radii must be >= 0"),
        (dict(max_speeds=np.array([1.0, 0.0])), {}, "max_speeds must be > 0"),
        (dict(max_speeds=np.ones(3)), {}, r"max_speeds must have shape \(2,\)"),
        (dict(time_horizon=0.0), {}, "time_horizon must be finite and > 0"),
        (dict(area=np.array([[0, 0], [2, 0], [1, 0.3], [2, 2], [0, 2.0]])), {}, "convex"),
        (dict(max_thrusts=np.array([1.0, -1.0])), {}, "max_thrusts must be >= 0"),
        (dict(max_neighbors=2.5), {}, "max_neighbors must be an integer"),
        (dict(position_bounds=np.array([0.1, -0.1])), {}, "position_bounds must be finite and >= 0"),
        ({}, dict(positions=np.array([[0.0, np.nan], [1.0, 0.0]])),
         r"positions must be finite \(got NaN or inf in row 0\)"),
        ({}, dict(pref_velocities=np.array([[0.0, 0.0], [np.inf, 0.0]])), "pref_velocities must be finite .* row 1"),
        ({}, dict(positions=np.zeros((3, 2))), r"positions must have shape \(2, 2\)"),
        ({}, dict(pref_velocities=np.zeros((2, 3))), r"pref_velocities must have shape \(2, 2\)"),
        ({}, dict(uncertainty=np.array([[[1, 2], [2, 1]]] * 2, float)), "positive semi-definite"),
        ({}, dict(actuator_centers=np.zeros((2, 2))), "actuator_centers needs max_thrusts"),
        (dict(max_thrusts=np.ones(2)), {}, "needs actuator_centers"),
        (dict(max_thrusts=np.ones(2)), dict(actuator_centers=np.array([[0, 0], [np.nan, 0]])),
         "actuator_centers must be finite"),
        (dict(joint_repair=True), dict(others_pref_velocities=np.zeros((2, 2))), "joint_repair needs"),
    ],
)
def test_bad_input_is_refused_with_the_argument_named(build, step, match):
    args = {**GOOD, **{k: v for k, v in build.items() if k in GOOD}}
    kw = dict(time_horizon=1.0, time_step=0.1)
    kw.update({k: v for k, v in build.items() if k not in GOOD})
    s = {**STEP, **step}
    with pytest.raises(ValueError, match=match):
        solver = OrcaSolver(args["radii"], args["max_speeds"], **kw)
        solver.solve(s.pop("positions"), s.pop("pref_velocities"), **s)


def test_a_refused_step_leaves_the_last_answer_untouched():
    """Bad input raises before anything is written: the previous result still holds."""
    solver = OrcaSolver(GOOD["radii"], GOOD["max_speeds"], time_horizon=1.0, time_step=0.1, joint_repair=True)
    first = solver.solve(STEP["positions"], STEP["pref_velocities"])
    kept = [a.copy() for a in first]
    bad = STEP["positions"].copy()
    bad[1, 1] = np.inf
    for call in (
        lambda: solver.solve(bad, -STEP["pref_velocities"]),
        lambda: solver.solve(STEP["positions"], -STEP["pref_velocities"], others_pref_velocities=np.zeros((2, 2))),
        lambda: solver.solve(STEP["positions"], np.zeros((3, 2))),
    ):
        with pytest.raises(ValueError):
            call()
        for a, b in zip(kept, first):
            np.testing.assert_array_equal(a, b)


def test_validate_false_skips_the_step_checks_but_not_shapes():
    solver = OrcaSolver(GOOD["radii"], GOOD["max_speeds"], time_horizon=1.0, time_step=0.1, validate=False)
    bad = STEP["positions"].copy()
    bad[0, 0] = np.nan
    solver.solve(bad, STEP["pref_velocities"])  # not checked: the caller vouches for it
    with pytest.raises(ValueError, match="shape"):
        solver.solve(np.zeros((2, 3)), STEP["pref_velocities"])


def test_read_only_and_list_inputs_are_accepted():
    solver = OrcaSolver(GOOD["radii"], GOOD["max_speeds"], time_horizon=1.0, time_step=0.1)
    want = safe_velocities(STEP["positions"], GOOD["radii"], STEP["pref_velocities"], GOOD["max_speeds"],
                           time_horizon=1.0, time_step=0.1).velocities
    ro = STEP["positions"].copy()
    ro.flags.writeable = False
    np.testing.assert_array_equal(solver.solve(ro, STEP["pref_velocities"]).velocities, want)
    np.testing.assert_array_equal(solver.solve(ro.tolist(), STEP["pref_velocities"].tolist()).velocities, want)
