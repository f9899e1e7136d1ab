"""Runnable pipelines: one episode of LloydPolicy (shielded or not), and Monte Carlo repetitions.

``run_episode(config, shield=True)`` with LloydPolicy is the thesis's Algorithm 1 (calm) or
Algorithm 2 (wind with uncertainty); ``shield=False`` is Example 3.1's plain coverage control.
Monte Carlo repetitions get seeds derived from one root seed with
``numpy.random.SeedSequence(root).spawn(reps)``, so results do not depend on how many worker
processes ran them, nor on the backend: a local process pool, or Ray tasks on a cluster
(``monte_carlo(..., backend="ray")``; docs/distributed.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from swarm_cov_env.config import EnvConfig, ShieldConfig
from swarm_cov_env.kernels.coverage import observation_commands
from swarm_cov_env.factory import make_env, shield_with
from swarm_cov_env.core.policies import LloydPolicy

__all__ = [
    "EpisodeResult",
    "make_env",
    "run_episode",
    "repetition_seeds",
    "monte_carlo",
    "CONVERGENCE_TOLERANCE",
    "BACKENDS",
    "RUNTIME_ENV_EXCLUDES",
]

# An agent has converged when it is within this distance of its cell's centre of mass
# (docs/results.md: Lloyd gets there after a few hundred steps of 0.01).
CONVERGENCE_TOLERANCE = 1e-2
# A run has settled when every agent moves slower than this (ground speed). Under the shield,
# agents of different swarms that want the same point press on each other and stop short of
# their centroids: they settle without converging.
SETTLE_SPEED = 1e-2

BACKENDS = ("local", "ray")
# Ray backend: about this many tasks per CPU of the cluster, so that a task runs several
# repetitions (its scheduling overhead is paid once) while the last wave still balances.
TASKS_PER_CPU = 4
# What a Ray working_dir upload leaves out (Ray refuses a working_dir over 512 MiB).
RUNTIME_ENV_EXCLUDES = (".venv", "out", ".git", "build", "**/__pycache__")


@dataclass
class EpisodeResult:
    """What one episode did. Arrays are in ``agents`` order."""

    scenario: str
    shielded: bool
    seed: int | None
    agents: list[str]
    swarm_ids: np.ndarray
    radii: np.ndarray
    area: np.ndarray
    trajectory: np.ndarray  # (T + 1, n, 2) positions
    speeds: np.ndarray  # (T, n) ground speeds ||x(t+dt) - x(t)|| / dt
    coverage_costs: np.ndarray  # (T + 1, N) H_j over time
    energy: np.ndarray  # (n,) sum ||u||^2 dt
    metrics: dict = field(default_factory=dict)
    shield_metrics: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready metrics (what ``swarm-cov run`` writes to ``metrics.json``)."""
        final = self.trajectory[-1]
        return {
            "scenario": self.scenario,
            "shielded": self.shielded,
            "seed": self.seed,
            "steps": int(self.metrics["steps"]),
            "collisions": int(self.metrics["collisions"]),
            "contact_steps": int(self.metrics["contact_steps"]),
            "min_separation": float(self.metrics["min_separation"]),
            "boundary_contacts": int(self.metrics["boundary_contacts"]),
            "final_coverage_cost": [float(c) for c in self.coverage_costs[-1]],
            "steps_to_converge": self.metrics.get("steps_to_converge"),
            "steps_to_settle": self.metrics.get("steps_to_settle"),
            "energy": float(self.energy.sum()),
            "fallback_steps": int(self.shield_metrics.get("fallback_steps", 0)),
            "saturated_steps": int(self.shield_metrics.get("saturated_steps", 0)),
            "interventions": int(self.shield_metrics.get("interventions", 0)),
            # Steps in which some condition of the guarantee (docs/safety.md) failed; None unshielded.
            "guarantee_violated_steps": self.shield_metrics.get("guarantee_violated_steps"),
            "final_positions": {a: [float(x), float(y)] for a, (x, y) in zip(self.agents, final)},
        }


def run_episode(
    config: EnvConfig,
    *,
    shield: ShieldConfig | bool | None = True,
    seed: int | None = None,
    steps: int | None = None,
    others: str | None = None,
    energy_efficient: bool = True,
    time_horizon: float | None = None,
    policy=None,
    stop_when_converged: bool = False,
    safety_buffer: float | None = None,
    observer=None,
) -> EpisodeResult:
    """Run one episode of ``policy`` (default LloydPolicy) and record it.

    Args:
        config: the world; ``steps`` overrides its ``max_cycles``.
        shield: a :class:`~swarm_cov_env.config.ShieldConfig` (Algorithms 1-2); ``True``
            (default) for ``ShieldConfig()``; ``None`` or ``False`` for no shield (Example 3.1).
        others, time_horizon, safety_buffer: when not None, replace the shield's settings of
            the same names (a ValueError without a shield).
        energy_efficient: the LloydPolicy's gain law (when ``policy`` is None).
        stop_when_converged: end early once every agent is within CONVERGENCE_TOLERANCE of
            its centroid.
        observer: optional callable ``observer(env, infos)``, called after the reset and after
            every step (the CLI's figures and progress bar read the infos through it).
    """
    if steps is not None:
        config = dataclasses.replace(config, max_cycles=int(steps))
    shield = shield_with(shield, others=others, time_horizon=time_horizon, safety_buffer=safety_buffer)
    env = make_env(config, shield)
    base = env.unwrapped
    policy = policy or LloydPolicy(env, energy_efficient=energy_efficient)
    observations, infos = env.reset(seed=seed)
    if observer is not None:
        observer(env, infos)
    trajectory = [base.positions.copy()]
    costs = [base.coverage_costs.copy()]
    speeds, energy = [], np.zeros(base.n_agents)
    converged_at = settled_at = None
    while env.agents:
        actions = policy(observations)
        observations, _, _, _, infos = env.step(actions)
        if observer is not None:
            observer(env, infos)
        trajectory.append(base.positions.copy())
        costs.append(base.coverage_costs.copy())
        speeds.append(np.linalg.norm(base.velocities, axis=1))
        energy += np.einsum("ij,ij->i", base.commands, base.commands) * base.dt
        offsets = np.linalg.norm(base.cell_centroids - base.positions, axis=1)
        if speeds[-1].max() <= SETTLE_SPEED:
            settled_at = base.num_steps if settled_at is None else settled_at
        else:
            settled_at = None
        if offsets.max() <= CONVERGENCE_TOLERANCE:
            if converged_at is None:
                converged_at = base.num_steps
            if stop_when_converged:
                break
        else:
            converged_at = None
    metrics = dict(base.metrics)
    metrics["steps_to_converge"] = converged_at  # from then on every agent within tolerance of its centroid
    metrics["steps_to_settle"] = settled_at  # from then on every agent slower than SETTLE_SPEED
    result = EpisodeResult(
        scenario=config.name,
        shielded=shield is not None,
        seed=seed,
        agents=list(base.possible_agents),
        swarm_ids=base.swarm_ids.copy(),
        radii=base.radii.copy(),
        area=base.area.copy(),
        trajectory=np.asarray(trajectory),
        speeds=np.asarray(speeds).reshape(-1, base.n_agents),
        coverage_costs=np.asarray(costs),
        energy=energy,
        metrics=metrics,
        shield_metrics=dict(env.shield_metrics) if shield is not None else {},
    )
    env.close()
    return result


def repetition_seeds(root_seed: int, reps: int) -> list[int]:
    """Independent per-repetition seeds derived from one root seed (worker-count independent)."""
    children = np.random.SeedSequence(int(root_seed)).spawn(int(reps))
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def _one_repetition(args) -> dict:
    config, shield, seed, steps = args
    r = run_episode(config, shield=shield, seed=seed, steps=steps)
    row = r.summary()
    row.pop("final_positions")
    row["start_positions"] = r.trajectory[0].tolist()
    return row


#: Repetitions stepped together by :func:`batched_repetitions` (one VectorMultiSwarmEnv).
BATCH_WORLDS = 64


def batch_supported(config: EnvConfig, shield: ShieldConfig | None) -> bool:
    """Whether :class:`~swarm_cov_env.core.vector.VectorMultiSwarmEnv` models this world and shield
    (not: a user wind callable, or the shield's ``others="model"`` mode)."""
    return not callable(config.wind.field) and (shield is None or shield.others == "proposed")


def batched_repetitions(config: EnvConfig, shield: ShieldConfig | None, seeds, steps: int | None) -> list[dict]:
    """The rows of :func:`_one_repetition` for every seed, the LloydPolicy episodes run as
    batches of :data:`BATCH_WORLDS` worlds (world b of a batch is the single env's episode with
    that seed, bit for bit, so the rows are the same; the batch is faster)."""
    from swarm_cov_env.core.vector import VectorMultiSwarmEnv

    if steps is not None:
        config = dataclasses.replace(config, max_cycles=int(steps))
    horizon = config.max_cycles
    rows = []
    for first in range(0, len(seeds), BATCH_WORLDS):
        part = [int(s) for s in seeds[first:first + BATCH_WORLDS]]
        venv = VectorMultiSwarmEnv(config=config, num_envs=len(part), shield=shield)
        policy = batched_lloyd(venv)
        observations, _ = venv.reset(seed=part)
        B, n = len(part), venv.n_agents
        starts = venv.positions.copy()
        energy = np.zeros((B, n))
        # The step from which on each world has stayed converged / settled; 0: not (yet).
        converged_at, settled_at = np.zeros(B, int), np.zeros(B, int)
        for t in range(1, horizon + 1):  # as run_episode: the step number after each step
            observations, *_ = venv.step(policy(observations))
            commands = venv.commands
            energy += np.einsum("bij,bij->bi", commands, commands) * config.dt
            settled = np.linalg.norm(venv.velocities, axis=2).max(axis=1) <= SETTLE_SPEED
            converged = np.linalg.norm(venv.cell_centroids - venv.positions, axis=2).max(axis=1) <= CONVERGENCE_TOLERANCE
            settled_at = np.where(settled, np.where(settled_at, settled_at, t), 0)
            converged_at = np.where(converged, np.where(converged_at, converged_at, t), 0)
        metrics, shield_metrics, costs = venv.metrics, venv.shield_metrics, venv.coverage_costs
        venv.close()
        for b, seed in enumerate(part):
            rows.append({
                "scenario": config.name,
                "shielded": shield is not None,
                "seed": seed,
                "steps": int(metrics["steps"][b]),
                "collisions": int(metrics["collisions"][b]),
                "contact_steps": int(metrics["contact_steps"][b]),
                "min_separation": float(metrics["min_separation"][b]),
                "boundary_contacts": int(metrics["boundary_contacts"][b]),
                "final_coverage_cost": [float(c) for c in costs[b]],
                "steps_to_converge": int(converged_at[b]) or None,
                "steps_to_settle": int(settled_at[b]) or None,
                "energy": float(energy[b].sum()),
                "fallback_steps": int(shield_metrics.get("fallback_steps", np.zeros(B))[b]),
                "saturated_steps": int(shield_metrics.get("saturated_steps", np.zeros(B))[b]),
                "interventions": int(shield_metrics.get("interventions", np.zeros(B))[b]),
                "guarantee_violated_steps": (
                    int(shield_metrics["guarantee_violated_steps"][b]) if shield is not None else None
                ),
                "start_positions": starts[b].tolist(),
            })
    return rows


def batched_lloyd(venv):
    """LloydPolicy over a batch: the same :func:`observation_commands` on all B x n rows at once
    (row by row the same arithmetic as LloydPolicy on one env, so the same float32 actions)."""
    setup = venv.setup
    layout = dict(venv.observation_layout)
    B, n = venv.num_envs, venv.n_agents
    params = {k: np.tile(getattr(setup, k), B) for k in ("lloyd_gains", "coverage_weights", "energy_weights", "max_thrusts")}
    scales = setup.action_scales
    divisor = None if scales is None else np.tile(scales.astype(np.float32), B)[:, None]

    def policy(observations):
        u = observation_commands(
            observations.reshape(B * n, -1), centroid_slice=layout["centroid_offset"], mass_slice=layout["cell_mass"],
            wind_slice=layout["wind_estimate"], **params,
        )
        if divisor is not None:
            u = u / divisor
        return u.reshape(B, n, 2)

    return policy


def _repetition_batch(config, shield, seeds, steps) -> tuple[str, list[dict]]:
    """A Ray task's work: the repetitions of ``seeds``, in order, and the node that ran them."""
    import ray

    rows = [_one_repetition((config, shield, s, steps)) for s in seeds]
    return ray.get_runtime_context().get_node_id(), rows


def _ray_rows(jobs, *, address, batch_size, runtime_env, workers, progress) -> tuple[list[dict], dict]:
    """Run the ``jobs`` as Ray tasks of ``batch_size`` repetitions each; rows in job order.

    Joins the cluster at ``address`` (``"auto"``, ``"HOST:PORT"``; None: ``RAY_ADDRESS`` if set,
    else a local Ray with ``workers`` CPUs) unless Ray is already initialised, and shuts down
    only a Ray it started.
    """
    try:
        import ray
    except ImportError as error:
        raise ImportError("backend='ray' needs Ray: pip install 'swarm_cov_env[ray]'") from error
    import os

    started = not ray.is_initialized()
    if started:
        kwargs = {"include_dashboard": False, "log_to_driver": False}
        if runtime_env is not None:
            kwargs["runtime_env"] = runtime_env
        if address is None and not os.environ.get("RAY_ADDRESS"):
            # A new local Ray of `workers` CPUs; without address="local", ray.init would join
            # any cluster already running on the machine (and then refuse num_cpus).
            address, kwargs["num_cpus"] = "local", int(workers)
        ray.init(address=address, **kwargs)
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        if batch_size is None:
            batch_size = max(1, -(-len(jobs) // (TASKS_PER_CPU * cpus)))
        config, shield, _, steps = jobs[0]
        config_ref, shield_ref = ray.put(config), ray.put(shield)
        task = ray.remote(num_cpus=1, scheduling_strategy="SPREAD")(_repetition_batch)
        seeds = [job[2] for job in jobs]
        batches = [seeds[i : i + batch_size] for i in range(0, len(seeds), batch_size)]
        pending = {task.remote(config_ref, shield_ref, b, steps): k for k, b in enumerate(batches)}
        done: dict[int, list[dict]] = {}
        nodes: dict[str, int] = {}
        bar = _progress_bar(len(jobs), progress)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                k = pending.pop(ref)
                node, rows = ray.get(ref)
                done[k] = rows
                nodes[node] = nodes.get(node, 0) + len(rows)
                if bar is not None:
                    bar.update(len(rows))
        if bar is not None:
            bar.close()
    finally:
        if started:
            ray.shutdown()
    rows = [row for k in range(len(batches)) for row in done[k]]
    info = {"cluster_cpus": cpus, "tasks": len(batches), "batch_size": int(batch_size), "reps_per_node": nodes}
    return rows, info


def monte_carlo(
    config: EnvConfig,
    reps: int,
    *,
    shield: ShieldConfig | bool | None = True,
    root_seed: int = 0,
    steps: int | None = None,
    workers: int = 1,
    progress: bool = False,
    safety_buffer: float | None = None,
    backend: str = "local",
    address: str | None = None,
    batch_size: int | None = None,
    runtime_env: dict | None = None,
) -> dict:
    """Run ``reps`` episodes with seeds from :func:`repetition_seeds` and aggregate them.

    ``shield`` and ``safety_buffer`` as in :func:`run_episode`. The per-repetition rows are the
    same whatever the backend and the number of workers.

    Args:
        workers: ``backend="local"``: worker processes (1: in this process); ``"ray"``: the
            CPUs of the local Ray it starts when there is no cluster to join.
        backend: ``"local"`` (this process, or a process pool) or ``"ray"`` (Ray tasks of
            ``batch_size`` repetitions, spread over the cluster's nodes).
        address: Ray only: the cluster to join, ``"auto"`` or ``"HOST:PORT"``; None joins
            ``RAY_ADDRESS`` if set, else starts a local Ray. An already initialised Ray is
            used as it is.
        batch_size: Ray only: repetitions per task; default about ``reps / (4 * cluster CPUs)``.
        runtime_env: Ray only: the ``runtime_env`` of the ``ray.init`` (e.g.
            ``{"working_dir": ".", "excludes": list(RUNTIME_ENV_EXCLUDES)}``).

    Returns:
        A JSON-ready dict (what ``swarm-cov montecarlo`` writes): ``reps``,
        ``collisions`` (total onsets), ``collision_episodes``, ``fallback_steps``,
        ``min_separation`` (over all repetitions), ``mean_final_coverage_cost`` (per swarm),
        and ``per_rep`` rows in repetition order; with ``backend="ray"`` also ``ray``: the
        cluster's CPUs, the tasks, the batch size and the repetitions run per node id.
    """
    if int(reps) < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "local" and (address is not None or batch_size is not None or runtime_env is not None):
        raise ValueError("address, batch_size and runtime_env are settings of backend='ray'")
    if batch_size is not None and int(batch_size) < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    shield = shield_with(shield, safety_buffer=safety_buffer)
    seeds = repetition_seeds(root_seed, reps)
    jobs = [(config, shield, s, steps) for s in seeds]
    ray_info = None
    if backend == "ray":
        rows, ray_info = _ray_rows(jobs, address=address, batch_size=batch_size, runtime_env=runtime_env,
                                   workers=workers, progress=progress)
    elif workers == 1 and batch_supported(config, shield):
        # One process: the repetitions as batched worlds (the same rows, several times faster).
        rows = []
        bar = _progress_bar(len(jobs), progress)
        for first in range(0, len(seeds), BATCH_WORLDS):
            rows += batched_repetitions(config, shield, seeds[first:first + BATCH_WORLDS], steps)
            if bar is not None:
                bar.update(len(seeds[first:first + BATCH_WORLDS]))
        if bar is not None:
            bar.close()
    elif workers == 1:
        iterator = map(_one_repetition, jobs)
        rows = list(_progress(iterator, len(jobs), progress))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(int(workers)) as pool:
            rows = list(_progress(pool.imap(_one_repetition, jobs), len(jobs), progress))
    for i, row in enumerate(rows):
        row["rep"] = i
    costs = np.array([row["final_coverage_cost"] for row in rows])
    report = {
        "scenario": config.name,
        "shielded": shield is not None,
        "safety_buffer": None if shield is None else shield.buffer(
            config.per_agent("max_speed"), config.dt,
            None if config.position_error is None else np.repeat(
                config.position_error.radii(config.n_swarms), [s.n_agents for s in config.swarms])),
        "reps": len(rows),
        "root_seed": int(root_seed),
        "collisions": int(sum(r["collisions"] for r in rows)),
        "collision_episodes": int(sum(r["collisions"] > 0 for r in rows)),
        "contact_steps": int(sum(r["contact_steps"] for r in rows)),
        "fallback_steps": int(sum(r["fallback_steps"] for r in rows)),
        "saturated_steps": int(sum(r["saturated_steps"] for r in rows)),
        "guarantee_violated_steps": None if shield is None else int(sum(r["guarantee_violated_steps"] for r in rows)),
        "min_separation": float(min(r["min_separation"] for r in rows)),
        "mean_final_coverage_cost": costs.mean(axis=0).tolist(),
        "mean_steps_to_converge": _mean_or_none([r["steps_to_converge"] for r in rows]),
        "converged_episodes": int(sum(r["steps_to_converge"] is not None for r in rows)),
        "mean_steps_to_settle": _mean_or_none([r["steps_to_settle"] for r in rows]),
        "per_rep": rows,
    }
    if ray_info is not None:
        report["ray"] = ray_info
    return report


def _mean_or_none(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _progress(iterator, total: int, enabled: bool):
    if not enabled:
        return iterator
    from tqdm import tqdm

    return tqdm(iterator, total=total, unit="rep")


def _progress_bar(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="rep")


