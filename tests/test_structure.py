"""The package's structure, read from its sources: modules meet through public names only, no
function is longer than a reader can hold, every compiled kernel lives where the numba cache key
looks, and every import path that moved into a layer's folder still works."""

import ast
import importlib
from pathlib import Path

import pytest

import swarm_cov_env
from swarm_cov_env.kernels import KERNEL_SOURCES

PACKAGE = Path(swarm_cov_env.__file__).resolve().parent
SOURCES = sorted(PACKAGE.rglob("*.py"))
#: namedtuple's public API spells its methods with a leading underscore.
NAMEDTUPLE_API = {"_replace", "_fields", "_asdict", "_make", "_field_defaults"}
#: So does numba's struct proxy its value (``make_array(...)._getvalue()``, numba's extending guide).
NUMBA_API = {"_getvalue"}
LONGEST_FUNCTION = 100  # lines after the docstring


def _own_names(tree) -> set:
    """Names a module defines itself: functions, classes, assigned names and attributes, arguments."""
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.arg):
            own.add(node.arg)
    return own


def private_accesses(path: Path) -> list[str]:
    """Every import of another module's private name, and every private attribute read on an
    object other than ``self``/``cls`` that the module does not define itself."""
    tree = ast.parse(path.read_text())
    own = _own_names(tree)
    hits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            hits += [f"{path.name}:{node.lineno}: from {node.module} import {a.name}" for a in node.names
                     if a.name.startswith("_") and not a.name.startswith("__")]
        elif isinstance(node, ast.Attribute):
            name = node.attr
            if not name.startswith("_") or name.startswith("__") or name in NAMEDTUPLE_API | NUMBA_API or name in own:
                continue
            if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                continue
            hits.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    return hits


def test_private_access_reader_sees_both_kinds():
    source = "from a.b import _hidden\nimport c\nvalue = c._secret + other._field\nself._mine = 1\n"
    probe = PACKAGE.parent / "build" / "probe_private.py"
    probe.parent.mkdir(exist_ok=True)
    probe.write_text(source)
    try:
        hits = private_accesses(probe)
    finally:
        probe.unlink()
    assert len(hits) == 3 and "_hidden" in hits[0] and "c._secret" in hits[1] and "other._field" in hits[2]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_modules_meet_through_public_names_only(path):
    assert private_accesses(path) == []


def function_lengths(path: Path):
    """(name, lines after the docstring) of every function of a source file."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            has_doc = isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                and isinstance(body[0].value.value, str)
            first = body[1] if has_doc and len(body) > 1 else body[0]
            yield node.name, node.end_lineno - first.lineno + 1


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_function_is_longer_than_a_hundred_lines(path):
    long = [(name, n) for name, n in function_lengths(path) if n > LONGEST_FUNCTION]
    assert long == [], f"{path.name}: {long}"


def _compiles(path: Path) -> bool:
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef,)):
            for d in node.decorator_list:
                target = d.func if isinstance(d, ast.Call) else d
                name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
                if name in ("njit", "jit", "intrinsic", "generated_jit", "overload"):
                    return True
    return False


def test_every_compiled_kernel_is_where_the_cache_key_looks():
    """numba's cache of the package is keyed by the sources listed in KERNEL_SOURCES: a kernel
    anywhere else would load stale machine code after a change to a kernel it calls."""
    listed = set()
    for entry in KERNEL_SOURCES:
        path = PACKAGE / entry
        listed |= set(path.rglob("*.py")) if path.is_dir() else {path}
    outside = [str(p.relative_to(PACKAGE)) for p in SOURCES if _compiles(p) and p not in listed]
    assert outside == []
    assert any(_compiles(p) for p in listed)


def test_a_short_path_is_its_integration_or_says_what_to_install():
    try:
        import benchmarl  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="needs BenchMARL.*venv of its own"):
            importlib.import_module("swarm_cov_env.benchmarl")
    else:
        assert importlib.import_module("swarm_cov_env.benchmarl") is importlib.import_module(
            "swarm_cov_env.integrations.benchmarl")


@pytest.mark.parametrize("old", sorted(swarm_cov_env.MOVED_MODULES))
def test_a_moved_module_keeps_its_import_path(old):
    moved = importlib.import_module(f"swarm_cov_env.{old}")
    assert moved is importlib.import_module(f"swarm_cov_env.{swarm_cov_env.MOVED_MODULES[old]}")
