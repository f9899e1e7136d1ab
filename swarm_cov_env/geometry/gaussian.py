"""Exact moments of a Gaussian over a convex polygon (beyond the thesis: its non-uniform densities).

The mass (2.5), first moment (2.6) and polar second moment (2.3) of ``N(mu, Sigma)`` over a
polygon, in closed form up to Owen's T function, by the divergence theorem on the polygon
whitened by ``Sigma``'s Cholesky factor (``z = R (q - mu)``, ``R^T R = Sigma^-1``; the density
is then the standard normal phi(z) and the polygon stays a polygon):

* mass: phi = div F for the radial field ``F(z) = z (1 - exp(-|z|^2 / 2)) / (2 pi |z|^2)``, so the
  mass is a sum over the edges of the Gaussian's integral over the triangle (0, a, b), each
  ``(theta_b - theta_a) / (2 pi) - (T(d, t_b / d) - T(d, t_a / d))`` (d: the edge line's signed
  distance from 0, t: the position along it), T Owen's function;
* first moment: ``grad phi = -z phi``, so ``int z phi = -sum_e n_e int_e phi ds``, each edge's a
  difference of erf;
* second moments: ``d/dz_j (z_i phi) = delta_ij phi - z_i z_j phi``, so ``int z_i z_j phi =
  delta_ij mass - sum_e n_j int_e z_i phi ds``, each edge's erf and exp terms.

Edges whose line lies more than 8.6 standard deviations from the mean contribute nothing but
their angle (every neglected term is below 1e-16 of the Gaussian's mass). Owen's T is computed
for ``0 <= a <= 1`` by Gauss-Legendre quadrature of its smooth integrand (its
singularities sit at x = +-i, so the rule converges to round-off; 6 to 12 nodes by the
interval's width) and for ``a > 1`` by
``T(h, a) = (Phi(h) Q(ah) + Phi(ah) Q(h)) / 2 - T(ah, 1 / a)``. ``tests/geometry/test_gaussian.py``
checks T against scipy's ``owens_t`` and the moments against a high-order quadrature and
brute force. Hand-written because no library computes these moments, and the world step needs
them fast: a handful of transcendental functions per edge near the mean instead of the
quadrature's 400 density evaluations per triangle.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["owens_t", "gaussian_polygon_moments", "mixture_polygon_moments"]

def _rules(counts):
    """Gauss-Legendre rules of ``counts`` nodes, zero-padded into (len(counts), max) arrays."""
    nodes, weights = np.zeros((len(counts), max(counts))), np.zeros((len(counts), max(counts)))
    for k, n in enumerate(counts):
        nodes[k, :n], weights[k, :n] = np.polynomial.legendre.leggauss(n)
    return np.array(counts, dtype=np.int64), nodes, weights


# The rule for T(h, hi) - T(h, lo) on [lo, hi] within [0, 1], by the interval's half-width: each
# reaches round-off for every h of interest (measured against scipy.special.owens_t on 200,000
# random (h, lo, hi), 0 <= h <= 8.6: at most 8e-17 absolute; up to a half-width of 0.1 six nodes,
# 0.2 eight, 0.3 ten, 0.5 twelve, where eight would leave 3e-12).
_HALF_WIDTHS = np.array([0.1, 0.2, 0.3])
_GL_COUNTS, _GL_NODES, _GL_WEIGHTS = _rules((6, 8, 10, 12))
#: Beyond this many standard deviations from the mean an edge's Gaussian terms are below 1e-16.
_FAR = 8.6
_TWO_PI = 2.0 * math.pi
_SQRT_HALF = math.sqrt(0.5)
_SQRT_HALF_PI = math.sqrt(0.5 * math.pi)


@njit(cache=True)
def _t_between(h, lo, hi):  # pragma: no cover - jitted
    """``T(h, hi) - T(h, lo)`` for h >= 0, 0 <= lo <= hi <= 1: Gauss-Legendre on [lo, hi]."""
    if h > _FAR or hi == lo:
        return 0.0
    hh = -0.5 * h * h
    half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
    rule = 0
    while rule < _HALF_WIDTHS.shape[0] and half > _HALF_WIDTHS[rule]:
        rule += 1
    s = 0.0
    for k in range(_GL_COUNTS[rule]):
        x = mid + half * _GL_NODES[rule, k]
        q = 1.0 + x * x
        s += _GL_WEIGHTS[rule, k] * math.exp(hh * q) / q
    return s * half / _TWO_PI


@njit(cache=True)
def _t_unit(h, a):  # pragma: no cover - jitted
    """Owen's T(h, a) for h >= 0, 0 <= a <= 1."""
    return _t_between(h, 0.0, a)


@njit(cache=True)
def _t_difference(h, a1, a2):  # pragma: no cover - jitted
    """``T(h, a2) - T(h, a1)`` for h >= 0: one quadrature where both lie on one side of 0 within
    [-1, 1], else the two values."""
    if a1 >= 0.0 and a2 >= 0.0 and a1 <= 1.0 and a2 <= 1.0:
        return _t_between(h, a1, a2) if a1 <= a2 else -_t_between(h, a2, a1)
    if a1 <= 0.0 and a2 <= 0.0 and a1 >= -1.0 and a2 >= -1.0:
        return -_t_between(h, -a1, -a2) if -a1 <= -a2 else _t_between(h, -a2, -a1)
    return owens_t(h, a2) - owens_t(h, a1)


@njit(cache=True)
def owens_t(h, a):  # pragma: no cover - jitted
    """Owen's T function ``T(h, a) = (1 / 2 pi) int_0^a exp(-h^2 (1 + x^2) / 2) / (1 + x^2) dx``
    (even in h, odd in a), to about 1e-16 absolute."""
    h = abs(h)
    sign = 1.0 if a >= 0.0 else -1.0
    a = abs(a)
    if a <= 1.0:
        return sign * _t_unit(h, a)
    ah = a * h
    q_h = 0.5 * math.erfc(h * _SQRT_HALF)
    q_ah = 0.5 * math.erfc(ah * _SQRT_HALF)
    return sign * (0.5 * ((1.0 - q_h) * q_ah + (1.0 - q_ah) * q_h) - _t_unit(ah, 1.0 / a))


@njit(cache=True)
def gaussian_polygon_moments(buf, cnt, dx, dy, p00, p01, p11):  # pragma: no cover - jitted
    """Moments of the normal density ``N(delta, P^-1)`` over the counter-clockwise polygon
    ``buf[:cnt]`` about the origin: (mass, first moment x, y, polar second moment
    ``int |q|^2 N``). ``delta = (dx, dy)``; the precision ``P = [[p00, p01], [p01, p11]]``.

    In whitened coordinates ``z = R (q - delta)`` (``R = [[r11, r12], [0, r22]]``,
    ``R^T R = P``) the standard normal's mass m0, ``M1 = int z phi`` and ``M2 = int z z^T phi``
    are sums over the edges (the module docstring); then ``q = A z + delta`` with ``A = R^-1``.
    """
    r11 = math.sqrt(p00)
    r12 = p01 / r11
    r22 = math.sqrt(p11 - r12 * r12)
    m0 = m1x = m1y = m2xx = m2xy = m2yx = m2yy = 0.0
    near = False  # some edge within _FAR of the mean
    qx, qy = buf[cnt - 1, 0] - dx, buf[cnt - 1, 1] - dy
    ax, ay = r11 * qx + r12 * qy, r22 * qy
    for k in range(cnt):
        qx, qy = buf[k, 0] - dx, buf[k, 1] - dy
        bx, by = r11 * qx + r12 * qy, r22 * qy
        ex, ey = bx - ax, by - ay
        length = math.sqrt(ex * ex + ey * ey)
        if length > 0.0:
            ux, uy = ex / length, ey / length
            nx, ny = uy, -ux  # outward for a counter-clockwise polygon
            d = nx * ax + ny * ay
            ta = ux * ax + uy * ay
            tb = ta + length
            D = abs(d)
            if D >= 1e-300:  # else the triangle (0, a, b) is flat: no mass (the edge's other terms stay)
                sign = 1.0 if d > 0.0 else -1.0
                m0 += sign * math.atan2(D * length, D * D + ta * tb) / _TWO_PI  # the angle (0, a, b) subtends
                if D <= _FAR:
                    m0 -= sign * _t_difference(D, ta / D, tb / D)
            if D <= _FAR:  # beyond, the edge's Gaussian terms are below 1e-16
                near = True
                g = math.exp(-0.5 * d * d) / _TWO_PI
                g0 = g * _SQRT_HALF_PI * (math.erf(tb * _SQRT_HALF) - math.erf(ta * _SQRT_HALF))  # int_e phi
                g1 = g * (math.exp(-0.5 * ta * ta) - math.exp(-0.5 * tb * tb))  # int_e t phi
                m1x -= nx * g0
                m1y -= ny * g0
                wx, wy = d * g0 * nx + g1 * ux, d * g0 * ny + g1 * uy  # int_e z phi
                m2xx -= wx * nx
                m2xy -= wx * ny
                m2yx -= wy * nx
                m2yy -= wy * ny
        ax, ay = bx, by
    if not near:  # all of the Gaussian inside the polygon, or none of it: the angles sum to 1 or 0
        m0 = 1.0 if m0 > 0.5 else 0.0
    m0 = max(m0, 0.0)
    m2xx += m0
    m2yy += m0
    a11, a12, a22 = 1.0 / r11, -r12 / (r11 * r22), 1.0 / r22
    fx = a11 * m1x + a12 * m1y
    fy = a22 * m1y
    # tr(A^T A M2) with A^T A = [[a11^2, a11 a12], [a11 a12, a12^2 + a22^2]].
    trace = a11 * a11 * m2xx + a11 * a12 * (m2xy + m2yx) + (a12 * a12 + a22 * a22) * m2yy
    second = trace + 2.0 * (dx * fx + dy * fy) + (dx * dx + dy * dy) * m0
    return m0, fx + dx * m0, fy + dy * m0, second


@njit(cache=True)
def mixture_polygon_moments(buf, cnt, px, py, means, precisions, scales):  # pragma: no cover - jitted
    """(mass, first moment x, y, polar second moment) about ``p`` of the mixture's Gaussian
    components ``sum_c w_c N(mu_c, Sigma_c)`` over the polygon ``buf[:cnt]`` (its vertices
    relative to p), with the mixture as :class:`~swarm_cov_env.geometry.GaussianMixtureDensity`
    stores it: ``precisions`` (c, 3) = (P00, P01, P11), ``scales`` = w_c / (2 pi sqrt(det
    Sigma_c)). The floor ``base`` is the polygon's own moments times base (the caller's)."""
    mass = sx = sy = s2 = 0.0
    for c in range(means.shape[0]):
        p00, p01, p11 = precisions[c, 0], precisions[c, 1], precisions[c, 2]
        weight = scales[c] * _TWO_PI / math.sqrt(p00 * p11 - p01 * p01)  # w_c
        if weight == 0.0:
            continue
        m0, fx, fy, f2 = gaussian_polygon_moments(buf, cnt, means[c, 0] - px, means[c, 1] - py, p00, p01, p11)
        mass += weight * m0
        sx += weight * fx
        sy += weight * fy
        s2 += weight * f2
    return mass, sx, sy, s2
