"""swarm_cov_env: multi-swarm coverage control with a provable ORCA safety shield.

A PettingZoo environment in which several non-cooperating swarms cover one convex area, each
by the Voronoi partition of its own agents, with an ORCA-based shield extended for bounded
wind-measurement uncertainty (K. Schmidt, "Collision Avoidance for Non-Cooperative Multi-Swarm
Coverage Control with Measurement Uncertainty").

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield
    from swarm_cov_env.policies import LloydPolicy
"""

import os
import sys
from importlib import import_module

__version__ = "0.1.0"
# The package folders that hold @njit(cache=True) kernels; numba keeps one cache subfolder each.
_KERNEL_FOLDERS = ("", "geometry", "orca", "kernels")


def _kernel_source_hash(package: str | None = None) -> str:
    """12 hex digits of a SHA-1 over the package's kernel sources (the ``.py`` files of the
    folders in ``_KERNEL_FOLDERS``, in name order, under ``package``, by default this one's
    folder): under a millisecond at import."""
    import hashlib

    digest = hashlib.sha1()
    package = package or os.path.dirname(os.path.abspath(__file__))
    for folder in _KERNEL_FOLDERS:
        source = os.path.join(package, folder) if folder else package
        try:
            names = sorted(n for n in os.listdir(source) if n.endswith(".py"))
        except OSError:
            continue
        for name in names:
            digest.update(f"{folder}/{name}\0".encode())
            with open(os.path.join(source, name), "rb") as f:
                digest.update(f.read())
    return digest.hexdigest()[:12]


def _numba_cache_dir():
    """Where numba's ``cache=True`` machine code goes: never inside the installed package.

    numba's default writes ``.nbi``/``.nbc`` files into ``__pycache__`` beside the source, that
    is into ``site-packages/swarm_cov_env``. ``pip uninstall`` leaves them there, and the folder
    then imports as an empty namespace package that shadows a later (editable) install. So the
    cache lives in the user cache dir, one folder per package version and kernel source:
    ``$XDG_CACHE_HOME/swarm_cov_env/numba/<version>-<hash>`` (``~/.cache`` on Linux),
    ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows. A user's own
    ``NUMBA_CACHE_DIR`` wins.

    ``<hash>`` covers the source of every kernel file (:func:`_kernel_source_hash`): numba
    checks a cached function only against its own file, so a kernel that calls (and inlines) a
    kernel of another file would otherwise load stale machine code after that other file
    changed, for example between two installs of the same version from a repository.
    """
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.expanduser(r"~\AppData\Local")
    elif sys.platform == "darwin":
        base = os.path.expanduser("~/Library/Caches")
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    folder = f"{__version__}-{_kernel_source_hash()}"
    path = os.path.join(base, "swarm_cov_env", "numba", folder)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:  # no writable home: a per-user temp folder, still outside the package
        import tempfile

        user = os.environ.get("USER") or os.environ.get("USERNAME") or str(os.getpid())
        path = os.path.join(tempfile.gettempdir(), f"swarm_cov_env-{user}", "numba", folder)
    return path


def _configure_numba_cache():
    # Must run before any submodule's @njit(cache=True) decorator: numba picks the cache
    # locator at decoration time, from numba.config.CACHE_DIR (read from NUMBA_CACHE_DIR when
    # numba is imported and again whenever a NUMBA_* variable changes).
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    numba = sys.modules.get("numba")
    if numba is not None and numba.config.CACHE_DIR:
        return  # set by the user in code
    path = _numba_cache_dir()
    os.environ["NUMBA_CACHE_DIR"] = path  # also reaches worker processes
    if numba is not None:  # imported already: the variable is read only at the next compile
        numba.config.CACHE_DIR = path


_configure_numba_cache()

COMPILE_MESSAGE = "swarm_cov_env: compiling kernels (first run only, one to two minutes)\u2026"


def _cache_is_cold():
    """Whether some kernel folder of this package has no cache index (``.nbi``) file yet.

    numba's cache for a source folder ``d`` is ``<NUMBA_CACHE_DIR>/<basename(d)>_<sha1(d)>``
    (``numba.core.caching.UserProvidedCacheLocator``); an empty or missing one means the
    kernels of that folder compile at their first call. A file-system check only, so that a
    warm start does not import numba here.
    """
    import hashlib

    root = os.environ.get("NUMBA_CACHE_DIR")
    numba = sys.modules.get("numba")
    if numba is not None and numba.config.CACHE_DIR:
        root = numba.config.CACHE_DIR
    if not root:
        return False  # no cache at all: numba compiles every run, and says nothing about it
    package = os.path.dirname(os.path.abspath(__file__))
    for folder in _KERNEL_FOLDERS:
        source = os.path.join(package, folder) if folder else package
        cache = os.path.join(root, f"{os.path.basename(source)}_{hashlib.sha1(source.encode()).hexdigest()}")
        try:
            if not any(name.endswith(".nbi") for name in os.listdir(cache)):
                return True
        except OSError:
            return True
    return False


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


if _cache_is_cold():
    _announce_first_compile()

_SUBMODULES = (
    "config", "scenarios", "geometry", "wind", "orca", "coverage", "collisions", "observations",
    "world", "multiswarm_coverage_v0", "wrappers", "policies", "factory", "experiments",
    "render", "figures", "cli", "sb3", "position", "vector", "vector_sb3",
)
# Names re-exported lazily from their modules (so that importing the package stays cheap).
_NAMES = {
    "make_env": "factory", "ShieldConfig": "config", "EnvConfig": "config",
    "PositionErrorConfig": "config", "RewardConfig": "config", "VectorMultiSwarmEnv": "vector",
}

__all__ = ["__version__", *_SUBMODULES, *_NAMES]


def __getattr__(name):
    if name in _SUBMODULES:
        return import_module(f"{__name__}.{name}")
    if name in _NAMES:
        return getattr(import_module(f"{__name__}.{_NAMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
