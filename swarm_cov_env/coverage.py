"""The coverage velocity law, shared by the reference policy and the shield (thesis 2.3-2.4, 3.5, 4.2).

One function computes what an agent running the thesis's controller commands, so that
:class:`~swarm_cov_env.policies.LloydPolicy` (what an agent does) and
``OrcaShield(others="model")`` (what the others assume it does, Algorithm 1 line 10 and
Algorithm 2 line 11) can never drift apart.
"""

from __future__ import annotations

import numpy as np

__all__ = ["coverage_gains", "preferred_velocities", "clip_to_disc", "coverage_commands"]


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
    vectors = np.asarray(vectors, dtype=float)
    limits = np.asarray(limits, dtype=float)
    norms = np.sqrt(np.einsum("ij,ij->i", vectors, vectors))
    outside = norms > limits
    clipped = vectors.copy()
    if outside.any():
        clipped[outside] *= (limits[outside] / norms[outside])[:, None]
    return clipped, outside


def coverage_commands(centroid_offsets, gains, wind_estimates, thrust_limits):
    """The control input of the thesis controller: u = v_pref - v_hat (4.12), within ||u|| <= u_max.

    Args:
        centroid_offsets: (n, 2) CM_V - x.
        gains: (n,) k.
        wind_estimates: (n, 2) v_hat (4.4).
        thrust_limits: (n,) u_max (assumption 7).
    Returns:
        (n, 2) commands u. A command the actuator cannot give is scaled back onto its disc.
    """
    v_pref = preferred_velocities(centroid_offsets, gains)
    commands, _ = clip_to_disc(v_pref - np.asarray(wind_estimates), thrust_limits)  # (4.12)
    return commands


def observation_commands(observations, *, centroid_slice, mass_slice, wind_slice, lloyd_gains,
                         coverage_weights, energy_weights, thrust_limits, energy_efficient: bool = True):
    """The thesis controller's action, computed from observations alone (SPEC section 6).

    This is what :class:`~swarm_cov_env.policies.LloydPolicy` does and what
    ``OrcaShield(others="model")`` assumes every other agent does, so both call this one
    function on the same float32 observations and get the same bits.

    Args:
        observations: (m, d) observation rows (float32, the env's layout).
        centroid_slice, mass_slice, wind_slice: where CM_V - x, M_V and v_hat sit in a row.
        lloyd_gains, coverage_weights, energy_weights, thrust_limits: (m,) per-row k of (2.9),
            s, r_e and u_max.
        energy_efficient: k = M_V sqrt(s / r_e) (2.13)-(2.14) instead of the plain gain.
    Returns:
        (m, 2) float32 commands u = k (CM_V - x) - v_hat (4.12), within ``||u|| <= u_max``.
    """
    obs = np.asarray(observations, dtype=np.float64)
    masses = obs[:, mass_slice][:, 0]
    gains = coverage_gains(masses, lloyd_gains, coverage_weights, energy_weights, energy_efficient=energy_efficient)
    u = coverage_commands(obs[:, centroid_slice], gains, obs[:, wind_slice], thrust_limits)
    # float32 is the action dtype; rounding toward the origin keeps the command within u_max.
    u32 = u.astype(np.float32)
    over = np.einsum("ij,ij->i", u32.astype(np.float64), u32.astype(np.float64)) > np.asarray(thrust_limits, float) ** 2
    if over.any():
        u32[over] = (u[over] * (1 - 1e-6)).astype(np.float32)
    return u32
