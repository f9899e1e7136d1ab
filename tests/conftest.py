"""Shared fixtures: scenarios and a custom three-swarm world with unequal swarm sizes."""

import os

import matplotlib
import pytest
from hypothesis import HealthCheck, settings

matplotlib.use("Agg")  # headless: render_test's "human" mode draws to an Agg canvas
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from swarm_cov_env.config import EnvConfig, SwarmConfig, WindConfig  # noqa: E402

# Hypothesis profiles of tests/test_fuzz.py (the other property tests set their own budgets).
# "fuzz-ci" is the default: derandomized (the same examples every run) and bounded so that the
# fuzz file stays under about a minute on 2 cores. SWARM_COV_FUZZ=long selects "fuzz-long":
# random examples, 10 times as many (docs/reliability.md).
_FUZZ_HEALTH = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
settings.register_profile(
    "fuzz-ci", max_examples=150, deadline=None, derandomize=True, database=None, suppress_health_check=_FUZZ_HEALTH
)
settings.register_profile(
    "fuzz-long", max_examples=1500, deadline=None, print_blob=True, suppress_health_check=_FUZZ_HEALTH
)

# Every other property test: derandomized too, so that a CI run draws the examples every earlier
# run drew (a fresh clone has no example database, and a random draw made CI flaky: a subnormal
# wind ellipse, a 5e-7-wide strip). SWARM_COV_FUZZ=long explores random examples everywhere.
settings.register_profile("ci", deadline=None, derandomize=True, database=None)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile("explore" if os.environ.get("SWARM_COV_FUZZ") == "long" else "ci")

HEXAGON = ((0.0, 0.0), (6.0, 0.0), (9.0, 4.0), (6.0, 8.0), (0.0, 8.0), (-2.0, 4.0))


def three_swarm_config(**changes) -> EnvConfig:
    """Three swarms of 2, 3 and 5 agents with different radii and limits, uniform wind."""
    config = EnvConfig(
        area=HEXAGON,
        swarms=(
            SwarmConfig(n_agents=2, radius=0.25, max_speed=1.5, max_thrust=1.2, starts=((1.0, 1.0), (1.0, 2.0))),
            SwarmConfig(n_agents=3, radius=0.15, max_speed=1.0, start_region=((4.0, 4.0), (8.0, 4.0), (6.0, 7.5))),
            SwarmConfig(n_agents=5, radius=(0.1, 0.2, 0.2, 0.3, 0.1), max_speed=0.8, coverage_weight=2.0, energy_weight=0.5),
        ),
        wind=WindConfig(field="uniform", velocity=(0.2, -0.1), error="boundary", uncertainty_floor=0.01),
        dt=0.02,
        max_cycles=120,
        name="three_swarms",
    )
    return config.replace(**changes) if changes else config


@pytest.fixture
def three_swarms() -> EnvConfig:
    return three_swarm_config()
