"""The coverage velocity law, shared by the reference policy and the shield (thesis 2.3-2.4, 3.5, 4.2).

One function computes what an agent running the thesis's controller commands, so that
:class:`~swarm_cov_env.core.policies.LloydPolicy` (what an agent does) and
``OrcaShield(others="model")`` (what the others assume it does, Algorithm 1 line 10 and
Algorithm 2 line 11) can never drift apart.
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import njit

__all__ = ["coverage_gains", "preferred_velocities", "clip_to_disc", "coverage_commands", "shielded_commands", "shielded_commands_into"]


def coverage_gains(masses, lloyd_gains, coverage_weights, energy_weights, *, energy_efficient: bool = True):
    """Per-agent gain k of the coverage law.

    Args:
        masses: (n,) cell masses M_V (2.5).
        lloyd_gains: (n,) k of plain Lloyd (2.9) (thesis default sqrt(s / r_e), (3.41)).
        coverage_weights, energy_weights: (n,) s and r_e of (2.10).
        energy_efficient: use k = M_V sqrt(s / r_e) (2.14) instead of the plain gain.
    Returns:
        (n,) gains k.
    """
    if energy_efficient:
        return np.asarray(masses) * np.sqrt(np.asarray(coverage_weights) / np.asarray(energy_weights))  # (2.14)
    return np.asarray(lloyd_gains, dtype=float)


def preferred_velocities(centroid_offsets, gains):
    """v_pref = k (CM_V - x): Lloyd (2.9), or (2.13) with the gain of (2.14).

    Args:
        centroid_offsets: (n, 2) CM_V - x.
        gains: (n,) k.
    Returns:
        (n, 2) preferred velocities.
    """
    return np.asarray(gains)[:, None] * np.asarray(centroid_offsets)  # (2.9), (2.13)


def clip_to_disc(vectors, limits):
    """Scale each row radially onto the disc ``||v|| <= limit`` when it lies outside.

    Args:
        vectors: (n, 2).
        limits: (n,) radii, > 0.
    Returns:
        (clipped (n, 2), was_clipped (n,) bool). Rows inside their disc are returned unchanged,
        bit for bit.
    """
    return clip_rows_to_disc(np.asarray(vectors, dtype=np.float64), np.asarray(limits, dtype=np.float64))


@njit(cache=True)
def clip_rows_to_disc(vectors, limits):
    n = vectors.shape[0]
    clipped = vectors.copy()
    outside = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        norm_sq = vectors[i, 0] * vectors[i, 0] + vectors[i, 1] * vectors[i, 1]
        if norm_sq > limits[i] * limits[i]:
            if np.isinf(norm_sq):  # a finite row above ~1.3e154: the square overflows, so
                big = max(abs(vectors[i, 0]), abs(vectors[i, 1]))  # scale it down first
                a, b = vectors[i, 0] / big, vectors[i, 1] / big
                scale = (limits[i] / big) / np.sqrt(a * a + b * b)
            else:
                scale = limits[i] / np.sqrt(norm_sq)
            clipped[i, 0] = vectors[i, 0] * scale
            clipped[i, 1] = vectors[i, 1] * scale
            outside[i] = True
    return clipped, outside


@njit(cache=True)
def shielded_commands(u_prop, v_prop, v_new, v_hat):  # pragma: no cover - jitted
    """The shield's commands (thesis Algorithm 2, line 23): ``u = v_new - v_hat`` for every agent
    whose velocity the shield changed (``v_new != v_prop``), the proposal ``u_prop`` itself for
    the others.

    Args:
        u_prop: (n, 2) the proposed commands (on the actuator disc).
        v_prop: (n, 2) their ground velocities ``u_prop + v_hat``.
        v_new: (n, 2) the shield's velocities.
        v_hat: (n, 2) the wind estimates.
    Returns:
        (u (n, 2), changed (n,) bool, correction (n,) ``||u - u_prop||``), from one compiled
        pass (:func:`shielded_commands_into`, which the batched worlds call with their own
        output rows).
    """
    n = u_prop.shape[0]
    u = np.empty((n, 2))
    changed = np.empty(n, dtype=np.bool_)
    correction = np.empty(n)
    shielded_commands_into(u_prop, v_prop, v_new, v_hat, u, changed, correction)
    return u, changed, correction


@njit(cache=True)
def shielded_commands_into(u_prop, v_prop, v_new, v_hat, u, changed, correction):  # pragma: no cover - jitted
    """:func:`shielded_commands` written into ``u`` (n, 2), ``changed`` (n,) and ``correction``
    (n,)."""
    for i in range(u_prop.shape[0]):
        changed[i] = v_new[i, 0] != v_prop[i, 0] or v_new[i, 1] != v_prop[i, 1]
        if changed[i]:
            u[i, 0] = v_new[i, 0] - v_hat[i, 0]
            u[i, 1] = v_new[i, 1] - v_hat[i, 1]
        else:
            u[i, 0] = u_prop[i, 0]
            u[i, 1] = u_prop[i, 1]
        dx = u[i, 0] - u_prop[i, 0]
        dy = u[i, 1] - u_prop[i, 1]
        correction[i] = np.sqrt(dx * dx + dy * dy)


def coverage_commands(centroid_offsets, gains, wind_estimates, max_thrusts):
    """The control input of the thesis controller: u = v_pref - v_hat (4.12), within ||u|| <= u_max.

    Args:
        centroid_offsets: (n, 2) CM_V - x.
        gains: (n,) k.
        wind_estimates: (n, 2) v_hat (4.4).
        max_thrusts: (n,) u_max (assumption 7).
    Returns:
        (n, 2) commands u. A command the actuator cannot give is scaled back onto its disc.
    """
    v_pref = preferred_velocities(centroid_offsets, gains)
    commands, _ = clip_to_disc(v_pref - np.asarray(wind_estimates), max_thrusts)  # (4.12)
    return commands


def observation_commands(observations, *, centroid_slice, mass_slice, wind_slice, lloyd_gains,
                         coverage_weights, energy_weights, max_thrusts=None, energy_efficient: bool = True,
                         thrust_limits=None):
    """The thesis controller's action, computed from observations alone.

    This is what :class:`~swarm_cov_env.core.policies.LloydPolicy` does and what
    ``OrcaShield(others="model")`` assumes every other agent does, so both call this one
    function on the same float32 observations and get the same bits.

    Args:
        observations: (m, d) observation rows (float32, the env's layout).
        centroid_slice, mass_slice, wind_slice: where CM_V - x, M_V and v_hat sit in a row.
        lloyd_gains, coverage_weights, energy_weights, max_thrusts: (m,) per-row k of (2.9),
            s, r_e and u_max.
        energy_efficient: k = M_V sqrt(s / r_e) (2.13)-(2.14) instead of the plain gain.
        thrust_limits: deprecated name of ``max_thrusts``.
    Returns:
        (m, 2) float32 commands u = k (CM_V - x) - v_hat (4.12), within ``||u|| <= u_max``.
    """
    if thrust_limits is not None:
        warnings.warn("observation_commands(thrust_limits=...) is deprecated; use max_thrusts=",
                      DeprecationWarning, stacklevel=2)
        max_thrusts = thrust_limits if max_thrusts is None else max_thrusts
    if max_thrusts is None:
        raise ValueError("observation_commands needs max_thrusts, the (m,) actuator limits u_max")
    obs = np.asarray(observations, dtype=np.float64)
    masses = obs[:, mass_slice][:, 0]
    gains = coverage_gains(masses, lloyd_gains, coverage_weights, energy_weights, energy_efficient=energy_efficient)
    u = coverage_commands(obs[:, centroid_slice], gains, obs[:, wind_slice], max_thrusts)
    # float32 is the action dtype; rounding toward the origin keeps the command within u_max.
    u32 = u.astype(np.float32)
    over = np.einsum("ij,ij->i", u32.astype(np.float64), u32.astype(np.float64)) > np.asarray(max_thrusts, float) ** 2
    if over.any():
        u32[over] = (u[over] * (1 - 1e-6)).astype(np.float32)
    return u32


@njit(cache=True)
def energy_criterion_rates(masses, positions, centroids, commands, coverage_weights, energy_weights):
    """The integrand of the energy-efficient criterion (2.10) per agent.

    ``s ||M_V (x - CM_V)||^2 + r_e ||u||^2``, with ``M_V (x - CM_V) = integral over V of
    (x - q) phi(q) dq`` (2.11).

    Args:
        masses: (n,); positions, centroids, commands: (n, 2); coverage_weights s,
        energy_weights r_e: (n,).
    Returns:
        (n,) rates; the env's default reward is ``-dt`` times this.
    """
    n = masses.shape[0]
    out = np.empty(n)
    for i in range(n):
        mx = masses[i] * (positions[i, 0] - centroids[i, 0])
        my = masses[i] * (positions[i, 1] - centroids[i, 1])
        ux = commands[i, 0]
        uy = commands[i, 1]
        out[i] = coverage_weights[i] * (mx * mx + my * my) + energy_weights[i] * (ux * ux + uy * uy)  # (2.10)
    return out
