"""swarm_cov_env.benchmarl: one MAPPO iteration of BenchMARL on the shielded env, and the cost
and shield fields in its logs.

BenchMARL pins torchrl<0.12, so it has a venv of its own (``.ci/benchmarl.sh`` runs this file
there, with ``SWARM_COV_REQUIRE_BENCHMARL=1`` so that a missing BenchMARL fails instead of
skipping); the main test venv skips it.
"""

import csv
import os
from pathlib import Path

import pytest

if os.environ.get("SWARM_COV_REQUIRE_BENCHMARL"):
    import benchmarl  # noqa: F401  (fails loudly in the BenchMARL venv)
else:
    pytest.importorskip("benchmarl", reason="BenchMARL has its own venv (.ci/benchmarl.sh, docs/clients.md)")

from swarm_cov_env.benchmarl import TASK_DEFAULTS, SwarmCoverageTask  # noqa: E402


def _last_value(path: Path) -> float:
    with open(path) as f:
        rows = [row for row in csv.reader(f) if row]
    return float(rows[-1][-1])


def test_one_mappo_iteration_logs_the_cost_and_the_shield(tmp_path):
    import torch
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    assert torch.__version__.startswith("2.13.0")  # BenchMARL's torchvision must not have replaced it
    task = SwarmCoverageTask.THESIS_WIND.get_task({"max_cycles": 50, "cost": "near_miss", "cost_margin": 20.0})
    config = ExperimentConfig.get_from_yaml()
    config.save_folder = str(tmp_path)
    config.loggers = ["csv"]
    config.max_n_iters = 1
    config.on_policy_collected_frames_per_batch = 100
    config.on_policy_n_envs_per_worker = 1
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = 50
    config.evaluation = False
    config.render = False
    config.checkpoint_at_end = False
    config.create_json = False
    config.sampling_device = config.train_device = "cpu"
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                            seed=0, config=config)
    experiment.run()
    assert experiment.n_iters_performed == 1
    logs = {p.stem: p for p in tmp_path.rglob("*.csv")}
    # One group per swarm; every info entry of FlatInfos in the collection logs.
    for group in ("swarm0", "swarm1"):
        for key in ("cost", "collision", "shield_intervened", "shield_correction", "shield_guarantee_holds"):
            assert f"collection_{group}_info_{key}" in logs, (group, key)
        # Every step is a near miss at a margin wider than the area: the cost is 1 everywhere.
        assert _last_value(logs[f"collection_{group}_info_cost"]) == 1.0
        assert _last_value(logs[f"collection_{group}_info_shield_guarantee_holds"]) == 1.0
    assert _last_value(logs["collection_cost"]) == 1.0
    assert 0.0 <= _last_value(logs["collection_shield_intervened"]) <= 1.0


def test_task_configs_are_checked():
    task = SwarmCoverageTask.THESIS.get_task()
    assert task.config == TASK_DEFAULTS and task.scenario == "thesis" and task.max_steps(None) == 300
    assert SwarmCoverageTask.THESIS_MONTECARLO.get_from_yaml().config == TASK_DEFAULTS
    with pytest.raises(ValueError, match="unknown task config keys"):
        SwarmCoverageTask.THESIS.get_task({"max_steps": 10})
    with pytest.raises(ValueError, match="'shield' must be one of"):
        SwarmCoverageTask.THESIS.get_task({"shield": "orca"})
    with pytest.raises(ValueError, match="continuous"):
        SwarmCoverageTask.THESIS.get_task().get_env_fun(1, False, 0, "cpu")
    env = SwarmCoverageTask.THESIS.get_task({"shield": "none", "max_cycles": 10}).get_env_fun(1, True, 0, "cpu")()
    assert sorted(env.group_map) == ["swarm0", "swarm1"] and len(env.group_map["swarm0"]) == 4
    rollout = env.rollout(12, break_when_any_done=False)
    assert rollout["next", "swarm0", "info", "cost"].shape == (12, 4)


def test_a_task_config_from_a_yaml_file(tmp_path):
    path = tmp_path / "task.yaml"
    path.write_text("max_cycles: 40\nshield: thesis\n")
    task = SwarmCoverageTask.THESIS_WIND.get_from_yaml(str(path))
    assert task.config == dict(TASK_DEFAULTS, max_cycles=40, shield="thesis")
