"""Input checks of the ORCA shield: shapes in Python, values in one compiled pass.

The value checks are table-driven: :data:`_FINITE_CHECKS` names, per array, what a bad entry
is called in the error message, and :data:`_VALUE_MESSAGES` maps the compiled validator's
status code to its message. Shape matrices are checked by :func:`swarm_cov_env.kernels.wind.shape_matrix_defect`
(one check and one tolerance for the whole package); areas by
:func:`swarm_cov_env.geometry.as_convex_polygon`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from swarm_cov_env.geometry import as_convex_polygon, convex_polygon_halfplanes
from swarm_cov_env.kernels.wind import shape_matrix_defect

EMPTY_2 = np.zeros((0, 2), dtype=np.float64)
EMPTY_22 = np.zeros((0, 2, 2), dtype=np.float64)
EMPTY_1 = np.zeros(0, dtype=np.float64)
EMPTY_I = np.zeros(0, dtype=np.int64)

# Status code 0: every value is fine.
STATUS_OK = 0

#: (argument, entry word, entries per row) of each array the compiled validator checks for
#: NaN/inf, in the order of :func:`validate_values`' arguments; code k + 1 is row k's failure.
_FINITE_CHECKS = (
    ("positions", "row", 2),
    ("radii", "index", 1),
    ("pref_velocities", "row", 2),
    ("others_pref_velocities", "row", 2),
    ("max_speeds", "index", 1),
    ("uncertainty", "matrix", 4),
    ("area", "vertex", 2),
    ("actuator_centers", "row", 2),
    ("max_thrusts", "index", 1),
)
_ROW_SIZES = tuple(size for _, _, size in _FINITE_CHECKS)
_N_FINITE = len(_FINITE_CHECKS)
_NEGATIVE_RADIUS, _SPEED_NOT_POSITIVE, _NEGATIVE_THRUST, _ASYMMETRIC, _NOT_PSD = range(
    _N_FINITE + 1, _N_FINITE + 6
)

_VALUE_MESSAGES = {
    **{
        k + 1: (name, f"must be finite (got NaN or inf in {word} {{k}})")
        for k, (name, word, _) in enumerate(_FINITE_CHECKS)
    },
    _NEGATIVE_RADIUS: ("radii", "must be >= 0 (index {k} is negative)"),
    _SPEED_NOT_POSITIVE: ("max_speeds", "must be > 0 (index {k} is not)"),
    _NEGATIVE_THRUST: ("max_thrusts", "must be >= 0 (index {k} is negative)"),
    _ASYMMETRIC: ("uncertainty", "must hold symmetric 2x2 shape matrices S (matrix {k} is not symmetric)"),
    _NOT_PSD: (
        "uncertainty",
        "must hold positive semi-definite shape matrices S (matrix {k} has a negative eigenvalue)",
    ),
}


@numba.njit(cache=True)
def _first_nonfinite(a):
    """Flat index of the first NaN/inf of a C-contiguous array, or -1."""
    flat = a.reshape(a.size)
    for k in range(flat.size):
        v = flat[k]
        if v - v != 0.0:  # NaN or +-inf
            return k
    return -1


@numba.njit(cache=True)
def _first_below(a, bound, strict):
    """Index of the first entry < bound (<= bound when strict), or -1."""
    for i in range(a.size):
        if a[i] < bound or (strict and a[i] == bound):
            return i
    return -1


@numba.njit(cache=True)
def validate_values(positions, radii, prefs, others, max_speeds, S, area, act_c, act_l):
    """Return (code, index) of the first bad value; code 0 when all is well."""
    arrays = (
        positions.reshape(positions.size), radii, prefs.reshape(prefs.size), others.reshape(others.size),
        max_speeds, S.reshape(S.size), area.reshape(area.size), act_c.reshape(act_c.size), act_l,
    )
    for c in range(len(arrays)):
        k = _first_nonfinite(arrays[c])
        if k >= 0:
            return c + 1, k // _ROW_SIZES[c]
    k = _first_below(radii, 0.0, False)
    if k >= 0:
        return _NEGATIVE_RADIUS, k
    k = _first_below(max_speeds, 0.0, True)
    if k >= 0:
        return _SPEED_NOT_POSITIVE, k
    k = _first_below(act_l, 0.0, False)
    if k >= 0:
        return _NEGATIVE_THRUST, k
    code, k = shape_matrix_defect(S)
    if code == 2:
        return _ASYMMETRIC, k
    if code == 3:
        return _NOT_PSD, k
    return STATUS_OK, -1


def raise_for(code, k):
    """Raise the ValueError of a non-zero validator code."""
    if code:
        name, what = _VALUE_MESSAGES[code]
        raise ValueError(f"{name} {what.format(k=k)}")


def is_kernel_array(value, shape):
    """``value`` is already what the kernels take with this exact shape: a float64, C-contiguous,
    writable ndarray (the fast path of :func:`as_array`; a caller that knows the shape, as
    :class:`~swarm_cov_env.orca.OrcaSolver` does, asks directly and skips the call)."""
    if type(value) is not np.ndarray or value.dtype != np.float64 or value.shape != shape:
        return False
    flags = value.flags
    return flags.c_contiguous and flags.writeable


def as_array(name, value, shape_tail, n=None):
    """float64 C-contiguous array with shape (n, *shape_tail); ValueError naming ``name``."""
    if type(value) is np.ndarray:
        shape = value.shape
        if (len(shape) == 1 + len(shape_tail) and shape[1:] == shape_tail and (n is None or shape[0] == n)
                and is_kernel_array(value, shape)):
            return value  # already what the kernels take (every step's case)
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    expect_ndim = 1 + len(shape_tail)
    wrong_n = n is not None and arr.shape[:1] != (n,)
    if arr.ndim != expect_ndim or arr.shape[1:] != shape_tail or wrong_n:
        lead = "n" if n is None else str(n)
        want = "(" + ", ".join([lead, *map(str, shape_tail)]) + (",)" if not shape_tail else ")")
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not arr.flags.writeable:
        # Read-only input (e.g. an env's protected view): copy, so the compiled kernels see
        # one array type and are not compiled again for read-only variants.
        arr = arr.copy()
    return arr


def agent_arrays(positions, radii, pref_velocities, max_speeds, others_pref_velocities, uncertainty):
    """(positions, radii, prefs, max_speeds, others, S), shape-checked float64 arrays.

    ``others`` defaults to ``prefs``; S to an empty (0, 2, 2) array (no uncertainty).
    """
    positions = as_array("positions", positions, (2,))
    n = positions.shape[0]
    radii = as_array("radii", radii, (), n)
    prefs = as_array("pref_velocities", pref_velocities, (2,), n)
    max_speeds = as_array("max_speeds", max_speeds, (), n)
    if others_pref_velocities is None:
        others = prefs
    else:
        others = as_array("others_pref_velocities", others_pref_velocities, (2,), n)
    S = EMPTY_22 if uncertainty is None else as_array("uncertainty", uncertainty, (2, 2), n)
    return positions, radii, prefs, max_speeds, others, S


def vec2(name, value):
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite vector of shape (2,), got {value!r}")
    return arr


def checked_positive(name, value):
    value = float(value)
    if not value > 0.0 or not math.isfinite(value):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def checked_radius_margin(value):
    value = float(value)
    if not 0.0 <= value <= 1e-7:
        raise ValueError(f"radius_margin must lie in [0, 1e-7], got {value}")
    return value


def checked_safety_buffer(value):
    value = float(value)
    if not 0.0 <= value < math.inf:
        raise ValueError(f"safety_buffer must be finite and >= 0, got {value}")
    return value


_AREA_CACHE: tuple = (None, None, None)  # (vertex bytes, normals, offsets) of the last area


def convex_area_normals(area):
    """(k, 2) outward unit normals and (k,) offsets of a convex polygon, or ValueError.

    The last area's result is cached, keyed by its vertex values (the env passes the same area
    every step), so the convexity check is not repeated on the hot path.
    """
    global _AREA_CACHE
    area = as_array("area", area, (2,))
    key = area.tobytes()
    cached = _AREA_CACHE  # one read: thread-safe against a concurrent replacement
    if key == cached[0]:
        return cached[1], cached[2]
    if area.shape[0] < 3:
        raise ValueError(f"area must have at least 3 vertices, got {area.shape[0]}")
    normals, offsets = convex_polygon_halfplanes(as_convex_polygon(area, name="area"), validate=False)
    normals = np.ascontiguousarray(normals)
    _AREA_CACHE = (key, normals, offsets)  # internal only: never handed to callers
    return normals, offsets
