"""A prepared :func:`~swarm_cov_env.orca.safe_velocities` for the same agents, step after step.

What RVO2's ``RVOSimulator`` is to its ``doStep``: the constants (radii, speeds, thrusts, the
area, the horizons and the search settings) are checked and packed once, and every
:meth:`OrcaSolver.solve` passes only the state of the step (positions, preferred velocities
and, where used, the ellipses and the actuator centres) and writes into the solver's own
buffers. The answer is :func:`~swarm_cov_env.orca.safe_velocities`' with the same arguments,
bit for bit (the same compiled loop runs); only the fixed cost of a call is smaller, which is
what matters for a handful of agents (the thesis's eight).
"""

from __future__ import annotations

import numpy as np

from .driver import (
    FF_APOTHEM,
    FF_CLEARANCE,
    FF_HORIZON,
    FF_MARGIN,
    FF_NEIGHBOR_DIST,
    FF_STEP,
    FI_ACTUATORS,
    FI_AREA,
    FI_ERRORS,
    FI_MAX_NEIGHBORS,
    FI_SEARCH,
    FI_SIDES,
    FI_VALIDATE,
    N_FIXED_SCALARS,
    WORK_ROWS,
    core_packed,
)
from .lines import error_bounds
from .neighbors import EXACT_GRID, RVO2_LIMITS
from .validate import (
    EMPTY_1,
    EMPTY_2,
    EMPTY_22,
    convex_area_normals,
    as_array,
    is_kernel_array,
    checked_positive,
    checked_radius_margin,
    raise_for,
    checked_safety_buffer,
    validate_values,
)

__all__ = ["OrcaSolver"]


def _read_only(array):
    view = array.view()
    view.flags.writeable = False
    return view


class OrcaSolver:
    """:func:`~swarm_cov_env.orca.safe_velocities` prepared for n fixed agents.

    ``OrcaSolver(radii, max_speeds, time_horizon=..., time_step=..., **options).solve(
    positions, pref_velocities, **state)`` returns what ``safe_velocities(positions, radii,
    pref_velocities, max_speeds, time_horizon=..., time_step=..., **options, **state)``
    returns, bit for bit. The constants are validated here, once; each :meth:`solve` checks
    only the shapes and values of the step's arrays.

    The result's arrays are the solver's own buffers, read-only and overwritten by the next
    :meth:`solve` (as an ``RVOSimulator`` overwrites its agents' velocities): copy what you
    keep. One solver serves one thread at a time.

    Args:
        radii: (n,) r_A >= 0.
        max_speeds: (n,) v_A^max > 0.
        time_horizon, time_step: tau > 0 and dt > 0, as in ``safe_velocities``.
        area: None, or (k, 2) vertices of a convex polygon.
        neighbor_dist, max_neighbors: None (exact culling) or RVO2-style limits.
        max_thrusts: None, or (n,) u_max >= 0; then every :meth:`solve` takes
            ``actuator_centers``.
        actuator_sides, radius_margin, safety_buffer, candidate_search, joint_repair,
        position_bounds, extra_velocity_errors: as in ``safe_velocities``.
        validate: False skips the per-step value checks (NaN/inf, ellipses) for callers that
            already checked; shapes are always checked.

    Raises:
        ValueError: as ``safe_velocities`` does, naming the argument.
    """

    def __init__(
        self,
        radii,
        max_speeds,
        *,
        time_horizon,
        time_step,
        area=None,
        neighbor_dist=None,
        max_neighbors=None,
        max_thrusts=None,
        actuator_sides=16,
        radius_margin=1e-8,
        safety_buffer=0.0,
        candidate_search="auto",
        joint_repair=False,
        position_bounds=None,
        extra_velocity_errors=None,
        validate=True,
    ):
        # Imported here: the package's __init__ imports this module.
        from . import actuator_inputs, search_mode

        radii = as_array("radii", radii, ())
        n = radii.shape[0]
        max_speeds = as_array("max_speeds", max_speeds, (), n)
        self.n = n
        self._shape = (n, 2)
        self._with_actuators = max_thrusts is not None
        centers = np.zeros((n, 2)) if self._with_actuators else None  # (the step's, in solve)
        _, act_l, poly_n, apothem = actuator_inputs(centers, max_thrusts, actuator_sides, n)
        area_n, area_b = (EMPTY_2, EMPTY_1) if area is None else convex_area_normals(area)
        code, k = validate_values(np.zeros((n, 2)), radii, np.zeros((n, 2)), np.zeros((n, 2)), max_speeds,
                                   EMPTY_22, EMPTY_2, np.zeros((act_l.shape[0], 2)), act_l)
        raise_for(code, k)
        tau = checked_positive("time_horizon", time_horizon)
        dt = checked_positive("time_step", time_step)
        margin = checked_radius_margin(radius_margin)
        buffer = checked_safety_buffer(safety_buffer)
        search, nd, mn = search_mode(neighbor_dist, max_neighbors, candidate_search, n)
        rho, delta = error_bounds(position_bounds, extra_velocity_errors, n)
        self._limits = search == RVO2_LIMITS
        self._joint_repair = bool(joint_repair)
        # What a joint repair needs, in safe_velocities' terms.
        self._repair_args = dict(
            radii=radii, max_speeds=max_speeds, time_horizon=tau, time_step=dt, area=area,
            max_thrusts=act_l if self._with_actuators else None, safety_buffer=buffer, radius_margin=margin,
            rho=rho, delta=delta,
        )
        plan_radii = radii if rho.shape[0] == 0 else radii + rho  # R + rho_A + rho_B per pair
        scalars = np.empty(N_FIXED_SCALARS)
        scalars[[FF_APOTHEM, FF_HORIZON, FF_STEP, FF_MARGIN, FF_CLEARANCE, FF_NEIGHBOR_DIST]] = (
            apothem, tau, dt, margin, buffer, nd,
        )
        self._fixed_f = np.ascontiguousarray(np.concatenate(
            [plan_radii, max_speeds, act_l, rho, delta, area_n.reshape(-1), area_b, poly_n.reshape(-1), scalars]
        ))
        fixed_i = np.zeros(7, dtype=np.int64)
        fixed_i[[FI_AREA, FI_ACTUATORS, FI_SIDES, FI_ERRORS, FI_SEARCH, FI_MAX_NEIGHBORS, FI_VALIDATE]] = (
            area_b.shape[0], act_l.shape[0], poly_n.shape[0], rho.shape[0], search, mn, bool(validate),
        )
        self._fixed_i = fixed_i
        self._out_f = np.zeros(3 * n)
        self._out_b = np.zeros(3 * n, dtype=bool)
        self._out_i = np.zeros(n, dtype=np.int64)
        # The dropped pairs' rows (limits mode only), grown when a step has more.
        self._out_dropped = np.zeros((64 * n if self._limits else 0, 2), dtype=np.int64)
        # The exact pass's waiting lines (grid search only).
        rows = WORK_ROWS * n if search == EXACT_GRID else 0
        self._work = (np.empty(4 * rows), np.empty(2 * rows, dtype=np.int64))
        # Lazy import, as above: SafeVelocities lives in the package's __init__.
        from . import SafeVelocities

        self._buffers = SafeVelocities(
            self._out_f[:2 * n].reshape(n, 2), self._out_b[:n], self._out_b[n:2 * n], self._out_f[2 * n:],
            self._out_i, np.zeros((0, 2), dtype=np.int64), self._out_b[2 * n:],
        )
        self._result = SafeVelocities(*(_read_only(a) for a in self._buffers))
        self._repaired_set = False

    def solve(self, positions, pref_velocities, *, uncertainty=None, others_pref_velocities=None,
              actuator_centers=None):
        """The new velocities of this step (``safe_velocities``' answer, bit for bit).

        Args:
            positions: (n, 2) x_A.
            pref_velocities: (n, 2) v_A^pref.
            uncertainty: None, or (n, 2, 2) the ellipses S of this step.
            others_pref_velocities: None (default: ``pref_velocities``), or (n, 2).
            actuator_centers: (n, 2) v_hat, required when the solver has ``max_thrusts``
                (and refused without).

        Returns:
            SafeVelocities whose arrays are this solver's read-only buffers, valid until the
            next call.
        """
        n = self.n
        shape = self._shape
        if not is_kernel_array(positions, shape):
            positions = as_array("positions", positions, (2,), n)
        prefs = pref_velocities
        if not is_kernel_array(prefs, shape):
            prefs = as_array("pref_velocities", prefs, (2,), n)
        others = prefs if others_pref_velocities is None else as_array(
            "others_pref_velocities", others_pref_velocities, (2,), n)
        S = EMPTY_22 if uncertainty is None else as_array("uncertainty", uncertainty, (2, 2), n)
        if self._with_actuators:
            if actuator_centers is None:
                raise ValueError("this solver has max_thrusts: solve() needs actuator_centers (n, 2)")
            act_c = as_array("actuator_centers", actuator_centers, (2,), n)
        elif actuator_centers is not None:
            raise ValueError("actuator_centers needs max_thrusts: give OrcaSolver(..., max_thrusts=...)")
        else:
            act_c = EMPTY_2
        if self._joint_repair and others_pref_velocities is not None:
            raise ValueError(
                "joint_repair needs every agent's own preferred velocity in v_AB ('proposed' mode); "
                "with others_pref_velocities the choice is decentralised and cannot be made jointly"
            )
        if self._repaired_set:
            self._buffers.repaired[:] = False
            self._repaired_set = False
        if n == 0:
            return self._result
        code, k, n_dropped = core_packed(self._fixed_f, self._fixed_i, positions, prefs, others, S, act_c,
                                          self._out_f, self._out_b, self._out_i, self._out_dropped, *self._work)
        raise_for(code, k)
        result = self._result
        if self._limits:
            if n_dropped > self._out_dropped.shape[0]:
                self._out_dropped = np.zeros((2 * n_dropped, 2), dtype=np.int64)
                core_packed(self._fixed_f, self._fixed_i, positions, prefs, others, S, act_c, self._out_f,
                             self._out_b, self._out_i, self._out_dropped, *self._work)  # the same answer, all rows kept
            result = result._replace(dropped_pairs=_read_only(self._out_dropped[:n_dropped]))
        if self._joint_repair:
            buffers = self._buffers
            if buffers.fallback.any() or buffers.saturated.any():
                self._repair(positions, prefs, S if uncertainty is not None else None,
                             act_c if self._with_actuators else None)
        return result

    def _repair(self, positions, prefs, S, act_c):
        """The first pass in the buffers, with its clusters repaired jointly (in place)."""
        from . import repaired_jointly

        a = self._repair_args
        buffers = self._buffers
        joint = repaired_jointly(
            buffers, positions, a["radii"], prefs, a["max_speeds"], a["time_horizon"], a["time_step"], S,
            a["area"], act_c, a["max_thrusts"], a["safety_buffer"], a["radius_margin"], a["rho"], a["delta"],
        )
        buffers.velocities[:] = joint.velocities
        buffers.fallback[:] = joint.fallback
        buffers.repaired[:] = joint.repaired
        self._repaired_set = True
