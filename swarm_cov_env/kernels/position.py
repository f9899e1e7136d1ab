"""Position estimates: the measurement model of :class:`~swarm_cov_env.config.PositionErrorConfig`.

Beyond the thesis, whose theorems assume exact positions. Each agent knows only an estimate
``x_hat = P_Q(x + zeta)`` of its position, with ``||zeta|| <= rho`` (its swarm's bound) and
``P_Q`` the nearest point of the convex area Q. The projection can only bring the estimate
closer to the true position (``x`` is in Q and ``P_Q`` is non-expansive), so
``||x_hat - x|| <= rho`` always holds. What the shield guarantees with these estimates is in
``docs/safety.md`` (section 8).

Pure functions on arrays; randomness comes in as the caller's ``np.random.Generator``.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_cov_env.geometry import convex_polygon_halfplanes, onto_convex_polygon
from swarm_cov_env.kernels.wind import nearest_other_directions, sample_measurement_errors

__all__ = ["wind_lipschitz", "disc_shape_matrices", "sample_position_errors", "estimate_positions"]

#: The thesis field (Example 4.1) is ``(0.05 (x + y) + 0.1) e`` with a fixed unit e, so
#: ``v_d(x) - v_d(y) = 0.05 ((x - y) . (1, 1)) e``, whose norm is at most
#: ``0.05 sqrt(2) ||x - y||`` (equality for ``x - y`` along (1, 1)).
THESIS_WIND_LIPSCHITZ = 0.05 * math.sqrt(2.0)


def wind_lipschitz(wind, declared: float | None = None) -> float:
    """L with ``||v_d(x, t) - v_d(y, t)|| <= L ||x - y||`` for a :class:`~swarm_cov_env.config.WindConfig`.

    ``declared`` (``PositionErrorConfig.wind_lipschitz``) wins when given. Built-in fields:
    ``"none"`` and ``"uniform"`` 0, ``"thesis"`` :data:`THESIS_WIND_LIPSCHITZ`. A callable
    field without a declared constant gives ``inf`` (no bound is known).
    """
    if declared is not None:
        return float(declared)
    if callable(wind.field):
        return math.inf
    return THESIS_WIND_LIPSCHITZ if wind.field == "thesis" else 0.0


def disc_shape_matrices(rho) -> np.ndarray:
    """(n, 2, 2) shape matrices ``rho_i^2 I`` of the discs ``||zeta|| <= rho_i``."""
    rho = np.asarray(rho, dtype=np.float64).reshape(-1)
    S = np.zeros((rho.size, 2, 2))
    S[:, 0, 0] = S[:, 1, 1] = rho * rho
    return S


def sample_position_errors(rng, positions, rho, mode, *, bias_directions, mix) -> np.ndarray:
    """zeta (n, 2), ``||zeta_i|| <= rho_i``, drawn as the wind error is.

    ``"uniform"`` and ``"boundary"`` draw one (n, 2) block from ``rng``
    (:func:`swarm_cov_env.kernels.wind.sample_measurement_errors` on the discs); ``"adversarial"``
    draws nothing: ``zeta_i = -rho_i g_i`` with g_i the unit direction from agent i's TRUE
    position to its nearest other agent, so the true position lies rho_i toward that agent
    from the estimate.
    """
    S = disc_shape_matrices(rho)
    toward = nearest_other_directions(positions, validate=False) if mode == "adversarial" else None
    return sample_measurement_errors(
        rng, S, mode, bias_directions=bias_directions, mix=mix, toward=toward, validate=False
    )


def estimate_positions(positions, errors, area, halfplanes=None) -> np.ndarray:
    """``P_Q(x + zeta)`` (n, 2): the estimates, projected onto the convex area (counter-clockwise
    (k, 2) vertices; ``halfplanes`` its ``(normals, offsets)`` if the caller has them); rows
    already inside are unchanged."""
    est = positions + errors
    normals, offsets = convex_polygon_halfplanes(area) if halfplanes is None else halfplanes
    onto_convex_polygon(est, area, normals, offsets)
    return est
