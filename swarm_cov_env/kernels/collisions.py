"""Continuous collision detection between straight moves (thesis Definition 2.1).

Agents A and B collide when ``||x_A - x_B|| <= r_A + r_B`` (2.20). The velocity is constant over
a step, so each agent moves on a straight segment and the pair's separation is smallest at the
closest approach of the two segments: contact is checked over the whole step, not only at its
ends. Pure functions on arrays; the env keeps the contact state between steps.

Above a few dozen agents :func:`update_contacts` and :func:`contact_state` search a uniform
grid (:mod:`swarm_cov_env.geometry.grid`) instead of every pair, in O(n) expected time at
bounded density. The search around agent A stops only when the distance bound of the grid
proves that no agent not yet visited can touch A during the step nor come closer than A's
smallest clearance so far, so the results are those of the all-pairs loop, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm_cov_env.geometry.grid import build_grid, grid_ordered, region_bound, ring_cells, unit_cell_side

__all__ = ["segment_clearances", "update_contacts", "contact_state"]

#: Above this many agents the contact kernels search a grid instead of every pair.
GRID_MIN_AGENTS = 40


@njit(cache=True)
def _closest_approach_sq(d0x, d0y, d1x, d1y):
    """Smallest ||d0 + s (d1 - d0)||^2 over s in [0, 1]."""
    ex = d1x - d0x
    ey = d1y - d0y
    e_sq = ex * ex + ey * ey
    s = 0.0
    if e_sq > 0.0:
        s = -(d0x * ex + d0y * ey) / e_sq
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
    px = d0x + s * ex
    py = d0y + s * ey
    return px * px + py * py


@njit(cache=True)
def segment_clearances(start, end, radii):
    """Smallest clearance ``||x_A(s) - x_B(s)|| - r_A - r_B`` of every pair over one step.

    Args:
        start: (n, 2) positions at the start of the step.
        end: (n, 2) positions at its end; each agent moves on the straight segment between.
    Returns:
        (n, n) clearances, +inf on the diagonal; negative or zero means contact (2.20).
    """
    n = start.shape[0]
    out = np.full((n, n), np.inf)
    for a in range(n):
        for b in range(a + 1, n):
            dist_sq = _closest_approach_sq(
                start[b, 0] - start[a, 0], start[b, 1] - start[a, 1],
                end[b, 0] - end[a, 0], end[b, 1] - end[a, 1],
            )
            gap = np.sqrt(dist_sq) - (radii[a] + radii[b])
            out[a, b] = gap
            out[b, a] = gap
    return out


@njit(cache=True)
def update_contacts(start, end, radii, in_contact):
    """Contacts of one step, and the pair state carried to the next.

    The run metrics count contact onsets (a pair that was apart and touches) as collisions,
    pair-steps in contact as contact steps, and the smallest clearance
    ``||x_A - x_B|| - r_A - r_B`` (negative in contact) as the minimum separation.

    Args:
        start, end: (n, 2) positions at the start and end of the step.
        radii: (n,).
        in_contact: (n, n) bool, pairs in contact at the end of the previous step; updated in
            place to the pairs in contact at the end of this step. Above ``GRID_MIN_AGENTS``
            agents (finite positions) only pairs near each other are visited, so it must
            hold what the previous call (or :func:`contact_state`) left for ``start``: a
            pair marked in contact but far apart at ``start`` is not cleared.
    Returns:
        min_clearance: (n,) each agent's smallest clearance to any other agent during the step
            (+inf for a lone agent).
        touched: (n,) bool, the agent was in contact with another agent at some time in the step.
        onsets: (n,) int, contacts that began this step (the pair was apart, then touched).
        n_onsets: total contact onsets of the step (each pair counted once).
        n_contact_pairs: pairs in contact at some time in the step (contact pair-steps).
    """
    n = start.shape[0]
    if n > GRID_MIN_AGENTS and np.all(np.isfinite(start)) and np.all(np.isfinite(end)):
        # at_rest as a run-time value: a literal would compile _contacts_grid once more
        # (contact_state passes the other value), seconds of every cold start.
        return _contacts_grid(start, end, radii, in_contact, n < 0)
    return _contacts_all_pairs(start, end, radii, in_contact)


def contact_state(positions, radii):
    """Clearances and contacts of agents at rest: what a reset needs.

    Args:
        positions: (n, 2).
        radii: (n,).
    Returns:
        min_clearance: (n,) each agent's smallest clearance ``||x_A - x_B|| - r_A - r_B`` to
            any other agent (+inf for a lone agent).
        in_contact: (n, n) bool, the pairs with a clearance <= 0 (2.20), the state
            :func:`update_contacts` takes for the first step.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    n = positions.shape[0]
    # numpy's zeros (calloc) leaves untouched pages unallocated: far cheaper than a jitted fill.
    in_contact = np.zeros((n, n), dtype=np.bool_)
    return contact_state_into(positions, radii, in_contact), in_contact


@njit(cache=True)
def contact_state_into(positions, radii, in_contact):
    """:func:`contact_state` into ``in_contact`` (all False on entry); returns min_clearance."""
    n = positions.shape[0]
    if n > GRID_MIN_AGENTS and np.all(np.isfinite(positions)):
        return _contacts_grid(positions, positions, radii, in_contact, n >= 0)[0]  # True, run-time (see above)
    min_clearance = np.full(n, np.inf)
    for a in range(n):
        for b in range(a + 1, n):
            dx = positions[b, 0] - positions[a, 0]
            dy = positions[b, 1] - positions[a, 1]
            gap = np.sqrt(dx * dx + dy * dy) - (radii[a] + radii[b])
            if gap < min_clearance[a]:
                min_clearance[a] = gap
            if gap < min_clearance[b]:
                min_clearance[b] = gap
            now = gap <= 0.0
            in_contact[a, b] = now
            in_contact[b, a] = now
    return min_clearance


@njit(cache=True, inline="always")
def _record_contact(a, b, in_contact, touched, onsets):  # pragma: no cover - jitted
    """Pair (a, b) touched at some instant of the step (2.20): mark both agents touched and,
    if the pair was apart at the step's start (``in_contact`` not yet updated), count a contact
    onset for each. Returns 1 for an onset, else 0."""
    touched[a] = True
    touched[b] = True
    if in_contact[a, b]:
        return 0
    onsets[a] += 1
    onsets[b] += 1
    return 1


@njit(cache=True)
def _contacts_all_pairs(start, end, radii, in_contact):
    """:func:`update_contacts` over every pair."""
    n = start.shape[0]
    min_clearance = np.full(n, np.inf)
    touched = np.zeros(n, dtype=np.bool_)
    onsets = np.zeros(n, dtype=np.int64)
    n_onsets = 0
    n_contact_pairs = 0
    for a in range(n):
        for b in range(a + 1, n):
            rsum = radii[a] + radii[b]
            d1x = end[b, 0] - end[a, 0]
            d1y = end[b, 1] - end[a, 1]
            dist_sq = _closest_approach_sq(start[b, 0] - start[a, 0], start[b, 1] - start[a, 1], d1x, d1y)
            gap = np.sqrt(dist_sq) - rsum
            if gap < min_clearance[a]:
                min_clearance[a] = gap
            if gap < min_clearance[b]:
                min_clearance[b] = gap
            if gap <= 0.0:  # (2.20), at some instant of the step
                n_contact_pairs += 1
                n_onsets += _record_contact(a, b, in_contact, touched, onsets)
            now = d1x * d1x + d1y * d1y <= rsum * rsum
            in_contact[a, b] = now
            in_contact[b, a] = now
    return min_clearance, touched, onsets, n_onsets, n_contact_pairs


@njit(cache=True)
def _contacts_grid(start, end, radii, in_contact, at_rest):  # pragma: no cover - jitted
    """:func:`update_contacts` (``at_rest``: :func:`contact_state`'s rule) on a grid of the
    start positions.

    Agent b can come no closer to a during the step than ``||d0|| - disp_a - disp_b`` (the
    relative displacement over the step is at most disp_a + disp_b), so the clearance of
    every agent beyond distance D of a's start is at least
    ``D - disp_a - disp_max - r_a - r_max``. Agent a's search widens ring by ring until that
    bound is > 0 (every pair that can touch, or was or will be in contact, has been seen)
    and >= a's smallest clearance so far (that minimum is exact). Pairs are counted from
    their lower index.
    """
    n = start.shape[0]
    min_clearance = np.full(n, np.inf)
    touched = np.zeros(n, dtype=np.bool_)
    onsets = np.zeros(n, dtype=np.int64)
    n_onsets = 0
    n_contact_pairs = 0
    disp = np.empty(n)
    for a in range(n):
        ex = end[a, 0] - start[a, 0]
        ey = end[a, 1] - start[a, 1]
        disp[a] = np.sqrt(ex * ex + ey * ey)
    disp_max = disp.max()
    r_max = radii.max()
    xmin, ymin, cell, nx, ny, starts, order = build_grid(start, unit_cell_side(start))
    ring = np.empty(8 * max(nx, ny) + 1, dtype=np.int64)
    # Copies in grid order: an agent's neighbours are read from neighbouring memory.
    gs = grid_ordered(start, order)
    ge = grid_ordered(end, order)
    gr = np.empty(n)
    gd = np.empty(n)
    for q in range(n):
        gr[q] = radii[order[q]]
        gd[q] = disp[order[q]]
    for qa in range(n):
        a = order[qa]
        xa = gs[qa, 0]
        ya = gs[qa, 1]
        ra = gr[qa]
        gx = min(max(int((xa - xmin) / cell), 0), nx - 1)
        gy = min(max(int((ya - ymin) / cell), 0), ny - 1)
        reach = gd[qa] + disp_max + ra + r_max
        reach += 1e-9 * reach
        best = np.inf
        k = 0
        while True:
            n_ring = ring_cells(gx, gy, k, nx, ny, ring)
            for r in range(n_ring):
                c = ring[r]
                for q in range(starts[c], starts[c + 1]):
                    if q == qa:
                        continue
                    b = order[q]
                    rsum = ra + gr[q]
                    if at_rest:
                        d0x = gs[q, 0] - xa
                        d0y = gs[q, 1] - ya
                        gap = np.sqrt(d0x * d0x + d0y * d0y) - rsum
                        if gap < best:
                            best = gap
                        if b > a and gap <= 0.0:  # in_contact is all False on entry
                            in_contact[a, b] = True
                            in_contact[b, a] = True
                        continue
                    if b > a:
                        d0x = gs[q, 0] - xa
                        d0y = gs[q, 1] - ya
                        d1x = ge[q, 0] - ge[qa, 0]
                        d1y = ge[q, 1] - ge[qa, 1]
                    else:  # as from b's side: the same value (the kernel is odd in d0, d1)
                        d0x = xa - gs[q, 0]
                        d0y = ya - gs[q, 1]
                        d1x = ge[qa, 0] - ge[q, 0]
                        d1y = ge[qa, 1] - ge[q, 1]
                    gap = np.sqrt(_closest_approach_sq(d0x, d0y, d1x, d1y)) - rsum
                    if gap < best:
                        best = gap
                    if b < a:
                        continue
                    rsum_sq = rsum * rsum
                    now = d1x * d1x + d1y * d1y <= rsum_sq
                    if gap <= 0.0:  # (2.20), at some instant of the step
                        n_contact_pairs += 1
                        n_onsets += _record_contact(a, b, in_contact, touched, onsets)
                        in_contact[a, b] = now
                        in_contact[b, a] = now
                    elif now or d0x * d0x + d0y * d0y <= rsum_sq * (1.0 + 1e-9):
                        # Only pairs this close at the start can be marked in contact (the
                        # state at ``start``); the others keep False without being read.
                        in_contact[a, b] = now
                        in_contact[b, a] = now
            bound = region_bound(xa, ya, gx, gy, k, xmin, ymin, cell, nx, ny) - reach
            if bound > 0.0 and bound >= best:
                break
            k += 1
        min_clearance[a] = best
    return min_clearance, touched, onsets, n_onsets, n_contact_pairs
