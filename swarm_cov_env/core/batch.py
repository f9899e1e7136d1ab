"""B worlds of one configuration: their state slabs and the one compiled step (thesis chapters 2-4).

:class:`WorldBatch` is the only caller of :func:`swarm_cov_env.kernels.step.step_worlds`. The
single env's world (:class:`~swarm_cov_env.core.world.SwarmWorld`) is a batch of one, the
batched env (:class:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv`) a batch of B, and the shield
asks the same call for its part of the step. The two seams where the compiled step hands work
to Python are driven here and nowhere else:

* a cluster too large or uncertain for the compiled repair (outcome ``DEFERRED``): the
  shield's ``repair`` (Clarabel) chooses its velocities, and the world resumes at line 23;
* a wind callable (outcome ``NEEDS_WIND``): the callable gives v_d at the new positions (and
  at the estimates), and the world resumes with its measurement.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm_cov_env.kernels import step as kernel
from swarm_cov_env.kernels.draws import bit_generator_addresses
from swarm_cov_env.kernels.linking import unit_addresses
from swarm_cov_env.kernels.warmup import ensure_compiled
from swarm_cov_env.kernels.layout import (
    NO_SHIELD,
    pack_rows,
    OUTPUT_COUNTS,
    OUTPUT_FLAGS,
    OUTPUT_FLOATS,
    OUTPUT_WORLD_COUNTS,
    PER_COMPONENT,
    PER_SWARM,
    SCALAR,
    STATE_COUNTERS,
    STATE_FIELDS,
)

from .setup import WorldSetup

__all__ = ["WorldBatch", "StepOutputs", "STATE_SHAPES", "RESET", "SHIELDED_STEP", "SHIELD_ONLY", "BARE_STEP"]

#: What a world is asked to do (:mod:`swarm_cov_env.kernels.step`'s stages).
RESET = kernel.RESET | kernel.MEASURE
BARE_STEP = kernel.ADVANCE | kernel.MEASURE
SHIELD_ONLY = kernel.SHIELD_PASS | kernel.SHIELD_COMMANDS
SHIELDED_STEP = SHIELD_ONLY | BARE_STEP

#: Each state field's shape for one world, from n, N and the density's components c.
STATE_SHAPES = {
    name: (lambda n, N, c: ()) if width == SCALAR else (lambda n, N, c: (N,)) if width == PER_SWARM else
    (lambda n, N, c: (c, 2)) if width == PER_COMPONENT else
    (lambda n, N, c, w=width: (n,) if w == 1 else (n, 2) if w == 2 else (n, 2, 2))
    for name, width in STATE_FIELDS
}
_STATE_INDEX = {name: k for k, (name, _) in enumerate(STATE_FIELDS)}
_FLOAT_INDEX = {name: k for k, (name, _) in enumerate(OUTPUT_FLOATS)}
_FLAG_INDEX = {name: k for k, name in enumerate(OUTPUT_FLAGS)}
_COUNT_INDEX = {name: k for k, name in enumerate(OUTPUT_COUNTS)}
_WORLD_INDEX = {name: k for k, name in enumerate(OUTPUT_WORLD_COUNTS)}


#: The dropped pairs of a call that dropped none (shared: an empty array holds nothing to change).
_NO_PAIRS = np.empty((0, 3), dtype=np.int64)
_NO_PAIRS.flags.writeable = False


class StepOutputs(NamedTuple):
    """One call's outputs for B worlds: the slabs the compiled step wrote and the dropped pairs.
    Read them with :meth:`WorldBatch.outputs_of` and its siblings (views by name)."""

    floats: np.ndarray  # (B, .) OUTPUT_FLOATS
    flags: np.ndarray  # (B, 9 n) OUTPUT_FLAGS
    counts: np.ndarray  # (B, 3 n + 8) OUTPUT_COUNTS, then OUTPUT_WORLD_COUNTS
    observations: np.ndarray  # (B, n, d) float32
    dropped_pairs: np.ndarray  # (P, 3) rows (world, i, j)


class WorldBatch:
    """The state of B worlds of one :class:`~swarm_cov_env.core.setup.WorldSetup` and their step.

    Args:
        setup: the resolved config.
        num_worlds: B >= 1.

    State, world b in row b: :attr:`state_f` (B, F) float (:data:`~swarm_cov_env.kernels.layout.STATE_FIELDS`;
    :meth:`field` gives a field's (B, ...) view), :attr:`state_i` (B, 5) the episode counters,
    :attr:`contacts` (B, n, n) the pairs in contact.
    """

    def __init__(self, setup: WorldSetup, num_worlds: int):
        ensure_compiled()  # the first use in a process: compile or load the step, once
        self.setup = setup
        B, n = int(num_worlds), setup.n_agents
        self.num_worlds, self.n_agents = B, n
        self.state_f = np.zeros((B, int(setup.state_offsets[-1])))
        self.state_i = np.zeros((B, len(STATE_COUNTERS)), dtype=np.int64)
        self.contacts = np.zeros((B, n, n), dtype=np.bool_)
        self._no_others = np.zeros((B, 0, 2))
        self._no_counters = np.zeros((B, len(kernel.SHIELD_COUNTERS)), dtype=np.int64)
        self._generators: list = [None] * B  # the bit generators whose addresses are in _rng
        self._rng = np.zeros((B, 2), dtype=np.int64)
        #: The dropped pairs' rows the compiled step writes into (grown when a world's do not fit).
        self._dropped = np.empty((4 * B * n, 3), dtype=np.int64)
        n_floats = int(setup.output_offsets[-1])
        self._output_shapes = ((B, n_floats), (B, len(OUTPUT_FLAGS) * n), (B, len(OUTPUT_COUNTS) * n + len(OUTPUT_WORLD_COUNTS)),
                               (B, n, setup.observation_size))
        self._dtypes = (np.dtype(np.float64), np.dtype(np.bool_), np.dtype(np.int64), np.dtype(np.float32))
        self._outputs = self._output_table()
        self._fields = {name: self.field_slice(name) for name, _ in STATE_FIELDS}
        #: Each world's own setup where they differ (:meth:`use_setups`), else None: every
        #: world is :attr:`setup`'s.
        self.world_setups = None
        self._world_rows = None
        #: Where world b's outcome is in the count slab.
        self.outcome_column = len(OUTPUT_COUNTS) * n + _WORLD_INDEX["outcome"]

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_generators"] = [None] * self.num_worlds  # addresses belong to this process's objects
        return state

    def use_setups(self, setups) -> None:
        """Give world b the setup ``setups[b]`` from its next reset on (a scenario family's
        worlds: each its own area, wind, density and agents' bodies). Every setup must have
        this batch's layout (agents, swarms, density components, observation size)."""
        setups = list(setups)
        if len(setups) != self.num_worlds:
            raise ValueError(f"use_setups needs one setup per world ({self.num_worlds}), got {len(setups)}")
        for s in setups:
            if not (s.n_agents == self.n_agents and s.n_swarms == self.setup.n_swarms
                    and np.array_equal(s.state_offsets, self.setup.state_offsets)
                    and s.observation_size == self.setup.observation_size):
                raise ValueError("use_setups: every world's setup must have the batch's agents, swarms, density "
                                 "components and observation size")
        self.world_setups = setups
        self._world_rows = pack_rows([s.constants for s in setups])

    def setup_of(self, b: int) -> WorldSetup:
        """World b's setup (:attr:`setup` unless :meth:`use_setups` gave each world its own)."""
        return self.setup if self.world_setups is None else self.world_setups[b]

    # ------------------------------------------------------------------ views

    def field_slice(self, name: str) -> tuple:
        """(columns of :attr:`state_f`, shape per world) of state field ``name``."""
        k = _STATE_INDEX[name]
        off = self.setup.state_offsets
        shape = STATE_SHAPES[name](self.n_agents, self.setup.n_swarms, self.setup.n_components)
        return slice(int(off[k]), int(off[k + 1])), shape

    def field(self, name: str) -> np.ndarray:
        """State field ``name`` of every world, (B, ...) (a view of :attr:`state_f`)."""
        columns, shape = self._fields[name]
        return self.state_f[:, columns].reshape((self.num_worlds, *shape))

    def world_field(self, b: int, name: str) -> np.ndarray:
        """State field ``name`` of world b, in its own shape (a view of :attr:`state_f`)."""
        columns, shape = self._fields[name]
        return self.state_f[b, columns].reshape(shape)

    def new_outputs(self) -> tuple:
        """Fresh output slabs for one call: (floats, flags, counts, observations)."""
        (f, b, i, o), (df, db, di, do) = self._output_shapes, self._dtypes
        return np.empty(f, df), np.empty(b, db), np.empty(i, di), np.empty(o, do)

    def _output_table(self) -> dict:
        """Each output's (slab index, columns, shape per world)."""
        n = self.n_agents
        off = self.setup.output_offsets
        table = {}
        for k, (name, width) in enumerate(OUTPUT_FLOATS):
            table[name] = (0, slice(int(off[k]), int(off[k + 1])), (n, 2) if width == 2 else (n,))
        for k, name in enumerate(OUTPUT_FLAGS):
            table[name] = (1, slice(k * n, (k + 1) * n), (n,))
        for k, name in enumerate(OUTPUT_COUNTS):
            table[name] = (2, slice(k * n, (k + 1) * n), (n,))
        for k, name in enumerate(OUTPUT_WORLD_COUNTS):
            table[name] = (2, len(OUTPUT_COUNTS) * n + k, ())
        return table

    def output(self, out: StepOutputs, name: str) -> np.ndarray:
        """Output ``name`` of every world: a float (B, n) or (B, n, 2), a flag (B, n) bool, a
        per-agent count (B, n) int, or a per-world count (B,) int (views of the slabs)."""
        slab, columns, shape = self._outputs[name]
        return out[slab][:, columns].reshape((self.num_worlds, *shape))

    def output_slice(self, name: str) -> tuple:
        """(slab index of :class:`StepOutputs`, columns) of output ``name`` in a world's row."""
        slab, columns, _ = self._outputs[name]
        return slab, columns

    # ------------------------------------------------------------------ the step

    def rng_addresses(self, generators) -> np.ndarray:
        """(B, 2) int64 addresses of the worlds' bit generators (one per world, in order)."""
        if self.num_worlds == 1 and getattr(generators[0], "bit_generator", None) is self._generators[0]:
            return self._rng  # the single env's generator, as in the last call
        for b, rng in enumerate(generators):
            bits = getattr(rng, "bit_generator", None)
            if bits is None or bits is not self._generators[b]:
                self._rng[b] = bit_generator_addresses(rng)
                self._generators[b] = bits
        return self._rng

    def run(self, stages: np.ndarray, actions: np.ndarray, generators, *, shield=None, counters=None, others=None,
            outputs=None) -> StepOutputs:
        """Run ``stages`` (B,) (:data:`RESET`, :data:`BARE_STEP`, :data:`SHIELD_ONLY`,
        :data:`SHIELDED_STEP` or 0 per world) through the compiled step, and both seams.

        Args:
            actions: (B, n, 2) float64, C-contiguous.
            generators: the worlds' numpy Generators, one per world.
            shield: the shield's plan (:class:`~swarm_cov_env.shield.ShieldPlan`: its
                ``packed`` constants and its ``repair`` for deferred clusters), or None.
            counters: (B, 8) int64, the shield's counters, updated in place.
            others: (B, n, 2) the others' assumed preferences (``"model"`` mode) or None.
            outputs: slabs of :meth:`new_outputs` to write into (fresh ones by default).
        Returns:
            :class:`StepOutputs`. A world whose actions were not finite reports
            ``NOT_FINITE`` in its ``outcome`` and was left as it was.
        """
        floats, flags, counts, observations = self.new_outputs() if outputs is None else outputs
        shield_f, shield_i = shield.packed if shield is not None else NO_SHIELD
        world_f, world_i = self.setup.packed if self._world_rows is None else self._world_rows
        args = (world_f, world_i, shield_f, shield_i, self.state_f, self.state_i, self.contacts,
                self._no_counters if counters is None else counters, actions,
                self._no_others if others is None else others, self.rng_addresses(generators), unit_addresses(),
                floats, flags, counts, observations)
        used = kernel.step_worlds(stages, *args, self._dropped, 0)
        if self.num_worlds == 1 and counts[0, self.outcome_column] < kernel.DEFERRED:
            # The common case of the single env, without a numpy reduction.
            return StepOutputs(floats, flags, counts, observations, self._pairs(used))
        outcome = counts[:, self.outcome_column]
        while outcome.max() >= kernel.DEFERRED:  # a world waits at a seam
            resume = np.zeros(self.num_worlds, dtype=np.int64)
            for b in np.flatnonzero(outcome >= kernel.DEFERRED).tolist():
                resume[b] = self._resume(b, int(outcome[b]), int(stages[b]), shield, floats, flags, counts, used)
            used = kernel.step_worlds(resume, *args, self._dropped, used)
        return StepOutputs(floats, flags, counts, observations, self._pairs(used))

    def _pairs(self, used: int) -> np.ndarray:
        """The call's dropped pairs, (used, 3), a copy (the buffer is the next call's)."""
        return self._dropped[:used].copy() if used else _NO_PAIRS

    def _resume(self, b: int, outcome: int, stage: int, shield, floats, flags, counts, used: int) -> int:
        """Do what world b waits for at a seam in Python; returns the stages it resumes with."""
        if outcome == kernel.DEFERRED:
            shield.repair(self, b, StepOutputs(floats, flags, counts, None, self._dropped[:used]))
            return stage & ~kernel.SHIELD_PASS
        if outcome == kernel.NEEDS_ROOM:  # its shield pass again, into a larger buffer
            needed = used + int(counts[b, self._outputs["n_dropped"][1]])
            grown = np.empty((max(2 * self._dropped.shape[0], needed), 3), dtype=np.int64)
            grown[:used] = self._dropped[:used]
            self._dropped = grown
            return stage
        self._wind_from_callable(b)
        return kernel.MEASURE | kernel.WIND_GIVEN

    def _wind_from_callable(self, b: int) -> None:
        """World b's v_d at its new positions (and at its estimates) from the wind callable,
        checked against the callable's declared ``max_speed``."""
        setup, n, view = self.setup, self.n_agents, self.world_field
        time = float(view(b, "time"))
        true_wind = np.asarray(setup.wind_at(view(b, "positions"), time), dtype=np.float64)
        if true_wind.shape != (n, 2):
            raise ValueError(f"the wind callable must return an ({n}, 2) array for (n, 2) points, got {true_wind.shape}")
        bound = setup.wind.max_speed
        if bound is not None:
            speed = float(np.sqrt(np.einsum("ij,ij->i", true_wind, true_wind)).max(initial=0.0))
            if speed > bound * (1 + 1e-9):
                raise ValueError(
                    f"the wind callable gave a speed of {speed:.6g} at t = {time:.6g}, above its declared "
                    f"WindConfig.max_speed = {bound:.6g}; raise max_speed or fix the field"
                )
        view(b, "true_wind")[:] = true_wind
        read = view(b, "wind_at_estimates")
        if setup.position_error is None:
            read[:] = true_wind
        else:
            read[:] = setup.wind_at(view(b, "position_estimates"), time)

