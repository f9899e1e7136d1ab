"""The compiled step is compiled once: one signature whatever uses it, units of the declared
types, a cache any copy of the same sources shares, and a safe first use by many processes."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm_cov_env
from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env import scenarios
from swarm_cov_env.config import ShieldConfig
from swarm_cov_env.kernels.linking import UNITS
from swarm_cov_env.kernels.warmup import step_signatures
from swarm_cov_env.vector import VectorMultiSwarmEnv
from swarm_cov_env.wrappers import OrcaShield


def test_every_use_runs_the_one_signature_of_the_step():
    """The bare env, the shield in both modes, with a position error, with a wrapper between,
    and the batch: all call the step with the same argument types (another type would compile
    the whole step again)."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class Between(BaseParallelWrapper):
        def step(self, actions):
            return self.env.step(actions)

    envs = [msc.parallel_env("thesis"), OrcaShield(msc.parallel_env("thesis_wind")),
            OrcaShield(msc.parallel_env("thesis_wind"), others="model"),
            OrcaShield(msc.parallel_env("thesis_wind_gnss")), OrcaShield(Between(msc.parallel_env("thesis")))]
    # Other tests in this process may call a unit's function from Python with other types;
    # what the step's uses add must be the unit's own signature only.
    before = {unit.name: set(unit.dispatcher.signatures) for unit in UNITS}
    for env in envs:
        env.reset(seed=0)
        env.step({a: np.zeros(2, np.float32) for a in env.possible_agents})
    venv = VectorMultiSwarmEnv("thesis_wind", num_envs=3)
    venv.reset(seed=0)
    venv.step(np.zeros((3, 8, 2)))
    assert step_signatures() == 1
    for unit in UNITS:
        assert set(unit.dispatcher.signatures) - before[unit.name] <= {unit.argtypes}, unit.name
        assert unit.argtypes in unit.dispatcher.signatures, unit.name
        assert unit.compile_result().signature.return_type == unit.return_type


SCRIPT = """
import numpy as np
from swarm_cov_env import multiswarm_coverage_v0 as msc
from swarm_cov_env.wrappers import OrcaShield
env = OrcaShield(msc.parallel_env(scenario="thesis_wind"))
obs, _ = env.reset(seed={seed})
for _ in range(3):
    obs, rewards, *_ = env.step({{a: np.full(2, 0.3, np.float32) for a in env.possible_agents}})
print(repr(float(sum(rewards.values()))))
"""


def _run(code: str, env: dict, cwd=None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], env=env, cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_eight_processes_on_an_empty_cache_all_finish_and_a_copy_elsewhere_loads_their_cache(tmp_path):
    """As Ray workers or a process pool start: one process compiles each kernel (under its lock)
    while the others wait and then load it; every process finishes with the same episode. Then
    a later process, and one of a copy of the package at another path (a second venv of the
    same checkout), load every kernel from that cache without compiling: it is keyed by the
    sources' content, not their path. (One test, so that the suite compiles a cold cache once.)"""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "xdg"), "SWARM_COV_COMPILE_WORKERS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    processes = [_run(SCRIPT.format(seed=3), env) for _ in range(8)]
    results = [p.communicate(timeout=1200) for p in processes]
    for process, (out, err) in zip(processes, results):
        assert process.returncode == 0, err[-3000:]
    assert len({out for out, _ in results}) == 1  # the same episode in every process
    episode = results[0][0].splitlines()[-1]
    later = _run(SCRIPT.format(seed=3), {**env, "NUMBA_DEBUG_CACHE": "1"})
    out, err = later.communicate(timeout=600)
    assert later.returncode == 0 and out.splitlines()[-1] == episode
    assert "data saved" not in out + err  # nothing compiled: every kernel came from the cache

    copy = tmp_path / "elsewhere"
    shutil.copytree(Path(swarm_cov_env.__file__).parent, copy / "swarm_cov_env",
                    ignore=shutil.ignore_patterns("__pycache__"))
    where = "import sys, swarm_cov_env; print('from', swarm_cov_env.__file__, file=sys.stderr)\n"
    second = _run(where + SCRIPT.format(seed=3), {**env, "PYTHONPATH": str(copy), "NUMBA_DEBUG_CACHE": "1"},
                  cwd=str(copy))
    out2, err2 = second.communicate(timeout=600)
    assert second.returncode == 0, err2[-3000:]
    assert f"from {copy / 'swarm_cov_env'}" in err2  # the copy ran, not the original
    assert out2.splitlines()[-1] == episode
    assert "data saved" not in out2 + err2 and "data loaded" in out2 + err2


def test_the_step_signature_matches_what_the_batch_passes():
    """warmup.STEP_SIGNATURE is the type of every argument the batch passes (checked on a live
    call's arguments, so a change of one array's dtype or layout fails here, not as a second
    compilation)."""
    from numba import typeof

    from swarm_cov_env.core.batch import BARE_STEP
    from swarm_cov_env.kernels.layout import NO_SHIELD
    from swarm_cov_env.kernels.linking import unit_addresses
    from swarm_cov_env.kernels.warmup import STEP_SIGNATURE

    env = msc.parallel_env(config=scenarios.get("thesis"))
    env.reset(seed=1)
    batch = env.unwrapped.world.batch
    outputs = batch.new_outputs()
    args = (np.array([BARE_STEP]), *batch.setup.packed, *NO_SHIELD, batch.state_f, batch.state_i, batch.contacts,
            np.zeros((1, 8), np.int64), np.zeros((1, 8, 2)), np.zeros((1, 0, 2)), batch.rng_addresses([env.np_random]),
            unit_addresses(), *outputs, np.empty((8, 3), np.int64), 0)
    assert tuple(typeof(a) for a in args) == STEP_SIGNATURE
    assert OrcaShield(env).plan.packed[0].dtype == np.float64 and ShieldConfig().joint_repair


@pytest.mark.parametrize("processes", [1, 2, 3, 4, 8, 16])
def test_the_compile_plan_compiles_every_unit_once_and_balances_the_processes(processes):
    """On a cold cache the step stays in the first process and every unit goes to exactly one
    process; no process is given more than the step's share plus the longest unit, the bound
    of the longest-processing-time rule on these costs."""
    from swarm_cov_env.kernels.warmup import COMPILE_SECONDS, compile_plan

    plan = compile_plan(processes)
    assert len(plan) == processes and plan[0][0] == "step"
    names = [name for share in plan for name in share if name != "step"]
    assert sorted(names) == sorted(unit.name for unit in UNITS)
    loads = [sum(COMPILE_SECONDS[name] for name in share) for share in plan]
    total = sum(COMPILE_SECONDS[name] for name in ["step", *names])
    assert max(loads) <= total / processes + max(COMPILE_SECONDS.values())
    if processes == 2:  # the step and the two largest units are not all in one process
        assert max(loads) < total - COMPILE_SECONDS["cell_moments"]
