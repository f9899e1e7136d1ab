"""The world step's compiled units (:mod:`.linking`): the large kernels it calls by address.

Each is compiled once for the one signature the step calls it with; the step itself links none
of them. In :func:`~swarm_cov_env.kernels.linking.unit_addresses` order:
"""

from __future__ import annotations

from numba import types

from swarm_cov_env.kernels.collisions import contact_state_into, update_contacts
from swarm_cov_env.geometry.voronoi import cell_moments
from swarm_cov_env.kernels.observations import observation_rows
from swarm_cov_env.orca.driver import solve_scene
from swarm_cov_env.orca.repair import repair_clusters

from .linking import B1, B2, F1, F2, F3, F32_2, F, I, I1, I2, Unit

__all__ = ["AT_ORCA_FIRST_PASS", "AT_JOINT_REPAIR", "AT_CELL_MOMENTS", "AT_OBSERVATIONS", "AT_CONTACTS_STEP", "AT_CONTACTS_AT_REST",
           "ORCA_FIRST_PASS", "JOINT_REPAIR", "CELL_MOMENTS", "OBSERVATIONS", "CONTACTS_STEP", "CONTACTS_AT_REST",
           "call_orca_first_pass", "call_joint_repair", "call_cell_moments", "call_observations",
           "call_contacts_step", "call_contacts_at_rest"]

#: The per-agent ORCA LP of every agent (thesis Algorithm 1 / 2): :func:`swarm_cov_env.orca.driver.solve_scene`.
ORCA_FIRST_PASS = Unit("orca_first_pass", solve_scene, (
    F2, F1, F2, F2, F1, F3, F2, F1, F2, F1, F2, F, F, F, F, F, I, F, I, F1, F1, F2, B1, B1, F1, I1, F1, I1), I2)
#: The joint repair of infeasible clusters: :func:`swarm_cov_env.orca.repair.repair_clusters`.
JOINT_REPAIR = Unit("joint_repair", repair_clusters, (
    F2, F1, F2, F1, F3, F1, F1, F, F, F, F, B1, B1, F2, F1, F2, F1, I, F2, B1, B1, I1), types.boolean)
#: Each swarm's Voronoi cells and their moments (2.1)-(2.6): :func:`swarm_cov_env.geometry.voronoi.cell_moments`.
CELL_MOMENTS = Unit("cell_moments", cell_moments, (F2, I1, F2, I, F2, F2, F1, F, F2, F1), types.Tuple((F1, F2, F1)))
#: Every agent's observation row: :func:`swarm_cov_env.kernels.observations.observation_rows`.
OBSERVATIONS = Unit("observations", observation_rows, (F2, F2, I1, F2, F2, F1, I, I1, F1, F1), F32_2)
#: The contacts of one step (2.20): :func:`swarm_cov_env.kernels.collisions.update_contacts`.
CONTACTS_STEP = Unit("contacts_step", update_contacts, (F2, F2, F1, B2), types.Tuple((F1, B1, I1, I, I)))
#: The contacts at rest of a reset: :func:`swarm_cov_env.kernels.collisions.contact_state_into`.
CONTACTS_AT_REST = Unit("contacts_at_rest", contact_state_into, (F2, F1, B2), F1)

call_orca_first_pass = ORCA_FIRST_PASS.call
call_joint_repair = JOINT_REPAIR.call
call_cell_moments = CELL_MOMENTS.call
call_observations = OBSERVATIONS.call
call_contacts_step = CONTACTS_STEP.call
call_contacts_at_rest = CONTACTS_AT_REST.call

# Each unit's index in the address array, as compile-time constants of the callers.
AT_ORCA_FIRST_PASS = ORCA_FIRST_PASS.index
AT_JOINT_REPAIR = JOINT_REPAIR.index
AT_CELL_MOMENTS = CELL_MOMENTS.index
AT_OBSERVATIONS = OBSERVATIONS.index
AT_CONTACTS_STEP = CONTACTS_STEP.index
AT_CONTACTS_AT_REST = CONTACTS_AT_REST.index
