"""A :class:`~swarm_cov_env.config.ShieldConfig` resolved for one world: the shield's constants.

:class:`ShieldPlan` is built once per shielded world setup, by :class:`~swarm_cov_env.shield.OrcaShield`
and by :class:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv` alike: the ORCA settings as the compiled
step takes them (:class:`~swarm_cov_env.kernels.layout.ShieldConstants`, packed), and the
Python side of the step's one shield seam, :meth:`ShieldPlan.repair`, which repairs a cluster
that the compiled solver deferred (too large or uncertain for it) with Clarabel.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.kernels.layout import ShieldConstants, pack_rows
from swarm_cov_env.orca import actuator_polygon, area_halfplanes, repair_jointly, search_settings
from swarm_cov_env.orca.repair import COMPILED_MAX_VARIABLES

__all__ = ["ShieldPlan", "ShieldPlans", "ACTUATOR_SIDES", "RADIUS_MARGIN"]

#: safe_velocities' defaults, which the shield keeps (and the batched worlds with it): the sides
#: of the inscribed actuator polygon and the relative inflation of R.
ACTUATOR_SIDES = 16
RADIUS_MARGIN = 1e-8


class ShieldPlan:
    """The shield's settings for one world setup.

    Args:
        setup: the world's :class:`~swarm_cov_env.core.setup.WorldSetup`.
        config: the :class:`~swarm_cov_env.config.ShieldConfig`.
        account_position_error: with a position error, plan from the estimates with their bounds
            (docs/safety.md, section 8); False takes the estimates as exact (comparisons only:
            the guarantee is then never reported to hold).

    Attributes:
        config, time_horizon (tau), safety_buffer (b), position_aware, wind_shift_known: the
        resolved settings; constants and packed: the compiled step's record and its arrays;
        search, neighbor_dist, max_neighbors: the neighbour search (:mod:`swarm_cov_env.orca.neighbors`).
    """

    def __init__(self, setup, config: ShieldConfig, *, account_position_error: bool = True):
        self.setup, self.config = setup, config
        self.time_horizon = config.horizon(setup.dt)
        pe = setup.position_error is not None
        self.position_aware = pe and bool(account_position_error)
        self.position_ignored = pe and not account_position_error
        self.wind_shift_known = True
        rho = delta = np.zeros(0)
        if self.position_aware:
            # Position errors (docs/safety.md section 8): each agent's bound rho, and delta = L rho,
            # the bound of v_d(x_hat) - v_d(x) for an L-Lipschitz wind.
            lipschitz = setup.wind_lipschitz
            self.wind_shift_known = math.isfinite(lipschitz)
            if not self.wind_shift_known:
                warnings.warn(
                    "the wind is a callable without a declared Lipschitz constant: the shield cannot bound "
                    "v_d(x_hat) - v_d(x) and reports guarantee_holds False; declare "
                    "PositionErrorConfig(wind_lipschitz=...)",
                    stacklevel=3,
                )
                lipschitz = 0.0
            rho = setup.position_radii
            delta = np.ascontiguousarray(lipschitz * rho)
        self.position_bounds, self.extra_velocity_errors = rho, delta
        self.safety_buffer = config.buffer(setup.max_speeds, setup.dt, setup.position_radii if self.position_aware else None)
        self.search, self.neighbor_dist, self.max_neighbors = search_settings(
            config.neighbor_dist, config.max_neighbors, setup.n_agents)
        self.constants = self._constants()
        self.packed = pack_rows([self.constants])

    def _constants(self) -> ShieldConstants:
        setup = self.setup
        area_normals, area_offsets = area_halfplanes(setup.area)
        polygon_normals, apothem = actuator_polygon(ACTUATOR_SIDES)
        rho = self.position_bounds
        return ShieldConstants(
            area_normals=area_normals, area_offsets=area_offsets, polygon_normals=polygon_normals,
            plan_radii=setup.radii + rho if rho.shape[0] else setup.radii, position_bounds=rho,
            extra_velocity_errors=self.extra_velocity_errors,
            known_apart_radii=setup.radii + setup.position_radii if setup.position_error is not None else np.zeros(0),
            apothem=float(apothem), time_horizon=float(self.time_horizon), radius_margin=RADIUS_MARGIN,
            safety_buffer=float(self.safety_buffer), neighbor_dist=float(self.neighbor_dist), search=int(self.search),
            max_neighbors=int(self.max_neighbors), joint_repair=int(self.config.repairs_jointly),
            repair_gate=int(COMPILED_MAX_VARIABLES), calm=int(setup.is_calm),
            horizon_covers_step=int(self.time_horizon >= setup.dt), position_aware=int(self.position_aware),
            wind_shift_known=int(self.wind_shift_known),
        )

    def repair(self, batch, b: int, out) -> None:
        """The step's shield seam: world b's first pass left a cluster the compiled solver could
        not take; repair its clusters in Python (:func:`swarm_cov_env.orca.repair_jointly`, Clarabel
        for the large ones) as ``safe_velocities(..., joint_repair=True)`` does, and write the
        velocities, ``fallback`` (``& ~repaired``) and ``repaired`` into ``out``'s row b."""
        setup = self.setup
        v_new, fallback, saturated = (batch.output(out, name)[b] for name in ("v_new", "fallback", "saturated"))
        rho = self.position_bounds
        joint = repair_jointly(
            batch.field("position_estimates")[b], setup.radii, batch.output(out, "v_pref")[b], setup.max_speeds,
            v_new.copy(), fallback | saturated, time_horizon=self.time_horizon, time_step=setup.dt,
            uncertainty=None if setup.is_calm else batch.field("uncertainty")[b], area=setup.area,
            actuator_centers=batch.field("wind_estimates")[b], max_thrusts=setup.max_thrusts,
            safety_buffer=self.safety_buffer, radius_margin=RADIUS_MARGIN, fixed=saturated.copy(),
            position_bounds=rho if rho.shape[0] else None,
            extra_velocity_errors=self.extra_velocity_errors if rho.shape[0] else None,
        )
        v_new[:] = joint.velocities
        fallback &= ~joint.repaired
        batch.output(out, "repaired")[b] = joint.repaired


class ShieldPlans:
    """One :class:`ShieldPlan` per world of a batch whose worlds differ (a scenario family's
    draws): their constants packed one row per world, and each world's repair seam its own plan's.

    Args:
        plans: B plans, world b's in position b.
    """

    def __init__(self, plans):
        self.plans = list(plans)
        self.packed = pack_rows([p.constants for p in self.plans])

    def repair(self, batch, b: int, out) -> None:
        """World b's repair seam: :meth:`ShieldPlan.repair` of its own plan."""
        self.plans[b].repair(batch, b, out)
