"""The first use of the compiled step: compile (or load) it once, safely across processes, and
on a cold cache with the machine's cores.

:func:`ensure_compiled` is what :class:`~swarm_cov_env.core.batch.WorldBatch` calls before its
first step. The world step (:func:`~swarm_cov_env.kernels.step.step_worlds`, one explicit
signature, :data:`STEP_SIGNATURE`) and its units (:mod:`.units`) are independent compilations:
the step calls the units by address and knows only their declared types. On a cold cache and a
machine with more than one core, the units are shared out among worker processes (``python -m
swarm_cov_env.kernels.warmup UNIT ...``, :func:`compile_plan`) while this process compiles the
step and its own share; each
compilation holds its own lock (:func:`~.cache.compile_lock`), so a unit compiled elsewhere is
simply loaded from the cache when it is done, and processes that start together (Ray workers,
a process pool) compile each kernel once between them. ``SWARM_COV_COMPILE_WORKERS=1`` turns
the workers off; ``N`` allows N processes in all.
"""

from __future__ import annotations

import os
import subprocess
import sys

from numba import types

from . import step as kernel
from .cache import cache_folder, compile_lock
from .linking import B1, F1, F2, I1, UNITS, unit_addresses

__all__ = ["ensure_compiled", "STEP_SIGNATURE", "compile_workers", "compile_plan", "COMPILE_SECONDS", "is_compiled", "step_signatures"]

_F3, _I2, _B2, _B3, _F32_3 = types.float64[:, :, ::1], types.int64[:, ::1], types.boolean[:, ::1], \
    types.boolean[:, :, ::1], types.float32[:, :, ::1]
#: The world step's one signature (:func:`~swarm_cov_env.kernels.step.step_worlds`'s arguments).
STEP_SIGNATURE = (I1, F2, _I2, F2, _I2, F2, _I2, _B3, _I2, _F3, _F3, _I2, I1, F2, _B2, _I2, _F32_3, _I2, types.int64)

#: Seconds each compilation takes with the functions it compiles along (one process, empty
#: cache, the 2-core machine of docs/design.md's table): what :func:`compile_plan` balances.
COMPILE_SECONDS = {"step": 27.0, "joint_repair": 28.0, "orca_first_pass": 23.0, "cell_moments": 9.0,
                   "contacts_step": 3.0, "observations": 1.2, "contacts_at_rest": 1.0}


def compile_plan(processes: int) -> list[list[str]]:
    """What each of ``processes`` processes compiles on a cold cache: this process first (the
    step and the units it keeps), then each worker's units. The longest compilation first, each
    to the least loaded process (the longest-processing-time rule)."""
    plan = [["step"]] + [[] for _ in range(max(1, processes) - 1)]
    load = [COMPILE_SECONDS["step"]] + [0.0] * (len(plan) - 1)
    for unit in sorted(UNITS, key=lambda u: -COMPILE_SECONDS.get(u.name, 1.0)):
        k = min(range(len(plan)), key=lambda j: load[j])
        plan[k].append(unit.name)
        load[k] += COMPILE_SECONDS.get(unit.name, 1.0)
    return plan


def is_compiled() -> bool:
    """Whether this process has the world step and every unit ready."""
    return STEP_SIGNATURE in kernel.step_worlds.overloads and all(u.argtypes in u.dispatcher.overloads for u in UNITS)


def step_signatures() -> int:
    """How many signatures of the world step this process compiled or loaded (1: every call
    matched :data:`STEP_SIGNATURE`)."""
    return len(kernel.step_worlds.signatures)


def compile_workers() -> int:
    """How many processes may compile together: ``SWARM_COV_COMPILE_WORKERS`` or the machine's cores."""
    value = os.environ.get("SWARM_COV_COMPILE_WORKERS")
    if value:
        try:
            return max(1, int(value))
        except ValueError:
            raise ValueError(f"SWARM_COV_COMPILE_WORKERS must be a positive integer, got {value!r}") from None
    return max(1, min(os.cpu_count() or 1, 1 + len(UNITS)))


def _step_is_cached() -> bool:
    folder = os.path.join(cache_folder(), "kernels")
    try:
        return any(name.startswith("step.step_worlds-") and name.endswith(".nbi") for name in os.listdir(folder))
    except OSError:
        return False


def ensure_compiled() -> None:
    """Compile or load the world step and its units in this process (once; a no-op after)."""
    if is_compiled():
        return
    workers, mine = [], [u.name for u in UNITS]
    if not _step_is_cached() and compile_workers() > 1:
        plan = compile_plan(compile_workers())
        mine = plan[0][1:]
        env = {**os.environ, "SWARM_COV_COMPILE_WORKER": "1"}  # the parent announces the compilation
        workers = [subprocess.Popen([sys.executable, "-m", __name__, *names], stdin=subprocess.DEVNULL, env=env)
                   for names in plan[1:] if names]
    try:
        with compile_lock("step"):
            kernel.step_worlds.compile(STEP_SIGNATURE)
        by_name = {u.name: u for u in UNITS}
        for name in mine:
            by_name[name].compile_result()
        unit_addresses()  # every unit: compiled here, or loaded once a worker has cached it
    finally:
        for worker in workers:
            worker.wait()


def _main(names) -> int:
    """A worker: compile the named units into the cache."""
    by_name = {u.name: u for u in UNITS}
    for name in names:
        by_name[name].compile_result()
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
