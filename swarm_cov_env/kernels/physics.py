"""One world's physics over a step (thesis sections 2.5, 4.1, assumption 7 and (2.20)).

Pure compiled functions on arrays, in the order the physics happens: the actuator disc
``||u|| <= u_max`` (assumption 7), forward Euler (4.1) ``x(t + dt) = x(t) + dt (u + v_d(x(t), t))``,
the area's wall (a centre carried out of Q is put back on its boundary), and the contacts
(2.20) checked continuously over the straight segments of the step.

The wall test evaluates ``n . x`` of each edge as ``fma(n_y, y, n_x x)``: one rounding fewer
than the plain sum, and a fixed definition on every machine (an ``llvm.fma`` is correctly
rounded in hardware or software alike).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from swarm_cov_env.kernels.collisions import update_contacts
from swarm_cov_env.geometry.polygon import project_unchecked

__all__ = ["fused_multiply_add", "edge_value", "onto_area", "advance_positions"]


@intrinsic
def fused_multiply_add(typingctx, a, b, c):  # pragma: no cover - compiled
    """``a * b + c`` with one rounding (LLVM's ``llvm.fma.f64``)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [double], ir.FunctionType(double, [double] * 3))
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True)
def edge_value(normals, e, x, y):  # pragma: no cover - jitted
    """``normals[e] . (x, y)`` as the wall test evaluates it: ``fma(n_y, y, n_x x)``."""
    return fused_multiply_add(normals[e, 1], y, normals[e, 0] * x)


@njit(cache=True)
def onto_area(points, area, normals, offsets, moved):  # pragma: no cover - jitted
    """Rows of (m, 2) ``points`` beyond an edge of the area (``n . x > b``) put on the area's
    nearest boundary point, in place; ``moved`` (m,) bool says which. Returns how many moved."""
    n_out = 0
    for i in range(points.shape[0]):
        moved[i] = False
        for e in range(normals.shape[0]):
            if edge_value(normals, e, points[i, 0], points[i, 1]) > offsets[e]:
                moved[i] = True
        n_out += moved[i]
    if n_out == 0:
        return 0
    away = np.empty((n_out, 2))
    q = 0
    for i in range(points.shape[0]):
        if moved[i]:
            away[q, 0] = points[i, 0]
            away[q, 1] = points[i, 1]
            q += 1
    back = project_unchecked(away, area)
    q = 0
    for i in range(points.shape[0]):
        if moved[i]:
            points[i, 0] = back[q, 0]
            points[i, 1] = back[q, 1]
            q += 1
    return n_out


@njit(cache=True)
def advance_positions(u, start, true_wind, dt, area, normals, offsets, radii, in_contact, end, velocities, outside):
    """Forward Euler (4.1) under the (already clipped) commands ``u``, the wall and the contacts.

    Writes ``end`` and ``velocities`` ``(end - start) / dt`` (n, 2) and ``outside`` (n,) bool
    (the wall put the agent back); ``in_contact`` (n, n) is updated in place
    (:func:`swarm_cov_env.kernels.collisions.update_contacts`). Returns (min_clearance (n,), touched
    (n,) bool, onsets (n,) int, n_onsets, n_contact_pairs, n_outside).
    """  # pragma: no cover - jitted
    n = start.shape[0]
    for i in range(n):
        end[i, 0] = start[i, 0] + dt * (u[i, 0] + true_wind[i, 0])  # (4.1)
        end[i, 1] = start[i, 1] + dt * (u[i, 1] + true_wind[i, 1])
    n_outside = onto_area(end, area, normals, offsets, outside)
    min_clear, touched, onsets, n_onsets, n_pairs = update_contacts(start, end, radii, in_contact)  # (2.20)
    for i in range(n):
        velocities[i, 0] = (end[i, 0] - start[i, 0]) / dt
        velocities[i, 1] = (end[i, 1] - start[i, 1]) / dt
    return min_clear, touched, onsets, n_onsets, n_pairs, n_outside
