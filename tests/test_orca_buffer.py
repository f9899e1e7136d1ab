"""safe_velocities(safety_buffer=b): pairs plan with R + b; inside the buffer they must recede.

Beyond the thesis. Checks: exact culling still equals all pairs bit for bit; Theorem 3.3 holds
for the grown radius (apart by more than b: velocities in their half-planes never bring the
pair within R + b inside tau); a pair inside the buffer but apart recedes under any pair of
velocities in its half-planes, so its straight paths never get closer (no mid-step chord);
b = 0 is exactly the thesis's shield.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_cov_env.orca import BRANCH_NAMES, orca_lines, safe_velocities

from test_orca import random_scene


def min_distance_over(c, v_rel, tau):
    """Smallest ||c - v_rel t|| over t in [0, tau] (relative motion of B seen from A)."""
    vv = v_rel @ v_rel
    t = 0.0 if vv == 0 else float(np.clip((c @ v_rel) / vv, 0.0, tau))
    return np.linalg.norm(c - v_rel * t)


def pick_in_half_plane(point, normal, rng):
    """A random velocity on the permitted side of the line (possibly on it)."""
    tangent = np.array([-normal[1], normal[0]])
    return point + normal * abs(rng.normal()) * rng.choice([0.0, 1.0]) + tangent * rng.normal()


def test_culling_equals_all_pairs_with_a_buffer():
    rng = np.random.default_rng(7)
    for _ in range(10):
        pos, radii, prefs, speeds = random_scene(rng, 90, box=12.0)
        kw = dict(time_horizon=0.5, time_step=0.05, safety_buffer=0.1)
        a = safe_velocities(pos, radii, prefs, speeds, candidate_search="all_pairs", **kw)
        b = safe_velocities(pos, radii, prefs, speeds, candidate_search="grid", **kw)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_zero_buffer_is_the_thesis_shield():
    rng = np.random.default_rng(8)
    pos, radii, prefs, speeds = random_scene(rng, 12)
    kw = dict(time_horizon=1.0, time_step=0.05)
    for x, y in zip(safe_velocities(pos, radii, prefs, speeds, **kw),
                    safe_velocities(pos, radii, prefs, speeds, safety_buffer=0.0, **kw)):
        np.testing.assert_array_equal(x, y)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(0.05, 3.0), st.floats(-np.pi, np.pi), st.floats(0.1, 0.5), st.floats(0.001, 0.3),
    st.sampled_from([0.01, 0.1, 1.0]), st.integers(0, 2**32 - 1),
)
def test_theorem_3_3_for_the_grown_radius(gap, angle, R, buffer, tau, seed):
    """Apart by more than b: any velocities in the two half-planes keep the pair beyond R + b."""
    rng = np.random.default_rng(seed)
    dist = R + buffer + gap
    c = dist * np.array([np.cos(angle), np.sin(angle)])
    pos = np.array([[0.0, 0.0], c])
    prefs = rng.normal(size=(2, 2))
    lines = orca_lines(pos, np.full(2, R / 2), prefs, np.full(2, 10.0), time_horizon=tau,
                       time_step=0.01, safety_buffer=buffer)
    v_a = pick_in_half_plane(lines[0].point[0], lines[0].normal[0], rng)
    v_b = pick_in_half_plane(lines[1].point[0], lines[1].normal[0], rng)
    assert min_distance_over(c, v_a - v_b, tau) > R + buffer - 1e-9 * (1 + dist)


@settings(max_examples=300, deadline=None)
@given(st.floats(1e-9, 1.0), st.floats(-np.pi, np.pi), st.floats(0.1, 0.5), st.floats(0.01, 0.3),
       st.integers(0, 2**32 - 1))
def test_inside_the_buffer_the_pair_recedes(share, angle, R, buffer, seed):
    """R < ||c|| <= R + b: the half-planes only admit receding relative velocities."""
    rng = np.random.default_rng(seed)
    dist = R * (1 + 1e-8) + share * buffer * 0.999
    c = dist * np.array([np.cos(angle), np.sin(angle)])
    pos = np.array([[0.0, 0.0], c])
    prefs = rng.normal(size=(2, 2))
    lines = orca_lines(pos, np.full(2, R / 2), prefs, np.full(2, 10.0), time_horizon=0.01,
                       time_step=0.01, safety_buffer=buffer)
    assert BRANCH_NAMES[lines[0].branch[0]] == "buffer"
    v_a = pick_in_half_plane(lines[0].point[0], lines[0].normal[0], rng)
    v_b = pick_in_half_plane(lines[1].point[0], lines[1].normal[0], rng)
    v_rel = v_a - v_b
    # receding at least at (R + b - ||c||) / dt (up to rounding), so never closer than now
    assert -(v_rel @ c) / dist >= (R * (1 + 1e-8) + buffer - dist) / 0.01 - 1e-7 * (1 + np.abs(v_rel).max())
    assert min_distance_over(c, v_rel, 1.0) >= dist - 1e-12


def test_bad_buffer():
    import pytest

    with pytest.raises(ValueError, match="safety_buffer"):
        safe_velocities(np.zeros((1, 2)), [0.1], np.zeros((1, 2)), [1.0], time_horizon=1, time_step=1,
                        safety_buffer=-1)
