"""swarm_cov_env: multi-swarm coverage control with a provable ORCA safety shield.

A PettingZoo environment in which several non-cooperating swarms cover one convex area, each
by the Voronoi partition of its own agents, with an ORCA-based shield extended for bounded
wind-measurement uncertainty (K. Schmidt, "Collision Avoidance for Non-Cooperative Multi-Swarm
Coverage Control with Measurement Uncertainty").

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield
    from swarm_cov_env.policies import LloydPolicy

The package's folders are its layers (``docs/architecture.md``): ``kernels/``, ``geometry/`` and
``orca/`` (compiled pure functions on arrays), ``core/`` (the world, the env, the batch),
``shield/``, ``wrappers/``, ``integrations/`` (RL libraries), ``tools/`` (experiments, the command
line, figures). The modules that lived at the top level before the layers had folders keep their
import paths (:data:`MOVED_MODULES`).
"""

import importlib.abc
import importlib.util
import os
import sys
from importlib import import_module

__version__ = "0.1.0"

#: Import paths of modules that moved into a layer's folder, and where they live now: each old
#: path is the module itself (``swarm_cov_env.wind is swarm_cov_env.kernels.wind``).
MOVED_MODULES = {
    "wind": "kernels.wind", "position": "kernels.position", "collisions": "kernels.collisions",
    "coverage": "kernels.coverage", "observations": "kernels.observations",
    "world": "core.world", "vector": "core.vector", "policies": "core.policies", "render": "core.render",
    "sb3": "integrations.sb3", "vector_sb3": "integrations.vector_sb3", "rllib": "integrations.rllib",
    "experiments": "tools.experiments", "cli": "tools.cli", "figures": "tools.figures",
    "wrappers.shield": "shield.wrapper",
}


#: Short import paths of the integrations that never lived at the top level
#: (``swarm_cov_env.benchmarl is swarm_cov_env.integrations.benchmarl``).
SHORT_PATHS = {"benchmarl": "integrations.benchmarl"}
_PATHS = {**MOVED_MODULES, **SHORT_PATHS}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolves an old import path of :data:`MOVED_MODULES` (or a path of :data:`SHORT_PATHS`) to
    the module at its path in the layers."""

    def find_spec(self, fullname, path=None, target=None):
        prefix = __name__ + "."
        if fullname.startswith(prefix) and fullname[len(prefix):] in _PATHS:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        module = import_module(f"{__name__}.{_PATHS[spec.name[len(__name__) + 1:]]}")
        sys.modules[spec.name] = module
        return module

    def exec_module(self, module):
        pass  # already executed under its own name

    def get_code(self, fullname):
        """The moved module's code (``python -m swarm_cov_env.cli`` runs it as ``__main__``)."""
        target = f"{__name__}.{_PATHS[fullname[len(__name__) + 1:]]}"
        return importlib.util.find_spec(target).loader.get_code(target)


if not any(isinstance(finder, _MovedModuleFinder) for finder in sys.meta_path):
    sys.meta_path.insert(0, _MovedModuleFinder())


def _configure_numba_cache():
    """The package's kernels are cached by :class:`swarm_cov_env.kernels.cache.PackageCacheLocator`
    (keyed by their sources' content; never inside the installed package). Must run before any
    submodule's ``@njit(cache=True)`` decorator: numba picks a function's locator when it is
    decorated. The setting also reaches worker processes; numba's own locators still serve every
    other file."""
    from swarm_cov_env.kernels.cache import locator_classes_setting

    setting = locator_classes_setting(os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES"))
    os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = setting
    numba = sys.modules.get("numba")
    if numba is not None:  # imported already: numba reads the variable only at import
        numba.config.CACHE_LOCATOR_CLASSES = setting


_configure_numba_cache()

COMPILE_MESSAGE = "swarm_cov_env: compiling kernels (first run only, about a minute)\u2026"


def _cache_is_cold():
    """Whether the package's cache folder has no compiled kernel yet (a file-system check only)."""
    from swarm_cov_env.kernels.cache import is_cold

    return is_cold()


def _announce_first_compile():
    """On a cold cache, print :data:`COMPILE_MESSAGE` to stderr once, when numba first compiles
    one of this package's kernels (numba's ``numba:compile`` event fires on cache misses only,
    so a run whose kernels all load from the cache prints nothing)."""
    from numba.core import event

    class _FirstCompile(event.Listener):
        announced = False

        def on_start(self, ev):
            if self.announced:
                return
            dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
            if module == __name__ or module.startswith(__name__ + "."):
                self.announced = True
                print(COMPILE_MESSAGE, file=sys.stderr, flush=True)

        def on_end(self, ev):
            pass

    event.register("numba:compile", _FirstCompile())


if _cache_is_cold() and not os.environ.get("SWARM_COV_COMPILE_WORKER"):
    _announce_first_compile()

_SUBMODULES = (
    "config", "scenarios", "geometry", "wind", "orca", "coverage", "collisions", "observations",
    "world", "multiswarm_coverage_v0", "wrappers", "policies", "factory", "experiments",
    "render", "figures", "cli", "sb3", "position", "vector", "vector_sb3",
)
# Names re-exported lazily from their modules (so that importing the package stays cheap).
_NAMES = {
    "make_env": "factory", "ShieldConfig": "config", "EnvConfig": "config",
    "PositionErrorConfig": "config", "RewardConfig": "config", "CostConfig": "config", "WindConfig": "config",
    "VectorMultiSwarmEnv": "vector",
}

__all__ = ["__version__", *_SUBMODULES, *_NAMES]


def __getattr__(name):
    if name in _SUBMODULES:
        return import_module(f"{__name__}.{name}")
    if name in _NAMES:
        return getattr(import_module(f"{__name__}.{_NAMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
