"""Wind disturbance fields and the measurement-uncertainty model (thesis section 4.2).

Dynamics (4.1): ``x' = u + v_d(x, t)``. An agent measures ``v_meas = v_d + b + e(t)`` (4.2),
subtracts a bias estimate ``b_hat`` (4.4) and so knows ``v_hat = v_d + xi`` (4.10) with
``xi = (b - b_hat) + e(t)`` (4.7) inside an origin-centred ellipse eps (4.8)-(4.9). With the
command ``u = v_pref - v_hat`` (4.12) the actual velocity is ``v = v_pref - xi`` (4.14).

An ellipse is stored as its shape matrix S, ``eps = {z : z^T S^-1 z <= 1}`` (singular S: the
degenerate ellipse ``E(unit disc)`` with ``E E^T = S``), support ``h(d) = sqrt(d^T S d)``.

Differs from the thesis: (4.9) writes the ellipse with a 3x3 matrix P acting on
``[v_x, v_y, 1]``; for the origin-centred ellipses of Example 4.1 this is the 2x2 ``S^-1``,
and the shape-matrix form also allows zero wind (S = 0) without dividing by zero.

All functions are pure and take randomness only from a ``np.random.Generator`` argument.
Each public function validates its input with precise ``ValueError``s, then calls a private
numba-compiled core (numpy on arrays of a few rows costs more in call overhead than the
arithmetic); ``validate=False`` skips the checks for callers that validated already, such as
the env on its hot path.

This module is the one home of the ellipse support function h(n) = sqrt(n^T S n) (4.39):
:func:`ellipse_support_at` is the compiled scalar kernel (the ORCA shield calls it from its own
kernels) and :func:`ellipse_support` the public vectorised form; and of the shape-matrix check
(:func:`shape_matrix_defect`, tolerance :data:`SHAPE_MATRIX_TOL`).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numba import njit

from swarm_cov_env.geometry.polygon import as_points
from swarm_cov_env.kernels.draws import disc_from_uniforms

__all__ = [
    "THESIS_WIND_DIRECTION_DEG",
    "thesis_wind",
    "uniform_wind",
    "no_wind",
    "wind_field",
    "uncertainty_ellipses",
    "ellipse_support",
    "ellipse_support_at",
    "shape_matrix_defect",
    "SHAPE_MATRIX_TOL",
    "ellipse_map",
    "bias_estimate",
    "draw_bias_directions",
    "sample_measurement_errors",
    "measured_wind",
    "wind_estimate",
    "nearest_other_directions",
    "ERROR_MODES",
]

#: Example 4.1: the wind blows 30 degrees from east (counter-clockwise).
THESIS_WIND_DIRECTION_DEG = 30.0
_THESIS_DIR = np.array(
    [math.cos(math.radians(THESIS_WIND_DIRECTION_DEG)), math.sin(math.radians(THESIS_WIND_DIRECTION_DEG))]
)
#: Error-sampling modes of :func:`sample_measurement_errors`.
ERROR_MODES = ("uniform", "boundary", "adversarial")

WindFunction = Callable[[np.ndarray, float], np.ndarray]


# --- validation helpers ------------------------------------------------------------------


def _nonneg(value, name) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite float >= 0, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"{name} must be a finite float >= 0, got {v}")
    return v


def _time(t) -> float:
    try:
        v = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"t must be a finite float, got {t!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"t must be a finite float, got {v}")
    return v


def _velocity(velocity) -> np.ndarray:
    v = np.asarray(velocity, dtype=np.float64)
    if v.shape != (2,):
        raise ValueError(f"velocity must have shape (2,), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"velocity must be finite, got {v.tolist()}")
    return v


#: Relative tolerance of the symmetry and positive-semi-definiteness test of a shape matrix
#: (relative to its largest entry).
SHAPE_MATRIX_TOL = 1e-12


def _shape_matrices(S, name="S") -> np.ndarray:
    s = np.asarray(S, dtype=np.float64)
    if s.ndim != 3 or s.shape[1:] != (2, 2):
        raise ValueError(f"{name} must have shape (n, 2, 2), got shape {s.shape}")
    code, i = shape_matrix_defect(s)
    if code == 1:
        raise ValueError(f"{name} must be finite, got NaN or inf in {name}[{i}]")
    if code == 2:
        raise ValueError(f"{name}[{i}] must be symmetric, got {s[i].tolist()}")
    if code == 3:
        raise ValueError(f"{name}[{i}] must be positive semi-definite, got {s[i].tolist()}")
    return s


@njit(cache=True)
def shape_matrix_defect(s):  # pragma: no cover - jitted
    """First defect of (n, 2, 2) shape matrices S, as (code, index); compiled.

    code 0: all fine (index 0); 1: not finite; 2: not symmetric; 3: not positive
    semi-definite, each judged relative to the matrix's largest entry with
    :data:`SHAPE_MATRIX_TOL`.
    """
    tol = SHAPE_MATRIX_TOL
    for i in range(s.shape[0]):
        a, b, c, d = s[i, 0, 0], s[i, 0, 1], s[i, 1, 0], s[i, 1, 1]
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d)):
            return 1, i
        scale = max(abs(a), abs(b), abs(c), abs(d), 1e-300)
        if abs(b - c) > tol * scale:
            return 2, i
        # Scaled so that the determinant test cannot underflow.
        a_, b_, d_ = a / scale, b / scale, d / scale
        if a_ < -tol or d_ < -tol or a_ * d_ - b_ * b_ < -tol:
            return 3, i
    return 0, 0


# --- fields ------------------------------------------------------------------------------


def thesis_wind(points, t: float = 0.0) -> np.ndarray:
    """Example 4.1's field: direction 30 deg from east, speed ``0.05 (x + y) + 0.1``.

    Time-invariant (t is accepted for the common field signature). Where ``x + y < -2``
    the formula's "speed" is negative and the wind reverses; that lies outside any
    sensible use of the thesis area.

    Args:
        points: (m, 2) positions (x east, y north).
        t: time (unused).
    Returns:
        (m, 2) wind velocities v_d.
    """
    p = as_points(points)
    _time(t)
    return thesis_wind_unchecked(p)


_DIR_X = float(_THESIS_DIR[0])
_DIR_Y = float(_THESIS_DIR[1])


@njit(cache=True)
def thesis_wind_unchecked(p):  # pragma: no cover - jitted
    out = np.empty((p.shape[0], 2))
    for i in range(p.shape[0]):
        speed = 0.05 * (p[i, 0] + p[i, 1]) + 0.1
        out[i, 0] = speed * _DIR_X
        out[i, 1] = speed * _DIR_Y
    return out


def uniform_wind(points, t: float, velocity) -> np.ndarray:
    """Constant wind ``velocity`` everywhere.

    Args:
        points: (m, 2). t: time (unused). velocity: (2,).
    Returns:
        (m, 2), each row equal to velocity.
    """
    p = as_points(points)
    _time(t)
    v = _velocity(velocity)
    return np.broadcast_to(v, p.shape).copy()


def no_wind(points, t: float = 0.0) -> np.ndarray:
    """Zero wind. Args: points (m, 2), t. Returns: (m, 2) zeros."""
    p = as_points(points)
    _time(t)
    return np.zeros_like(p)


def wind_field(kind, *, velocity=None, validate: bool = True) -> WindFunction:
    """A wind field ``f(points (m, 2), t) -> (m, 2)`` by name or from a callable.

    Args:
        kind: ``"none"``, ``"uniform"`` (needs ``velocity``), ``"thesis"`` (Example 4.1),
            or a callable ``f(points, t)``; its output is checked on every call (shape
            (m, 2), finite) and returned as float64.
        velocity: (2,) for ``"uniform"`` only (checked here, once).
        validate: False returns, for the built-in fields, functions that skip the per-call
            checks of ``points`` and ``t``: ``points`` must then be a C-contiguous float64
            (m, 2) array. A user callable is checked on every call either way.
    Returns:
        The field function.
    """
    if callable(kind):
        if velocity is not None:
            raise ValueError("velocity is only used with kind='uniform', got a callable kind and a velocity")
        user = kind

        def checked(points, t=0.0):
            p = as_points(points)
            out = np.asarray(user(p, t), dtype=np.float64)
            if out.shape != p.shape:
                raise ValueError(f"wind field output must have shape {p.shape}, got shape {out.shape}")
            if not np.all(np.isfinite(out)):
                raise ValueError("wind field output must be finite, got NaN or inf")
            return out

        checked.__name__ = getattr(user, "__name__", "wind")
        checked.__doc__ = getattr(user, "__doc__", None)
        return checked
    if not isinstance(kind, str):
        raise ValueError(f"kind must be 'none', 'uniform', 'thesis' or a callable, got {type(kind).__name__}")
    if kind == "uniform":
        if velocity is None:
            raise ValueError("kind='uniform' needs velocity (2,), got None")
        v = _velocity(velocity)
        if not validate:
            return lambda points, t=0.0: np.broadcast_to(v, points.shape).copy()

        def uniform(points, t=0.0):
            return uniform_wind(points, t, v)

        return uniform
    if velocity is not None:
        raise ValueError(f"velocity is only used with kind='uniform', got kind={kind!r}")
    if kind == "none":
        return no_wind if validate else lambda points, t=0.0: np.zeros_like(points)
    if kind == "thesis":
        return thesis_wind if validate else lambda points, t=0.0: thesis_wind_unchecked(points)
    raise ValueError(f"kind must be 'none', 'uniform', 'thesis' or a callable, got {kind!r}")


# --- uncertainty ellipses ----------------------------------------------------------------


def uncertainty_ellipses(
    wind, along: float = 0.05 / 2, across: float = 0.02 / 2, floor: float = 0.0, *, validate: bool = True
) -> np.ndarray:
    """Shape matrices of the uncertainty ellipses eps (4.8)-(4.9), Example 4.1 (4.71)-(4.72).

    Semi-axis ``a1 = max(along ||v_d||, floor)`` along the wind and
    ``a2 = max(across ||v_d||, floor)`` across it; ``S = a1^2 d d^T + a2^2 d_perp d_perp^T``.
    Zero wind gives ``S = floor^2 I`` (zeros by default: xi = 0, the point ellipse).

    Args:
        wind: (n, 2) wind velocities v_d at the agents.
        along, across: semi-axes per unit wind speed (defaults: (4.71), (4.72)).
        floor: minimum semi-axis, >= 0.
        validate: False skips the checks: ``wind`` must then be a C-contiguous float64
            (n, 2) array and along, across, floor finite floats >= 0.
    Returns:
        (n, 2, 2) symmetric positive semi-definite S.
    """
    if not validate:
        return uncertainty_ellipses_unchecked(wind, along, across, floor)
    v = as_points(wind, "wind")
    along = _nonneg(along, "along")
    across = _nonneg(across, "across")
    floor = _nonneg(floor, "floor")
    return uncertainty_ellipses_unchecked(v, along, across, floor)


@njit(cache=True)
def uncertainty_ellipses_unchecked(v, along, across, floor):  # pragma: no cover - jitted
    n = v.shape[0]
    out = np.empty((n, 2, 2))
    for i in range(n):
        speed = math.hypot(v[i, 0], v[i, 1])
        a1_sq = max(along * speed, floor) ** 2  # (4.71)
        a2_sq = max(across * speed, floor) ** 2  # (4.72)
        if speed > 0.0:
            c = v[i, 0] / speed
            s = v[i, 1] / speed
        else:
            c = 1.0
            s = 0.0
        out[i, 0, 0] = a1_sq * c * c + a2_sq * s * s
        out[i, 1, 1] = a1_sq * s * s + a2_sq * c * c
        off = (a1_sq - a2_sq) * c * s
        out[i, 0, 1] = off
        out[i, 1, 0] = off
    return out


@njit(cache=True, inline="always")
def ellipse_support_at(S, i, nx, ny):  # pragma: no cover - jitted
    """h_i(n) = sqrt(n^T S_i n) of ellipse i of (m, 2, 2) S, a compiled scalar kernel (4.39).

    No checks (S must hold valid shape matrices); tiny negative round-off gives 0.
    """
    q = nx * (S[i, 0, 0] * nx + S[i, 0, 1] * ny) + ny * (S[i, 1, 0] * nx + S[i, 1, 1] * ny)
    return math.sqrt(q) if q > 0.0 else 0.0


def ellipse_support(S, directions):
    """Support function ``h(d) = max_{z in eps} d . z = sqrt(d^T S d)`` (used in (4.37)-(4.39)).

    Args:
        S: (n, 2, 2) shape matrices, or one (2, 2) matrix.
        directions: (n, 2) or (2,) (broadcast to every ellipse); need not be unit.
    Returns:
        (n,) >= 0 (tiny negative round-off is clipped to 0); a float for one (2, 2) matrix
        and a (2,) direction.
    """
    single = np.ndim(S) == 2 and np.ndim(directions) == 1
    if single:
        return float(ellipse_support(np.asarray(S, dtype=np.float64)[None], directions)[0])
    s = _shape_matrices(S)
    d = np.asarray(directions, dtype=np.float64)
    if d.shape == (2,):
        d = np.tile(d, (s.shape[0], 1))
    if d.shape != (s.shape[0], 2):
        raise ValueError(f"directions must have shape ({s.shape[0]}, 2) or (2,), got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("directions must be finite, got NaN or inf")
    return _ellipse_support_unchecked(s, d)


@njit(cache=True)
def _ellipse_support_unchecked(s, d):  # pragma: no cover - jitted
    out = np.empty(s.shape[0])
    for i in range(s.shape[0]):
        out[i] = ellipse_support_at(s, i, d[i, 0], d[i, 1])
    return out


def ellipse_map(S) -> np.ndarray:
    """Symmetric square root E of S: ``E E^T = S``, so ``eps = E(unit disc)``.

    Closed form for 2x2 positive semi-definite matrices (the same result as ``eigh``):
    ``sqrt(S) = (S + sqrt(det S) I) / sqrt(tr S + 2 sqrt(det S))``, and 0 for S = 0.
    Singular S (a segment) is handled exactly.

    Args:
        S: (n, 2, 2).
    Returns:
        (n, 2, 2) symmetric positive semi-definite E.
    """
    return _ellipse_map_unchecked(_shape_matrices(S))


#: det(S) below this share of S_00 S_11 counts as a needle in :func:`_ellipse_map_unchecked`.
_NEEDLE_RATIO = 1e-6


@njit(cache=True, inline="always")
def _two_product(x, y):  # pragma: no cover - jitted
    """(p, e) with p = fl(x y) and x y = p + e exactly (Dekker's split, no fma needed)."""
    p = x * y
    c = 134217729.0 * x  # 2^27 + 1
    xh = c - (c - x)
    xl = x - xh
    c = 134217729.0 * y
    yh = c - (c - y)
    yl = y - yh
    return p, ((xh * yh - p) + xh * yl + xl * yh) + xl * yl


@njit(cache=True)
def _needle_det(s00, s01, s11, scale):  # pragma: no cover - jitted
    """det of [[s00, s01], [s01, s11]] / scale^2 to a few ulps of itself, also when it cancels."""
    m, e = math.frexp(scale)
    p2 = math.ldexp(1.0, e)  # a power of two near scale: dividing by it is exact
    a, b, d = s00 / p2, s01 / p2, s11 / p2
    ad, ad_err = _two_product(a, d)
    bb, bb_err = _two_product(b, b)
    det = (ad - bb) + (ad_err - bb_err)  # ad - bb is exact here (Sterbenz: they are close)
    ratio = p2 / scale
    return det * ratio * ratio


@njit(cache=True)
def _ellipse_map_unchecked(s):  # pragma: no cover - jitted
    n = s.shape[0]
    e = np.zeros((n, 2, 2))
    for i in range(n):
        # Scale to unit size first so that det does not underflow for tiny ellipses.
        scale = max(abs(s[i, 0, 0]), abs(s[i, 1, 1]))
        if scale == 0.0:
            continue  # S = 0 (PSD with zero diagonal): E = 0
        a = s[i, 0, 0] / scale
        b = s[i, 0, 1] / scale
        d = s[i, 1, 1] / scale
        det = a * d - b * b
        if det < _NEEDLE_RATIO * a * d:
            # A needle (S singular up to rounding): a d - b^2 cancels, and its rounding error
            # (~eps) would widen the needle to ~sqrt(eps) of its length. Recompute det exactly
            # enough from the unrounded entries, scaled by a power of two.
            det = _needle_det(s[i, 0, 0], s[i, 0, 1], s[i, 1, 1], scale)
        root_det = math.sqrt(det) if det > 0.0 else 0.0
        inv = math.sqrt(scale) / math.sqrt(a + d + 2.0 * root_det)  # a + d >= 1
        e[i, 0, 0] = (a + root_det) * inv
        e[i, 1, 1] = (d + root_det) * inv
        e[i, 0, 1] = b * inv
        e[i, 1, 0] = b * inv  # exact symmetry
    return e


# --- bias and errors ---------------------------------------------------------------------


def bias_estimate(wind, fraction: float = 0.01) -> np.ndarray:
    """Bias estimate ``b_hat = fraction * v_d`` (4.70).

    Args:
        wind: (n, 2) v_d. fraction: finite float.
    Returns:
        (n, 2).
    """
    v = as_points(wind, "wind")
    f = float(fraction)
    if not math.isfinite(f):
        raise ValueError(f"fraction must be finite, got {f}")
    return f * v


def _unit_disc(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 2) points uniform in the unit disc, from one (n, 2) draw of rng.random."""
    return disc_from_uniforms(rng.random((n, 2)))


def _check_rng(rng):
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")


def draw_bias_directions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Points beta uniform in the unit disc, drawn once per episode (the bias part of xi).

    Args:
        rng: the env's generator. n: number of agents, >= 0.
    Returns:
        (n, 2), each ``||beta|| <= 1``.
    """
    _check_rng(rng)
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
        raise ValueError(f"n must be an int >= 0, got {n!r}")
    return _unit_disc(rng, int(n))


def sample_measurement_errors(
    rng: np.random.Generator,
    S,
    mode: str = "uniform",
    *,
    bias_directions=None,
    mix: float = 0.5,
    toward=None,
    validate: bool = True,
) -> np.ndarray:
    """Estimation errors ``xi = v_hat - v_d`` (4.7), (4.11), always inside eps (4.8).

    * ``"uniform"``: ``xi = E (mix beta + (1 - mix) eta_t)`` with beta = ``bias_directions``
      (fixed per episode, :func:`draw_bias_directions`) and eta_t uniform in the unit disc,
      drawn from ``rng`` on each call. The combination lies in the unit disc, so xi is in
      eps; xi is not uniformly distributed on eps (the name says eta is uniform).
    * ``"boundary"``: as uniform, then the unit-disc point is scaled onto the unit circle,
      so xi lies on the edge of eps (if the combination is exactly 0: beta's direction,
      or (1, 0) when beta is 0 too).
    * ``"adversarial"``: ``xi = -S g / sqrt(g^T S g)`` with g = ``toward`` (unit direction
      from each agent to its nearest other agent, :func:`nearest_other_directions`). As
      ``v = v_pref - xi`` (4.14), this maximises the drift ``-xi . g`` toward the neighbour
      over eps (its value is ``h(g)``); 0 where ``g = 0`` or ``g^T S g = 0``. Does not use
      ``rng`` or ``bias_directions``.

    Args:
        rng: numpy Generator (unused in adversarial mode).
        S: (n, 2, 2) shape matrices, e.g. from :func:`uncertainty_ellipses`.
        mode: one of ``ERROR_MODES``.
        bias_directions: (n, 2) points of the unit disc; required for uniform and boundary.
        mix: lam in [0, 1], weight of the bias part.
        toward: (n, 2); required for adversarial.
        validate: False skips every check, for callers that validated already: S must then
            be a C-contiguous float64 (n, 2, 2) array of shape matrices, mode one of
            ``ERROR_MODES``, ``toward`` (adversarial) or ``bias_directions`` (otherwise) a
            C-contiguous float64 (n, 2) array and mix a float in [0, 1]. The result and the
            draws from ``rng`` are the same as with the checks.
    Returns:
        (n, 2) xi.
    """
    if not validate:
        if mode == "adversarial":
            return adversarial_unchecked(S, toward)
        return _sample_unchecked(rng, S, mode, bias_directions, mix)
    s = _shape_matrices(S)
    n = s.shape[0]
    if mode not in ERROR_MODES:
        raise ValueError(f"mode must be one of {ERROR_MODES}, got {mode!r}")
    if mode == "adversarial":
        if toward is None:
            raise ValueError("mode='adversarial' needs toward (n, 2), got None")
        g = as_points(toward, "toward")
        if g.shape[0] != n:
            raise ValueError(f"toward must have shape ({n}, 2), got shape {g.shape}")
        return adversarial_unchecked(s, g)
    _check_rng(rng)
    if bias_directions is None:
        raise ValueError(f"mode={mode!r} needs bias_directions (n, 2) from draw_bias_directions, got None")
    beta = as_points(bias_directions, "bias_directions")
    if beta.shape[0] != n:
        raise ValueError(f"bias_directions must have shape ({n}, 2), got shape {beta.shape}")
    norms = np.hypot(beta[:, 0], beta[:, 1])
    if np.any(norms > 1.0 + 1e-12):
        raise ValueError(f"bias_directions must lie in the unit disc, got a norm of {norms.max():.6g}")
    mix = float(mix)
    if not 0.0 <= mix <= 1.0:
        raise ValueError(f"mix must be in [0, 1], got {mix}")
    return _sample_unchecked(rng, s, mode, beta, mix)


def _sample_unchecked(rng, s, mode, beta, mix):
    """Uniform or boundary mode on valid input; eta_t is drawn here from rng."""
    return combine_errors(s, beta, rng.random((s.shape[0], 2)), mix, mode == "boundary")


@njit(cache=True)
def combine_errors(s, beta, uniforms, mix, boundary):  # pragma: no cover - jitted
    """xi = E(S) z, z = mix beta + (1 - mix) eta (eta from the uniforms), on the circle if boundary."""
    e = _ellipse_map_unchecked(s)
    eta = disc_from_uniforms(uniforms)
    n = s.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        zx = mix * beta[i, 0] + (1.0 - mix) * eta[i, 0]
        zy = mix * beta[i, 1] + (1.0 - mix) * eta[i, 1]
        r = math.hypot(zx, zy)
        if boundary:
            if r == 0.0:
                rb = math.hypot(beta[i, 0], beta[i, 1])
                if rb > 0.0:
                    zx, zy = beta[i, 0] / rb, beta[i, 1] / rb
                else:
                    zx, zy = 1.0, 0.0
            else:
                zx, zy = zx / r, zy / r
        elif r > 1.0:  # round-off just outside the unit disc
            zx, zy = zx / r, zy / r
        out[i, 0] = e[i, 0, 0] * zx + e[i, 0, 1] * zy
        out[i, 1] = e[i, 1, 0] * zx + e[i, 1, 1] * zy
    return out


@njit(cache=True)
def adversarial_unchecked(s, g):  # pragma: no cover - jitted
    """xi = -S g / sqrt(g^T S g), 0 where g^T S g = 0.

    For a needle (S singular up to rounding) g^T S g cancels where g is nearly across it, and
    S g / h left the ellipse by up to several semi-axes; there the same point is taken as
    -E (E g) / ||E g||, E = sqrt(S), which lies on the ellipse to rounding.
    """
    n = s.shape[0]
    out = np.zeros((n, 2))
    for i in range(n):
        # Work on S / 4^k, near unit size, and multiply the result by 2^k: exact (the same bits)
        # for normal numbers, and tiny (subnormal) or huge ellipses keep their precision.
        scale = max(abs(s[i, 0, 0]), abs(s[i, 1, 1]))
        if scale == 0.0:
            continue  # S = 0: xi = 0
        half = math.frexp(scale)[1] // 2
        root = math.ldexp(1.0, half)
        s00 = math.ldexp(s[i, 0, 0], -2 * half)  # ldexp: 4^-k itself may not be representable
        s01 = math.ldexp(s[i, 0, 1], -2 * half)
        s10 = math.ldexp(s[i, 1, 0], -2 * half)
        s11 = math.ldexp(s[i, 1, 1], -2 * half)
        sgx = s00 * g[i, 0] + s01 * g[i, 1]
        sgy = s10 * g[i, 0] + s11 * g[i, 1]
        h_sq = g[i, 0] * sgx + g[i, 1] * sgy
        diag = s00 * s11
        if diag - s01 * s01 < _NEEDLE_RATIO * diag:  # a needle
            e = _ellipse_map_unchecked(s[i : i + 1])[0]
            zx = e[0, 0] * g[i, 0] + e[0, 1] * g[i, 1]
            zy = e[1, 0] * g[i, 0] + e[1, 1] * g[i, 1]
            z = math.hypot(zx, zy)
            if z > 0.0:
                out[i, 0] = -(e[0, 0] * zx + e[0, 1] * zy) / z
                out[i, 1] = -(e[1, 0] * zx + e[1, 1] * zy) / z
        elif h_sq > 0.0:
            inv_h = 1.0 / math.sqrt(h_sq)
            out[i, 0] = -sgx * inv_h * root
            out[i, 1] = -sgy * inv_h * root
    return out


def measured_wind(true_wind, xi, b_hat) -> np.ndarray:
    """The raw measurement ``v_meas = v_d + b + e = v_d + b_hat + xi`` (4.2)-(4.6).

    With ``xi = (b - b_hat) + e`` (4.7), ``b + e = b_hat + xi``. The env should form the
    estimate as ``v_hat = v_d + xi`` (:func:`wind_estimate`, (4.10)), not as
    ``v_meas - b_hat``, so that ``v_hat - v_d`` is exactly the sampled xi.

    Args:
        true_wind: (n, 2) v_d. xi: (n, 2). b_hat: (n, 2).
    Returns:
        (n, 2) v_meas.
    """
    v = as_points(true_wind, "true_wind")
    x = as_points(xi, "xi")
    b = as_points(b_hat, "b_hat")
    if x.shape != v.shape or b.shape != v.shape:
        raise ValueError(f"xi and b_hat must have shape {v.shape}, got shapes {x.shape} and {b.shape}")
    return v + b + x


def wind_estimate(true_wind, xi) -> np.ndarray:
    """The estimate ``v_hat = v_d + xi`` (4.10).

    Args:
        true_wind: (n, 2) v_d. xi: (n, 2).
    Returns:
        (n, 2) v_hat.
    """
    v = as_points(true_wind, "true_wind")
    x = as_points(xi, "xi")
    if x.shape != v.shape:
        raise ValueError(f"xi must have shape {v.shape}, got shape {x.shape}")
    return v + x


def nearest_other_directions(positions, *, validate: bool = True) -> np.ndarray:
    """Unit vector from each agent to its nearest other agent (all swarms).

    Args:
        positions: (n, 2).
        validate: False skips the checks: ``positions`` must then be a C-contiguous float64
            (n, 2) array of finite values.
    Returns:
        (n, 2); zeros for an agent with no other agent (n = 1) or whose nearest other agent
        is at the same point. Ties go to the lower index.
    """
    if not validate:
        return nearest_other_unchecked(positions)
    p = as_points(positions, "positions")
    return nearest_other_unchecked(p)


@njit(cache=True)
def nearest_other_unchecked(p):  # pragma: no cover - jitted
    n = p.shape[0]
    out = np.zeros((n, 2))
    for i in range(n):
        best = np.inf
        bx = 0.0
        by = 0.0
        for j in range(n):
            if j == i:
                continue
            dx = p[j, 0] - p[i, 0]
            dy = p[j, 1] - p[i, 1]
            d_sq = dx * dx + dy * dy
            if d_sq < best:
                best = d_sq
                bx = dx
                by = dy
        if 0.0 < best < np.inf:
            inv = 1.0 / math.sqrt(best)
            out[i, 0] = bx * inv
            out[i, 1] = by * inv
    return out
