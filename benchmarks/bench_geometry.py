"""Speed of the geometry and wind kernels that the env calls every step.

    python benchmarks/bench_geometry.py [--repeats 5]

Times ``swarm_cell_moments`` (validated and the env's unchecked path) for the thesis setup
(area [(1,0),(6,0),(8,5),(5,8),(0,4)], two swarms of four), for 100 agents in one swarm and
for a Gaussian-mixture density, plus the per-step wind calls. Prints microseconds per call
(best of ``--repeats`` runs) and the machine.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import describe_machine, seconds_per_call  # noqa: E402  (benchmarks/_common.py, beside this script)

from swarm_cov_env.geometry import GaussianMixtureDensity, as_convex_polygon, swarm_cell_moments
from swarm_cov_env.geometry.voronoi import _swarm_cell_moments_unchecked
from swarm_cov_env import wind

THESIS_AREA = as_convex_polygon([(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)])
THESIS_POSITIONS = np.array(
    [(2, 1), (2, 1.5), (2.5, 1), (2.5, 1.5), (5, 6), (5, 6.5), (5.5, 6), (5.5, 6.5)], dtype=np.float64
)
THESIS_IDS = np.array([0, 0, 0, 0, 1, 1, 1, 1], dtype=np.int64)




def us_per_call(fn, *args, repeats: int = 5) -> float:
    """Best time of ``fn(*args)`` in microseconds."""
    return seconds_per_call(lambda: fn(*args), repeats) * 1e6


def random_points_in_area(rng, n):
    lo, hi = THESIS_AREA.min(axis=0), THESIS_AREA.max(axis=0)
    normals = np.stack([np.roll(THESIS_AREA, -1, 0)[:, 1] - THESIS_AREA[:, 1], THESIS_AREA[:, 0] - np.roll(THESIS_AREA, -1, 0)[:, 0]], 1)
    offsets = np.sum(normals * THESIS_AREA, axis=1)
    out = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        if np.all(normals @ p <= offsets):
            out.append(p)
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    r = args.repeats
    rng = np.random.default_rng(0)
    many = random_points_in_area(rng, 100)
    many_ids = np.zeros(100, dtype=np.int64)
    gauss = GaussianMixtureDensity([1.0], [(4.0, 4.0)], [np.eye(2) * 0.8**2])

    rows = [
        ("swarm_cell_moments, thesis 2x4 (validated)", us_per_call(swarm_cell_moments, THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, repeats=r)),
        ("_swarm_cell_moments_unchecked, thesis 2x4", us_per_call(_swarm_cell_moments_unchecked, THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, repeats=r)),
        ("_swarm_cell_moments_unchecked, 1x100", us_per_call(_swarm_cell_moments_unchecked, many, many_ids, THESIS_AREA, repeats=r)),
        ("swarm_cell_moments, 1x100 (validated)", us_per_call(swarm_cell_moments, many, many_ids, THESIS_AREA, repeats=r)),
        ("_swarm_cell_moments_unchecked, thesis 2x4, Gaussian, order 5", us_per_call(_swarm_cell_moments_unchecked, THESIS_POSITIONS, THESIS_IDS, THESIS_AREA, gauss, 5, repeats=r)),
    ]
    v = wind.thesis_wind_unchecked(THESIS_POSITIONS)
    S = wind.uncertainty_ellipses_unchecked(v, 0.025, 0.01, 0.0)
    beta = wind.draw_bias_directions(rng, 8)
    g = wind.nearest_other_unchecked(THESIS_POSITIONS)
    rows += [
        ("thesis_wind (validated), 8 agents", us_per_call(wind.thesis_wind, THESIS_POSITIONS, 0.0, repeats=r)),
        ("uncertainty_ellipses (validated), 8", us_per_call(wind.uncertainty_ellipses, v, repeats=r)),
        ("uncertainty_ellipses_unchecked, 8", us_per_call(wind.uncertainty_ellipses_unchecked, v, 0.025, 0.01, 0.0, repeats=r)),
        ("_sample_unchecked uniform, 8", us_per_call(wind._sample_unchecked, rng, S, "uniform", beta, 0.5, repeats=r)),
        ("sample_measurement_errors uniform (validated), 8", us_per_call(lambda: wind.sample_measurement_errors(rng, S, bias_directions=beta), repeats=r)),
        ("adversarial_unchecked + nearest_other_unchecked, 8", us_per_call(lambda: wind.adversarial_unchecked(S, wind.nearest_other_unchecked(THESIS_POSITIONS)), repeats=r)),
        ("ellipse_support (validated), 8", us_per_call(wind.ellipse_support, S, g, repeats=r)),
    ]
    print(describe_machine())
    width = max(len(name) for name, _ in rows)
    for name, us in rows:
        print(f"{name:<{width}}  {us:9.2f} us/call")


if __name__ == "__main__":
    main()
