"""swarm_cov_env: multi-swarm coverage control with a provable ORCA safety shield.

A PettingZoo environment in which several non-cooperating swarms cover one convex area, each
by the Voronoi partition of its own agents, with an ORCA-based shield extended for bounded
wind-measurement uncertainty (K. Schmidt, "Collision Avoidance for Non-Cooperative Multi-Swarm
Coverage Control with Measurement Uncertainty").

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield
    from swarm_cov_env.policies import LloydPolicy
"""

from importlib import import_module

__version__ = "0.1.0"

_SUBMODULES = (
    "config", "scenarios", "geometry", "wind", "orca", "coverage", "collisions",
    "multiswarm_coverage_v0", "wrappers", "policies", "render", "cli", "sb3",
)

__all__ = ["__version__", *_SUBMODULES]


def __getattr__(name):
    if name in _SUBMODULES:
        return import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
