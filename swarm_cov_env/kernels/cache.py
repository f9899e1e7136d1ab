"""Where numba caches the package's compiled kernels: keyed by their source's content, not their path.

numba's own locators put a function's cache in a folder named after the absolute path of its
source directory and check it against the source file's modification time and size. A second
install of the same sources at another path (a second venv, a CI checkout, a Ray worker's copy)
would then compile everything again, and a kernel that calls a kernel of another file would go
on loading stale machine code after that other file changed. :class:`PackageCacheLocator`,
used for the package's own files only (numba's locators still serve every other file), keys
both by content instead:

* the folder is ``<root>/<version>-<hash>/<package-relative folder>``, ``<hash>`` 12 hex digits
  of a SHA-1 over every kernel source (:data:`swarm_cov_env.kernels.KERNEL_SOURCES`, read at
  import in well under a millisecond), ``<root>`` ``$XDG_CACHE_HOME/swarm_cov_env/numba`` (or the
  platform's user cache folder; a user's ``NUMBA_CACHE_DIR`` wins, as ``<NUMBA_CACHE_DIR>/swarm_cov_env``);
* the source stamp numba compares is that same hash.

So any edit to any kernel file starts a fresh folder, and two copies of the same sources share
one. Nothing is ever written inside the installed package.

:func:`compile_lock` serialises the first compilation of a kernel across processes (eight Ray
workers or a process pool starting together on an empty cache): one process compiles and
writes the cache, the others wait and then load it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys

__all__ = ["kernel_source_hash", "cache_root", "cache_folder", "locator_classes_setting", "compile_lock",
           "is_cold", "PackageCacheLocator"]

_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_HASHES: dict = {}


def _kernel_files(package: str):
    from swarm_cov_env.kernels import KERNEL_SOURCES

    for entry in KERNEL_SOURCES:
        path = os.path.join(package, entry)
        if os.path.isdir(path):
            for folder, subfolders, names in sorted(os.walk(path)):
                subfolders[:] = sorted(d for d in subfolders if d != "__pycache__")
                for name in sorted(names):
                    if name.endswith(".py"):
                        yield os.path.join(folder, name)
        elif os.path.exists(path):
            yield path


def kernel_source_hash(package: str | None = None) -> str:
    """12 hex digits of a SHA-1 over every kernel source of ``package`` (this one's by default),
    each with its package-relative path."""
    package = os.path.abspath(package or _PACKAGE)
    if package == _PACKAGE and package in _HASHES:
        return _HASHES[package]  # this install's sources, read once per process
    digest = hashlib.sha1()
    for path in _kernel_files(package):
        digest.update(os.path.relpath(path, package).replace(os.sep, "/").encode() + b"\0")
        with open(path, "rb") as f:
            digest.update(f.read())
    value = digest.hexdigest()[:12]
    if package == _PACKAGE:
        _HASHES[package] = value
    return value


def cache_root() -> str:
    """The folder that holds one cache folder per version and kernel source."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return os.path.join(user, "swarm_cov_env")
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.expanduser(r"~\AppData\Local")
    elif sys.platform == "darwin":
        base = os.path.expanduser("~/Library/Caches")
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return os.path.join(base, "swarm_cov_env", "numba")


def _folder_name() -> str:
    from swarm_cov_env import __version__

    return f"{__version__}-{kernel_source_hash()}"


def is_cold() -> bool:
    """Whether this version's and source's cache folder holds no cached kernel yet (a file-system
    check: a warm start imports no numba for it)."""
    folder = os.path.join(cache_root(), _folder_name())
    for _, _, names in os.walk(folder):
        if any(name.endswith(".nbi") for name in names):
            return False
    return True


def cache_folder() -> str:
    """This version's and source's cache folder (created; a per-user temp folder where the home
    folder is not writable)."""
    folder = os.path.join(cache_root(), _folder_name())
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        import tempfile

        user = os.environ.get("USER") or os.environ.get("USERNAME") or str(os.getpid())
        folder = os.path.join(tempfile.gettempdir(), f"swarm_cov_env-{user}", _folder_name())
        os.makedirs(folder, exist_ok=True)
    return folder


#: numba's default locators, which serve every file that is not the package's.
_NUMBA_LOCATORS = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator", "IPythonCacheLocator",
                   "ZipCacheLocator")


def locator_classes_setting(current: str | None) -> str:
    """``NUMBA_CACHE_LOCATOR_CLASSES`` with :class:`PackageCacheLocator` first: a user's own list
    after it, or numba's defaults."""
    ours = f"{__name__}.PackageCacheLocator"
    rest = [c.strip() for c in (current or "").split(",") if c.strip() and c.strip() != ours]
    return ",".join([ours, *(rest or _NUMBA_LOCATORS)])


@contextlib.contextmanager
def compile_lock(name: str):
    """An exclusive lock across processes on this cache folder's ``name`` (a no-op where the
    platform has no ``fcntl``)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(os.path.join(cache_folder(), f"{name}.lock"), "a+b") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _locator_base():
    from numba.core.caching import UserProvidedCacheLocator

    return UserProvidedCacheLocator


def __getattr__(name):  # PackageCacheLocator is built on numba's class when numba first asks for it
    if name == "PackageCacheLocator":
        cls = _make_locator()
        globals()[name] = cls
        return cls
    raise AttributeError(name)


def _make_locator():
    base = _locator_base()

    class PackageCacheLocator(base):
        """numba's locator for the package's own kernel files (None for any other file): the
        cache folder of :func:`cache_folder`, then the file's package-relative folder; the
        source stamp is the kernel sources' hash."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            relative = os.path.relpath(os.path.dirname(os.path.abspath(py_file)), _PACKAGE)
            self._cache_path = os.path.join(cache_folder(), "root" if relative == "." else relative.replace(os.sep, "."))

        def get_cache_path(self):
            return self._cache_path

        def get_source_stamp(self):
            return _folder_name()

        @classmethod
        def from_function(cls, py_func, py_file):
            path = os.path.abspath(py_file)
            if not path.startswith(_PACKAGE + os.sep) or not os.path.exists(path):
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    PackageCacheLocator.__module__ = __name__
    return PackageCacheLocator
