"""Density functions phi(q) on the area (section 2.3, (2.2)-(2.6)).

The thesis uses phi = 1 (:class:`UniformDensity`). :class:`GaussianMixtureDensity` goes
beyond the thesis (its future-work item: priority regions); with ``velocities`` its means move
(a moving target, a drifting plume), and the env's cells, coverage cost, rewards and
observations follow the density at each step's time (:meth:`GaussianMixtureDensity.at`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["UniformDensity", "GaussianMixtureDensity"]


@dataclass(frozen=True)
class UniformDensity:
    """phi(q) = 1 on the area, the thesis's density."""

    def evaluate(self, points) -> np.ndarray:
        """Args: points (m, 2). Returns: (m,) ones."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points must have shape (m, 2), got shape {p.shape}")
        return np.ones(p.shape[0])


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class GaussianMixtureDensity:
    """phi(q) = base + sum_c w_c N(q; mu_c, Sigma_c). Beyond the thesis.

    Args:
        weights: (c,) >= 0, c >= 1. Each w_c multiplies a normalised Gaussian, so it is the
            mass that component would put on the whole plane.
        means: (c, 2) mu_c.
        covariances: (c, 2, 2) symmetric positive definite Sigma_c.
        base: constant floor >= 0 added everywhere.
        velocities: (c, 2) or None (static, the default). Given, each mean moves at its
            velocity, mu_c(t + dt) = mu_c(t) + dt v_c per env step, and bounces off the area's
            edges (the mean is reflected back across the edge it crossed, its velocity with
            it), so the means stay inside the area; the covariances and weights stay fixed.
            The means given are those at t = 0 and must lie inside the area (checked by the
            env's config).
    Not all of weights and base may be zero. The arrays are stored read-only; equality and
    hashing compare values, so a config holding a density stays comparable.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    base: float = 0.0
    velocities: np.ndarray | None = None
    # Derived, for the jitted quadrature: precision (c, 3) = (P00, P01, P11), and the
    # normalisation w_c / (2 pi sqrt(det Sigma_c)).
    _precisions: np.ndarray = field(init=False, repr=False, compare=False)
    _scales: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        w = np.asarray(self.weights, dtype=np.float64)
        mu = np.asarray(self.means, dtype=np.float64)
        cov = np.asarray(self.covariances, dtype=np.float64)
        if w.ndim != 1 or w.shape[0] < 1:
            raise ValueError(f"weights must have shape (c,) with c >= 1, got shape {w.shape}")
        c = w.shape[0]
        if mu.shape != (c, 2):
            raise ValueError(f"means must have shape ({c}, 2), got shape {mu.shape}")
        if cov.shape != (c, 2, 2):
            raise ValueError(f"covariances must have shape ({c}, 2, 2), got shape {cov.shape}")
        for nm, a in (("weights", w), ("means", mu), ("covariances", cov)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{nm} must be finite, got NaN or inf in {nm}")
        if np.any(w < 0.0):
            raise ValueError(f"weights must be >= 0, got {w.tolist()}")
        try:
            base = float(self.base)
        except (TypeError, ValueError):
            raise ValueError(f"base must be a float >= 0, got {self.base!r}") from None
        if not math.isfinite(base) or base < 0.0:
            raise ValueError(f"base must be a finite float >= 0, got {base}")
        if base == 0.0 and not np.any(w > 0.0):
            raise ValueError("weights and base are all zero, expected a density that is not identically zero")
        scale = np.max(np.abs(cov), axis=(1, 2))
        asym = np.abs(cov[:, 0, 1] - cov[:, 1, 0])
        if np.any(asym > 1e-12 * scale):
            i = int(np.argmax(asym > 1e-12 * scale))
            raise ValueError(f"covariances[{i}] must be symmetric, got {cov[i].tolist()}")
        a, b, d = cov[:, 0, 0], 0.5 * (cov[:, 0, 1] + cov[:, 1, 0]), cov[:, 1, 1]
        det = a * d - b * b
        bad = ~((a > 0.0) & (det > 1e-14 * scale * scale))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(
                f"covariances[{i}] must be positive definite, got {cov[i].tolist()} (determinant {det[i]:.3g})"
            )
        object.__setattr__(self, "weights", _readonly(w))
        object.__setattr__(self, "means", _readonly(mu))
        sym = cov.copy()
        sym[:, 0, 1] = sym[:, 1, 0] = b
        object.__setattr__(self, "covariances", _readonly(sym))
        object.__setattr__(self, "base", base)
        if self.velocities is not None:
            v = np.asarray(self.velocities, dtype=np.float64)
            if v.shape != (c, 2):
                raise ValueError(f"velocities must have shape ({c}, 2) (one per component) or be None, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"velocities must be finite, got {v.tolist()}")
            object.__setattr__(self, "velocities", _readonly(v))
        prec = np.stack([d / det, -b / det, a / det], axis=1)
        object.__setattr__(self, "_precisions", _readonly(prec))
        object.__setattr__(self, "_scales", _readonly(w / (2.0 * math.pi * np.sqrt(det))))

    @property
    def moving(self) -> bool:
        """Whether the means move (``velocities`` given and not all zero)."""
        return self.velocities is not None and bool(np.any(self.velocities != 0.0))

    def at(self, means) -> "GaussianMixtureDensity":
        """This density with its means at ``means`` (c, 2) (the env's ``density_means`` at a
        time: ``env.unwrapped.density_now``); the same weights, covariances and base, no motion."""
        return GaussianMixtureDensity(self.weights, means, self.covariances, self.base)

    @property
    def precisions(self) -> np.ndarray:
        """(c, 3) read-only: each component's inverse covariance as (p_xx, p_xy, p_yy)."""
        return self._precisions

    @property
    def scales(self) -> np.ndarray:
        """(c,) read-only: each component's weight over ``2 pi sqrt(det covariance)``."""
        return self._scales

    def evaluate(self, points) -> np.ndarray:
        """phi at each point.

        Args:
            points: (m, 2).
        Returns:
            (m,) float64 >= 0.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points must have shape (m, 2), got shape {p.shape}")
        d = p[:, None, :] - self.means[None, :, :]  # (m, c, 2)
        pr = self._precisions
        quad = pr[:, 0] * d[..., 0] ** 2 + 2.0 * pr[:, 1] * d[..., 0] * d[..., 1] + pr[:, 2] * d[..., 1] ** 2
        return self.base + np.exp(-0.5 * quad) @ self._scales

    def _key(self):
        return (
            self.weights.tobytes(),
            self.means.tobytes(),
            self.covariances.tobytes(),
            self.weights.shape,
            self.base,
            None if self.velocities is None else self.velocities.tobytes(),
        )

    def __eq__(self, other):
        if not isinstance(other, GaussianMixtureDensity):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self):
        return hash(self._key())
