"""The one-line compile notice: printed to stderr once when numba compiles on a cold cache, never
when every kernel loads from the cache. Each run is a fresh interpreter that compiles one small
kernel (``polygon_area``), not the whole package."""

import os
import subprocess
import sys

import swarm_cov_env
from swarm_cov_env import COMPILE_MESSAGE
from swarm_cov_env.kernels.cache import kernel_source_hash

SCRIPT = (
    "from swarm_cov_env.geometry.polygon import polygon_area\n"
    "assert polygon_area([[0, 0], [2, 0], [2, 1], [0, 1]]) == 2.0\n"
)


def run(env: dict) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_compile_line_once_on_a_cold_cache_and_never_on_a_warm_one(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    cold = run(env)
    assert cold.stderr.count(COMPILE_MESSAGE) == 1, cold.stderr
    assert cold.stdout == ""
    folder = f"{swarm_cov_env.__version__}-{kernel_source_hash()}"
    cache = tmp_path / "xdg" / "swarm_cov_env" / "numba" / folder
    assert list(cache.rglob("*.nbi")), "the kernel was not cached under XDG_CACHE_HOME"
    warm = run(env)
    assert COMPILE_MESSAGE not in warm.stderr, warm.stderr


def test_a_users_own_numba_cache_dir_is_announced_when_cold(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "XDG_CACHE_HOME": str(tmp_path / "unused")}
    assert run(env).stderr.count(COMPILE_MESSAGE) == 1
    assert list((tmp_path / "numba" / "swarm_cov_env").rglob("*.nbi")) and not (tmp_path / "unused").exists()
    assert COMPILE_MESSAGE not in run(env).stderr


def test_importing_without_compiling_prints_nothing(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    out = subprocess.run(
        [sys.executable, "-c", "import swarm_cov_env.config, swarm_cov_env.scenarios"],
        env=env, capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0 and out.stderr == "", out.stderr


def test_the_cache_folder_changes_with_any_kernel_source(tmp_path):
    """numba checks a cached kernel only against its own file, but a kernel links (or calls by
    address) kernels of other files: the folder is keyed by every kernel file's source, so an
    edit to one (here a comment in orca/lines.py) starts a fresh cache instead of loading stale
    machine code."""
    import shutil
    from pathlib import Path

    package = Path(swarm_cov_env.__file__).parent
    copy = tmp_path / "swarm_cov_env"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert kernel_source_hash(str(copy)) == kernel_source_hash()
    lines = copy / "orca" / "lines.py"
    lines.write_text(lines.read_text() + "\n# an edit\n")
    assert kernel_source_hash(str(copy)) != kernel_source_hash()
