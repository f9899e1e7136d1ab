"""The import rules of docs/architecture.md, read from the sources: kernels import no API layer
and no gymnasium / pettingzoo / matplotlib; nothing below the world imports the world."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "swarm_cov_env"
from swarm_cov_env.kernels import KERNEL_SOURCES as KERNELS  # noqa: E402  (the one list of kernel files)

API_LAYERS = ("swarm_cov_env.world", "swarm_cov_env.core", "swarm_cov_env.multiswarm_coverage_v0",
              "swarm_cov_env.wrappers", "swarm_cov_env.shield", "swarm_cov_env.factory", "swarm_cov_env.vector",
              "swarm_cov_env.experiments", "swarm_cov_env.sb3", "swarm_cov_env.rllib", "swarm_cov_env.cli")
FORBIDDEN_LIBRARIES = ("gymnasium", "pettingzoo", "matplotlib")


def imported_modules(path: Path) -> set[str]:
    """Every module a source file imports (absolute names; relative imports resolved)."""
    package = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def kernel_files():
    for entry in KERNELS:
        path = PACKAGE / entry
        yield from sorted(path.rglob("*.py")) if path.is_dir() else [path]


@pytest.mark.parametrize("path", list(kernel_files()), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_kernels_import_no_api_layer_and_no_env_library(path):
    for name in imported_modules(path):
        assert not name.startswith(API_LAYERS), f"{path.name} imports {name}"
        assert name.split(".")[0] not in FORBIDDEN_LIBRARIES, f"{path.name} imports {name}"


@pytest.mark.parametrize("module", ["world.py", "batch.py", "setup.py", "starts.py"])
def test_the_world_imports_no_env_and_no_wrapper(module):
    above = ("swarm_cov_env.core.env", "swarm_cov_env.core.vector", *API_LAYERS[2:])
    for name in imported_modules(PACKAGE / "core" / module):
        assert not name.startswith(above), name
        assert name.split(".")[0] not in ("gymnasium", "pettingzoo"), name


def test_the_import_reader_sees_relative_imports():
    names = imported_modules(PACKAGE / "orca" / "repair" / "graph.py")
    assert "swarm_cov_env.orca.driver" in names and "swarm_cov_env.orca.repair.rows" in names
    assert "swarm_cov_env.geometry.grid" in names
    names = imported_modules(PACKAGE / "orca" / "repair" / "__init__.py")
    assert "swarm_cov_env.orca.disc_qp" in names and "swarm_cov_env.orca.repair.tiers" in names
